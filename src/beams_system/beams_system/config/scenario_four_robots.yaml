# Load scenario (bench/bench_load.py): four robots on the 3 m x 2 m table, one per quadrant, sharing
# five BeAMS beacons (the four corners plus C_5 on the middle of the far side) and the one IR-LPS
# cell. The IR-LPS emitters take turns in 50 ms slots: a 200 ms cycle, 5 Hz of DPOA batches per
# robot; the F4 (tau 4.97 ms) settles to e^-9.9 = 5e-5 of the previous robot's DPOA by the readout.
# Each robot loops in its own quadrant with 0.3 m margins: paths of neighbours stay >= 0.5 m apart.
name: eurobot_four_robots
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
  - {id: 5, x: 1.5, y: 2.062}     # code C_5; never aligned with another beacon seen from the table

receivers:
  - {id: 1, x: 0.0, y: -0.5, z: 3.0}
  - {id: 2, x: 3.0, y: -0.5, z: 3.0}
  - {id: 3, x: 3.0, y: 2.5, z: 3.0}
  - {id: 4, x: 0.0, y: 2.5, z: 3.0}
  - {id: 5, x: 1.5, y: 1.0, z: 3.0}

robot:
  turret_offset: {x: 0.0, y: 0.0, z: 0.35}
  emitter_offset: {x: 0.0, y: 0.0, z: 0.5}

trajectory:                  # required by the format; each robot below has its own
  speed_mps: 0.4
  waypoints: [[0.3, 0.25], [1.2, 0.25]]

robots:
  /robot1:                   # bottom-left quadrant
    initial_pose: {x: 0.3, y: 0.25, yaw: 0.0}
    trajectory:
      speed_mps: 0.4
      waypoints: [[0.3, 0.25], [1.2, 0.25], [1.2, 0.75], [0.3, 0.75]]
  /robot2:                   # bottom-right
    initial_pose: {x: 1.8, y: 0.25, yaw: 0.0}
    trajectory:
      speed_mps: 0.4
      waypoints: [[1.8, 0.25], [2.7, 0.25], [2.7, 0.75], [1.8, 0.75]]
  /robot3:                   # top-right
    initial_pose: {x: 2.7, y: 1.75, yaw: 3.14159265}
    trajectory:
      speed_mps: 0.4
      waypoints: [[2.7, 1.75], [1.8, 1.75], [1.8, 1.25], [2.7, 1.25]]
  /robot4:                   # top-left
    initial_pose: {x: 1.2, y: 1.75, yaw: 3.14159265}
    trajectory:
      speed_mps: 0.4
      waypoints: [[1.2, 1.75], [0.3, 1.75], [0.3, 1.25], [1.2, 1.25]]

irlps_slots:
  slot_s: 0.05
  order: [/robot1, /robot2, /robot3, /robot4]

noise:
  odometry:
    linear_std_per_m: 0.01
    angular_std_per_rad: 0.02
    angular_std_per_m: 0.005
    wheel_radius_error: 0.0
    slip_probability: 0.0

sensors: {beams: true, irlps: true}
