# Two robots (/robot1, /robot2) on the same table: each runs robot_sim, the BeAMS turret sensor and
# localization in its own namespace (per_robot: true); the four beacon nodes and the one IR-LPS
# receivers node are shared infrastructure in the root namespace. The receivers node serves both
# robots in time slots (scenario irlps_slots). Run:
#   beams-system run --system config/two_robots.yaml --duration 30 --report /tmp/two.json
# The report's `robots` section has each robot's RMSE. See docs/multi_robot.md.
system:
  name: two_robots
  scenario: scenario_two_robots.yaml
  startup_timeout_s: 60
  robots: [/robot1, /robot2]
  expect_topics: [/beams/beacons,
                  /robot1/odom, /robot1/ground_truth/odom, /robot1/beams/bearings,
                  /robot1/irlps/dpoa, /robot1/localization/pose,
                  /robot2/odom, /robot2/ground_truth/odom, /robot2/beams/bearings,
                  /robot2/irlps/dpoa, /robot2/localization/pose]
  nodes:
    - name: beacon                      # shared: one process per scenario beacon
      package: beams_beacons
      executable: beacon_node
      per_beacon: true
      restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}

    - name: irlps_receivers             # shared: one cell, one robot per time slot
      package: irlps_receivers
      executable: receivers_node
      params_files: [irlps_receivers.yaml]
      parameters: {robot_namespaces: [/robot1, /robot2]}
      scenario: true                    # receivers, emitter offsets and the slot plan
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}

    - name: robot_sim                   # per robot: /robot1/robot_sim, /robot2/robot_sim
      package: robot_sim
      executable: robot_sim_node
      params_files: [robot_sim.yaml]
      scenario: true
      per_robot: true
      restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}

    - name: turret_sensor_node
      package: beams_sensor
      executable: turret_sensor_node
      params_files: [turret_sensor.yaml]
      scenario: true                    # its robot's turret_offset, the code bit period
      per_robot: true
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}

    - name: localization
      package: localization
      executable: localization_node
      params_files: [localization.yaml]
      scenario: true
      per_robot: true
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}
