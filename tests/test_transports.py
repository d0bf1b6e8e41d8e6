"""The middleware settings every EWB process starts with (ewb_runtime.middleware)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from ewb_runtime import middleware

TRANSPORTS_ENV = 'FASTDDS_BUILTIN_TRANSPORTS'


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    for name in (TRANSPORTS_ENV, *middleware.PROFILE_ENVS, 'SKIP_DEFAULT_XML_FILE',
                 middleware.CHOSEN_ENV, middleware.LOCALHOST_ENV, 'ROS_LOCALHOST_ONLY',
                 'ROS_STATIC_PEERS'):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv(middleware.RANGE_ENV, 'SUBNET')
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    monkeypatch.chdir(tmp_path)          # no DEFAULT_FASTRTPS_PROFILES.xml of the checkout's
    return monkeypatch


def test_the_suites_profile_and_the_transports_left_alone(clean_env):
    chosen = middleware.choose_middleware()
    for env in middleware.PROFILE_ENVS:
        assert os.environ[env] == str(middleware.PROFILE_PATH) == chosen[env]
    assert TRANSPORTS_ENV not in os.environ and os.environ[middleware.RANGE_ENV] == 'SUBNET'
    clean_env.setenv(TRANSPORTS_ENV, 'UDPv4')          # the user's choice stands
    middleware.choose_middleware()
    assert os.environ[TRANSPORTS_ENV] == 'UDPv4'


def test_under_localhost_the_suite_builds_the_localhost_transports_itself(clean_env):
    clean_env.setenv(middleware.RANGE_ENV, 'LOCALHOST')
    chosen = middleware.choose_middleware()
    profile = str(middleware.LOCALHOST_PROFILE_PATH)
    assert chosen == {**{e: profile for e in middleware.PROFILE_ENVS},
                      middleware.RANGE_ENV: 'SYSTEM_DEFAULT', middleware.LOCALHOST_ENV: '1',
                      middleware.CHOSEN_ENV: profile}
    # A process started from this one chooses the same again: the profile is not the user's.
    assert middleware.users_profile() is None and middleware.choose_middleware() == chosen
    # ... unless the range was set anew for it.
    clean_env.setenv(middleware.RANGE_ENV, 'SUBNET')
    assert middleware.choose_middleware()[middleware.PROFILE_ENVS[0]] == str(
        middleware.PROFILE_PATH)
    # Another RMW than Fast DDS: LOCALHOST is rmw's to implement.
    clean_env.setenv(middleware.RANGE_ENV, 'LOCALHOST')
    clean_env.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    assert middleware.RANGE_ENV not in middleware.choose_middleware()
    assert os.environ[middleware.RANGE_ENV] == 'LOCALHOST'


@pytest.mark.parametrize('change', ('a profile of its own', 'another RMW', 'ROS_LOCALHOST_ONLY'))
def test_a_child_that_cannot_have_the_pair_gets_localhost_back(clean_env, change):
    """SYSTEM_DEFAULT stands for LOCALHOST only with the suite's profile: a child with its own
    profile, another RMW, or ROS_LOCALHOST_ONLY would otherwise run with Fast DDS' defaults,
    multicast on every interface."""
    clean_env.setenv(middleware.RANGE_ENV, 'LOCALHOST')
    middleware.choose_middleware()
    assert os.environ[middleware.RANGE_ENV] == 'SYSTEM_DEFAULT'
    if change == 'a profile of its own':
        clean_env.setenv(middleware.PROFILE_ENVS[0], '/somewhere/profile.xml')
    elif change == 'another RMW':
        clean_env.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    else:
        clean_env.setenv('ROS_LOCALHOST_ONLY', '1')
    middleware.choose_middleware()
    assert os.environ[middleware.RANGE_ENV] == 'LOCALHOST'
    assert os.environ[middleware.LOCALHOST_ENV] == '0'
    if change == 'a profile of its own':
        assert os.environ[middleware.PROFILE_ENVS[0]] == '/somewhere/profile.xml'


def test_static_peers_go_into_a_copy_of_the_localhost_profile(clean_env, tmp_path):
    """Under LOCALHOST rmw adds ROS_STATIC_PEERS as initial peers; under SYSTEM_DEFAULT it adds
    nothing, so the suite writes them into its profile (the namespace test of the fault
    campaign reaches its peer so)."""
    import tempfile
    clean_env.setattr(tempfile, 'tempdir', str(tmp_path))
    clean_env.setenv(middleware.RANGE_ENV, 'LOCALHOST')
    clean_env.setenv('ROS_STATIC_PEERS', '10.200.1.2;localhost; ')
    chosen = middleware.choose_middleware()
    path = chosen[middleware.PROFILE_ENVS[0]]
    assert path != str(middleware.LOCALHOST_PROFILE_PATH) and chosen[middleware.CHOSEN_ENV] == path
    assert _initial_peers(path) == ['127.0.0.1', '10.200.1.2', '127.0.0.1']
    # The same peers, the same file, in this user's own directory; the rest as packaged.
    assert middleware.choose_middleware()[middleware.PROFILE_ENVS[0]] == path
    assert Path(path).parent.stat().st_mode & 0o777 == 0o700
    assert _timings(path) == _timings(middleware.LOCALHOST_PROFILE_PATH)


NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _initial_peers(path) -> list[str]:
    return [a.text for a in ET.parse(path).getroot().findall(
        './/f:initialPeersList//f:address', NS)]


def _timings(path) -> list:
    """Periodic announcement, initial announcements' period, heartbeat (s, ns); the count of
    initial announcements."""
    root = ET.parse(path).getroot()
    initial = root.find('.//f:initialAnnouncements', NS)
    return [*((int(e.find('f:sec', NS).text), int(e.find('f:nanosec', NS).text))
              for e in (root.find('.//f:leaseAnnouncement', NS), initial.find('f:period', NS),
                        root.find('.//f:heartbeatPeriod', NS))),
            int(initial.find('f:count', NS).text)]


def test_the_profiles_set_what_their_comments_give():
    # Installed with the package, and what they set is what their comments say.
    for path in (middleware.PROFILE_PATH, middleware.LOCALHOST_PROFILE_PATH):
        assert _timings(path) == [(0, 250_000_000), (0, 50_000_000), (0, 100_000_000), 20], path
    # No transports in the general one: those are Fast DDS' and rmw's.
    root = ET.parse(middleware.PROFILE_PATH).getroot()
    assert root.find('.//f:userTransports', NS) is None
    assert root.find('.//f:useBuiltinTransports', NS) is None
    # LOCALHOST's pair, as rmw_fastrtps builds it, with the deeper shared-memory port.
    root = ET.parse(middleware.LOCALHOST_PROFILE_PATH).getroot()
    kinds = {d.find('f:type', NS).text: d for d in root.iter(f'{{{NS["f"]}}}transport_descriptor')}
    assert sorted(kinds) == ['SHM', 'UDPv4']
    assert kinds['SHM'].find('f:port_queue_capacity', NS).text == '8192'
    assert kinds['UDPv4'].find('f:interfaceWhiteList', NS) is None
    assert kinds['UDPv4'].find('f:maxInitialPeersRange', NS).text == '32'
    assert root.find('.//f:useBuiltinTransports', NS).text == 'false'
    assert root.find('.//f:metatrafficUnicastLocatorList/f:locator', NS) is not None
    assert _initial_peers(middleware.LOCALHOST_PROFILE_PATH) == ['127.0.0.1']


@pytest.mark.parametrize('profile_env', middleware.PROFILE_ENVS)
def test_an_xml_profile_of_the_users_stands(clean_env, profile_env):
    clean_env.setenv(profile_env, '/somewhere/profile.xml')
    assert middleware.choose_middleware() == {}
    assert os.environ[profile_env] == '/somewhere/profile.xml'


def test_a_profile_in_the_working_directory_is_the_users_too(clean_env, tmp_path):
    (tmp_path / middleware.CWD_PROFILE).write_text('<profiles/>')
    assert middleware.choose_middleware() == {}
    clean_env.setenv('SKIP_DEFAULT_XML_FILE', '1')      # Fast DDS ignores it then: so do we
    assert middleware.choose_middleware()[middleware.PROFILE_ENVS[0]] == str(
        middleware.PROFILE_PATH)


#: A participant that talks to itself, then says whether Fast DDS mapped a shared-memory segment
#: (its shared-memory transport maps its port segment when the participant is created) and how
#: deep its own ports are (a port file is 52 KB at Fast DDS' 512 samples, 206 KB at 8192; the
#: port 7000 every participant maps, of every domain, is whoever's made it first).
SHM_CHECK = """
import rclpy, os, re
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node('transport_check')
got = []
n.create_subscription(String, 'transport_check', got.append, 10)
p = n.create_publisher(String, 'transport_check', 10)
for _ in range(40):
    p.publish(String(data='x'))
    rclpy.spin_once(n, timeout_sec=0.05)
