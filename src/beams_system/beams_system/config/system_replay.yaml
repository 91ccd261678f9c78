# Re-running the localization on a recording: the localization node alone, its inputs coming from
# `beams-bag play` (bearings, DPOAs, odometry, beacon map) and its clock from the recording's
# /clock. Start it with --use-sim-time, then play the inputs (and the ground truth, which the
# orchestrator scores the new poses against):
#
#   beams-system run --system config/system_replay.yaml --use-sim-time --report out/replay.json &
#   beams-bag play rec/ --topics /beams/beacons /beams/bearings /irlps/dpoa /odom /ground_truth/odom
#
# Tune it with --param localization.NAME=VALUE as with the live system.
system:
  name: replay
  scenario: scenario_default.yaml
  startup_timeout_s: 30
  expect_topics: [/localization/pose]
  nodes:
    - name: localization
      package: localization
      executable: localization_node
      params_files: [localization.yaml]
      scenario: true
      restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}
