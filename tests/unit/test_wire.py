"""interfaces_py.wire: the decoded-from-CDR message is read exactly like rclpy's message object,
and the serialized messages the nodes publish are the messages rclpy would have built.

Every subscription of a ContainedNode takes the serialized bytes and decodes them with rosbags
(interfaces_py.wire); the readers of the project (pointcloud.unpack, the conversions, the input
gate) were written against rclpy's objects. These tests hold the two side by side on the same
serialized message, including the malformed ones the fuzzer sends, and check the containment of
bytes that are no message at all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from interfaces_py import layouts
from interfaces_py.containment import CallbackGuard
from interfaces_py.conversions import (fill_pose, odometry_bytes, odometry_to_pose2d,
                                       pose_with_covariance_bytes, pose_with_covariance_msg,
                                       pose_with_covariance_to_pose2d, seconds_to_stamp)
from interfaces_py.errors import LayoutError
from interfaces_py.input_gate import InputGate
from interfaces_py.pointcloud import pack, pack_bytes, unpack
from interfaces_py.wire import (DECODED_TYPES, WIRE_DECODE_ENV, WireError, decoder_for, type_name,
                                wire_decoding_enabled)


def _same_outcome(read, a, b):
    """read(a) and read(b) give equal values, or raise the same LayoutError text."""
    try:
        want = read(a)
    except LayoutError as exc:
        with pytest.raises(LayoutError) as got:
            read(b)
        assert str(got.value) == str(exc)
        return None
    have = read(b)
    if isinstance(want, np.ndarray):
        assert want.dtype == have.dtype
        assert want.tobytes() == have.tobytes()
    else:
        assert repr(want) == repr(have)
    return have


def _wire(msg, cls):
    return decoder_for(cls, '/t')(serialize_message(msg))


def test_type_names_and_the_decoded_set():
    assert type_name(Odometry) == 'nav_msgs/msg/Odometry'
    assert type_name(PointCloud2) == 'sensor_msgs/msg/PointCloud2'
    assert {type_name(c) for c in (Odometry, PoseWithCovarianceStamped, PointCloud2)} \
        == set(DECODED_TYPES)
    assert decoder_for(OccupancyGrid) is None       # rare types keep rclpy's objects


def test_switch(monkeypatch):
    monkeypatch.delenv(WIRE_DECODE_ENV, raising=False)
    assert wire_decoding_enabled()
    for off in ('off', '0', 'false', 'OFF'):
        monkeypatch.setenv(WIRE_DECODE_ENV, off)
        assert not wire_decoding_enabled()


finite = st.floats(-1e3, 1e3, allow_nan=False)
anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=150, deadline=None)
@given(t=st.floats(0, 2e9), x=anyfloat, y=finite, qz=anyfloat, qw=anyfloat,
       cov=st.lists(anyfloat, min_size=36, max_size=36), frame=st.sampled_from(['odom', 'map', '']))
def test_poses_read_the_same(t, x, y, qz, qw, cov, frame):
    o = Odometry()
    o.header.stamp = seconds_to_stamp(t)
    o.header.frame_id = frame
    o.child_frame_id = 'base_link'
    o.pose.pose.position.x, o.pose.pose.position.y = x, y
    o.pose.pose.orientation.z, o.pose.pose.orientation.w = qz, qw
    o.pose.covariance = cov
    o.twist.twist.linear.x = 0.25
    d = _wire(o, Odometry)
    assert d.header.frame_id == frame and d.child_frame_id == 'base_link'
    assert d.header.stamp.sec == o.header.stamp.sec
    assert d.header.stamp.nanosec == o.header.stamp.nanosec
    assert d.twist.twist.linear.x == 0.25
    _same_outcome(odometry_to_pose2d, o, d)

    p = PoseWithCovarianceStamped()
    p.header = o.header
    p.pose = o.pose
    _same_outcome(pose_with_covariance_to_pose2d, p, _wire(p, PoseWithCovarianceStamped))


def test_a_built_pose_reads_the_same():
    m = pose_with_covariance_msg(12.5, 'map', 1.0, -2.0, 0.3, np.diag([1e-4, 2e-4, 3e-4]))
    got = _same_outcome(pose_with_covariance_to_pose2d, m, _wire(m, PoseWithCovarianceStamped))
    assert got.x == 1.0 and math.isclose(got.yaw, 0.3)


def _bearings(n: int) -> np.ndarray:
    rec = np.zeros(n, dtype=layouts.BEARINGS.dtype)
    rec['beacon_id'] = np.arange(n) + 1
    rec['bearing'] = np.linspace(-3, 3, n)
    rec['variance'] = 1e-6
    rec['status'] = layouts.STATUS_OK
    return rec


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 9), defect=st.sampled_from(
    ['none', 'truncated', 'padded', 'missing_field', 'mistyped_field', 'point_step', 'width',
     'big_endian', 'nan_record']), k=st.integers(0, 8), seed=st.integers(1, 3))
def test_clouds_read_the_same(n, defect, k, seed):
    """A bearings cloud, intact or broken one of the ways the fuzzer breaks one (truncated or
    padded data, a missing or mistyped field, a wrong step or width, the other byte order, NaN
    records): unpack and the input gate decide the same on the decoded message as on rclpy's."""
    rec = _bearings(n)
    if defect == 'nan_record' and n:
        rec['bearing'][k % n] = np.nan
    m = pack(layouts.BEARINGS, rec, stamp=seconds_to_stamp(100.0), frame_id='base_link')
    fields = list(m.fields)
    if defect == 'missing_field':
        del fields[k % len(fields)]
    elif defect == 'mistyped_field':
        f = fields[k % len(fields)]
        fields[k % len(fields)] = PointField(name=f.name, offset=f.offset,
                                             datatype=(f.datatype + seed - 1) % 8 + 1, count=1)
    m.fields = fields
    data = bytes(m.data)
    if defect == 'truncated':
        data = data[:-seed]
    elif defect == 'padded':
        data = data + bytes(seed)
    m.data = data
    if defect == 'point_step':
        m.point_step = max(0, m.point_step + (seed - 2 or 1))
    elif defect == 'width':
        m.width = m.width + 1
    elif defect == 'big_endian':
        m.is_bigendian = True
    d = _wire(m, PointCloud2)
    assert [f.name for f in d.fields] == [f.name for f in m.fields]
    _same_outcome(lambda msg: unpack(layouts.BEARINGS, msg), m, d)

    def gate(msg):
        out = InputGate('bearings', frames=('base_link',), max_future_s=0.5, duplicates=4,
                        order='increasing').cloud(msg, 100.0, layouts.BEARINGS)
        return (out.ok, [(x.reason, x.n) for x in out.drops],
                None if not out.ok else out.records.tobytes())

    assert gate(m) == gate(d)


