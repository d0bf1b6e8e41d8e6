"""Brake-force distribution and anti-lock laws, stepped as the suite's laws are.

Every law here has the stepped shape ``update(t_s, measurement, pedal_N) -> AbsOutput`` and
``reset()``, and never reads a clock. What it reads is :class:`WheelSpeeds` (the four sensor
readings) and the pedal; the vehicle's true speed is not among its inputs.

Pedal unit: the pedal asks for the *front* clamp force in newtons (``step:30000`` asks for
30 kN at each front corner); the distribution stage gives the rear its share.

* :class:`BrakeDistribution` - front/rear split of the pedal: a static ratio, or a
  load-dependent one from the estimated deceleration (the ideal distribution of the axle
  loads, docs/vehicle.md);
* :class:`SpeedEstimator` - the vehicle-speed reference from the wheel speeds alone: the
  fastest wheel, falling no faster than a deceleration learnt from the wheels' own recoveries
  (bounded by an assumed maximum);
* :class:`PassThrough` (``--abs off``), :class:`RuleBasedAbs` (``rule``: phase-plane rules on
  wheel deceleration and slip with clamp-force hold/decrease/increase phases) and
  :class:`SlipControlAbs` (``slip``: a PI on the estimated slip with a slip-rate lead,
  gain-scheduled on speed). Both anti-lock laws run the rear axle select-low: one channel
  for both rear wheels, driven by the worse of the two.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math
from typing import Protocol, Sequence

from ewb_vehicle.params import GRAVITY_M_S2, VehicleParams

__all__ = ['WheelSpeeds', 'AbsOutput', 'AbsLaw', 'DistributionConfig', 'BrakeDistribution',
           'EstimatorConfig', 'SpeedEstimator', 'RuleConfig', 'SlipConfig', 'PassThrough',
           'RuleBasedAbs', 'SlipControlAbs', 'Phase', 'ABS_MODES', 'make_abs']

#: ``--abs`` choices.
ABS_MODES = ('off', 'rule', 'slip')
#: The anti-lock channels: each front wheel alone, the rear axle select-low.
CHANNELS = ((0,), (1,), (2, 3))
#: The corners' design pad friction mu_c (the EWB parameter file's pad_mu_nominal): what the
#: laws assume turns a clamp force into a brake torque.
DESIGN_PAD_MU = 0.35


@dataclasses.dataclass(frozen=True)
class WheelSpeeds:
    """The wheel-speed sensors' readings (fl, fr, rl, rr), rad/s."""

    wheel_speed_rad_s: tuple[float, float, float, float]


class Phase(enum.Enum):
    PEDAL = 'pedal'           #: the distributed pedal demand passes through
    HOLD = 'hold'             #: the force is held (a lock tendency began)
    RELEASE = 'release'       #: the force decreases
    HOLD_LOW = 'hold_low'     #: the force is held low while the wheel recovers
    REAPPLY = 'reapply'       #: the force increases again
    SLIP = 'slip'             #: the slip controller sets the force
    PROBE = 'probe'           #: the rear axle is eased off so a wheel meets the vehicle speed


@dataclasses.dataclass(frozen=True)
class AbsOutput:
    """Per-corner clamp-force demands and what the law saw (SI units)."""

    clamp_force_demand_N: tuple[float, float, float, float]
    vehicle_speed_hat_m_s: float
    deceleration_hat_m_s2: float
    slip_hat: tuple[float, float, float, float]
    phase: tuple[Phase, Phase, Phase, Phase]


class AbsLaw(Protocol):
    name: str

    def reset(self) -> None: ...

    def update(self, t_s: float, measurement: WheelSpeeds, pedal_N: float) -> AbsOutput: ...

    def pedal_only(self, pedal_N: float) -> tuple[float, float, float, float]:
        """The distributed pedal demand before any modulation (the first period's demand)."""
        ...


def _check_positive(cfg: object, names: Sequence[str]) -> None:
    for name in names:
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f'{name}={value!r}: must be a finite number > 0')


# -- distribution -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class DistributionConfig:
    """Front/rear split of the pedal.

    Parameters
    ----------
    mode : str
        ``static``: the ideal ratio at ``design_deceleration_g``, fixed; ``load``: the ideal
        ratio at the estimated deceleration, never that of less than
        ``design_deceleration_g`` (a fresh application would over-brake the rear).
    design_deceleration_g : float
        Deceleration (in g) at which the static split is ideal; above it the rear tends to
        lock first, which the anti-lock law then handles.
    """

    mode: str = 'static'
    design_deceleration_g: float = 0.8

    def __post_init__(self) -> None:
        if self.mode not in ('static', 'load'):
            raise ValueError(f'distribution mode={self.mode!r}: expected static or load')
        if not (math.isfinite(self.design_deceleration_g)
                and 0.0 <= self.design_deceleration_g <= 1.5):
            raise ValueError(f'design_deceleration_g={self.design_deceleration_g!r}: must lie '
                             'in [0, 1.5]')


