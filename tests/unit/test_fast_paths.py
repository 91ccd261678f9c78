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
from beams_sensor.turret import code_runs, gate_code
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


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_classify_groups_follows_the_rules_group_by_group(seed):
    from beams_sensor.decoder import CodeBook, classify_groups

    rng = np.random.default_rng(100 + seed)
    families = [{0: beams_code(1, 5)},
                {i: beams_code(i, 5) for i in range(1, 5)},
                {i: beams_code(i, 7) for i in range(1, 6)},
                {0: '1', 1: beams_code(2, 5)},
                {7: '1011', 8: '110'}]
    codes = families[seed % len(families)]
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


def test_find_windows_matches_the_finite_difference_newton():
    found = sum(_compare_find_windows(seed) for seed in range(60))
    assert found > 100          # the cases do have windows, rises and falls on both paths


def _compare_find_windows(seed):
    from beams_sensor.motor import SlippingTurretTiming
    from beams_sensor.turret import BeaconEmitter, ReceiverModel, find_windows

    rng = np.random.default_rng(300 + seed)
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
# localization.measurements: the status check without np.isin
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', RNG_SEEDS[:10])
def test_known_status_equals_isin(seed):
    from interfaces_py import layouts
    from localization.measurements import _known_status

    rng = np.random.default_rng(700 + seed)
    status = rng.integers(-2, 7, int(rng.integers(0, 30))).astype(np.int8)
    np.testing.assert_array_equal(_known_status(status),
                                  np.isin(status, list(layouts.STATUS_NAMES)))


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
