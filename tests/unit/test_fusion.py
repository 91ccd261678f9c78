"""FusionCore (localization.fusion): the whole filter logic with a simulated robot.

The simulator below drives a differential-drive robot on a circle on a 3 × 2 m table, integrates
noisy wheel odometry (100 Hz, drawn from the filter's own noise model), sweeps a BeAMS turret at
10 turns/s (each bearing measured at the instant the turret passes the beacon, published at the
end of the revolution) and produces IR-LPS range differences at 20 Hz (per-range noise, common
reference receiver).
"""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from localization.fusion import FusionConfig, FusionCore
from interfaces_py.planar import compose, relative
from localization.motion import OdometryNoise

BEACONS = {1: (-0.05, -0.05), 2: (-0.05, 2.05), 3: (3.05, 1.0), 4: (1.5, 2.05)}
RECEIVERS = np.array([[1.5, 1.0, 2.5], [0.0, 0.0, 2.5], [3.0, 0.0, 2.5], [3.0, 2.0, 2.5],
                      [0.0, 2.0, 2.5]])  # row 0 = main (reference) receiver
TURRET = (0.04, 0.01, 0.02)
EMITTER = (-0.05, 0.0, 0.35)
NOISE = OdometryNoise(alpha1=2e-4, alpha2=1e-4, alpha3=1e-4, alpha4=1e-5, alpha5=1e-5,
                      q_xy=1e-8, q_theta=1e-8)
SIGMA_B = math.radians(0.05)
SIGMA_R = 0.01


def config(**kw):
    base = dict(turret_offset=TURRET, emitter_offset=EMITTER, noise=NOISE)
    base.update(kw)
    return FusionConfig(**base)


class Sim:
    """Events (publication time, kind, payload) of a simulated run; truth(t) for evaluation."""

    def __init__(self, seed, duration, beams=True, irlps=True, kidnap_at=None,
                 kidnap=(0.0, 0.0, 0.0), outlier_rate=0.0):
        self.rng = np.random.default_rng(seed)
        self.duration = duration
        self.kidnap_at = kidnap_at
        self.kidnap = np.asarray(kidnap, dtype=float)
        self.events = []
        self.n_outliers = 0
        self._odometry()
        if beams:
            self._bearings(outlier_rate)
        if irlps:
            self._dpoa()
        self.events.sort(key=lambda e: e[0])

    # ---- truth: circle of radius 0.5 m about (1.5, 1.0) at 0.5 m/s (ω = 1 rad/s)
    @staticmethod
    def nominal(t):
        phi = -math.pi / 2 + 1.0 * t
        return np.array([1.5 + 0.5 * math.cos(phi), 1.0 + 0.5 * math.sin(phi), phi + math.pi / 2])

    def truth(self, t):
        p = self.nominal(t)
        if self.kidnap_at is not None and t >= self.kidnap_at:
            # carried away: rotate the whole motion about the table centre and shift it
            c = np.array([1.5, 1.0])
            dx, dy, dth = self.kidnap
            cs, sn = math.cos(dth), math.sin(dth)
            q = p[:2] - c
            p = np.array([c[0] + dx + cs * q[0] - sn * q[1], c[1] + dy + sn * q[0] + cs * q[1],
                          p[2] + dth])
        return p

    def _odometry(self):
        dt = 0.01
        od = np.zeros(3)
        prev = self.nominal(0.0)
        self.events.append((0.0, 'odom', (0.0, *od)))
        for k in range(1, int(round(self.duration / dt)) + 1):
            t = k * dt
            cur = self.nominal(t)  # body motion (unchanged by the kidnapping)
            od = compose(od, NOISE.sample(relative(prev, cur), dt, self.rng))
            prev = cur
            self.events.append((t + 0.001, 'odom', (t, *od)))

    def _bearings(self, outlier_rate):
        rate = 10.0
        ids = list(BEACONS)
        for j in range(int(self.duration * rate)):
            t0 = j / rate
            times, bid, z = [], [], []
            for i in ids:
                b = BEACONS[i]
                tau = 0.0
                for _ in range(4):  # instant the turret (2π·rate rad/s) passes the beacon
                    s = compose(self.truth(t0 + tau), TURRET)
                    beta = (math.atan2(b[1] - s[1], b[0] - s[0]) - s[2]) % (2 * math.pi)
                    tau = beta / (2 * math.pi * rate)
                zz = beta + self.rng.normal(0.0, SIGMA_B)
                ii = i
                if self.rng.random() < outlier_rate:
                    self.n_outliers += 1
                    if self.rng.random() < 0.5:
                        zz += self.rng.uniform(0.15, 0.6) * self.rng.choice([-1, 1])  # reflection
                    else:
                        ii = ids[(ids.index(i) + 1) % len(ids)]  # wrong identification
                times.append(tau)
                bid.append(ii)
                z.append(zz % (2 * math.pi))
            self.events.append((t0 + 1.0 / rate, 'bearings',
                                (t0, np.array(times), np.array(bid), np.array(z),
                                 np.full(len(z), SIGMA_B ** 2))))

    def _dpoa(self):
        rate = 20.0
        for k in range(int(self.duration * rate)):
            t = k / rate + 0.003
            p = self.truth(t)
            e = compose(p, [EMITTER[0], EMITTER[1], 0.0])
            rho = np.linalg.norm(RECEIVERS - [e[0], e[1], EMITTER[2]], axis=1)
            rho = rho + self.rng.normal(0.0, SIGMA_R, len(rho))
            self.events.append((t + 0.002, 'dpoa',
                                (t, RECEIVERS[1:], RECEIVERS[0], rho[1:] - rho[0],
                                 np.full(4, SIGMA_R ** 2), SIGMA_R ** 2)))


