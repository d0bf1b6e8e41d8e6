"""Shared fixtures. Core tests need no ROS; ROS tests live in test_ros_*.py."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from ewb_plant.params import EWBParams, nominal_params

BIN = Path(sys.executable).parent


@pytest.fixture(scope='session')
def params() -> EWBParams:
    return nominal_params()


@pytest.fixture(scope='session')
def bin_dir() -> Path:
    """Directory of the venv's console scripts (ewb-sim, ewb-plant, ...)."""
    return BIN
