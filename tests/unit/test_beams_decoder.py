"""BeAMS edge decoder: grouping by timeout, Φ_b/Φ_w, identification, collisions, noise."""

import math

import numpy as np
import pytest

from beams_beacons.codes import beams_code
from beams_sensor.decoder import (STATUS_NAMES, CodeBook, EdgeStreamDecoder, classify_groups,
                                  decode_batch, decode_edges)
from beams_sensor.turret import (BeaconEmitter, ReceiverModel, TurretTiming, simulate_revolution,
                                 simulate_static_turns)

BIT = 19.25                      # ticks per bit: 30.8 us x 625 kHz
FAMILY = {i: beams_code(i, 5) for i in range(1, 6)}
TWO_PI = 2 * math.pi


def window_edges(code: str, t0: float, u0: float, u1: float) -> list[tuple[int, int]]:
    """Latched edges of ``code`` looped from tick ``t0`` (bit 0), seen through bits [u0, u1]."""
    out = []
    L = len(code)
    k = math.floor(u0)
    while k < u1:
        if code[k % L] == '1' and (k == math.floor(u0) or code[(k - 1) % L] == '0'):
            j = k
            while code[(j + 1) % L] == '1' and j + 1 < u1:
                j += 1
            s, e = max(k, u0), min(j + 1, u1)
            out += [(math.floor(t0 + s * BIT), 1), (math.floor(t0 + e * BIT), 0)]
            k = j + 1
        else:
            k += 1
    return out


def test_hand_built_window_of_c3():
    # C_3 = 111 0 1111111 0 from tick 1000, two code periods: bursts of 3, 7, 3, 7 bits.
    edges = window_edges(FAMILY[3], 1000.0, 0.0, 23.0)
    assert edges == [(1000, 1), (1057, 0), (1077, 1), (1211, 0), (1231, 1), (1288, 0),
                     (1308, 1), (1442, 0)]
    (d,) = decode_edges(edges, FAMILY)
    assert (d.beacon_id, d.status, d.rising_tick, d.falling_tick) == (3, 'ok', 1000, 1442)
    assert d.bearing == pytest.approx(TWO_PI * 1221 / 62_400)          # eq. 7
    assert d.window == pytest.approx(TWO_PI * 442 / 62_400)            # eq. 23
    # Votes: the (gap, burst, gap) triples around the 2 complete bursts + the (burst, gap, burst)
    # triple between them.
    assert d.votes == {3: 3} and d.bad_durations == 0
    assert d.n_edges == 8


def test_window_straddling_the_zero_reference():
    # A C_2 window from 191 ticks before the 4th zero reference to 271 ticks after it:
    # rising at floor(t0 + 0.5 x 19.25) = t0 + 9, falling at floor(t0 + 24.5 x 19.25) = t0 + 471.
    t0 = 3 * 62_400 - 200
    edges = window_edges(FAMILY[2], t0, 0.5, 24.5)
    assert (edges[0][0], edges[-1][0]) == (t0 + 9, t0 + 471)
    (d,) = decode_edges(edges, FAMILY)
    assert d.status == 'ok' and d.beacon_id == 2
    # mid = t0 + 240 = 40 ticks past angle 0.
    assert d.bearing == pytest.approx(TWO_PI * 40 / 62_400)
    # Fed in two chunks split at the zero reference, the stream decoder gives the same.
    dec = EdgeStreamDecoder(FAMILY)
    cut = next(i for i, (t, _) in enumerate(edges) if t >= 3 * 62_400)
    got = dec.feed(edges[:cut], now_tick=3 * 62_400) + dec.feed(edges[cut:]) + dec.flush()
    assert got == [d]
    # A window just before the boundary has a bearing just under 2 pi.
    (d2,) = decode_edges(window_edges(FAMILY[2], 62_400 - 300, 0.0, 12.0), FAMILY)
    assert TWO_PI - 0.02 < d2.bearing < TWO_PI


