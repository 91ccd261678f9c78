"""Fault table row 9 at the process level: every node's console script, started the way the
orchestrator starts it (--ros-args --params-file ...), exits with code 2 and one clear line
naming the faulty parameter when its params file has a typo or points at a missing file. The
in-process cases (wrong types, ranges, every key) are in tests/unit/test_bad_config.py."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'
BIN = Path(sys.executable).parent

# (console script, shipped params file, its section, node name, change, expected message)
CASES = [
    ('beacon_node', 'beacons.yaml', '/**/beacon_1', 'beacon_1', {'clock_drift_pmm': 5.0},
     'unknown parameter(s) clock_drift_pmm'),
    ('turret_sensor_node', 'turret_sensor.yaml', '/**/turret_sensor_node', 'turret_sensor_node',
     {'timer_hzz': 625000.0}, 'unknown parameter(s) timer_hzz'),
    ('receivers_node', 'irlps_receivers.yaml', '/**/irlps_receivers', 'irlps_receivers',
     {'seeed': 1}, 'unknown parameter(s) seeed'),
    ('receivers_node', 'irlps_receivers.yaml', '/**/irlps_receivers', 'irlps_receivers',
     {'hardware_file': '/nonexistent/hw.yaml'}, '/nonexistent/hw.yaml: cannot read hardware file'),
    ('localization_node', 'localization.yaml', '/**/localization', 'localization',
     {'history_lenght': 2.0, 'scenario_file': str(SCENARIO)},
     'unknown parameter(s) history_lenght'),
    ('localization_node', 'localization.yaml', '/**/localization', 'localization',
     {'scenario_file': '/nonexistent/sc.yaml'},
     'parameter /localization.scenario_file: /nonexistent/sc.yaml: scenario file not found'),
    ('robot_sim_node', 'robot_sim.yaml', '/**/robot_sim', 'robot_sim',
     {'rate_hz': 'fast', 'scenario_file': str(SCENARIO)},
     "parameter /robot_sim.rate_hz: expected float, got string 'fast'"),
    ('robot_sim_node', 'robot_sim.yaml', '/**/robot_sim', 'robot_sim',
     {'scenario_file': '/nonexistent/sc.yaml'},
     'parameter /robot_sim.scenario_file: /nonexistent/sc.yaml: scenario file not found'),
]


def test_every_node_exits_2_naming_the_parameter(tmp_path):
    procs = []
    for i, (exe, fname, section, name, change, _) in enumerate(CASES):
        doc = yaml.safe_load((CONFIG / fname).read_text())
        doc.setdefault(section, {}).setdefault('ros__parameters', {}).update(change)
        path = tmp_path / f'{i}_{fname}'
        path.write_text(yaml.safe_dump(doc))
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   ROS_LOG_DIR=str(tmp_path / 'log'))
        procs.append(subprocess.Popen(
            [str(BIN / exe), '--ros-args', '-r', f'__node:={name}', '--params-file', str(path)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    try:
        outs = [p.communicate(timeout=60)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for (exe, _, _, _, _, message), p, out in zip(CASES, procs, outs):
        assert p.returncode == 2, f'{exe}: exit {p.returncode}\n{out}'
        line = next((ln for ln in out.splitlines() if 'configuration error: ' in ln), '')
        assert message in line, f'{exe}:\n{out}'
        assert 'Traceback' not in out, f'{exe}:\n{out}'
