"""The reference bags in bags/ reach the paper-level results."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from ewb_sim.reproduce import PAPER_TABLE1
from ros_support import BIN

BAGS = Path(__file__).resolve().parents[1] / 'bags'
NAMES = sorted(p.name for p in BAGS.iterdir() if (p / 'metadata.yaml').is_file())


def test_every_scenario_has_a_bag_under_2_mb():
    expected = {f'severe_{ref}_mu{mu}' for ref in ('step', 'modified')
                for mu in ('0.2', '0.35', '0.6')} | {'severe_modified_sine_mu'}
    assert expected <= set(NAMES)
    for name in NAMES:
        assert sum(f.stat().st_size for f in (BAGS / name).iterdir()) < 2 * 1024 * 1024, name


@pytest.mark.parametrize('name', NAMES)
def test_reference_bag_metrics(name):
    r = subprocess.run([str(BIN / 'ewb-bag'), 'metrics', str(BAGS / name), '--json'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m['settling_time_s'] is not None and m['settling_time_s'] <= 0.25
    assert m['overshoot_pct'] <= 5.0 and not m['diverged']
    assert m['max_abs_voltage_V'] <= 12.0
    if 'sine' in name:
        assert m['mu_rms_error'] <= 0.025
        return
    mu = float(name.split('mu')[-1])
    column = 0 if '_step_' in name else 1
    err = abs(m['mu_error_final'])
    if mu == 0.35:
        assert err <= 1e-5
    else:
        assert err == pytest.approx(PAPER_TABLE1[mu][column], abs=2e-4)
