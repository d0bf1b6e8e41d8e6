"""The middleware settings every EWB process starts with (ewb_runtime.middleware)."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from ewb_runtime import middleware

TRANSPORTS_ENV = 'FASTDDS_BUILTIN_TRANSPORTS'


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    for name in (TRANSPORTS_ENV, *middleware.PROFILE_ENVS, 'SKIP_DEFAULT_XML_FILE'):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)          # no DEFAULT_FASTRTPS_PROFILES.xml of the checkout's
    return monkeypatch


def test_the_suites_profile_and_the_transports_left_alone(clean_env):
    chosen = middleware.choose_middleware()
    for env in middleware.PROFILE_ENVS:
        assert os.environ[env] == str(middleware.PROFILE_PATH) == chosen[env]
    assert TRANSPORTS_ENV not in os.environ
    clean_env.setenv(TRANSPORTS_ENV, 'UDPv4')          # the user's choice stands
    middleware.choose_middleware()
    assert os.environ[TRANSPORTS_ENV] == 'UDPv4'


NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_the_profile_sets_the_timings_its_comment_gives():
    # Installed with the package, and what it sets is what its comment says.
    root = ET.parse(middleware.PROFILE_PATH).getroot()
    lease = root.find('.//f:leaseAnnouncement', NS)
    heartbeat = root.find('.//f:heartbeatPeriod', NS)
    assert [(int(e.find('f:sec', NS).text), int(e.find('f:nanosec', NS).text))
            for e in (lease, heartbeat)] == [(0, 250_000_000), (0, 100_000_000)]
    # No transports: those are Fast DDS' and rmw's (the module docstring says why).
    assert root.find('.//f:userTransports', NS) is None
    assert root.find('.//f:useBuiltinTransports', NS) is None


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
#: (its shared-memory transport maps its port segment when the participant is created).
SHM_CHECK = """
import rclpy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node('transport_check')
got = []
n.create_subscription(String, 'transport_check', got.append, 10)
p = n.create_publisher(String, 'transport_check', 10)
for _ in range(40):
    p.publish(String(data='x'))
    rclpy.spin_once(n, timeout_sec=0.05)
shm = '/dev/shm/fastrtps' in open('/proc/self/maps').read()
n.destroy_node(); rclpy.shutdown()
print('shm' if shm else 'no-shm', len(got) > 0)
"""


@pytest.mark.parametrize('range_, transports, expected', (
    ('LOCALHOST', None, 'shm'),          # as the tests, the demo and the benches run
    ('LOCALHOST', 'UDPv4', 'shm'),       # rmw replaces the transports: the variable is moot
    ('SUBNET', 'UDPv4', 'no-shm')))      # (here it is not)
def test_the_profile_loads_without_complaint_and_the_transports_are_what_the_docs_say(
        clean_env, range_, transports, expected):
    """Fast DDS prints XML errors on stderr and falls back to its defaults silently otherwise;
    and the transports are the ones ewb_runtime.middleware describes (it once claimed UDPv4
    where rmw had chosen shared memory)."""
    if transports:
        clean_env.setenv(TRANSPORTS_ENV, transports)
    middleware.choose_middleware()
    env = dict(os.environ, ROS_DOMAIN_ID='97', ROS_AUTOMATIC_DISCOVERY_RANGE=range_)
    if range_ == 'SUBNET':
        # Loopback only (this machine's rules): the bench's UDPv4 comparison profile.
        from pathlib import Path
        xml = Path(__file__).resolve().parents[1] / 'bench' / 'fastdds_udpv4_loopback.xml'
        env.update({e: str(xml) for e in middleware.PROFILE_ENVS})
    r = subprocess.run([sys.executable, '-c', SHM_CHECK], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 0 and r.stdout.split() == [expected, 'True'], (r.stdout, r.stderr)
    assert 'XML' not in r.stderr and 'rror' not in r.stderr, r.stderr
