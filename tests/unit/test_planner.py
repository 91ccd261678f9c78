"""beams-plan: the accuracy maps are the sensor models' bounds (the same as the site analysis and
the receivers' pair covariance), the planner writes a scenario that loads and whose layout gives
the figures it reports, deterministically; the static-point validation's estimators reach the
prediction on data drawn from the models."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from beams_system import planner
from beams_system.planner import (PlanConfig, Planner, Room, accuracy_map, map_json, plan_layout,
                                  scenario_cell)
from beams_system.sites import beacon_ranges, point_geometry, random_site, write_site
from beams_system.validation import Recording, compare, predicted_at, static_site
from interfaces_py.scenario import load_scenario
from localization.bearing_ls import bearing_model
from localization.bounds import (RangeDifferenceRecord, position_std_known_heading,
                                 range_difference_information)
from localization.ekf import range_difference_model


@pytest.fixture(scope='module')
def default_scenario():
    from pathlib import Path
    return load_scenario(Path(__file__).resolve().parents[2] / 'config' / 'scenario_default.yaml')


def test_map_is_the_site_analysis_and_the_receivers_model(default_scenario, tmp_path):
    sc = default_scenario
    m = accuracy_map(sc, grid_m=0.25)
    pts = np.column_stack([g.ravel() for g in np.meshgrid(m.x, m.y)])
    # BeAMS: the single-revolution bound of beams-site analyse (same ranges and variances).
    n_seen, worst = point_geometry(sc, pts)
    np.testing.assert_array_equal(m.bounds.n_beacons, n_seen)
    np.testing.assert_allclose(m.bounds.beams, worst, rtol=1e-9)
    # IR-LPS: the pair covariance the receivers node publishes, through the filter's model.
    cell = scenario_cell(sc)
    for k in (0, 7, 20, len(pts) - 1):
        em = np.array([pts[k, 0], pts[k, 1], sc.emitter_offset.z])
        st = cell.evaluate(em)
        idx, cov = st.pair_covariance(0)
        if idx.size < 2:
            assert math.isinf(m.bounds.irlps[k])
            continue
        ref = float(st.reference_var_m2[0])
        J = range_difference_information((pts[k, 0], pts[k, 1], 0.0), cell.receivers[idx],
                                         cell.receivers[st.main_index[0]], np.diag(cov) - ref,
                                         ref, (0.0, 0.0, sc.emitter_offset.z))
        assert m.bounds.irlps[k] == pytest.approx(position_std_known_heading(J), rel=1e-8)
    # Fused: more information than either alone.
    assert np.all(m.bounds.fused <= m.bounds.beams + 1e-12)
    doc = map_json(m)
    assert set(doc) >= {'grid_m', 'x', 'y', 'position_std_m'}
    assert set(doc['position_std_m']) == {'beams', 'irlps', 'fused'}
    irlps = np.array(doc['position_std_m']['irlps'], dtype=object)
    assert irlps.shape == (len(m.y), len(m.x))
    assert any(v is None for v in irlps.ravel())          # CI 2 corners: undetermined


def test_map_command_writes_json_and_a_plot(tmp_path, capsys):
    path = write_site(random_site(4), tmp_path / 'site.yaml')
    assert planner.main(['map', '--scenario', str(path), '--grid-m', '0.5', '--json',
                         '--plot', str(tmp_path / 'map.png')]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['grid_m'] == 0.5 and len(doc['position_std_m']['fused']) == len(doc['y'])
    assert (tmp_path / 'map.png').stat().st_size > 10_000
    assert planner.main(['map', '--scenario', str(tmp_path / 'missing.yaml')]) == 2


def test_a_planned_layout_is_a_scenario_that_gives_what_the_plan_reports(tmp_path):
    room = Room(4.0, 3.0, ceiling=3.0, margin=0.3, keep_outs=((2.5, 1.8, 3.4, 2.6),))
    config = PlanConfig(n_beacons=4, n_receivers=4, grid_m=0.4, starts=1, max_evals=150, seed=3,
                        objective='mean')      # the single-instant figures are checked here
    plan = plan_layout(room, config, tmp_path / 'a')
    doc = json.loads((tmp_path / 'a' / 'plan.json').read_text())
    assert set(doc['predicted_position_std_m']) == {'mean', 'p95', 'max'}
    assert set(doc['baseline']['predicted_position_std_m']) == {'mean', 'p95', 'max'}
    assert (tmp_path / 'a' / 'accuracy.png').stat().st_size > 10_000
    sc = load_scenario(tmp_path / 'a' / 'scenario_planned.yaml')
    assert len(sc.beacons) == 4 and len(sc.receivers) == 4
    assert len({b.code_index for b in sc.beacons}) == 4 and sc.n_codes == plan.layout.n_codes
    for b in sc.beacons:                                  # on the walls
        assert min(abs(b.x), abs(b.x - 4.0), abs(b.y), abs(b.y - 3.0)) < 1e-6
    # The written scenario's own map over the usable grid gives the reported figures.
    pts = room.usable_points(config.grid_m)
    ranges, variances = beacon_ranges(sc)
    pb = planner.point_bounds(pts, [(b.x, b.y) for b in sc.beacons],
                              [ranges[b.id] for b in sc.beacons],
                              [variances[b.id] for b in sc.beacons], scenario_cell(sc),
                              (0.0, 0.0, 0.0), (0.0, 0.0, sc.emitter_offset.z))
    assert float(np.mean(pb.fused)) == pytest.approx(doc['predicted_position_std_m']['mean'],
                                                     rel=2e-3)   # positions rounded to 1 mm
    assert not np.any((pts[:, 0] > 2.5) & (pts[:, 0] < 3.4) & (pts[:, 1] > 1.8)
                      & (pts[:, 1] < 2.6))                 # the keep-out is not scored
    # Constraints hold and the plan is no worse than its baseline start.
    assert doc['constraints']['met']
    assert np.all(pb.n_beacons >= 3) and np.all(pb.coverage_index >= config.min_ci)
    assert doc['predicted_position_std_m']['mean'] < doc['baseline']['predicted_position_std_m'][
        'mean']
    # Deterministic for a seed.
    again = plan_layout(room, config, tmp_path / 'b', plot=False)
    np.testing.assert_array_equal(again.layout.beacons_xy, plan.layout.beacons_xy)
    np.testing.assert_array_equal(again.layout.receivers_xy, plan.layout.receivers_xy)
    assert (tmp_path / 'b' / 'scenario_planned.yaml').read_text() == \
        (tmp_path / 'a' / 'scenario_planned.yaml').read_text()


def test_baseline_puts_beacons_in_the_corners_and_receivers_on_a_grid():
    p = Planner(Room(6.0, 4.0), PlanConfig(n_beacons=6, n_receivers=6, grid_m=1.0))
    base = p.baseline()
    corners = {(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)}
    assert corners <= {tuple(map(float, b)) for b in np.round(base.beacons_xy, 9)}
    assert {tuple(r) for r in np.round(base.receivers_xy, 9)} == \
        {(1.0, 1.0), (3.0, 1.0), (5.0, 1.0), (1.0, 3.0), (3.0, 3.0), (5.0, 3.0)}
    assert base.n_codes == 6


SEED = 1


def test_static_fixes_reach_the_prediction_on_model_data(tmp_path):
    """The validation's estimators on measurements drawn from the models at a static pose: the
    RMS error of 300 single-instant fixes is the predicted std (±15 %, 4 sigma of sampling)."""
    doc = static_site(random_site(2), (1.8, 1.6), 0.4)
    sc = load_scenario(write_site(doc, tmp_path / 's.yaml'))
    pose = np.array([1.8, 1.6, 0.4])            # 5 beacons in range, 8 receivers above threshold
    pred = predicted_at(sc, pose)
    assert pred['beacons_seen'] >= 3 and pred['coverage_index'] >= 3
    ranges, variances = beacon_ranges(sc)
    seen = [b for b in sc.beacons if math.dist((b.x, b.y), pose[:2]) <= ranges[b.id]]
    cell = scenario_cell(sc)
    t, e = sc.turret_offset, sc.emitter_offset
    c, s = math.cos(pose[2]), math.sin(pose[2])
    st = cell.evaluate(np.array([pose[0] + c * e.x - s * e.y, pose[1] + s * e.x + c * e.y, e.z]))
    idx, cov = st.pair_covariance(0)
    main = int(st.main_index[0])
    ref = float(st.reference_var_m2[0])
    rng = np.random.default_rng(SEED)
    truth = np.array([[k * 0.1, *pose] for k in range(320)])
    bearings, dpoa = [], []
    b_xy = np.array([(b.x, b.y) for b in seen])
    v = np.array([variances[b.id] for b in seen])
    h_b, _ = bearing_model(pose, b_xy, np.array([t.x, t.y, 0.0]))
    h_d, _ = range_difference_model(pose, cell.receivers[idx], cell.receivers[main],
                                    (e.x, e.y, e.z))
    for k in range(12, 320):
        t0 = k * 0.1
        z = h_b + rng.normal(0.0, np.sqrt(v))
        bearings += [(t0 + 0.01 * i, b.id, v[i], z[i], t0) for i, b in enumerate(seen)]
        dpoa.append(RangeDifferenceRecord(t0 + 0.02, cell.receivers[idx], cell.receivers[main],
                                          np.diag(cov) - ref, ref,
                                          h_d + rng.multivariate_normal(np.zeros(idx.size), cov)))
    rec = Recording(truth, bearings, dpoa, {b.id: (b.x, b.y) for b in sc.beacons})
    res = compare(sc, rec)
    assert res.simulated['fused_n'] >= 300
    for kind in ('beams', 'irlps', 'fused', 'beams_heading'):
        assert res.ratio[kind] == pytest.approx(1.0, abs=0.15), (kind, res.ratio)
    assert pred['fused'] < min(pred['beams'], pred['irlps'])


def test_static_site_stands_the_robot_still(tmp_path):
    doc = static_site(yaml.safe_load(yaml.safe_dump(random_site(2))), (1.0, 1.2), 0.5)
    sc = load_scenario(write_site(doc, tmp_path / 's.yaml'))
    assert sc.trajectory.loop is False and sc.initial_pose == (1.0, 1.2, 0.5)
    assert math.dist(*sc.trajectory.waypoints) == pytest.approx(0.01, abs=1e-4)


def test_beacons_whose_windows_merge_are_not_seen():
    """Two beacons 2 degrees apart seen from 3 m: their windows (about 4.7 degrees wide at
    0.08 W/sr) merge into one edge group, which the decoder flags as a collision."""
    pts = np.array([[0.0, 0.0], [2.5, 0.05]])
    beacons = np.array([[3.0, 0.0], [3.0, 0.105], [0.0, 3.0], [-3.0, 0.0]])
    rng = np.full(4, 7.0)
    var = np.full(4, 1e-6)
    _, n_plain = planner.beams_information(pts, 0.0, beacons, rng, var)
    _, n_coll = planner.beams_information(pts, 0.0, beacons, rng, var, (0.0, 0.0, 0.0), 0.08)
    assert n_plain.tolist() == [4, 4]
    assert n_coll.tolist() == [2, 4]          # from (2.5, 0.05) they are 12 degrees apart
