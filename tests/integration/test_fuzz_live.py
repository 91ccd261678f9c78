"""Issue 15, live: the default system (``beams-system run``, every node its own process) while a
fuzzer publishes malformed messages on every input topic for 20 s.

The fuzzer is ``beams_system.fuzz.Fuzzer`` (``beams-fuzz`` by hand) on a node of this test
process: ~45 defective messages per second, round robin over /odom, /ground_truth/odom,
/initialpose, /ground_truth/teleport, /beams/bearings, /irlps/dpoa, /beams/beacons; seeded, a
fresh seed each run (printed; ``BEAMS_FUZZ_SEED`` replays one). Every message carries at least one
defect that each node subscribing to its topic must refuse.

Asserted: no node exits or restarts, no internal error in any node; no gap over 0.5 s between
consecutive poses (stamps seen by this test, and receive times in the orchestrator's report);
position RMSE <= 1 cm over the fuzzing (poses vs the simulator's truth, here and in the report);
and /diagnostics counts the drops: every initial pose, teleport request and ground-truth message
sent (reliable topics) is counted exactly once by each node reading it, every beacons message at
least once by the localization and the turret sensor; and every message the localization received
and did not use (``<input>.received`` - ``<input>.used``) is counted under a drop reason, exactly
once for a pose message, at least once (per record) for a batch. Best-effort samples (odometry,
bearings, DPOA) may be lost by DDS under load; at least half must arrive. Figures printed with
``pytest -s`` (and written to ``$BEAMS_FUZZ_JSON`` when set).
"""

from __future__ import annotations

import json
import os
import signal
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from beams_system.fuzz import Fuzzer, targets_from_scenario
from helpers import Run, spin_until
from interfaces_py import frames, qos, topics
from interfaces_py.conversions import (odometry_to_pose2d, pose_with_covariance_to_pose2d,
                                       stamp_to_seconds)
from interfaces_py.errors import LayoutError

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / 'config' / 'scenario_default.yaml'
FUZZ_S = 20.0
RATE_HZ = 45.0
SETTLE_S = 1.0          # tracking before the fuzzing starts
MAX_GAP_S = 0.5
MAX_RMSE_M = 0.01
MIN_DELIVERED = 0.5         # share of the fuzzed best-effort samples that must arrive
DIAG = {'localization': '/localization: pose', 'turret': 'turret_sensor_node: BeAMS turret',
        'turret_simulator': 'turret_simulator: BeAMS turret simulator',
        'receivers': 'irlps_receivers: cell', 'robot_sim': 'robot_sim: robot base',
        **{f'beacon_{i}': f'beacon_{i}: beacon' for i in (1, 2, 3, 4)}}


