# A mid-size passenger car braked by four EWB corner modules (docs/vehicle.md gives the
# sources: typical values of the vehicle-dynamics textbooks unless a line says otherwise).
mass_kg: 1500.0                    # typical mid-size car with driver
wheelbase_m: 2.70                  # typical mid-size car
cg_to_front_axle_m: 1.08           # 60 % of the weight on the front axle (front engine)
cg_height_m: 0.55                  # typical passenger car CG height
track_width_m: 1.55                # typical
wheel_radius_m: 0.31               # dynamic rolling radius of a 205/55 R16 tyre
wheel_inertia_front_kg_m2: 1.0     # tyre, rim, disc and hub; typical
wheel_inertia_rear_kg_m2: 0.9      # typical (smaller disc, no drive shaft)
brake_radius_front_m: 0.14         # pad centre on a ~330 mm front disc
brake_radius_rear_m: 0.12          # pad centre on a ~280 mm rear disc
brake_faces: 2                     # floating caliper: the clamp force acts on both disc faces
drag_coefficient: 0.30             # typical saloon
frontal_area_m2: 2.2               # typical mid-size car
air_density_kg_m3: 1.2             # air at about 20 degC, sea level
rolling_resistance_coefficient: 0.012  # passenger-car tyre on a hard road, typical 0.01-0.015
aero_drag: true
rolling_resistance: true
slip_speed_floor_m_s: 0.5          # epsilon of s = (v - omega R) / max(v, omega R, epsilon)
standstill_speed_m_s: 0.01         # the run ends below 0.036 km/h
wheel_substeps: 2                  # 0.5 ms wheel sub-steps at a 1 kHz control period
sensor_teeth: 0                    # 0: exact wheel speed; a production tone wheel has ~48
sensor_window_s: 0.005             # tooth edges over 5 ms make one reading
sensor_timer_resolution_s: 0.0     # edge timer tick; 0: exact
