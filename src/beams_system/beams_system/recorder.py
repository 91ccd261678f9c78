"""Recording every topic of a running graph into a rosbag2 directory (metadata.yaml + MCAP).

rosbag2 has no wheel; ``rosbags`` (pure Python) writes the same format: one MCAP file with the
``ros2`` profile, each channel's schema the ``ros2msg`` definition of its type (what Foxglove and
``ros2 bag info`` read), and a ``metadata.yaml`` of rosbag2 version 8 (Jazzy). Messages are taken
serialised (``raw=True`` subscriptions): the CDR bytes on the wire go to the file unchanged, no
decode/encode round trip.

Topics are discovered while recording (new publishers appear as nodes start or restart), each
subscribed with a QoS every one of its publishers is compatible with, as ``ros2 bag record``
does: transient_local when they all latch (so a map published before the recorder started is
still recorded), best effort as soon as one of them is best effort. The messages a publisher
sends before its match with the recorder (~50 ms after discovery) are not recorded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .recording import ROSBAG2_VERSION, RecordingError, message_class

NODE_NAME = 'beams_bag_recorder'
# /clock is re-created by the player from the recording's own time line (beams-bag play).
NOT_RECORDED = ('/clock',)


def _to_rosbags_qos(profile):
    """rclpy QoSProfile (as discovery reports a publisher's) -> rosbags Qos for metadata.yaml."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def t(d) -> QosTime:
        ns = int(d.nanoseconds)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               t(profile.deadline), t(profile.lifespan), QosLiveliness(int(profile.liveliness)),
               t(profile.liveliness_lease_duration), bool(profile.avoid_ros_namespace_conventions))


def subscription_qos(publisher_profiles: list) -> QoSProfile:
    """A subscription QoS compatible with every given publisher QoS (see the module doc)."""
    latched = bool(publisher_profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles)
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in publisher_profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      # latched: one stored sample per publisher arrives at once (beacon maps)
                      depth=256 if latched else 200,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def system_topics(namespaces: Iterable[str] = ('/',)) -> dict[str, tuple[str, bool]]:
    """This project's own topics (interfaces_py.topics) for the given robot namespaces:
    {name: (type, latched)}. ``beams-system run --record`` subscribes to them from the start, so
    that the first messages of a node are not lost while the recorder discovers its topics."""
    from interfaces_py import topics as t

    cloud, odom = 'sensor_msgs/msg/PointCloud2', 'nav_msgs/msg/Odometry'
    pose = 'geometry_msgs/msg/PoseWithCovarianceStamped'
    out = {t.BEACONS: (cloud, True), t.COVERAGE: ('nav_msgs/msg/OccupancyGrid', True),
           t.MARKERS: ('visualization_msgs/msg/MarkerArray', True),
           t.DIAGNOSTICS: ('diagnostic_msgs/msg/DiagnosticArray', False)}
    for ns in namespaces or ('/',):
        for name, type_name in ((t.EDGES, cloud), (t.BEARINGS, cloud), (t.DPOA, cloud),
                                (t.ODOM, odom), (t.GROUND_TRUTH, odom), (t.POSE, pose),
                                (t.ODOMETRY, odom), (t.TRIANGULATED_POSE, pose),
                                (t.IRLPS_POSITION, pose), (t.INITIAL_POSE, pose)):
            out[ns.rstrip('/') + '/' + name] = (type_name, False)
    return out


def _same_policy(a: QoSProfile, b: QoSProfile) -> bool:
    return a.reliability == b.reliability and a.durability == b.durability


