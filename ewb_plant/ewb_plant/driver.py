"""The motor driver's own supervision: command watchdog, fail-safe release, over-force guard.

A real corner module's power stage supervises its commands independently of the controller:
it sees only the commands that reach it and the motor encoder. This class is that supervision,
stepped once per period by the plant (``step(now_s, theta, omega)``); it never reads a clock.

Why the fail-safe is an active release, not 0 V nor the last command (docs/design.md section 7):
above tan(alpha) the wedge self-locks (q < 0), so an unpowered (shorted) motor is pulled further
in and the clamp force runs away towards wheel lock; below it 0 V releases abruptly; and the
last command of a ramp keeps driving the wedge in. A corner that loses its braking can be
compensated by the other three and yaw control; a corner that locks its wheel cannot. So on a
stale command the driver releases: a motor-angle loop (encoder only) whose target ramps from the
angle at the fault to the released position (0 rad) over ``failsafe_release_s``. Its stiffness
``r*Kp`` is chosen well above the steepest self-locking pull ``-q`` the pads can give, so it is
stable for every mu_p up to ``guard_pad_mu_max``. Being proportional, the loop holds a
self-locking wedge past its target, so the ramp starts at the target that holds the angle at the
fault against the worst pull: a fault never pulls the wedge in.

Over-force guard: whatever the commands, the driver limits them so that the motor angle stays
below a guard angle, and is transparent below it. Two limits set that angle, both for the highest
plausible pad friction ``guard_pad_mu_max`` and the lowest screw efficiency
``guard_screw_efficiency_min`` (the worst case of each):

* the angle at which the clamp force reaches ``max_clamp_force_N`` (at a given angle the force
  grows with mu, eq 35);
* the point of no return: holding the self-locking wedge at angle theta needs ``u = q theta / r``
  (eq 39 at rest), and with q < 0 that exceeds the supply beyond ``theta = U_max r / -q``. Past
  it no voltage can stop the wedge: at mu 0.6, eta 0.585 and 12 V that is 99 rad (~47 kN). This
  is the tighter limit with the nominal parameters, so the guard caps the clamp force near
  41 kN at mu 0.35 - above the paper's 30 kN severe braking, and what this actuator can still
  recover from at the worst friction.

Together: no single fault of the controller (dead, stalled, lying) drives the clamp force above
the limit, and no stale command is held longer than ``command_timeout_s``.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from ewb_plant.model import k_drive, motor_angle_for_clamp_force, reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['DriverConfig', 'DriverMode', 'MotorDriver', 'DriverStep', 'TIME_RESOLUTION_S',
           'stamp_ns']

#: Supervision times are stamps, resolved to the nanosecond as on the wire: the driver decides
#: on integer nanoseconds, so an age is exactly at, below or past a timeout. Why: ages on the
#: period grid are differences of floats (0.399 - 0.299 is 0.10000000000000003), and a decision
#: must not fall a period earlier on the rounding of one subtraction.
TIME_RESOLUTION_S = 1e-9


def stamp_ns(t_s: float) -> int | None:
    """``t_s`` on the nanosecond grid; None for a time that is not finite (never in force)."""
    return round(t_s * 1e9) if math.isfinite(t_s) else None


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """Supervision settings of the motor driver (all SI).

    Parameters
    ----------
    command_timeout_s : float
        A command older than this is stale: the driver stops applying it and releases.
    command_recovery_s : float
        Valid commands must have flowed this long before the driver leaves its fail-safe.
    failsafe_release_s : float
        The release target ramps from the angle at the fault to 0 rad over this time.
    failsafe_latch : bool
        Stay in the fail-safe until cleared explicitly (a service), even if commands resume.
    loop_bandwidth_rad_s : float
        Bandwidth of the driver's angle loop (release and guard), rad/s.
    guard_pad_mu_max : float
        Highest pad friction the over-force guard allows for.
    guard_screw_efficiency_min : float
        Lowest screw efficiency the guard allows for (a lower one steepens the pull, eq 40).
    guard_margin : float
        The guard holds the motor angle below this fraction of the limit angle.
    implausible_voltage_factor : float
        A command above this multiple of U_max is refused as implausible (not clipped).
    """

    command_timeout_s: float = dataclasses.field(default=0.01, metadata={
        'doc': 'A command older than this is stale: the driver stops applying it and '
               'releases (ERROR on /diagnostics), s.', 'range': (1e-4, 10.0)})
    command_recovery_s: float = dataclasses.field(default=0.02, metadata={
        'doc': 'Valid commands must flow this long before the driver leaves its fail-safe, '
               's.', 'range': (0.0, 10.0)})
    failsafe_release_s: float = dataclasses.field(default=0.3, metadata={
        'doc': 'Fail-safe: the motor-angle target ramps to the released position over this '
               'time, s.', 'range': (1e-3, 10.0)})
    failsafe_latch: bool = dataclasses.field(default=False, metadata={
        'doc': 'Stay in the fail-safe until ~/clear_failsafe is called, even if commands '
               'resume.'})
    loop_bandwidth_rad_s: float = dataclasses.field(default=150.0, metadata={
        'doc': "Bandwidth of the driver's own angle loop (release, over-force guard), "
               'rad/s.', 'range': (1.0, 500.0)})
    guard_pad_mu_max: float = dataclasses.field(default=0.6, metadata={
        'doc': 'Highest pad friction the over-force guard allows for.', 'range': (0.0, 2.0)})
    guard_screw_efficiency_min: float = dataclasses.field(default=0.585, metadata={
        'doc': 'Lowest screw efficiency the over-force guard allows for.',
        'range': (0.01, 1.0)})
    guard_margin: float = dataclasses.field(default=0.9, metadata={
        'doc': 'The guard keeps the motor angle below this fraction of the limit angle.',
        'range': (0.01, 1.0)})
    implausible_voltage_factor: float = dataclasses.field(default=10.0, metadata={
        'doc': 'A command above this multiple of U_max is refused as implausible (not '
               'clipped).', 'range': (1.0, 1e6)})

    def __post_init__(self) -> None:
        # One rule, the declared range, so the node's parameter and the dataclass agree.
        for field in dataclasses.fields(self):
            bounds = field.metadata.get('range')
            if bounds is None:
                continue
            v = getattr(self, field.name)
            lo, hi = bounds
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f'{field.name}={v!r}: must lie in [{lo:g}, {hi:g}]')


class DriverMode(enum.Enum):
    WAITING = 'waiting'       #: no command yet: the motor is held at its angle (released)
    NORMAL = 'normal'         #: applying the controller's commands (through the guard)
    FAILSAFE = 'failsafe'     #: commands stale or refused: releasing


@dataclasses.dataclass(frozen=True)
class DriverStep:
    voltage_V: float          #: what the power stage applies over the coming period
    mode: DriverMode
    guarded: bool             #: the over-force guard lowered the command
    clipped: bool             #: the command exceeded U_max and was clipped
    entered_failsafe: bool    #: this step switched to the fail-safe
    left_failsafe: bool       #: this step returned to normal operation
    command_age_s: float      #: age of the command in force (inf if none)


class MotorDriver:
    """Supervision of one motor's power stage; see the module docstring.

    Parameters
    ----------
    params : EWBParams
        Actuator constants (U_max, max clamp force, the reduced model's p and r).
    config : DriverConfig
        Supervision settings.
    """

    def __init__(self, params: EWBParams, config: DriverConfig | None = None) -> None:
        self.params = params
        self.config = DriverConfig() if config is None else config
        cfg = self.config
        self.u_max = params.supply_voltage_max_V
        worst = reduced_coefficients(params, cfg.guard_pad_mu_max,
                                     cfg.guard_screw_efficiency_min)
        # Angle-loop gains: stiffness r*Kp = w^2 + |q_worst| keeps the closed loop at least
        # w^2 stiff for every mu up to the bound; damping 2*w from p + r*Kd.
        w = cfg.loop_bandwidth_rad_s
        self.kp = (w * w + max(0.0, -worst.q)) / worst.r
        self.kd = max(0.0, (2.0 * w - worst.p) / worst.r)
        # Against the pull the loop holds theta where q theta = r Kp (target - theta) (eq 39 at
        # rest), so a release starting at the fault angle would first ask ~0 V where holding
        # takes q theta / r (-10.8 V at the guard angle, mu 0.6): each fault would pull the wedge
        # in ~0.8 rad, and faults with recoveries between would ratchet it past the point of no
        # return. So the release starts at the target that holds the fault angle at the worst q.
        self._release_start = 1.0 + min(0.0, worst.q) / (worst.r * self.kp)
        force_limit = motor_angle_for_clamp_force(
            params, k_drive(params, cfg.guard_pad_mu_max), params.max_clamp_force_N)
        no_return = self.u_max * worst.r / -worst.q if worst.q < 0 else math.inf
        self.limit_angle_rad = min(force_limit, no_return)
        self.guard_angle_rad = cfg.guard_margin * self.limit_angle_rad
        self._timeout_ns = round(cfg.command_timeout_s * 1e9)
        self._recovery_ns = round(cfg.command_recovery_s * 1e9)
        self.reset()

    def reset(self) -> None:
        self.mode = DriverMode.WAITING
        self._command_V = 0.0
        self._command_s = -math.inf
        self._command_ns: int | None = None
        self._valid_since_ns: int | None = None
        self._fault_s = 0.0
        self._release_from = 0.0
        self._latched = False
        self.failsafe_entries = 0

    # -- inputs ---------------------------------------------------------------------------------
    def plausible(self, voltage_V: float) -> bool:
        return math.isfinite(voltage_V) and \
            abs(voltage_V) <= self.config.implausible_voltage_factor * self.u_max

    def command(self, voltage_V: float, now_s: float) -> None:
        """A valid command from the bound controller arrived at ``now_s`` (plausible, finite)."""
        if not self.plausible(voltage_V):
            raise ValueError(f'voltage={voltage_V!r}: not a plausible command')
        now_ns = stamp_ns(now_s)
        if now_ns is None:
            raise ValueError(f'now_s={now_s!r}: a command needs a finite time')
        # The same rule as the watchdog's (step): a gap that makes a command stale restarts
        # the recovery; a gap of exactly the timeout does not.
        if self._valid_since_ns is None or self._stale(now_ns):
            self._valid_since_ns = now_ns     # commands (re)start flowing
        self._command_V = float(voltage_V)
        self._command_s = now_s
        self._command_ns = now_ns

    def _stale(self, now_ns: int | None) -> bool:
        """The last command is older than the timeout at ``now_ns`` (or there is none, or the
        time is not finite: the watchdog fails safe on a time it cannot read)."""
        return (now_ns is None or self._command_ns is None
                or now_ns - self._command_ns > self._timeout_ns)

    def clear_latch(self) -> bool:
        """Leave a latched fail-safe (once commands flow again); False if none was latched."""
        was = self._latched
        self._latched = False
        return was

    # -- one period -----------------------------------------------------------------------------
    def angle_loop(self, target_rad: float, theta: float, omega: float) -> float:
        return self._sat(self.kp * (target_rad - theta) - self.kd * omega)

    def _sat(self, u: float) -> float:
        return min(max(u, -self.u_max), self.u_max)

    def step(self, now_s: float, theta: float, omega: float) -> DriverStep:
        """The voltage to apply over the period starting at ``now_s``, given the encoder."""
        cfg = self.config
        age = now_s - self._command_s
        now_ns = stamp_ns(now_s)
        stale = self._stale(now_ns)
        entered = left = False
        if self.mode is DriverMode.NORMAL and stale:
            self.mode, entered = DriverMode.FAILSAFE, True
            self.failsafe_entries += 1
            self._fault_s, self._release_from = now_s, max(theta, 0.0) * self._release_start
            self._valid_since_ns = None
            self._latched = cfg.failsafe_latch
        elif self.mode is DriverMode.WAITING and not stale:
            self.mode = DriverMode.NORMAL
        elif (self.mode is DriverMode.FAILSAFE and not stale and not self._latched
              and self._valid_since_ns is not None and now_ns is not None
              and now_ns - self._valid_since_ns >= self._recovery_ns):
            self.mode, left = DriverMode.NORMAL, True

        clipped = guarded = False
        if self.mode is DriverMode.NORMAL:
            u = self._command_V
            if abs(u) > self.u_max:
                u, clipped = self._sat(u), True
            limit = self.angle_loop(self.guard_angle_rad, theta, omega)
            if u > limit:
                u, guarded = limit, True
        elif self.mode is DriverMode.FAILSAFE:
            ramp = min(1.0, (now_s - self._fault_s) / cfg.failsafe_release_s)
            target = self._release_from * (1.0 - ramp)
            u = self.angle_loop(target, theta, omega)
        else:
            u = 0.0
        if not (math.isfinite(theta) and math.isfinite(omega)):
            # No angle, no guard and no release loop: the bridge is switched off (0 V), a motor
            # driver's safe state, rather than any voltage computed from what cannot be read.
            u, guarded = 0.0, True
        return DriverStep(u, self.mode, guarded, clipped, entered, left,
                          age if math.isfinite(age) else math.inf)
