"""The nodes' transport choice (ewb_runtime.process.choose_transports), without ROS."""

from __future__ import annotations

import os

import pytest

from ewb_runtime import process


@pytest.fixture
def clean_env(monkeypatch):
    for name in (process.TRANSPORTS_ENV, *process._PROFILE_ENVS):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_udpv4_unless_the_user_chose(clean_env):
    assert process.choose_transports() == 'UDPv4'
    assert os.environ[process.TRANSPORTS_ENV] == 'UDPv4'


def test_the_users_choice_stands(clean_env):
    clean_env.setenv(process.TRANSPORTS_ENV, 'DEFAULT')
    assert process.choose_transports() is None
    assert os.environ[process.TRANSPORTS_ENV] == 'DEFAULT'


@pytest.mark.parametrize('profile_env', process._PROFILE_ENVS)
def test_an_xml_profile_stands(clean_env, profile_env):
    clean_env.setenv(profile_env, '/somewhere/profile.xml')
    assert process.choose_transports() is None
    assert process.TRANSPORTS_ENV not in os.environ
