"""Differential-drive ground truth along a scenario trajectory and noisy wheel odometry."""
