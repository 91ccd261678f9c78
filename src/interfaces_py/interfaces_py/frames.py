"""Frame ids (REP-105): ``map`` is fixed to the table/room, ``odom`` is the wheel-odometry frame,
``base_link`` is the robot centre. The turret and the IR emitter are mounted at configurable
offsets on ``base_link``."""

MAP = 'map'
ODOM = 'odom'
BASE_LINK = 'base_link'
TURRET = 'beams_turret'
EMITTER = 'irlps_emitter'
