# The default scenario: a EUROBOT-like 3 m x 2 m table, four BeAMS beacons on its border, one
# IR-LPS basic cell of five ceiling receivers (3 m x 3 m, 3 m ceiling) centred on the table, and a
# robot driving a loop at 0.5 m/s. Every key is validated at start (interfaces_py/scenario.py);
# the README documents the format.
name: eurobot_default
table: {x_min: 0.0, x_max: 3.0, y_min: 0.0, y_max: 2.0}

beams:
  n_codes: 5                # code family C_i = 1^i 0 1^(2Nc-i) 0 (BeAMS eq. in Section IV-D)
  bit_period_s: 30.8e-6     # T_b = 14 periods of the 455 kHz carrier
  beacon_height_m: 0.35     # emitters and the turret's receiver in one horizontal plane
  power_w_sr: 0.08          # peak radiant intensity of each beacon

beacons:                    # map positions on the table border (code_index defaults to 1, 2, ...)
  - {id: 1, x: -0.062, y: -0.062}
  - {id: 2, x: -0.062, y: 2.062}
  - {id: 3, x: 3.062, y: 2.062}
  - {id: 4, x: 3.062, y: -0.062}

receivers:                  # IR-LPS basic cell: four corners and the centre, on the ceiling
  - {id: 1, x: 0.0, y: -0.5, z: 3.0}
  - {id: 2, x: 3.0, y: -0.5, z: 3.0}
  - {id: 3, x: 3.0, y: 2.5, z: 3.0}
  - {id: 4, x: 0.0, y: 2.5, z: 3.0}
  - {id: 5, x: 1.5, y: 1.0, z: 3.0}

robot:
  initial_pose: {x: 0.5, y: 0.5, yaw: 0.0}
  turret_offset: {x: 0.0, y: 0.0, z: 0.35}   # BeAMS turret on base_link
  emitter_offset: {x: 0.0, y: 0.0, z: 0.5}   # IR-LPS emitter on base_link (Table I: 0.5 m)

trajectory:
  speed_mps: 0.5
  loop: true
  max_yaw_rate_rps: 2.0
  waypoints: [[0.5, 0.5], [1.5, 0.4], [2.5, 0.5], [2.6, 1.5], [1.5, 1.0], [0.4, 1.5]]

noise:
  odometry:
    linear_std_per_m: 0.01       # 1 cm after 1 m travelled (random walk)
    angular_std_per_rad: 0.01     # 0.01 rad per sqrt(rad) turned (1 %; 0.02 gives 0.35 deg heading RMSE)
    angular_std_per_m: 0.005
    wheel_radius_error: 0.0
    slip_probability: 0.0

sensors: {beams: true, irlps: true}
