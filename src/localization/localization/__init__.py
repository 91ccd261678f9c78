"""ToTal triangulation, bearing least squares, TDOA Gauss-Newton and the EKF fusing bearings, range differences and odometry."""