class BrakeDistribution:
    """Pedal (front clamp force, N) to four clamp-force demands.

    The ideal split brakes both axles at the same friction use: F_x,r / F_x,f = F_z,r / F_z,f
    = (l_f - z h) / (l_r + z h) at the deceleration z g. Both axles' brakes share the design pad
    friction, so the clamp-force ratio is that times r_eff,f / r_eff,r.
    """

    def __init__(self, params: VehicleParams, config: DistributionConfig | None = None) -> None:
        self.params = params
        self.config = DistributionConfig() if config is None else config

    def rear_ratio(self, deceleration_m_s2: float) -> float:
        """Rear clamp force per front clamp force at a deceleration (m/s^2, >= 0)."""
        p, cfg = self.params, self.config
        z = cfg.design_deceleration_g
        if cfg.mode == 'load':
            z = min(max(deceleration_m_s2 / GRAVITY_M_S2, z), 1.2)
        h = p.cg_height_m
        load = (p.cg_to_front_axle_m - z * h) / (p.cg_to_rear_axle_m + z * h)
        return load * p.brake_radius_front_m / p.brake_radius_rear_m

    def split(self, pedal_N: float, deceleration_m_s2: float = 0.0
              ) -> tuple[float, float, float, float]:
        front = max(float(pedal_N), 0.0)
        rear = front * self.rear_ratio(deceleration_m_s2)
        return front, front, rear, rear


