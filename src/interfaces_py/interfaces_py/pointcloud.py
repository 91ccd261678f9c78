"""Pack and unpack record batches to and from ``sensor_msgs/PointCloud2``.

No ``sensor_msgs_py`` wheel exists, so this is our own small codec on numpy structured arrays. The
byte-level work (``layout_from_bytes`` / ``decode_bytes``) is pure numpy and is what the tests
hammer with arbitrary bytes; ``pack`` / ``unpack`` wrap it for the ROS message.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .errors import LayoutError
from .layouts import POINTFIELD_NAMES, Layout, _NUMPY_OF

_SIZE_OF = {k: np.dtype(v).itemsize for k, v in _NUMPY_OF.items()}


def encode(layout: Layout, records: np.ndarray) -> bytes:
    """Serialise a batch to the packed little-endian bytes of ``layout``.

    ``records`` may be any structured array holding (at least) the layout's fields; they are cast
    field by field, so a missing field is an error rather than silent zeros.
    """
    if records.dtype.names is None:
        raise LayoutError(f'{layout.name}: expected a structured array, got dtype {records.dtype}')
    out = np.empty(records.shape[0] if records.ndim else 1, dtype=layout.dtype)
    for f in layout.fields:
        if f.name not in records.dtype.names:
            raise LayoutError(f'{layout.name}: records lack field {f.name!r}', f.name)
        out[f.name] = records[f.name]
    return out.tobytes()


def decode_bytes(layout: Layout, data: bytes | memoryview, fields: Sequence[tuple[str, int, int, int]],
                 *, width: int, height: int, point_step: int, row_step: int,
                 is_bigendian: bool = False) -> np.ndarray:
    """Decode raw PointCloud2 content into a packed batch of ``layout``.

    ``fields`` is a sequence of ``(name, offset, datatype, count)``. Raises ``LayoutError`` naming
    the field (or ``data``/``point_step``/...) for anything that does not match; never returns
    garbage.
    """
    where = layout.topic
    by_name: dict[str, tuple[int, int, int]] = {}
    for name, offset, datatype, count in fields:
        by_name.setdefault(name, (offset, datatype, count))
    for dim, value in (('width', width), ('height', height), ('point_step', point_step),
                       ('row_step', row_step)):
        if value < 0:
            raise LayoutError(f'{where}: {dim} is negative ({value})', dim)
    n = width * height
    if n == 0:
        for f in layout.fields:
            _check_field(layout, f, by_name, point_step if point_step else None)
        return layout.empty(0)
    if point_step <= 0:
        raise LayoutError(f'{where}: point_step is {point_step} for {n} points', 'point_step')
    if row_step < point_step * width:
        raise LayoutError(f'{where}: row_step {row_step} < point_step {point_step} x width {width}',
                          'row_step')
    expected = row_step * height
    if len(data) != expected:
        raise LayoutError(f'{where}: data holds {len(data)} bytes, row_step x height = {expected}'
                          f' ({"truncated" if len(data) < expected else "oversized"})', 'data')
    endian = '>' if is_bigendian else '<'
    names, formats, offsets = [], [], []
    for f in layout.fields:
        offset = _check_field(layout, f, by_name, point_step)
        names.append(f.name)
        formats.append(endian + _NUMPY_OF[f.datatype])
        offsets.append(offset)
    view_dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                           'itemsize': point_step})
    raw = np.frombuffer(bytes(data), dtype=np.uint8).reshape(height, row_step)
    rows = np.ascontiguousarray(raw[:, :point_step * width]).reshape(-1)
    view = rows.view(view_dtype)
    out = layout.empty(n)
    for f in layout.fields:
        out[f.name] = view[f.name]
        if f.integral:
            values = out[f.name]
            if not np.all(np.isfinite(values)) or np.any(values != np.floor(values)) \
                    or np.any(values < 0):
                raise LayoutError(f'{where}: field {f.name!r} must hold non-negative integer '
                                  f'values (timer ticks)', f.name)
    return out


def _check_field(layout: Layout, f, by_name: dict, point_step: int | None) -> int:
    where = layout.topic
    if f.name not in by_name:
        raise LayoutError(f'{where}: field {f.name!r} is missing (expected '
                          f'{POINTFIELD_NAMES[f.datatype]})', f.name)
    offset, datatype, count = by_name[f.name]
    if datatype != f.datatype:
        got = POINTFIELD_NAMES.get(datatype, f'unknown datatype {datatype}')
        raise LayoutError(f'{where}: field {f.name!r} has datatype {got}, expected '
                          f'{POINTFIELD_NAMES[f.datatype]}', f.name)
    if count != 1:
        raise LayoutError(f'{where}: field {f.name!r} has count {count}, expected 1', f.name)
    if offset < 0 or (point_step is not None and offset + _SIZE_OF[datatype] > point_step):
        raise LayoutError(f'{where}: field {f.name!r} at offset {offset} does not fit in '
                          f'point_step {point_step}', f.name)
    return offset


def pack(layout: Layout, records: np.ndarray, *, stamp, frame_id: str):
    """Build a ``sensor_msgs/PointCloud2`` holding ``records`` in ``layout``."""
    from sensor_msgs.msg import PointCloud2, PointField

    data = encode(layout, records)
    dtype = layout.dtype
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height = 1
    msg.width = len(data) // dtype.itemsize
    msg.fields = [PointField(name=f.name, offset=dtype.fields[f.name][1], datatype=f.datatype,
                             count=1) for f in layout.fields]
    msg.is_bigendian = False
    msg.point_step = dtype.itemsize
    msg.row_step = dtype.itemsize * msg.width
    msg.data = data
    msg.is_dense = True
    return msg


def pack_bytes(layout: Layout, records: np.ndarray, *, stamp, frame_id: str) -> bytes:
    """The message of :func:`pack`, serialized (``interfaces_py.wire``): what a publisher's
    ``publish`` takes, for a node that publishes at sensor rate. ``stamp``: anything with
    ``sec`` and ``nanosec``."""
    from . import wire

    c = wire.message_classes()
    field_cls = c['sensor_msgs/msg/PointField']
    data = np.frombuffer(encode(layout, records), dtype=np.uint8)
    dtype = layout.dtype
    width = len(data) // dtype.itemsize
    return wire.encode(c['sensor_msgs/msg/PointCloud2'](
        header=wire.header(stamp.sec, stamp.nanosec, frame_id), height=1, width=width,
        fields=[field_cls(name=f.name, offset=dtype.fields[f.name][1], datatype=f.datatype,
                          count=1) for f in layout.fields],
        is_bigendian=False, point_step=dtype.itemsize, row_step=dtype.itemsize * width,
        data=data, is_dense=True))


def unpack(layout: Layout, msg) -> np.ndarray:
    """Decode a ``sensor_msgs/PointCloud2`` into a packed batch of ``layout`` (LayoutError on
    any mismatch)."""
    return decode_bytes(layout, memoryview(msg.data).cast('B') if not isinstance(msg.data, bytes)
                        else msg.data,
                        [(f.name, f.offset, f.datatype, f.count) for f in msg.fields],
                        width=msg.width, height=msg.height, point_step=msg.point_step,
                        row_step=msg.row_step, is_bigendian=msg.is_bigendian)


def nonfinite_fields(records: np.ndarray) -> list[str]:
    """Names of the float fields holding NaN or Inf somewhere in the batch."""
    bad = []
    for name in records.dtype.names or ():
        column = records[name]
        if column.dtype.kind == 'f' and not np.all(np.isfinite(column)):
            bad.append(name)
    return bad