def feed(core, event, compute_fix=True):
    _, kind, a = event
    if kind == 'odom':
        return core.add_odometry(*a)
    if kind == 'bearings':
        return core.add_bearings(*a, compute_fix=compute_fix, revolution_complete=True)
    return core.add_range_differences(*a, compute_fix=compute_fix)


def pose_error(core, sim, t=None):
    t, x, P = core.pose(t)
    e = x - sim.truth(t)
    e[2] = math.remainder(e[2], 2 * math.pi)
    return e, P, t


# ------------------------------------------------------------------ initialisation / tracking
def test_initialises_from_the_first_revolution_and_tracks():
    sim = Sim(1, 4.0)
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    assert core.status == 'uninitialised' and core.pose() is None
    errs, sds = [], []
    first_fix = None
    for ev in sim.events:
        r = feed(core, ev)
        if ev[1] == 'bearings' and first_fix is None:
            first_fix = r
            assert core.initialised
            assert r.outcomes == ('used_for_init',) * 4
            assert r.fix is not None and r.fix.n == 4 and r.fix.verified
            e = r.fix.pose - sim.truth(r.fix.t)
            assert math.hypot(e[0], e[1]) < 0.005  # ToTal / LS fix, motion compensated
        if core.initialised and ev[1] == 'bearings':
            e, P, _ = pose_error(core, sim)
            errs.append(e)
            sds.append(np.sqrt(np.diag(P)))
    errs, sds = np.array(errs), np.array(sds)
    assert core.status == 'tracking'
    rmse = math.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2))
    assert rmse < 0.005, rmse  # the target for the full system is 1 cm
    heading_rmse = math.sqrt(np.mean(errs[:, 2] ** 2))
    assert heading_rmse < math.radians(0.3)  # the target
    # the errors match what the filter reports (this odometry model drifts 0.9°/√s in heading
    # at 1 rad/s, so the heading error is dominated by the time since the last bearing)
    assert heading_rmse < 1.5 * sds[:, 2].mean()
    assert rmse < 1.5 * math.sqrt(np.mean(sds[:, 0] ** 2 + sds[:, 1] ** 2))
    c = core.counters()
    assert c['bearing']['accepted'] >= 0.99 * (c['bearing']['accepted'] + c['bearing']
                                                .get('gated', 0))
    assert c['range_difference']['accepted'] > 0


