"""The optimised turret, decoder and localization paths against independent references.

The fast paths (issue 10's offline speed, issue 14's Table II time) are checked on random cases
against something written another way, so that the two can disagree: the bursts of a window
walked bit by bit (gate_code), the decoder's rules applied group by group from the code strings
(classify_groups), the receiver output sampled at every tick from the model's equations
(simulate_counts), each BEARINGS field from the layout's definition (the decoder's records), the
analytic-derivative Newton against the finite-difference one (find_windows), a pose history's
state against its own vectorised evaluation and finite differences. No timing here: speed is
measured by ``bench/bench_sim.py``.
"""

from __future__ import annotations

import collections
import itertools
import math

import numpy as np
import pytest

from beams_beacons.codes import beams_code
from beams_sensor.bearings import STATUS_CODE
from beams_sensor.decoder import STATUS_COLLISION, STATUS_INVALID, STATUS_OK
from beams_sensor.turret import (code_runs, find_windows, gate_code, merge_bursts,
                                 receiver_response)
from interfaces_py import layouts
from interfaces_py.planar import mount_point

RNG_SEEDS = range(40)


# --------------------------------------------------------------------------------------------
# turret.gate_code: searchsorted of the cut runs, checked against the bits one by one
# --------------------------------------------------------------------------------------------

def _bursts_bit_by_bit(c_r: float, c_f: float, u_r: float, u_f: float, code: str) -> list:
    """E AND R_0 of one window from the definition (Section VI-A): during bit k (emission
    position u in [k, k+1)) the carrier is on when the code's symbol k mod L is 1; a burst is a
    maximal stretch of 'on' inside the window [u_r, u_f], mapped to counts along the window
    (u and the count are both linear in time). A plain walk over the bits the window covers."""
    out, start, end = [], None, None
    k = math.floor(u_r)
    while k < u_f:
        if code[k % len(code)] == '1':          # every bit visited overlaps the window
            start = max(float(k), u_r) if start is None else start
            end = min(k + 1.0, u_f)
        elif start is not None:
            out.append((start, end))
            start = None
        k += 1
    if start is not None:
        out.append((start, end))
    per_bit = (c_f - c_r) / (u_f - u_r)
    return [(c_r + (a - u_r) * per_bit, c_r + (b - u_r) * per_bit) for a, b in out]


CODES = ['110', '1011', beams_code(1, 5), beams_code(3, 5), beams_code(2, 7), '1' * 5 + '0',
         '1010011101', '1']


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_gate_code_cuts_the_bursts_the_bits_give(seed):
    rng = np.random.default_rng(seed)
    code = CODES[seed % len(CODES)]
    M = int(rng.integers(1, 300))
    c_r = rng.uniform(-1e6, 1e6, M)
    width_bits = np.where(rng.random(M) > 0.05, rng.uniform(0.0, 80.0, M), 1e-9)  # some tiny
    bit_counts = rng.uniform(5.0, 30.0)
    c_f = c_r + width_bits * bit_counts
    u_r = rng.uniform(-1e5, 1e5, M)
    if seed % 3 == 0:
        u_r = np.round(u_r)                       # windows opening exactly on a bit boundary
    u_f = u_r + width_bits
    start, end = gate_code(c_r, c_f, u_r, u_f, code_runs(code))
    assert start.shape == end.shape and start.shape[0] == M
    widest = 0
    for m in range(M):
        want = _bursts_bit_by_bit(*(float(v[m]) for v in (c_r, c_f, u_r, u_f)), code)
        n = int(np.isfinite(start[m]).sum())
        assert n == len(want), m
        assert np.all(np.isnan(start[m, n:])) and np.all(np.isnan(end[m, n:]))   # padding
        np.testing.assert_allclose(start[m, :n], [w[0] for w in want], rtol=0, atol=1e-6)
        np.testing.assert_allclose(end[m, :n], [w[1] for w in want], rtol=0, atol=1e-6)
        widest = max(widest, n)
    assert start.shape[1] == widest                # no column of padding only


# --------------------------------------------------------------------------------------------
# decoder.classify_groups: (K, G) arrays, lookup tables and bincount votes, checked against a
# walk over each group's durations with the code family's runs
# --------------------------------------------------------------------------------------------

def _cyclic_runs(code: str) -> list[tuple[str, int]]:
    """(symbol, length) of the runs of a code emitted in a loop, from a burst after a gap."""
    k = next(i for i in range(len(code)) if code[i] == '1' and code[i - 1] == '0')
    return [(sym, len(list(grp))) for sym, grp in itertools.groupby(code[k:] + code[:k])]


def _classify_one_by_one(rise, fall, n_bursts, codes: dict, bit: float, tol: float,
                         slack_bits: float, *, max_bad: int, min_votes: int, min_checksums: int,
                         extra_bad) -> dict:
    """The decoder's rules (module doc of beams_sensor.decoder) for one group at a time, from
    the code strings: durations in whole bits; a triple (gap, burst, gap) around each complete
    burst votes for the one code holding it, or is a bad duration in none; (burst, gap, burst)
    around each gap between complete bursts votes and counts as a checksum; a burst longer
    than any of the family's is a collision of merged carriers."""
    names = list(codes)
    cyclic = {i: _cyclic_runs(c) for i, c in enumerate(codes.values()) if '0' in c}
    constant = [i for i, c in enumerate(codes.values()) if '0' not in c]
    longest = max((n for runs in cyclic.values() for _, n in runs), default=1)
    bursts_ok = {n for runs in cyclic.values() for sym, n in runs if sym == '1'}
    gaps_ok = {n for runs in cyclic.values() for sym, n in runs if sym == '0'}
    triples = {'1': {}, '0': {}}        # centre symbol -> {(before, centre, after): codes}
    for i, runs in cyclic.items():
        for j, (sym, n) in enumerate(runs):
            key = (runs[j - 1][1], n, runs[(j + 1) % len(runs)][1])
            triples[sym].setdefault(key, set()).add(i)
    too_long = (max(bursts_ok, default=0) + tol) * bit

    def bits(d: float) -> int:
        n = round(d / bit)
        return n if 1 <= n < longest + 2 and abs(d - n * bit) <= tol * bit else 0

    out = {k: [] for k in ('status', 'code_index', 'votes', 'bad', 'checksums')}
    for g, nb in enumerate(int(v) for v in n_bursts):
        rs, fs = rise[g].tolist(), fall[g].tolist()      # Python floats
        raw = [fs[k] - rs[k] for k in range(nb)]
        b = [bits(d) for d in raw]
        gap = [bits(rs[k + 1] - fs[k]) for k in range(nb - 1)]
        votes, checks = [0] * len(names), [0] * len(names)
        bad = 0 if extra_bad is None else int(extra_bad[g])
        bad += sum(n not in gaps_ok for n in gap)
        bad += sum(b[k] not in bursts_ok for k in range(1, nb - 1))
        merged = sum(raw[k] > too_long for k in range(1, nb - 1))
        cut = 0
        if nb >= 2:
            cut = (raw[-1] > too_long) + (raw[0] > too_long + slack_bits * bit)
        if len(constant) == 1:          # a constant carrier has no longest burst
            cut = merged = 0
        bad += cut
        for k in range(1, nb - 1):      # (gap, burst, gap)
            key = (gap[k - 1], b[k], gap[k])
            if 0 in key:
                continue
            holders = triples['1'].get(key, set())
            bad += not holders
            if len(holders) == 1:
                votes[next(iter(holders))] += 1
        for k in range(1, nb - 2):      # (burst, gap, burst)
            key = (b[k], gap[k], b[k + 1])
            if 0 in key:
                continue
            holders = triples['0'].get(key, set())
            bad += not holders
            if len(holders) == 1:
                i = next(iter(holders))
                votes[i] += 1
                checks[i] += 1
        if len(constant) == 1 and nb == 1:
            votes[constant[0]] += 1
        voted = [i for i, v in enumerate(votes) if v > 0]
        best = votes.index(max(votes)) if voted else -1
        status = 2
        if len(voted) == 1:
            if bad > max_bad:
                status = 3
            elif votes[best] >= min_votes and checks[best] >= min_checksums:
                status = 0
        if len(voted) >= 2 or cut + merged > 0:
            status = 1
        for k, v in zip(out, (status, best, votes, bad, checks)):
            out[k].append(v)
    return out


