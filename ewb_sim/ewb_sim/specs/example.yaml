# A small sweep (ewb-sim sweep --spec ewb_sim/ewb_sim/specs/example.yaml --out out/sweep):
# the paper's adaptive SMC over pad friction, screw efficiency, demand and encoder resolution.
scenarios: 1000            # samples of the random axes; the grid axis is crossed with them
seed: 1
base: {controller: asmc, reference: modified, estimator: taylor, force: 30000, duration: 1.0,
       rate: 1000}
vary:
  mu: {uniform: [0.2, 0.6]}
  eta: {uniform: [0.585, 0.715]}
  force: {choice: [5000, 20000, 30000]}
  encoder_counts_per_rev: {grid: [0, 4096, 1024]}
criteria: {settling_time_s: "<= 0.25", overshoot_pct: "<= 1", mu_error_final: "abs <= 0.02"}
maps: [[mu, encoder_counts_per_rev]]
