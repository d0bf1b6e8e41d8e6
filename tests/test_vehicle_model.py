"""The car without its brakes' controllers: tyres, parameters, road, chassis and wheels, sensors.

Pure numpy; each check is against a formula the model must reproduce (the tyre curves, the
locked-wheel stop, the load transfer), or a property its integration must keep (no wheel turns
backwards, stable at 1 kHz down to standstill, the same run bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ewb_plant.params import ParameterError
from ewb_vehicle.params import GRAVITY_M_S2, load_vehicle_params, nominal_vehicle_params
from ewb_vehicle.road import Road
from ewb_vehicle.tyre import (BURCKHARDT, MAGIC_FORMULA, Burckhardt, MagicFormula, tyre_curve)
from ewb_vehicle.vehicle import ToothSensor, Vehicle

G = GRAVITY_M_S2
V0 = 100.0 / 3.6


@pytest.fixture(scope='module')
def car():
    return nominal_vehicle_params()


@pytest.fixture(scope='module')
def bare(car):
    """The car without drag and rolling resistance (the closed forms need them off)."""
    return car.replace(aero_drag=False, rolling_resistance=False)


# -- tyres --------------------------------------------------------------------------------------
@pytest.mark.parametrize('surface', [s for s, c in BURCKHARDT.items() if c[2] > 0])
def test_burckhardt_peak_is_at_its_formula(surface):
    c1, c2, c3 = BURCKHARDT[surface]
    curve = tyre_curve(surface)
    s_star = math.log(c1 * c2 / c3) / c2
    assert curve.peak_slip == pytest.approx(s_star, rel=1e-12)
    s = np.linspace(0.0, 1.0, 20001)
    numeric = s[np.argmax([curve.mu(x) for x in s])]
    assert abs(numeric - s_star) <= 5e-5          # the grid's spacing
    assert curve.mu_and_slope(s_star, 0.0)[1] == pytest.approx(0.0, abs=1e-12)
    assert curve.peak_mu() == pytest.approx(c1 * (1 - math.exp(-c2 * s_star)) - c3 * s_star)


def test_burckhardt_values_slope_and_speed_term():
    c1, c2, c3 = BURCKHARDT['dry_asphalt']
    curve = Burckhardt(c1, c2, c3, speed_term_s_m=0.03)
    mu, slope = curve.mu_and_slope(0.1, 20.0)
    assert mu == pytest.approx((c1 * (1 - math.exp(-c2 * 0.1)) - c3 * 0.1) * math.exp(-0.6),
                               rel=1e-14)
    h = 1e-6
    assert slope == pytest.approx((curve.mu(0.1 + h, 20.0) - curve.mu(0.1 - h, 20.0)) / (2 * h),
                                  rel=1e-7)
    # Odd in slip: a wheel faster than the road pulls the other way.
    assert curve.mu(-0.1, 20.0) == -mu
    # Ice: c3 = 0, the curve rises to s = 1.
    assert tyre_curve('ice').peak_slip == 1.0
    assert tyre_curve('ice').locked_mu() == pytest.approx(0.05 * (1 - math.exp(-306.39)))


@pytest.mark.parametrize('surface', list(MAGIC_FORMULA))
def test_magic_formula_peaks_at_d(surface):
    b, c, d, e = MAGIC_FORMULA[surface]
    curve = tyre_curve(surface, 'pacejka')
    assert isinstance(curve, MagicFormula)
    s_star = curve.peak_slip
    bs = b * s_star
    phi = bs - e * (bs - math.atan(bs))
    assert c * math.atan(phi) == pytest.approx(math.pi / 2, rel=1e-12)
    assert curve.peak_mu() == pytest.approx(d, rel=1e-12)
    s = np.linspace(0.0, 1.0, 20001)
    assert max(curve.mu(x) for x in s) <= d
    h = 1e-6
    x = 0.5 * s_star
    assert curve.mu_and_slope(x, 0.0)[1] == pytest.approx(
        (curve.mu(x + h) - curve.mu(x - h)) / (2 * h), rel=1e-6)


def test_unknown_surface_and_model_are_refused():
    with pytest.raises(ValueError, match="surface='dry_concrete': pacejka"):
        tyre_curve('dry_concrete', 'pacejka')
    with pytest.raises(ValueError, match="tyre='brush'"):
        tyre_curve('ice', 'brush')


# -- parameters and road -----------------------------------------------------------------------
def test_shipped_parameters_and_refusals(tmp_path, car):
    assert car.mass_kg == 1500.0 and car.brake_faces == 2
    assert car.static_front_share == pytest.approx(0.6)
    text = (tmp_path / 'x.yaml')
    good = {f: getattr(car, f) for f in car.__dataclass_fields__}
    import yaml
    text.write_text(yaml.safe_dump({**good, 'mass_kg': -3.0}))
    with pytest.raises(ParameterError, match=r'mass_kg=-3\.0: must lie in \(0'):
        load_vehicle_params(text)
    text.write_text(yaml.safe_dump({**good, 'tow_hitch': 1}))
    with pytest.raises(ParameterError, match='tow_hitch=1: .* unknown vehicle parameter'):
        load_vehicle_params(text)
    del good['wheelbase_m']
    text.write_text(yaml.safe_dump(good))
    with pytest.raises(ParameterError, match='wheelbase_m=None: .* missing'):
        load_vehicle_params(text)
    with pytest.raises(ParameterError, match='brake_faces=2.5: must be a whole number'):
        car.replace(brake_faces=2.5)
    with pytest.raises(ParameterError, match='cg_to_front_axle_m=3.0'):
        car.replace(cg_to_front_axle_m=3.0)


def test_road_sides_and_changes():
    road = Road.split('dry_asphalt', 'ice').with_change(30.0, 'snow', 'left') \
        .with_change(10.0, 'wet_asphalt')
    assert road.surface_at('left', 5.0) == 'dry_asphalt'
    assert road.surface_at('right', 5.0) == 'ice'
    assert road.surface_at('left', 10.0) == 'wet_asphalt'
    assert road.surface_at('right', 31.0) == 'wet_asphalt'
    assert road.surface_at('left', 31.0) == 'snow'
    assert road.changes('left') == (10.0, 30.0)
    with pytest.raises(ValueError, match="surface='mud'"):
        Road.uniform('mud')


def test_front_wheels_meet_a_change_a_wheelbase_before_the_rear(bare):
    road = Road.uniform('dry_asphalt').with_change(5.0, 'ice')
    veh = Vehicle(bare, road, 10.0)
    seen = {}
    while veh.travel_m < 5.0 + bare.wheelbase_m + 0.5:
        veh.step([0.0] * 4, 1e-3)
        for i in range(4):
            if veh.surface_under(i) == 'ice' and i not in seen:
                seen[i] = veh.travel_m
    assert seen[0] == pytest.approx(5.0, abs=0.011) and seen[1] == seen[0]
    assert seen[2] == pytest.approx(5.0 + bare.wheelbase_m, abs=0.011) and seen[3] == seen[2]


# -- chassis and wheels -------------------------------------------------------------------------
def _lock_stop(params, surface, torque=6000.0):
    # 5 ms steps: a locked wheel has no dynamics left, and ice takes 57 s to stop.
    veh = Vehicle(params, Road.uniform(surface), V0)
    lock = None
    while not veh.stopped:
        veh.step([torque] * 4, 5e-3)
        if lock is None and all(w == 0.0 for w in veh.wheel_speed_rad_s):
            lock = (veh.speed_m_s, veh.travel_m)
    return lock, veh.travel_m


@pytest.mark.parametrize('surface', list(BURCKHARDT))
def test_locked_wheels_stop_in_the_closed_form(bare, surface):
    (v_lock, x_lock), x_stop = _lock_stop(bare, surface)
    closed = v_lock ** 2 / (2.0 * tyre_curve(surface).locked_mu() * G)
    assert (x_stop - x_lock) == pytest.approx(closed, rel=0.01)
    # Measured: within 6e-5 of the closed form on every surface (the last 0.5 m/s, below
    # the slip's floor, is the rest); the 1 % bound is the acceptance.
    assert abs((x_stop - x_lock) / closed - 1.0) < 2e-4


@pytest.mark.parametrize('cg_height_m', [0.0, 0.3, 0.55, 0.7])
def test_all_four_locked_give_mu1_m_g_whatever_the_load_transfer(bare, cg_height_m):
    params = bare.replace(cg_height_m=cg_height_m)
    veh = Vehicle(params, Road.uniform('wet_asphalt'), V0)
    while not all(w == 0.0 for w in veh.wheel_speed_rad_s):
        veh.step([6000.0] * 4, 1e-3)
    f = veh.forces
    mu1 = tyre_curve('wet_asphalt').locked_mu(veh.speed_m_s)
    assert sum(f.tyre_force_N) == pytest.approx(mu1 * params.mass_kg * G, rel=1e-12)
    transfer = f.normal_load_N[0] - params.static_normal_load_N(0)
    assert transfer == pytest.approx(0.5 * params.mass_kg * mu1 * G * cg_height_m
                                     / params.wheelbase_m, rel=1e-9, abs=1e-9)


def test_brake_torque_never_turns_a_wheel_backwards(bare):
    veh = Vehicle(bare, Road.uniform('dry_asphalt'), 5.0)
    for _ in range(200):
        veh.step([1.0e5, 0.0, 1.0e5, 0.0], 1e-3)
        assert min(veh.wheel_speed_rad_s) >= 0.0
    assert veh.wheel_speed_rad_s[0] == 0.0 and veh.wheel_speed_rad_s[2] == 0.0
    assert veh.wheel_speed_rad_s[1] > 0.0
    # Released, the locked wheel spins up again on the tyre's torque.
    for _ in range(50):
        veh.step([0.0] * 4, 1e-3)
    assert veh.wheel_speed_rad_s[0] * bare.wheel_radius_m == pytest.approx(veh.speed_m_s,
                                                                            rel=0.02)
    with pytest.raises(ValueError, match=r'brake_torque_Nm\[rl\]=-1.0'):
        veh.step([0.0, 0.0, -1.0, 0.0], 1e-3)


def _rolling_stop(params):
    veh = Vehicle(params, Road.uniform('dry_asphalt'), 50.0 / 3.6)
    slips = []
    while not veh.stopped:
        veh.step([600.0, 600.0, 300.0, 300.0], 1e-3)
        slips.append(veh.forces.slip)
        assert all(math.isfinite(w) and w >= 0.0 for w in veh.wheel_speed_rad_s)
    return veh.travel_m, np.array(slips)


def test_a_1khz_stop_is_stable_to_standstill(bare):
    # At 1 m/s the wheel's own pole is F_z mu'(0) R^2 / (J v) ~ 1.8e4 1/s: an explicit 1 ms
    # Euler step (|pole h| ~ 18 > 2) would diverge. A moderate torque keeps the wheels rolling
    # at small slip all the way down; one and four sub-steps per 1 ms agree with sixteen.
    fine_travel, fine_slips = _rolling_stop(bare.replace(wheel_substeps=16))
    for substeps in (1, 4):
        travel, slips = _rolling_stop(bare.replace(wheel_substeps=substeps))
        assert slips.max() < 0.1      # never locked, never rang into lock
        assert travel == pytest.approx(fine_travel, rel=1e-3)    # measured 2.5e-4 at 1
        n = min(len(slips), len(fine_slips)) - 100      # the last 0.1 s: below the floor
        assert np.abs(slips[:n] - fine_slips[:n]).max() < 2e-3


def test_same_inputs_same_outputs_bit_for_bit(car):
    def run():
        veh = Vehicle(car.replace(sensor_teeth=48), Road.split('dry_asphalt', 'snow'), V0)
        rows = []
        for k in range(800):
            veh.step([1500.0 + 10.0 * (k % 50)] * 4, 1e-3)
            rows.append([veh.speed_m_s, veh.travel_m, *veh.wheel_speed_rad_s,
                         *veh.wheel_speed_measurement()])
        return np.array(rows)
    assert np.array_equal(run(), run())


def test_front_brake_needs_about_20_kN_at_1_2_g(car):
    # 1.2 g on dry asphalt: the front wheel load with the pitch transfer, the tyre force it
    # carries, the brake torque against it, and the clamp force at mu_p 0.35 (two faces).
    a = 1.2 * G
    fz = 0.5 * car.mass_kg * (G * car.cg_to_rear_axle_m + a * car.cg_height_m) \
        / car.wheelbase_m
    torque = 1.2 * fz * car.wheel_radius_m
    clamp = torque / (0.35 * car.brake_torque_per_force_m(0))
    assert 15e3 < clamp < 30e3          # 23.6 kN with the shipped car
    assert clamp < 41e3                 # the motor driver's over-force guard at mu_p 0.35


# -- wheel-speed sensors ------------------------------------------------------------------------
def test_tooth_sensor_reads_a_steady_wheel_and_a_stopping_one():
    sensor = ToothSensor(48, 0.005, 1e-6)
    w = 80.0
    sensor.reset(0.0, w)
    h = 2.5e-4
    angle = 0.0
    t = 0.0
    for _ in range(400):
        sensor.advance(t, h, angle, angle + w * h)
        angle += w * h
        t += h
    reading = sensor.read(t)
    assert reading == pytest.approx(w, rel=2e-3)        # timer ticks of 1 us
    # The wheel stops: the reading falls as the pitch over the time since the last edge.
    for k in range(1, 200):
        assert sensor.read(t + k * 1e-3) <= sensor.pitch_rad / (k * 1e-3) + 1e-12
    assert sensor.read(t + 0.2) < 1.0


def test_vehicle_reads_its_sensors_not_the_truth(car):
    veh = Vehicle(car.replace(sensor_teeth=48), Road.uniform('dry_asphalt'), V0)
    for _ in range(300):
        veh.step([900.0, 900.0, 300.0, 300.0], 1e-3)
    measured = np.array(veh.wheel_speed_measurement())
    truth = np.array(veh.wheel_speed_rad_s)
    assert not np.array_equal(measured, truth)
    assert np.allclose(measured, truth, rtol=0.02)
    exact = Vehicle(car, Road.uniform('dry_asphalt'), V0)
    assert exact.wheel_speed_measurement() == (V0 / car.wheel_radius_m,) * 4
