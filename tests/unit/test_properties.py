"""Property-based tests (hypothesis) of the two decoders that face raw input (issue 6):

- ``beams_sensor.decoder.decode_edges``: any edge sequence gives detections or the documented
  ``ValueError`` (edges out of tick order, a level that is not 0/1, a non-integer tick), nothing
  else; a window holding two beacons' codes (two overlapping angular windows, Section IV-D's
  compound signal) never yields an 'ok' detection, while one beacon's window alone always does —
  with the default rule and with the paper's checksum (``min_checksums`` 1: a window of at least
  two code periods always holds one; ``bench/bench_decoder_rules.py`` measures the rules).
- ``interfaces_py.pointcloud.decode_bytes``: any bytes, field list and dimensions, for every
  layout, give a batch or ``LayoutError``, nothing else; and what ``encode`` wrote, with the
  fields reordered and the points padded the way another driver may lay them out, decodes back
  unchanged.

Each test runs a bounded number of examples (settings below) so the file stays within seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from beams_beacons.codes import beams_code
from beams_sensor.decoder import STATUS_OK, decode_edges
from interfaces_py.errors import LayoutError
from interfaces_py.layouts import ALL_LAYOUTS, FLOAT64, POINTFIELD_NAMES
from interfaces_py.pointcloud import _SIZE_OF, decode_bytes, encode

TIMER_HZ = 625_000.0
BIT_PERIOD_S = 30.8e-6
BIT = BIT_PERIOD_S * TIMER_HZ          # 19.25 timer ticks per code bit
FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def family(n_codes: int) -> dict[int, str]:
    """Beacon id i -> C_i of the n_codes family (BeAMS eq. 6)."""
    return {i: beams_code(i, n_codes) for i in range(1, n_codes + 1)}


# ------------------------------------------------------------------------------ decode_edges
_any_tick = st.one_of(st.integers(-2 ** 40, 2 ** 40), st.floats(allow_nan=True,
                                                                  allow_infinity=True),
                      st.booleans(), st.none(), st.text(max_size=2))
_any_level = st.one_of(st.integers(-2, 3), st.floats(allow_nan=True), st.booleans(), st.none())


@FAST
@given(edges=st.lists(st.tuples(_any_tick, _any_level), max_size=60),
       n_codes=st.integers(1, 8))
def test_arbitrary_edges_raise_nothing_but_valueerror(edges, n_codes):
    try:
        dets = decode_edges(edges, family(n_codes))
    except ValueError:
        return
    for d in dets:
        assert d.status in ('ok', 'collision', 'unknown', 'invalid')


@FAST
@given(gaps=st.lists(st.integers(0, 400), min_size=0, max_size=300),
       first_level=st.integers(0, 1), n_codes=st.integers(1, 8),
       tolerance=st.floats(0.05, 0.49), max_bad=st.integers(0, 3))
def test_well_formed_edges_always_decode(gaps, first_level, n_codes, tolerance, max_bad):
    """Ticks in order, levels alternating (any durations, however absurd): no error at all, and
    every detection is consistent (an 'ok' names a beacon of the family, angles in range)."""
    ticks = np.cumsum(gaps) + 10_000
    edges = [(int(t), (first_level + k) % 2) for k, t in enumerate(ticks)]
    codes = family(n_codes)
    dets = decode_edges(edges, codes, tolerance_bits=tolerance, max_bad=max_bad)
    for d in dets:
        assert (d.beacon_id in codes) == (d.status == STATUS_OK)
        assert 0.0 <= d.bearing < 2 * math.pi and d.window >= 0.0
        assert d.rising_tick <= d.falling_tick


def carrier_intervals(code: str, phase_bits: float, w0: float, w1: float) -> list[list[float]]:
    """Carrier-on intervals [ticks] of a beacon looping over ``code`` (bit k of period p starts
    at (phase_bits + p·len + k)·BIT), seen through the angular window [w0, w1): what the turret's
    receiver outputs for that beacon alone (the AND of code and window, Section IV-C)."""
    n = len(code)
    runs, k = [], 0
    while k < n:                              # runs of ones within one period
        if code[k] == '1':
            j = k
            while j < n and code[j] == '1':
                j += 1
            runs.append((k, j))
            k = j
        else:
            k += 1
    out = []
    first = math.floor((w0 / BIT - phase_bits) / n) - 1
    last = math.ceil((w1 / BIT - phase_bits) / n) + 1
    for p in range(first, last + 1):
        for a, b in runs:
            s = (phase_bits + p * n + a) * BIT
            e = (phase_bits + p * n + b) * BIT
            s, e = max(s, w0), min(e, w1)
            if e > s:
                out.append([s, e])
    return out


def receiver_edges(intervals: list[list[float]]) -> list[tuple[int, int]]:
    """The receiver output (OR of every beacon's carrier) as (tick, level) edges latched by the
    timer (integer ticks)."""
    merged: list[list[int]] = []
    for s, e in sorted(intervals):
        s, e = round(s), round(e)
        if e <= s:
            continue
        if merged and s <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], e)
        else:
            merged.append([s, e])
    edges = []
    for s, e in merged:
        edges += [(s, 1), (e, 0)]
    return edges


_window = dict(n_codes=st.integers(2, 6), phase=st.floats(0.0, 1.0),
               start=st.floats(1000.0, 50_000.0))


@FAST
@given(ij=st.tuples(st.integers(1, 6), st.integers(1, 6)).filter(lambda t: t[0] != t[1]),
       periods=st.tuples(st.floats(2.0, 4.0), st.floats(2.0, 4.0)),
       phase_b=st.floats(0.0, 1.0), overlap=st.floats(0.0, 1.0),
       min_checksums=st.integers(0, 2), **_window)
def test_a_window_holding_two_codes_is_never_a_valid_detection(ij, periods, phase_b, overlap,
                                                               min_checksums, n_codes, phase,
                                                               start):
    """Two beacons whose angular windows overlap (or touch) merge into one edge group holding both
    codes; each window is at least two code periods long, so each code is really in it. The
    decoder must never report such a group as a valid ('ok') detection of either beacon."""
    i, j = ij
    assume(i <= n_codes and j <= n_codes)
    codes = family(n_codes)
    n = len(codes[i])
    len_a, len_b = periods[0] * n * BIT, periods[1] * n * BIT
    a0 = start
    # B starts anywhere from len_b before A (B ends where A starts) to A's end (B starts there)
    b0 = a0 - len_b + overlap * (len_a + len_b)
    sig = carrier_intervals(codes[i], phase * n, a0, a0 + len_a) + \
        carrier_intervals(codes[j], phase_b * n, b0, b0 + len_b)
    dets = decode_edges(receiver_edges(sig), codes, min_checksums=min_checksums)
    assert dets, 'the merged window must give a detection'
    assert not any(d.status == STATUS_OK for d in dets), \
        [(d.status, d.beacon_id, d.votes, d.bad_durations) for d in dets]


@FAST
@given(i=st.integers(1, 6), periods=st.floats(2.0, 4.0), min_checksums=st.integers(0, 1),
       **_window)
def test_one_beacon_window_alone_is_decoded(i, periods, min_checksums, n_codes, phase, start):
    """The control of the property above: the same construction with one beacon gives exactly
    one 'ok' detection of that beacon, centred on the window (also with the checksum rule: one
    checksum needs 4·Nc + 3 bits at worst, two periods are 4·Nc + 4)."""
    assume(i <= n_codes)
    codes = family(n_codes)
    n = len(codes[i])
    length = periods * n * BIT
    edges = receiver_edges(carrier_intervals(codes[i], phase * n, start, start + length))
    (det,) = decode_edges(edges, codes, min_checksums=min_checksums)
    assert det.status == STATUS_OK and det.beacon_id == i
    centre = 2 * math.pi * ((start + length / 2) % 62_400) / 62_400
    # Phi_b is the centre of first rise .. last fall: within a run (< 2·Nc bits) of the window's
    assert abs(det.bearing - centre) < 2 * math.pi * (2 * n_codes * BIT) / 62_400


# ------------------------------------------------------------------------------ decode_bytes
_layouts = st.sampled_from(ALL_LAYOUTS)
_dtypes = st.integers(-1, 10)     # PointField datatypes are 1..8


@st.composite
def pointcloud_parts(draw):
    """Raw PointCloud2 content: either completely arbitrary, or the layout's own fields and sizes
    with a few perturbations (so the decoder's deeper checks are reached too)."""
    layout = draw(_layouts)
    if draw(st.booleans()):
        names = list(layout.names) + ['intensity', '']
        fields = draw(st.lists(st.tuples(st.sampled_from(names), st.integers(-8, 200), _dtypes,
                                         st.integers(-1, 3)), max_size=len(names) + 2))
        width, height = draw(st.integers(-2, 8)), draw(st.integers(-2, 4))
        point_step, row_step = draw(st.integers(-4, 200)), draw(st.integers(-4, 800))
        data = draw(st.binary(max_size=1024))
    else:
        dt = layout.dtype
        fields = [(f.name, dt.fields[f.name][1], f.datatype, 1) for f in layout.fields]
        for _ in range(draw(st.integers(0, 3))):
            k = draw(st.integers(0, len(fields) - 1))
            name, off, typ, cnt = fields[k]
            what = draw(st.sampled_from(['drop', 'offset', 'type', 'count', 'dup']))
            if what == 'drop':
                fields.pop(k)
            elif what == 'offset':
                fields[k] = (name, draw(st.integers(-8, dt.itemsize + 8)), typ, cnt)
            elif what == 'type':
                fields[k] = (name, off, draw(_dtypes), cnt)
            elif what == 'count':
                fields[k] = (name, off, typ, draw(st.integers(-1, 3)))
            else:
                fields.insert(0, (name, draw(st.integers(0, dt.itemsize)), draw(_dtypes), 1))
            if not fields:
                break
        width, height = draw(st.integers(0, 6)), draw(st.integers(0, 2))
        point_step = dt.itemsize + draw(st.integers(-2, 8))
        row_step = point_step * width + draw(st.sampled_from([0, 0, 0, 3, -1]))
        n_bytes = max(row_step * height + draw(st.sampled_from([0, 0, 0, -1, 1, 8])), 0)
        data = draw(st.binary(min_size=n_bytes, max_size=n_bytes))
    return layout, data, fields, width, height, point_step, row_step, draw(st.booleans())


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(parts=pointcloud_parts())
def test_arbitrary_pointcloud_content_raises_nothing_but_layouterror(parts):
    layout, data, fields, width, height, point_step, row_step, big = parts
    try:
        out = decode_bytes(layout, data, fields, width=width, height=height,
                           point_step=point_step, row_step=row_step, is_bigendian=big)
    except LayoutError as exc:
        assert str(exc)
        return
    assert out.dtype == layout.dtype and out.shape == (width * height,)


def _records(layout, n: int, seed: int) -> np.ndarray:
    """Random but valid records of ``layout`` (integral FLOAT64 fields hold integers)."""
    rng = np.random.default_rng(seed)
    rec = layout.empty(n)
    for f in layout.fields:
        kind = np.dtype(f.numpy)
        if f.integral:
            rec[f.name] = rng.integers(0, 2 ** 40, n).astype(float)
        elif kind.kind == 'f':
            rec[f.name] = rng.normal(0.0, 1e3, n)
        else:
            info = np.iinfo(kind)
            rec[f.name] = rng.integers(info.min, info.max, n, endpoint=True)
    return rec


@FAST
@given(layout=_layouts, n=st.integers(0, 12), seed=st.integers(0, 2 ** 32 - 1),
       pad=st.integers(0, 16), row_pad=st.integers(0, 16), height=st.integers(1, 3),
       order=st.randoms(use_true_random=False), big=st.booleans())
def test_any_valid_layout_round_trips(layout, n, seed, pad, row_pad, height, order, big):
    """A driver may order the fields differently, pad each point and each row, use big-endian
    words and split the batch into rows: the decoded batch is what was written."""
    rec = _records(layout, n * height, seed)
    fields = list(layout.fields)
    order.shuffle(fields)
    offsets, off = {}, 0
    for f in fields:
        offsets[f.name] = off
        off += _SIZE_OF[f.datatype]
    point_step = off + pad
    endian = '>' if big else '<'
    dt = np.dtype({'names': [f.name for f in fields],
                   'formats': [endian + f.numpy[1:] for f in fields],
                   'offsets': [offsets[f.name] for f in fields], 'itemsize': point_step})
    points = np.zeros(n * height, dtype=dt)
    for f in fields:
        points[f.name] = rec[f.name]
    row_step = point_step * n + row_pad
    rows = bytearray()
    raw = points.tobytes()
    for r in range(height):
        rows += raw[r * n * point_step:(r + 1) * n * point_step] + bytes(row_pad)
    out = decode_bytes(layout, bytes(rows), [(f.name, offsets[f.name], f.datatype, 1)
                                             for f in fields],
                       width=n, height=height, point_step=point_step, row_step=row_step,
                       is_bigendian=big)
    assert out.dtype == layout.dtype
    for f in layout.fields:
        np.testing.assert_array_equal(out[f.name], rec[f.name])
    if n * height and not big and pad == 0 and row_pad == 0 and [f.name for f in fields] == \
            list(layout.names):
        assert bytes(rows) == encode(layout, rec)   # our own packing is the packed layout


@pytest.mark.parametrize('layout', ALL_LAYOUTS, ids=lambda lay: lay.name)
def test_every_field_error_names_the_field(layout):
    """Hand-made cases: a missing field and a mistyped one are named in the LayoutError."""
    dt = layout.dtype
    good = [(f.name, dt.fields[f.name][1], f.datatype, 1) for f in layout.fields]
    data = bytes(dt.itemsize)
    for k, f in enumerate(layout.fields):
        with pytest.raises(LayoutError, match=f"field '{f.name}' is missing") as info:
            decode_bytes(layout, data, good[:k] + good[k + 1:], width=1, height=1,
                         point_step=dt.itemsize, row_step=dt.itemsize)
        assert info.value.field == f.name
        wrong = FLOAT64 if f.datatype != FLOAT64 else 7      # FLOAT32
        bad = list(good)
        bad[k] = (f.name, bad[k][1], wrong, 1)
        with pytest.raises(LayoutError, match=f"field '{f.name}' has datatype "
                                              f"{POINTFIELD_NAMES[wrong]}"):
            decode_bytes(layout, data, bad, width=1, height=1, point_step=dt.itemsize,
                         row_step=dt.itemsize)
