"""The offline pipeline: the nodes' cores in simulated time localize like the live graph,
deterministically for a seed, on any site; sweeps run inline, on a process pool or on dask."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from beams_system.offline import node_parameters, simulate
from beams_system.sim_cli import interval, main as sim_main, run_jobs
from beams_system.sites import random_site, write_site
from beams_system.system_file import load_system

REPO = Path(__file__).resolve().parents[2]
SYSTEM = REPO / 'config' / 'system_default.yaml'


def test_default_scenario_offline_localizes_within_a_centimetre():
    r = simulate(load_system(SYSTEM), 12.0, seed=3)
    assert r.fused['position_rmse_m'] < 0.01
    assert r.fused['heading_rmse_rad'] < math.radians(0.5)
    assert r.fused['within_3sigma_fraction'] >= 0.95
    # ~40 bearings/s from 4 beacons at 10 rev/s, 10 DPOA batches/s
    assert 400 < r.bearings_fused < 520 and 100 <= r.dpoa_batches <= 121
    assert r.triangulated_fix['position_rmse_m'] < 0.01
    assert r.counters['turret']['collisions_rejected'] + r.counters['turret']['detections_ok'] > 0


def test_a_seed_gives_the_same_run_and_another_seed_another():
    spec = load_system(SYSTEM)
    a, b, c = simulate(spec, 4.0, 7), simulate(spec, 4.0, 7), simulate(spec, 4.0, 8)
    assert a.fused == b.fused
    assert a.fused['position_rmse_m'] != c.fused['position_rmse_m']


def test_the_offline_run_takes_the_nodes_parameters_and_the_scenario(tmp_path):
    path = write_site(random_site(46), tmp_path / 'site.yaml')     # BeAMS only, offsets
    spec = load_system(SYSTEM, {'localization': {'use_beams': True}}, path)
    turret = node_parameters(spec, 'turret_simulator')             # the physics
    assert turret['mount_x'] == spec.scenario.turret_offset.x
    assert turret['threshold_w_m2'] == 0.00059          # from config/turret_sensor.yaml
    decoder = node_parameters(spec, 'turret_sensor_node')          # decodes beams/edges
    assert decoder['source'] == 'edges' and decoder['bit_period_s'] == spec.scenario.bit_period_s
    assert node_parameters(spec, 'receivers_node') is None   # not started without IR-LPS
    r = simulate(spec, 8.0, seed=1)
    assert r.dpoa_batches == 0 and r.fused['position_rmse_m'] < 0.01


def test_interval_is_the_t_interval_of_the_mean():
    out = interval([1.0, 2.0, 3.0, None, math.nan])
    assert out['mean'] == 2.0 and out['ci95'][0] == pytest.approx(2 - 4.303 / math.sqrt(3),
                                                                  rel=1e-3)
    assert out['per_run'][3] is None


def test_sweeps_give_the_same_runs_inline_on_a_pool_and_on_dask():
    jobs = [(str(SYSTEM), None, 2.0, seed) for seed in (1, 2)]
    inline = run_jobs(jobs)
    pool = run_jobs(jobs, workers=2)
    dask = run_jobs(jobs, workers=1, dask='local')
    for a, b, c in zip(inline, pool, dask):
        assert a['fused'] == b['fused'] == c['fused']


def test_cli_refuses_a_bad_scenario_naming_it(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\n')
    assert sim_main(['--scenario', str(bad), '--duration', '1']) == 2
    assert 'bad.yaml' in capsys.readouterr().err


def test_the_offline_backend_records_what_it_measured(tmp_path):
    """validation.Offline.record: the measurements of a run in the live report's form, from
    which the single-instant fixes of a static robot are solved like the live backend's."""
    import numpy as np
    import yaml

    from beams_system.validation import Offline, run_static

    doc = yaml.safe_load((REPO / 'config' / 'scenario_default.yaml').read_text())
    r = simulate(load_system(SYSTEM), 3.0, seed=2, record=True)
    rec = r.recording
    assert rec['truth'].shape == (150, 4) and rec['beacons'].keys() == {1, 2, 3, 4}
    assert len(rec['bearings']) >= r.bearings_fused > 80
    assert all(len(row) == 5 and row[0] == pytest.approx(row[4], abs=0.2)
               for row in rec['bearings'])
    assert len(rec['dpoa']) >= r.dpoa_batches > 20
    assert all(d.range_differences is not None and d.range_differences.size >= 1
               for d in rec['dpoa'])
    assert simulate(load_system(SYSTEM), 3.0, seed=2).recording is None
    assert simulate(load_system(SYSTEM), 3.0, seed=2).fused == r.fused     # recording changes nothing
    cmp, _ = run_static(Offline(SYSTEM, seeds=(4,)), doc, (1.5, 1.0), 0.3, 4.0, tmp_path)
    assert np.hypot(cmp.pose[0] - 1.5, cmp.pose[1] - 1.0) < 0.02
    assert cmp.simulated['beams_n'] > 10 and cmp.simulated['fused_n'] > 10
    assert 0.3 < cmp.ratio['beams'] < 3.0


def test_a_replay_decodes_recorded_edges_with_the_turret_sensor_nodes_parameters():
    """Recorded beams/edges (a real turret driver's) are decoded as the live turret sensor node
    decodes them: its parameter files and explicit values, not the decoder's code defaults."""
    from beams_sensor.bearings import DecoderSettings

    from beams_system.replay import edges_decoder

    default = edges_decoder(load_system(SYSTEM))
    assert default.settings == DecoderSettings(**{
        f: node_parameters(load_system(SYSTEM), 'turret_sensor_node')[k] for f, k in (
            ('separation_bits', 'separation_bits'), ('tolerance_bits', 'tolerance_bits'),
            ('max_bad', 'max_bad_durations'), ('min_votes', 'min_votes'),
            ('first_edge_slack_bits', 'first_edge_slack_bits'),
            ('min_checksums', 'min_checksums'))})
    tuned = edges_decoder(load_system(SYSTEM, {'turret_sensor_node': {'tolerance_bits': 0.3,
                                                                      'min_votes': 2}}))
    assert tuned.settings.tolerance_bits == 0.3 and tuned.settings.min_votes == 2
    assert tuned.settings != DecoderSettings()
