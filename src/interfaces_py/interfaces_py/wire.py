"""Messages decoded straight from their serialized (CDR) bytes, without rclpy's message objects.

Why: rclpy turns every received message into Python message objects in C (``convert_to_py``),
then the callback reads a dozen numbers out of them. Measured on this machine (README,
"Where the live CPU goes"): taking a PoseWithCovarianceStamped as an rclpy object costs ~250 µs
of the subscriber's CPU, taking its serialized bytes ~130 µs, and ``rosbags`` (the maintained
pure-Python rosbag2/CDR library this project records with) deserializes those bytes in 8–18 µs
where ``rclpy.serialization.deserialize_message`` needs 25–43 µs. So a node subscribes with
``raw=True`` and decodes with ``rosbags``; the callback gets a ``rosbags`` message dataclass with
the same field names as the rclpy message (``header.stamp.sec``, ``pose.pose.position.x``,
``fields``, ``data`` ...), which every reader in this project already takes (duck-typed).

What a callback may not assume: that the message is an instance of the rclpy class, or that its
arrays are ``array.array`` (``rosbags`` gives numpy arrays, like rclpy's fixed-size arrays). A
payload that is not valid CDR of the subscribed type (only a broken driver can send one: DDS
matches the type name) raises :class:`WireError`, which names the topic and the type.
"""

from __future__ import annotations

from typing import Any, Callable

import os

__all__ = ['DECODED_TYPES', 'WIRE_DECODE_ENV', 'WireError', 'decoder_for', 'type_name', 'wire_decoding_enabled']

WIRE_DECODE_ENV = 'BEAMS_WIRE_DECODE'


def wire_decoding_enabled() -> bool:
    """False when ``BEAMS_WIRE_DECODE`` is ``off`` / ``0`` / ``false`` (rclpy's message objects,
    for comparison in benchmarks); on by default."""
    return os.environ.get(WIRE_DECODE_ENV, 'on').strip().lower() not in ('off', '0', 'false', 'no')


class WireError(ValueError):
    """Bytes on a topic that are not a valid serialized message of its type."""


def type_name(msg_type) -> str:
    """'geometry_msgs/msg/PoseWithCovarianceStamped' of an rclpy message class."""
    package = msg_type.__module__.split('.')[0]
    return f'{package}/msg/{msg_type.__name__}'


_STORE = None


def _store():
    """The Jazzy type store of ``rosbags`` (built once per process, ~80 ms)."""
    global _STORE
    if _STORE is None:
        from rosbags.typesys import Stores, get_typestore
        _STORE = get_typestore(Stores.ROS2_JAZZY)
    return _STORE


# The streams a node takes at sensor rate, whose readers here are checked to take the decoded
# dataclass (tests/unit/test_wire.py). Other types (a coverage grid, diagnostics) are rare and
# keep rclpy's objects: their readers may rely on them (e.g. ``list(grid.data)`` of ints).
DECODED_TYPES = frozenset({'nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseWithCovarianceStamped',
                           'sensor_msgs/msg/PointCloud2'})


def decoder_for(msg_type, topic: str = '') -> Callable[[bytes], Any] | None:
    """A function bytes -> message of ``msg_type`` (a ``rosbags`` dataclass), or None for a
    type outside ``DECODED_TYPES`` (the caller then takes rclpy's objects)."""
    name = type_name(msg_type)
    if name not in DECODED_TYPES:
        return None
    store = _store()
    deserialize = store.deserialize_cdr

    def decode(data: bytes):
        try:
            return deserialize(data, name)
        except Exception as exc:     # rosbags raises SerdeError, struct.error, IndexError ...
            raise WireError(f'{topic or "subscription"}: {len(data)} bytes that are not a '
                            f'serialized {name} ({type(exc).__name__}: {exc})') from exc

    return decode


def message_classes() -> dict[str, type]:
    """{'geometry_msgs/msg/Pose': dataclass, ...}: the message classes of the Jazzy type store, to
    build an outgoing message with (a plain dataclass: ~2 µs for a pose where rclpy's object,
    whose setters check every field, takes ~30 µs)."""
    return _store().types


def header(sec: int, nanosec: int, frame_id: str):
    """A std_msgs/Header of :func:`message_classes` (the part every outgoing message shares)."""
    c = _store().types
    return c['std_msgs/msg/Header'](
        stamp=c['builtin_interfaces/msg/Time'](sec=int(sec), nanosec=int(nanosec)),
        frame_id=frame_id)


def encode(msg) -> bytes:
    """The serialized CDR of a message built from :func:`message_classes` — what rclpy's
    ``Publisher.publish`` takes as bytes, skipping its own conversion of a Python message."""
    return bytes(_store().serialize_cdr(msg, msg.__msgtype__))
