# Nominal EWB corner-module parameter set (DESIGN.md section 3).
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
