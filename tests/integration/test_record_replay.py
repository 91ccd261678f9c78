"""Record -> read back with readers the project does not implement -> replay into a fresh
localization under simulated time. One short default run (the orchestrator with --record) is
shared by the read-back and the replay tests."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from helpers import Collector, params_from_file, spin_until

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
CONFIG = REPO / 'config'
# 6 s: the replay test scores the window where both localizations ran, from 1 s after the
# later first pose; the live one's comes ~2-2.5 s after the system is up (the decoder's stream,
# a first revolution closed by the next), so 5 s left it 1.1-1.5 s against the 1.5 s asked.
RUN_S = 6.0
INPUTS = ['/beams/beacons', '/beams/bearings', '/irlps/dpoa', '/odom', '/ground_truth/odom']


def _env():
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def _mcap_messages(directory: Path):
    """Every message of the recording's MCAP file, decoded by mcap-ros2-support from the schemas
    the file itself carries: [(channel topic, schema name, log time, decoded)], and the summary."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = directory.glob('*.mcap')
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        out = [(ch.topic, schema.name, msg.log_time, decoded)
               for schema, ch, msg, decoded in reader.iter_decoded_messages()]
    return header, summary, out


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory):
    """``beams-system run --record`` of the default system for RUN_S seconds."""
    tmp = tmp_path_factory.mktemp('recorded_run')
    rec, report = tmp / 'rec', tmp / 'report.json'
    result = subprocess.run([str(BIN / 'beams-system'), 'run', '--duration', str(RUN_S),
                             '--record', str(rec), '--report', str(report),
                             '--log-dir', str(tmp / 'log')],
                            env=_env(), capture_output=True, text=True, timeout=90)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    return rec, json.loads(report.read_text())