def test_duplicate_check_sees_the_same_bytes():
    """The gate keys a duplicate on the stamp and the data bytes: the decoded message's numpy
    data gives the same key as rclpy's array, so a re-sent batch is caught either way."""
    m = pack(layouts.BEARINGS, _bearings(3), stamp=seconds_to_stamp(5.0), frame_id='base_link')
    g = InputGate('bearings', frames=('base_link',), duplicates=4)
    assert g.cloud(m, 5.0, layouts.BEARINGS).ok
    again = g.cloud(_wire(m, PointCloud2), 5.0, layouts.BEARINGS)
    assert not again.ok and again.reason == 'duplicate'


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00', bytes(12), b'\x00\x01\x00\x00' + b'\xff' * 40])
def test_bytes_that_are_no_message_raise_a_wire_error(data):
    with pytest.raises(WireError) as err:
        decoder_for(Odometry, '/robot1/odom')(data)
    assert '/robot1/odom' in str(err.value) and 'nav_msgs/msg/Odometry' in str(err.value)
    assert f'{len(data)} bytes' in str(err.value)


def test_the_guard_drops_undecodable_bytes_and_goes_on():
    logged, seen = [], []
    guard = CallbackGuard(logged.append, clock=lambda: 0.0)
    cb = guard.wrap_decoded(seen.append, '/odom', decoder_for(Odometry, '/odom'))
    o = Odometry()
    fill_pose(o.pose.pose, 1.0, 2.0, 0.5)
    good = serialize_message(o)
    cb(b'\x00\x01garbage')
    cb(b'\x00\x01more garbage')
    cb(good)
    assert len(seen) == 1 and seen[0].pose.pose.position.x == 1.0
    assert guard.undecodable['/odom'] == 2 and guard.total == 0       # a bad input, not a bug
    assert len(logged) == 1 and '/odom' in logged[0]                   # throttled
    values = guard.values()
    assert values['undecodable'] == 2 and values['undecodable./odom'] == 2
    # an exception in the callback itself is still the guard's internal error
    boom = guard.wrap_decoded(lambda m: 1 / 0, '/odom2', decoder_for(Odometry, '/odom2'))
    boom(good)
    assert guard.total == 1 and guard.counts['/odom2'] == 1


