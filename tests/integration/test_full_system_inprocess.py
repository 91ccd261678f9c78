"""All the nodes of the default system in one process (one executor, real DDS): beacons, turret
sensor, IR-LPS receivers, robot_sim and localization. The robot drives the default trajectory and
the fused pose must match the ground truth."""

import math
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry

from helpers import Collector, params_from_file, spin_until
from interfaces_py import qos, topics
from interfaces_py.conversions import odometry_to_pose2d, pose_with_covariance_to_pose2d
from interfaces_py.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'


def _start_default_system(make_node, localization_overrides=None):
    from beams_beacons.beacon_node import BeaconNode
    from beams_sensor.sensor_node import TurretSensorNode
    from irlps_receivers.receivers_node import ReceiversNode
    from localization.localization_node import LocalizationNode
    from robot_sim.robot_sim_node import RobotSimNode

    sc = load_scenario(SCENARIO)
    for b in sc.beacons:
        make_node(BeaconNode, name_kwargs={'cli_args': ['--ros-args', '-r',
                                                        f'__node:=beacon_{b.id}']},
                  id=b.id, position=[b.x, b.y, b.z], code_index=b.code_index,
                  n_codes=sc.n_codes, power=b.power_w_sr, startup_check_s=0.0)
    sim = params_from_file(CONFIG / 'robot_sim.yaml', '/**/robot_sim')
    sim.update(scenario_file=str(SCENARIO), seed=11)
    make_node(RobotSimNode, **sim)
    sensor = params_from_file(CONFIG / 'turret_sensor.yaml', '/**/turret_sensor_node')
    sensor['seed'] = 12
    make_node(TurretSensorNode, **sensor)
    rx = params_from_file(CONFIG / 'irlps_receivers.yaml', '/**/irlps_receivers')
    rx['seed'] = 13
    make_node(ReceiversNode, **rx)
    loc = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
    loc['scenario_file'] = str(SCENARIO)
    loc.update(localization_overrides or {})
    return make_node(LocalizationNode, **loc)


def _errors(truth: Collector, poses: Collector, skip_s: float):
    tr = np.array([(p.t, p.x, p.y, p.yaw) for p in map(odometry_to_pose2d, truth.messages)])
    est = [pose_with_covariance_to_pose2d(m) for m in poses.messages]
    t0 = est[0].t + skip_s
    rows = []
    for p in est:
        if p.t < t0 or p.t > tr[-1, 0]:
            continue
        x = np.interp(p.t, tr[:, 0], tr[:, 1])
        y = np.interp(p.t, tr[:, 0], tr[:, 2])
        yaw = np.interp(p.t, tr[:, 0], np.unwrap(tr[:, 3]))
        dyaw = (p.yaw - yaw + math.pi) % (2 * math.pi) - math.pi
        rows.append((math.hypot(p.x - x, p.y - y), dyaw, p.cov[0, 0] + p.cov[1, 1]))
    return np.array(rows)


def test_default_system_localizes_within_a_centimetre(ros_context, executor, make_node):
    loc = _start_default_system(make_node)
    truth, poses = Collector(), Collector()
    loc.create_subscription(Odometry, topics.GROUND_TRUTH, truth, qos.RELIABLE)
    loc.create_subscription(PoseWithCovarianceStamped, topics.POSE, poses, qos.RELIABLE)
    spin_until(executor, lambda: len(poses) > 0, 20.0, 'the first fused pose')
    first = len(poses)
    # 8 s of driving at 0.5 m/s after the first fix (pose rate follows odometry, 50 Hz).
    spin_until(executor, lambda: len(poses) >= first + 400, 40.0, '400 more poses')
    err = _errors(truth, poses, skip_s=1.0)
    assert len(err) > 200
    rmse = math.sqrt(np.mean(err[:, 0] ** 2))
    heading_rmse = math.sqrt(np.mean(err[:, 1] ** 2))
    assert rmse < 0.01, f'position RMSE {rmse * 100:.2f} cm'
    assert heading_rmse < math.radians(0.5), f'heading RMSE {math.degrees(heading_rmse):.3f} deg'
    assert loc.core.status == 'tracking'
    counts = loc.core.counters()
    assert counts['bearing']['accepted'] > 100 and counts['range_difference']['accepted'] > 20


def test_without_absolute_sensors_covariance_grows_and_diagnostics_say_so(ros_context, executor,
                                                                         make_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from interfaces_py.conversions import pose_with_covariance_msg

    loc = _start_default_system(make_node, {'use_beams': False, 'use_irlps': False,
                                            'diagnostics_period_s': 0.2})
    poses, diags = Collector(), Collector()
    loc.create_subscription(PoseWithCovarianceStamped, topics.POSE, poses, qos.RELIABLE)
    loc.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags, qos.RELIABLE)
    init_pub = loc.create_publisher(PoseWithCovarianceStamped, topics.INITIAL_POSE, qos.RELIABLE)
    x0, y0, yaw0 = load_scenario(SCENARIO).initial_pose
    spin_until(executor, lambda: init_pub.get_subscription_count() > 0, 10.0, 'the match')
    t_now = loc.get_clock().now().nanoseconds * 1e-9
    init_pub.publish(pose_with_covariance_msg(t_now, 'map', x0, y0, yaw0, np.diag([1e-6] * 3)))
    spin_until(executor, lambda: len(poses) >= 150, 20.0, '150 dead-reckoned poses')
    var = [pose_with_covariance_to_pose2d(m).cov[0, 0] for m in poses.messages]
    assert var[-1] > 5 * var[10] and var[-1] > var[len(var) // 2] > var[10]

    def says_dead_reckoning():
        for arr in diags.messages:
            for st in arr.status:
                if st.name.endswith('localization: pose') and 'covariance growing' in st.message:
                    return True
        return False
    spin_until(executor, says_dead_reckoning, 10.0, 'diagnostics reporting dead reckoning')
