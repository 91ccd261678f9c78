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


class Recorder(Node):
    """Writes every (or every listed) topic of the graph into ``path``; ``close()`` finishes it.

    ``path`` must not exist yet (a recording is never overwritten)."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None,
                 discovery_period_s: float = 0.1, node_name: str = NODE_NAME, **kwargs) -> None:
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
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, str] = {}
        self._subs = []
        self.closed = False
        self._discover()
        self.create_timer(discovery_period_s, self._discover)

    def _skip(self, topic: str, why: str) -> None:
        if topic not in self.skipped:
            self.skipped[topic] = why
            self.get_logger().warning(f'not recording {topic}: {why}')

    def _discover(self) -> None:
        if self.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.connections or topic in self.skipped or topic in NOT_RECORDED:
                continue
            if self.wanted is not None and topic not in self.wanted:
                continue
            if len(types) != 1:
                self._skip(topic, f'published with several types {types}')
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue              # only subscribers so far: nothing to record yet
            type_name = types[0]
            if type_name not in self.typestore.fielddefs:
                self._skip(topic, f'type {type_name} unknown to the Jazzy type store (no '
                                  f'message definition to write)')
                continue
            try:
                cls = message_class(type_name)
            except RecordingError as exc:
                self._skip(topic, str(exc))
                continue
            msgdef, _ = self.typestore.generate_msgdef(type_name, ros_version=2)
            ours = self.typestore.hash_rihs01(type_name)
            announced = next((i.topic_type_hash for i in infos
                              if str(i.topic_type_hash).startswith('RIHS01_')), '')
            if announced and str(announced) != ours:
                self.get_logger().warning(f'{topic}: the graph announces type hash {announced}, '
                                          f'the Jazzy definition of {type_name} hashes to {ours}')
            profiles = [i.qos_profile for i in infos]
            conn = self.writer.add_connection(
                topic, type_name, msgdef=msgdef, rihs01=str(announced or ours),
                serialization_format='cdr',
                offered_qos_profiles=[_to_rosbags_qos(p) for p in profiles])
            self.connections[topic] = conn
            self.counts[topic] = 0
            self._subs.append(self.create_subscription(
                cls, topic, lambda data, t=topic: self._write(t, data),
                subscription_qos(profiles), raw=True))
            self.get_logger().info(f'recording {topic} [{type_name}]')

    def _write(self, topic: str, data: bytes) -> None:
        if self.closed:
            return
        self.writer.write(self.connections[topic], self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the MCAP file (index, summary) and write metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        for sub in self._subs:
            self.destroy_subscription(sub)
        self._subs.clear()
        self.writer.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()
