"""Reading recordings (beams_system.recording) and beams-bag's refusals, without DDS: the bags here
are written with rosbags' own writer and rclpy.serialization, as a recorder would."""

import json
from pathlib import Path

import pytest

from beams_system import bag_cli
from beams_system.recording import (RecordingError, read_recording, recording_info,
                                    select_topics)


def _odometry(t_ns: int, x: float):
    from nav_msgs.msg import Odometry

    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id = 'odom'
    m.child_frame_id = 'base_link'
    m.pose.pose.position.x = x
    m.pose.pose.orientation.w = 1.0
    return m


def _write_bag(path: Path, t0_ns: int = 1_700_000_000_000_000_000) -> dict:
    """A small bag: 50 odometry at 50 Hz, a latched PointCloud2 before them and one in the
    middle. Returns what was written per topic: [(log time, message)]."""
    from rclpy.serialization import serialize_message
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import PointCloud2

    inf = QosTime(9223372036, 854775807)

    def qos(durability):
        return Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, durability, inf, inf,
                   QosLiveliness.AUTOMATIC, inf, False)

    ts = get_typestore(Stores.ROS2_JAZZY)
    written = {'/odom': [], '/beams/beacons': []}
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        odom = w.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=ts,
                                offered_qos_profiles=[qos(QosDurability.VOLATILE)])
        beacons = w.add_connection('/beams/beacons', 'sensor_msgs/msg/PointCloud2', typestore=ts,
                                   offered_qos_profiles=[qos(QosDurability.TRANSIENT_LOCAL)])
        cloud = PointCloud2()
        cloud.header.frame_id = 'map'
        cloud.width = 7
        w.write(beacons, t0_ns, serialize_message(cloud))
        written['/beams/beacons'].append((t0_ns, cloud))
        for k in range(50):
            t = t0_ns + 1_000_000 + k * 20_000_000
            m = _odometry(t - 300_000, 0.01 * k)
            data = serialize_message(m)
            w.write(odom, t, data)
            written['/odom'].append((t, m))
            written.setdefault('/odom bytes', []).append(data)
            if k == 25:
                cloud2 = PointCloud2()
                cloud2.width = 8
                w.write(beacons, t, serialize_message(cloud2))
                written['/beams/beacons'].append((t, cloud2))
    return written


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / 'rec'
    return path, _write_bag(path)


def test_read_recording_gives_back_every_message_with_its_stamps_in_order(bag):
    path, written = bag
    got = list(read_recording(path))
    assert len(got) == 52
    assert [m.stamp_ns for m in got] == sorted(m.stamp_ns for m in got)
    odom = [m for m in got if m.topic == '/odom']
    assert [m.stamp_ns for m in odom] == [t for t, _ in written['/odom']]
    assert all(m.type == 'nav_msgs/msg/Odometry' for m in odom)
    for m, (_, sent) in zip(odom, written['/odom']):
        assert m.message == sent          # rclpy messages compare field by field
    assert [m.message.width for m in got if m.topic == '/beams/beacons'] == [7, 8]


def test_topic_and_time_selection_and_raw_bytes(bag):
    path, written = bag
    t_mid = written['/odom'][10][0]
    got = list(read_recording(path, topics=['odom'], start_ns=t_mid))
    assert len(got) == 40 and got[0].stamp_ns == t_mid
    raw = list(read_recording(path, topics=['/odom'], raw=True))
    # the very bytes written (a second serialisation of the message may differ in its CDR
    # alignment padding, which rclpy leaves uninitialised)
    assert raw[3].message == written['/odom bytes'][3]


def test_recording_info_counts_types_and_latched_topics(bag):
    path, written = bag
    info = recording_info(path)
    assert info.version == 8 and info.storage == 'mcap'
    assert info.message_count == 52
    assert info.topics['/odom'].count == 50 and info.topics['/beams/beacons'].count == 2
    assert info.topics['/beams/beacons'].latched and not info.topics['/odom'].latched
    assert info.start_ns == written['/beams/beacons'][0][0]
    assert info.end_ns == written['/odom'][-1][0]
    assert abs(info.duration_s - 0.981) < 1e-9
    assert json.loads(json.dumps(info.as_dict()))['topics']['/odom']['count'] == 50


def test_not_a_recording_is_refused_naming_the_path(tmp_path, bag):
    path, _ = bag
    with pytest.raises(RecordingError, match='no such recording'):
        recording_info(tmp_path / 'nowhere')
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(RecordingError, match=r'empty: not a rosbag2 recording: no metadata.yaml'):
        recording_info(empty)
    mcap = next(path.glob('*.mcap'))
    with pytest.raises(RecordingError, match='is a file.*rosbag2 directory around it'):
        recording_info(mcap)
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 8}\n')
    with pytest.raises(RecordingError, match='broken: unreadable rosbag2 recording'):
        recording_info(broken)
    with pytest.raises(RecordingError, match=r'no topic /nope in the recording \(it holds '
                                             r'/beams/beacons, /odom\)'):
        select_topics(recording_info(path), ['/nope'])


def test_beams_bag_refuses_bad_input_with_exit_2(tmp_path, bag, capsys):
    path, _ = bag
    assert bag_cli.main(['play', str(tmp_path)]) == 2
    assert f'beams-bag play: {tmp_path}: not a rosbag2 recording: no metadata.yaml' in \
        capsys.readouterr().err
    assert bag_cli.main(['play', str(path), '--rate', '0']) == 2
    assert '--rate 0: must be > 0' in capsys.readouterr().err
    assert bag_cli.main(['play', str(path), '--start', '5']) == 2
    assert '--start 5: beyond the end' in capsys.readouterr().err
    assert bag_cli.main(['play', str(path), '--topics', '/tf']) == 2
    assert 'no topic /tf in the recording' in capsys.readouterr().err
    assert bag_cli.main(['record', str(path)]) == 2
    assert 'exists already; a recording is never overwritten' in capsys.readouterr().err


def test_beams_bag_info(bag, capsys):
    path, _ = bag
    assert bag_cli.main(['info', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'mcap (rosbag2 version 8)' in out and 'messages:    52' in out
    assert '/beams/beacons' in out and '(latched)' in out
    assert bag_cli.main(['info', str(path), '--json']) == 0
    assert json.loads(capsys.readouterr().out)['topics']['/odom']['type'] == \
        'nav_msgs/msg/Odometry'


def test_use_sim_time_and_record_options_of_the_orchestrator(tmp_path, capsys):
    from beams_system import cli
    from beams_system.system_file import load_system, recorder_spec, with_sim_time

    repo = Path(__file__).resolve().parents[2]
    spec = with_sim_time(load_system(repo / 'config' / 'system_default.yaml'))
    assert len(spec.nodes) == 9
    assert all('use_sim_time:=true' in n.argv() for n in spec.nodes)
    rec = recorder_spec(tmp_path / 'rec', use_sim_time=True)
    argv = rec.argv()
    assert argv[0].endswith('beams-bag') and argv[1:4] == ['record', str(tmp_path / 'rec'),
                                                            '--system-topics']
    assert argv[4] == '/'
    assert '__node:=beams_bag_recorder' in argv and 'use_sim_time:=true' in argv
    assert rec.restart.policy == 'never'
    assert cli.main(['check', '--use-sim-time']) == 0
    assert capsys.readouterr().out.count('use_sim_time:=true') == 9
    (tmp_path / 'taken').mkdir()
    assert cli.main(['run', '--record', str(tmp_path / 'taken'), '--duration', '1']) == 2
    err = capsys.readouterr().err
    assert f'--record {tmp_path / "taken"}: exists already' in err and 'nothing was started' in err
