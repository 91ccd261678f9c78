# BeAMS beacons (one beacon_node process per beacon; start each with -r __node:=beacon_<id>).
# EUROBOT-like table 3 m x 2 m (x along the 3 m side, origin at a corner); beacons on posts just
# outside the four corners, emitters 0.35 m high -- the geometry and power of
# config/scenario_default.yaml. Codes C_1..C_4 of the 5-code family
# C_i = 1^i 0 1^(10-i) 0 (eq. 6); C_5 is left for a fifth beacon.
/**:
  ros__parameters:
    n_codes: 5
    bit_period_s: 3.08e-05      # T_b = 14 periods of the 455 kHz carrier
    power: 0.08                 # W/sr (scenario_default); 0.04 W/sr already gives 20 bits at 6 m
    initial_phase: -1.0         # random: beacons are not synchronised
    startup_check_s: 0.5

/**/beacon_1:
  ros__parameters:
    id: 1
    code_index: 1
    position: [-0.062, -0.062, 0.35]
    clock_drift_ppm: 12.0
/**/beacon_2:
  ros__parameters:
    id: 2
    code_index: 2
    position: [-0.062, 2.062, 0.35]
    clock_drift_ppm: -20.0
/**/beacon_3:
  ros__parameters:
    id: 3
    code_index: 3
    position: [3.062, 2.062, 0.35]
    clock_drift_ppm: 5.0
/**/beacon_4:
  ros__parameters:
    id: 4
    code_index: 4
    position: [3.062, -0.062, 0.35]
    clock_drift_ppm: -8.0
