"""Real footage and real ROS 1 bags from ../shared/data, through both offline tools."""

import io
from pathlib import Path

from bagtools import write_ros2_bag
import cv2
import pytest
from rosbags.rosbag2 import Reader
from stabilizer_ros.offline import stabilize_bag as bag_tool
from stabilizer_ros.offline import stabilize_video as video_tool

DATA = Path(__file__).resolve().parents[3] / 'shared' / 'data'
pytestmark = [pytest.mark.skipif(not DATA.is_dir(), reason=f'no shared data folder at {DATA} '
                                 '(it is not part of the package)'),
              pytest.mark.slow]
QUIET = io.StringIO()


def stabilize(name: str, tmp_path: Path) -> dict:
    """Run stabilize_video on one clip with the default settings."""
    return video_tool.stabilize_video(DATA / 'videos' / name, tmp_path / 'out.mkv',
                                      progress_stream=QUIET)


@pytest.mark.parametrize('name', ['0.mkv', 'carphone_pristine.mp4'])
def test_itf_rises_on_shaky_clips(name, tmp_path):
    """Handheld and in-car shake: ITF goes up and every frame comes out at the input size."""
    report = stabilize(name, tmp_path)
    capture = cv2.VideoCapture(str(DATA / 'videos' / name))
    frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    assert report['frames'] == frames
    assert report['itf_after'] > report['itf_before'] + 1.0
    output = cv2.VideoCapture(str(tmp_path / 'out.mkv'))
    assert output.get(cv2.CAP_PROP_FRAME_WIDTH) == capture.get(cv2.CAP_PROP_FRAME_WIDTH)
    assert output.get(cv2.CAP_PROP_FPS) == pytest.approx(capture.get(cv2.CAP_PROP_FPS), rel=1e-3)


def test_itf_rises_on_the_fast_indoor_pan(tmp_path):
    """fire2.mp4 (strong shake, 25 frames at 10.5 fps): no longer below the input."""
    report = stabilize('fire2.mp4', tmp_path)
    assert report['itf_after'] > report['itf_before']


@pytest.mark.parametrize('name', ['flipping_a_pancake.mkv', 'video_with_failing_audio.mp4'])
def test_near_static_and_low_texture_clips_are_not_hurt(name, tmp_path):
    """A static control and a featureless sky pan lose at most 0.5 dB of ITF."""
    report = stabilize(name, tmp_path)
    assert report['itf_after'] > report['itf_before'] - 0.5


def test_bag_tool_gives_the_video_tool_figures(tmp_path):
    """The same clip as a bag through stabilize_bag reports what stabilize_video reports."""
    capture = cv2.VideoCapture(str(DATA / 'videos' / '0.mkv'))
    fps = capture.get(cv2.CAP_PROP_FPS)
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append((frame, len(frames) / fps))
    write_ros2_bag(tmp_path / 'clip', frames)
    from_bag = bag_tool.stabilize_bag(tmp_path / 'clip', tmp_path / 'out', progress_stream=QUIET)
    from_video = stabilize('0.mkv', tmp_path)
    for key in ('frames', 'itf_before', 'itf_after', 'estimated_attenuation', 'frozen_by_reason'):
        assert from_bag[key] == from_video[key]
    assert [f['index'] for f in from_bag['frozen']] == [f['index'] for f in from_video['frozen']]


@pytest.mark.parametrize('name', ['aruco_images.bag', 'aruco_marker.bag',
                                  'fiducial_board_611.bag'])
def test_real_ros1_bags_are_read_and_copied(name, tmp_path):
    """Raspberry Pi camera bags: the JPEG frame comes out, camera_info is copied."""
    report = bag_tool.stabilize_bag(DATA / 'bags' / name, tmp_path / 'out', progress_stream=QUIET)
    assert report['frames'] == 1
    with Reader(tmp_path / 'out') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    info = [topic for topic in counts if topic.endswith('camera_info')]
    assert info and counts[info[0]] >= 1
    assert counts[report['output_topics']['image']] == 1
