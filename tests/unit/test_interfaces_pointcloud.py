"""Round trips and refusals of the PointCloud2 record codecs (every layout, empty batches too)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time

from interfaces_py import layouts
from interfaces_py.errors import LayoutError
from interfaces_py.pointcloud import nonfinite_fields, pack, unpack

RNG = np.random.default_rng(7)


def _random_batch(layout, n):
    arr = layout.empty(n)
    for f in layout.fields:
        if f.integral:
            arr[f.name] = RNG.integers(0, 2 ** 40, n).astype(float)
        elif arr.dtype[f.name].kind == 'f':
            arr[f.name] = RNG.normal(size=n) * 10
        else:
            info = np.iinfo(arr.dtype[f.name])
            arr[f.name] = RNG.integers(max(info.min, -1000), min(info.max, 1000), n)
    return arr


@pytest.mark.parametrize('layout', layouts.ALL_LAYOUTS, ids=lambda l: l.name)
@pytest.mark.parametrize('n', [0, 1, 37])
def test_round_trip(layout, n):
    batch = _random_batch(layout, n)
    msg = pack(layout, batch, stamp=Time(sec=12, nanosec=5), frame_id='map')
    assert msg.width == n and msg.height == 1
    assert msg.point_step == layout.dtype.itemsize
    back = unpack(layout, msg)
    assert back.dtype == layout.dtype
    assert back.shape == (n,)
    for name in layout.names:
        np.testing.assert_array_equal(back[name], batch[name])


def test_ticks_survive_exactly():
    # 2**52 ticks of a 625 kHz timer is 228 years: still exact through the FLOAT64 field.
    arr = layouts.EDGES.empty(3)
    arr['tick'] = [0, 62_399, 2 ** 52]
    arr['level'] = [1, 0, 1]
    back = unpack(layouts.EDGES, pack(layouts.EDGES, arr, stamp=Time(), frame_id='t'))
    assert back['tick'].tolist() == [0.0, 62_399.0, float(2 ** 52)]


def test_foreign_order_and_padding_accepted():
    """A driver may order fields differently and pad its points: match by name and datatype."""
    from sensor_msgs.msg import PointCloud2, PointField

    dt = np.dtype({'names': ['level', 'kind', 'tick'], 'formats': ['u1', 'u1', '<f8'],
                   'offsets': [0, 1, 8], 'itemsize': 24})
    arr = np.zeros(2, dt)
    arr['tick'] = [10, 20]
    arr['level'] = [1, 0]
    msg = PointCloud2(height=1, width=2, point_step=24, row_step=48, is_bigendian=False)
    msg.fields = [PointField(name='level', offset=0, datatype=layouts.UINT8, count=1),
                  PointField(name='kind', offset=1, datatype=layouts.UINT8, count=1),
                  PointField(name='tick', offset=8, datatype=layouts.FLOAT64, count=1),
                  PointField(name='intensity', offset=16, datatype=layouts.FLOAT32, count=1)]
    msg.data = arr.tobytes()
    back = unpack(layouts.EDGES, msg)
    assert back['tick'].tolist() == [10.0, 20.0]
    assert back['level'].tolist() == [1, 0]


def _msg(layout, n=3):
    return pack(layout, _random_batch(layout, n), stamp=Time(), frame_id='map')


def test_missing_field_named():
    msg = _msg(layouts.BEARINGS)
    msg.fields = [f for f in msg.fields if f.name != 'variance']
    with pytest.raises(LayoutError, match="'variance' is missing") as info:
        unpack(layouts.BEARINGS, msg)
    assert info.value.field == 'variance'


def test_wrong_datatype_named():
    msg = _msg(layouts.DPOA)
    for f in msg.fields:
        if f.name == 'range_difference':
            f.datatype = layouts.FLOAT32
    with pytest.raises(LayoutError, match="'range_difference' has datatype FLOAT32, expected "
                                          "FLOAT64"):
        unpack(layouts.DPOA, msg)


def test_truncated_and_oversized_data():
    msg = _msg(layouts.BEACONS)
    good = bytes(msg.data)
    msg.data = good[:-1]
    with pytest.raises(LayoutError, match='truncated') as info:
        unpack(layouts.BEACONS, msg)
    assert info.value.field == 'data'
    msg.data = good + b'\0'
    with pytest.raises(LayoutError, match='oversized'):
        unpack(layouts.BEACONS, msg)


def test_field_beyond_point_step_and_count():
    msg = _msg(layouts.EDGES)
    msg.fields[0].offset = msg.point_step - 2
    with pytest.raises(LayoutError, match='does not fit'):
        unpack(layouts.EDGES, msg)
    msg = _msg(layouts.EDGES)
    msg.fields[1].count = 4
    with pytest.raises(LayoutError, match='count 4'):
        unpack(layouts.EDGES, msg)


def test_non_integral_tick_refused():
    msg = _msg(layouts.EDGES, 1)
    arr = unpack(layouts.EDGES, msg)
    arr['tick'] = 1.5
    msg.data = arr.tobytes()
    with pytest.raises(LayoutError, match="'tick' must hold non-negative integer"):
        unpack(layouts.EDGES, msg)


def test_nonfinite_fields_reported():
    arr = _random_batch(layouts.BEARINGS, 4)
    arr['bearing'][2] = np.nan
    arr['variance'][0] = np.inf
    assert nonfinite_fields(arr) == ['bearing', 'variance']


def test_markdown_table_lists_every_field():
    text = layouts.render_markdown()
    for layout in layouts.ALL_LAYOUTS:
        assert f'`{layout.topic}`' in text
        for f in layout.fields:
            assert f'| `{f.name}` |' in text