def test_two_beacons_in_one_window_are_a_collision():
    # C_1 immediately followed (one bit later) by C_4: one group holding two codes.
    a = window_edges(FAMILY[1], 5000.0, 0.0, 22.0)
    b = window_edges(FAMILY[4], a[-1][0] + BIT, 0.0, 22.0)
    (d,) = decode_edges(a + b, FAMILY)
    assert d.status == 'collision' and d.beacon_id is None
    assert {1, 4} <= set(d.votes)
    # Apart by more than the 4-bit timeout they are two clean detections.
    far = window_edges(FAMILY[4], a[-1][0] + 5 * BIT, 0.0, 22.0)
    assert [(x.beacon_id, x.status) for x in decode_edges(a + far, FAMILY)] == [(1, 'ok'),
                                                                                 (4, 'ok')]


def test_overlapping_beacons_from_the_physics_are_never_a_valid_bearing():
    timing = TurretTiming()
    rx = ReceiverModel()
    rng = np.random.default_rng(1)
    results = {}
    for sep_deg in (1.5, 3.0, 6.5):
        a, b = math.radians(60.0), math.radians(60.0 + sep_deg)
        beacons = [BeaconEmitter(1, 2 * math.cos(a), 2 * math.sin(a), 0.0, FAMILY[1],
                                 phase_s=1e-4, drift_ppm=7.0),
                   BeaconEmitter(3, 2 * math.cos(b), 2 * math.sin(b), 0.0, FAMILY[3],
                                 drift_ppm=-9.0)]
        edges = []
        for k in range(30):
            edges += simulate_revolution(beacons, (0.0, 0.0, 0.0), k, timing=timing,
                                         receiver=rx, rng=rng).edges()
        results[sep_deg] = [(d.status, d.beacon_id) for d in decode_edges(edges, FAMILY)]
    # Windows are 4.76 deg wide at 2 m: 1.5 and 3 deg apart they overlap in every turn.
    assert results[1.5] == [('collision', None)] * 30
    assert results[3.0] == [('collision', None)] * 30
    assert sorted(results[6.5]) == sorted([('ok', 1), ('ok', 3)] * 30)


def test_maximum_range_window_of_about_20_bits():
    """At 6 m a 40 mW/sr beacon gives a 20.3-bit window: every code is still identified in
    every turn, with the real receiver (AND hypothesis, AGC jitter)."""
    timing = TurretTiming()
    rx = ReceiverModel()
    w = 2 * rx.half_window(0.04, 6.0)
    assert w / (timing.omega * 30.8e-6) == pytest.approx(20.26, abs=0.01)
    rng = np.random.default_rng(2)
    n = 2000
    for i, code in FAMILY.items():
        beacon = BeaconEmitter(i, 6.0, 0.0, 0.0, code)
        out = simulate_static_turns(beacon, w, 0.5, np.arange(n), timing=timing, receiver=rx,
                                    rng=rng, phase_offsets_s=rng.uniform(0, 12 * 30.8e-6, n))
        r, f = out.ticks()
        res, bearing, window = decode_batch(r, f, out.n_bursts, FAMILY)
        assert np.all(res.status == 0), (i, np.bincount(res.status))
        assert np.all(np.array(list(FAMILY))[res.code_index] == i)
        # mean window = 20.26 bits - p0' phi0' (AND hypothesis: 0.26 x 1.56 bits) = 19.86 bits
        assert np.mean(window) / (timing.omega * 30.8e-6) == pytest.approx(19.86, abs=0.1)
    # The per-edge decoder agrees on the same kind of window.
    beacon = BeaconEmitter(5, 6 * math.cos(1.0), 6 * math.sin(1.0), 0.0, FAMILY[5],
                           power_w_sr=0.04, phase_s=3e-5)
    edges = []
    for k in range(20):
        edges += simulate_revolution([beacon], (0.0, 0.0, 0.0), k, timing=timing, receiver=rx,
                                     rng=rng).edges()
    assert [(d.beacon_id, d.status) for d in decode_edges(edges, FAMILY)] == [(5, 'ok')] * 20


def test_random_noise_edges_are_unknown():
    rng = np.random.default_rng(3)
    # Short glitches (2-9 ticks, under half a bit) in bunches: nothing matches a code.
    edges, t = [], 1000
    for _ in range(200):
        for _ in range(rng.integers(1, 8)):
            t += int(rng.integers(10, 60))
            w = int(rng.integers(2, 10))
            edges += [(t, 1), (t + w, 0)]
            t += w
        t += 500
    dets = decode_edges(edges, FAMILY)
    assert len(dets) == 200 and {d.status for d in dets} == {'unknown'}
    assert all(d.beacon_id is None for d in dets)
    # Random edges at random instants (mean 20 ticks apart): never a valid detection.
    ticks = np.cumsum(rng.exponential(20.0, 20_000)).astype(np.int64)
    levels = np.arange(ticks.size) % 2 == 0
    dets = decode_edges(list(zip(ticks.tolist(), levels.astype(int).tolist())), FAMILY)
    assert len(dets) > 50
    assert all(d.status != 'ok' for d in dets)