def test_nees_consistency_monte_carlo():
    """M = 16 runs of 4 s with bearings + range differences + odometry, each filter started at a
    pose drawn from its covariance. The NEES averaged over the runs at each evaluation instant
    (every revolution after 0.35 s: 37 instants) must lie in the two-sided 95 % band of
    χ²(3M)/M for at least 90 % of the instants (95 % expected; the instants are correlated in
    time, so misses come in runs and a single bad stretch must not fail the test), and the
    grand mean must lie inside the band."""
    m = 16
    lo, hi = chi2.ppf([0.025, 0.975], 3 * m) / m
    nees = []
    for run in range(m):
        sim = Sim(100 + run, 4.0)
        core = FusionCore(config())
        core.set_beacon_map(BEACONS)
        rng = np.random.default_rng(run)
        P0 = np.diag([1e-4, 1e-4, 1e-4])
        p0 = sim.truth(0.0) + rng.multivariate_normal(np.zeros(3), P0)
        core.set_pose(0.0, *p0, P0)
        row = []
        for ev in sim.events:
            feed(core, ev, compute_fix=False)
            if ev[1] == 'bearings' and ev[0] > 0.35:
                e, P, _ = pose_error(core, sim)
                row.append(e @ np.linalg.solve(P, e))
        nees.append(row)
    anees = np.mean(np.array(nees), axis=0)
    inside = np.mean((anees > lo) & (anees < hi))
    print(f'fusion NEES: {inside:.3f} of instants inside [{lo:.2f}, {hi:.2f}], '
          f'mean {anees.mean():.3f}')
    assert inside >= 0.90, (inside, anees)
    assert lo < anees.mean() < hi


# ------------------------------------------------------------------ out-of-order / history
def test_out_of_order_replay_equals_in_order():
    sim = Sim(2, 3.0)
    delayed = []
    n_kind = {'odom': 0, 'bearings': 0, 'dpoa': 0}
    n_late = 0
    for ev in sim.events:
        n_kind[ev[1]] += 1
        late = ev[0] > 0.5 and ((ev[1] == 'bearings' and n_kind['bearings'] % 3 == 0)
                                or (ev[1] == 'dpoa' and n_kind['dpoa'] % 4 == 0))
        n_late += late
        delayed.append((ev[0] + (0.35 if late else 0.0), ev[1], ev[2]))
    assert n_late > 20
    delayed.sort(key=lambda e: e[0])
    results = []
    for events in (sim.events, delayed):
        core = FusionCore(config())
        core.set_beacon_map(BEACONS)
        core.set_pose(0.0, *sim.truth(0.0), np.diag([1e-4, 1e-4, 1e-4]))
        for ev in events:
            feed(core, ev)
        results.append(core)
    a, b = results
    ta, xa, Pa = a.pose()
    tb, xb, Pb = b.pose()
    assert ta == tb
    np.testing.assert_allclose(xa, xb, atol=1e-12)
    np.testing.assert_allclose(Pa, Pb, rtol=1e-9, atol=1e-18)
    # in order already rewinds (a DPOA batch from mid-revolution is published before the
    # revolution's bearings); the delayed feed rewinds for every delayed message on top
    assert b.counters()['events']['rewinds'] >= n_late  # every late message rewinds
    for sensor in ('bearing', 'range_difference'):
        assert a.counters()[sensor]['accepted'] == b.counters()[sensor]['accepted']
    # and the estimate at a past instant inside the history agrees too
    np.testing.assert_allclose(a.pose(ta - 0.5)[1], b.pose(tb - 0.5)[1], atol=1e-12)


