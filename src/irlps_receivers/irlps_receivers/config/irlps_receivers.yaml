# ROS parameters of the IR-LPS receivers node (irlps_receivers.receivers_node, console script
# `receivers_node`). Every key is declared by the node; an unknown key (typo) stops start-up.
# The wildcard matches the node in any robot namespace (-r __ns:=/robot1).
/**/irlps_receivers:
  ros__parameters:
    hardware_file: ''               # '' = the package config/irlps_hardware.yaml (Table I)
    # '' = receivers and emitter offset from the parameters below. With a scenario (the
    # orchestrator passes it) its receivers, each robot's emitter_offset and its irlps_slots plan
    # decide them and the values below yield; the CI grid then covers the scenario's table.
    scenario_file: ''
    rate_hz: 10.0                   # one robot: DPOA batches per second (when a new pose arrived)
    # Several robots on one cell (docs/multi_robot.md): set robot_namespaces, e.g. in the system
    # file `parameters: {robot_namespaces: [/robot1, /robot2]}`, with the node in the root
    # namespace. Their emitters share the 4 MHz carrier, so the cell measures one robot per time
    # slot, in the order slot_order (default: robot_namespaces; a robot may appear more than once),
    # or the scenario's irlps_slots. Per robot: (its slots per cycle) / (len(order) x slot_s) Hz.
    # (robot_namespaces and slot_order default to empty lists, which a params file cannot write.)
    slot_s: 0.1                     # slot length [s]; >= ~35 ms so the F4 settles to 1e-3
    slot_guard_s: 0.001             # DPOAs read this long before the slot's end [s]
    pose_wait_s: 0.25               # wait this long for a pose after a readout, then give up
    # The default system: one 3 m x 3 m basic cell centred on the 3 m x 2 m table, 3 m ceiling.
    cell_center_m: [1.5, 1.0]
    cell_side_m: 3.0
    ceiling_height_m: 3.0
    # Four corners, then the centre (RP5, the main receiver when the robot is near the centre).
    receiver_positions_m: [0.0, -0.5, 3.0,
                           3.0, -0.5, 3.0,
                           3.0, 2.5, 3.0,
                           0.0, 2.5, 3.0,
                           1.5, 1.0, 3.0]
    receiver_ids: [1, 2, 3, 4, 5]
    main_receiver_id: -1            # -1 = best signal; 5 = the centre RP5 wherever it is above
                                    # threshold (the paper's Section VII; docs/irlps.md)
    emitter_offset_m: [0.0, 0.0, 0.5]   # IRED on base_link, 0.5 m above the floor (Table I)
    seed: -1                        # -1 = random noise; >= 0 reproducible
    frame_id: map
    pose_timeout_s: 1.0
    coverage_grid_m: 0.05           # resolution of the latched /irlps/coverage grid
    coverage_margin_m: 0.0
    wall_margin_m: 0.0              # the paper leaves 0.7 m along walls uncovered
    apply_f4_lag: true              # first-order F4 lag of a moving robot (Section V-B)
    diagnostics_period_s: 1.0
    blackout: false                 # fault injection, settable at run time: no receiver gets any emitter
