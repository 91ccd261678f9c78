# Four robots (/robot1 .. /robot4, one per quadrant of the table) sharing five BeAMS beacons and one
# time-slotted IR-LPS cell: the load benchmark's system (bench/bench_load.py), 5 + 1 + 4 x 3 = 18
# node processes. Run: beams-system run --system config/four_robots.yaml --duration 60
system:
  name: four_robots
  scenario: scenario_four_robots.yaml
  startup_timeout_s: 90
  robots: [/robot1, /robot2, /robot3, /robot4]
  expect_topics: [/beams/beacons,
                  /robot1/beams/bearings, /robot1/irlps/dpoa, /robot1/localization/pose,
                  /robot2/beams/bearings, /robot2/irlps/dpoa, /robot2/localization/pose,
                  /robot3/beams/bearings, /robot3/irlps/dpoa, /robot3/localization/pose,
                  /robot4/beams/bearings, /robot4/irlps/dpoa, /robot4/localization/pose]
  nodes:
    - name: beacon
      package: beams_beacons
      executable: beacon_node
      per_beacon: true
      restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}

    - name: irlps_receivers
      package: irlps_receivers
      executable: receivers_node
      params_files: [irlps_receivers.yaml]
      parameters: {robot_namespaces: [/robot1, /robot2, /robot3, /robot4]}
      scenario: true
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}

    - name: robot_sim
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