def _random_groups(rng, book_bits, n_groups, K):
    """Random edge groups: whole-bit durations with jitter, some off-grid, some very long."""
    bit = 19.25
    n = rng.integers(1, 12, size=(n_groups, 2 * K))
    n[rng.random(n.shape) < 0.03] = rng.integers(20, 40)
    d = n * bit + rng.normal(0.0, rng.choice([0.5, 4.0, 9.0]), n.shape)
    d = np.maximum(d, 1.0)
    edges = np.cumsum(d, axis=1) + rng.uniform(0, 62_400, (n_groups, 1))
    rise, fall = edges[:, 0::2].copy(), edges[:, 1::2].copy()
    nb = rng.integers(0, K + 1, n_groups)
    pad = np.arange(K)[None, :] >= nb[:, None]
    fill = rng.choice([-1.0, np.nan])
    rise[pad] = fill
    fall[pad] = fill
    return rise, fall, nb


# code books the decoder tests draw from: one code, families of 5- and 7-bit codes, a one-bit
# code beside another, two short codes
CODE_FAMILIES = [{0: beams_code(1, 5)},
                 {i: beams_code(i, 5) for i in range(1, 5)},
                 {i: beams_code(i, 7) for i in range(1, 6)},
                 {0: '1', 1: beams_code(2, 5)},
                 {7: '1011', 8: '110'}]


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_classify_groups_follows_the_rules_group_by_group(seed):
    from beams_sensor.decoder import CodeBook, classify_groups

    rng = np.random.default_rng(100 + seed)
    codes = CODE_FAMILIES[seed % len(CODE_FAMILIES)]
    book = CodeBook(codes, bit_ticks=19.25, tolerance_bits=float(rng.uniform(0.2, 0.45)))
    if seed % 4 < 2:
        K = int(rng.integers(0, 14))
        rise, fall, nb = _random_groups(rng, 19.25, int(rng.integers(1, 400)), K)
    else:       # real windows of one of the codes, jittered edges: mostly decodable
        from beams_sensor.turret import (BeaconEmitter, ReceiverModel, TurretTiming,
                                         simulate_static_turns)
        bid = list(codes)[int(rng.integers(len(codes)))]
        beacon = BeaconEmitter(bid, 1.0, 0.0, 0.0, codes[bid])
        rx = ReceiverModel(first_edge_sigma_s=float(rng.uniform(0, 30e-6)),
                           edge_sigma_s=float(rng.uniform(0, 4e-6)))
        edges = simulate_static_turns(beacon, math.radians(rng.uniform(0.5, 6.0)),
                                      float(rng.uniform(0, 2 * math.pi)), np.arange(300),
                                      timing=TurretTiming(), receiver=rx, rng=rng,
                                      phase_offsets_s=rng.uniform(0, 1e-3, 300))
        rise, fall = edges.ticks()
        nb = edges.n_bursts
    kw = dict(max_bad=int(rng.integers(0, 3)), min_votes=int(rng.integers(1, 3)),
              min_checksums=int(rng.integers(0, 3)))
    extra = rng.integers(0, 2, nb.size) if seed % 2 else None
    got = classify_groups(rise, fall, nb, book, extra_bad=extra, **kw)
    want = _classify_one_by_one(rise, fall, nb, codes, 19.25, book.tolerance_bits,
                                book.first_edge_slack_bits, extra_bad=extra, **kw)
    for name, dtype in (('status', np.int8), ('code_index', np.int64), ('votes', np.int64),
                        ('bad', np.int64), ('checksums', np.int64)):
        g = getattr(got, name)
        assert g.dtype == dtype, name
        assert g.tolist() == want[name], name


# --------------------------------------------------------------------------------------------
# turret.find_windows: Newton on floats with the analytic derivative (pose.state) against the
# array Newton with the finite difference at c + 1 (kept for plain pose callables)
# --------------------------------------------------------------------------------------------

def _random_history(rng, n=60, dt=0.02):
    from interfaces_py.pose_history import TwistPoseHistory

    h = TwistPoseHistory(max_age_s=2.0)
    x, y, yaw = rng.uniform(0.5, 2.5), rng.uniform(0.5, 1.8), rng.uniform(-math.pi, math.pi)
    t = rng.uniform(0.0, 5.0)
    v, w = rng.uniform(-0.5, 0.5), rng.uniform(-3.0, 3.0) * (rng.random() > 0.2)
    for _ in range(n):
        t += dt
        if rng.random() < 0.1:
            v, w = rng.uniform(-0.5, 0.5), rng.uniform(-3.0, 3.0)
        x += v * dt * math.cos(yaw)
        y += v * dt * math.sin(yaw)
        yaw = (yaw + w * dt + math.pi) % (2 * math.pi) - math.pi
        h.add(t, (x, y, yaw), (v, 0.0 if rng.random() < 0.7 else rng.uniform(-0.1, 0.1), w))
    return h


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_pose_state_is_the_pose_function_and_its_rate(seed):
    from beams_sensor.turret import Trajectory

    rng = np.random.default_rng(200 + seed)
    hist = _random_history(rng)
    t_last = hist.last_time
    traj = Trajectory(np.cumsum(rng.uniform(0.01, 0.1, 30)), rng.uniform(0, 3, 30),
                      rng.uniform(0, 2, 30), rng.uniform(-3, 3, 30))
    samples = hist.times()
    times = np.concatenate([rng.uniform(t_last - 1.5, t_last + 0.2, 50), [t_last],
                            samples[-5:], [samples[0] - 0.1, samples[0]]])
    for f, ts in ((hist, times), (traj, np.concatenate([rng.uniform(-0.5, 3.5, 50),
                                                         traj.times()]))):
        x, y, yaw = f(ts)
        for k, t in enumerate(ts.tolist()):
            st = f.state(t)
            assert st[:3] == pytest.approx((x[k], y[k], yaw[k]), rel=1e-15, abs=1e-15)
            # the rate: a one-sided difference on the side the segment continues
            eps = 1e-7
            ahead = np.array(f(np.array([t + eps]))).ravel()
            if t in f.times():
                continue                         # a kink: either side's slope is right
            assert st[3:] == pytest.approx(tuple((ahead - np.array(st[:3])) / eps), abs=2e-5)


def test_window_search_grid_is_numpy_arange():
    """find_windows' grid on floats (turret._arange) is np.arange's, value for value, over
    chunk-like spans at counts up to 1e9 (hours of turning) and the degenerate lengths."""
    from beams_sensor.turret import _arange

    rng = np.random.default_rng(2500)
    step = 62_400 / 64.0
    for _ in range(20_000):
        a = float(rng.uniform(-1e9, 1e9)) if rng.uniform() < 0.5 else float(rng.uniform(-1e4, 1e5))
        b = a + float(rng.uniform(-1.0, 40.0)) * step
        assert _arange(a, b, step) == np.arange(a, b, step).tolist()
    for n in (0, 1, 2, 3):
        assert _arange(10.0, 10.0 + n * step, step) == np.arange(10.0, 10.0 + n * step,
                                                                 step).tolist()


def test_find_windows_matches_the_finite_difference_newton():
    found = sum(_compare_find_windows(seed) for seed in range(60))
    assert found > 100          # the cases do have windows, rises and falls on both paths


def _random_turret_case(rng):
    """(truth history, slipping timing, receiver, 1-6 beacons, turret mount) drawn from rng: the
    window-search cases of the tests below."""
    from beams_sensor.motor import SlippingTurretTiming
    from beams_sensor.turret import BeaconEmitter, ReceiverModel

    hist = _random_history(rng)
    timing = SlippingTurretTiming(zero_tick=int(rng.integers(0, 62_400)),
                                  t0_s=float(rng.uniform(-1, 1)),
                                  speed_error=float(rng.uniform(-0.02, 0.02)))
    rx = ReceiverModel(fov_sigma_rad=math.radians(rng.uniform(0.5, 2.0)),
                       max_half_window_rad=math.radians(rng.choice([3.0, 20.0])))
    beacons = [BeaconEmitter(i, float(rng.uniform(-0.5, 3.5)), float(rng.uniform(-0.5, 2.5)),
                             float(rng.uniform(0, 0.5)), power_w_sr=float(rng.uniform(0.005, 0.2)))
               for i in range(int(rng.integers(1, 7)))]
    mount = (float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)), 0.3)
    return hist, timing, rx, beacons, mount


