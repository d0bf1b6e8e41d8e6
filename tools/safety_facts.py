"""The safety facts of docs/design.md section 7, computed with the nominal parameters.

Usage: .venv/bin/python tools/safety_facts.py

* What 0 V does from a 20 kN hold: the plant (exact ZOH) is put at its equilibrium holding
  20 kN, then stepped at 0 V; the clamp force after 10, 50, 100 and 300 ms, and the holding
  voltage, for mu_p 0.2, 0.35, 0.45 and 0.6.
* The motor driver's over-force guard: the point of no return at the worst friction and screw
  efficiency it allows for, the guard angle, and the clamp force each means at several mu_p.
"""

from __future__ import annotations

import numpy as np

from ewb_plant.driver import MotorDriver
from ewb_plant.model import clamp_force_for_motor_angle, full_model, k_drive
from ewb_plant.params import nominal_params
from ewb_plant.simulator import EWBSimulator

HOLD_N = 20000.0
AFTER_MS = (10, 50, 100, 300)


def holding_state(pad_mu: float) -> tuple[np.ndarray, float]:
    """The equilibrium (A x + B u = 0) whose clamp force C x is HOLD_N, and its voltage."""
    model = full_model(nominal_params(), pad_mu)
    a, b = np.asarray(model.A), np.asarray(model.B).reshape(-1)
    c = np.asarray(model.C).reshape(-1)
    m = np.zeros((6, 6))
    m[:5, :5], m[:5, 5], m[5, :5] = a, b, c
    rhs = np.zeros(6)
    rhs[5] = HOLD_N
    sol = np.linalg.solve(m, rhs)
    return sol[:5], float(sol[5])


def zero_volts() -> str:
    lines = ['| mu_p | holding voltage at 20 kN | ' + ' | '.join(f'{t} ms' for t in AFTER_MS)
             + ' |', '|---|---|' + '---|' * len(AFTER_MS)]
    for mu in (0.2, 0.35, 0.45, 0.6):
        x0, u0 = holding_state(mu)
        sim = EWBSimulator(nominal_params(), mu)
        sim.reset(x0)
        force = {}
        for k in range(1, max(AFTER_MS) + 1):
            sample = sim.step(0.0, 1e-3)
            if k in AFTER_MS:
                force[k] = sample.clamp_force_N
        lines.append(f'| {mu:g} | {u0:+.2f} V | ' +
                     ' | '.join(f'{force[t] / 1e3:.1f} kN' for t in AFTER_MS) + ' |')
    return '\n'.join(lines)


def guard() -> str:
    p = nominal_params()
    d = MotorDriver(p)
    cfg = d.config
    lines = [f'point of no return / force limit, the tighter (mu {cfg.guard_pad_mu_max:g}, '
             f'eta {cfg.guard_screw_efficiency_min:g}, {p.supply_voltage_max_V:g} V): '
             f'{d.limit_angle_rad:.1f} rad',
             f'guard angle ({cfg.guard_margin:g} of it): {d.guard_angle_rad:.1f} rad']
    for mu in (0.2, 0.35, 0.6):
        kd = k_drive(p, mu)
        at_limit = clamp_force_for_motor_angle(p, kd, d.limit_angle_rad) / 1e3
        at_guard = clamp_force_for_motor_angle(p, kd, d.guard_angle_rad) / 1e3
        lines.append(f'  mu_p {mu:g}: {at_limit:.1f} kN at the limit angle, {at_guard:.1f} kN '
                     'at the guard angle')
    return '\n'.join(lines)


def main() -> int:
    print('0 V from a 20 kN hold (exact ZOH, nominal parameters):\n')
    print(zero_volts())
    print('\nThe over-force guard:\n')
    print(guard())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