# -- vehicle-speed reference ----------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    """Vehicle-speed reference from the wheel speeds (see :class:`SpeedEstimator`).

    Parameters
    ----------
    max_deceleration_m_s2 : float
        The assumed bound: no car here decelerates faster.
    min_deceleration_m_s2 : float
        The reference falls at least this fast while no wheel meets it.
    margin : float
        The reference falls this fraction faster than the learnt deceleration, so that it
        errs low (the next recovering wheel lifts it) rather than high.
    max_acceleration_m_s2 : float
        The reference rises at most this fast (a bound against sensor noise).
    anchor_interval_s : float
        The deceleration is learnt over spans of at least this length.
    learning_gain : float
        Share of each new span's deceleration taken into the estimate, (0, 1].
    """

    max_deceleration_m_s2: float = 1.3 * GRAVITY_M_S2
    min_deceleration_m_s2: float = 0.3
    margin: float = 0.1
    max_acceleration_m_s2: float = 2.0 * GRAVITY_M_S2
    anchor_interval_s: float = 0.02
    learning_gain: float = 0.5

    def __post_init__(self) -> None:
        _check_positive(self, ('max_deceleration_m_s2', 'min_deceleration_m_s2',
                               'max_acceleration_m_s2', 'anchor_interval_s', 'learning_gain'))
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise ValueError(f'margin={self.margin!r}: must be >= 0')
        if self.learning_gain > 1.0:
            raise ValueError(f'learning_gain={self.learning_gain!r}: must lie in (0, 1]')
        if self.min_deceleration_m_s2 > self.max_deceleration_m_s2:
            raise ValueError(f'min_deceleration_m_s2={self.min_deceleration_m_s2!r}: above '
                             f'max_deceleration_m_s2={self.max_deceleration_m_s2!r}')


class SpeedEstimator:
    """v_ref from the wheel speeds only.

    v_ref follows the fastest wheel's peripheral speed while that wheel stays within the
    reference's fall bound (the wheel is *anchored*: it rolls near the vehicle's speed); when
    every wheel slips away faster, v_ref extrapolates at ``(1 + margin) a_hat``.

    ``a_hat`` is learnt from anchored stretches in which v_ref only fell: its fall over each
    span of at least ``anchor_interval_s``. A rise (a wheel recovering onto a reference that
    had fallen too far) ends a span unmeasured, since it says more about the extrapolation than
    about the car. While no wheel meets the reference for longer than ``anchor_interval_s``,
    ``a_hat`` grows towards the assumed bound: a reference that no wheel reaches is probably
    above the car, and must come down to the wheels rather than leave them under-braked.
    """

    def __init__(self, wheel_radius_m: float, config: EstimatorConfig | None = None) -> None:
        self.wheel_radius_m = wheel_radius_m
        self.config = EstimatorConfig() if config is None else config
        self.reset()

    def reset(self) -> None:
        self.speed_m_s = math.nan
        self.deceleration_m_s2 = self.config.max_deceleration_m_s2
        self.anchored = False
        self.last_anchor_s = -math.inf
        self._t_prev = math.nan
        self._span: tuple[float, float] = (math.nan, math.nan)

    @property
    def fall_rate_m_s2(self) -> float:
        cfg = self.config
        return min(max((1.0 + cfg.margin) * self.deceleration_m_s2, cfg.min_deceleration_m_s2),
                   cfg.max_deceleration_m_s2)

    def update(self, t_s: float, wheel_speed_rad_s: Sequence[float]) -> float:
        cfg = self.config
        fastest = max(wheel_speed_rad_s) * self.wheel_radius_m
        if math.isnan(self.speed_m_s):
            self.speed_m_s, self._t_prev = fastest, t_s
            self._span = (t_s, fastest)
            self.anchored, self.last_anchor_s = True, t_s
            return fastest
        dt = max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        low = self.speed_m_s - self.fall_rate_m_s2 * dt
        self.anchored = fastest >= low
        if not self.anchored:
            self.speed_m_s = max(low, 0.0)
            unmet = t_s - self.last_anchor_s - cfg.anchor_interval_s
            if unmet > 0.0:
                self.deceleration_m_s2 += min(dt / cfg.anchor_interval_s, 1.0) * \
                    cfg.learning_gain * (cfg.max_deceleration_m_s2 - self.deceleration_m_s2)
            self._span = (math.nan, math.nan)
            return self.speed_m_s
        previous = self.speed_m_s
        self.speed_m_s = min(fastest, previous + cfg.max_acceleration_m_s2 * dt)
        self.last_anchor_s = t_s
        t0, v0 = self._span
        if self.speed_m_s > previous or math.isnan(t0):
            self._span = (t_s, self.speed_m_s)
        elif t_s - t0 >= cfg.anchor_interval_s:
            measured = min((v0 - self.speed_m_s) / (t_s - t0), cfg.max_deceleration_m_s2)
            self.deceleration_m_s2 += cfg.learning_gain * (measured - self.deceleration_m_s2)
            self._span = (t_s, self.speed_m_s)
        return self.speed_m_s


# -- the laws -----------------------------------------------------------------------------------
class _WheelObserver:
    """Circumferential speed and acceleration of each wheel from its readings: the speed
    difference over ``accel_window_s`` (at least one period)."""

    def __init__(self, wheel_radius_m: float, accel_window_s: float) -> None:
        self.radius = wheel_radius_m
        self.window_s = accel_window_s
        self.reset()

    def reset(self) -> None:
        self._history: collections.deque[tuple[float, list[float]]] = collections.deque()
        self.accel_m_s2 = [0.0, 0.0, 0.0, 0.0]

    def update(self, t_s: float, wheel_speed_rad_s: Sequence[float]) -> list[float]:
        r = self.radius
        speed = [w * r for w in wheel_speed_rad_s]
        hist = self._history
        hist.append((t_s, speed))
        while len(hist) > 2 and t_s - hist[1][0] >= self.window_s:
            hist.popleft()
        t0, old = hist[0]
        if t_s > t0:
            span = t_s - t0
            self.accel_m_s2 = [(a - b) / span for a, b in zip(speed, old)]
        return speed


def follow(model_N: float, demand_N: float, step_N: float) -> float:
    """The law's model of its brake one period on: towards the demand by at most
    ``step_N`` (the actuator's slew times the period; inf: the ideal actuator)."""
    if step_N < math.inf:
        return model_N + min(max(demand_N - model_N, -step_N), step_N)
    return demand_N


class _LawBase:
    """What every law shares: distribution, speed reference, wheel observer, output."""

    name = 'base'

    def __init__(self, params: VehicleParams, distribution: DistributionConfig | None,
                 estimator: EstimatorConfig | None, accel_window_s: float,
                 actuator_slew_N_s: float = math.inf,
                 design_pad_mu: float = DESIGN_PAD_MU) -> None:
        if not actuator_slew_N_s > 0.0:
            raise ValueError(f'actuator_slew_N_s={actuator_slew_N_s!r}: must be > 0 (inf: the '
                             'ideal actuator)')
        if not (math.isfinite(design_pad_mu) and design_pad_mu > 0.0):
            raise ValueError(f'design_pad_mu={design_pad_mu!r}: must be > 0')
        self.actuator_slew_N_s = actuator_slew_N_s
        self.design_pad_mu = design_pad_mu
        self.params = params
        self.distribution = BrakeDistribution(params, distribution)
        self.estimator = SpeedEstimator(params.wheel_radius_m, estimator)
        self.observer = _WheelObserver(params.wheel_radius_m, accel_window_s)
        self.channels: Sequence[_RuleChannel | _SlipChannel] = ()
        self._t_prev = math.nan

    def reset(self) -> None:
        self.estimator.reset()
        self.observer.reset()
        for channel in self.channels:
            channel.reset()
        self._t_prev = math.nan

    def pedal_only(self, pedal_N: float) -> tuple[float, float, float, float]:
        return self.distribution.split(pedal_N, 0.0)

    def force_per_accel(self, wheel: int) -> float:
        """Clamp force per m/s^2 of the wheel's circumferential acceleration: J / (R k_T),
        k_T = n_faces mu_c r_eff the brake torque per newton at the design pad friction.

        From J d omega/dt = F_x R - T: the force at which the brake would balance the tyre is
        the brake's own plus this times the wheel's acceleration."""
        p = self.params
        k_t = p.brake_faces * self.design_pad_mu * p.brake_radius_m(wheel)
        return p.wheel_inertia_kg_m2(wheel) / (p.wheel_radius_m * k_t)

    def _observe(self, t_s: float, measurement: WheelSpeeds, pedal_N: float
                 ) -> tuple[float, float, list[float], tuple[float, float, float, float]]:
        """What every law reads each period: (time since the last sample s, v_ref, the
        estimated slip per wheel in [0, 1], the distributed pedal); the wheels' accelerations
        are in ``self.observer.accel_m_s2``."""
        speeds = measurement.wheel_speed_rad_s
        if len(speeds) != 4 or not all(math.isfinite(w) and w >= 0.0 for w in speeds):
            raise ValueError(f'wheel_speed_rad_s={speeds!r}: need 4 finite values >= 0')
        dt = 0.0 if math.isnan(self._t_prev) else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        v_ref = self.estimator.update(t_s, speeds)
        u = self.observer.update(t_s, speeds)
        div = max(v_ref, self.params.slip_speed_floor_m_s)
        slip = [min(max((v_ref - ui) / div, 0.0), 1.0) for ui in u]
        load = self.distribution.config.mode == 'load'
        pedal = self.distribution.split(pedal_N,
                                        self.estimator.deceleration_m_s2 if load else 0.0)
        return dt, v_ref, slip, pedal

    def _output(self, demand: Sequence[float], slip: Sequence[float],
                phase: Sequence[Phase]) -> AbsOutput:
        d = tuple(max(float(x), 0.0) for x in demand)
        return AbsOutput((d[0], d[1], d[2], d[3]), self.estimator.speed_m_s,
                         self.estimator.deceleration_m_s2,
                         (slip[0], slip[1], slip[2], slip[3]),
                         (phase[0], phase[1], phase[2], phase[3]))


class PassThrough(_LawBase):
    """``--abs off``: the distributed pedal demand, unmodulated."""

    name = 'off'

    def __init__(self, params: VehicleParams, distribution: DistributionConfig | None = None,
                 estimator: EstimatorConfig | None = None) -> None:
        super().__init__(params, distribution, estimator, 0.004)

    def update(self, t_s: float, measurement: WheelSpeeds, pedal_N: float) -> AbsOutput:
        _, _, slip, demand = self._observe(t_s, measurement, pedal_N)
        return self._output(demand, slip, (Phase.PEDAL,) * 4)


@dataclasses.dataclass(frozen=True)
class RuleConfig:
    """Thresholds and rates of the rule-based anti-lock law (SI; accelerations are of the
    wheel's circumference, m/s^2, negative while it slows).

    Parameters
    ----------
    onset_margin_m_s2 : float
        ``-a``: a lock tendency begins once the wheel decelerates this much faster than the
        vehicle reference while its slip exceeds ``onset_slip``...
    onset_slip : float
        ...(below it, the build-up of a fast application looks the same: the slip of a
        stiff tyre rising at the brake's slew);
    steep_margin_m_s2 : float
        ...or, at any slip, once it decelerates this much faster (past the peak the excess
        brake torque makes the deceleration grow within milliseconds).
    release_slip : float
        ``lambda_1``: above this estimated slip a held force is released.
    dump_slip, dump_margin_m_s2 : float
        Above this estimated slip, or while the wheel decelerates this much faster than the
        reference (a sudden drop of the road's friction), a release drops the demand to zero
        at once.
    recovered_accel_m_s2 : float
        ``+a``: once the wheel's acceleration falls below it after a release, the wheel has
        recovered and the force is built up again.
    boost_accel_m_s2 : float
        ``+A``: a wheel below ``release_slip`` accelerating faster than this is under-braked:
        the force rises at the release rate.
    release_step : float
        A release first drops the demand by this share of the force at the lock tendency (the
        actuator slews there at its fastest)...
    release_time_s : float
        ...then, while the wheel does not recover, ramps it down at (lock force) / this.
    reapply_step : float
        A rebuild starts with a step this share of the way back to the last lock force...
    reapply_time_s : float
        ...then ramps up at (last lock force) / this, until the next lock tendency.
    hold_time_s : float
        The longest hold before the law decides the wheel is stable and rebuilds.
    min_speed_m_s : float
        Below this reference speed the pedal passes through (the car is stopping).
    accel_window_s : float
        The wheel acceleration is the speed difference over this window.
    """

    onset_margin_m_s2: float = 1.0 * GRAVITY_M_S2
    onset_slip: float = 0.08
    steep_margin_m_s2: float = 4.0 * GRAVITY_M_S2
    release_slip: float = 0.2
    dump_slip: float = 0.5
    dump_margin_m_s2: float = 15.0 * GRAVITY_M_S2
    recovered_accel_m_s2: float = 0.5 * GRAVITY_M_S2
    boost_accel_m_s2: float = 3.0 * GRAVITY_M_S2
    release_step: float = 0.25
    release_time_s: float = 0.1
    reapply_step: float = 0.6
    reapply_time_s: float = 0.3
    hold_time_s: float = 0.02
    min_speed_m_s: float = 0.5
    accel_window_s: float = 0.004

    def __post_init__(self) -> None:
        _check_positive(self, ('onset_margin_m_s2', 'onset_slip', 'steep_margin_m_s2',
                               'release_slip', 'dump_slip', 'dump_margin_m_s2',
                               'recovered_accel_m_s2',
                               'boost_accel_m_s2',
                               'release_time_s', 'reapply_time_s', 'hold_time_s',
                               'min_speed_m_s', 'accel_window_s'))
        for name in ('release_step', 'reapply_step'):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f'{name}={value!r}: must lie in [0, 1]')