def test_too_old_measurements_are_rejected_and_counted():
    sim = Sim(3, 3.0)
    core = FusionCore(config(history_s=0.5))
    core.set_beacon_map(BEACONS)
    core.set_pose(0.0, *sim.truth(0.0), np.diag([1e-4, 1e-4, 1e-4]))
    held = [ev for ev in sim.events if ev[1] == 'bearings' and 0.9 < ev[0] < 1.05]
    for ev in sim.events:
        if ev not in held:
            feed(core, ev)
    r = feed(core, held[0])  # 2 s late, the window is 0.5 s
    assert set(r.outcomes) == {'too_old'}
    assert core.counters()['bearing']['too_old'] == 4
    assert len(core.history()) <= 0.6 * (10 * 4 + 20) + 5  # bounded: ~0.5 s of entries


def test_measurement_ahead_of_odometry_is_replayed_when_odometry_arrives():
    sim = Sim(4, 2.0)
    odo_late = []
    for ev in sim.events:  # odometry delayed by 60 ms (a slow base driver)
        odo_late.append((ev[0] + (0.06 if ev[1] == 'odom' else 0.0), ev[1], ev[2]))
    odo_late.sort(key=lambda e: e[0])
    out = []
    for events in (sim.events, odo_late):
        core = FusionCore(config())
        core.set_beacon_map(BEACONS)
        core.set_pose(0.0, *sim.truth(0.0), np.diag([1e-4, 1e-4, 1e-4]))
        for ev in events:
            feed(core, ev)
        out.append(core)
    np.testing.assert_allclose(out[0].pose()[1], out[1].pose()[1], atol=1e-12)
    assert out[1].counters()['events']['odometry_replays'] > 10


# ------------------------------------------------------------------ gating / kidnap
def test_gating_rejects_outliers():
    sim = Sim(5, 4.0, outlier_rate=0.1)
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    core.set_pose(0.0, *sim.truth(0.0), np.diag([1e-4, 1e-4, 1e-4]))
    errs = []
    for ev in sim.events:
        feed(core, ev)
        if ev[1] == 'bearings':
            errs.append(pose_error(core, sim)[0])
    c = core.counters()['bearing']
    assert sim.n_outliers >= 10
    # every outlier (≥ 0.15 rad off, or a wrong beacon) is gated; the few extra rejections are
    # the 0.1 % tail of the χ² gate
    assert sim.n_outliers <= c['gated'] <= sim.n_outliers + 3
    errs = np.array(errs)
    assert math.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2)) < 0.003
    assert core.status == 'tracking'
    assert core.counters()['events']['kidnaps'] == 0


def test_kidnap_is_detected_and_recovered_from_triangulation():
    sim = Sim(6, 5.0, kidnap_at=2.5, kidnap=(0.2, -0.1, 1.2))
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    statuses = []
    recovered_at = None
    late = []
    for ev in sim.events:
        feed(core, ev)
        statuses.append(core.status)
        if core.initialised and ev[1] == 'bearings':
            e, P, t = pose_error(core, sim)
            if t > 2.5 and recovered_at is None and core.counters()['events']['kidnaps']:
                if math.hypot(e[0], e[1]) < 0.01:
                    recovered_at = t
            if t > 4.0:
                late.append((e, P))
    ev = core.counters()['events']
    assert ev['kidnaps'] >= 1 and ev['reinitialisations'] >= 1
    assert recovered_at is not None and recovered_at < 3.5
    assert 'reinitialised' in statuses
    assert statuses.index('reinitialised') > 100  # not the start-up initialisation
    # detection needs ≥ 10 rejections making ≥ 80 % of the last 0.5 s: ~0.4 s after the kidnap
    assert recovered_at < 3.2
    errs = np.array([e for e, _ in late])
    rmse = math.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2))
    assert rmse < 0.01
    assert np.max(np.abs(errs[:, 2])) < math.radians(0.5)
    assert core.status == 'tracking'
    # complete recovery: from t = 4 s on, the estimate is that of a filter that was never
    # kidnapped (same measurements, started at the truth on the carried-away trajectory)
    ref_sim = Sim(6, 5.0, kidnap_at=0.0, kidnap=(0.2, -0.1, 1.2))
    ref = FusionCore(config())
    ref.set_beacon_map(BEACONS)
    ref.set_pose(0.0, *ref_sim.truth(0.0), np.diag([1e-4, 1e-4, 1e-4]))
    for ev in ref_sim.events:
        feed(ref, ev)
    t, x, _ = core.pose()
    t_ref, x_ref, _ = ref.pose()
    assert t == t_ref
    assert math.hypot(*(x - x_ref)[:2]) < 2e-4


