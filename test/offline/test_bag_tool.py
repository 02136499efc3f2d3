"""stabilize_bag on bags written here with rosbags: ROS 2 (sqlite3, mcap) and ROS 1."""

import json
import os
import signal
import subprocess
import sys
import time

from bagtools import image_msg, read_topics, ROS2, TOPIC, write_ros2_bag
import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import get_typestore, Stores
from stabilizer_ros.bridge import conversions
from stabilizer_ros.cli import ToolError
from stabilizer_ros.core import Motion, Stabilizer, StabilizerConfig
from stabilizer_ros.evaluation.synthetic import FreezeBurst, ShakySequence
from stabilizer_ros.offline import stabilize_bag as bag_tool

ROS1 = get_typestore(Stores.ROS1_NOETIC)
FRAMES = 40


@pytest.fixture(scope='module')
def sequence():
    """Give a short shaky sequence with a freeze burst."""
    return ShakySequence(320, 240, FRAMES, seed=8,
                         bursts=[FreezeBurst(15, 4, Motion(ty=-0.14 * 240))])


def stamps(messages) -> list:
    """Return the header stamps of (time, message) pairs."""
    return [conversions.stamp_seconds(msg.header.stamp) for _, msg in messages]


@pytest.mark.slow
@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_round_trip_keeps_every_topic_and_adds_the_outputs(tmp_path, sequence, storage):
    """One stabilized frame per input with its stamp and bag time; other topics unchanged."""
    write_ros2_bag(tmp_path / 'in', sequence, storage)
    report = bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'out', storage=storage)
    source, result = read_topics(tmp_path / 'in'), read_topics(tmp_path / 'out')
    assert [m.data for _, m in result['/chatter']] == [m.data for _, m in source['/chatter']]
    assert len(result[TOPIC]) == FRAMES
    outputs = bag_tool.output_topics(TOPIC)
    assert outputs['image'] == '/cam/stabilized/image_raw'
    assert outputs['freeze'] == '/cam/stabilizer/freeze'
    for name in outputs.values():
        assert stamps(result[name]) == pytest.approx(list(sequence.stamps), abs=1e-9)
        assert [t for t, _ in result[name]] == [t for t, _ in source[TOPIC]]
    stabilizer = Stabilizer(StabilizerConfig())
    expected = [o for image, stamp in sequence for o in stabilizer.push(image, stamp)]
    expected += stabilizer.flush()
    for (_, msg), core in zip(result[outputs['image']], expected):
        assert np.array_equal(np.asarray(msg.data).reshape(240, 320, 3), core.image)
    frozen = {item['index']: item['reason'] for item in report['frozen']}
    assert frozen == sequence.expected_freezes
    freeze_levels = [msg.status[0].level for _, msg in result[outputs['freeze']]]
    assert freeze_levels.count(1) == len(sequence.expected_freezes)
    assert report['itf_after'] > report['itf_before']


@pytest.mark.slow
def test_camera_info_is_stabilized_with_each_frame(tmp_path, sequence):
    """With the camera's camera_info in the bag, each frame gets one with P' = A·P."""
    k = np.array([[280.0, 0.0, 160.0], [0.0, 280.0, 120.0], [0.0, 0.0, 1.0]])
    write_ros2_bag(tmp_path / 'in', sequence, camera_k=k)
    report = bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'out')
    assert report['output_topics']['camera_info'] == '/cam/stabilized/camera_info'
    assert report['camera_info_mismatched'] == 0
    result = read_topics(tmp_path / 'out')
    infos = result['/cam/stabilized/camera_info']
    assert stamps(infos) == pytest.approx(list(sequence.stamps), abs=1e-9)
    stabilizer = Stabilizer(StabilizerConfig())
    expected = [o for image, stamp in sequence for o in stabilizer.push(image, stamp)]
    expected += stabilizer.flush()
    p = np.hstack((k, np.zeros((3, 1))))
    for (_, info), core in zip(infos, expected):
        warp = np.vstack((core.warp, [0.0, 0.0, 1.0]))
        assert np.abs(info.p.reshape(3, 4) - warp @ p).max() < 1e-9
    assert 'camera_info' not in bag_tool.output_topics(TOPIC)


def test_ros1_bag_and_compressed_images(tmp_path, sequence):
    """A ROS 1 bag of CompressedImage is converted, decoded, stabilized and copied."""
    path = tmp_path / 'flight.bag'
    with Writer1(path) as writer:
        images = writer.add_connection(TOPIC + '/compressed', 'sensor_msgs/msg/CompressedImage',
                                       typestore=ROS1)
        chatter = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=ROS1)
        for index, (image, stamp) in enumerate(sequence):
            log_time = round(stamp * 1e9) + 1
            writer.write(images, log_time, ROS1.serialize_ros1(
                image_msg(ROS1, image, stamp, compressed=True),
                'sensor_msgs/msg/CompressedImage'))
            writer.write(chatter, log_time, ROS1.serialize_ros1(
                ROS1.types['std_msgs/msg/String'](data=f'hi {index}'), 'std_msgs/msg/String'))
    report = bag_tool.stabilize_bag(path, tmp_path / 'out')
    result = read_topics(tmp_path / 'out')
    assert report['topic'] == TOPIC + '/compressed'
    assert len(result['/chatter']) == FRAMES
    stabilized = result['/cam/stabilized/image_raw']
    assert len(stabilized) == FRAMES and stabilized[0][1].encoding == 'bgr8'
    assert stamps(stabilized) == pytest.approx(list(sequence.stamps), abs=1e-6)


