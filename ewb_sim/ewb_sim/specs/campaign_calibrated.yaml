# The campaign of campaign.yaml with the caliper stiffness known to the law (K_C,p = the
# design 2e7 N/m, e.g. calibrated at end of line): what the other effects do on their own.
# 20,000 samples x 3 encoders = 60,000 one-second scenarios at 1 kHz.
scenarios: 20000
seed: 2027
chunk: 1000
base: {controller: asmc, reference: modified, estimator: taylor, duration: 1.0, rate: 1000,
       supply_resistance_ohm: 0.02}
vary:
  mu: {uniform: [0.2, 0.6]}
  eta: {uniform: [0.585, 0.715]}
  force: {uniform: [5000, 30000]}
  supply_emf_V: {uniform: [9.0, 12.0]}
  encoder_counts_per_rev: {grid: [0, 4096, 1024]}
criteria: {settling_time_s: "<= 0.25", overshoot_pct: "<= 1", mu_error_final: "abs <= 0.02"}
maps: [[mu, force], [supply_emf_V, force], [mu, encoder_counts_per_rev]]