# --------------------------------------------------------------------- the way out: serialized
@settings(max_examples=60, deadline=None)
@given(t=st.floats(0, 2e9), x=finite, y=finite, yaw=st.floats(-7, 7),
       var=st.lists(st.floats(1e-12, 1e3), min_size=3, max_size=3))
def test_a_serialized_pose_is_the_message_rclpy_builds(t, x, y, yaw, var):
    cov = np.diag(var)
    cov[0, 1] = cov[1, 0] = 0.1 * math.sqrt(var[0] * var[1])
    want = serialize_message(pose_with_covariance_msg(t, 'map', x, y, yaw, cov))
    assert pose_with_covariance_bytes(t, 'map', x, y, yaw, cov) == want


@pytest.mark.parametrize('layout', [layouts.BEARINGS, layouts.DPOA, layouts.EDGES])
@pytest.mark.parametrize('n', [0, 1, 7])
def test_a_serialized_cloud_is_the_message_rclpy_builds(layout, n):
    """Same message (rclpy leaves the CDR padding uninitialised, so the bytes are compared
    decoded, field by field, and the records bit for bit)."""
    rng = np.random.default_rng(n)
    rec = np.zeros(n, dtype=layout.dtype)
    for name in layout.dtype.names:
        # whole non-negative numbers: valid in every field (tick fields take only those)
        rec[name] = rng.integers(0, 100, n)
    stamp = seconds_to_stamp(1234.5678)
    want = _wire(pack(layout, rec, stamp=stamp, frame_id='turret'), PointCloud2)
    have = decoder_for(PointCloud2)(pack_bytes(layout, rec, stamp=stamp, frame_id='turret'))
    assert repr(have) == repr(want)
    assert unpack(layout, have).tobytes() == rec.tobytes()


def test_a_serialized_odometry_is_the_message_rclpy_builds():
    stamp = seconds_to_stamp(77.25)
    m = Odometry()
    m.header.stamp, m.header.frame_id, m.child_frame_id = stamp, 'odom', 'base_link'
    fill_pose(m.pose.pose, 1.0, -2.0, 2.9)
    m.twist.twist.linear.x, m.twist.twist.angular.z = 0.4, -0.3
    cov = np.zeros(36)
    cov[[0, 35]] = 1e-4, 3e-4
    cov[[7, 14, 21, 28]] = 1e6
    m.twist.covariance = cov
    have = odometry_bytes(stamp, 'odom', 'base_link', 1.0, -2.0, 2.9, 0.4, -0.3, cov)
    assert repr(decoder_for(Odometry)(have)) == repr(_wire(m, Odometry))
    plain = Odometry()
    plain.header.stamp, plain.header.frame_id, plain.child_frame_id = stamp, 'map', 'base_link'
    fill_pose(plain.pose.pose, 0.5, 0.5, 0.0)
    assert repr(decoder_for(Odometry)(odometry_bytes(stamp, 'map', 'base_link', 0.5, 0.5, 0.0))) \
        == repr(_wire(plain, Odometry))