# ------------------------------------------------------------------ IR-LPS only / dead reckoning
def test_irlps_only_initialises_from_motion_and_tracks():
    sim = Sim(7, 6.0, beams=False)
    core = FusionCore(config())
    errs = []
    for ev in sim.events:
        r = feed(core, ev)
        if ev[1] == 'dpoa' and core.initialised:
            errs.append(pose_error(core, sim)[0])
            assert r.fix is not None and not math.isnan(r.fix.pose[2])
    assert core.initialised and core.status == 'tracking'
    # the robot needs tdoa_init_min_travel (0.3 m at 0.5 m/s) before the heading is known
    assert core.counters()['range_difference']['uninitialised'] >= 10
    errs = np.array(errs)
    rmse = math.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2))
    assert rmse < 0.05, rmse  # the IR-LPS + odometry figure
    assert np.max(np.abs(errs[-40:, 2])) < 0.05


def test_dead_reckoning_status_and_growing_covariance():
    sim = Sim(8, 4.0)
    core = FusionCore(config(dead_reckoning_timeout_s=1.0))
    core.set_beacon_map(BEACONS)
    traces = []
    for ev in sim.events:
        if ev[1] != 'odom' and ev[0] > 1.0:
            continue  # both absolute systems off after 1 s
        feed(core, ev)
        if ev[1] == 'odom' and core.initialised and ev[0] > 1.2:
            traces.append(np.trace(core.pose()[2][:2, :2]))
    assert core.status == 'dead_reckoning'
    assert np.all(np.diff(traces) > 0)
    assert traces[-1] > 3 * traces[0]
    d = core.diagnostics()
    assert d['status'] == 'dead_reckoning' and d['last_absolute_age_s'] > 2.5
    assert len(core.odometry_history()) < 800  # odometry history stays bounded while dead reckoning


