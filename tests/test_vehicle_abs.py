"""Distribution, vehicle-speed reference and the anti-lock laws: their rules in isolation, then
whole stops from 100 km/h with the corners in the loop (the acceptance of ``docs/vehicle.md``).

The stops run with drag and rolling resistance off, so that the ideal is the tyre's own limit
``v0^2 / (2 mu_peak g)`` and both resistances can only flatter the law if left on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ewb_plant.params import nominal_params
from ewb_vehicle.abs import (BrakeDistribution, DistributionConfig, PassThrough, Phase,
                             RuleBasedAbs, RuleConfig, SpeedEstimator, WheelSpeeds, make_abs)
from ewb_vehicle.abs import _RuleChannel
from ewb_vehicle.corners import CornerLaw, EwbCorner, IdealCorner
from ewb_vehicle.metrics import stop_metrics
from ewb_vehicle.params import GRAVITY_M_S2, nominal_vehicle_params
from ewb_vehicle.road import Road
from ewb_vehicle.run import PHASES, simulate_stop
from ewb_vehicle.spec import DEFAULT_PAD_MU, DEFAULT_SCREW_EFFICIENCY, EWB_SLEW_N_S
from ewb_vehicle.tyre import tyre_curve
from ewb_vehicle.vehicle import Vehicle

G = GRAVITY_M_S2
V0 = 100.0 / 3.6
PEDAL = 'step:30000'


@pytest.fixture(scope='module')
def bare():
    return nominal_vehicle_params().replace(aero_drag=False, rolling_resistance=False)


# -- distribution and reference -----------------------------------------------------------------
def test_distribution_follows_the_axle_loads(bare):
    static = BrakeDistribution(bare)
    front, fr, rear, rr = static.split(30000.0, 5.0)
    assert (front, fr) == (30000.0, 30000.0) and rear == rr
    h, lf, lr = bare.cg_height_m, bare.cg_to_front_axle_m, bare.cg_to_rear_axle_m
    # Brake forces (clamp force x r_eff, same pad mu) in the ratio of the axle loads at 0.8 g.
    assert rear * bare.brake_radius_rear_m / (front * bare.brake_radius_front_m) == \
        pytest.approx((lf - 0.8 * h) / (lr + 0.8 * h), rel=1e-12)
    load = BrakeDistribution(bare, DistributionConfig('load'))
    assert load.rear_ratio(1.0 * G) < load.rear_ratio(0.5 * G) == static.rear_ratio(0.0)
    assert load.rear_ratio(1.0 * G) * bare.brake_radius_rear_m / bare.brake_radius_front_m \
        == pytest.approx((lf - h) / (lr + h), rel=1e-12)
    with pytest.raises(ValueError, match="mode='ideal'"):
        DistributionConfig('ideal')


def test_speed_reference_follows_the_wheels_and_learns_the_deceleration(bare):
    est = SpeedEstimator(bare.wheel_radius_m)
    radius, dt, a = bare.wheel_radius_m, 1e-3, 6.0
    # The car decelerates at 6 m/s^2 with its wheels rolling: the reference is the wheels.
    for k in range(300):
        v = 25.0 - a * k * dt
        assert est.update(k * dt, [v / radius] * 4) == pytest.approx(v, abs=1e-12)
    assert est.deceleration_m_s2 == pytest.approx(a, rel=1e-3)
    # Every wheel drops away (lock): the reference extrapolates at (1 + margin) a_hat.
    v_lock, fall = est.speed_m_s, est.fall_rate_m_s2
    assert fall == pytest.approx(1.1 * a, rel=1e-3)
    for k in range(300, 320):
        est.update(k * dt, [0.5 * (25.0 - a * k * dt) / radius] * 4)
    assert not est.anchored
    assert est.speed_m_s == pytest.approx(v_lock - 20 * dt * fall, rel=1e-12)
    # Nothing meets it for long: a_hat grows towards the assumed bound, the reference falls.
    for k in range(320, 700):
        est.update(k * dt, [1.0] * 4)
    assert est.deceleration_m_s2 > 0.9 * est.config.max_deceleration_m_s2


def test_a_rule_cycle_goes_through_its_phases(bare):
    cfg = RuleConfig()
    per_accel = RuleBasedAbs(bare).force_per_accel(0)
    assert per_accel == pytest.approx(bare.wheel_inertia_front_kg_m2 / (
        bare.wheel_radius_m * 2 * 0.35 * bare.brake_radius_front_m))
    ch = _RuleChannel(per_accel)
    dt, slew = 1e-3, math.inf
    args = dict(cfg=cfg, dt=dt, pedal=20000.0, reference_decel=8.0, v_ref=20.0,
                slew_N_s=slew)
    assert ch.update(t_s=0.0, accel=-8.0, slip=0.05, **args) == 20000.0
    assert ch.phase is Phase.PEDAL
    # Decelerating 1.2 g beyond the reference at 9 % slip: a lock tendency, hold.
    assert ch.update(t_s=0.001, accel=-8.0 - 1.2 * G, slip=0.09, **args) == 20000.0
    assert ch.phase is Phase.HOLD
    # Past lambda_1: release by release_step at once.
    assert ch.update(t_s=0.002, accel=-30.0, slip=0.25, **args) == pytest.approx(15000.0)
    assert ch.phase is Phase.RELEASE
    # Still slipping and not turning back: ramp down at lock force / release_time.
    assert ch.update(t_s=0.003, accel=-30.0, slip=0.3, **args) == pytest.approx(
        15000.0 - dt * 20000.0 / cfg.release_time_s)
    # The wheel turns back up (at 5 m/s^2 with this force): hold low.
    low = ch.update(t_s=0.004, accel=5.0, slip=0.3, **args)
    assert ch.phase is Phase.HOLD_LOW
    # Recovered (below lambda_1, acceleration below +a): step back up towards what the
    # recovery showed the road carries, then ramp.
    up = ch.update(t_s=0.005, accel=2.0, slip=0.1, **args)
    assert ch.phase is Phase.REAPPLY
    road = low + 5.0 * per_accel
    assert ch.lock_force_N == pytest.approx(road)
    assert up == pytest.approx(low + cfg.reapply_step * (road - low))
    assert ch.update(t_s=0.006, accel=-8.0, slip=0.1, **args) == pytest.approx(
        up + dt * road / cfg.reapply_time_s)
    # The road turns to ice: a steep lock tendency, everything off at once.
    assert ch.update(t_s=0.007, accel=-60.0 * G, slip=0.3, **args) < up
    assert ch.update(t_s=0.008, accel=-60.0 * G, slip=0.6, **args) == 0.0
    # The wheel spins back up at 20 m/s^2 with no brake: the road carries 20 J/(R k_T) N,
    # and the rebuild aims at that rather than at the dry road's lock force.
    ch.update(t_s=0.009, accel=20.0, slip=0.6, **args)
    assert ch.phase is Phase.HOLD_LOW
    assert ch.road_force_N == pytest.approx(20.0 * per_accel)
    rebuilt = ch.update(t_s=0.010, accel=1.0, slip=0.05, **args)
    assert ch.phase is Phase.REAPPLY
    assert ch.lock_force_N == pytest.approx(20.0 * per_accel)
    assert rebuilt == pytest.approx(cfg.reapply_step * 20.0 * per_accel)


def test_pass_through_is_the_distribution(bare):
    law = PassThrough(bare)
    out = law.update(0.0, WheelSpeeds((80.0, 80.0, 80.0, 80.0)), 20000.0)
    assert out.clamp_force_demand_N == BrakeDistribution(bare).split(20000.0)
    assert out.phase == (Phase.PEDAL,) * 4


# -- stops --------------------------------------------------------------------------------------
def _corners(actuator, controller='asmc'):
    if actuator == 'ideal':
        return [IdealCorner(mu) for mu in DEFAULT_PAD_MU]
    return [EwbCorner(nominal_params(), mu, eta, CornerLaw(controller))
            for mu, eta in zip(DEFAULT_PAD_MU, DEFAULT_SCREW_EFFICIENCY)]


def _stop(params, road, abs_mode, actuator='ewb', controller='asmc', **kw):
    veh = Vehicle(params, road, V0)
    law = make_abs(abs_mode, params,
                   actuator_slew_N_s=EWB_SLEW_N_S if actuator == 'ewb' else math.inf)
    trace = simulate_stop(veh, _corners(actuator, controller), law, PEDAL, **kw)
    return trace, stop_metrics(trace)


_RUNS: dict = {}


def _cached(bare, surface, abs_mode, actuator='ewb', controller='asmc'):
    key = (surface, abs_mode, actuator, controller)
    if key not in _RUNS:
        _RUNS[key] = _stop(bare, Road.uniform(surface), abs_mode, actuator, controller)
    return _RUNS[key]


@pytest.mark.parametrize('abs_mode', ['rule', 'slip'])
@pytest.mark.parametrize('surface', ['dry_asphalt', 'wet_asphalt'])
def test_abs_on_asphalt_meets_the_acceptance_with_the_ewb(bare, surface, abs_mode):
    trace, m = _cached(bare, surface, abs_mode)
    peak = tyre_curve(surface).peak_mu()
    ideal = V0 ** 2 / (2.0 * peak * G)
    assert m['ideal_distance_m'] == pytest.approx(ideal, rel=1e-12)
    assert m['mfdd_m_s2'] >= 0.92 * peak * G
    assert m['stopping_distance_m'] <= 1.15 * ideal
    assert m['stopping_distance_m'] > ideal           # no law beats the tyre's peak
    assert m['longest_lock_s'] <= 0.1
    assert max(m['max_clamp_force_N'].values()) <= 60e3
    # The law cycles: some release happened at every corner.
    assert all((trace.phase[:, i] != PHASES.index(Phase.PEDAL)).any() for i in range(4))


@pytest.mark.parametrize('surface', ['dry_asphalt', 'wet_asphalt'])
def test_without_abs_every_wheel_locks_and_the_rest_is_the_closed_form(bare, surface):
    trace, m = _cached(bare, surface, 'off', 'ideal')
    v_lock = m['speed_all_locked_m_s']
    assert v_lock is not None and v_lock > 20.0
    mu1 = tyre_curve(surface).locked_mu()
    assert m['distance_after_all_locked_m'] == pytest.approx(v_lock ** 2 / (2 * mu1 * G),
                                                             rel=0.01)
    with_abs = _cached(bare, surface, 'rule', 'ideal')[1]
    assert with_abs['stopping_distance_m'] < 0.85 * m['stopping_distance_m']


def test_the_actuator_costs_metres(bare):
    """Same dry stop, rule-based ABS: the ideal actuator, the paper's adaptive SMC (step
    reference, time-optimal sliding law), the PI baseline. The ideal actuator has neither the
    EWB's ~0.1 s build-up nor its lag in each ABS cycle; the PI baseline's transients are
    slower than the time-optimal SMC's (docs/vehicle.md has the table)."""
    ideal = _cached(bare, 'dry_asphalt', 'rule', 'ideal')[1]['stopping_distance_m']
    asmc = _cached(bare, 'dry_asphalt', 'rule')[1]['stopping_distance_m']
    pi = _cached(bare, 'dry_asphalt', 'rule', 'ewb', 'pi')[1]['stopping_distance_m']
    assert ideal < asmc < pi
    assert asmc - ideal > 0.5 and pi - asmc > 0.5


