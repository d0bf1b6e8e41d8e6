"""The middleware settings every EWB process starts with (no rclpy import: it runs before).

Fast DDS reads its XML profile when a participant is created, from the environment;
:func:`choose_middleware` fills the environment in unless the user already did, and the node
processes a launcher starts inherit it.

* **Profile: discovery and heartbeat timings** (``fastdds_profile.xml`` next to this module,
  its comments say what was measured). A profile of the user's own
  (``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``FASTDDS_DEFAULT_PROFILES_FILE``, or a
  ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory, which Fast DDS loads by itself)
  stands instead.
* **Transports: left to Fast DDS and rmw** - on one host shared memory, with UDPv4 beside it
  (``FASTDDS_BUILTIN_TRANSPORTS`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` are the user's) -
  **except under** ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: there rmw_fastrtps puts its own
  shared-memory transport in, whose port holds 512 samples, and a reader that falls ~8 ms
  behind at 60 k msg/s overflows it and never catches up (``fastdds_localhost_profile.xml``
  says what was measured). So under LOCALHOST the suite builds the same pair itself, with a
  port of 8192 samples, in ``fastdds_localhost_profile.xml``, and sets the range to SUBNET so
  that rmw leaves the profile's transports alone: discovery stays on this host (no multicast,
  the peer 127.0.0.1, the user's ``ROS_STATIC_PEERS``), and stock LOCALHOST processes still
  talk to the suite's. ``ROS_LOCALHOST_ONLY=1`` (deprecated) is left to rmw.

  The suite used to set ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``. Under
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the tests, ``make demo``, the benches) that had
  no effect: rmw_fastrtps (Jazzy, participant.cpp) then replaces the transports with shared
  memory plus UDPv4 itself, so what was tested and measured was shared memory throughout.
  UDPv4 alone, tried properly on 2026-12-14 (loopback-only profile, ``bench/`` keeps it for
  the echo comparison): the stop test of the fault campaign was cleaner (a SIGSTOPped
  controller held the plant's status publishes back for a second in 0 of 12 stops, against 1
  of 12 with shared memory), lockstep as fast (1.77-1.83x against 1.79-1.80x), but the full
  suite took 17.5 min instead of 8-9 and a 60 s realtime run with two recorders never ended:
  1.3 million datagrams dropped for full socket receive buffers (``RcvbufErrors``), each loss
  repaired by the reliable writers, whose 5000-deep histories the repairs and late joiners
  replay in bursts. Shared memory delivers those bursts; UDPv4 would need larger socket
  buffers and shallower histories first.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['choose_middleware', 'users_profile', 'PROFILE_ENVS', 'PROFILE_PATH',
           'LOCALHOST_PROFILE_PATH', 'RANGE_ENV', 'CWD_PROFILE']

#: The XML profile variables: Fast DDS 2.x reads the first, 3.x the second.
PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_PATH = Path(__file__).with_name('fastdds_profile.xml')
#: Under the discovery range LOCALHOST: the same timings, and LOCALHOST's transports built here.
LOCALHOST_PROFILE_PATH = Path(__file__).with_name('fastdds_localhost_profile.xml')
RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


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
    if os.environ.get(RANGE_ENV, '').strip().upper() == 'LOCALHOST':
        chosen = {**{e: str(LOCALHOST_PROFILE_PATH) for e in PROFILE_ENVS}, RANGE_ENV: 'SUBNET'}
        # A port file left by a killed process would be reopened at its old depth.
        from ewb_runtime.shm_ports import remove_stale_ports
        try:
            remove_stale_ports(int(os.environ.get('ROS_DOMAIN_ID', '0') or 0))
        except ValueError:
            pass                          # rcl names the bad domain id itself
    else:
        chosen = {e: str(PROFILE_PATH) for e in PROFILE_ENVS}
    os.environ.update(chosen)
    return chosen