def _compare_find_windows(seed):

    rng = np.random.default_rng(300 + seed)
    hist, timing, rx, beacons, mount = _random_turret_case(rng)
    c_lo = float(timing.count_at(hist.last_time - rng.uniform(0.05, 1.0)))
    c_hi = c_lo + float(rng.uniform(100.0, 2 * 62_400))
    kw = dict(timing=timing, receiver=rx, mount=mount)
    fast = find_windows(beacons, hist, c_lo, c_hi, **kw)
    slow = find_windows(beacons, lambda t: hist(t), c_lo, c_hi, **kw)   # no .state: arrays
    assert [w.beacon_id for w in fast] == [w.beacon_id for w in slow]
    for a, b in zip(fast, slow):
        assert a.rise_count == pytest.approx(b.rise_count, abs=1e-6)
        assert a.fall_count == pytest.approx(b.fall_count, abs=1e-6)
        assert a.bearing == pytest.approx(b.bearing, abs=1e-9)
        assert a.distance_m == pytest.approx(b.distance_m, abs=1e-9)
        assert a.time_s == pytest.approx(b.time_s, abs=1e-12)
    return len(fast)


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_compact_of_one_row_keeps_the_kept_entries_in_order(seed):
    from beams_sensor.turret import _compact

    rng = np.random.default_rng(400 + seed)
    n = int(rng.integers(0, 50))
    keep = rng.random((1, n)) < rng.uniform(0, 1)
    a, b = rng.normal(size=(1, n)), rng.normal(size=(1, n))
    for got, row in zip(_compact(keep, a, b), (a, b)):
        want = [v for v, k in zip(row[0].tolist(), keep[0].tolist()) if k]
        assert got.shape == (1, len(want)) and got[0].tolist() == want


# --------------------------------------------------------------------------------------------
# bounds.bound_along_run: the true poses of all events interpolated at once
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_truth_at_equals_the_per_event_interpolator(seed):
    from localization.bounds import _truth_at, _truth_interpolator

    rng = np.random.default_rng(500 + seed)
    n = int(rng.integers(1, 200))
    truth = np.column_stack([rng.permutation(np.cumsum(rng.uniform(0.001, 0.05, n))),
                             rng.uniform(0, 3, n), rng.uniform(0, 2, n),
                             rng.uniform(-math.pi, math.pi, n)])
    t0, t1, at = _truth_interpolator(truth)
    times = np.sort(np.concatenate([rng.uniform(t0, t1, 50), truth[:5, 0]]))
    for got, t in zip(_truth_at(truth, times), times):
        np.testing.assert_array_equal(got, at(float(t)))


# --------------------------------------------------------------------------------------------
# turret.simulate_counts (windows by Newton, bursts by the code's runs, a chunk without windows
# returning at once) against the receiver output sampled at every tick from its definition
# --------------------------------------------------------------------------------------------

def _receiver_output_per_tick(beacons, pose, ticks: np.ndarray, timing, receiver, mount):
    """The ideal receiver's output E AND R_0 at each (integer) count of ``ticks``, straight from
    the model: the turret at its offset on base_link, turned by eq. 1; a beacon is in the window
    while the power it sends into the receiver is at least P_th (eq. 2-4, the window at most
    ±max_half_window); it emits while its code's current symbol is 1 (Section VI-A); beacons
    in view at once add (OR)."""
    t = timing.time_at(ticks)
    x, y, yaw = pose(t)
    tx, ty, _, _ = mount_point(x, y, yaw, mount[0], mount[1])
    level = np.zeros(ticks.shape, dtype=bool)
    for b in beacons:
        dist = np.sqrt((b.x - tx) ** 2 + (b.y - ty) ** 2 + (b.z - mount[2]) ** 2)
        off = np.angle(np.exp(1j * (yaw + timing.turret_angle(ticks)
                                    - np.arctan2(b.y - ty, b.x - tx))))
        seen = (receiver.received_power(b.power_w_sr, dist, off) >= receiver.threshold_w_m2) \
            & (np.abs(off) <= receiver.max_half_window_rad)
        level |= seen & b.emitting(t - b.ref_time_s)
    return level


@pytest.mark.parametrize('seed', RNG_SEEDS[:20])
def test_simulate_counts_latches_the_output_sampled_tick_by_tick(seed):
    from beams_sensor.turret import BeaconEmitter, ReceiverModel, TurretTiming, simulate_counts

    rng = np.random.default_rng(600 + seed)
    hist = _random_history(rng)
    timing = TurretTiming(zero_tick=int(rng.integers(0, 62_400)))
    rx = ReceiverModel.ideal()
    beacons = [BeaconEmitter(i, float(rng.uniform(0, 3)), float(rng.uniform(0, 2)), 0.4,
                             beams_code(i + 1, 5), phase_s=float(rng.uniform(0, 1e-3)),
                             power_w_sr=float(rng.choice([0.04, 0.6])))   # some windows wide
               for i in range(int(rng.integers(1, 6)))]
    mount = (float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)), 0.3)
    start = int(timing.count_at(hist.last_time - 0.5))
    limits = np.cumsum([start, *rng.integers(200, 20_000, 12)])   # consecutive chunks
    ticks = np.arange(limits[0], limits[-1] + 1)
    level = _receiver_output_per_tick(beacons, hist, ticks.astype(float), timing, rx, mount)
    ticks, level = ticks[np.argmax(~level):], level[np.argmax(~level):]   # start in the dark
    limits = np.concatenate([[ticks[0]], limits[limits > ticks[0]]])
    edges, empty = [], 0
    for c0, c1 in zip(limits[:-1].tolist(), limits[1:].tolist()):
        cap = simulate_counts(beacons, hist, float(c0), float(c1), timing=timing, receiver=rx,
                              mount=mount)
        assert np.all((cap.ticks >= c0) & (cap.ticks < c1))          # its own edges only
        switch = np.arange(c0, c1)
        switch = switch[(switch - timing.zero_tick) % timing.ticks_per_turn == 0]
        assert cap.zero_ticks.tolist() == switch.tolist()            # tripping mid-tick
        edges += list(zip(cap.ticks.tolist(), cap.levels.tolist()))
        empty += cap.ticks.size == 0
    # An edge latched at tick k happened in (k, k + 1]: the level from count k + 1 on.
    rebuilt = np.zeros(ticks.shape, dtype=bool)
    at = dict(edges)                  # the last edge of a tick is the level after it
    current = False
    for i, k in enumerate(ticks.tolist()):
        rebuilt[i] = current
        current = bool(at.get(k, current))
    assert np.array_equal(rebuilt, level), np.flatnonzero(rebuilt != level)[:5]
    assert edges and empty > 0                 # windows, and chunks without any


@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_a_chunk_without_windows_latches_nothing_and_draws_nothing(seed):
    from beams_sensor.turret import BeaconEmitter, ReceiverModel, TurretTiming, simulate_counts

    rng = np.random.default_rng(650 + seed)
    hist = _random_history(rng)
    timing = TurretTiming(zero_tick=int(rng.integers(0, 62_400)))
    far = [BeaconEmitter(1, 500.0, 500.0, 0.4, beams_code(1, 5))]     # out of range: no window
    c0 = float(timing.count_at(hist.last_time - 0.5))
    draws = np.random.default_rng(seed)
    state = draws.bit_generator.state
    cap = simulate_counts(far, hist, c0, c0 + 62_400.0, timing=timing, receiver=ReceiverModel(),
                          rng=draws)
    assert cap.ticks.size == 0 and cap.windows == [] and draws.bit_generator.state == state
    # spurious bursts are drawn (and latched) even where no beacon is in view
    noisy = ReceiverModel(noise_burst_rate_hz=300.0)
    cap = simulate_counts(far, hist, c0, c0 + 62_400.0, timing=timing, receiver=noisy,
                          rng=draws)
    assert cap.ticks.size > 0 and draws.bit_generator.state != state


# --------------------------------------------------------------------------------------------
# localization.measurements.LocalizationInputs.bearings: the record rules on Python lists
# against the array version
# --------------------------------------------------------------------------------------------

def _reference_bearing_rules(batch, history_s):
    """(drops [(reason, n)], the records passed on) as the array version selected them."""
    from interfaces_py.checks import MAX_VARIANCE, MIN_VARIANCE

    drops = []
    status_known = np.isin(batch['status'], list(layouts.STATUS_NAMES))
    if not np.all(status_known):
        drops.append(('invalid_record', int(np.sum(~status_known))))
    ok = batch[batch['status'] == layouts.STATUS_OK]
    valid = (ok['variance'] >= MIN_VARIANCE) & (ok['variance'] <= MAX_VARIANCE) \
        & (ok['bearing'] >= 0) & (ok['bearing'] < 2 * math.pi + 1e-9) \
        & (np.abs(ok['time']) <= history_s)
    if not np.all(valid):
        drops.append(('invalid_record', int(np.sum(~valid))))
        ok = ok[valid]
    return drops, ok


