"""The middleware settings every EWB process starts with (no rclpy import: it runs before).

Fast DDS reads its transports and its XML profile when a participant is created, from the
environment; :func:`choose_middleware` fills the environment in unless the user already did,
and the node processes a launcher starts inherit it.

* **Transports: UDPv4 only** (``FASTDDS_BUILTIN_TRANSPORTS``). Why not Fast DDS' default
  (shared memory first): measured here (py-spy), a shared-memory publish blocked inside the
  writer's send for 180-330 ms while another participant joined (2 of 6 runs), and the plant
  once applied a command for 206 ms while the controller was stopped (SIGSTOP) - one stalled
  peer stalled the 1 kHz loop and its watchdog with it. Over UDPv4: 1 join stall in 8 runs,
  none in 12 controller stops. Cost: ``bench/bench_ros.py`` (echo rows, both transports).
  ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT`` restores Fast DDS' choice.
* **Profile: discovery and heartbeat timings** (``fastdds_profile.xml`` next to this module,
  its comments say what was measured). A profile of the user's own
  (``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``FASTDDS_DEFAULT_PROFILES_FILE``, or a
  ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory, which Fast DDS loads by itself)
  stands, and then the transports are left to it as well.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['choose_middleware', 'users_profile', 'TRANSPORTS_ENV', 'PROFILE_ENVS',
           'PROFILE_PATH', 'CWD_PROFILE']

#: Fast DDS' own transport selection, read when the participant is created.
TRANSPORTS_ENV = 'FASTDDS_BUILTIN_TRANSPORTS'
#: The XML profile variables: Fast DDS 2.x reads the first, 3.x the second.
PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_PATH = Path(__file__).with_name('fastdds_profile.xml')


#: Fast DDS also loads this file from the working directory (unless ``SKIP_DEFAULT_XML_FILE``
#: is 1): a profile of the user's as well - its default profiles would replace the suite's.
CWD_PROFILE = 'DEFAULT_FASTRTPS_PROFILES.xml'


def users_profile() -> str | None:
    """The user's own Fast DDS profile, if any: a variable, or the working directory's file."""
    for env in PROFILE_ENVS:
        if os.environ.get(env):
            return os.environ[env]
    if os.environ.get('SKIP_DEFAULT_XML_FILE') != '1' and Path(CWD_PROFILE).is_file():
        return str(Path(CWD_PROFILE).resolve())
    return None


def choose_middleware() -> dict[str, str]:
    """Set what the user has not (see the module docstring); returns what was set."""
    if users_profile() is not None:
        return {}
    chosen = {e: str(PROFILE_PATH) for e in PROFILE_ENVS}
    if not os.environ.get(TRANSPORTS_ENV):
        chosen[TRANSPORTS_ENV] = 'UDPv4'
    os.environ.update(chosen)
    return chosen
