"""The one input gate (interfaces_py.input_gate): every reason of its vocabulary, the order of
its checks, per-record drops, and the diagnostics keys of DropLedger. Pure logic: messages are
built with the project's own codec (pack) or as plain objects."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from interfaces_py import layouts
from interfaces_py.errors import LayoutError
from interfaces_py.input_gate import (REASONS, Accepted, Drop, DropLedger, InputGate, Rejected,
                                      pose_reason)
from interfaces_py.pointcloud import pack

NOW = 1000.0


def _stamp(t: float):
    sec = math.floor(t)
    return SimpleNamespace(sec=int(sec), nanosec=int(round((t - sec) * 1e9)))


def _dpoa(n: int = 3) -> np.ndarray:
    r = layouts.DPOA.empty(n)
    for name in r.dtype.names:
        r[name] = 1
    r['receiver_id'] = np.arange(n) + 1
    return r


def cloud(records=None, t: float = NOW, frame: str = 'map'):
    records = _dpoa() if records is None else records
    from builtin_interfaces.msg import Time
    s = _stamp(t)
    return pack(layouts.DPOA, records, stamp=Time(sec=s.sec, nanosec=s.nanosec), frame_id=frame)


def gate(**kw) -> InputGate:
    kw = {'frames': ('map',), 'max_future_s': 0.5, 'max_age_s': 5.0, **kw}
    return InputGate('dpoa', **kw)


def reasons(result) -> list[tuple[str, int]]:
    return [(d.reason, d.n) for d in result.drops]


def test_an_ordinary_message_passes_with_its_records_and_stamp():
    res = gate().cloud(cloud(t=NOW - 0.25), NOW, layouts.DPOA)
    assert isinstance(res, Accepted) and res.ok and res.drops == ()
    assert res.stamp == pytest.approx(NOW - 0.25)
    assert res.records['receiver_id'].tolist() == [1, 2, 3]


@pytest.mark.parametrize('case, make, expected', [
    ('malformed', lambda: _truncated(cloud()), 'malformed'),
    ('wrong_frame', lambda: cloud(frame='odom'), 'wrong_frame'),
    ('future_stamp', lambda: cloud(t=NOW + 0.6), 'future_stamp'),
    ('stale_stamp', lambda: cloud(t=NOW - 5.1), 'stale_stamp'),
    ('empty_batch', lambda: cloud(layouts.DPOA.empty(0)), 'empty_batch'),
])
def test_every_message_reason(case, make, expected):
    res = gate().cloud(make(), NOW, layouts.DPOA)
    assert isinstance(res, Rejected) and not res.ok
    assert reasons(res) == [(expected, 1)] and res.reason == expected
    assert expected in REASONS


def _truncated(msg):
    msg.data = bytes(msg.data)[:-3]
    return msg


def test_stamp_window_bounds_are_inclusive_and_optional():
    g = gate()
    assert g.cloud(cloud(t=NOW + 0.5), NOW, layouts.DPOA).ok
    assert g.cloud(cloud(t=NOW - 5.0), NOW, layouts.DPOA).ok
    latched = gate(max_age_s=None)        # a latched map: an old stamp is normal
    assert latched.cloud(cloud(t=1.0), NOW, layouts.DPOA).ok
    assert latched.cloud(cloud(t=NOW + 1), NOW, layouts.DPOA).reason == 'future_stamp'


def test_nonfinite_records_are_removed_one_count_each():
    r = _dpoa(4)
    r['dpoa'][1] = math.nan
    r['variance'][1] = math.inf          # the same record: one count
    r['snr_eff_db'][3] = -math.inf
    res = gate().cloud(cloud(r), NOW, layouts.DPOA)
    assert res.ok and reasons(res) == [('nonfinite_record', 2)]
    assert res.records['receiver_id'].tolist() == [1, 3]
    assert 'dpoa' in res.drops[0].detail and 'snr_eff_db' in res.drops[0].detail
    # every record bad: the message is dropped with them, counted per record only
    r['dpoa'][:] = math.nan
    res = gate().cloud(cloud(r, t=NOW - 1), NOW, layouts.DPOA)
    assert not res.ok and reasons(res) == [('nonfinite_record', 4)]


def test_duplicates_same_stamp_and_bytes():
    g = gate(duplicates=2)
    a, b, c = cloud(t=NOW - 1), cloud(t=NOW - 2), cloud(t=NOW - 3)
    assert g.cloud(a, NOW, layouts.DPOA).ok
    assert reasons(g.cloud(a, NOW, layouts.DPOA)) == [('duplicate', 1)]
    other = _dpoa()
    other['dpoa'] = 2.0                 # same stamp, other bytes: no duplicate
    assert g.cloud(cloud(other, t=NOW - 1), NOW, layouts.DPOA).ok
    assert g.cloud(b, NOW, layouts.DPOA).ok and g.cloud(c, NOW, layouts.DPOA).ok
    assert g.cloud(a, NOW, layouts.DPOA).ok     # forgotten beyond the last 2 accepted
    assert gate().cloud(a, NOW, layouts.DPOA).ok and gate().cloud(a, NOW, layouts.DPOA).ok


def test_order_increasing_and_non_decreasing():
    inc = gate(order='increasing')
    assert inc.cloud(cloud(t=NOW - 1), NOW, layouts.DPOA).ok
    assert reasons(inc.cloud(cloud(t=NOW - 1), NOW, layouts.DPOA)) == [('out_of_order', 1)]
    assert reasons(inc.cloud(cloud(t=NOW - 2), NOW, layouts.DPOA)) == [('out_of_order', 1)]
    assert inc.cloud(cloud(t=NOW - 0.5), NOW, layouts.DPOA).ok
    nd = gate(order='non_decreasing')
    assert nd.cloud(cloud(t=NOW - 1), NOW, layouts.DPOA).ok
    assert nd.cloud(cloud(_dpoa(2), t=NOW - 1), NOW, layouts.DPOA).ok
    assert nd.cloud(cloud(t=NOW - 1.5), NOW, layouts.DPOA).reason == 'out_of_order'
    with pytest.raises(ValueError, match='order'):
        gate(order='sideways')


def test_order_of_the_checks_first_failure_names_the_reason():
    g = gate(duplicates=8, order='increasing')
    # malformed before frame
    assert g.cloud(_truncated(cloud(frame='odom')), NOW, layouts.DPOA).reason == 'malformed'
    # frame before stamp
    assert g.cloud(cloud(t=NOW + 60, frame='odom'), NOW, layouts.DPOA).reason == 'wrong_frame'
    # stamp before empty (future first, then stale)
    assert g.cloud(cloud(layouts.DPOA.empty(0), t=NOW + 60), NOW,
                   layouts.DPOA).reason == 'future_stamp'
    assert g.cloud(cloud(layouts.DPOA.empty(0), t=NOW - 60), NOW,
                   layouts.DPOA).reason == 'stale_stamp'
    # non-finite records, then duplicate; then order
    r = _dpoa()
    r['dpoa'][0] = math.nan
    first = cloud(r, t=NOW - 1)
    assert reasons(g.cloud(first, NOW, layouts.DPOA)) == [('nonfinite_record', 1)]
    assert reasons(g.cloud(first, NOW, layouts.DPOA)) == [('nonfinite_record', 1),
                                                          ('duplicate', 1)]
    assert reasons(g.cloud(cloud(r, t=NOW - 2), NOW, layouts.DPOA)) == [
        ('nonfinite_record', 1), ('out_of_order', 1)]
    # a refused message leaves no trace: neither in the duplicates nor in the order
    h = gate(duplicates=8, order='increasing')
    late = cloud(t=NOW - 60)
    assert h.cloud(late, NOW, layouts.DPOA).reason == 'stale_stamp'
    assert h.cloud(late, NOW - 58, layouts.DPOA).ok and h.last_stamp == pytest.approx(NOW - 60)


def test_validate_hook_counts_malformed():
    def no_receiver_3(recs):
        if np.any(recs['receiver_id'] == 3):
            raise LayoutError('receiver 3', 'receiver_id')
    res = gate().cloud(cloud(frame='odom'), NOW, layouts.DPOA, validate=no_receiver_3)
    assert res.reason == 'malformed' and 'receiver 3' in res.drops[0].detail


def _pose_msg(t=NOW, frame='odom', child='base_link'):
    return SimpleNamespace(header=SimpleNamespace(stamp=_stamp(t), frame_id=frame),
                           child_frame_id=child)


@pytest.mark.parametrize('field, reason', [
    ('pose.pose.orientation', 'malformed'), ('pose.pose.position', 'out_of_range'),
    ('pose.pose.position.z', 'out_of_range'), ('x', 'nonfinite'), ('twist', 'nonfinite'),
    (None, 'nonfinite')])
def test_pose_decode_reasons(field, reason):
    assert pose_reason(LayoutError('bad', field)) == reason

    def convert(msg):
        raise LayoutError('bad', field)
    assert InputGate('odom', frames=('odom',)).pose(_pose_msg(), NOW, convert).reason == reason


def test_pose_frames_window_order_and_zero_stamp():
    g = InputGate('odom', frames=('odom',), child_frames=('', 'base_link'), max_future_s=0.5,
                  max_age_s=5.0, order='increasing')
    res = g.pose(_pose_msg(NOW - 1), NOW, lambda m: 'decoded')
    assert res.ok and res.value == 'decoded' and res.stamp == pytest.approx(NOW - 1)
    assert g.pose(_pose_msg(frame='map'), NOW, lambda m: 0).reason == 'wrong_frame'
    bad_child = g.pose(_pose_msg(child='wheel'), NOW, lambda m: 0)
    assert bad_child.reason == 'wrong_frame' and 'child_frame_id' in bad_child.drops[0].detail
    assert g.pose(_pose_msg(child=''), NOW, lambda m: 0).ok
    assert g.pose(_pose_msg(NOW + 60), NOW, lambda m: 0).reason == 'future_stamp'
    assert g.pose(_pose_msg(NOW - 60), NOW, lambda m: 0).reason == 'stale_stamp'   # window first
    assert g.pose(_pose_msg(NOW - 0.5), NOW, lambda m: 0).reason == 'out_of_order'
    # frame before the window, decode before the frame
    assert g.pose(_pose_msg(NOW + 60, frame='map'), NOW, lambda m: 0).reason == 'wrong_frame'

    def broken(m):
        raise LayoutError('q', 'pose.pose.orientation')
    assert g.pose(_pose_msg(NOW + 60, frame='map'), NOW, broken).reason == 'malformed'
    unset = InputGate('initialpose', frames=('map',), max_future_s=0.5, max_age_s=5.0,
                      zero_stamp_is_now=True)
    assert unset.pose(_pose_msg(0.0, 'map'), NOW, lambda m: 0).ok
    assert unset.pose(_pose_msg(1e-9, 'map'), NOW, lambda m: 0).reason == 'stale_stamp'


def test_drop_ledger_renders_one_key_scheme():
    ledger = DropLedger(('odom', 'bearings'))
    ledger.add('bearings', [Drop('nonfinite_record', 'x', 3), Drop('duplicate')])
    ledger.count('edges', 'malformed')
    assert ledger.total == 5
    assert ledger['bearings'].by_reason == {'nonfinite_record': 3, 'duplicate': 1}
    assert ledger.as_values() == {
        'odom.dropped_total': 0, 'bearings.dropped_total': 4,
        'bearings.dropped.duplicate': 1, 'bearings.dropped.nonfinite_record': 3,
        'edges.dropped_total': 1, 'edges.dropped.malformed': 1}


def test_the_gate_imports_no_ros():
    code = ('import sys, interfaces_py.input_gate; '
            'print(sorted(m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "sensor_msgs", "nav_msgs", "geometry_msgs")))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]'


def test_drop_log_counts_what_the_gate_and_the_cores_drop():
    from interfaces_py.drop_log import DropLog

    node = SimpleNamespace(get_logger=lambda: SimpleNamespace(name='test_drop_log'))
    ledger = DropLedger(('beacons',))
    log = DropLog(node, ledger, throttle_s=60.0)
    gate = InputGate('beacons', frames=('map',), max_future_s=0.5)
    rec = layouts.BEACONS.empty(2)
    rec['power'] = [0.04, math.nan]
    passed = log.admit('beacons', gate.cloud(pack(layouts.BEACONS, rec, stamp=_stamp(NOW),
                                                  frame_id='map'), NOW, layouts.BEACONS))
    assert passed is not None and len(passed.records) == 1
    refused = gate.cloud(pack(layouts.BEACONS, rec, stamp=_stamp(NOW + 9), frame_id='map'),
                         NOW, layouts.BEACONS)
    assert log.admit('beacons', refused) is None
    log.drop('beacons', 'invalid_record', 'a code that never emits', 2)
    log.drops('teleport', [Drop('wrong_frame')])
    assert ledger.as_values() == {
        'beacons.dropped_total': 4, 'beacons.dropped.future_stamp': 1,
        'beacons.dropped.invalid_record': 2, 'beacons.dropped.nonfinite_record': 1,
        'teleport.dropped_total': 1, 'teleport.dropped.wrong_frame': 1}
