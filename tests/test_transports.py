"""The middleware settings every EWB process starts with (ewb_runtime.middleware), no ROS."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from ewb_runtime import middleware


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    for name in (middleware.TRANSPORTS_ENV, *middleware.PROFILE_ENVS, 'SKIP_DEFAULT_XML_FILE'):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)          # no DEFAULT_FASTRTPS_PROFILES.xml of the checkout's
    return monkeypatch


def test_udpv4_and_the_suites_profile_unless_the_user_chose(clean_env):
    chosen = middleware.choose_middleware()
    assert os.environ[middleware.TRANSPORTS_ENV] == 'UDPv4'
    for env in middleware.PROFILE_ENVS:
        assert os.environ[env] == str(middleware.PROFILE_PATH) == chosen[env]
    # Installed with the package, and what it sets is what its comment says.
    root = ET.parse(middleware.PROFILE_PATH).getroot()
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    lease = root.find('.//f:leaseAnnouncement', ns)
    heartbeat = root.find('.//f:heartbeatPeriod', ns)
    assert (int(lease.find('f:sec', ns).text), int(lease.find('f:nanosec', ns).text)) == (
        0, 250_000_000)
    assert (int(heartbeat.find('f:sec', ns).text), int(heartbeat.find('f:nanosec', ns).text)) == (
        0, 100_000_000)


def test_the_users_transports_stand_with_the_suites_profile(clean_env):
    clean_env.setenv(middleware.TRANSPORTS_ENV, 'DEFAULT')
    middleware.choose_middleware()
    assert os.environ[middleware.TRANSPORTS_ENV] == 'DEFAULT'
    assert os.environ[middleware.PROFILE_ENVS[0]] == str(middleware.PROFILE_PATH)


@pytest.mark.parametrize('profile_env', middleware.PROFILE_ENVS)
def test_an_xml_profile_of_the_users_stands(clean_env, profile_env):
    clean_env.setenv(profile_env, '/somewhere/profile.xml')
    assert middleware.choose_middleware() == {}
    assert middleware.TRANSPORTS_ENV not in os.environ
    assert os.environ[profile_env] == '/somewhere/profile.xml'


def test_a_profile_in_the_working_directory_is_the_users_too(clean_env, tmp_path):
    (tmp_path / middleware.CWD_PROFILE).write_text('<profiles/>')
    assert middleware.choose_middleware() == {}
    assert middleware.TRANSPORTS_ENV not in os.environ
    clean_env.setenv('SKIP_DEFAULT_XML_FILE', '1')      # Fast DDS ignores it then: so do we
    assert middleware.choose_middleware()[middleware.TRANSPORTS_ENV] == 'UDPv4'


def test_fast_dds_loads_the_profile_without_complaint(clean_env, tmp_path):
    """A participant created with the profile: Fast DDS prints XML errors on stderr and falls
    back to its defaults silently otherwise."""
    middleware.choose_middleware()
    code = ('import rclpy; rclpy.init(); n = rclpy.create_node("profile_check"); '
            'n.destroy_node(); rclpy.shutdown(); print("ok")')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=60, env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    assert r.returncode == 0 and r.stdout.strip() == 'ok', r.stderr
    assert 'XML' not in r.stderr and 'rror' not in r.stderr, r.stderr
