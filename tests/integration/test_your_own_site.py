"""Your own site: generated scenarios swapped into the default system file (nothing else changed)
run through the live graph (the system's nodes in this process over real DDS, started with the
arguments the orchestrator gives them); a systematic mismatch between nodes becomes an ERROR in
``/diagnostics`` within seconds.

Five fixed sites cover the cases a user brings (a BeAMS-only room, a single ceiling receiver, a
fast robot among eight beacons, a large room on two receivers, three beacons whose circle the
path crosses), plus a fresh random site every run, its seed printed (the header's BEAMS_TEST_RANDOM_SEED;
set it to replay). Print the figures with -s.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from beams_system import inprocess
from beams_system.sites import point_geometry, random_site, write_site
from beams_system.system_file import load_system
from interfaces_py.scenario import load_scenario
from localization.bounds import WEAK_REVOLUTION_STD_M

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SYSTEM = CONFIG / 'system_default.yaml'
NODE_SEEDS = {'turret_simulator': {'seed': 12}, 'irlps_receivers': {'seed': 13},
              'robot_sim': {'seed': 11}}
# 46: 7.4 x 2.3 m, 6 beacons, no receiver; 18: one receiver (no IR-LPS); 20: 1.0 m/s among 8
# beacons; 28: 7.1 x 5.5 m, 2 receivers, 0.98 m/s; 12: 3 beacons, the path crosses their circle.
FIXED_SEEDS = [46, 18, 20, 28, 12]
RANDOM_SEED = int(os.environ['BEAMS_TEST_RANDOM_SEED'])   # fresh each run (tests/conftest.py)
RUN_S = 7.0


def _lacks_reported(history) -> bool:
    """Did the localization say what it lacks (few beacons, weak geometry, a silent input)?"""
    return any(name.endswith('localization: pose') and level >= 1 and (
        'determine a single revolution poorly' in msg or 'bearings from' in msg
        or 'degraded' in msg) for name, level, msg, _ in history)


@pytest.mark.parametrize('seed', FIXED_SEEDS + [RANDOM_SEED])
def test_a_generated_site_localizes_or_says_what_it_lacks(seed, tmp_path, domain_id):
    if seed == RANDOM_SEED:
        print(f'\nrandom site seed {seed} (re-run: bench/bench_sites.py --seeds {seed})')
    path = write_site(random_site(seed), tmp_path / f'site_{seed}.yaml')
    sc = load_scenario(path)
    result = inprocess.run(load_system(SYSTEM, NODE_SEEDS, path), RUN_S, domain_id=domain_id)
    s = result['robots']['/']
    truth = np.array(result['truth']['/'])
    # What the driven path allowed: beacons in range and the single-revolution bound at the
    # true poses (worst heading), from the sensor models.
    n_seen, bound = point_geometry(sc, truth[::10, 1:3])
    well_posed = n_seen.min() >= 3 and bound.max() <= WEAK_REVOLUTION_STD_M
    weak_share = float(np.mean(bound > WEAK_REVOLUTION_STD_M))
    history = result['diagnostics_history']
    errors = {n: m for n, lvl, m, _ in history if n.endswith('localization: pose') and lvl >= 2}
    x0, x1, y0, y1 = sc.table
    print(f'site {seed}: {x1 - x0:.1f} x {y1 - y0:.1f} m, {len(sc.beacons)} beacons, '
          f'{len(sc.receivers)} receivers, {sc.trajectory.speed_mps:.2f} m/s; driven path well '
          f'posed: {well_posed} (weak geometry on {weak_share:.0%}, >= {n_seen.min()} beacons); '
          f'RMSE {100 * s["position_rmse_m"]:.2f} cm, heading '
          f'{math.degrees(s["heading_rmse_rad"]):.2f} deg, within 3 sigma '
          f'{s["within_3sigma_fraction"]:.1%}, max gap {s["max_pose_gap_s"]:.3f} s; posterior '
          f'CRLB {100 * s["position_crlb_rmse_m"]:.2f} cm (efficiency '
          f'{s["position_efficiency"]:.2f}, heading {s["heading_efficiency"]:.2f}), claimed std '
          f'>= bound on {s["claimed_std_above_bound_fraction"]:.1%}')
    assert s['poses_scored'] > 40 * (RUN_S - 2.5)
    assert s['max_pose_gap_s'] < 0.5
    # A consistent site raises no inconsistency: an ERROR there would be a false alarm.
    assert not errors, errors
    # The covariance covers the error everywhere, and never claims better than the posterior
    # Cramér–Rao bound of the same measurements (a bound too high would show here too).
    assert s['within_3sigma_fraction'] >= 0.95
    assert s['position_crlb_rmse_m'] > 0 and s['claimed_std_above_bound_fraction'] >= 0.95
    if well_posed:
        assert s['position_rmse_m'] <= 0.01
        assert s['heading_rmse_rad'] <= math.radians(0.5)
    elif weak_share > 0.5:
        assert _lacks_reported(history), 'the localization never said what it lacks'


def _variant(tmp_path: Path, scenario: dict, edit) -> Path:
    """The default system file with its scenario replaced and ``edit(node entry)`` applied."""
    doc = yaml.safe_load(SYSTEM.read_text())
    (tmp_path / 'site.yaml').write_text(yaml.safe_dump(scenario))
    doc['system']['scenario'] = str(tmp_path / 'site.yaml')
    for nd in doc['system']['nodes']:
        nd['params_files'] = [str(CONFIG / p) for p in nd.get('params_files', [])]
        edit(nd)
    (tmp_path / 'system.yaml').write_text(yaml.safe_dump(doc))
    return tmp_path / 'system.yaml'


def _run_variant(tmp_path: Path, scenario: dict, edit, seconds: float,
                 stop_when=None) -> dict:
    """Run the default system with ``scenario`` and ``edit`` for ``seconds`` after the first
    pose (or until ``stop_when(diagnostics history)``), the localization's diagnostics every
    0.5 s."""
    spec = load_system(_variant(tmp_path, scenario, edit),
                       dict(NODE_SEEDS, localization={'diagnostics_period_s': 0.5}))
    return inprocess.run(spec, seconds, domain_id=int(os.environ['ROS_DOMAIN_ID']),
                         stop_when=stop_when)


def _first_error_in(history, key: str):
    """The message of the first localization ERROR whose active findings include ``key``."""
    for name, level, msg, values in history:
        if name.endswith('localization: pose') and level >= 2 and key in values.get(
                'inconsistencies', ''):
            return msg
    return None


def _run_until_error(tmp_path: Path, scenario: dict, edit, seconds: float, key: str):
    """The first ERROR about ``key`` within ``seconds`` after the first pose (None if none): the
    run stops as soon as it is published, the deadline stays ``seconds``."""
    result = _run_variant(tmp_path, scenario, edit, seconds,
                          stop_when=lambda history: _first_error_in(history, key) is not None)
    return _first_error_in(result['diagnostics_history'], key)


def test_a_turret_mounted_elsewhere_than_the_localization_assumes_is_an_error(tmp_path):
    """The issue's first finding: the turret simulated at (0, 0) while the localization
    compensates the scenario's 6 cm. NIS of the range differences and the bearings leave their
    chi-square band: an ERROR with the figures within the 5 s after the first pose."""
    sc = yaml.safe_load((CONFIG / 'scenario_default.yaml').read_text())
    sc['robot']['turret_offset'] = {'x': 0.06, 'y': 0.0, 'z': 0.35}

    def edit(nd):
        if nd['name'] == 'turret_simulator':
            nd['scenario'] = False          # configured by hand, at its params file's (0, 0)
    msg = _run_until_error(tmp_path, sc, edit, 5.0, 'nis.')
    print(f'\nmounting mismatch: {msg}')
    assert msg is not None and 'innovations inconsistent with the model' in msg
    assert 'mean NIS' in msg and 'expected' in msg


def test_receivers_the_localization_does_not_know_are_an_error(tmp_path):
    """The issue's second finding: the receivers node on its params file's ids, the
    localization on the scenario's: every DPOA dropped. An ERROR naming the ids within 4 s."""
    sc = yaml.safe_load((CONFIG / 'scenario_default.yaml').read_text())

    def edit(nd):
        if nd['name'] == 'irlps_receivers':
            nd['scenario'] = False
            nd['parameters'] = {'receiver_ids': [11, 12, 13, 14, 15]}
    msg = _run_until_error(tmp_path, sc, edit, 4.0, 'receivers.unknown')
    print(f'\nreceiver mismatch: {msg}')
    assert msg is not None and 'expected ids 1 2 3 4 5' in msg
    assert any(f'{i}' in msg.split('dropped')[0] for i in (11, 12, 13, 14, 15))


def test_a_beacon_beyond_the_turrets_range_is_named_unseen_and_the_pose_goes_on(tmp_path):
    """A fifth beacon 15 m away (a large hall): out of the turret's range. Both the turret sensor
    and the localization name it unseen; the pose goes on with the four others."""
    sc = yaml.safe_load((CONFIG / 'scenario_default.yaml').read_text())
    sc['beacons'].append({'id': 77, 'x': 16.5, 'y': 1.0, 'code_index': 5})
    result = _run_variant(tmp_path, sc, lambda nd: None, 4.0)
    diags = result['diagnostics']
    turret = next(v for k, v in diags.items() if k.endswith('BeAMS turret'))
    loc = next(v for k, v in diags.items() if k.endswith('localization: pose'))
    print(f'\nturret: {turret[1]}; localization unseen: {loc[2].get("beacons_unseen")}')
    assert turret[2]['beacons_unseen'] == '77' and 'unseen: 77' in turret[1]
    assert loc[2]['beacons_unseen'] == '77' and loc[2]['beacons_seen'] == '1 2 3 4'
    s = result['robots']['/']
    assert s['position_rmse_m'] < 0.01 and s['within_3sigma_fraction'] >= 0.95