# The EWB on ice is in the loop of the dry-to-ice stop below; on snow and ice alone the
# ideal actuator keeps the test set fast (each ice stop is 42 s long).
@pytest.mark.parametrize('surface,abs_mode', [('snow', 'rule'), ('snow', 'slip'),
                                              ('ice', 'slip')])
def test_snow_and_ice_stop_without_lock(bare, surface, abs_mode):
    _, m = _cached(bare, surface, abs_mode, 'ideal')
    assert m['longest_lock_s'] <= 0.1
    assert 1.0 < m['distance_to_ideal'] < 1.15


@pytest.mark.parametrize('abs_mode,actuator', [('rule', 'ewb'), ('slip', 'ideal')])
def test_split_mu_stops_without_lock_and_the_rear_goes_select_low(bare, abs_mode, actuator):
    trace, m = _stop(bare, Road.split('dry_asphalt', 'ice'), abs_mode, actuator)
    assert m['longest_lock_s'] <= 0.1
    assert np.array_equal(trace.demand_N[:, 2], trace.demand_N[:, 3])
    # The left (dry) front brakes harder: a yaw moment to the left, which the driver steers.
    assert m['yaw_moment_integral_N_m_s'] > 0.0
    assert trace.clamp_force_N[:, 0].mean() > 5.0 * trace.clamp_force_N[:, 1].mean()
    ideal_split = V0 ** 2 / (G * (tyre_curve('dry_asphalt').peak_mu()
                                  + tyre_curve('ice').peak_mu()))
    assert m['ideal_distance_m'] == pytest.approx(ideal_split, rel=1e-9)


