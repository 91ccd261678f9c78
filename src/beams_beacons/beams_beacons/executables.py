"""The node executables of this package (setup.py console_scripts).

Each installs its stop handler before the node's module (rclpy, numpy, ...) is imported, so a
SIGINT during the first second of start-up is a clean stop (``interfaces_py.runner.lazy_main``).
"""

from interfaces_py.runner import lazy_main

beacon_node = lazy_main('beams_beacons.beacon_node', 'BeaconNode')
