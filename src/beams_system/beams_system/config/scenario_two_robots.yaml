# Two robots on the default EUROBOT-like table (3 m x 2 m), sharing the four BeAMS beacons and the
# one IR-LPS cell of five ceiling receivers. BeAMS' channel is one-way (beacons emit, every turret
# listens), so the beacons serve both robots as they are. The IR-LPS emitters of both robots use
# the same 4 MHz carrier: they take turns in time slots (irlps_slots), so each robot gets one DPOA
# batch per cycle = 1 / (2 x 0.1 s) = 5 Hz (one robot alone: 10 Hz). docs/multi_robot.md.
# The robots never meet: /robot1 loops on the left half (x <= 1.2 m), /robot2 on the right half
# (x >= 1.8 m); their paths stay 0.6 m apart.
name: eurobot_two_robots
table: {x_min: 0.0, x_max: 3.0, y_min: 0.0, y_max: 2.0}

beams:
  n_codes: 5
  bit_period_s: 30.8e-6
  beacon_height_m: 0.35
  power_w_sr: 0.08

beacons:
  - {id: 1, x: -0.062, y: -0.062}
  - {id: 2, x: -0.062, y: 2.062}
  - {id: 3, x: 3.062, y: 2.062}
  - {id: 4, x: 3.062, y: -0.062}

receivers:
  - {id: 1, x: 0.0, y: -0.5, z: 3.0}
  - {id: 2, x: 3.0, y: -0.5, z: 3.0}
  - {id: 3, x: 3.0, y: 2.5, z: 3.0}
  - {id: 4, x: 0.0, y: 2.5, z: 3.0}
  - {id: 5, x: 1.5, y: 1.0, z: 3.0}

# Sensor mounting shared by both robots (each robots.<ns> entry may override it).
robot:
  turret_offset: {x: 0.0, y: 0.0, z: 0.35}
  emitter_offset: {x: 0.0, y: 0.0, z: 0.5}

# The top-level trajectory is required by the format; the robots below each have their own.
trajectory:
  speed_mps: 0.5
  waypoints: [[0.4, 0.4], [1.1, 0.4]]

robots:
  /robot1:                  # left half, counter-clockwise
    initial_pose: {x: 0.4, y: 0.4, yaw: 0.0}
    trajectory:
      speed_mps: 0.5
      loop: true
      max_yaw_rate_rps: 2.0
      waypoints: [[0.4, 0.4], [1.1, 0.4], [1.2, 1.0], [1.1, 1.6], [0.4, 1.6], [0.3, 1.0]]
  /robot2:                  # right half, the mirror image (also counter-clockwise)
    initial_pose: {x: 2.6, y: 1.6, yaw: 3.14159265}
    trajectory:
      speed_mps: 0.5
      loop: true
      max_yaw_rate_rps: 2.0
      waypoints: [[2.6, 1.6], [1.9, 1.6], [1.8, 1.0], [1.9, 0.4], [2.6, 0.4], [2.7, 1.0]]

# IR-LPS time slots: 100 ms each (the single-robot cell's 10 Hz), read 1 ms before the end, after
# the F4 (32 Hz, tau 4.97 ms) settled on the new emitter to e^-20.
irlps_slots:
  slot_s: 0.1
  order: [/robot1, /robot2]

noise:
  odometry:
    linear_std_per_m: 0.01
    angular_std_per_rad: 0.02
    angular_std_per_m: 0.005
    wheel_radius_error: 0.0
    slip_probability: 0.0

sensors: {beams: true, irlps: true}