@pytest.mark.slow
def test_corrupt_messages_are_skipped_and_counted(tmp_path, sequence):
    """Truncated messages are reported and skipped; every good frame still comes out."""
    write_ros2_bag(tmp_path / 'in', sequence, corrupt=(5, 30))
    report = bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'out')
    assert report['rejected'] == {'corrupt_message': 2}
    assert report['frames'] == FRAMES - 2
    result = read_topics(tmp_path / 'out')
    assert len(result[TOPIC]) == FRAMES
    good = [s for i, s in enumerate(sequence.stamps) if i not in (5, 30)]
    assert stamps(result['/cam/stabilized/image_raw']) == pytest.approx(good, abs=1e-9)


def test_bad_choices_are_clear_errors(tmp_path, sequence):
    """Missing input, missing topic, a non-image topic, two image topics, existing output."""
    write_ros2_bag(tmp_path / 'in', list(sequence)[:3])
    with pytest.raises(ToolError, match='no such file'):
        bag_tool.stabilize_bag(tmp_path / 'nothing', tmp_path / 'out')
    with pytest.raises(ToolError, match=r'not in the bag.*/cam/image_raw \(Image\)'):
        bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'out', topic='/missing')
    with pytest.raises(ToolError, match='std_msgs/msg/String, not sensor_msgs'):
        bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'out', topic='/chatter')
    (tmp_path / 'taken').mkdir()
    with pytest.raises(ToolError, match='--overwrite'):
        bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'taken')
    bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'taken', overwrite=True)
    assert len(read_topics(tmp_path / 'taken')['/cam/stabilized/image_raw']) == 3
    with Writer(tmp_path / 'two', version=9) as writer:
        for topic in ('/a/image_raw', '/b/image_raw'):
            writer.add_connection(topic, 'sensor_msgs/msg/Image', typestore=ROS2)
    with pytest.raises(ToolError, match='2 image topics.*/a/image_raw.*/b/image_raw'):
        bag_tool.stabilize_bag(tmp_path / 'two', tmp_path / 'out2')


@pytest.mark.slow
def test_command_line_writes_report_plot_and_video(tmp_path, sequence):
    """The command writes the JSON report with its stable keys, the plot and the video."""
    write_ros2_bag(tmp_path / 'in', sequence)
    code = bag_tool.main([str(tmp_path / 'in'), str(tmp_path / 'out'), '--topic', TOPIC,
                          '--report', str(tmp_path / 'r.json'), '--plot',
                          str(tmp_path / 'p.png'), '--video', str(tmp_path / 'v.mkv')])
    assert code == 0
    report = json.loads((tmp_path / 'r.json').read_text())
    for key in ('frames', 'itf_before', 'itf_after', 'estimated_attenuation', 'fps', 'frozen',
                'per_frame'):
        assert key in report
    assert report['frames'] == FRAMES and len(report['per_frame']) == FRAMES
    assert set(report['frozen'][0]) == {'index', 'stamp', 'reason'}
    assert cv2.imread(str(tmp_path / 'p.png')) is not None
    video = cv2.VideoCapture(str(tmp_path / 'v.mkv'))
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == FRAMES
    assert video.get(cv2.CAP_PROP_FRAME_WIDTH) == 640
    assert bag_tool.main([str(tmp_path / 'in'), str(tmp_path / 'out')]) == 1


@pytest.mark.slow
def test_interrupted_run_leaves_a_valid_bag(tmp_path):
    """SIGINT mid-run exits 130 and leaves a closed bag holding the frames done."""
    long = ShakySequence(320, 240, 600, seed=2)
    write_ros2_bag(tmp_path / 'in', long)
    process = subprocess.Popen([sys.executable, '-m', 'stabilizer_ros.offline.stabilize_bag',
                                str(tmp_path / 'in'), str(tmp_path / 'out')],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=dict(os.environ, PYTHONUNBUFFERED='1'))
    started = tmp_path / 'out' / 'out.db3'
    while not started.exists() and process.poll() is None:
        time.sleep(0.01)
    time.sleep(0.7)
    os.kill(process.pid, signal.SIGINT)
    assert process.wait(timeout=60) == 130, process.stdout.read()
    with Reader(tmp_path / 'out') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert 0 < counts['/cam/stabilized/image_raw'] < 600
    assert counts['/cam/stabilized/image_raw'] == counts['/cam/stabilizer/freeze']
    assert len(read_topics(tmp_path / 'out')['/cam/stabilized/image_raw']) == \
        counts['/cam/stabilized/image_raw']
