"""stabilizer_compare on a small generated clip: the tools that are here and those that are not."""

import json
import math
import shutil

import numpy as np
import pytest
from stabilizer_ros.evaluation import compare, compare_scoring, compare_tools
from stabilizer_ros.evaluation.compare_tools import BELOW_RESOLUTION

HAVE_FFMPEG = shutil.which('ffmpeg') is not None
SMALL = ['--frames', '40', '--generated-size', '320x240']
METRIC_KEYS = ('itf', 'itf_central', 'stability_translation', 'stability_rotation',
               'cropping_ratio', 'distortion')


def run(tmp_path, *extra: str) -> dict:
    """Run the command into ``tmp_path/out`` and return its JSON."""
    out = tmp_path / 'out'
    assert compare.main([*SMALL, '--out', str(out), *extra]) == 0
    assert (out / 'compare.png').stat().st_size > 0
    assert (out / 'compare.txt').read_text().startswith('clip / tool')
    return json.loads((out / 'compare.json').read_text())


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_FFMPEG, reason='ffmpeg is not installed (.ci/run installs it)')
def test_every_tool_on_the_generated_clip(tmp_path, capsys):
    """Each tool gives one frame per input frame and the metrics; ours removes the jitter."""
    report = run(tmp_path)
    clip = report['clips']['generated_320x240']
    assert clip['frames'] == 40
    tools = clip['tools']
    assert {compare.OURS, compare.PAPER, compare.VIDSTAB_FFMPEG, compare.DESHAKE} <= set(tools)
    for name in (compare.OURS, compare.PAPER, compare.VIDSTAB_FFMPEG, compare.DESHAKE):
        values = tools[name]
        assert values['frames'] == 40, name
        if values['fps'] is None:  # a 40-frame clip can be too short to time an ffmpeg filter
            assert name in (compare.VIDSTAB_FFMPEG, compare.DESHAKE), name
            assert BELOW_RESOLUTION in values['note'] and values['seconds'] is None, name
        else:
            assert values['fps'] > 0 and values['cpu_seconds'] >= 0, name
        for key in METRIC_KEYS + ('jitter_attenuation',):
            assert values[key] is not None and math.isfinite(values[key]), (name, key)
        assert 0 < values['cropping_ratio'] <= 1 and 0 < values['distortion'] <= 1
    for name in compare.DELAY_TOOLS:
        assert tools[name]['frames'] == 40
        assert tools[name]['itf_central'] > clip['input']['itf_central'] + 1.0, name
    ours = tools[compare.OURS]
    assert ours['itf_central'] > clip['input']['itf_central'] + 3.0
    assert ours['jolts'] <= tools[compare.PAPER]['jolts']
    assert ours['jitter_attenuation'] < 0.3
    assert tools[compare.PAPER]['cropping_ratio'] > 0.99  # no zoom


@pytest.mark.slow
def test_missing_tools_are_skipped_with_what_to_install(tmp_path, capsys):
    """Without ffmpeg or a vidstab Python, this package still runs and the table says why."""
    report = run(tmp_path, '--ffmpeg', str(tmp_path / 'no_ffmpeg'),
                 '--vidstab-python', str(tmp_path / 'no_python'))
    skipped = report['skipped']
    assert 'apt-get install ffmpeg' in skipped[compare.VIDSTAB_FFMPEG]
    assert skipped[compare.DESHAKE] == skipped[compare.VIDSTAB_FFMPEG]
    assert "'numpy<2'" in skipped[compare.VIDSTAB_PY]
    assert set(report['clips']['generated_320x240']['tools']) == {
        compare.OURS, compare.PAPER, *compare.DELAY_TOOLS}
    assert 'skipped ffmpeg vid.stab: ffmpeg not found' in capsys.readouterr().out


@pytest.mark.slow
def test_jitter_attenuation_of_the_input_itself_is_one(tmp_path):
    """Scored as its own output, the input keeps all its jitter: the ratio is 1."""
    clip = compare.generated_clip(tmp_path, 40, 320, 240)
    result = compare_tools.Result(frames=40)
    compare_scoring.score(clip, result, [np.copy(frame) for frame in clip.frames], 0.8,
                          compare_scoring.input_steps(clip))
    assert result.values['jitter_attenuation'] == pytest.approx(1.0, abs=0.02)
    assert result.values['jolts'] == 0
    assert result.values['cropping_ratio'] == pytest.approx(1.0, abs=1e-3)


@pytest.mark.slow
def test_jitter_attenuation_sees_a_fixed_zoom_as_no_jitter(tmp_path):
    """An output that only zooms the input by 1.1 about the centre still has all its jitter."""
    import cv2
    clip = compare.generated_clip(tmp_path, 40, 320, 240)
    center = ((320 - 1) / 2.0, (240 - 1) / 2.0)
    zoom = cv2.getRotationMatrix2D(center, 0.0, 1.1)
    zoomed = [cv2.warpAffine(frame, zoom, (320, 240)) for frame in clip.frames]
    result = compare_tools.Result(frames=40)
    compare_scoring.score(clip, result, zoomed, 0.8, compare_scoring.input_steps(clip))
    assert result.values['cropping_ratio'] == pytest.approx(1 / 1.1, abs=0.01)
    assert result.values['jitter_attenuation'] == pytest.approx(1.0, abs=0.05)


def test_bad_arguments_are_refused(tmp_path, capsys):
    """No clip at all, or a file that is not a video, is a clear error."""
    with pytest.raises(SystemExit):
        compare.main(['--no-generated', '--out', str(tmp_path)])
    assert 'no clip to compare on' in capsys.readouterr().err
    text = tmp_path / 'notes.mp4'
    text.write_text('not a video')
    assert compare.main(['--no-generated', str(text), '--out', str(tmp_path)]) == 1
    assert 'no video frame could be read' in capsys.readouterr().err


def test_a_time_within_the_decode_scatter_is_below_resolution():
    """A remainder under a tenth of the decode-only time (or 10 ms) is NaN, not a rate."""
    from stabilizer_ros.evaluation.compare_tools import resolved_seconds
    assert resolved_seconds(1.05, 1.0) != resolved_seconds(1.05, 1.0)
    assert resolved_seconds(0.105, 0.1) != resolved_seconds(0.105, 0.1)
    assert resolved_seconds(0.015, 0.0) == pytest.approx(0.015)
    assert resolved_seconds(1.5, 1.0) == pytest.approx(0.5)
