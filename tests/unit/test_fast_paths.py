"""The optimised turret, decoder and localization paths against their straightforward versions.

Each ``_reference_*`` function below is the code as it was before it was optimised (issue 10's
offline speed, issue 14's Table II time), kept here verbatim as the specification: the fast path
must give the same outputs on random cases (bit-identical where the arithmetic is the same,
within rounding where only the evaluation order changed). No timing here: speed is measured by
``bench/bench_sim.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from beams_beacons.codes import beams_code
from beams_sensor.bearings import STATUS_CODE
from beams_sensor.decoder import (STATUS_COLLISION, STATUS_INVALID, STATUS_OK, CodeBook,
                                  GroupClassification)
from beams_sensor.turret import (Capture, CodeRuns, capture_margin, code_runs, find_windows,
                                 gate_code, merge_bursts, receiver_response)
from interfaces_py import layouts

RNG_SEEDS = range(40)


# --------------------------------------------------------------------------------------------
# turret.gate_code: searchsorted of the cut runs instead of a grid and a stable argsort
# --------------------------------------------------------------------------------------------

def _reference_compact(keep, *arrays):
    if keep.size == 0:
        return arrays
    order = np.argsort(~keep, axis=1, kind='stable')
    n = keep.sum(axis=1)
    width = int(n.max()) if n.size else 0
    order = order[:, :width]
    pad = np.arange(width)[None, :] >= n[:, None]
    out = []
    for a in arrays:
        b = np.take_along_axis(a, order, axis=1)
        b[pad] = np.nan
        out.append(b)
    return tuple(out)


def _reference_gate_code(c_rise, c_fall, u_rise, u_fall, runs: CodeRuns):
    c_r = np.atleast_1d(np.asarray(c_rise, dtype=float))
    c_f = np.atleast_1d(np.asarray(c_fall, dtype=float))
    u_r = np.atleast_1d(np.asarray(u_rise, dtype=float))
    u_f = np.atleast_1d(np.asarray(u_fall, dtype=float))
    M = c_r.size
    if M == 0:
        return np.zeros((0, 0)), np.zeros((0, 0))
    if runs.constant:
        return c_r[:, None].copy(), c_f[:, None].copy()
    L = runs.length
    base = np.floor(u_r / L) * L
    ur, uf = u_r - base, u_f - base
    n_rep = int(np.ceil(np.max(uf) / L)) + 2
    reps = (np.arange(n_rep, dtype=float) - 1.0) * L
    S = (reps[:, None] + runs.on_start[None, :]).reshape(-1)[None, :]
    E = (reps[:, None] + runs.on_end[None, :]).reshape(-1)[None, :]
    s = np.maximum(S, ur[:, None])
    e = np.minimum(E, uf[:, None])
    valid = e > s
    scale = (c_f - c_r) / (uf - ur)
    s = c_r[:, None] + (s - ur[:, None]) * scale[:, None]
    e = c_r[:, None] + (e - ur[:, None]) * scale[:, None]
    return _reference_compact(valid, s, e)


CODES = ['110', '1011', beams_code(1, 5), beams_code(3, 5), beams_code(2, 7), '1' * 5 + '0',
         '1010011101', '1']


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_gate_code_equals_the_grid_version(seed):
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
    got = gate_code(c_r, c_f, u_r, u_f, code_runs(code))
    want = _reference_gate_code(c_r, c_f, u_r, u_f, code_runs(code))
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_array_equal(g, w)


# --------------------------------------------------------------------------------------------
# decoder.classify_groups: (K, G) layout, bincount votes instead of np.add.at
# --------------------------------------------------------------------------------------------

_NONE, _AMBIGUOUS = -1, -2


def _reference_classify_groups(rise: np.ndarray, fall: np.ndarray, n_bursts: np.ndarray,
                                book: CodeBook, *,
                    max_bad: int = 0, min_votes: int = 1, min_checksums: int = 0,
                    extra_bad: np.ndarray | None = None) -> GroupClassification:
    rise = np.asarray(rise, dtype=float)
    fall = np.asarray(fall, dtype=float)
    nb = np.asarray(n_bursts, dtype=np.int64)
    G = nb.size
    K = rise.shape[1] if rise.ndim == 2 else 0
    n_codes = len(book.ids)
    votes = np.zeros((G, n_codes), dtype=np.int64)
    checks = np.zeros((G, n_codes), dtype=np.int64)
    bad = (np.zeros(G, dtype=np.int64) if extra_bad is None
           else np.asarray(extra_bad, np.int64).copy())
    if G == 0:
        return GroupClassification(np.zeros(0, np.int8), np.zeros(0, np.int64), votes, bad,
                                   checks)
    col = np.arange(K)[None, :]
    valid_b = col < nb[:, None]
    burst = np.where(valid_b, fall - rise, 0.0)
    if K > 1:
        gap = np.where(col[:, :-1] < (nb[:, None] - 1), rise[:, 1:] - fall[:, :-1], 0.0)
        valid_g = col[:, :-1] < (nb[:, None] - 1)
    else:
        gap = np.zeros((G, 0))
        valid_g = np.zeros((G, 0), dtype=bool)
    cb = book.classify(burst)
    cg = book.classify(gap)
    interior = valid_b & (col >= 1) & (col <= nb[:, None] - 2)
    first_b = valid_b & (col == 0) & (nb[:, None] >= 2)
    last_b = valid_b & (col == nb[:, None] - 1) & (nb[:, None] >= 2)
    # Durations that fit no code of the family.
    bad += np.sum(valid_g & ~book.valid_gap[cg], axis=1)
    bad += np.sum(interior & ~book.valid_burst[cb], axis=1)
    # Bursts longer than any run of the family: carriers of several beacons merged (OR).
    too_long = (book.max_burst_bits + book.tolerance_bits) * book.bit_ticks
    long_cut = np.sum(last_b & (burst > too_long), axis=1) + \
        np.sum(first_b & (burst > too_long + book.first_edge_slack_bits * book.bit_ticks), axis=1)
    long_b = long_cut + np.sum(interior & (burst > too_long), axis=1)  # interior: already bad
    if book.constant_index >= 0:
        long_cut[:] = 0    # a constant-carrier code has no maximum burst
        long_b[:] = 0
    bad += long_cut
    C = book.n_classes
    if K >= 3:
        # (gap, burst, gap) around every complete burst k = 1..nb−2.
        key = (cg[:, :-1] * C + cb[:, 1:-1]) * C + cg[:, 1:]
        m = interior[:, 1:-1]
        comps_ok = (cg[:, :-1] > 0) & (cb[:, 1:-1] > 0) & (cg[:, 1:] > 0)
        _reference_vote(book.table_gbg[key], m, comps_ok, votes, bad)
        # (burst, gap, burst) around every gap k = 1..nb−3 between two complete bursts.
        key2 = (cb[:, 1:-2] * C + cg[:, 1:-1]) * C + cb[:, 2:-1] if K >= 4 else None
        if key2 is not None:
            m2 = interior[:, 1:-2] & interior[:, 2:-1]
            comps2 = (cb[:, 1:-2] > 0) & (cg[:, 1:-1] > 0) & (cb[:, 2:-1] > 0)
            _reference_vote(book.table_bgb[key2], m2, comps2, votes, bad, checks)
    if book.constant_index >= 0:
        # A single unbroken burst is the constant carrier (test code C_k).
        votes[:, book.constant_index] += (nb == 1)
    n_voted = np.sum(votes > 0, axis=1)
    best = np.where(n_voted > 0, np.argmax(votes, axis=1), -1) if n_codes else \
        np.full(G, -1, dtype=np.int64)
    status = np.full(G, 2, dtype=np.int8)
    one = n_voted == 1
    rows = np.arange(G)
    checked = checks[rows, np.maximum(best, 0)] >= min_checksums if n_codes else \
        np.zeros(G, dtype=bool)
    status[one & (bad <= max_bad) & (votes.max(axis=1, initial=0) >= min_votes) & checked] = 0
    status[one & (bad > max_bad)] = 3                   # one code, bad durations: invalid
    status[(n_voted >= 2) | (long_b > 0)] = 1           # several codes or merged carriers
    return GroupClassification(status, best, votes, bad, checks)


def _reference_vote(found: np.ndarray, mask: np.ndarray, comps_ok: np.ndarray, votes: np.ndarray,
          bad: np.ndarray, checks: np.ndarray | None = None) -> None:
    use = mask & comps_ok
    bad += np.sum(use & (found == _NONE), axis=1)
    hit = use & (found >= 0)
    g, k = np.nonzero(hit)
    np.add.at(votes, (g, found[g, k]), 1)
    if checks is not None:
        np.add.at(checks, (g, found[g, k]), 1)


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
def test_classify_groups_equals_the_row_major_version(seed):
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
    want = _reference_classify_groups(rise, fall, nb, book, extra_bad=extra, **kw)
    for name in ('status', 'code_index', 'votes', 'bad', 'checksums'):
        g, w = getattr(got, name), getattr(want, name)
        assert g.dtype == w.dtype, name
        np.testing.assert_array_equal(g, w, err_msg=name)


# --------------------------------------------------------------------------------------------
# turret.find_windows: Newton on floats with the analytic derivative (pose.state) against the
# array Newton with the finite difference at c + 1 (kept for plain pose callables)
# --------------------------------------------------------------------------------------------

def _random_history(rng, n=60, dt=0.02):
    from beams_sensor.turret import PoseHistory

    h = PoseHistory(max_age_s=2.0)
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
        h.add(t, x, y, yaw, v, 0.0 if rng.random() < 0.7 else rng.uniform(-0.1, 0.1), w)
    return h


@pytest.mark.parametrize('seed', RNG_SEEDS)
def test_pose_state_is_the_pose_function_and_its_rate(seed):
    from beams_sensor.turret import Trajectory

    rng = np.random.default_rng(200 + seed)
    hist = _random_history(rng)
    t_last = hist.last_time
    traj = Trajectory(np.cumsum(rng.uniform(0.01, 0.1, 30)), rng.uniform(0, 3, 30),
                      rng.uniform(0, 2, 30), rng.uniform(-3, 3, 30))
    times = np.concatenate([rng.uniform(t_last - 1.5, t_last + 0.2, 50), [t_last],
                            hist._times[-5:], [hist._times[0] - 0.1, hist._times[0]]])
    for f, ts in ((hist, times), (traj, np.concatenate([rng.uniform(-0.5, 3.5, 50), traj.t]))):
        x, y, yaw = f(ts)
        for k, t in enumerate(ts.tolist()):
            st = f.state(t)
            assert st[:3] == pytest.approx((x[k], y[k], yaw[k]), rel=1e-15, abs=1e-15)
            # the rate: a one-sided difference on the side the segment continues
            eps = 1e-7
            ahead = np.array(f(np.array([t + eps]))).ravel()
            if any(s == t for s in (f._times if f is hist else f.t.tolist())):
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
def test_compact_of_one_row_equals_the_argsort_version(seed):
    from beams_sensor.turret import _compact

    rng = np.random.default_rng(400 + seed)
    n = int(rng.integers(0, 50))
    keep = rng.random((1, n)) < rng.uniform(0, 1)
    a, b = rng.normal(size=(1, n)), rng.normal(size=(1, n))
    got, want = _compact(keep, a, b), _reference_compact(keep, a, b)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_array_equal(g, w)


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
# turret.simulate_counts: a chunk without windows returns at once (nothing latched, no draw)
# --------------------------------------------------------------------------------------------

def _reference_simulate_counts(beacons: Sequence[BeaconEmitter], pose, c0: float, c1: float, *,
                    timing: TurretTiming, receiver: ReceiverModel,
                    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    rng: np.random.Generator | None = None,
                    windows: list[WindowTruth] | None = None) -> Capture:
    if not c1 > c0:
        raise ValueError(f'c1 ({c1}) must be after c0 ({c0})')
    mount = tuple(float(v) for v in mount)
    f_hz = timing.timer_hz
    margin = capture_margin(receiver, f_hz)
    if windows is None:
        windows = find_windows(beacons, pose, c0 - margin, c1 + margin, timing=timing,
                               receiver=receiver, mount=mount)
    by_id = {b.beacon_id: b for b in beacons}
    starts, ends = [], []
    for bid in sorted({w.beacon_id for w in windows}):
        b = by_id[bid]
        ws = [w for w in windows if w.beacon_id == bid]
        c_r = np.array([w.rise_count for w in ws])
        c_f = np.array([w.fall_count for w in ws])
        dt0 = timing.t0_s - b.ref_time_s
        s, e = gate_code(c_r, c_f, b.bit_position(dt0 + c_r / f_hz),
                         b.bit_position(dt0 + c_f / f_hz), code_runs(b.code))
        starts.append(s.reshape(-1))
        ends.append(e.reshape(-1))
    if receiver.noise_burst_rate_hz > 0 and rng is not None:
        lo, hi = c0 - margin, c1 + margin
        n = rng.poisson(receiver.noise_burst_rate_hz * (hi - lo) / f_hz)
        ns = rng.uniform(lo, hi, n)
        starts.append(ns)
        ends.append(ns + rng.uniform(0.0, receiver.noise_burst_max_s * f_hz, n))
    if starts:
        s, e = merge_bursts(np.concatenate(starts), np.concatenate(ends))
    else:
        s, e = np.zeros(0), np.zeros(0)
    resp = receiver_response(s[None, :], e[None, :], receiver=receiver, timer_hz=f_hz, rng=rng)
    r_t, f_t = resp.ticks()
    ok_r, ok_f = r_t[0] >= 0, f_t[0] >= 0
    edges_tick = np.concatenate([r_t[0][ok_r], f_t[0][ok_f]])
    edges_level = np.concatenate([np.ones(ok_r.sum(), np.uint8), np.zeros(ok_f.sum(), np.uint8)])
    nominal = np.concatenate([resp.nominal_rise[0][ok_r], resp.nominal_fall[0][ok_f]])
    jittered = np.concatenate([resp.rise[0][ok_r], resp.fall[0][ok_f]])
    order = np.argsort(jittered, kind='stable')
    edges_tick, edges_level = edges_tick[order], edges_level[order]
    nominal = np.sort(nominal)             # ownership by the nominal (noise-free) instant
    own = (nominal >= c0) & (nominal < c1)
    win = [w for w in windows if c0 <= w.rise_count < c1]
    return Capture(edges_tick[own], edges_level[own], timing.zero_references(c0, c1), win, (c0, c1))


@pytest.mark.parametrize('seed', RNG_SEEDS[:20])
def test_simulate_counts_equals_the_previous_version(seed):
    from beams_sensor.turret import BeaconEmitter, ReceiverModel, TurretTiming, simulate_counts

    rng = np.random.default_rng(600 + seed)
    hist = _random_history(rng)
    timing = TurretTiming(zero_tick=int(rng.integers(0, 62_400)))
    rx = ReceiverModel(noise_burst_rate_hz=float(rng.choice([0.0, 0.0, 300.0])))
    beacons = [BeaconEmitter(i, float(rng.uniform(0, 3)), float(rng.uniform(0, 2)), 0.4,
                             beams_code(i + 1, 5), phase_s=float(rng.uniform(0, 1e-3)))
               for i in range(int(rng.integers(1, 6)))]
    c = float(timing.count_at(hist.last_time - 0.5))
    seed_rng = int(rng.integers(2 ** 32))
    for _ in range(12):                      # consecutive chunks, some of them without windows
        c1 = c + float(rng.uniform(200.0, 20_000.0))
        got = simulate_counts(beacons, hist, c, c1, timing=timing, receiver=rx,
                              rng=np.random.default_rng(seed_rng))
        want = _reference_simulate_counts(beacons, hist, c, c1, timing=timing, receiver=rx,
                                          rng=np.random.default_rng(seed_rng))
        for name in ('ticks', 'levels', 'zero_ticks'):
            g, w = getattr(got, name), getattr(want, name)
            assert g.dtype == w.dtype and g.shape == w.shape, name
            np.testing.assert_array_equal(g, w)
        assert got.windows == want.windows and got.count_range == want.count_range
        c = c1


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

def _reference_angles(self, det):
    import dataclasses

    corrected = self.turn_rate_correction
    return dataclasses.replace(
        det, bearing=self.turn_rate.angle(det.mid_tick + self.origin, corrected),
        window=self.turn_rate.span(det.falling_tick - det.rising_tick, corrected))


def _reference_records(self, dets: list[Detection], stamp: float) -> np.ndarray:
    origin = self.origin if self.origin is not None else 0
    if self.turn_rate.started and self.origin is not None:
        dets = [_reference_angles(self, det) for det in dets]
    rec = layouts.BEARINGS.empty(len(dets))
    worst = max(self.variance.values(), default=math.nan)
    for i, det in enumerate(dets):
        bid = det.beacon_id if det.beacon_id is not None else -1
        rec['beacon_id'][i] = bid
        rec['bearing'][i] = det.bearing
        rec['x'][i], rec['y'][i] = math.cos(det.bearing), math.sin(det.bearing)
        rec['window'][i] = det.window
        rec['rising'][i] = det.rising_tick + origin
        rec['falling'][i] = det.falling_tick + origin
        rec['variance'][i] = self.variance.get(bid, worst) if det.status == STATUS_OK \
            else worst
        rec['status'][i] = STATUS_CODE[det.status]
        if self._anchor is not None:
            t_a, tick_a = self._anchor
            rec['time'][i] = t_a + (det.mid_tick + origin - tick_a) / self.timer_hz - stamp
        if det.status == STATUS_OK:
            self.counts['detections_ok'] += 1
            self.seen.add(bid)
        elif det.status == STATUS_COLLISION:     # overlapping beacons
            self.counts['collisions_rejected'] += 1
        elif det.status == STATUS_INVALID:       # one code, bad durations
            self.counts['invalid_rejected'] += 1
        else:
            self.counts['unknown_groups'] += 1
    return rec


@pytest.mark.parametrize('seed', RNG_SEEDS[:6])
def test_bearings_decoder_records_equal_the_row_by_row_version(seed):
    import types

    from beams_sensor.bearings import BearingsDecoder
    from beams_sensor.decoder import EdgeStreamDecoder
    from beams_sensor.motor import SlippingTurretTiming
    from beams_sensor.simulation import TurretSimulator
    from beams_sensor.turret import BeaconEmitter, PoseHistory, ReceiverModel

    rng = np.random.default_rng(800 + seed)
    timing = SlippingTurretTiming(zero_tick=int(rng.integers(0, 62_400)),
                                  speed_error=float(rng.uniform(-0.01, 0.01)))
    rx = ReceiverModel()
    codes = {i: beams_code(i, 5) for i in range(1, 5)}
    emitters = {i: BeaconEmitter(i, float(rng.uniform(-0.5, 3.5)), float(rng.uniform(-0.5, 2.5)),
                                 0.4, codes[i], phase_s=float(rng.uniform(0, 1e-3)))
                for i in codes}
    sim = TurretSimulator(timing, rx, (0.05, 0.0, 0.3), np.random.default_rng(seed),
                          np.random.default_rng(seed + 1), max_catch_up=10 ** 9)
    sim.emitters = emitters
    fast, slow = BearingsDecoder(receiver=rx), BearingsDecoder(receiver=rx)
    slow.records = types.MethodType(_reference_records, slow)
    for d in (fast, slow):
        d.set_codes(codes)
    hist = PoseHistory()
    x, y, yaw, t = 1.5, 1.0, 0.3, 0.0
    n_records = 0
    for _ in range(100):
        t += 0.02
        x, y, yaw = x + 0.004 * math.cos(yaw), y + 0.004 * math.sin(yaw), yaw + 0.02
        hist.add(t, x, y, yaw, 0.2, 0.0, 1.0)
        for chunk in sim.step(t, hist):
            events, stamp, end = sim.edges_message(chunk)
            a = fast.feed(events, stamp, until_tick=end)
            b = slow.feed(events, stamp, until_tick=end)
            assert len(a) == len(b)
            for ba, bb in zip(a, b):
                assert ba.stamp == bb.stamp
                assert ba.records.dtype == bb.records.dtype
                for name in ba.records.dtype.names:
                    np.testing.assert_array_equal(ba.records[name], bb.records[name])
                n_records += len(ba.records)
    assert fast.counts == slow.counts and n_records > 20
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
    from beams_sensor.motor import SlippingTurretTiming
    from beams_sensor.turret import (BeaconEmitter, ReceiverModel, _grid_crossings,
                                     _refine_windows, _screened_crossings)

    screened = crossings = 0
    for seed in range(400):
        rng = np.random.default_rng(900 + seed)
        hist = _random_history(rng)
        timing = SlippingTurretTiming(zero_tick=int(rng.integers(0, 62_400)),
                                      t0_s=float(rng.uniform(-1, 1)),
                                      speed_error=float(rng.uniform(-0.02, 0.02)))
        rx = ReceiverModel(fov_sigma_rad=math.radians(rng.uniform(0.5, 2.0)),
                           max_half_window_rad=math.radians(rng.choice([3.0, 20.0])))
        beacons = [BeaconEmitter(i, float(rng.uniform(-0.5, 3.5)),
                                 float(rng.uniform(-0.5, 2.5)), float(rng.uniform(0, 0.5)),
                                 power_w_sr=float(rng.uniform(0.005, 0.2)))
                   for i in range(int(rng.integers(1, 7)))]
        mount = (float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)), 0.3)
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
        t0 = float(rng.uniform(hist._times[0] - 0.2, t_last + 0.1))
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
    families = [{0: beams_code(1, 5)},
                {i: beams_code(i, 5) for i in range(1, 5)},
                {i: beams_code(i, 7) for i in range(1, 6)},
                {0: '1', 1: beams_code(2, 5)},
                {7: '1011', 8: '110'}]
    codes = families[seed % len(families)]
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
# localization.ekf: the DPOA update written out (filterpy's calls) against filterpy's update;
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
        np.testing.assert_array_equal(ekf.x, ref.x.reshape(3))
        np.testing.assert_array_equal(ekf.P, ref.P)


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
        from interfaces_py.planar import compose, compose_jacobians, relative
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
    from robot_sim.drive import OdometryNoise as WheelNoise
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
        np.testing.assert_array_equal(state.ranges_m,
                                      np.sqrt(np.einsum('mnk,mnk->mn', diff, diff)))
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
