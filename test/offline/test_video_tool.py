"""stabilize_video on video files written here with OpenCV."""

import io
import shutil

import cv2
import numpy as np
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


def audio_codecs(path):
    """Return the codec names of a file's audio streams, by ffprobe."""
    import subprocess
    probe = subprocess.run(['ffprobe', '-v', 'error', '-select_streams', 'a', '-show_entries',
                            'stream=codec_name', '-of', 'csv=p=0', str(path)],
                           capture_output=True, text=True, check=True)
    return probe.stdout.split()


@pytest.mark.skipif(not shutil.which('ffmpeg'), reason='needs ffmpeg')
@pytest.mark.parametrize('suffix', ['.mkv', '.mp4'])
def test_audio_track_is_kept(tmp_path, clip, suffix):
    """A source's audio goes into the output (copied or re-encoded); none is said as none."""
    import subprocess
    with_audio = tmp_path / 'with_audio.mkv'
    subprocess.run(['ffmpeg', '-v', 'error', '-i', str(clip), '-f', 'lavfi', '-i',
                    'sine=frequency=440:duration=2', '-c:v', 'copy', '-c:a', 'libopus',
                    '-shortest', str(with_audio)], check=True)
    assert audio_codecs(with_audio) == ['opus']
    out = tmp_path / f'out{suffix}'
    report = video_tool.stabilize_video(with_audio, out, progress_stream=io.StringIO())
    assert report['audio'] == 'kept'
    assert len(audio_codecs(out)) == 1
    assert frames_of(out)[0] == 50
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(['with_audio.mkv',
                                                                       out.name])
    silent = video_tool.stabilize_video(clip, tmp_path / 'silent.mkv',
                                        progress_stream=io.StringIO())
    assert silent['audio'] == 'none' and audio_codecs(tmp_path / 'silent.mkv') == []


def test_side_by_side_halves_are_labelled(clip, tmp_path):
    """Each half carries its label in its top-left corner; the rest is the frames, untouched."""
    pair = tmp_path / 'pair.mkv'
    video_tool.stabilize_video(clip, pair, side_by_side=True, progress_stream=io.StringIO())
    source, output = cv2.VideoCapture(str(clip)), cv2.VideoCapture(str(pair))
    original, written = source.read()[1], output.read()[1]
    left = written[:, :320]
    changed = np.argwhere(np.any(left != original, axis=2))
    assert changed.size, 'no label on the original half'
    assert changed[:, 0].max() < 40 and changed[:, 1].max() < 160, 'label outside its corner'
    assert (written[:40, 320:480] == 255).all(axis=2).any(), 'no white label text on the right'


def test_plot_names_the_clip_and_shows_the_correction(clip, tmp_path):
    """The plot's title names the clip; a clean run has no frozen-frame legend entry."""
    from matplotlib import pyplot
    from stabilizer_ros.offline.plots import trajectory_figure
    report = video_tool.stabilize_video(clip, tmp_path / 'out.mkv', progress_stream=io.StringIO())
    assert report['frozen'] == []
    figure = trajectory_figure(report)
    try:
        legends = [text.get_text() for axis in figure.axes if axis.get_legend()
                   for text in axis.get_legend().get_texts()]
        assert str(clip) in figure.get_suptitle()
        assert 'applied correction' in legends and 'motion intention' in legends
        assert 'frozen frame' not in legends
    finally:
        pyplot.close(figure)
