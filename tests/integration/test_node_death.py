"""Fault row 7, node death: SIGKILL the turret sensor, the receivers and the localization node
itself during a run of the full default system. The orchestrator restarts them per policy,
localization re-initialises, and the report counts the restarts and the seconds without a pose;
the FastDDS shared memory the dead processes left is cleaned once the run has stopped. With
restarts disabled, the localization's diagnostics report the degraded mode."""

import json
import signal
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from helpers import Collector, Run, spin_until

REPO = Path(__file__).resolve().parents[2]
SYSTEM = REPO / 'config' / 'system_default.yaml'


def test_killed_nodes_are_restarted_and_localization_recovers(tmp_path, ros_context, executor):
    from geometry_msgs.msg import PoseWithCovarianceStamped

    listener = Node('death_listener', context=ros_context)
    executor.add_node(listener)
    poses = Collector()
    listener.create_subscription(PoseWithCovarianceStamped, '/localization/pose', poses, 50)
    run = Run(tmp_path, '--duration', '24')
    run.wait_for('system up', 60)
    for victim in ('turret_sensor_node', 'irlps_receivers', 'localization'):
        # Kill only while the stack is localizing, so every death interrupts a running pose.
        n = len(poses)
        spin_until(executor, lambda: len(poses) >= n + 50, 30.0, f'poses before killing {victim}')
        run.kill(victim)
        run.wait_for(f'[{victim}] restarted (pid', 30)
    n = len(poses)
    spin_until(executor, lambda: len(poses) >= n + 50, 30.0, 'poses after the last restart')
    out = run.finish()
    report = json.loads(run.report.read_text())
    assert run.proc.returncode == 0, out[-4000:]
    for victim in ('/turret_sensor_node', '/irlps_receivers', '/localization'):
        node = report['nodes'][victim]
        assert node['restarts'] == 1, (victim, node)
        assert node['exit_codes'][0] == -signal.SIGKILL and node['exit_code'] == 0
    # Three SIGKILLs, one clean of /dev/shm once every process had stopped (not under live nodes).
    assert report['forced_kills'] == 3 and report['fastdds_shm_cleanups'] == 1
    robot = report['robots']['/']
    # The localization process was down (restart back-off + start-up + first fix): measured.
    assert 0.3 < robot["seconds_without_pose"] < 10.0, (robot, out[-6000:])
    assert robot['max_pose_gap_s'] < 10.0
    # It re-initialised from triangulation and tracks again: the run's RMSE stays small.
    assert robot['position_rmse_m'] < 0.02, robot
    print(f"\nnode death: seconds without pose {robot['seconds_without_pose']:.2f}, "
          f"max gap {robot['max_pose_gap_s']:.2f} s, RMSE {robot['position_rmse_m'] * 100:.2f} cm, "
          f"forced kills {report['forced_kills']}, shm cleanups {report['fastdds_shm_cleanups']}")


def test_without_restarts_diagnostics_report_degraded_mode(tmp_path, ros_context, executor):
    system = tmp_path / 'system.yaml'
    text = SYSTEM.read_text().replace('scenario: scenario_default.yaml',
                                      f'scenario: {REPO / "config" / "scenario_default.yaml"}')
    text = text.replace('params_files: [', f'params_files: [{REPO / "config"}/')
    text = text.replace('restart: {policy: on-failure, max_restarts: 5, backoff_s: 0.5}',
                        'restart: {policy: never}\n      required: false')
    system.write_text(text)
    run = Run(tmp_path, '--duration', '15', system=system)
    listener = Node('degraded_listener', context=ros_context)
    executor.add_node(listener)
    diags = Collector()
    listener.create_subscription(DiagnosticArray, '/diagnostics', diags, 50)
    run.wait_for('system up', 60)
    run.kill('turret_sensor_node')
    run.wait_for('[turret_sensor_node] exited with code -9', 20)

    def degraded():
        return any(st.name.endswith('localization: pose') and 'degraded: no bearings' in st.message
                   for arr in diags.messages[-20:] for st in arr.status)
    spin_until(executor, degraded, 15.0, 'diagnostics reporting the degraded mode')
    out = run.finish()
    report = json.loads(run.report.read_text())
    assert report['nodes']['/turret_sensor_node']['restarts'] == 0
    assert report['nodes']['/turret_sensor_node']['gave_up'] is True
    # The rest went on: IR-LPS + odometry still give a pose.
    assert report['robots']['/']['position_rmse_m'] < 0.02, out[-3000:]
