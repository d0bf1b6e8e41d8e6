"""``ewb-check --controller external[:NODE]``: the lockstep parts of the battery run against a
controller node the user started (tests/external_controller.py, plain rclpy), one
``ewb-bringup`` run per case, and score it exactly as the same law run offline as a plug-in;
the offline parts are skipped with a line saying so. The node serves run after run (it begins
afresh at each end-of-run marker), so the three paper scenarios here are three runs of one
node. ``--groups paper,sweep`` keeps it short: the other groups take the same path.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ewb_testing import NodeProcess, assert_same_run, bringup, offline
from test_external_controller import NODE, TWIN

pytestmark = pytest.mark.timeout(300)

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
#: The twin with the estimates the controller core of the supervised loop (the offline fault
#: runs) requires finite; the voltage is the same.
WITH_ESTIMATES = """

class ExternalPDEstimates(ExternalPD):
    def update(self, t_s, m, demand_N):
        out = super().update(t_s, m, demand_N)
        return ControlOutput(out.voltage_V, out.saturated, 0.35, math.nan, 0.0, 0.0, math.nan)
"""
#: Encoder silence on the plant's side: the launcher has no controller of its own to tell.
DROP = ('--force', '30000', '--mu', '0.35', '--duration', '1.2', '--fault',
        'drop:encoder@0.4+0.2')


def _check(args, groups, out, env):
    res = subprocess.run([str(BIN / 'ewb-check'), *args, '--groups', groups,
                          '--no-plots', '--out', str(out)], capture_output=True, text=True,
                         timeout=280, stdin=subprocess.DEVNULL, env=env)
    return res, json.loads((out / 'report.json').read_text()) if res.returncode < 2 else None


def test_an_external_node_is_scored_like_its_offline_twin(tmp_path, ewb_domain):
    twin_dir = tmp_path / 'twin'
    twin_dir.mkdir()
    (twin_dir / 'external_twin.py').write_text(textwrap.dedent(TWIN).lstrip() + WITH_ESTIMATES)
    env = {**os.environ, 'ROS_DOMAIN_ID': str(ewb_domain),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    node = NodeProcess('external', 'python', {}, tmp_path,
                       extra_env={'ROS_DOMAIN_ID': str(ewb_domain)}, argv0=str(NODE),
                       prefix=[sys.executable])
    try:
        ext, ext_doc = _check(['--controller', 'external:/my_controller'], 'paper,sweep',
                              tmp_path / 'ext', env)
        dropped = bringup(tmp_path / 'drop', '--controller', 'external:/my_controller', *DROP,
                          domain=ewb_domain)
    finally:
        code = node.stop()
    assert code == 0, node.log()[-2000:]
    # 1 s at 1 kHz, every sample of the three runs answered once by the one node; then the
    # 1.2 s run without the 200 samples of the silence.
    assert 'answered 4004 samples' in node.log()
    twin_env = {**env, 'PYTHONPATH': f'{twin_dir}{os.pathsep}{HERE}'}
    off = offline(tmp_path / 'drop_twin', '--controller', 'external_twin:ExternalPDEstimates',
                  *DROP, env=twin_env).check()
    assert dropped.check().given_up_waits() == []
    assert_same_run(dropped, off, ('demand_N', 'clamp_force_N', 'voltage_V', 'current_A'))
    assert dropped.onset('plant:command') == off.onset('plant:command') > 0.4
    twin, twin_doc = _check(['--controller', 'external_twin:ExternalPD'], 'paper',
                            tmp_path / 'twin_out', twin_env)
    assert twin_doc is not None and ext_doc is not None, ext.stderr + twin.stderr
    # The fixed PD misses the demand away from mu_c: it fails, the same criteria both ways.
    assert ext.returncode == twin.returncode == 1, ext.stderr
    a = {c['name']: c for c in ext_doc['criteria']}
    b = {c['name']: c for c in twin_doc['criteria']}
    assert set(a) == set(b) and len(a) == 15 and all(n.startswith('paper.') for n in a)
    for name, c in a.items():
        assert c['pass'] == b[name]['pass'], name
        if b[name]['figure'] is None:                 # never settled, both ways
            assert c['figure'] is None, name
        else:
            assert c['figure'] == pytest.approx(b[name]['figure'], rel=1e-9, abs=1e-9), name
        assert c['reference_figure'] == b[name]['reference_figure'], name
    failed = {n for n, c in a.items() if not c['pass']}
    assert 'paper.mu0.6.overshoot_pct' in failed and 'paper.mu0.35.overshoot_pct' not in failed
    # Each failure's command runs it again against the node, through the launcher.
    rerun = a['paper.mu0.6.overshoot_pct']['rerun']
    assert rerun.startswith('ewb-bringup --mode lockstep --lockstep-patience 3.0 '
                            '--controller external:/my_controller ')
    assert '--mu 0.6 ' in rerun and '--force 30000.0 ' in rerun
    # The offline part is not scored, and the report says so.
    line = 'robustness sweep (sweep.*): skipped, it runs offline'
    assert f'not scored: {line}' in ext.stdout
    assert any(s.startswith(line) for s in ext_doc['skipped'])
    assert line in (tmp_path / 'ext' / 'report.md').read_text()

