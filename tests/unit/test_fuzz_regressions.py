"""Issue 15: each defect the fuzzer found, as its own test on the real node callback (the property
tests in test_fuzz_callbacks.py and test_fuzz_numerics.py found them; these keep them fixed by
name). numpy overflow warnings fail: several were overflows, not exceptions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from nav_msgs.msg import Odometry

from beams_beacons.codes import beams_code, code_to_bits
from helpers import params_from_file
from interfaces_py import frames, layouts
from interfaces_py.conversions import fill_pose, pose_with_covariance_msg, seconds_to_stamp
from interfaces_py.pointcloud import pack

pytestmark = pytest.mark.filterwarnings('error::RuntimeWarning')
CONFIG = Path(__file__).resolve().parents[2] / 'config'
SCENARIO = CONFIG / 'scenario_default.yaml'


def _now(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def _beacon(bid: int, x: float, y: float, code_bits: int, code_length: int) -> np.ndarray:
    rec = layouts.BEACONS.empty(1)
    rec[0] = (x, y, 0.35, bid, code_bits, code_length, 30.8e-6, 0.04, 0.0, 0.0)
    return rec


def _localization(make_node, **extra):
    p = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
    p.update(extra)
    return make_node(__import__('localization.localization_node',
                                fromlist=['LocalizationNode']).LocalizationNode, **p)


def test_turret_survives_a_beacon_whose_code_never_emits(make_node):
    """Was: code_bits 0 ('000') stored the emitter, then bearing_variance raised ValueError in the
    callback (node exit 1) and every later revolution raised in the timer."""
    from beams_sensor.sensor_node import TurretSensorNode

    turret = make_node(TurretSensorNode, seed=1)
    msg = pack(layouts.BEACONS, _beacon(9, 1.0, 1.0, 0, 3), stamp=seconds_to_stamp(_now(turret)),
               frame_id=frames.MAP)
    turret._on_beacons(msg)
    assert turret.drops['beacons'].by_reason == {'invalid_record': 1} and turret.beacons == {}
    assert turret.drops.total == 1
    turret._simulate()


def test_dpoa_positions_beyond_the_map_are_refused_without_overflow(make_node):
    """Was: without a receiver layout, receivers at 1e300 m reached the EKF: its norms overflowed."""
    loc = _localization(make_node)
    assert loc.receiver_layout is None
    rec = layouts.DPOA.empty(3)
    for k in range(3):
        rec[k] = (1e300, 0.0, 3.0, k + 1, 5, 1.5, 1.0, 3.0, 0.0, 0.1, 60.0, 2e-6, 1e-6, 0.0)
    loc._on_dpoa(pack(layouts.DPOA, rec, stamp=seconds_to_stamp(_now(loc)), frame_id=frames.MAP))
    assert loc.drops['dpoa'].by_reason == {'invalid_record': 3}


def test_dpoa_time_offsets_are_checked_before_their_mean(make_node):
    """Was: the batch instant was t0 + mean(time); two offsets of 1e308 overflowed to inf."""
    loc = _localization(make_node, scenario_file=str(SCENARIO))
    from interfaces_py.scenario import load_scenario

    rx = {r.id: (r.x, r.y, r.z) for r in load_scenario(SCENARIO).receivers}
    rec = layouts.DPOA.empty(2)
    for k, rid in enumerate((1, 2)):
        rec[k] = (*rx[rid], rid, 5, *rx[5], 0.0, 0.1, 60.0, 2e-6, 1e-6, 1e308)
    loc._on_dpoa(pack(layouts.DPOA, rec, stamp=seconds_to_stamp(_now(loc)), frame_id=frames.MAP))
    assert loc.drops['dpoa'].by_reason == {'invalid_record': 2}


def _bearings(loc, variance: float, status: int = layouts.STATUS_OK):
    rec = layouts.BEARINGS.empty(3)
    for k in range(3):
        b = 0.5 + k
        rec[k] = (math.cos(b), math.sin(b), 0.0, k + 1, b, 0.05, 100.0, 200.0, variance, status,
                  0.01)
    return pack(layouts.BEARINGS, rec, stamp=seconds_to_stamp(_now(loc)), frame_id=frames.TURRET)


def test_a_subnormal_bearing_variance_is_refused(make_node):
    """Was: accepted (> 0); its weight 1/variance overflowed the bearing least squares."""
    loc = _localization(make_node)
    loc.core.set_beacon_map({1: (0.0, 0.0), 2: (3.0, 0.0), 3: (3.0, 2.0)})
    loc._on_bearings(_bearings(loc, 1e-300))
    assert loc.drops['bearings'].by_reason == {'invalid_record': 3}


def test_an_unknown_detection_status_is_counted(make_node):
    """Was: a status other than 0/1/2 was skipped without a count."""
    loc = _localization(make_node)
    loc._on_bearings(_bearings(loc, 1e-6, status=7))
    assert loc.drops['bearings'].by_reason == {'invalid_record': 3}


def test_a_negative_initialpose_stamp_is_stale_not_now(make_node):
    """Was: any stamp <= 0 meant "now"; only an unset (0) stamp does."""
    loc = _localization(make_node)
    cov = np.diag([1e-4, 1e-4, 1e-3])
    loc._on_initial_pose(pose_with_covariance_msg(-1.0, frames.MAP, 1.0, 1.0, 0.0, cov))
    assert loc.drops['initialpose'].by_reason == {'stale_stamp': 1}
    assert not loc.core.initialised
    loc._on_initial_pose(pose_with_covariance_msg(0.0, frames.MAP, 1.0, 1.0, 0.0, cov))
    assert loc.core.initialised


def test_a_corrupted_record_with_its_id_does_not_stop_a_running_beacon(make_node):
    """Was: any finite record with the beacon's id and an older stamp made it raise ConfigError
    ("started first; refusing to run", exit 2), even with an impossible code."""
    from beams_beacons.beacon_node import BeaconNode

    beacon = make_node(BeaconNode, id=1, code_index=1, startup_check_s=0.0)
    assert beacon.published
    bits, n = code_to_bits(beams_code(1, 5))
    for bad in (_beacon(1, 2.0, 2.0, bits, 0), _beacon(1, 2.0, 2.0, 0, n)):
        beacon._on_beacons(pack(layouts.BEACONS, bad, stamp=seconds_to_stamp(1.0),
                                frame_id=frames.MAP))
    assert beacon.drops['beacons'].by_reason == {'invalid_record': 2}
    # a valid one is another beacon, started first: that still makes this one give way
    from interfaces_py.errors import ConfigError
    with pytest.raises(ConfigError, match='started first'):
        beacon._on_beacons(pack(layouts.BEACONS, _beacon(1, 2.0, 2.0, bits, n),
                                stamp=seconds_to_stamp(1.0), frame_id=frames.MAP))


def test_the_monitor_scores_only_the_simulators_truth(ros_context):
    """Was: any ground truth that converted was truth, in any frame and at any stamp, so one
    fuzzed message corrupted the run report's RMSE."""
    from beams_system.monitor import SystemMonitor

    mon = SystemMonitor(context=ros_context)
    try:
        now = _now(mon)

        def gt(t, frame=frames.MAP):
            m = Odometry()
            m.header.stamp, m.header.frame_id = seconds_to_stamp(t), frame
            fill_pose(m.pose.pose, 1.0, 1.0, 0.0)
            return m

        for m in (gt(now), gt(now - 1.0), gt(now + 60.0), gt(now + 0.1, frames.ODOM),
                  gt(now + 0.02)):
            mon._truth('/', m)
        assert [t for t, *_ in mon.tracks['/'].truth] == pytest.approx([now, now + 0.02])
        assert mon.malformed == 3
    finally:
        mon.destroy_node()


def test_robot_sim_refuses_a_teleport_outside_map(make_node):
    from robot_sim.robot_sim_node import RobotSimNode

    sim = make_node(RobotSimNode, scenario_file=str(SCENARIO), seed=1)
    before = sim.base.state
    sim._teleport(pose_with_covariance_msg(0.0, frames.ODOM, 2.0, 1.0, 0.0, np.eye(3) * 1e-4))
    assert sim.base.state == before and sim.drops['teleport'].by_reason == {'wrong_frame': 1}
