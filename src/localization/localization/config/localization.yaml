# Localization node (localization/localization_node). robot_localization users will recognise the
# names: frames, sensor_timeout, history_length, a Mahalanobis gate, process noise.
/**/localization:
  ros__parameters:
    map_frame: map
    odom_frame: odom
    base_link_frame: base_link
    turret_frame: beams_turret
    use_beams: true
    use_irlps: true
    # Sensor mounting on base_link. With a scenario (the orchestrator passes scenario_file) the
    # scenario's robot section decides them and these values yield (see the README, "Your own
    # site"); they serve a node started without one.
    turret_offset: [0.0, 0.0, 0.0]        # x [m], y [m], yaw [rad]
    emitter_offset: [0.0, 0.0, 0.5]       # x, y, z [m]
    # Odometry increment noise (alpha1..alpha5: rad^2/rad, rad^2/m, m^2/m, m^2/rad, m^2/m): left
    # unset, it is derived from the scenario's noise.odometry with a 1.5x margin (the default
    # scenario's 1 cm/m, 0.01 rad/rad, 0.005 rad/m give [1.5e-4, 3.75e-5, 1.5e-4, 1e-6, 1.5e-6]).
    # Set it to tune the filter by hand; an explicit value wins over the scenario's.
    # process_noise_alphas: [1.5e-4, 3.75e-5, 1.5e-4, 1.0e-6, 1.5e-6]
    process_noise_floor: [1.0e-8, 1.0e-8]  # q_xy [m^2/s], q_theta [rad^2/s]
    mahalanobis_gate_probability: 0.999
    history_length: 2.0                    # s of rewind/replay for late measurements
    max_future_stamp_s: 0.5
    max_stamp_age_s: 5.0
    sensor_timeout: 1.0                    # s without an absolute fix -> dead_reckoning
    kidnap_window_s: 0.5
    kidnap_min_rejections: 10
    kidnap_reject_fraction: 0.8
    bearing_variance_floor: 0.0
    stream_timeout_s: 1.0                  # an input silent for longer = degraded mode
    diagnostics_period_s: 1.0