@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_bearing_record_rules_equal_the_array_version(seed):
    from localization.consistency import ConsistencyMonitor
    from localization.fusion import FusionCore
    from localization.measurements import LocalizationInputs

    rng = np.random.default_rng(700 + seed)
    for _ in range(30):
        n = int(rng.integers(0, 6))
        batch = layouts.BEARINGS.empty(n)
        batch['status'] = rng.choice([0, 0, 0, 1, 2, 3, 4, 200], n)
        batch['variance'] = rng.choice([1e-7, 1e-5, 0.0, 10.0, np.nan], n)
        batch['bearing'] = rng.choice([0.0, 1.0, 2 * math.pi, 2 * math.pi + 1e-10, -1e-3], n)
        batch['time'] = rng.choice([0.01, -0.02, 5.0, np.nan], n)
        batch['beacon_id'] = rng.integers(1, 4, n)
        core = FusionCore()
        core.set_beacon_map({1: (0.0, 0.0), 2: (3.0, 0.0), 3: (0.0, 2.0)})
        seen = []
        core.add_bearings = lambda t0, *cols, _seen=seen, _core=core: (
            _seen.append([np.asarray(c).tolist() for c in cols]),
            FusionCore.add_bearings(_core, t0, *cols))[1]
        out = LocalizationInputs(core, ConsistencyMonitor()).bearings(1.0, batch)
        drops, ok = _reference_bearing_rules(batch, core.config.history_s)
        assert [(d.reason, d.n) for d in out.drops][:len(drops)] == drops
        if len(ok):
            assert seen == [[ok[k].tolist() for k in ('time', 'beacon_id', 'bearing',
                                                        'variance')]]
        else:
            assert seen == [] and not out.fused


# --------------------------------------------------------------------------------------------
# bearings.BearingsDecoder: records filled column by column, angles without dataclasses.replace;
# decoder.EdgeStreamDecoder.feed: Python ints skip the per-value check
# --------------------------------------------------------------------------------------------

_COUNTED_AS = {STATUS_OK: 'detections_ok', STATUS_COLLISION: 'collisions_rejected',
               STATUS_INVALID: 'invalid_rejected'}


def _check_records(decoder, dets, stamp: float, rec: np.ndarray, counts_before: dict) -> None:
    """``rec`` against the BEARINGS layout's definition of each field, detection by detection
    (the angles from the measured ticks per turn once a zero reference anchors them, the
    detector's nominal ones before; ticks absolute; the variance of the beacon's code, the worst
    one for what is not 'ok'; the time of the window's middle from the stamp), and the
    counters by status."""
    assert rec.dtype == layouts.BEARINGS.dtype and len(rec) == len(dets)
    anchored = decoder.origin is not None
    origin = decoder.origin if anchored else 0
    worst = max(decoder.variance.values(), default=math.nan)
    unset = layouts.BEARINGS.empty(1)[0]
    for row, det in zip(rec, dets):
        if anchored and decoder.turn_rate.started:
            fix = decoder.turn_rate_correction
            bearing = decoder.turn_rate.angle(det.mid_tick + origin, fix)
            window = decoder.turn_rate.span(det.falling_tick - det.rising_tick, fix)
        else:
            bearing, window = det.bearing, det.window
        bid = -1 if det.beacon_id is None else det.beacon_id
        if decoder._anchor is None:
            time = unset['time']
        else:
            t_a, tick_a = decoder._anchor
            time = t_a + (det.mid_tick + origin - tick_a) / decoder.timer_hz - stamp
        want = {'beacon_id': bid, 'bearing': bearing, 'x': math.cos(bearing),
                'y': math.sin(bearing), 'window': window, 'rising': det.rising_tick + origin,
                'falling': det.falling_tick + origin, 'status': STATUS_CODE[det.status],
                'variance': decoder.variance.get(bid, worst) if det.ok else worst,
                'time': time}
        for name, value in want.items():
            assert np.array_equal(row[name], np.asarray(value, rec.dtype[name]), equal_nan=True), \
                name
        assert not det.ok or bid in decoder.seen
    by_status = collections.Counter(_COUNTED_AS.get(d.status, 'unknown_groups') for d in dets)
    assert {k: decoder.counts[k] - counts_before.get(k, 0) for k in decoder.counts
            if decoder.counts[k] != counts_before.get(k, 0)} == dict(by_status)


@pytest.mark.parametrize('seed', RNG_SEEDS[:6])
def test_bearings_decoder_records_hold_what_the_layout_defines(seed):
    from beams_sensor.bearings import BearingsDecoder
    from beams_sensor.decoder import EdgeStreamDecoder
    from beams_sensor.motor import SlippingTurretTiming
    from beams_sensor.simulation import TurretSimulator
    from beams_sensor.turret import BeaconEmitter, ReceiverModel
    from interfaces_py.pose_history import TwistPoseHistory

    rng = np.random.default_rng(800 + seed)
    timing = SlippingTurretTiming(zero_tick=int(rng.integers(0, 62_400)),
                                  speed_error=float(rng.uniform(-0.01, 0.01)))
    rx = ReceiverModel()
    codes = {i: beams_code(i, 5) for i in range(1, 5)}
    emitters = {i: BeaconEmitter(i, float(rng.uniform(-0.5, 3.5)), float(rng.uniform(-0.5, 2.5)),
                                 0.4, codes[i], phase_s=float(rng.uniform(0, 1e-3)))
                for i in codes}
    noisy = ReceiverModel(noise_burst_rate_hz=400.0)   # spurious bursts: groups not 'ok'
    sim = TurretSimulator(timing, noisy, (0.05, 0.0, 0.3), np.random.default_rng(seed),
                          np.random.default_rng(seed + 1), max_catch_up=10 ** 9)
    sim.emitters = emitters
    decoder = BearingsDecoder(receiver=rx)
    decoder.set_codes(codes)
    checked = []

    def records(dets, stamp):               # every call checked where it happens
        before = dict(decoder.counts)
        rec = BearingsDecoder.records(decoder, dets, stamp)
        _check_records(decoder, dets, stamp, rec, before)
        checked.extend(d.status for d in dets)
        return rec

    decoder.records = records
    hist = TwistPoseHistory()
    x, y, yaw, t = 1.5, 1.0, 0.3, 0.0
    for _ in range(100):
        t += 0.02
        x, y, yaw = x + 0.004 * math.cos(yaw), y + 0.004 * math.sin(yaw), yaw + 0.02
        hist.add(t, (x, y, yaw), (0.2, 0.0, 1.0))
        for chunk in sim.step(t, hist):
            events, stamp, end = sim.edges_message(chunk)
            decoder.feed(events, stamp, until_tick=end)
    assert checked.count(STATUS_OK) > 20 and len(set(checked)) > 1, \
        collections.Counter(checked)
    # the stream decoder's ints: Python ints (no check) and numpy ints (checked) decode alike
    edges = [(int(k), int(v)) for k, v in zip(np.cumsum(rng.integers(5, 200, 400)),
                                               np.arange(400) % 2 == 0)]
    as_np = [(np.int64(k), np.uint8(v)) for k, v in edges]
    assert EdgeStreamDecoder(codes).feed(edges) == EdgeStreamDecoder(codes).feed(as_np)
    with pytest.raises(ValueError):
        EdgeStreamDecoder(codes).feed([(10, True)])


# --------------------------------------------------------------------------------------------
# turret.find_windows: the grid searched where a crossing can be (_screened_crossings) against
# every grid count evaluated (_grid_crossings)
# --------------------------------------------------------------------------------------------