DRY_TO_ICE = Road.uniform('dry_asphalt').with_change(15.0, 'ice')


@pytest.mark.parametrize('abs_mode', ['rule', 'slip'])
def test_dry_to_ice_mid_stop_without_lock(bare, abs_mode):
    trace, m = _stop(bare, DRY_TO_ICE, abs_mode, 'ideal')
    assert trace.stopped and m['longest_lock_s'] <= 0.1
    assert m['stopping_distance_m'] > m['ideal_distance_m']
    # On ice after the change (and above the law's cut-off speed), the law has found the new
    # road: the clamp forces stay near what ice carries (~0.7 kN at a front wheel).
    on_ice = (trace.travel_m > 15.0 + bare.wheelbase_m + 5.0) & (trace.speed_m_s > 1.0)
    assert on_ice.sum() > 10000 and trace.clamp_force_N[on_ice].max() < 3e3


@pytest.mark.parametrize('abs_mode', ['rule', 'slip'])
def test_the_ewb_through_a_dry_to_ice_change(bare, abs_mode):
    # The change and 2.3 s on ice with the EWB corners (the whole 45 s stop is a row of
    # docs/vehicle.md). The EWB's release from ~20 kN takes 70-95 ms at 12 V: most of the
    # front wheels' lock after the change is the actuator's.
    trace, m = _stop(bare, DRY_TO_ICE, abs_mode, max_time_s=3.0)
    assert trace.travel_m[-1] > 15.0 + bare.wheelbase_m + 20.0
    assert m['longest_lock_s'] <= 0.1
    on_ice = trace.travel_m > 15.0 + bare.wheelbase_m + 5.0
    assert trace.clamp_force_N[on_ice].max() < 3e3