maps = open('/proc/self/maps').read()
shm = '/dev/shm/fastrtps' in maps
base = 7400 + 250 * int(os.environ['ROS_DOMAIN_ID'])     # this domain's ports, its own
ports = {f for f, n in re.findall(r'(/dev/shm/fastrtps_port(\\d+))$', maps, re.M)
         if base <= int(n) < base + 250}
deepest = max((os.path.getsize(f) for f in ports), default=0)
n.destroy_node(); rclpy.shutdown()
print('shm' if shm else 'no-shm', len(got) > 0, 'deep' if deepest > 150_000 else 'shallow')
"""


#: Outside the test sessions' domains (10-99), one per session.
CHECK_DOMAIN = str(200 + os.getpid() % 30)


def _stock_localhost_env() -> dict[str, str]:
    """A process as ROS starts it under LOCALHOST: no profile of the suite's."""
    env = {k: v for k, v in os.environ.items()
           if k not in (*middleware.PROFILE_ENVS, TRANSPORTS_ENV)}
    env.update({middleware.RANGE_ENV: 'LOCALHOST', 'SKIP_DEFAULT_XML_FILE': '1'})
    return env


@pytest.mark.parametrize('how, transports, expected', (
    ('suite', None, 'shm True deep'),      # as the tests, the demo and the benches run
    ('suite', 'UDPv4', 'shm True deep'),   # the suite's pair, as rmw's: the variable is moot
    ('stock', None, 'shm True shallow'),   # rmw's own pair: 512 samples
    ('udpv4', 'UDPv4', 'no-shm True shallow')))