def test_screened_crossings_equal_the_whole_grid():
    from beams_sensor.turret import _grid_crossings, _refine_windows, _screened_crossings

    screened = crossings = 0
    for seed in range(400):
        rng = np.random.default_rng(900 + seed)
        hist, timing, rx, beacons, mount = _random_turret_case(rng)
        c_lo = float(timing.count_at(hist.last_time - rng.uniform(0.0, 1.0)))
        c_hi = c_lo + float(rng.choice([rng.uniform(100.0, 20_000.0),
                                        rng.uniform(100.0, 2 * 62_400)]))
        T = timing.ticks_per_turn
        w_max = 2.0 * rx.max_half_window_rad / (2 * math.pi) * T * 1.5
        step = T / 64.0
        grid = np.arange(c_lo - w_max - step, c_hi + step, step)
        got = _screened_crossings(hist, timing, mount, beacons, rx, grid.tolist(), step)
        want = _grid_crossings(hist, timing, mount, beacons, rx, grid, step)
        if got is None:          # the bounds could not rule the rest of the grid out
            continue
        screened += 1
        crossings += len(want[0])
        assert got[0] == want[0]
        # the same brackets; the values there on floats (atan2, log: libm against numpy's)
        assert got[1] == pytest.approx(want[1], rel=1e-13, abs=1e-6)
        wa = _refine_windows(hist, timing, mount, beacons, rx, *got, c_lo, c_hi)
        wb = _refine_windows(hist, timing, mount, beacons, rx, *want, c_lo, c_hi)
        # find_windows also leaves out the crossings of windows closed before c_lo
        wc = find_windows(beacons, hist, c_lo, c_hi, timing=timing, receiver=rx, mount=mount)
        wb.sort(key=lambda w: w.rise_count)
        wa.sort(key=lambda w: w.rise_count)
        for other in (wa, wc):
            assert [w.beacon_id for w in other] == [w.beacon_id for w in wb]
            for a, b in zip(other, wb):
                assert a.rise_count == pytest.approx(b.rise_count, rel=1e-14, abs=1e-9)
                assert a.fall_count == pytest.approx(b.fall_count, rel=1e-14, abs=1e-9)
    assert screened > 300 and crossings > 500


def test_pose_history_motion_bound():
    rng = np.random.default_rng(17)
    hist = _random_history(rng)
    t_last = hist.last_time
    for _ in range(200):
        t0 = float(rng.uniform(hist.first_time - 0.2, t_last + 0.1))
        t1 = t0 + float(rng.uniform(0.0, 0.3))
        v, w = hist.motion_bound(t0, t1)
        ts = np.linspace(t0, t1, 301)
        st = np.array([hist.state(float(t)) for t in ts])
        assert np.all(np.hypot(st[:, 3], st[:, 4]) <= v * (1 + 1e-12) + 1e-15)
        assert np.all(np.abs(st[:, 5]) <= w * (1 + 1e-12) + 1e-15)


# --------------------------------------------------------------------------------------------
# turret.simulate_counts: one row of bursts on floats (_gate_code_row, _merge_bursts_row,
# _receiver_response_row) against the batch forms
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_gate_code_row_equals_gate_code(seed):
    from beams_sensor.turret import (BeaconEmitter, TurretTiming, WindowTruth, _gate_code_row)

    rng = np.random.default_rng(1000 + seed)
    code = CODES[seed % len(CODES)]
    b = BeaconEmitter(3, 1.0, 1.0, 0.0, code, phase_s=float(rng.uniform(0, 1e-3)),
                      drift_ppm=float(rng.uniform(-50, 50)), ref_time_s=float(rng.uniform(-1, 1)))
    timing = TurretTiming(t0_s=float(rng.uniform(-2, 2)))
    M = int(rng.integers(1, 4))
    c_r = np.sort(rng.uniform(0, 3e7, M))
    c_f = c_r + np.where(rng.random(M) > 0.1, rng.uniform(0.0, 1500.0, M), 1e-6)
    ws = [WindowTruth(3, float(r), float(f), 0.0, 1.0, 0.0) for r, f in zip(c_r, c_f)]
    starts, ends = [], []
    _gate_code_row(b, ws, timing, starts, ends)
    dt0 = timing.t0_s - b.ref_time_s
    f_hz = timing.timer_hz
    s, e = gate_code(c_r, c_f, b.bit_position(dt0 + c_r / f_hz), b.bit_position(dt0 + c_f / f_hz),
                     code_runs(code))
    s, e = s.reshape(-1), e.reshape(-1)
    ok = np.isfinite(s) & np.isfinite(e)
    assert starts == s[ok].tolist() and ends == e[ok].tolist()


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_merge_and_receiver_rows_equal_the_batch_forms(seed):
    from beams_sensor.turret import (ReceiverModel, _merge_bursts_row, _receiver_response_row)

    rng = np.random.default_rng(1100 + seed)
    n = int(rng.integers(0, 40))
    s = rng.uniform(0, 5000.0, n)
    e = s + rng.uniform(0.0, 80.0, n)
    if seed % 5 == 0 and n:
        s[: n // 3] = np.round(s[: n // 3])          # ties
    ms, me = _merge_bursts_row(s.tolist(), e.tolist())
    ws, we = merge_bursts(s, e)
    assert ms == ws.tolist() and me == we.tolist()
    rx = ReceiverModel(and_hypothesis=bool(seed % 2),
                       first_edge_sigma_s=float(rng.choice([0.0, 25e-6])),
                       edge_sigma_s=float(rng.choice([0.0, 1.5e-6, 20e-6])),
                       first_edge_delay_s=float(rng.choice([0.0, 0.0, 3e-6])))
    for use_rng in (True, False):
        r1 = np.random.default_rng(seed) if use_rng else None
        r2 = np.random.default_rng(seed) if use_rng else None
        got = _receiver_response_row(ms, me, rx, 625_000.0, r1)
        want = receiver_response(np.array(ms)[None, :], np.array(me)[None, :], receiver=rx,
                                 timer_hz=625_000.0, rng=r2)
        for g, w in zip(got, (want.rise, want.fall, want.nominal_rise, want.nominal_fall)):
            assert g == w[0].tolist()
        if use_rng:                  # the same draws: both streams are at the same place
            assert r1.random() == r2.random()


# --------------------------------------------------------------------------------------------
# decoder.classify_group: one group on Python numbers (the stream decoder) against its row of
# classify_groups
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_classify_group_equals_its_row_of_classify_groups(seed):
    from beams_sensor.decoder import CodeBook, classify_group, classify_groups

    rng = np.random.default_rng(1200 + seed)
    codes = CODE_FAMILIES[seed % len(CODE_FAMILIES)]
    book = CodeBook(codes, bit_ticks=19.25, tolerance_bits=float(rng.uniform(0.2, 0.45)))
    K = int(rng.integers(1, 14))
    rise, fall, nb = _random_groups(rng, 19.25, 300, K)
    if seed % 3 == 0:                          # integer ticks, as the stream decoder has them
        rise, fall = np.floor(rise), np.floor(fall)
    keep = nb > 0
    rise, fall, nb = rise[keep], fall[keep], nb[keep]
    kw = dict(max_bad=int(rng.integers(0, 3)), min_votes=int(rng.integers(1, 3)),
              min_checksums=int(rng.integers(0, 3)))
    extra = rng.integers(0, 2, nb.size)
    want = classify_groups(rise, fall, nb, book, extra_bad=extra, **kw)
    for i in range(nb.size):
        bursts = list(zip(rise[i, :nb[i]].tolist(), fall[i, :nb[i]].tolist()))
        status, best, votes, bad, checks = classify_group(bursts, book, extra_bad=int(extra[i]),
                                                          **kw)
        assert status == want.status[i] and best == want.code_index[i]
        assert votes == want.votes[i].tolist() and checks == want.checksums[i].tolist()
        assert bad == want.bad[i]


# --------------------------------------------------------------------------------------------
# localization.ekf: the DPOA update written out (on floats) against filterpy's update;
# FusionCore.pose's prediction on floats against the matrix products it replaced
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_range_difference_update_equals_filterpy(seed):
    from localization.ekf import PoseEKF, _SE2ExtendedKalmanFilter, range_difference_model
    from interfaces_py.planar import wrap_angle

    rng = np.random.default_rng(1300 + seed)
    for _ in range(20):
        pose = np.array([rng.uniform(0, 3), rng.uniform(0, 2), rng.uniform(-math.pi, math.pi)])
        A = rng.normal(0.0, 1.0, (3, 3)) * rng.uniform(1e-3, 0.1, 3)
        P = A @ A.T + 1e-8 * np.eye(3)
        n = int(rng.integers(1, 5))
        ri = np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 2, n), np.full(n, 2.5)])
        r0 = np.array([1.5, 1.0, 2.5])
        off = (0.02, -0.01, 0.3)
        Q = np.diag(rng.uniform(1e-6, 1e-4, n)) + rng.uniform(0, 1e-5)
        h, _ = range_difference_model(pose, ri, r0, off)
        d = h + rng.normal(0.0, 1e-3, n)
        ekf = PoseEKF()
        ekf.initialise(pose, P)
        res = ekf.update_range_differences(ri, r0, d, Q, off, gate=math.inf)
        ref = _SE2ExtendedKalmanFilter(dim_x=3, dim_z=1)
        ref.x = np.array([[pose[0]], [pose[1]], [wrap_angle(float(pose[2]))]])
        ref.P = 0.5 * (P + P.T)
        hh, J = range_difference_model(ref.x.reshape(3), ri, r0, off)
        ref.update(d.reshape(-1, 1), HJacobian=lambda _x: J, Hx=lambda _x: hh.reshape(-1, 1),
                   R=Q)
        ref.x[2, 0] = wrap_angle(float(ref.x[2, 0]))
        assert res.accepted
        # the update on floats (S⁻¹ through its Cholesky factor, sums in another order) is
        # filterpy's to the last bits, not bit for bit: 1e-12 relative
        np.testing.assert_allclose(ekf.x, ref.x.reshape(3), rtol=1e-12, atol=0)
        scale = np.sqrt(np.outer(np.diag(ref.P), np.diag(ref.P)))
        assert np.all(np.abs(ekf.P - ref.P) <= 1e-12 * scale)


