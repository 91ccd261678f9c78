"""Topic names of the whole system, defined once.

Per-robot topics are *relative* names, so that starting a robot's nodes in a namespace
(``-r __ns:=/robot1``) moves them to ``/robot1/...``. Infrastructure shared by every robot (the
beacons, the IR-LPS coverage map, markers, diagnostics) uses absolute names: BeAMS' one-way channel
serves any number of robots from one set of beacons.
"""

# Shared infrastructure (absolute).
BEACONS = '/beams/beacons'
COVERAGE = '/irlps/coverage'
MARKERS = '/markers'
DIAGNOSTICS = '/diagnostics'

# Per robot (relative).
EDGES = 'beams/edges'
BEARINGS = 'beams/bearings'
DPOA = 'irlps/dpoa'
ODOM = 'odom'
GROUND_TRUTH = 'ground_truth/odom'
POSE = 'localization/pose'
ODOMETRY = 'localization/odometry'
TRIANGULATED_POSE = 'beams/triangulated_pose'
IRLPS_POSITION = 'irlps/position'
INITIAL_POSE = 'initialpose'