def test_the_profile_loads_without_complaint_and_the_transports_are_what_the_docs_say(
        clean_env, how, transports, expected):
    """Fast DDS prints XML errors on stderr and falls back to its defaults silently otherwise;
    and the transports are the ones ewb_runtime.middleware describes (it once claimed UDPv4
    where rmw had chosen shared memory)."""
    from ewb_runtime.shm_ports import remove_stale_ports
    clean_env.setenv('ROS_DOMAIN_ID', CHECK_DOMAIN)
    clean_env.setenv(middleware.RANGE_ENV, 'LOCALHOST')
    if transports:
        clean_env.setenv(TRANSPORTS_ENV, transports)
    remove_stale_ports(int(CHECK_DOMAIN))      # a killed earlier run's ports are not this one's
    if how == 'stock':
        env = _stock_localhost_env()
    else:
        middleware.choose_middleware()
        env = dict(os.environ)
    if how == 'udpv4':
        # Loopback only (this machine's rules): the bench's UDPv4 comparison profile.
        xml = Path(__file__).resolve().parents[1] / 'bench' / 'fastdds_udpv4_loopback.xml'
        env.update({e: str(xml) for e in middleware.PROFILE_ENVS})
        env[middleware.RANGE_ENV] = 'SUBNET'
    r = subprocess.run([sys.executable, '-c', SHM_CHECK], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 0 and r.stdout.split() == expected.split(), (r.stdout, r.stderr)
    assert 'XML' not in r.stderr and 'rror' not in r.stderr, r.stderr


#: Publishes its name on pp_<name>, reads pp_<peer>, until it has 20 of the peer's or 20 s.
PING = """
import sys, time, rclpy
from std_msgs.msg import String
from rclpy.qos import QoSProfile, ReliabilityPolicy
me, peer = sys.argv[1], sys.argv[2]
rclpy.init()
n = rclpy.create_node('ping_' + me)
q = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
got = []
n.create_subscription(String, 'pp_' + peer, lambda m: got.append(m.data), q)
p = n.create_publisher(String, 'pp_' + me, q)
deadline = time.monotonic() + 20
while time.monotonic() < deadline and len(got) < 20:
    p.publish(String(data=me))
    rclpy.spin_once(n, timeout_sec=0.01)
for _ in range(50):                  # the peer may still need ours
    p.publish(String(data=me))
    rclpy.spin_once(n, timeout_sec=0.01)
print(len(got), set(got) == {peer})
"""


def _stock_and_suite_talk(clean_env) -> list[tuple[str, str, str]]:
    """A stock LOCALHOST process and a suite process in CHECK_DOMAIN ping each other;
    (name, stdout, stderr) of each."""
    clean_env.setenv('ROS_DOMAIN_ID', CHECK_DOMAIN)
    clean_env.setenv(middleware.RANGE_ENV, 'LOCALHOST')
    middleware.choose_middleware()
    stock = subprocess.Popen([sys.executable, '-c', PING, 'stock', 'suite'], text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             env=_stock_localhost_env())
    suite = subprocess.run([sys.executable, '-c', PING, 'suite', 'stock'], text=True,
                           capture_output=True, timeout=60, env=dict(os.environ))
    out, err = stock.communicate(timeout=60)
    return [('stock', out, err), ('suite', suite.stdout, suite.stderr)]


def test_a_stock_localhost_process_and_a_suite_process_talk_both_ways(clean_env):
    """The suite's LOCALHOST pair is rmw's with a deeper port: a process started as ROS starts
    it (a user's tool) and a suite process find each other and exchange data."""
    for name, text, errors in _stock_and_suite_talk(clean_env):
        count, right = text.split()
        assert int(count) >= 20 and right == 'True', (name, text, errors)


#: A participant that lists the port files it maps with their sizes, then waits for stdin.
PORTS = """
import json, os, re, sys, rclpy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node('ports_' + str(os.getpid()))
n.create_subscription(String, 'ports_check', lambda m: None, 10)
maps = open('/proc/self/maps').read()
files = sorted(set(re.findall(r'/dev/shm/fastrtps_port\\d+$', maps, re.M)))
print(json.dumps({f: os.path.getsize(f) for f in files}), flush=True)
sys.stdin.read()
"""


def test_stale_ports_are_removed_and_those_in_use_or_fast_ddss_own_kept(clean_env):
    """A port file that only writers opened outlives them with no lock file, and Fast DDS
    reopens it at its old depth (seen: a stock 512-sample port reused by the suite's
    participant); ewb_runtime.shm_ports removes such files when no process maps them, and
    nothing a live participant uses nor a dead reader's port (Fast DDS resets that itself)."""
    import shutil
    from ewb_runtime.shm_ports import SHM_DIR, domain_ports, remove_stale_ports
    domain = 150 + os.getpid() % 50           # the sessions' domains are 10-99
    clean_env.setenv('ROS_DOMAIN_ID', str(domain))
    remove_stale_ports(domain)
    ports = domain_ports(domain)
    live = subprocess.Popen([sys.executable, '-c', PORTS], text=True, env=_stock_localhost_env(),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        own = {f: size for f, size in json.loads(live.stdout.readline()).items()
               if ports.start <= int(f.rsplit('port', 1)[1]) < ports.stop}
        assert own and all(size < 60_000 for size in own.values()), own     # rmw's 512
        # A stale port as a killed writer leaves it: a whole port file, no lock file, unmapped.
        stale = SHM_DIR / f'fastrtps_port{ports.stop - 1}'
        shutil.copyfile(next(iter(own)), stale)
        # A dead reader's port: its lock file is there (Fast DDS resets such a port itself).
        reset = SHM_DIR / f'fastrtps_port{ports.stop - 3}'
        shutil.copyfile(next(iter(own)), reset)
        (SHM_DIR / f'{reset.name}_el').touch()
        try:
            assert remove_stale_ports(domain) == [ports.stop - 1]
            assert not stale.exists() and reset.exists()
            assert all(os.path.exists(f) for f in own)            # the live one's, untouched
        finally:
            for f in (stale, reset, SHM_DIR / f'{reset.name}_el'):
                f.unlink(missing_ok=True)
    finally:
        live.communicate('', timeout=30)


def _outgoing_rtps(stop, seen: list) -> None:
    """Count IPv4 UDP packets leaving on any interface but loopback to a port of this test's
    domain (its multicast discovery port among them), until ``stop`` is set."""
    import socket
    import struct
    base = 7400 + 250 * int(CHECK_DOMAIN)
    raw = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
    raw.settimeout(0.1)
    with raw:
        while not stop.is_set():
            try:
                pkt, addr = raw.recvfrom(65535)
            except TimeoutError:
                continue
            if addr[0] == 'lo' or addr[2] != socket.PACKET_OUTGOING or pkt[12:14] != b'\x08\x00':
                continue
            if pkt[23] == 17:
                port = struct.unpack('!H', pkt[36:38])[0]
                if base <= port < base + 250:
                    seen.append((addr[0], socket.inet_ntoa(pkt[30:34]), port))


def test_nothing_of_the_localhost_pair_leaves_the_host(clean_env):
    """LOCALHOST means this host: under SUBNET rmw adds the multicast group as an initial peer,
    and the suite's profile sent its announcements out on eth0 (21 packets in 4 s) until it
    ran under SYSTEM_DEFAULT. Watched on every interface but loopback while a suite process
    and a stock one talk."""
    import socket
    import threading
    try:
        socket.socket(socket.AF_PACKET, socket.SOCK_RAW).close()
    except PermissionError:
        pytest.skip('watching the interfaces needs CAP_NET_RAW')
    stop, seen = threading.Event(), []
    watch = threading.Thread(target=_outgoing_rtps, args=(stop, seen), daemon=True)
    watch.start()
    try:
        talked = dict((name, out + err) for name, out, err in _stock_and_suite_talk(clean_env))
    finally:
        stop.set()
        watch.join(5)
    assert talked['suite'].split()[1] == 'True', talked['suite']
    assert seen == []


def test_private_domains_are_handed_out_in_turn_skipping_held_ones(tmp_path, monkeypatch):
    # A test gets another id than the test before it in the same process: the ports a killed
    # node leaves in a domain are not met by the next test's participants.
    from ewb_testing import domains
    monkeypatch.setattr(domains, '_DIR', tmp_path)
    ids = range(201, 204)
    got = []
    for _ in range(4):
        with domains.private_domain(ids) as d:
            got.append(d)
    assert got[1:] == [ids[(ids.index(got[0]) + k) % 3] for k in (1, 2, 3)]
    with domains.private_domain(ids) as held:
        with domains.private_domain(ids) as other:
            assert other != held
    with pytest.raises(RuntimeError, match='201-203 is in use'):
        with domains.private_domain(ids), domains.private_domain(ids), \
                domains.private_domain(ids), domains.private_domain(ids):
            pass