class _RuleChannel:
    """One channel's phase machine (a front wheel, or the rear axle select-low).

    ``force_N`` is the demand; ``model_N`` what the actuator has made of it so far (a slew
    limit).
    """

    def __init__(self, force_per_accel: float) -> None:
        self.force_per_accel = force_per_accel
        self.reset()

    def reset(self) -> None:
        self.phase = Phase.PEDAL
        self.force_N = 0.0
        self.model_N = 0.0
        self.lock_force_N = 0.0
        self.road_force_N = 0.0
        self.since_s = 0.0

    def _enter(self, phase: Phase, t_s: float) -> None:
        self.phase, self.since_s = phase, t_s

    def _lock_tendency(self, cfg: RuleConfig, t_s: float, too_slipping: bool) -> None:
        # A new cycle: the force the brake has now is what this road cannot take.
        self.lock_force_N = self.model_N
        self.road_force_N = 0.0
        if too_slipping:
            self.force_N = (1.0 - cfg.release_step) * self.lock_force_N
            self._enter(Phase.RELEASE, t_s)
        else:
            self.force_N = self.model_N
            self._enter(Phase.HOLD, t_s)

    def update(self, cfg: RuleConfig, t_s: float, dt: float, pedal: float, accel: float,
               slip: float, reference_decel: float, v_ref: float, slew_N_s: float) -> float:
        if v_ref < cfg.min_speed_m_s:
            self._enter(Phase.PEDAL, t_s)
        ph = self.phase
        excess = -accel - reference_decel
        unstable = excess > cfg.steep_margin_m_s2 or (
            excess > cfg.onset_margin_m_s2 and slip > cfg.onset_slip)
        too_slipping = slip > cfg.release_slip
        if ph in (Phase.RELEASE, Phase.HOLD_LOW) and accel > 0.0:
            # What the road carries, from the recovering wheel: the force that would balance
            # the tyre's torque is the brake's plus J/(R k_T) times the acceleration.
            self.road_force_N = max(self.road_force_N,
                                    self.model_N + self.force_per_accel * accel)
        if ph is Phase.PEDAL:
            self.force_N = pedal
            if v_ref >= cfg.min_speed_m_s and (unstable or too_slipping):
                self._lock_tendency(cfg, t_s, too_slipping)
        elif ph is Phase.HOLD:
            if too_slipping:
                self.force_N = (1.0 - cfg.release_step) * self.lock_force_N
                self._enter(Phase.RELEASE, t_s)
            elif not unstable and t_s - self.since_s >= cfg.hold_time_s:
                self._enter(Phase.REAPPLY, t_s)
        elif ph is Phase.RELEASE:
            # Released enough once the deceleration is over and the wheel turns back up (or
            # its slip is fine again); a locked wheel (no acceleration at all) is not.
            if not unstable and (accel > 0.0 or not too_slipping):
                self._enter(Phase.HOLD_LOW, t_s)
            elif slip > cfg.dump_slip or excess > cfg.dump_margin_m_s2:
                # Near lock: all off at once. On ice a locked wheel takes ~0.1 s to spin up.
                self.force_N = 0.0
            elif self.model_N <= self.force_N:
                # Once the brake has reached the last step: the next one.
                self.force_N -= dt * self.lock_force_N / cfg.release_time_s
        elif ph is Phase.HOLD_LOW:
            if too_slipping:
                if accel <= 0.0:
                    self._enter(Phase.RELEASE, t_s)     # not recovering: release further
            elif accel > cfg.boost_accel_m_s2:
                # +A: back below the slip threshold and still spinning up hard: the force is
                # far too low for this road.
                self.force_N += dt * self.lock_force_N / cfg.release_time_s
            elif accel < cfg.recovered_accel_m_s2:
                # Rebuild towards the last lock force, or what the recovery showed the road
                # carries where that is less (a road that turned slippery).
                if self.road_force_N > 0.0:
                    self.lock_force_N = min(self.lock_force_N,
                                            max(self.road_force_N, self.force_N))
                self.force_N += cfg.reapply_step * max(self.lock_force_N - self.force_N, 0.0)
                self._enter(Phase.REAPPLY, t_s)
        elif ph is Phase.REAPPLY:
            self.force_N += dt * self.lock_force_N / cfg.reapply_time_s
            if unstable or too_slipping:
                self._lock_tendency(cfg, t_s, too_slipping)
        self.force_N = min(max(self.force_N, 0.0), pedal)
        if self.phase is Phase.REAPPLY and self.force_N >= pedal:
            self._enter(Phase.PEDAL, t_s)
        self.model_N = follow(self.model_N, self.force_N, slew_N_s * dt)
        return self.force_N


