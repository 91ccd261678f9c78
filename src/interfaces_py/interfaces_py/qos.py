"""QoS profiles, defined once.

Sensor streams follow REP-2003: the publisher uses the system default (reliable), subscribers use
SensorDataQoS (best effort, small depth) -- a compatible pair that never blocks a driver on a slow
consumer. Maps and layouts (beacon map, coverage grid, markers) are reliable + transient_local on
both sides, so a node started late still receives them.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

SENSOR_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
SENSOR_SUB = qos_profile_sensor_data
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# A late subscriber receives the stored sample of *every* latched publisher at once (one per beacon
# node): a reader depth of 1 would keep only the last of them, so the reader side is deeper.
LATCHED_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
