"""stabilize_video on video files written here with OpenCV."""

import io

import cv2
import pytest
from stabilizer_ros.cli import ToolError
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.offline import stabilize_video as video_tool


@pytest.fixture(scope='module')
def clip(tmp_path_factory):
    """Write a generated shaky clip as a lossless mkv at 25 fps."""
    path = tmp_path_factory.mktemp('clip') / 'shaky.mkv'
    sequence = ShakySequence(320, 240, 50, fps=25.0, seed=5)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'FFV1'), 25.0, (320, 240))
    for image, _ in sequence:
        writer.write(image)
    writer.release()
    return path


def frames_of(path):
    """Return frame count, width, height and fps of a video file."""
    capture = cv2.VideoCapture(str(path))
    count = 0
    while capture.read()[0]:
        count += 1
    return (count, capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT),
            capture.get(cv2.CAP_PROP_FPS))


@pytest.mark.slow
@pytest.mark.parametrize('suffix', ['.mkv', '.mp4'])
def test_output_keeps_size_rate_and_frame_count(clip, tmp_path, suffix):
    """Every frame comes out at the input's size and rate, and ITF rises."""
    report = video_tool.stabilize_video(clip, tmp_path / f'out{suffix}',
                                        progress_stream=io.StringIO())
    assert frames_of(tmp_path / f'out{suffix}') == (50, 320, 240, 25.0)
    assert report['frames'] == 50 and report['itf_after'] > report['itf_before']


@pytest.mark.slow
def test_side_by_side_and_refusals(clip, tmp_path):
    """Side by side doubles the width; an existing output or unreadable input is refused."""
    assert video_tool.main([str(clip), str(tmp_path / 'pair.mkv'), '--side-by-side']) == 0
    assert frames_of(tmp_path / 'pair.mkv')[:2] == (50, 640)
    assert video_tool.main([str(clip), str(tmp_path / 'pair.mkv')]) == 1
    (tmp_path / 'text.mp4').write_text('not a video')
    with pytest.raises(ToolError):
        video_tool.stabilize_video(tmp_path / 'text.mp4', tmp_path / 'x.mkv')
    with pytest.raises(ToolError, match='unknown video extension'):
        video_tool.stabilize_video(clip, tmp_path / 'x.gif', progress_stream=io.StringIO())
