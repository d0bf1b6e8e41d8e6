"""Shared fixtures. Core tests need no ROS; ROS tests live in test_ros_*.py."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

from ewb_plant.params import EWBParams, nominal_params

BIN = Path(sys.executable).parent


@pytest.fixture(autouse=True)
def reap_leftover_nodes():
    """After each test, kill what it left on this session's domain.

    The test that leaked has already failed on its own orphan check; without this its nodes
    would keep publishing and fail every later test on the same domain as well.
    """
    yield
    from ros_support import ros_processes_of_this_session
    for pid in ros_processes_of_this_session():
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.fixture(scope='session')
def params() -> EWBParams:
    return nominal_params()


@pytest.fixture(scope='session')
def bin_dir() -> Path:
    """Directory of the venv's console scripts (ewb-sim, ewb-plant, ...)."""
    return BIN


def pytest_configure(config):
    """Isolate DDS: one domain per test session, discovery on this host only (docs/design.md
    section 6).

    Set before anything imports rclpy, so the test process and every node it spawns share it.
    """
    if 'ROS_DOMAIN_ID' not in os.environ or os.environ.get('EWB_TEST_KEEP_DOMAIN') != '1':
        os.environ['ROS_DOMAIN_ID'] = str(10 + os.getpid() % 90)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    # The middleware settings the nodes choose (ewb_runtime.middleware), for the test's own
    # participant too: with Fast DDS' default announcement period the probe matched a node's
    # writers 3 s late in 3 of 3 runs; with the suite's profile a late participant is found
    # within 0.25 s.
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()
    config.ewb_reports = []


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Measured figures the tests report (e.g. late periods in realtime mode)."""
    reports = getattr(config, 'ewb_reports', [])
    if reports:
        terminalreporter.section('EWB measurements')
        for line in reports:
            terminalreporter.write_line(line)


@pytest.fixture
def report(request):
    """Append a line to the end-of-session 'EWB measurements' section."""
    return request.config.ewb_reports.append


@pytest.fixture(scope='session')
def ros():
    """rclpy initialised once in the test process (the probe's side of the DDS domain)."""
    import rclpy
    rclpy.init()
    yield
    rclpy.try_shutdown()