def test_pose_prediction_equals_the_matrix_form():
    from interfaces_py.planar import compose, compose_jacobians, relative
    from localization.fusion import FusionCore

    rng = np.random.default_rng(1400)
    core = FusionCore()
    t = 0.0
    for _ in range(50):
        t += 0.02
        core.add_odometry(t, float(rng.uniform(0, 3)), float(rng.uniform(0, 2)),
                          float(rng.uniform(-3, 3)))
    for _ in range(200):
        x = np.array([rng.uniform(0, 3), rng.uniform(0, 2), rng.uniform(-math.pi, math.pi)])
        A = rng.normal(0.0, 1.0, (3, 3)) * rng.uniform(1e-3, 0.1, 3)
        P = A @ A.T + 1e-9 * np.eye(3)
        t0 = float(rng.uniform(0.05, 0.9))
        t1 = t0 + float(rng.uniform(0.0, 0.2))
        got_x, got_P = core._propagate(t0, t1, x, P)
        inc = relative(core.odometry_pose(t0), core.odometry_pose(t1))
        F, G = compose_jacobians(x, inc)
        want_P = F @ P @ F.T + G @ core.config.noise.increment_covariance(inc, t1 - t0) @ G.T
        np.testing.assert_array_equal(got_x, compose(x, inc))
        assert np.all(np.abs(got_P - want_P) <= 4e-16 * np.abs(want_P).max())


# --------------------------------------------------------------------------------------------
# localization.bearing_ls.sensor_offsets: a revolution's rows on floats against the array form
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_sensor_offsets_rows_equal_the_array_form(seed):
    from interfaces_py.planar import compose, relative
    from localization.bearing_ls import sensor_offsets

    rng = np.random.default_rng(1500 + seed)
    n = int(rng.integers(0, 12))
    od = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n),
                          rng.uniform(-4, 4, n)])
    ref = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-4, 4)])
    off = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-3.2, 3.2)])
    got = sensor_offsets(od, ref, off)
    want = compose(relative(ref[None, :], od), off[None, :])
    assert got.shape == want.shape == (n, 3)
    np.testing.assert_array_equal(got, want)


# --------------------------------------------------------------------------------------------
# beams_system.evaluation: the bound's records of many batches in one pass against the
# per-batch versions
# --------------------------------------------------------------------------------------------

def _reference_bearing_records(t0, batch):
    from interfaces_py.checks import MAX_VARIANCE, MIN_VARIANCE
    from interfaces_py.layouts import STATUS_OK

    if not np.isfinite(t0):
        return []
    ok = (batch['status'] == STATUS_OK) & np.isfinite(batch['time']) \
        & np.isfinite(batch['bearing']) & (batch['variance'] >= MIN_VARIANCE) \
        & (batch['variance'] <= MAX_VARIANCE) & (np.abs(batch['time']) < 60.0)
    return [(t0 + float(t), int(i), float(v), float(z), float(t0)) for t, i, v, z in
            zip(batch['time'][ok], batch['beacon_id'][ok], batch['variance'][ok],
                batch['bearing'][ok])]


def _reference_range_difference_records(t0, batch):
    from interfaces_py.checks import MAX_VARIANCE, MIN_VARIANCE, coordinates_ok
    from localization.bounds import RangeDifferenceRecord

    if len(batch) == 0 or not np.isfinite(t0) or len(np.unique(batch['reference_id'])) != 1:
        return []
    fields = ('x', 'y', 'z', 'ref_x', 'ref_y', 'ref_z', 'range_difference', 'variance',
              'reference_variance', 'time')
    if not all(np.all(np.isfinite(batch[f])) for f in fields) or not np.all(coordinates_ok(
            batch['x'], batch['y'], batch['z'], batch['ref_x'], batch['ref_y'], batch['ref_z'])):
        return []
    own = batch['variance'] - batch['reference_variance']
    if np.any(own < 0) or np.any(batch['reference_variance'] < 0) \
            or np.any(batch['variance'] < MIN_VARIANCE) or np.any(batch['variance'] > MAX_VARIANCE) \
            or np.any(np.abs(batch['time']) > 60.0):
        return []
    return [RangeDifferenceRecord(
        t=t0 + float(np.mean(batch['time'])),
        receivers_xyz=np.column_stack([batch['x'], batch['y'], batch['z']]).astype(float),
        ref_xyz=np.array([batch['ref_x'][0], batch['ref_y'][0], batch['ref_z'][0]], dtype=float),
        variances=(batch['variance'] - batch['reference_variance']).astype(float),
        reference_variance=float(batch['reference_variance'][0]),
        range_differences=batch['range_difference'].astype(float))]


@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_record_batches_equal_the_per_batch_versions(seed):
    from beams_system.evaluation import (bearing_records_batches,
                                         range_difference_records_batches)

    rng = np.random.default_rng(1600 + seed)
    bear, dpoa = [], []
    for _ in range(60):
        n = int(rng.integers(0, 5))
        b = layouts.BEARINGS.empty(n)
        b['status'] = rng.choice([0, 0, 1, 3], n)
        b['time'] = rng.choice([0.01, -0.03, 70.0, np.nan], n)
        b['bearing'] = rng.uniform(0, 6.3, n)
        b['variance'] = rng.choice([1e-7, 1e-6, 0.0, 1e7], n)
        b['beacon_id'] = rng.integers(-1, 5, n)
        bear.append((float(rng.choice([rng.uniform(0, 100), np.nan, np.inf], p=[.9, .05, .05])),
                     b))
        m = int(rng.integers(0, 5))
        d = layouts.DPOA.empty(m)
        for f in ('x', 'y', 'z', 'ref_x', 'ref_y', 'ref_z', 'range_difference'):
            d[f] = rng.uniform(-3, 3, m)
        d['reference_id'] = rng.choice([5, 6], m, p=[.95, .05])
        d['reference_variance'] = rng.choice([1e-6, -1e-9], m, p=[.95, .05])
        d['variance'] = d['reference_variance'] + rng.choice([1e-5, -1e-3], m, p=[.95, .05])
        d['time'] = rng.choice([0.0, 0.001, 61.0], m, p=[.6, .35, .05])
        if m and rng.random() < 0.05:
            d['x'][0] = rng.choice([np.nan, 2e6])
        dpoa.append((float(rng.choice([rng.uniform(0, 100), np.nan], p=[.95, .05])), d))
    want_b = [r for t0, b in bear for r in _reference_bearing_records(t0, b)]
    assert bearing_records_batches(bear) == want_b and len(want_b) > 3
    got = range_difference_records_batches(dpoa)
    want = [r for t0, d in dpoa for r in _reference_range_difference_records(t0, d)]
    assert len(got) == len(want) > 3
    for g, w in zip(got, want):
        assert g.t == w.t and g.reference_variance == w.reference_variance
        for name in ('receivers_xyz', 'ref_xyz', 'variances', 'range_differences'):
            a, b = getattr(g, name), getattr(w, name)
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------------------------
# localization.bounds.PosteriorBound: the recursion on floats (Cholesky inverses) against the
# matrix form it replaced
# --------------------------------------------------------------------------------------------

class _ReferenceBound:
    def __init__(self, noise, pose, P):
        self.noise, self.pose, self.P = noise, np.array(pose, dtype=float), 0.5 * (P + P.T)

    def predict_to(self, q, dt):
        from interfaces_py.planar import compose_jacobians, relative
        u = relative(self.pose, np.asarray(q, dtype=float))
        F, G = compose_jacobians(self.pose, u)
        P = F @ self.P @ F.T + G @ self.noise.increment_covariance(u, dt) @ G.T
        self.P = 0.5 * (P + P.T)
        self.pose = np.array(q, dtype=float)

    def add_information(self, info):
        J = np.linalg.inv(self.P) + info
        P = np.linalg.inv(0.5 * (J + J.T))
        self.P = 0.5 * (P + P.T)