def test_drifting_beacon_clocks_are_still_decoded():
    """Unsynchronised beacons whose quartz runs ±200 ppm off (ten times a cheap crystal)."""
    timing = TurretTiming()
    rx = ReceiverModel()
    rng = np.random.default_rng(5)
    pos = {1: (-0.062, -0.062), 2: (-0.062, 2.062), 3: (3.062, 2.062), 4: (3.062, -0.062)}
    drift = {1: 200.0, 2: -200.0, 3: 150.0, 4: -75.0}
    beacons = [BeaconEmitter(i, *pos[i], 0.35, FAMILY[i], power_w_sr=0.08,
                             phase_s=rng.uniform(0, 369.6e-6), drift_ppm=drift[i]) for i in pos]
    edges = []
    for k in range(40):
        edges += simulate_revolution(beacons, (1.2, 0.7, 0.4), k, timing=timing, receiver=rx,
                                     rng=rng, mount=(0.0, 0.0, 0.35)).edges()
    dets = decode_edges(edges, {i: FAMILY[i] for i in pos})
    ok = [d for d in dets if d.status == 'ok']
    assert len(ok) >= 4 * 39
    assert {d.beacon_id for d in ok} == {1, 2, 3, 4}
    # 200 ppm shrinks a 9-bit burst by 0.0018 bit: far inside the 0.4-bit tolerance.
    assert all(d.bad_durations == 0 for d in ok)


def test_incomplete_groups_and_missed_edges():
    full = window_edges(FAMILY[2], 10_000.0, 0.0, 24.0)
    # Stream starting inside a window (first edge falling) and ending inside one (last rising).
    dets = decode_edges(full[3:] + window_edges(FAMILY[4], 20_000.0, 0.0, 24.0)
                        + [(30_000, 1)], FAMILY)
    assert [(d.beacon_id, d.status) for d in dets] == [(None, 'unknown'), (4, 'ok')]
    # A missed capture (two rising edges in a row) makes the signal inconsistent: one code, a
    # bad duration -> invalid (not an overlap of beacons).
    broken = full[:4] + [(full[4][0], 1)] + full[4:]
    (d,) = decode_edges(broken, FAMILY)
    assert d.status == 'invalid' and d.bad_durations >= 1 and d.beacon_id is None


def test_duration_tolerance():
    book = CodeBook(FAMILY, bit_ticks=BIT)
    d = np.array([19.25, 19.25 * 1.39, 19.25 * 1.41, 19.25 * 7.0, 5.0])
    assert book.classify(d).tolist() == [1, 1, 0, 7, 0]
    # A 1.45-bit gap inside a C_5 window is a bad duration -> the group is rejected as invalid.
    e = window_edges(FAMILY[5], 0.0, 0.0, 22.0)
    e = e[:2] + [(t + 9, lv) for t, lv in e[2:]]
    (d,) = decode_edges(e, FAMILY)
    assert d.status == 'invalid' and d.votes == {5: 2} and d.bad_durations == 1
    # tolerated with max_bad = 1
    (d,) = decode_edges(e, FAMILY, max_bad=1)
    assert (d.status, d.beacon_id) == ('ok', 5)


def test_constant_code_family_and_input_validation():
    (d,) = decode_edges([(100, 1), (500, 0)], {7: '1'})
    assert (d.beacon_id, d.status) == (7, 'ok')
    with pytest.raises(ValueError, match='tick order'):
        decode_edges([(100, 1), (50, 0)], FAMILY)
    with pytest.raises(ValueError, match='level must be 0 or 1'):
        decode_edges([(100, 2)], FAMILY)
    with pytest.raises(ValueError, match='tick must be an integer'):
        decode_edges([(100.5, 1)], FAMILY)
    with pytest.raises(ValueError, match=r'codes\[3\]'):
        decode_edges([], {3: '1021'})
    with pytest.raises(ValueError, match='mapping'):
        decode_edges([], ['101'])
    assert decode_edges(np.array([[100, 1], [300, 0]]), {1: '1'})[0].status == 'ok'
    assert decode_edges([], FAMILY) == []


