"""Orchestrator (beams-system, in place of ROS launch), topic inspection CLI (beams-topic), run report and plot."""
