"""Reading rosbag2 recordings (``metadata.yaml`` + MCAP storage): pure functions, no rclpy node.

``beams-bag record`` and ``beams-system run --record`` write them (through ``rosbags``, see
recorder.py); ``beams-bag play`` republishes them; an offline pipeline can feed them straight
into the cores::

    from beams_system.recording import read_recording, recording_info

    info = recording_info('rec/')                       # topics, types, counts, QoS, time span
    for m in read_recording('rec/', topics=['/odom', '/beams/bearings']):
        m.topic, m.type, m.stamp_ns, m.message          # message: the rclpy message object

``stamp_ns`` is the time the recorder received the message (rosbag2's log time, ns since the
epoch, on the recorder's clock); the message keeps its own ``header.stamp``. Messages come in
``stamp_ns`` order. Deserialisation uses ``rclpy.serialization`` with the installed message
classes (the same the nodes use): only rclpy's C extension is loaded, no context, no DDS.

Every problem with the input is a ``RecordingError`` (a ``ConfigError``) naming the path and what
is wrong, e.g. a directory without ``metadata.yaml``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

from interfaces_py.errors import ConfigError

# The rosbag2 metadata version Jazzy's rosbag2 writes (BagMetadata::version 8): its ``ros2 bag
# info`` reads it; version 9 (QoS as a YAML list) is a later distribution's.
ROSBAG2_VERSION = 8
STORAGE = 'mcap'


class RecordingError(ConfigError):
    """A path that is not a readable rosbag2 recording, or a request it cannot satisfy."""


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type: str
    count: int
    offered_qos: tuple        # rosbags.interfaces.Qos of the publishers seen when recording
    type_hash: str = ''

    @property
    def latched(self) -> bool:
        """Every recorded publisher offered transient_local (maps, layouts, markers)."""
        from rosbags.interfaces import QosDurability

        return bool(self.offered_qos) and all(q.durability == QosDurability.TRANSIENT_LOCAL
                                              for q in self.offered_qos)

    @property
    def best_effort(self) -> bool:
        from rosbags.interfaces import QosReliability

        return any(q.reliability == QosReliability.BEST_EFFORT for q in self.offered_qos)


@dataclass(frozen=True)
class RecordingInfo:
    path: Path
    storage_files: tuple[Path, ...]
    version: int
    storage: str
    start_ns: int             # log time of the first message
    end_ns: int               # log time of the last message
    message_count: int
    topics: dict[str, TopicInfo]
    ros_distro: str | None

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9

    @property
    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.storage_files if f.exists())

    def as_dict(self) -> dict:
        """JSON-ready summary (``beams-bag info --json``, the run report's ``recording``)."""
        return {'path': str(self.path), 'version': self.version, 'storage': self.storage,
                'files': [str(f.name) for f in self.storage_files],
                'size_bytes': self.size_bytes, 'duration_s': self.duration_s,
                'start_ns': self.start_ns, 'message_count': self.message_count,
                'topics': {t.name: {'type': t.type, 'count': t.count, 'latched': t.latched}
                           for t in self.topics.values()}}


class RecordedMessage(NamedTuple):
    topic: str
    type: str                 # e.g. 'sensor_msgs/msg/PointCloud2'
    stamp_ns: int             # log (receive) time, ns since the epoch
    message: object           # the rclpy message, or its CDR bytes with raw=True


def message_class(type_name: str):
    """The installed rclpy message class of ``'pkg/msg/Name'``; RecordingError if there is none."""
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise RecordingError(f'{type_name!r}: not a ROS 2 message type name (pkg/msg/Name)')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as exc:
        raise RecordingError(f'message type {type_name} is not installed ({exc}); install its '
                             f'pinned ros-* package') from exc


def _check_dir(path: Path) -> None:
    if not path.exists():
        raise RecordingError(f'{path}: no such recording (expected a rosbag2 directory with '
                             f'metadata.yaml)')
    if path.is_file():
        hint = (f'give the rosbag2 directory around it ({path.parent})'
                if path.suffix == '.mcap' else 'give a rosbag2 directory')
        raise RecordingError(f'{path}: is a file, not a rosbag2 recording directory: {hint}')
    if not (path / 'metadata.yaml').is_file():
        raise RecordingError(f'{path}: not a rosbag2 recording: no metadata.yaml in it (record '
                             f'one with `beams-bag record DIR` or `beams-system run --record '
                             f'DIR`)')


def _open(path: Path):
    """An open rosbags Reader of ``path``, every rosbags error turned into a RecordingError."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    _check_dir(path)
    reader = Reader(path)
    try:
        reader.open()
    except (ReaderError, OSError, ValueError, KeyError) as exc:
        raise RecordingError(f'{path}: unreadable rosbag2 recording: {exc}') from exc
    return reader


def recording_info(path: str | Path) -> RecordingInfo:
    """What a recording holds: per topic its type, message count and offered QoS; the time span."""
    import yaml

    path = Path(path)
    reader = _open(path)
    try:
        meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        topics: dict[str, TopicInfo] = {}
        for c in reader.connections:
            old = topics.get(c.topic)
            if old is not None and old.type != c.msgtype:
                raise RecordingError(f'{path}: topic {c.topic} recorded with two types '
                                     f'({old.type}, {c.msgtype})')
            count = c.msgcount + (old.count if old else 0)
            qos = tuple(c.ext.offered_qos_profiles) + (old.offered_qos if old else ())
            topics[c.topic] = TopicInfo(c.topic, c.msgtype, count, qos, c.digest)
        count = reader.message_count
        files = tuple(path / Path(p).name for p in meta.get('relative_file_paths', []))
        return RecordingInfo(path, files, int(meta['version']), str(meta['storage_identifier']),
                             reader.start_time if count else 0,
                             reader.end_time - 1 if count else 0, count, topics,
                             reader.ros_distro)
    finally:
        reader.close()


def select_topics(info: RecordingInfo, topics: Iterable[str] | None) -> list[str]:
    """The recorded topics named by ``topics`` (all when None); RecordingError naming any that the
    recording does not hold. A name without a leading slash is taken as absolute."""
    if topics is None:
        return sorted(info.topics)
    wanted = [t if t.startswith('/') else '/' + t for t in topics]
    missing = [t for t in wanted if t not in info.topics]
    if missing:
        raise RecordingError(f'{info.path}: no topic {", ".join(missing)} in the recording '
                             f'(it holds {", ".join(sorted(info.topics))})')
    return list(dict.fromkeys(wanted))


def read_recording(path: str | Path, topics: Iterable[str] | None = None,
                   start_ns: int | None = None, stop_ns: int | None = None,
                   raw: bool = False) -> Iterator[RecordedMessage]:
    """Yield the recorded messages of ``topics`` (all when None) in log-time order.

    start_ns/stop_ns: absolute log-time bounds [start, stop). raw=True yields the CDR bytes
    instead of message objects (what a republisher needs: no decode/encode round trip)."""
    from rclpy.serialization import deserialize_message

    path = Path(path)
    info = recording_info(path)
    names = set(select_topics(info, topics))
    classes = {} if raw else {t: message_class(info.topics[t].type) for t in names}
    reader = _open(path)
    try:
        conns = [c for c in reader.connections if c.topic in names]
        if not conns:
            return
        for conn, stamp, data in reader.messages(conns, start=start_ns, stop=stop_ns):
            msg = bytes(data) if raw else deserialize_message(bytes(data), classes[conn.topic])
            yield RecordedMessage(conn.topic, conn.msgtype, stamp, msg)
    finally:
        reader.close()
