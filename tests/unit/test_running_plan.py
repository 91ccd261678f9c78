"""The planner's running objective: the steady state of the posterior bound is the recursion's
fixed point, it follows the full recursion along a run, and a layout planned for it beats the
baseline in simulated RMSE through the offline pipeline (a statistic over seeds)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from beams_system import planner
from beams_system.planner import PlanConfig, Room, plan_layout
from beams_system.validation import (Offline, paired_comparison, predicted_run_bound,
                                     steady_state_run_bound)
from interfaces_py.scenario import load_scenario
from localization.bounds import (PosteriorBound, cycle_motion, steady_state_bound,
                                 true_odometry_noise)

SYSTEM = Path(__file__).resolve().parents[2] / 'config' / 'system_default.yaml'
NOISE = true_odometry_noise(0.01, 0.01, 0.005)


def test_steady_state_is_the_fixed_point_of_the_recursion():
    rng = np.random.default_rng(4)
    J = np.array([(lambda H: H.T @ H * 1e5)(rng.normal(size=(4, 3))) for _ in range(6)])
    J[4] = np.diag([2e5, 1e5, 0.0])           # position only: the motion observes the heading
    J[5] = 0.0                                # nothing: no fixed point
    F, Q = cycle_motion(NOISE, 0.7, 0.05, dt=0.1)
    ss = steady_state_bound(F, Q, J)
    assert ss.converged.tolist() == [True] * 5 + [False]
    assert np.all(np.isnan(ss.prior[5]))
    for k in range(5):
        b = PosteriorBound(NOISE, (0.0, 0.0, 0.7))
        for _ in range(2000):
            b.predict((0.05, 0.0, 0.0), 0.1)
            prior = b.covariance
            b.add_information(J[k])
        np.testing.assert_allclose(ss.prior[k], prior, rtol=1e-6, atol=1e-14)
        np.testing.assert_allclose(ss.posterior[k], b.covariance, rtol=1e-6, atol=1e-14)
    assert np.all(ss.position_std('posterior')[:5] < ss.position_std('mean')[:5])
    assert np.all(ss.position_std('mean')[:5] < ss.position_std('prior')[:5])


ROOMS = ('5x2', '7x2')


@pytest.fixture(scope='module')
def small_plans(tmp_path_factory):
    """Running-objective plans of two small BeAMS-only rooms (coarse grid, one start: a few
    seconds). BeAMS only: the filter reaches its bound there (efficiency ~1.0); with IR-LPS the
    deterministic DPOA errors the bound leaves out (F4 lag, ΔK / offset) cost the planned
    layouts more than the baselines (docs/bounds.md)."""
    out = {}
    for text in ROOMS:
        w, h = (float(v) for v in text.split('x'))
        cfg = PlanConfig(objective='running-mean', n_beacons=4, n_receivers=0, grid_m=0.25,
                         running_grid_m=0.25, starts=1, max_evals=100, seed=0)
        out[text] = plan_layout(Room(w, h), cfg, tmp_path_factory.mktemp(f'plan_{text}'),
                                plot=False)
    return out


def test_steady_state_follows_the_full_recursion_along_a_run(small_plans):
    """The local steady state along the path is the recursion's bound within 12 % (below it:
    the turns and the transients are not in it), and both rank the two layouts alike."""
    for text, plan in small_plans.items():
        figs = {}
        for kind in ('planned', 'baseline'):
            sc = load_scenario(plan.files[f'scenario_{kind}'])
            full = predicted_run_bound(sc, 10.0)['position_crlb_rmse_m']
            steady = steady_state_run_bound(sc, 10.0, step_s=0.5)['position_crlb_rmse_m']
            figs[kind] = (full, steady)
            print(f'{text} {kind}: recursion {1e3 * full:.3f} mm, steady state '
                  f'{1e3 * steady:.3f} mm ({steady / full:.3f})')
            assert 0.88 < steady / full < 1.01
        assert (figs['planned'][0] < figs['baseline'][0]) == \
            (figs['planned'][1] < figs['baseline'][1])


def test_running_objective_is_reported_and_chosen(small_plans, tmp_path):
    plan = small_plans['5x2']
    doc = json.loads(Path(plan.files['plan_json']).read_text())
    assert doc['objective'] == 'running-mean'
    for d in (doc, doc['baseline']):
        assert set(d['predicted_running_std_m']) == {'mean', 'p95', 'max'}
        # the running bound is better than one revolution alone (odometry carries information)
        assert d['predicted_running_std_m']['mean'] < d['predicted_position_std_m']['mean']
    assert doc['predicted_running_std_m']['mean'] < \
        doc['baseline']['predicted_running_std_m']['mean']
    with pytest.raises(ValueError):
        PlanConfig(objective='running-max')
    # With the IR-LPS too (5 receivers), from the command line.
    assert planner.main(['optimize', '--room', '3x2', '--grid-m', '0.5', '--starts', '1',
                         '--max-evals', '20', '--objective', 'running-p95', '--out',
                         str(tmp_path / 'o'), '--json']) == 0
    doc = json.loads((tmp_path / 'o' / 'plan.json').read_text())
    assert doc['objective'] == 'running-p95' and doc['constraints']['met']
    sc = load_scenario(tmp_path / 'o' / 'scenario_planned.yaml')
    full = predicted_run_bound(sc, 10.0)['position_crlb_rmse_m']
    steady = steady_state_run_bound(sc, 10.0, step_s=0.5)['position_crlb_rmse_m']
    print(f'3x2 with IR-LPS: recursion {1e3 * full:.3f} mm, steady state {1e3 * steady:.3f} mm')
    assert 0.88 < steady / full < 1.01


def test_planned_layout_beats_the_baseline_in_simulated_rmse(small_plans):
    """The offline pipeline (beams-sim's) on the planned and the baseline scenario of each room,
    the same seeds for both: the planned layout's mean position RMSE is below the baseline's
    in every room, and the paired difference's 95 % interval lies below zero."""
    seeds, seconds = (0, 1, 2), 6.0
    sim = Offline(SYSTEM, seeds)
    t0 = time.perf_counter()
    for text, plan in small_plans.items():
        rmse = {kind: [r['position_rmse_m'] for r in
                       sim.score_runs(plan.files[f'scenario_{kind}'], seconds)]
                for kind in ('planned', 'baseline')}
        st = paired_comparison(rmse['planned'], rmse['baseline'])
        d = st['difference']
        print(f'{text}: simulated RMSE planned {1e3 * st["a"]["mean"]:.3f} mm '
              f'[{1e3 * st["a"]["ci95"][0]:.3f}, {1e3 * st["a"]["ci95"][1]:.3f}], baseline '
              f'{1e3 * st["b"]["mean"]:.3f} mm [{1e3 * st["b"]["ci95"][0]:.3f}, '
              f'{1e3 * st["b"]["ci95"][1]:.3f}]; planned − baseline {1e3 * d["mean"]:.3f} mm '
              f'[{1e3 * d["ci95"][0]:.3f}, {1e3 * d["ci95"][1]:.3f}]; predicted running '
              f'{1e3 * plan.evaluation.running_stats["mean"]:.3f} / '
              f'{1e3 * plan.baseline_eval.running_stats["mean"]:.3f} mm')
        assert st['a']['mean'] < st['b']['mean']
        assert d['ci95'][1] < 0.0
    print(f'{len(seeds) * 2 * len(small_plans)} runs of {seconds:g} s in '
          f'{time.perf_counter() - t0:.1f} s')