class RuleBasedAbs(_LawBase):
    """Phase-plane anti-lock law on wheel deceleration and slip (see :class:`RuleConfig`).

    Per channel: the pedal passes through until a lock tendency (the wheel decelerating
    faster than the reference by ``onset_margin`` above ``onset_slip``, or by
    ``steep_margin``): hold the force the brake has; above ``release_slip`` release (a step,
    then a ramp; all off near lock); once the wheel turns back up, hold low while it
    recovers; rebuild with a step and a slower ramp towards the last lock force, or towards
    what the recovery showed the road carries where that is less, until the next lock
    tendency starts the next cycle at the force it found.
    """

    name = 'rule'

    def __init__(self, params: VehicleParams, config: RuleConfig | None = None,
                 distribution: DistributionConfig | None = None,
                 estimator: EstimatorConfig | None = None,
                 actuator_slew_N_s: float = math.inf,
                 design_pad_mu: float = DESIGN_PAD_MU) -> None:
        self.config = RuleConfig() if config is None else config
        super().__init__(params, distribution, estimator, self.config.accel_window_s,
                         actuator_slew_N_s, design_pad_mu)
        self.channels = self._rule_channels = [_RuleChannel(self.force_per_accel(w[0]))
                                               for w in CHANNELS]

    def update(self, t_s: float, measurement: WheelSpeeds, pedal_N: float) -> AbsOutput:
        dt, v_ref, slip, pedal = self._observe(t_s, measurement, pedal_N)
        decel = self.estimator.deceleration_m_s2
        accel = self.observer.accel_m_s2
        demand = [0.0] * 4
        phase = [Phase.PEDAL] * 4
        for channel, wheels in zip(self._rule_channels, CHANNELS):
            # Select-low: the worse wheel of the channel drives it.
            a = min(accel[i] for i in wheels)
            s = max(slip[i] for i in wheels)
            force = channel.update(self.config, t_s, dt, pedal[wheels[0]], a, s, decel, v_ref,
                                   self.actuator_slew_N_s)
            for i in wheels:
                demand[i], phase[i] = force, channel.phase
        return self._output(demand, slip, phase)