class Listener:
    """Poses, the simulator's truth (fuzzed ground truth filtered out as the monitor does) and
    the latest /diagnostics status of each node with its arrival time."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.poses: list[tuple[float, float, float]] = []      # stamp, x, y
        self.truth: list[tuple[float, float, float]] = []
        self.diag: dict[str, tuple[float, int, dict[str, str]]] = {}
        self.diag_stamps: dict[str, list[float]] = {}
        # A deep reader history: this process also builds and publishes the fuzzed messages and
        # shares two cores with the system's nine processes; with qos.RELIABLE's depth of 10 a
        # pause of ~0.2 s in this executor let DDS overwrite poses (and truth) it had received
        # but this test had not taken yet, which showed up here as a pose gap the localization
        # never had. With every delivered pose kept, a gap in the stamps is the localization's.
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
        node.create_subscription(PoseWithCovarianceStamped, topics.POSE, self._pose, deep)
        node.create_subscription(Odometry, topics.GROUND_TRUTH, self._truth, deep)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._diag, qos.RELIABLE)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _pose(self, msg) -> None:
        p = pose_with_covariance_to_pose2d(msg)
        self.poses.append((p.t, p.x, p.y))

    def _truth(self, msg) -> None:
        try:
            p = odometry_to_pose2d(msg)
        except LayoutError:
            return
        if msg.header.frame_id == frames.MAP and p.t <= self.now() + 0.5 and \
                (not self.truth or p.t > self.truth[-1][0]):
            self.truth.append((p.t, p.x, p.y))

    def _diag(self, msg) -> None:
        for st in msg.status:
            self.diag_stamps.setdefault(st.name, []).append(stamp_to_seconds(msg.header.stamp))
            self.diag[st.name] = (stamp_to_seconds(msg.header.stamp), st.level[0],
                                  {kv.key: kv.value for kv in st.values})

    def values(self, node: str) -> dict[str, str]:
        return self.diag[DIAG[node]][2]

    def fresh(self, after: float, times: int = 1) -> bool:
        """Every node published diagnostics stamped after ``after`` (``times`` times)."""
        return all(sum(t > after for t in self.diag_stamps.get(name, ())) >= times
                   for name in DIAG.values())


def _drops(values: dict[str, str]) -> dict[str, int]:
    return {k: int(v) for k, v in values.items() if 'dropped.' in k}


def _delta(after: dict[str, str], before: dict[str, str], key: str) -> int:
    return int(after.get(key, 0)) - int(before.get(key, 0))


def test_fuzzing_every_input_kills_no_node_and_every_drop_is_counted(tmp_path, ros_context,
                                                                      executor):
    seed = int(os.environ.get('BEAMS_FUZZ_SEED') or int.from_bytes(os.urandom(4), 'little'))
    print(f'\nfuzz seed {seed} (BEAMS_FUZZ_SEED={seed} replays it)')
    node = Node('fuzz_live', context=ros_context)
    executor.add_node(node)
    ls = Listener(node)
    fuzzer = Fuzzer(node, targets_from_scenario(str(SCENARIO), ls.now), seed, RATE_HZ)
    # stopped by SIGINT once the figures are in (a clean stop: exit code 0); the duration is a bound
    run = Run(tmp_path, '--duration', str(SETTLE_S + FUZZ_S + 40.0))
    run.wait_for('system up', 60)
    spin_until(executor, lambda: len(ls.poses) > 50 and fuzzer.matched(), 30.0,
               'poses and every fuzzed topic matched')
    t_up = ls.now()
    spin_until(executor, lambda: ls.now() > t_up + SETTLE_S and ls.fresh(t_up), 10.0,
               'settled, and diagnostics from every node')
    before = {n: dict(ls.values(n)) for n in DIAG}

    fuzzer.running = True
    t0 = ls.now()
    spin_until(executor, lambda: ls.now() >= t0 + FUZZ_S, FUZZ_S + 10.0, 'the fuzzing')
    fuzzer.stop()
    t1 = ls.now()
    # The counts are read once every node has taken every fuzzed message: each reliable reader
    # acknowledged them all (a best-effort one has a sample or lost it), and each node published
    # its diagnostics twice since -- the first may come from a timer that ran just before a
    # queued message's callback in the same executor round, by the second that callback has
    # run. (A fixed margin of 0.5 s after the fuzzing read a starved node's counts too early.)
    spin_until(executor, lambda: all(p.wait_for_all_acked(Duration(seconds=0))
                                     for p in fuzzer.pubs.values()), 10.0,
               'every fuzzed message acknowledged by the reliable readers')
    t_acked = ls.now()
    spin_until(executor, lambda: ls.fresh(t_acked, times=2), 10.0,
               'diagnostics after the fuzzing')
    after = {n: dict(ls.values(n)) for n in DIAG}
    run.proc.send_signal(signal.SIGINT)
    out = run.finish()
    report = json.loads(run.report.read_text())
    sent = fuzzer.sent

    # -- no node died, nothing was contained as an internal error ----------------------------
    assert run.proc.returncode == 0, out[-4000:]
    for name, rec in report['nodes'].items():
        assert rec['restarts'] == 0 and rec['exit_code'] == 0, (name, rec)
    for n in DIAG:
        assert int(after[n].get('internal_error', 0)) == 0, (n, after[n])

    # -- the pose went on, as good as without the fuzzer ---------------------------------------
    poses = np.array([p for p in ls.poses if t0 <= p[0] <= t1])
    stamps = np.array([p[0] for p in ls.poses if t0 - 1.0 <= p[0] <= t1 + 1.0])
    max_gap = float(np.max(np.diff(stamps)))
    tr = np.array(ls.truth)
    err = np.hypot(poses[:, 1] - np.interp(poses[:, 0], tr[:, 0], tr[:, 1]),
                   poses[:, 2] - np.interp(poses[:, 0], tr[:, 0], tr[:, 2]))
    rmse = float(np.sqrt(np.mean(err ** 2)))
    robot = report['robots']['/']
    assert len(poses) > 50 * FUZZ_S
    assert max_gap <= MAX_GAP_S, max_gap
    assert robot['max_pose_gap_s'] <= MAX_GAP_S, robot
    assert rmse <= MAX_RMSE_M, rmse
    assert robot['position_rmse_m'] <= MAX_RMSE_M, robot

    # -- /diagnostics counted the drops ----------------------------------------------------------
    L, T, R, S = (after[n] for n in ('localization', 'turret', 'receivers', 'robot_sim'))
    Lb, Tb, Rb, Sb = (before[n] for n in ('localization', 'turret', 'receivers', 'robot_sim'))
    assert _delta(L, Lb, 'initialpose.dropped_total') == sent[topics.INITIAL_POSE]
    assert _delta(L, Lb, 'initialpose.accepted') == 0
    assert _delta(S, Sb, 'teleport.dropped_total') == sent['ground_truth/teleport']
    assert _delta(R, Rb, 'ground_truth.dropped_total') == sent[topics.GROUND_TRUTH]
    # the ground truth feeds the turret simulator; the beacon map both turret nodes
    TS, TSb = after['turret_simulator'], before['turret_simulator']

    def drops_since(now, then, prefix):
        return sum(v for k, v in _drops(now).items() if k.startswith(prefix)) - \
            sum(v for k, v in _drops(then).items() if k.startswith(prefix))
    assert drops_since(TS, TSb, 'ground_truth.dropped.') == sent[topics.GROUND_TRUTH]
    assert drops_since(T, Tb, 'beacons.dropped.') >= sent[topics.BEACONS]
    assert drops_since(TS, TSb, 'beacons.dropped.') >= sent[topics.BEACONS]
    assert _delta(L, Lb, 'beacons.dropped_total') >= sent[topics.BEACONS]
    assert L['beacons_known'] == '4' and T['beacons_known'] == '4' and TS['beacons_known'] == '4'
    # every message the localization received and did not use was counted (per record for a
    # batch, once for a pose message); most fuzzed ones arrived (best effort may lose a sample
    # under load: the check is not vacuous)
    for source, topic in (('odom', topics.ODOM), ('bearings', topics.BEARINGS),
                          ('dpoa', topics.DPOA), ('beacons', topics.BEACONS),
                          ('initialpose', topics.INITIAL_POSE)):
        unused = _delta(L, Lb, f'{source}.received') - _delta(L, Lb, f'{source}.used')
        counted = _delta(L, Lb, f'{source}.dropped_total')
        if source in ('odom', 'initialpose'):
            assert counted == unused, (source, counted, unused)
        else:
            assert counted >= unused, (source, counted, unused)
        assert MIN_DELIVERED * sent[topic] <= unused <= sent[topic], (source, unused, sent)

    dropped = {n: Counter({k: v - _drops(before[n]).get(k, 0) for k, v in _drops(after[n]).items()
                           if v - _drops(before[n]).get(k, 0)}) for n in DIAG}
    figures = {'seed': seed, 'duration_s': round(t1 - t0, 1), 'sent': dict(sorted(sent.items())),
               'sent_total': sum(sent.values()), 'defects': dict(sorted(fuzzer.defects.items())),
               'dropped': {n: dict(sorted(c.items())) for n, c in dropped.items() if c},
               'restarts': sum(r['restarts'] for r in report['nodes'].values()),
               'internal_errors': 0, 'max_pose_gap_s': round(max_gap, 3),
               'report_max_pose_gap_s': round(robot['max_pose_gap_s'], 3),
               'position_rmse_m': rmse, 'report_position_rmse_m': robot['position_rmse_m'],
               'max_error_m': float(err.max()), 'poses': int(len(poses))}
    print('fuzz figures:', json.dumps(figures, indent=1))
    if os.environ.get('BEAMS_FUZZ_JSON'):
        Path(os.environ['BEAMS_FUZZ_JSON']).write_text(json.dumps(figures, indent=1))
