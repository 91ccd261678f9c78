# BeAMS turret sensor node (beams_sensor turret_sensor_node). Units: m, s, deg where named.
/**/turret_sensor_node:
  ros__parameters:
    source: simulate            # simulate | edges (decode beams/edges from a real driver)
    # Turret offset on base_link [m] and the code bit period: with a scenario (the orchestrator
    # passes scenario_file) its robot's turret_offset and beams.bit_period_s decide them and these
    # values yield; they serve a node started without one.
    mount_x: 0.0
    mount_y: 0.0
    mount_z: 0.35               # same height as the beacon emitters
    timer_hz: 625000.0          # common timer (Section IV-B)
    ticks_per_turn: 62400       # 400 half-steps x 156
    bit_period_s: 3.08e-05
    separation_bits: 4.0        # edge-group timeout: 4 bits = 0.44 deg
    tolerance_bits: 0.4
    max_bad_durations: 0        # any bad duration with one code = invalid (rejected)
    min_votes: 1
    min_checksums: 0            # 1 = the paper's checksum (two bursts summing to 2 Nc); costs
                                # 17 % of the detections at 6 m (docs/beams.md, Decoder)
    first_edge_slack_bits: 4.0
    fov_sigma_deg: 1.0          # optical power curve width
    threshold_w_m2: 0.00059     # receiver threshold P_th (20-bit window at 6 m for 40 mW/sr)
    and_hypothesis: true        # bursts < 56 % of T0 do not trigger (Section VII-E)
    min_burst_s: 1.7248e-05
    first_edge_sigma_s: 2.5e-05 # AGC: noisy first edge -> sigma(Phi_b) ~ 0.045 deg
    edge_sigma_s: 1.5e-06
    first_edge_delay_s: 0.0
    noise_burst_rate_hz: 0.0
    publish_edges: false
    seed: -1                    # negative: random
    ground_truth_timeout_s: 0.5
    max_catch_up_revolutions: 3
    diagnostics_period_s: 1.0
    # Fault injection (simulation only; dynamic ones can be set at run time) and motor slip.
    # occluded_beacons: [3, 4]  # beacon ids hidden from the turret (default: none; dynamic)
    reflection_rate: 0.0        # share of detections that are mirror images (shiny wall)
    reflection_wall: [0.0, 2.3, 3.0, 2.3]   # mirror line x1, y1, x2, y2 in map [m]
    reflection_gain: 0.5        # image intensity over the beacon's
    turret_speed_error: 0.0     # true turret speed error (0.01 = 1 % fast)
    turn_rate_correction: true  # angles from the measured ticks per turn (optical switch)
    turn_rate_window: 8         # zero-reference periods averaged for that measurement
    ground_truth_wait_s: 0.25   # longest wait of the capture for the ground truth [s]; then
                                # extrapolated (a loaded machine), counted: chunks_extrapolated

# The simulated turret alone (beams_sensor turret_simulator): publishes the capture stream its PIC
# would latch on beams/edges, for a turret_sensor_node with source: edges to decode (the default
# system runs the pair, so every run exercises the real-driver path). Its physics must be the
# turret's: keep the receiver values below equal to the decoder's model above unless you mean
# to simulate a turret that differs from what the decoder assumes.
/**/turret_simulator:
  ros__parameters:
    mount_x: 0.0                # with a scenario: its robot's turret_offset decides
    mount_y: 0.0
    mount_z: 0.35
    timer_hz: 625000.0
    ticks_per_turn: 62400
    bit_period_s: 3.08e-05      # with a scenario: beams.bit_period_s decides
    fov_sigma_deg: 1.0
    threshold_w_m2: 0.00059
    and_hypothesis: true
    min_burst_s: 1.7248e-05
    first_edge_sigma_s: 2.5e-05
    edge_sigma_s: 1.5e-06
    first_edge_delay_s: 0.0
    noise_burst_rate_hz: 0.0
    seed: -1
    ground_truth_timeout_s: 0.5
    max_catch_up_revolutions: 3
    diagnostics_period_s: 1.0
    reflection_rate: 0.0
    reflection_wall: [0.0, 2.3, 3.0, 2.3]
    reflection_gain: 0.5
    turret_speed_error: 0.0
    ground_truth_wait_s: 0.25