@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_posterior_bound_floats_equal_the_matrix_form(seed):
    from localization.bounds import (DIFFUSE_PRIOR_STD, PosteriorBound, bearing_information,
                                     range_difference_information, true_odometry_noise)

    rng = np.random.default_rng(1700 + seed)
    noise = true_odometry_noise(0.01, 0.02, 0.005)
    pose = np.array([1.0, 0.7, 0.3])
    P0 = np.diag(np.square(DIFFUSE_PRIOR_STD)) if seed % 2 else np.diag([1e-4, 2e-4, 1e-3])
    fast, ref = PosteriorBound(noise, pose, P0), _ReferenceBound(noise, pose, P0)
    beacons = np.array([[0.0, 0.0], [3.0, 0.1], [2.9, 2.0], [0.1, 2.1]])
    rx = np.array([[0.5, 0.5, 2.5], [2.5, 0.5, 2.5], [2.5, 1.5, 2.5], [0.5, 1.5, 2.5]])
    turret, emitter = (0.05, -0.02, 0.0), (0.0, 0.03, 0.3)
    for k in range(300):
        pose = pose + rng.normal(0.0, [0.005, 0.005, 0.02]) * (rng.random() < 0.9)
        dt = float(rng.uniform(0.0, 0.03))
        fast.predict_to(pose, dt)
        ref.predict_to(pose, dt)
        r = rng.random()
        if r < 0.4:
            i = int(rng.integers(4))
            v = float(10.0 ** rng.uniform(-8, -5))
            fast.add_bearings(pose, beacons[i:i + 1], [v], turret)
            ref.add_information(bearing_information(pose, beacons[i:i + 1], [v], turret))
        elif r < 0.5:
            own = rng.uniform(1e-5, 1e-4, 3)
            fast.add_range_differences(pose, rx[:3], rx[3], own, 5e-5, emitter)
            ref.add_information(range_difference_information(pose, rx[:3], rx[3], own, 5e-5,
                                                             emitter))
        np.testing.assert_array_equal(fast.pose, pose)
        # From the diffuse prior the first measurements leave P's inverse ill-conditioned
        # (1e12): any two inverses differ by up to cond·ε there (1e-4); the measurements that
        # follow determine the pose and that start is forgotten.
        if seed % 2 == 0 or k >= 150:
            err = np.abs(fast.covariance - ref.P).max() / np.abs(ref.P).max()
            assert err <= (1e-10 if seed % 2 == 0 else 1e-11), (k, err)


# --------------------------------------------------------------------------------------------
# localization.measurements.LocalizationInputs.dpoa: the record rules on Python lists against
# the array version
# --------------------------------------------------------------------------------------------

def _reference_dpoa_rules(self, t0, batch):
    """(drops [(reason, detail, n)], receivers seen [(id, known)], the core's arguments)."""
    from interfaces_py.checks import (MAX_COORDINATE_M, MAX_VARIANCE, MIN_VARIANCE,
                                      coordinates_ok)

    drops, seen = [], []
    refs = np.unique(batch['reference_id'])
    if len(refs) != 1:
        return [('mixed_references', f'reference ids {refs.tolist()}', 1)], seen, None
    in_domain = coordinates_ok(batch['x'], batch['y'], batch['z'], batch['ref_x'],
                               batch['ref_y'], batch['ref_z']) \
        & (np.abs(batch['range_difference']) <= 2 * MAX_COORDINATE_M)
    if not np.all(in_domain):
        drops.append(('invalid_record', None, int(np.sum(~in_domain))))
        batch = batch[in_domain]
        if len(batch) == 0:
            return drops, seen, None
    layout = self.receiver_layout
    nowhere = np.full(3, np.nan)

    def match(ids, xyz):
        known = np.array([layout.get(int(i), nowhere) for i in ids]).reshape(-1, 3)
        with np.errstate(invalid='ignore'):
            return np.linalg.norm(known - xyz, axis=1) <= self.receiver_tolerance_m

    rx_known = match(batch['receiver_id'], np.column_stack([batch['x'], batch['y'], batch['z']]))
    ref_known = match(batch['reference_id'],
                      np.column_stack([batch['ref_x'], batch['ref_y'], batch['ref_z']]))
    seen = list(zip(np.concatenate([batch['receiver_id'], batch['reference_id'][:1]]).tolist(),
                    np.concatenate([rx_known, ref_known[:1]]).tolist()))
    known = rx_known & ref_known & (batch['receiver_id'] != batch['reference_id'])
    if not np.all(known):
        bad = batch[~known]
        ids = sorted(set(bad['receiver_id'].tolist()) | set(bad['reference_id'].tolist()))
        drops.append(('unknown_receiver', str(ids), int(np.sum(~known))))
        batch = batch[known]
        if len(batch) == 0:
            return drops, seen, None
    own = batch['variance'] - batch['reference_variance']
    if np.any(own < 0) or np.any(batch['reference_variance'] < 0) \
            or np.any(batch['variance'] > MAX_VARIANCE) or np.any(batch['variance'] < MIN_VARIANCE):
        return drops + [('invalid_variance', None, len(batch))], seen, None
    if np.any(np.abs(batch['time']) > self.core.config.history_s):
        return drops + [('invalid_record', None, len(batch))], seen, None
    t = t0 + float(np.mean(batch['time']))
    return drops, seen, (t, np.column_stack([batch['x'], batch['y'], batch['z']]).tolist(),
                         [batch['ref_x'][0], batch['ref_y'][0], batch['ref_z'][0]],
                         batch['range_difference'].tolist(), own.tolist(),
                         float(batch['reference_variance'][0]))


@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_dpoa_record_rules_equal_the_array_version(seed):
    from localization.consistency import ConsistencyMonitor
    from localization.fusion import FusionCore
    from localization.measurements import LocalizationInputs

    rng = np.random.default_rng(1800 + seed)
    layout = {i: np.array([0.5 * i, 1.0, 2.5]) for i in range(5)}
    for _ in range(40):
        n = int(rng.integers(1, 6))
        batch = layouts.DPOA.empty(n)
        rid = rng.integers(0, 6, n)                     # 5: not in the layout
        batch['receiver_id'] = rid
        batch['reference_id'] = rng.choice([2, 2, 2, 2, 3], n) if rng.random() < 0.3 else 2
        for k, f in enumerate(('x', 'y', 'z')):
            batch[f] = [layout.get(int(i), np.zeros(3))[k] for i in rid]
            batch['ref_' + f] = layout[2][k]
        batch['x'] += rng.choice([0.0, 0.0, 0.0, 0.009, 0.011, np.nan, 2e6], n)
        batch['range_difference'] = rng.choice([0.1, -0.2, 3e6], n, p=[.45, .45, .1])
        batch['reference_variance'] = rng.choice([1e-6, -1e-9], n, p=[.95, .05])
        batch['variance'] = batch['reference_variance'] + rng.choice([1e-5, -1e-3], n,
                                                                     p=[.95, .05])
        batch['time'] = rng.choice([0.0, 0.01, 9.0], n, p=[.5, .45, .05])
        core = FusionCore()
        seen_args = []
        core.add_range_differences = lambda t, ri, r0, d, v, rv, _s=seen_args: (
            _s.append((t, np.asarray(ri).tolist(), np.asarray(r0).tolist(),
                       np.asarray(d).tolist(), np.asarray(v).tolist(), rv)),
            type('R', (), {'fix': None})())[1]
        monitor = ConsistencyMonitor()
        inp = LocalizationInputs(core, monitor, layout, 0.01)
        out = inp.dpoa(1.0, batch)
        drops, seen, args = _reference_dpoa_rules(inp, 1.0, batch)
        assert [(d.reason, d.n) for d in out.drops] == [(r, k) for r, _, k in drops]
        for d, (_, detail, _) in zip(out.drops, drops):
            if detail is not None and d.reason != 'unknown_receiver':
                assert d.detail == detail
            elif detail is not None:
                assert detail in d.detail
        assert [(i, k) for _, i, k in monitor._receivers] == seen
        assert seen_args == ([args] if args is not None else [])