def test_several_codes_are_a_collision_one_code_with_bad_durations_is_invalid():
    """The paper counts the codes seen and the bad durations apart (Section IV-D): a window with
    two codes (or merged carriers) is a collision, one code with a bad duration is invalid."""
    a = window_edges(FAMILY[2], 5000.0, 0.0, 36.0)          # bursts 2, 8, 2, 8, 2, 8 bits
    late = a[:9] + [(a[9][0] + 9, 0)] + a[10:]               # 5th burst ends 0.47 bit late
    (d,) = decode_edges(late, FAMILY)
    assert (d.status, set(d.votes), d.bad_durations) == ('invalid', {2}, 2)   # burst + gap
    a = a[:8]                                                 # two periods: 2, 8, 2, 8
    b = window_edges(FAMILY[4], a[-1][0] + BIT, 0.0, 24.0)
    (d,) = decode_edges(a + b, FAMILY)
    assert d.status == 'collision' and len(d.votes) == 2
    # Merged carriers: a 15-bit burst, longer than any run of the family, after one clean code.
    merged = a + [(a[-1][0] + round(BIT), 1), (a[-1][0] + round(16 * BIT), 0)]
    (d,) = decode_edges(merged, FAMILY)
    assert d.status == 'collision'
    # The vectorised classifier: bursts 2 | 8 | 2 | cut, gaps 1, 1 and 1.6 bits; the last gap
    # reads as 2 bits, which no code has, and so is the (1, 2, 2) triple around it: 2 bad.
    res = classify_groups(np.array([[0.0, 57.0, 231.0, 300.0]]),
                          np.array([[38.0, 212.0, 269.0, 400.0]]), np.array([4]),
                          CodeBook(FAMILY, bit_ticks=BIT))
    assert res.status.tolist() == [3] and STATUS_NAMES[3] == 'invalid'
    assert res.votes[0].tolist() == [0, 2, 0, 0, 0] and res.bad.tolist() == [2]


def test_checksum_rule_asks_for_two_complete_bursts_of_the_code():
    """min_checksums = k: k (burst, gap, burst) matches (for eq. 6: two consecutive complete
    bursts summing to 2 Nc). C_3 = 111 0 1111111 0: a window holding one complete burst only is
    ok by the default rule, not with the checksum; two periods hold one, 2.5 periods two."""
    one_burst = window_edges(FAMILY[3], 1000.0, 2.0, 13.0)      # cut 1 | 0 | 7 | 0 | cut 1
    (d,) = decode_edges(one_burst, FAMILY)
    assert (d.status, d.beacon_id, d.votes) == ('ok', 3, {3: 1})
    (d,) = decode_edges(one_burst, FAMILY, min_checksums=1)
    assert (d.status, d.beacon_id) == ('unknown', None)
    two_periods = window_edges(FAMILY[3], 1000.0, 0.0, 23.0)    # 3 | 7 | 3 | 7: one checksum
    assert decode_edges(two_periods, FAMILY, min_checksums=1)[0].status == 'ok'
    assert decode_edges(two_periods, FAMILY, min_checksums=2)[0].status == 'unknown'
    longer = window_edges(FAMILY[3], 1000.0, 0.0, 30.0)         # 3 | 7 | 3 | 7 | 3: two
    assert decode_edges(longer, FAMILY, min_checksums=2)[0].status == 'ok'
    # The batch path and the stream decoder agree; the constant code has no checksum.
    r = np.array([[1000.0, 1077.0, 1231.0, 1308.0]])
    f = np.array([[1057.0, 1211.0, 1288.0, 1442.0]])
    for k, want in ((1, 0), (2, 2)):
        res, _, _ = decode_batch(r, f, np.array([4]), FAMILY, min_checksums=k)
        assert res.status.tolist() == [want] and res.checksums[0].tolist() == [0, 0, 1, 0, 0]
    assert decode_edges([(100, 1), (500, 0)], {7: '1'}, min_checksums=1)[0].status == 'unknown'
    for bad in (-1, 0.5, True):
        with pytest.raises(ValueError, match='min_checksums'):
            EdgeStreamDecoder(FAMILY, min_checksums=bad)