class Recorder(Node):
    """Writes every (or every listed) topic of the graph into ``path``; ``close()`` finishes it.

    ``path`` must not exist yet (a recording is never overwritten). ``expected``: topics to
    subscribe to before they are discovered, {name: (type, latched)} (see system_topics); their
    QoS is adapted once their publishers are known, like any other topic's."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None,
                 discovery_period_s: float = 0.1, node_name: str = NODE_NAME,
                 expected: dict[str, tuple[str, bool]] | None = None, **kwargs) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f'{self.path}: exists already; a recording is never '
                                 f'overwritten: give a new directory')
        super().__init__(node_name, **kwargs)
        self.wanted = None if topics is None else {t if t.startswith('/') else '/' + t
                                                   for t in topics}
        # Jazzy's message definitions; the type hash written is the one the graph announces.
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.path, version=ROSBAG2_VERSION,
                             storage_plugin=StoragePlugin.MCAP)
        self.writer.set_custom_data('recorded_by', 'beams-bag record (beams_system)')
        self.writer.open()
        # created once a topic's publishers are known, or at its first message if earlier
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, str] = {}
        self.types: dict[str, str] = {}
        self._subs: dict[str, tuple[object, QoSProfile]] = {}
        self._adapted: set[str] = set()               # QoS matched to the known publishers
        self.closed = False
        for topic, (type_name, latched) in (expected or {}).items():
            if self._wanted(topic) and self._type_ok(topic, type_name):
                self._subscribe(topic, type_name, subscription_qos(
                    [QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                                else DurabilityPolicy.VOLATILE)]))
        self._discover()
        self.create_timer(discovery_period_s, self._discover)

    def _wanted(self, topic: str) -> bool:
        return topic not in NOT_RECORDED and (self.wanted is None or topic in self.wanted)

    def _skip(self, topic: str, why: str) -> None:
        if topic not in self.skipped:
            self.skipped[topic] = why
            self.get_logger().warning(f'not recording {topic}: {why}')

    def _type_ok(self, topic: str, type_name: str) -> bool:
        if type_name not in self.typestore.fielddefs:
            self._skip(topic, f'type {type_name} unknown to the Jazzy type store (no message '
                              f'definition to write)')
            return False
        try:
            message_class(type_name)
        except RecordingError as exc:
            self._skip(topic, str(exc))
            return False
        return True

    def _subscribe(self, topic: str, type_name: str, profile: QoSProfile) -> None:
        old = self._subs.pop(topic, None)
        if old is not None:
            self.destroy_subscription(old[0])
        sub = self.create_subscription(message_class(type_name), topic,
                                       lambda data, t=topic: self._write(t, data), profile,
                                       raw=True)
        self._subs[topic] = (sub, profile)
        self.types[topic] = type_name
        self.counts.setdefault(topic, 0)

    def _discover(self) -> None:
        if self.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._adapted or topic in self.skipped or not self._wanted(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue              # only subscribers so far: nothing to record yet
            if len(types) != 1:
                self._skip(topic, f'published with several types {types}')
                continue
            type_name = types[0]
            if topic in self.types and self.types[topic] != type_name:
                if topic in self.connections:
                    self._skip(topic, f'now published as {type_name}, recorded as '
                                      f'{self.types[topic]}')
                    continue
                self.get_logger().warning(f'{topic}: published as {type_name}, not '
                                          f'{self.types[topic]}')
            elif topic not in self.types and not self._type_ok(topic, type_name):
                continue
            wanted_qos = subscription_qos([i.qos_profile for i in infos])
            current = self._subs.get(topic)
            if current is None or self.types[topic] != type_name or \
                    not _same_policy(current[1], wanted_qos):
                self._subscribe(topic, type_name, wanted_qos)
                self.get_logger().info(f'recording {topic} [{type_name}]')
            if topic not in self.connections:
                self._connection(topic)     # in the recording even if it never publishes
            self._adapted.add(topic)

    def _connection(self, topic: str):
        """The topic's rosbag2 connection, made at its first message with the QoS its
        publishers offer (metadata.yaml's offered_qos_profiles, which the player follows)."""
        type_name = self.types[topic]
        infos = self.get_publishers_info_by_topic(topic)
        msgdef, _ = self.typestore.generate_msgdef(type_name, ros_version=2)
        ours = self.typestore.hash_rihs01(type_name)
        announced = next((str(i.topic_type_hash) for i in infos
                          if str(i.topic_type_hash).startswith('RIHS01_')), '')
        if announced and announced != ours:
            self.get_logger().warning(f'{topic}: the graph announces type hash {announced}, '
                                      f'the Jazzy definition of {type_name} hashes to {ours}')
        # no publisher listed yet (the graph cache lags the data): what we subscribed with
        profiles = [i.qos_profile for i in infos] or [self._subs[topic][1]]
        conn = self.writer.add_connection(
            topic, type_name, msgdef=msgdef, rihs01=announced or ours,
            serialization_format='cdr',
            offered_qos_profiles=[_to_rosbags_qos(p) for p in profiles])
        self.connections[topic] = conn
        return conn

    def _write(self, topic: str, data: bytes) -> None:
        if self.closed:
            return
        conn = self.connections.get(topic) or self._connection(topic)
        self.writer.write(conn, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the MCAP file (index, summary) and write metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        for sub, _ in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        self.writer.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()