def test_recorder_records_a_running_graph_exactly(tmp_path, ros_context, executor):
    """The recorder against a graph it did not start: a map latched before it started (two
    publishers), a reliable stream, a best-effort one, topics not asked for. Read back with
    rosbags' reader and mcap's. (The ``beams-bag record`` process itself is the one the
    orchestrator runs in ``recorded_run``.)"""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from rosbags.rosbag2 import Reader
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    from beams_system.recorder import Recorder, system_topics
    from interfaces_py import qos

    node = rclpy.create_node('talker', context=ros_context)
    executor.add_node(node)
    maps = [node.create_publisher(PointCloud2, '/beams/beacons', qos.LATCHED) for _ in range(2)]
    for k, pub in enumerate(maps):
        cloud = PointCloud2()
        cloud.header.frame_id = 'map'
        cloud.width = k + 1
        pub.publish(cloud)
    odom_pub = node.create_publisher(Odometry, '/odom', QoSProfile(depth=200))
    dpoa_pub = node.create_publisher(PointCloud2, '/irlps/dpoa', qos_profile_sensor_data)
    other = node.create_publisher(String, '/not_recorded', 10)
    rec = tmp_path / 'rec'
    # subscribed before discovery as the orchestrator does (--system-topics): /irlps/dpoa first
    # reliable, re-subscribed best effort once its best-effort publisher is discovered
    recorder = Recorder(rec, ['/odom', 'beams/beacons', '/irlps/dpoa'], expected=system_topics(),
                        context=ros_context)
    executor.add_node(recorder)
    spin_until(executor, lambda: odom_pub.get_subscription_count() >= 1
               and dpoa_pub.get_subscription_count() >= 1
               and recorder.counts.get('/beams/beacons') == 2, 10.0,
               'the recorder to subscribe and get the latched maps')
    t_before = time.time_ns()
    sent = []
    for k in range(100):
        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec = 1_000 + k, 1_000 * k
        m.header.frame_id = 'odom'
        m.pose.pose.position.x = 0.01 * k
        odom_pub.publish(m)
        sent.append(_stamp_ns(m.header.stamp))
        if k < 20:
            dpoa_pub.publish(PointCloud2())
        other.publish(String(data='x'))
    assert odom_pub.wait_for_all_acked(Duration(seconds=10))
    spin_until(executor, lambda: recorder.counts['/odom'] == 100
               and recorder.counts['/irlps/dpoa'] >= 15, 10.0, 'the recorder to write them')
    t_after = time.time_ns()
    recorder.close()

    meta = yaml.safe_load((rec / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 8 and meta['storage_identifier'] == 'mcap'
    with Reader(rec) as reader:           # rosbags' reader: metadata.yaml and the MCAP index
        topics = {c.topic: c for c in reader.connections}
        assert set(topics) == {'/odom', '/beams/beacons', '/irlps/dpoa'}
        assert topics['/odom'].msgtype == 'nav_msgs/msg/Odometry'
        assert topics['/beams/beacons'].msgtype == 'sensor_msgs/msg/PointCloud2'
        assert topics['/odom'].msgcount == 100
        assert topics['/beams/beacons'].msgcount == 2
        assert topics['/beams/beacons'].ext.offered_qos_profiles[0].durability.name == \
            'TRANSIENT_LOCAL'
        assert topics['/irlps/dpoa'].ext.offered_qos_profiles[0].reliability.name == \
            'BEST_EFFORT'
        announced = node.get_publishers_info_by_topic('/odom')[0].topic_type_hash
        assert topics['/odom'].digest == str(announced)
    header, summary, msgs = _mcap_messages(rec)
    assert header.profile == 'ros2'
    assert {s.name for s in summary.schemas.values()} == {'nav_msgs/msg/Odometry',
                                                          'sensor_msgs/msg/PointCloud2'}
    odom = [m for m in msgs if m[0] == '/odom']
    assert [_stamp_ns(m[3].header.stamp) for m in odom] == sent
    assert [m[3].pose.pose.position.x for m in odom] == pytest.approx([0.01 * k
                                                                       for k in range(100)])
    assert all(t_before <= m[2] <= t_after for m in odom)
    assert sorted(m[3].width for m in msgs if m[0] == '/beams/beacons') == [1, 2]
    assert 15 <= sum(m[0] == '/irlps/dpoa' for m in msgs) <= 20    # best effort on loopback


EXPECTED_TYPES = {
    '/beams/beacons': 'sensor_msgs/msg/PointCloud2',
    '/beams/bearings': 'sensor_msgs/msg/PointCloud2',
    '/irlps/dpoa': 'sensor_msgs/msg/PointCloud2',
    '/irlps/coverage': 'nav_msgs/msg/OccupancyGrid',
    '/odom': 'nav_msgs/msg/Odometry',
    '/ground_truth/odom': 'nav_msgs/msg/Odometry',
    '/localization/pose': 'geometry_msgs/msg/PoseWithCovarianceStamped',
    '/localization/odometry': 'nav_msgs/msg/Odometry',
    '/beams/triangulated_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped',
    '/markers': 'visualization_msgs/msg/MarkerArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/rosout': 'rcl_interfaces/msg/Log',
}


def test_run_recording_holds_every_topic_of_the_run(recorded_run):
    rec, report = recorded_run
    assert report['ok'], report['problems']
    header, summary, msgs = _mcap_messages(rec)
    assert header.profile == 'ros2'
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    for topic, type_name in EXPECTED_TYPES.items():
        assert types.get(topic) == type_name, topic
    # every topic the run's graph had with a publisher, except the orchestrator's own monitor
    published = {t for t, s in report['topics_seen'].items() if s['publishers'] > 0}
    assert published - set(types) <= {'/parameter_events'}
    counts = {}
    for topic, _, _, _ in msgs:
        counts[topic] = counts.get(topic, 0) + 1
    assert counts == {t: n for t, n in ((ch.topic, summary.statistics.channel_message_counts
                                          .get(cid, 0)) for cid, ch in summary.channels.items())
                      if n}
    assert report['recording']['message_count'] == len(msgs)
    assert counts['/beams/beacons'] == 4 and counts['/irlps/coverage'] == 1
    # the recorder runs from before the first node to after the last: it has the poses the
    # orchestrator's monitor received (both reliable subscribers, subscribed from the start),
    # plus those published while the system stopped (the monitor no longer listens then), minus
    # at most the first ones its DDS participant took longer to match than the monitor's (seen
    # up to 0.7 s under load, ~70 poses/s)
    poses = report['robots']['/']['poses_received']
    assert poses - 105 <= counts['/localization/pose'] <= poses + 140
    # the odometry (50 Hz, best effort) with none lost: at least 45 Hz over the span of its stamps
    # (measured 50.1-50.2 Hz). The span itself depends on when robot_sim started within the run's
    # start-up and that the orchestrator stops every node at once: most of the run, not all.
    odom = sorted(_stamp_ns(d.header.stamp) for tp, _, _, d in msgs if tp == '/odom')
    span_s = (odom[-1] - odom[0]) * 1e-9
    print(f'\nodometry recorded: {len(odom)} over {span_s:.2f} s of stamps')
    assert span_s >= 0.6 * RUN_S and len(odom) >= 45 * span_s, (len(odom), span_s)
    # stamps: header stamps in time order, received (log time) within 0.5 s of them
    for topic in ('/odom', '/ground_truth/odom', '/localization/pose'):
        rows = [(_stamp_ns(d.header.stamp), t) for tp, _, t, d in msgs if tp == topic]
        stamps = [s for s, _ in rows]
        assert stamps == sorted(stamps), topic
        assert all(0 <= t - s < 500_000_000 for s, t in rows), topic


def test_replay_into_a_fresh_localization_scores_as_the_live_run(recorded_run, ros_context,
                                                                  executor, make_node):
    """``beams-bag play`` of the run's inputs (and ground truth) at four times real time into a
    new localization node with use_sim_time: it localizes as the live one did."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile

    from beams_system.evaluation import TrackEvaluator
    from beams_system.recording import read_recording, recording_info
    from interfaces_py import topics
    from interfaces_py.conversions import odometry_to_pose2d, pose_with_covariance_to_pose2d
    from localization.localization_node import LocalizationNode

    rec, report = recorded_run
    params = params_from_file(CONFIG / 'localization.yaml', '/**/localization')
    params.update(scenario_file=str(CONFIG / 'scenario_default.yaml'), use_sim_time=True)
    loc = make_node(LocalizationNode, **params)
    truth, poses = Collector(), Collector()
    deep = QoSProfile(depth=1000)       # the test must not be the one losing messages
    loc.create_subscription(Odometry, topics.GROUND_TRUTH, truth, deep)
    loc.create_subscription(PoseWithCovarianceStamped, topics.POSE, poses, deep)
    info = recording_info(rec)
    # from just before the first odometry (the start-up before it holds only latched maps,
    # delivered anyway), at four times real time
    first = next(read_recording(rec, ['/odom'])).stamp_ns
    start_s = max(0.0, (first - info.start_ns) * 1e-9 - 0.1)
    player = subprocess.Popen([str(BIN / 'beams-bag'), 'play', str(rec), '--rate', '4',
                               '--start', f'{start_s:.3f}', '--delay', '0.3',
                               '--wait-for-subscribers', '20',
                               '--topics'] + INPUTS + ['--json'], env=_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: player.poll() is not None, 60.0, 'the player to finish')
        # take what is still queued (the player waited for the acknowledgements)
        n_truth = info.topics['/ground_truth/odom'].count
        deadline = time.monotonic() + 3.0
        while len(truth) < n_truth and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
    finally:
        if player.poll() is None:
            player.kill()
        out, err = player.communicate(timeout=10)
    assert player.returncode == 0, err
    played = json.loads(out)
    assert played['published']['/odom'] == info.topics['/odom'].count
    assert loc.get_clock().ros_time_is_active
    # the node's clock is the recording's time line, not the wall clock
    assert info.start_ns <= loc.get_clock().now().nanoseconds <= info.end_ns + 1
    # Scored as the orchestrator scores (TrackEvaluator), over one stamp window for both: the
    # replayed poses against the replayed truth, the live poses (recorded) against the recorded
    # truth. The window starts 1 s after both localizations gave their first pose (the live run
    # is short: its localization converges ~1.5 s after the system is up, and stops first).
    live_poses = [m.message for m in read_recording(rec, ['/localization/pose'])]
    live_truth = [m.message for m in read_recording(rec, ['/ground_truth/odom'])]
    stamps = [[pose_with_covariance_to_pose2d(m).t for m in ms] for ms in (poses.messages,
                                                                         live_poses)]
    assert stamps[0], 'the replayed localization published no pose'
    t0 = max(ts[0] for ts in stamps) + 1.0
    t1 = min(ts[-1] for ts in stamps)

    def rmse(truth_msgs, pose_msgs) -> tuple[float, int]:
        ev = TrackEvaluator()
        for m in truth_msgs:
            p = odometry_to_pose2d(m)
            ev.add_truth(p.t, p.x, p.y, p.yaw)
        for m in pose_msgs:
            p = pose_with_covariance_to_pose2d(m)
            if t0 <= p.t <= t1:
                ev.add_estimate(p.t, p.x, p.y, p.yaw, p.cov, 0.0)
        s = ev.summary(t1 - t0)
        return s['position_rmse_m'], s['poses_scored']

    replay, n_replay = rmse(truth.messages, poses.messages)
    live, n_live = rmse(live_truth, live_poses)
    assert replay is not None and live is not None, (
        f'nothing to score in [{t0:.3f}, {t1:.3f}]: replay poses {stamps[0][0]:.3f}..'
        f'{stamps[0][-1]:.3f} ({len(stamps[0])}), live {stamps[1][0]:.3f}..{stamps[1][-1]:.3f} '
        f'({len(stamps[1])}), truth {len(truth)}, played {played}')
    print(f'\nreplay at rate 4: {n_replay} poses over {t1 - t0:.1f} s, RMSE {replay * 100:.3f} '
          f'cm; live: {n_live} poses, RMSE {live * 100:.3f} cm (live report: '
          f'{report["position_rmse_m"] * 100:.3f} cm)')
    # (at rate 4 on a loaded machine the node drops some best-effort odometry: fewer poses)
    assert t1 - t0 >= 1.5 and n_replay >= 0.6 * n_live
    assert replay < 0.01
    assert abs(replay - live) <= 0.2 * live


def test_offline_replay_of_the_recording_scores_as_the_live_report(recorded_run):
    """``beams-sim --replay``: the recording's inputs through the localization's own rules and
    filter without DDS, far faster than real time, scored against the recorded ground truth:
    within 10 % of the live localization's poses (recorded) over the same stamps."""
    from beams_system.replay import replay
    from beams_system.system_file import load_system

    rec, report = recorded_run
    out = replay(rec, load_system(CONFIG / 'system_default.yaml'))
    live = out['live']['position_rmse_m']
    print(f'\noffline replay: {out["duration_s"]:.1f} s in {out["wall_s"]:.2f} s '
          f'({out["speedup"]:.0f}x); RMSE {100 * out["fused"]["position_rmse_m"]:.3f} cm vs the '
          f'live poses {100 * live:.3f} cm over the same stamps {out["window_s"]} (the live '
          f'report, over its own window: {100 * report["position_rmse_m"]:.3f} cm); inputs '
          f'{out["messages_fused"]}')
    assert out['source'] == 'bearings' and out['messages_fused']['beacons'] >= 1
    assert out['messages_fused']['bearings'] > 20 and out['messages_fused']['dpoa'] > 20
    assert abs(out['fused']['position_rmse_m'] - live) <= 0.1 * live
    assert out['speedup'] > 5


def test_offline_replay_takes_parameter_overrides_and_refuses_bad_ones(recorded_run, capsys):
    from beams_system.sim_cli import main as sim_main

    rec, _ = recorded_run
    assert sim_main(['--replay', str(rec), '--json', '--param',
                     'localization.use_irlps=false']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['messages_fused']['dpoa'] == 0 and out['messages_fused']['bearings'] > 20
    assert sim_main(['--replay', str(rec), '--param', 'localization.turret_offset=[0.5, 0, 0]']) == 2
    assert 'contradicts the scenario' in capsys.readouterr().err
    assert sim_main(['--replay', str(rec.parent / 'nothing')]) == 2
