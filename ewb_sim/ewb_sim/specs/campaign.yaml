# The robustness campaign of the README: `make campaign`.
# The paper's encoder-only adaptive SMC (modified reference, Taylor estimator, default gains)
# on a realistic actuator, over the ranges it will meet in a car:
#   mu_p in [0.2, 0.6], eta_p +-10 %, K_C +-20 % (the plant's: the law keeps its design
#   2e7 N/m), 5-30 kN, encoder 1024 / 4096 counts or ideal, supply EMF 9-12 V behind 20 mOhm
#   (battery and wiring; the law saturates at the measured bus voltage).
# 40,000 samples x 3 encoders = 120,000 one-second scenarios at 1 kHz.
scenarios: 40000
seed: 2026
chunk: 1000
base: {controller: asmc, reference: modified, estimator: taylor, duration: 1.0, rate: 1000,
       supply_resistance_ohm: 0.02}
vary:
  mu: {uniform: [0.2, 0.6]}
  eta: {uniform: [0.585, 0.715]}
  kc: {uniform: [1.6e7, 2.4e7]}
  force: {uniform: [5000, 30000]}
  supply_emf_V: {uniform: [9.0, 12.0]}
  encoder_counts_per_rev: {grid: [0, 4096, 1024]}
criteria: {settling_time_s: "<= 0.25", overshoot_pct: "<= 1", mu_error_final: "abs <= 0.02"}
maps: [[mu, eta], [mu, force], [supply_emf_V, force], [mu, encoder_counts_per_rev]]
