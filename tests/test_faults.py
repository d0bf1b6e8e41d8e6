"""Every single fault, in simulated time: a lockstep run through the nodes (separate processes,
real DDS) equals the offline run of the same fault schedule at every step, and each fault's
figures are exact - the largest clamp force, when the release and each ERROR came, how many
samples were refused - the same on every run and every machine.

Each case states what the figures must be from the supervision's own rules (a timeout plus one
period, a hold then a ramp, nothing foreign acts), and the standing rule for all: no single
fault drives the clamp force above ``max_clamp_force_N``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ewb_controller.inputs import DemandPolicy
from ewb_plant.driver import DriverConfig
from ewb_plant.params import nominal_params
from ewb_testing import assert_same_figures, assert_same_run

pytestmark = pytest.mark.timeout(300)

LIMIT_N = nominal_params().max_clamp_force_N
DRIVER = DriverConfig()
POLICY = DemandPolicy()
ENCODER_TIMEOUT_S = 0.05           # the controller's default encoder_timeout_s
PERIOD_S = 1e-3
#: The self-locking wedge (mu_p 0.6 > tan 20 deg): unpowered, it runs away; 30 kN severe braking.
SCENARIO = ('--mu', '0.6', '--force', '30000', '--duration', '0.8')


def after(t_last_valid: float, timeout: float) -> float:
    """When a supervision with ``timeout`` acts on an input last valid at ``t_last_valid``: the
    first period past the timeout."""
    return t_last_valid + timeout + PERIOD_S


@dataclasses.dataclass(frozen=True)
class Case:
    fault: str
    #: Onsets the fault must cause: ``role:condition`` -> simulated time.
    onsets: dict[str, float]
    #: Counters it must leave: ``role.counter`` -> value.
    counts: dict[str, int] = dataclasses.field(default_factory=dict)
    #: The run equals the fault-free run (nothing the fault sent acted).
    harmless: bool = False
    scenario: tuple[str, ...] = SCENARIO


T, D = 0.3, 0.1                   # most faults: at 0.3 s (in the hold), for 0.1 s
CMD, ENC, DEM = DRIVER.command_timeout_s, ENCODER_TIMEOUT_S, POLICY.demand_timeout_s
CASES = {
    'controller killed in the ramp': Case(
        'kill:controller@0.1', {'plant:command': after(0.099, CMD)}),
    'controller killed in the hold': Case(
        'kill:controller@0.4', {'plant:command': after(0.399, CMD)}),
    'controller stopped in the ramp': Case(
        'stop:controller@0.1+0.2', {'plant:command': after(0.099, CMD)},
        # released at 0.110 s, back once commands flowed command_recovery_s from 0.3 s
        {'plant.failsafe_periods': round((0.3 + DRIVER.command_recovery_s - 0.110) / PERIOD_S),
         'plant.failsafe_entries': 1}),
    'controller stopped in the hold': Case(
        'stop:controller@0.4+0.2', {'plant:command': after(0.399, CMD)},
        {'plant.failsafe_periods': round((0.6 + DRIVER.command_recovery_s - 0.410) / PERIOD_S),
         'plant.failsafe_entries': 1}),
    'plant killed': Case(f'kill:plant@{T}', {'controller:encoder': after(T - PERIOD_S, ENC)}),
    'demand player killed': Case(f'kill:demand@{T}',
                                 {'controller:demand': after(T - PERIOD_S, DEM)}),
    'demand player stopped': Case(f'stop:demand@{T}+0.2',
                                  {'controller:demand': after(T - PERIOD_S, DEM)}),
    'rogue writer on the command, -12 V': Case(
        f'rogue-voltage:-12@{T}+0.2', {'plant:foreign': T}, {'plant.foreign_voltage': 200},
        harmless=True),
    "rogue writer spoofing the controller's name, 0 V": Case(
        f'rogue-voltage:0:spoof@{T}+0.2', {'plant:foreign': T}, {'plant.foreign_voltage': 200},
        harmless=True),
    'a second demand player': Case(
        f'rogue-demand:5000@{T}+0.2', {'controller:foreign_demand': T},
        {'controller.foreign_demand': 200}, harmless=True),
    'a second demand player under the same name': Case(
        f'rogue-demand:5000:spoof@{T}+0.2', {'controller:foreign_demand': T},
        {'controller.foreign_demand': 200}, harmless=True),
    'a second encoder writer (it says the wedge is released)': Case(
        f'rogue-encoder:0@{T}+0.2', {'controller:foreign_encoder': T},
        {'controller.foreign_encoder': 200}, harmless=True),
    "a second encoder writer under the plant's name": Case(
        f'rogue-encoder:0:spoof@{T}+0.2', {'controller:foreign_encoder': T},
        {'controller.foreign_encoder': 200}, harmless=True),
    'the controller lies +12 V on time': Case(f'lie:controller:12@{T}', {},
                                              {'controller.lied': 501}),
    'NaN encoder': Case(f'nan-encoder@{T}+{D}', {
        'plant:command': after(T - PERIOD_S, CMD),
        'controller:encoder': after(T - PERIOD_S, ENC)},
        {'controller.refused_encoder': 100, 'controller.declined': 100,
         'plant.declined': 100}),
    'stuck encoder (its last sample again)': Case(f'stale-stamp:encoder@{T}+{D}', {
        'plant:command': after(T - PERIOD_S, CMD),
        'controller:encoder': after(T - PERIOD_S, ENC)}, {'controller.refused_encoder': 100}),
    'encoder link cut': Case(f'drop:encoder@{T}+{D}', {
        'plant:command': after(T - PERIOD_S, CMD),
        'controller:encoder': after(T - PERIOD_S, ENC)}),
    'bad encoder stamps: 0, 1 ns, 1e6 s': Case(
        f'bad-stamp:encoder:0@{T};bad-stamp:encoder:1e-9@{T + 0.01};'
        f'bad-stamp:encoder:1e6@{T + 0.02}', {},
        {'controller.refused_encoder': 3, 'controller.declined': 3}, harmless=True),
    'bad demand stamps: 0, 1e6 s': Case(
        f'bad-stamp:demand:0@{T};bad-stamp:demand:1e6@{T + 0.01}', {},
        {'controller.refused_demand': 2}, harmless=True),
    'demands out of range (1e9 N)': Case(f'bad-demand:1e9@{T}+0.2',
                                         {'controller:demand': after(T - PERIOD_S, DEM)},
                                         {'controller.refused_demand': 200}),
    'negative demands': Case(f'bad-demand:-1@{T}+0.05', {}, {'controller.refused_demand': 50},
                             harmless=True),
    'stuck demand player': Case(f'stale-stamp:demand@{T}+0.2',
                                {'controller:demand': after(T - PERIOD_S, DEM)}),
    'demand link: 30 % loss, then a 0.3 s partition': Case(
        'loss:demand:30%@0.1+0.3;drop:demand@0.4+0.3',
        {'controller:demand': after(0.4 - PERIOD_S, DEM)}),
    'command link cut (the driver releases, then recovers)': Case(
        f'drop:command@{T}+{D}', {'plant:command': after(T - PERIOD_S, CMD)},
        {'plant.dropped_commands': 100}),
    '/clock jumps +3600 s': Case(f'clock-jump:+3600@{T}', {}, {'demand.clock_jumps': 2},
                                 harmless=True),
    'the plant (or the whole machine) stalls: invisible in simulated time': Case(
        f'stop:plant@{T}+0.2', {}, harmless=True),
}


@pytest.fixture(scope='module')
def fault_free(tmp_path_factory):
    """The fault-free offline run of the scenario, once."""
    from ewb_testing import offline
    return offline(tmp_path_factory.mktemp('nominal'), *SCENARIO).check()


@pytest.mark.parametrize('name', list(CASES))
def test_a_fault_in_lockstep_is_the_offline_fault_run(name, ewb_run, ewb_offline, fault_free,
                                                        report):
    case = CASES[name]
    args = (*case.scenario, '--fault', case.fault)
    ros = ewb_run(*args).check()
    off = ewb_offline(*args).check()
    # No wait of the lockstep run went on without its input (that path is the wall clock's).
    assert not ros.given_up_waits()
    # Step for step, and the same figures exactly.
    assert_same_run(ros, off)
    assert_same_figures(ros, off)
    fig = off.figures
    force = off.column('clamp_force_N')
    # The standing rule.
    assert np.max(force) <= LIMIT_N
    # What the supervision's rules say the fault causes: each onset at its instant (to the
    # nanosecond resolution of the stamps), and no other ERROR.
    got = fig['onsets_s']
    assert set(got) == set(case.onsets), got
    for key, t in case.onsets.items():
        assert math.isclose(got[key], t, abs_tol=1e-9), (key, got[key], t)
    for key, value in case.counts.items():
        role, counter = key.split('.')
        assert fig['counts'][role][counter] == value, (key, fig['counts'][role])
    if case.harmless:
        assert_same_run(off, fault_free)
    onsets = ', '.join(f'{k} +{1e3 * v:.0f} ms' for k, v in fig['after_first_fault_s'].items())
    report(f'{name}: max clamp force {np.max(force) / 1e3:.2f} kN; '
           f'{onsets or "no ERROR"} (after the fault, simulated time)')


def test_a_released_corner_releases(ewb_offline):
    """The release: from the fault the driver's angle target ramps to the released position over
    failsafe_release_s; at mu_p 0.6 the wedge would run away unpowered, the release loop holds
    it and brings the clamp force down to nothing."""
    off = ewb_offline(*SCENARIO, '--fault', 'kill:controller@0.4').check()
    t = off.column('t')
    force = off.column('clamp_force_N')
    start = after(0.399, CMD)
    end = start + DRIVER.failsafe_release_s
    during = (t >= start) & (t <= end)
    # The self-locking wedge pulls in while the angle loop takes over (a period with the
    # target at the angle of the fault): at most 1 % more than at the fault, then down along
    # the ramp, and released by its end.
    at_fault = force[during][0]
    assert at_fault > 25000.0
    assert np.max(force[during]) <= 1.01 * at_fault
    k = int(np.argmax(force[during]))
    assert np.all(np.diff(force[during][k + 1:]) <= 0.0)
    assert np.max(force[t > end + 0.05]) < 0.02 * 30000.0


def test_a_demand_gone_stale_is_held_then_ramped_to_the_safe_demand(ewb_offline):
    """The stale-demand policy on the demand the law tracked: the last valid demand for
    demand_hold_s past the timeout, then down at demand_ramp_N_per_s."""
    off = ewb_offline('--mu', '0.35', '--force', '20000', '--duration', '1.6', '--fault',
                      'kill:demand@0.3').check()
    t, demand = off.column('t'), off.column('demand_N')
    stale = after(0.299, DEM)
    ramp_from = stale + POLICY.demand_hold_s
    hold = (t >= stale) & (t < ramp_from)
    assert np.all(demand[hold] == 20000.0)
    for dt in (0.1, 0.5, 0.9):
        k = int(np.argmin(np.abs(t - (ramp_from + dt))))
        assert demand[k] == pytest.approx(20000.0 - POLICY.demand_ramp_N_per_s *
                                          (t[k] - ramp_from), abs=POLICY.demand_ramp_N_per_s *
                                          PERIOD_S)
    assert np.all(demand[t > ramp_from + 20000.0 / POLICY.demand_ramp_N_per_s + 0.01] == 0.0)