def test_range_difference_covariance_check_equals_the_eigenvalue_test():
    """FusionCore.add_range_differences skips eigvalsh where min(v) bounds λmin(Q) far enough
    above MIN_VARIANCE: the same batches are refused as with the eigenvalues computed."""
    from interfaces_py.checks import MIN_VARIANCE
    from localization.fusion import FusionCore

    rng = np.random.default_rng(1900)
    ri = np.array([[0.0, 0.0, 2.5], [3.0, 0.0, 2.5], [3.0, 2.0, 2.5]])
    for _ in range(400):
        v = MIN_VARIANCE * rng.choice([0.0, 0.5, 1.0, 1.0 + 1e-9, 2.0, 1e6], 3)
        rv = float(rng.choice([0.0, MIN_VARIANCE, 1e-6]))
        core = FusionCore()
        res = core.add_range_differences(1.0, ri, [1.5, 1.0, 2.5], [0.1, 0.2, 0.3], v, rv,
                                         compute_fix=False)
        refused = not np.min(np.linalg.eigvalsh(np.diag(v) + rv)) >= MIN_VARIANCE
        assert (res.outcome == 'invalid') == refused


# --------------------------------------------------------------------------------------------
# robot_sim.drive: the path follower's point and projection on floats / leaner arrays, one
# draw for both odometry noises, against the previous forms
# --------------------------------------------------------------------------------------------

def test_path_follower_and_odometry_equal_the_previous_forms():
    from robot_sim.drive import WheelOdometryErrors as WheelNoise
    from robot_sim.drive import PurePursuit, WheelOdometry

    rng = np.random.default_rng(2000)
    one_segment = 0          # projections found on one segment (the rest: the whole search)
    for loop in (True, False):
        pp = PurePursuit(rng.uniform(0, 3, (6, 2)), 0.3, loop)
        for _ in range(300):
            s = float(rng.uniform(-1.0, pp.length + 1.0))
            ss = min(max(s % pp.length if loop else s, 0.0), pp.length)
            i = min(int(np.searchsorted(pp.cum, ss, side='right') - 1), len(pp.seg_len) - 1)
            u = (ss - pp.cum[i]) / pp.seg_len[i] if pp.seg_len[i] > 0 else 0.0
            np.testing.assert_array_equal(pp.point_at(s),
                                          pp.points[i] + u * (pp.points[i + 1] - pp.points[i]))
            pp.progress = float(rng.uniform(0.0, 1.5 * pp.length))
            x, y = float(rng.uniform(0, 3)), float(rng.uniform(0, 3))
            if rng.random() < 0.5:                  # near the path, as a follower is
                x, y = pp._point_at(pp.progress + float(rng.uniform(-0.1, 0.5)))
                x, y = x + float(rng.normal(0, 0.02)), y + float(rng.normal(0, 0.02))
            cand = pp.progress + pp._SEARCH
            p = pp.points_at(cand)
            d = (p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2
            assert pp._project(x, y) == max(float(cand[int(np.argmin(d))]), pp.progress)
            one_segment += pp._closest_on_one_segment(x, y) is not None
    assert 100 < one_segment < 300
    noise = WheelNoise(0.01, 0.02, 0.005, 0.01, 0.1)
    a, b = WheelOdometry(noise, np.random.default_rng(3)), np.random.default_rng(3)
    for _ in range(200):
        ds, dyaw = float(rng.uniform(-0.01, 0.01)), float(rng.uniform(-0.05, 0.05))
        got = a.step(ds, dyaw)
        ds_m = ds * 1.01 + b.normal(0.0, 0.01 * math.sqrt(abs(ds)))
        dyaw_m = dyaw * 1.01 + b.normal(0.0, math.sqrt(0.02 ** 2 * abs(dyaw)
                                                      + 0.005 ** 2 * abs(ds)))
        if b.random() < 0.1:
            ds_m *= 0.5
        assert got == (ds_m, dyaw_m)


def test_fusion_core_odometry_poses_equal_the_buffer():
    """FusionCore remembers exact odometry poses by time (a later sample leaves them as they
    are; a prune clears them): every lookup equals the buffer's own answer at that moment."""
    from localization.fusion import FusionCore

    rng = np.random.default_rng(2100)
    core = FusionCore(history_s=0.3, odom_history_s=0.1)
    t, asked = 0.0, []
    for _ in range(400):
        t += float(rng.uniform(0.005, 0.03))
        core.add_odometry(t, float(rng.uniform(0, 3)), float(rng.uniform(0, 2)),
                          float(rng.uniform(-3, 3)))
        asked += [float(rng.uniform(t - 0.5, t + 0.05)) for _ in range(3)]
        for q in asked[-12:] + [t, core.odometry_span[0] - 0.01]:
            p, exact = core._odom_pose(q)
            want, want_exact = core._odom.at(q)
            assert p == tuple(want.tolist()) and exact == want_exact


# --------------------------------------------------------------------------------------------
# irlps_receivers: the DPOA records built from rows, the link's distances reused for the ranges
# --------------------------------------------------------------------------------------------

def test_dpoa_records_and_ranges_equal_the_previous_forms():
    from irlps_receivers.cell import ReceiverCell, square_cell
    from irlps_receivers.hardware import default_hardware
    from irlps_receivers.measurement import dpoa_records

    rng = np.random.default_rng(2200)
    cell = ReceiverCell(default_hardware(), square_cell((1.5, 1.0)))
    ids = np.array([11, 12, 13, 14, 15], dtype=np.uint32)
    n_pairs = 0
    for _ in range(100):
        e = np.array([rng.uniform(-1, 4), rng.uniform(-1, 3), rng.uniform(0.2, 0.6)])
        state = cell.evaluate(e)
        diff = cell.receivers[None, :, :] - state.emitters[:, None, :]
        # one emitter: evaluate sums dx² + dy² + dz² on Python floats, einsum in its own
        # (vectorised) order: equal to the last bit or two
        np.testing.assert_allclose(state.ranges_m, np.sqrt(np.einsum('mnk,mnk->mn', diff, diff)),
                                   rtol=1e-15, atol=0)
        est = rng.normal(0.0, 0.1, cell.n)
        got = dpoa_records(cell, state, est, ids, 0.025)
        pairs = np.flatnonzero(state.pair_mask[0])
        main = state.main_index[0]
        want = layouts.DPOA.empty(pairs.size)
        pos = cell.receivers
        want['x'], want['y'], want['z'] = pos[pairs, 0], pos[pairs, 1], pos[pairs, 2]
        want['receiver_id'] = ids[pairs]
        want['reference_id'] = ids[main]
        want['ref_x'], want['ref_y'], want['ref_z'] = pos[main]
        want['dpoa'] = est[pairs]
        want['range_difference'] = est[pairs] * cell.hw.metres_per_radian
        want['snr_eff_db'] = state.snr_eff_db[0, pairs]
        want['variance'] = state.range_difference_var_m2[0, pairs]
        want['reference_variance'] = state.reference_var_m2[0]
        want['time'] = 0.025
        assert got.dtype == want.dtype
        for name in want.dtype.names:
            np.testing.assert_array_equal(got[name], want[name])
        n_pairs += pairs.size
    assert n_pairs > 50


def test_stream_decoder_emits_the_same_detections_one_by_one_and_at_once():
    """EdgeStreamDecoder classifies a few closed groups one at a time on ints
    (classify_group) and many (a whole stream) with classify_groups: the same detections."""
    from beams_sensor.decoder import EdgeStreamDecoder
    from beams_sensor.turret import (BeaconEmitter, ReceiverModel, TurretTiming,
                                     simulate_static_turns)

    rng = np.random.default_rng(2300)
    codes = {i: beams_code(i, 5) for i in range(1, 5)}
    edges, t0 = [], 0
    for k in range(120):                     # windows of random codes, some corrupted
        bid = int(rng.integers(1, 5))
        rx = ReceiverModel(first_edge_sigma_s=25e-6, edge_sigma_s=float(rng.choice([1.5e-6,
                                                                                    8e-6])))
        resp = simulate_static_turns(BeaconEmitter(bid, 1.0, 0.0, 0.0, codes[bid]),
                                     math.radians(rng.uniform(1.0, 6.0)), 1.0, np.array([0]),
                                     timing=TurretTiming(), receiver=rx, rng=rng,
                                     phase_offsets_s=rng.uniform(0, 1e-3, 1))
        r, f = resp.ticks()
        n = int(resp.n_bursts[0])
        base = t0 - int(r[0, 0]) if n else t0
        for a, b in zip(r[0, :n].tolist(), f[0, :n].tolist()):
            edges += [(a + base, 1), (b + base, 0)]
        t0 = (edges[-1][0] if edges else t0) + 2000
    at_once = EdgeStreamDecoder(codes)
    batch = at_once.feed(edges) + at_once.flush()
    one_by_one = EdgeStreamDecoder(codes)
    single = [d for e in edges for d in one_by_one.feed([e])] + one_by_one.flush()
    assert len(batch) == len(single) > 100
    assert batch == single
    assert len({d.status for d in batch}) > 1
