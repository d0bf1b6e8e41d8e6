# Nominal EWB corner-module parameter set (docs/design.md section 3).
# The paper states alpha, eta and mu_c only; the rest are chosen so that the magnitudes the
# paper states hold and Tables 1-2 are reproduced (they depend on K_C*tan(alpha)/K_A and eta).
wedge_angle_deg: 20.0            # alpha, paper section 6
screw_efficiency: 0.65           # eta, paper section 2.1
pad_mu_nominal: 0.35             # mu_c = mu_0, controller design value and Taylor origin
caliper_stiffness_N_m: 2.0e7     # K_C
axial_stiffness_N_m: 1.0e8       # K_A
axial_damping_N_s_m: 2.0e3       # D_A
wedge_mass_kg: 1.0               # m_w
motor_inertia_kg_m2: 2.0e-5      # J_M, motor plus reflected gear inertia
motor_torque_constant_N_m_A: 0.02  # k_M, also the back-EMF constant in V*s/rad
motor_resistance_ohm: 0.2        # R_M
motor_inductance_H: 5.0e-5       # L_M
motor_damping_N_m_s_rad: 1.0e-5  # d_M
screw_lead_m: 4.0e-4             # L, lead per motor revolution
supply_voltage_max_V: 12.0       # U_max, the power stage clips here
max_clamp_force_N: 60000.0       # no single fault may exceed it; demands above are refused
# Actuator effects beyond the paper (ewb_plant/actuator.py). Optional keys, all off
# here: with every one off the plant is the paper's, bit for bit.
encoder_counts_per_rev: 0        # 0: ideal encoder (exact angle and rate); e.g. 4096
encoder_rate_filter_hz: 0.0      # low-pass on the differenced rate, Hz; 0: none
encoder_noise_rad: 0.0           # std of Gaussian angle noise, rad
encoder_noise_seed: 0            # seed of that noise
measurement_delay_periods: 0     # the encoder reading is this many periods old
pad_contact: false               # true: the pads push only, F_N = max(0, K_C (x - gap))
pad_gap_m: 0.0                   # pad clearance normal to the disc, m (needs pad_contact)
caliper_stiffness_table: []      # [[F_N, K_C], ...] progressive stiffness; []: constant K_C
motor_current_limit_A: 0.0       # drive current limit, A; 0: none
supply_emf_V: 0.0                # supply EMF, V; 0: ideal supply at supply_voltage_max_V
supply_resistance_ohm: 0.0       # supply internal resistance, ohm
supply_emf_profile: []           # [[t_s, emf_V], ...] supply sag; []: constant supply_emf_V
plant_substeps: 8                # exact sub-steps per period when a nonlinear effect is on
