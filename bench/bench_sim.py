"""Benchmark (not a test): offline runner speed against scipy's stiff integrators.

Everything is measured in this run, on this machine: the real-time factor of the closed loop
(1 s of severe braking at 1 kHz, mu_p 0.6), then the plant alone replaying that run's voltage
sequence with the exact ZOH step and with ``solve_ivp`` (LSODA and Radau, rtol 1e-8, one
integration per held-voltage segment). solve_ivp replays only the first ``IVP_SEGMENTS``
segments (the build-up, where the state moves most): it is slow enough that the whole second
would dominate the benchmark. Reported: wall time per segment against the ZOH plant's, and the
largest clamp-force difference over the replayed segments.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

from ewb_sim.runner import Scenario, constant_demand, simulate
from ewb_sim.spec import RunSpec
from ewb_plant.model import full_model
from ewb_plant.simulator import EWBSimulator


IVP_SEGMENTS = 100


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> int:
    spec = RunSpec(mu_profile='0.6', force_N=30000.0)
    params = spec.params()
    scenario = Scenario(1.0, 1000.0)

    def closed_loop():
        return simulate(spec.make_plant(params), spec.make_controller(params),
                        constant_demand(spec.force_N), scenario)
    trace = closed_loop()
    volts = trace.voltage_V
    dt = scenario.period_s
    t_closed = best_of(closed_loop, 5)

    def zoh_replay():
        sim = EWBSimulator(params, 0.6)
        return np.array([sim.step(float(u), dt).clamp_force_N for u in volts])
    f_zoh = zoh_replay()
    t_zoh = best_of(zoh_replay, 5)

    model = full_model(params, 0.6)
    results = {}
    for method in ('LSODA', 'Radau'):
        def ivp_replay(method=method):
            x = np.zeros(5)
            out = np.empty(IVP_SEGMENTS)
            for k, u in enumerate(volts[:IVP_SEGMENTS]):
                sol = solve_ivp(lambda t, z, u=u: model.A @ z + model.B[:, 0] * u, (0, dt), x,
                                method=method, rtol=1e-8, atol=1e-12,
                                jac=lambda t, z: model.A)
                x = sol.y[:, -1]
                out[k] = model.C[0] @ x
            return out
        f_ivp = ivp_replay()
        t_ivp = best_of(ivp_replay, 2)
        diff = np.abs(f_ivp - f_zoh[:IVP_SEGMENTS])
        per_segment_ivp = t_ivp / IVP_SEGMENTS
        per_segment_zoh = t_zoh / len(volts)
        results[method] = {
            'wall_s_per_segment': per_segment_ivp,
            'ratio_to_zoh': per_segment_ivp / per_segment_zoh,
            'max_clamp_force_diff_N': float(diff.max()),
            'max_clamp_force_diff_rel': float(diff.max() / np.max(np.abs(f_zoh[:IVP_SEGMENTS])))}

    report = {
        'closed_loop_wall_s': t_closed,
        'closed_loop_real_time_factor': scenario.duration_s / t_closed,
        'zoh_plant_replay_wall_s': t_zoh,
        'zoh_plant_real_time_factor': scenario.duration_s / t_zoh,
        'solve_ivp': results,
    }
    print(json.dumps(report, indent=2))
    print(f"\nclosed loop (plant + adaptive SMC): {report['closed_loop_real_time_factor']:.0f}x "
          f"real time")
    for method, r in results.items():
        print(f"solve_ivp {method:5s}: {r['ratio_to_zoh']:.0f}x the ZOH plant's wall time, "
              f"max |dF_N| {r['max_clamp_force_diff_N']:.3g} N "
              f"({r['max_clamp_force_diff_rel']:.2g} relative)")
    return 0


if __name__ == '__main__':
    sys.exit(main())
