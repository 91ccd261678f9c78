# robot_sim: ground truth + wheel odometry. Trajectory, initial pose and odometry noise come from
# the scenario file (scenario_file, passed by the system file).
/**/robot_sim:
  ros__parameters:
    rate_hz: 50.0
    seed: -1
    publish_odom: true
