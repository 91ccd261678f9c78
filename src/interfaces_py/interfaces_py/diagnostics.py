"""Diagnostics helpers: counting what a node dropped and why, and building DiagnosticStatus."""

from __future__ import annotations

from collections import Counter

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels


class DropCounter:
    """Counts dropped inputs by reason (pure: no ROS)."""

    def __init__(self) -> None:
        self.by_reason: Counter[str] = Counter()

    def count(self, reason: str, n: int = 1) -> None:
        self.by_reason[reason] += n

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def as_values(self, prefix: str = 'dropped') -> dict[str, int]:
        values = {f'{prefix}_total': self.total}
        values.update({f'{prefix}.{reason}': n for reason, n in sorted(self.by_reason.items())})
        return values


def make_status(name: str, level: int, message: str, values: dict, hardware_id: str = ''):
    """A diagnostic_msgs/DiagnosticStatus with its key/values rendered as strings."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    status = DiagnosticStatus()
    status.level = bytes([level])
    status.name = name
    status.message = message
    status.hardware_id = hardware_id
    status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return status


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def make_array(stamp, statuses: list):
    from diagnostic_msgs.msg import DiagnosticArray

    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = list(statuses)
    return arr