@dataclasses.dataclass(frozen=True)
class SlipConfig:
    """The continuous slip controller (a PI on the estimated slip, per channel).

    Parameters
    ----------
    target_slip : float
        Slip the PI holds (near every surface's peak here: docs/vehicle.md).
    derivative_time_s : float
        The proportional part acts on the slip predicted this far ahead from its rate (a PD:
        lead against the brake's lag); 0: a plain PI.
    bandwidth_rad_s : float
        Crossover of the slip loop; the gains follow from the wheel's linearised dynamics at
        the reference speed (gain scheduling, docs/vehicle.md).
    integral_ratio : float
        Integral corner frequency as a share of the bandwidth.
    activation_slip : float
        The PI takes over from the pedal once the slip exceeds this.
    probe_interval_s : float
        If no wheel met the reference for this long, the rear axle is eased off (a probe) so
        that a rear wheel rolls up to the vehicle speed and re-anchors the reference.
    probe_share : float
        During a probe the rear demand is this share of what the PI asked before it.
    probe_time_s : float
        The longest probe.
    dump_slip : float
        Above this estimated slip the demand drops to zero at once (as the rule-based law's).
    min_speed_m_s, accel_window_s : float
        As in :class:`RuleConfig`.
    """

    target_slip: float = 0.12
    derivative_time_s: float = 0.02
    bandwidth_rad_s: float = 40.0
    integral_ratio: float = 0.25
    activation_slip: float = 0.15
    probe_interval_s: float = 0.3
    probe_share: float = 0.3
    probe_time_s: float = 0.08
    dump_slip: float = 0.5
    min_speed_m_s: float = 0.5
    accel_window_s: float = 0.004

    def __post_init__(self) -> None:
        _check_positive(self, ('target_slip', 'bandwidth_rad_s', 'integral_ratio',
                               'activation_slip', 'probe_interval_s',
                               'probe_time_s', 'dump_slip', 'min_speed_m_s',
                               'accel_window_s'))
        if not (math.isfinite(self.derivative_time_s) and self.derivative_time_s >= 0.0):
            raise ValueError(f'derivative_time_s={self.derivative_time_s!r}: must be >= 0')
        if not 0.0 <= self.probe_share <= 1.0:
            raise ValueError(f'probe_share={self.probe_share!r}: must lie in [0, 1]')
        if self.target_slip >= 1.0:
            raise ValueError(f'target_slip={self.target_slip!r}: must be < 1')