@pytest.mark.parametrize('abs_mode', ['rule', 'slip'])
def test_a_toothed_sensor_keeps_the_abs_working(bare, abs_mode):
    params = bare.replace(sensor_teeth=48)
    _, m = _stop(params, Road.uniform('dry_asphalt'), abs_mode, 'ideal')
    assert m['longest_lock_s'] <= 0.1
    assert m['distance_to_ideal'] <= 1.15


def test_a_stop_is_the_same_bit_for_bit(bare):
    a = _stop(bare, Road.uniform('wet_asphalt'), 'rule', max_time_s=0.4)[0]
    b = _stop(bare, Road.uniform('wet_asphalt'), 'rule', max_time_s=0.4)[0]
    for field in ('speed_m_s', 'wheel_speed_rad_s', 'demand_N', 'clamp_force_N', 'phase'):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_the_first_period_gets_the_pedal_only_demand(bare):
    trace, _ = _stop(bare, Road.uniform('dry_asphalt'), 'rule', 'ideal', max_time_s=0.01)
    split = BrakeDistribution(bare).split(30000.0)
    assert tuple(trace.demand_N[0]) == split
    # The ideal corner: the clamp force is the demand one period later.
    assert np.array_equal(trace.clamp_force_N[1:], trace.demand_N[:-1])
    assert np.array_equal(trace.clamp_force_N[0], np.zeros(4))


def test_laws_refuse_bad_settings(bare):
    with pytest.raises(ValueError, match="abs='esp'"):
        make_abs('esp', bare)
    with pytest.raises(ValueError, match='release_step=1.5'):
        RuleConfig(release_step=1.5)
    with pytest.raises(ValueError, match='actuator_slew_N_s=0.0'):
        RuleBasedAbs(bare, actuator_slew_N_s=0.0)
    with pytest.raises(ValueError, match=r'wheel_speed_rad_s=\(nan'):
        RuleBasedAbs(bare).update(0.0, WheelSpeeds((math.nan, 1.0, 1.0, 1.0)), 1.0)