def test_set_pose_reinitialises():
    sim = Sim(9, 2.0)
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    for ev in sim.events[: len(sim.events) // 2]:
        feed(core, ev)
    assert core.status == 'tracking'
    t = core.latest_time
    core.set_pose(t, 0.5, 0.5, 0.0, np.diag([0.01, 0.01, 0.01]))
    assert core.status == 'reinitialised'
    assert core.counters()['events']['reinitialisations'] == 1
    np.testing.assert_allclose(core.pose(t)[1], [0.5, 0.5, 0.0])
    with pytest.raises(ValueError, match='cov'):
        core.set_pose(t, 0, 0, 0, np.eye(2))


# ------------------------------------------------------------------ helpers / outputs
def test_fix_helpers_and_frames():
    sim = Sim(10, 2.0)
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    last_rev = last_dpoa = None
    for ev in sim.events:
        feed(core, ev)
        if ev[1] == 'bearings':
            last_rev = ev
        if ev[1] == 'dpoa':
            last_dpoa = ev
    fix = core.triangulate_revolution(*last_rev[2])
    e = fix.pose - sim.truth(fix.t)
    assert math.hypot(e[0], e[1]) < 0.005 and abs(math.remainder(e[2], 2 * math.pi)) < 0.005
    tf = core.solve_tdoa(*last_dpoa[2])
    e = tf.pose - sim.truth(tf.t)
    assert math.hypot(e[0], e[1]) < 0.05 and tf.cov[0, 0] > 0 and np.isfinite(tf.pose[2])
    # map→odom composed with the odometry pose gives the map pose
    t, x, _ = core.pose()
    m2o = core.map_to_odom()
    od = core.odometry_pose(t)
    samples = core.odometry_history()           # read-only views of the odometry history
    assert core.odometry_span == (samples[0].t, samples[-1].t)
    np.testing.assert_array_equal(core.odometry_pose(samples[-1].t), samples[-1].pose)
    np.testing.assert_allclose(compose(m2o, od), x, atol=1e-12)
    v = core.velocity()
    assert v[0] == pytest.approx(0.5, abs=0.05) and v[2] == pytest.approx(1.0, abs=0.1)
    # unknown beacon ids are not fused and are counted
    r = core.add_bearings(t, [0.0], [-1], [1.0], [1e-6])
    assert r.outcomes == ('unknown_beacon',)
    assert core.counters()['bearing']['unknown_beacon'] == 1
    d = core.diagnostics()
    for key in ('status', 'bearing.accepted', 'range_difference.accepted', 'events.rewinds',
                'position_std_m', 'heading_std_rad'):
        assert key in d
    with pytest.raises(ValueError, match='older than the filter history'):
        core.pose(0.0)


def test_config_errors_name_the_parameter():
    with pytest.raises(ValueError, match='history_s'):
        FusionConfig(history_s=0.0)
    with pytest.raises(ValueError, match='gate_probability'):
        FusionConfig(gate_probability=1.5)
    with pytest.raises(ValueError, match='turret_offset'):
        FusionConfig(turret_offset=(0.0, 0.0))
    with pytest.raises(ValueError, match='beacon 7'):
        FusionCore().set_beacon_map({7: (1.0,)})
    with pytest.raises(ValueError, match='add_bearings'):
        FusionCore().add_bearings(0.0, [0.0, 0.1], [1], [0.2], [1e-6])


def test_set_pose_with_zero_stamp_applies_now_and_time_jump_resets():
    sim = Sim(11, 2.0)
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    for ev in sim.events:
        feed(core, ev)
    now = core.latest_time
    core.set_pose(0.0, 1.0, 1.0, 0.5, np.diag([1e-3, 1e-3, 1e-3]))  # RViz-style zero stamp
    t, x, _ = core.pose()
    assert t >= now - 0.011  # latest odometry time, not 0
    np.testing.assert_allclose(x, [1.0, 1.0, 0.5], atol=0.01)
    # the odometry clock jumps back (restarted simulation): start afresh, keep the beacon map
    assert core.add_odometry(0.0, 0.0, 0.0, 0.0)
    assert core.status == 'uninitialised' and core.counters()['events']['time_jumps'] == 1
    assert core.beacon_map == {k: tuple(v) for k, v in BEACONS.items()}
    # ordinary stale odometry is just counted
    assert not core.add_odometry(-0.5, 0.0, 0.0, 0.0)
    assert core.counters()['odometry']['out_of_order'] == 1


def test_split_pair_variances():
    # rows σ_i² + σ_ref² with σ_ref² = 1e-4 and σ_i² = 1e-4, 2e-4, 3e-4 (hand-made)
    v, ref = FusionCore.split_pair_variances([2e-4, 3e-4, 4e-4])
    assert ref == pytest.approx(1e-4)
    np.testing.assert_allclose(v, [1e-4, 2e-4, 3e-4])
    with pytest.raises(ValueError, match='pair_variances'):
        FusionCore.split_pair_variances([0.0, 1e-4])


def test_revolution_fix_removes_an_outlier_or_flags_it():
    six = dict(BEACONS)
    six.update({5: (1.5, -0.05), 6: (3.05, 2.05)})
    core = FusionCore(config())
    core.set_beacon_map(six)
    pose = np.array([1.1, 0.8, 0.6])
    ids = np.array(sorted(six))
    z = np.array([(math.atan2(six[i][1] - s[1], six[i][0] - s[0]) - s[2]) % (2 * math.pi)
                  for i in ids for s in [compose(pose, TURRET)]])
    rng = np.random.default_rng(12)
    z = z + rng.normal(0, SIGMA_B, len(z))
    z[2] += 0.2  # a reflection on beacon 3
    var = np.full(len(z), SIGMA_B ** 2)
    times = np.zeros(len(z))  # no odometry: a static robot
    fix = core.triangulate_revolution(5.0, times, ids, z, var)
    assert fix.verified and fix.good and 3 not in fix.used_ids and fix.n == 5
    assert math.hypot(*(fix.pose[:2] - pose[:2])) < 0.003
    four = core.triangulate_revolution(5.0, times[:4], ids[:4], z[:4], var[:4])
    assert not four.good  # 4 bearings, one wrong: detected, cannot be isolated
    clean = z.copy()
    clean[2] -= 0.2
    assert core.triangulate_revolution(5.0, times[:4], ids[:4], clean[:4], var[:4]).verified


def test_revolution_fix_without_odometry_over_the_revolution_is_not_good():
    """A node (re)started mid-revolution: bearings older than the first odometry sample cannot be
    motion-compensated, and a 3-bearing ToTal fix has no residual to reveal it; such a fix must
    not initialise the filter."""
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    ids = np.array(sorted(BEACONS))[:3]
    pose = np.array([1.0, 1.0, 0.3])
    z = np.array([(math.atan2(BEACONS[i][1] - s[1], BEACONS[i][0] - s[0]) - s[2]) % (2 * math.pi)
                  for i in ids for s in [compose(pose, TURRET)]])
    var = np.full(3, SIGMA_B ** 2)
    times = np.array([0.0, 0.04, 0.08])
    core.add_odometry(10.05, 0.0, 0.0, 0.0)          # odometry starts mid-revolution
    core.add_odometry(10.10, 0.0, 0.0, 0.0)
    fix = core.triangulate_revolution(10.0, times, ids, z, var)
    assert fix is not None and not fix.motion_covered and not fix.good
    result = core.add_bearings(10.0, times, ids, z, var, revolution_complete=True)
    assert not core.initialised and result.fix is not None and not result.fix.good
    # The next revolution, fully covered by odometry, is good; with three bearings (nothing to
    # check it by) it initialises only once the revolution after it agrees.
    for k in range(1, 6):
        core.add_odometry(10.10 + 0.02 * k, 0.0, 0.0, 0.0)
    core.add_bearings(10.12, times * 0.1, ids, z, var, revolution_complete=True)
    assert not core.initialised
    for k in range(6, 11):
        core.add_odometry(10.10 + 0.02 * k, 0.0, 0.0, 0.0)
    core.add_bearings(10.22, times * 0.1, ids, z, var, revolution_complete=True)
    assert core.initialised


def test_a_three_bearing_fix_initialises_only_when_the_next_revolution_agrees():
    """Near the circle through its three beacons a ToTal fix can be centimetres off while its
    linearised covariance claims millimetres, and with no redundant bearing nothing shows it:
    two consecutive revolutions (moved by the odometry between them) must agree first."""
    core = FusionCore(config())
    core.set_beacon_map(BEACONS)
    ids = np.array(sorted(BEACONS))[:3]
    var = np.full(3, SIGMA_B ** 2)
    times = np.array([0.0, 0.03, 0.06])

    def bearings(pose):
        return np.array([(math.atan2(BEACONS[i][1] - s[1], BEACONS[i][0] - s[0]) - s[2])
                         % (2 * math.pi) for i in ids for s in [compose(pose, TURRET)]])
    for k in range(30):
        core.add_odometry(10.0 + 0.01 * k, 0.0, 0.0, 0.0)      # standing still
    here, elsewhere = np.array([1.0, 1.0, 0.3]), np.array([1.3, 0.8, 0.3])
    core.add_bearings(10.0, times, ids, bearings(here), var, revolution_complete=True)
    core.add_bearings(10.1, times, ids, bearings(elsewhere), var, revolution_complete=True)
    assert not core.initialised                 # two good fixes 36 cm apart: neither trusted
    core.add_bearings(10.2, times, ids, bearings(elsewhere), var, revolution_complete=True)
    assert core.initialised                     # two that agree
    assert np.allclose(core.pose()[1][:2], elsewhere[:2], atol=1e-3)