class _SlipChannel:
    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.active = False
        self.integral_N = 0.0
        self.force_N = 0.0
        self.model_N = 0.0


class SlipControlAbs(_LawBase):
    """PI on the estimated slip per channel (the rear select-low), gain-scheduled on speed,
    its proportional part on the slip predicted ``derivative_time_s`` ahead.

    The linearised wheel at speed v turns a clamp-force change into a slip rate
    ``ds/dt = R k_T / (J v) dF_N`` (k_T = n_faces mu_c r_eff, the brake torque per newton), an
    integrator at the peak of mu(s) where the tyre's own slope vanishes: the law
    ``F = I + K_p (s* - s - T_d ds/dt)``, ``dI/dt = K_p w_i (s* - s)`` with
    ``K_p = w_c J v / (R k_T)`` crosses over at w_c at every speed; T_d's lead makes up for the
    brake's lag. The integrator is clamped to [0, pedal] (anti-windup); it starts from the
    force the brake has reached when the slip (or the predicted slip) first exceeds
    ``activation_slip``.
    """

    name = 'slip'

    def __init__(self, params: VehicleParams, config: SlipConfig | None = None,
                 distribution: DistributionConfig | None = None,
                 estimator: EstimatorConfig | None = None,
                 actuator_slew_N_s: float = math.inf,
                 design_pad_mu: float = DESIGN_PAD_MU) -> None:
        self.config = SlipConfig() if config is None else config
        super().__init__(params, distribution, estimator, self.config.accel_window_s,
                         actuator_slew_N_s, design_pad_mu)
        self.channels = self._slip_channels = [_SlipChannel() for _ in CHANNELS]
        self._per_accel = [self.force_per_accel(i) for i in range(4)]
        self._probe_since = math.nan

    def reset(self) -> None:
        super().reset()
        self._probe_since = math.nan

    def _gain(self, wheel: int, v_ref: float) -> float:
        """K_p = w_c J v / (R k_T), N per unit slip."""
        v = max(v_ref, self.params.slip_speed_floor_m_s)
        return self.config.bandwidth_rad_s * v * self._per_accel[wheel]

    def update(self, t_s: float, measurement: WheelSpeeds, pedal_N: float) -> AbsOutput:
        cfg = self.config
        dt, v_ref, slip, pedal = self._observe(t_s, measurement, pedal_N)
        est = self.estimator
        probing = self._probe(t_s)
        demand = [0.0] * 4
        phase = [Phase.PEDAL] * 4
        accel = self.observer.accel_m_s2
        v_div = max(v_ref, self.params.slip_speed_floor_m_s)
        for k, (channel, wheels) in enumerate(zip(self._slip_channels, CHANNELS)):
            limit = pedal[wheels[0]]
            worst = max(wheels, key=lambda i: slip[i])
            s = slip[worst]
            # d/dt (v_ref - u) / v_ref with dv_ref/dt = -a_hat: the wheel's own deceleration
            # beyond the car's, over the speed.
            rate = -(accel[worst] + (1.0 - s) * est.deceleration_m_s2) / v_div
            ahead = s + cfg.derivative_time_s * rate
            if v_ref < cfg.min_speed_m_s:
                channel.active = False
            elif not channel.active and max(s, ahead) > cfg.activation_slip:
                # Bumpless: from the force the brake has reached, not the pedal's demand.
                channel.active, channel.integral_N = True, min(channel.model_N, limit)
            if channel.active:
                kp = self._gain(wheels[0], v_ref)
                error = cfg.target_slip - s
                channel.integral_N = min(max(
                    channel.integral_N + dt * kp * cfg.integral_ratio * cfg.bandwidth_rad_s
                    * error, 0.0), limit)
                force = min(max(channel.integral_N + kp * (cfg.target_slip - ahead), 0.0),
                            limit)
                ph = Phase.SLIP
                if s > cfg.dump_slip:
                    # Near lock (the road's friction dropped): all off at once; the PI starts
                    # again from 80 % of the force the brake had.
                    channel.integral_N = min(channel.integral_N, 0.8 * channel.model_N)
                    force, ph = 0.0, Phase.RELEASE
                if probing and k == 2:
                    force, ph = cfg.probe_share * force, Phase.PROBE
            else:
                force, ph = limit, Phase.PEDAL
            channel.force_N = force
            channel.model_N = follow(channel.model_N, force, self.actuator_slew_N_s * dt)
            for i in wheels:
                demand[i], phase[i] = force, ph
        return self._output(demand, slip, phase)

    def _probe(self, t_s: float) -> bool:
        """Whether the rear axle is eased off now (see :class:`SlipConfig`)."""
        cfg = self.config
        est = self.estimator
        if not math.isnan(self._probe_since):
            if est.anchored or t_s - self._probe_since >= cfg.probe_time_s:
                self._probe_since = math.nan
                return False
            return True
        if self._slip_channels[2].active and t_s - est.last_anchor_s >= cfg.probe_interval_s:
            self._probe_since = t_s
            return True
        return False


def make_abs(mode: str, params: VehicleParams, *, rule: RuleConfig | None = None,
             slip: SlipConfig | None = None, distribution: DistributionConfig | None = None,
             estimator: EstimatorConfig | None = None,
             actuator_slew_N_s: float = math.inf,
             design_pad_mu: float = DESIGN_PAD_MU) -> AbsLaw:
    """The law of ``--abs MODE`` (off, rule, slip).

    ``actuator_slew_N_s`` and ``design_pad_mu`` are the laws' model of the brake: the clamp
    force follows the demand at this slew at most (inf: the ideal actuator), so that a hold, a
    release or the slip controller's start begins from the force the brake has, not from the
    pedal's demand; and a newton of clamp force is n_faces mu_c r_eff of brake torque.
    """
    if mode == 'off':
        return PassThrough(params, distribution, estimator)
    if mode == 'rule':
        return RuleBasedAbs(params, rule, distribution, estimator, actuator_slew_N_s,
                            design_pad_mu)
    if mode == 'slip':
        return SlipControlAbs(params, slip, distribution, estimator, actuator_slew_N_s,
                              design_pad_mu)
    raise ValueError(f'abs={mode!r}: expected one of {", ".join(ABS_MODES)}')
