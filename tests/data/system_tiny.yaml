# A tiny system for the orchestrator tests: one robot_sim process.
system:
  name: tiny
  scenario: ../../config/scenario_default.yaml
  startup_timeout_s: 30
  expect_topics: [/odom, /ground_truth/odom]
  nodes:
    - name: robot_sim
      package: robot_sim
      executable: robot_sim_node
      scenario: true
      parameters: {rate_hz: 20.0, seed: 3}
      restart: {policy: on-failure, max_restarts: 2, backoff_s: 0.2}
