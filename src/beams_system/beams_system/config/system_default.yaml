# The default system, run by ./run: four BeAMS beacons, the simulated turret and the turret sensor
# decoding its capture stream, one IR-LPS cell of five ceiling receivers, the simulated robot base and the localization node, all as separate node
# processes. Paths are relative to this file. `beams-system check` validates it without starting
# and prints what each node takes from the scenario. Any valid scenario can replace
# system.scenario (or `beams-system run --scenario FILE`): every node that models the world takes
# it, and the receivers node is not started for a site without IR-LPS receivers.
system:
  name: default
  scenario: scenario_default.yaml
  startup_timeout_s: 40
  expect_topics: [/beams/beacons, /odom, /ground_truth/odom, /beams/edges, /beams/bearings,
                  /irlps/dpoa, /localization/pose]
  nodes:
    - name: beacon                      # one process per scenario beacon: beacon_1 .. beacon_4
      package: beams_beacons
      executable: beacon_node
      per_beacon: true
      restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}

    - name: robot_sim
      package: robot_sim
      executable: robot_sim_node
      params_files: [robot_sim.yaml]
      scenario: true
      restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}

    - name: turret_simulator            # the turret's physics: its capture stream on beams/edges
      package: beams_sensor
      executable: turret_simulator
      params_files: [turret_sensor.yaml]
      scenario: true                    # its robot's turret_offset, the code bit period
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}

    - name: turret_sensor_node          # decodes beams/edges as from a real driver
      package: beams_sensor
      executable: turret_sensor_node
      params_files: [turret_sensor.yaml]
      parameters: {source: edges}
      scenario: true                    # the code bit period
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}

    - name: irlps_receivers
      package: irlps_receivers
      executable: receivers_node
      params_files: [irlps_receivers.yaml]
      scenario: true                    # receivers, emitter offset (not started without IR-LPS)
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}

    - name: localization
      package: localization
      executable: localization_node
      params_files: [localization.yaml]
      scenario: true
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}
