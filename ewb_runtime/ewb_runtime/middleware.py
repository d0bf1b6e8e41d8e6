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
  **except under** ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` with rmw_fastrtps: there rmw
  turns Fast DDS' built-in transports off and adds its own pair, whose shared-memory port holds
  512 samples, and a reader that
  falls ~7 ms behind at 80 k msg/s overflows it and never catches up
  (``fastdds_localhost_profile.xml`` says what was measured). So under LOCALHOST the suite
  builds rmw's LOCALHOST setup itself, with a port of 8192 samples, and sets the range to
  SYSTEM_DEFAULT, the one range under which rmw adds nothing to a profile (under SUBNET it
  adds the multicast group 239.255.0.1 as an initial peer, and the announcements leave the
  host: seen on eth0 here). What LOCALHOST means is kept: no multicast, the peer 127.0.0.1 and
  the user's ``ROS_STATIC_PEERS`` (written into a generated copy of the profile, as rmw adds
  them), and stock LOCALHOST processes still talk to the suite's (tested). A process started
  from one that chose so chooses again, for its own ``ROS_STATIC_PEERS``; one with a profile
  of the user's, another RMW or ``ROS_LOCALHOST_ONLY=1`` (deprecated) gets LOCALHOST back and
  rmw's own setup. (A process that is not an EWB one, started from an EWB one, sees the range
  SYSTEM_DEFAULT and the suite's profile: the same setup, unless it brings a profile of its
  own - then it has Fast DDS' defaults, multicast included.)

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

__all__ = ['choose_middleware', 'users_profile', 'localhost_profile', 'PROFILE_ENVS',
           'PROFILE_PATH', 'LOCALHOST_PROFILE_PATH', 'RANGE_ENV', 'CHOSEN_ENV', 'LOCALHOST_ENV',
           'CWD_PROFILE']

#: The XML profile variables: Fast DDS 2.x reads the first, 3.x the second.
PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_PATH = Path(__file__).with_name('fastdds_profile.xml')
#: Under the discovery range LOCALHOST: the same timings, and LOCALHOST's transports built here.
LOCALHOST_PROFILE_PATH = Path(__file__).with_name('fastdds_localhost_profile.xml')
RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: The profile the suite chose (so that a process started from this one knows it is not the
#: user's), and that it chose it for LOCALHOST (the range then reads SYSTEM_DEFAULT).
CHOSEN_ENV = 'EWB_FASTDDS_PROFILE'
LOCALHOST_ENV = 'EWB_DISCOVERY_LOCALHOST'
_FASTRTPS_RMWS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')


#: Fast DDS also loads this file from the working directory (unless ``SKIP_DEFAULT_XML_FILE``
#: is 1): a profile of the user's as well - its default profiles would replace the suite's.
CWD_PROFILE = 'DEFAULT_FASTRTPS_PROFILES.xml'


def users_profile() -> str | None:
    """The user's own Fast DDS profile, if any: a variable, or the working directory's file."""
    chosen = os.environ.get(CHOSEN_ENV)
    for env in PROFILE_ENVS:
        if os.environ.get(env) and os.environ[env] != chosen:
            return os.environ[env]
    if os.environ.get('SKIP_DEFAULT_XML_FILE') != '1' and Path(CWD_PROFILE).is_file():
        return str(Path(CWD_PROFILE).resolve())
    return None


def _static_peers() -> list[str]:
    """``ROS_STATIC_PEERS`` (';'-separated) as IPv4 addresses, as rmw resolves them; a peer
    that does not resolve is named on stderr and left out (rmw would refuse to start)."""
    import socket
    import sys
    peers = []
    for name in (p.strip() for p in os.environ.get('ROS_STATIC_PEERS', '').split(';')):
        if not name:
            continue
        try:
            peers.append(socket.gethostbyname(name))
        except OSError:
            print(f'ewb: ROS_STATIC_PEERS: {name!r} does not resolve to an IPv4 address; '
                  'left out', file=sys.stderr)
    return peers


def _own_dir() -> Path | None:
    """This user's directory for generated profiles (mode 0700, owned by us), or None."""
    import tempfile
    path = Path(tempfile.gettempdir()) / f'ewb-fastdds-{os.getuid()}'
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
    except OSError:
        return None
    import stat
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        return None                       # not ours alone: another user could write there
    return path


def localhost_profile(peers: list[str]) -> Path:
    """The LOCALHOST profile with ``peers`` as initial peers besides 127.0.0.1: the packaged
    file when there are none, else a copy in this user's temporary directory, named by its
    content (the packaged file, and one line on stderr, when no such copy can be written)."""
    if not peers:
        return LOCALHOST_PROFILE_PATH
    import hashlib
    import sys
    from xml.sax.saxutils import escape
    text = LOCALHOST_PROFILE_PATH.read_text()
    own = '<locator><udpv4><address>127.0.0.1</address></udpv4></locator>'
    extra = ''.join(f'\n          <locator><udpv4><address>{escape(a)}</address></udpv4>'
                    '</locator>' for a in peers)
    text = text.replace(own, own + extra, 1)
    folder = _own_dir()
    try:
        if folder is None:
            raise OSError('no private temporary directory')
        path = folder / f'localhost-{hashlib.sha256(text.encode()).hexdigest()[:16]}.xml'
        if not path.is_file() or path.read_text() != text:
            part = path.with_name(f'{path.name}.{os.getpid()}')
            part.write_text(text)
            os.replace(part, path)        # whole or not at all, for a concurrent reader
        return path
    except OSError as exc:
        print(f'ewb: ROS_STATIC_PEERS {peers} left out: cannot write a profile with them '
              f'({exc})', file=sys.stderr)
        return LOCALHOST_PROFILE_PATH


def _profile_env(path: Path | str) -> dict[str, str]:
    """The variables that make ``path`` the profile, marked as the suite's choice."""
    return {**{e: str(path) for e in PROFILE_ENVS}, CHOSEN_ENV: str(path)}


def choose_middleware() -> dict[str, str]:
    """Set what the user has not (see the module docstring); returns what was set."""
    range_ = os.environ.get(RANGE_ENV, '').strip().upper()
    # SYSTEM_DEFAULT set by a parent that chose the LOCALHOST pair: LOCALHOST is what was asked.
    inherited = range_ == 'SYSTEM_DEFAULT' and os.environ.get(LOCALHOST_ENV) == '1'
    users = users_profile()
    if ((range_ == 'LOCALHOST' or inherited) and users is None
            and os.environ.get('ROS_LOCALHOST_ONLY') != '1'
            and os.environ.get('RMW_IMPLEMENTATION', _FASTRTPS_RMWS[0]) in _FASTRTPS_RMWS):
        chosen = {**_profile_env(localhost_profile(_static_peers())),
                  RANGE_ENV: 'SYSTEM_DEFAULT', LOCALHOST_ENV: '1'}
        # A port file left by a killed process would be reopened at its old depth.
        from ewb_runtime.shm_ports import remove_stale_ports
        try:
            remove_stale_ports(int(os.environ.get('ROS_DOMAIN_ID', '0') or 0))
        except Exception:  # noqa: BLE001 - best effort; rcl names a bad domain id itself
            pass
    else:
        # A profile of the user's, another RMW, ROS_LOCALHOST_ONLY: LOCALHOST is rmw's again.
        chosen = {RANGE_ENV: 'LOCALHOST', LOCALHOST_ENV: '0'} if inherited else {}
        if users is None:
            chosen.update(_profile_env(PROFILE_PATH))
    os.environ.update(chosen)
    return chosen
