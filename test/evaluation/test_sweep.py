"""``stabilizer_sweep``: refiltering matches the stabilizer, the curves' shape, knees, the CLI."""

import csv
import math

import cv2
import numpy as np
import pytest

from stabilizer_ros.core import Motion, StabilizerConfig
from stabilizer_ros.evaluation import paper_metrics, sweep
from stabilizer_ros.evaluation.synthetic import FreezeBurst, ShakySequence


@pytest.mark.parametrize('window', [11, 3])
def test_refiltering_gives_exactly_the_stabilizer_output(window, run_stabilizer):
    """
    Steps measured once, refiltered for N and rewarped, are the paper-mode stabilizer's.

    All but the frame output while the jump's prediction stood: the stabilizer steps the jump
    anew from its neighbours (``interpolated``) when the frame after it comes, N frames later.
    """
    sequence = ShakySequence(160, 120, 40, seed=6, bursts=[FreezeBurst(12, 3, Motion(tx=21.0))])
    frames = [sequence.frame(index) for index in range(len(sequence))]
    config = sweep.paper_config(StabilizerConfig(), window)
    expected = run_stabilizer(zip(frames, sequence.stamps), config)
    assert sum(frame.freeze.frozen for frame in expected) == 4
    assert [frame.index for frame in expected if frame.step_source == 'interpolated'] == [15]
    steps = sweep.measure_steps(frames, sequence.stamps, StabilizerConfig())
    assert steps == [frame.step for frame in expected]
    corrections = sweep.window_corrections(steps, window, StabilizerConfig())
    intentions = [frame.path.then(correction) for frame, correction in zip(expected, corrections)]
    produced = list(sweep.stabilized_frames(frames, corrections, config))
    before = 15 - window
    assert intentions[before] != expected[before].intention
    del intentions[before], produced[before], expected[before]
    assert intentions == [frame.intention for frame in expected]
    assert all(np.array_equal(image, frame.image) for image, frame in zip(produced, expected))


def test_measure_steps_refuses_a_broken_stream():
    """A stream that breaks into segments cannot be swept as one path."""
    frames = [np.zeros((40, 40), np.uint8), np.zeros((40, 40), np.uint8),
              np.zeros((48, 40), np.uint8)]
    with pytest.raises(ValueError, match='segments'):
        sweep.measure_steps(frames, [0.0, 0.1, 0.2], StabilizerConfig())


def test_steady_pan_sequence_keeps_the_base_jitter():
    """The steady sequence's intention is a line, and its jitter is the base sequence's."""
    steady = ShakySequence(160, 120, 30, seed=4, motion='steady')
    base = ShakySequence(160, 120, 30, seed=4)
    assert [motion.tx for motion in steady.intended_path] == pytest.approx(
        [0.3 * k for k in range(30)])
    assert all(motion.ty == 0.0 and motion.theta == 0.0 for motion in steady.intended_path)
    for steady_true, steady_intended, true, intended in zip(
            steady.true_path, steady.intended_path, base.true_path, base.intended_path):
        assert steady_true.vector() - steady_intended.vector() == pytest.approx(
            true.vector() - intended.vector())


@pytest.mark.parametrize('values, target, limit, expected', [
    ([5.0, 3.0, 1.0, 0.5, 0.4], 0.0, 1.0, 3),
    ([5.0, 0.5, 2.0, 0.5, 0.4], 0.0, 1.0, 4),
    ([5.0, 3.0, 2.0], 0.0, 1.0, None),
    ([29.0, 31.0, 31.9, 32.1], 32.0, 0.25, 3),
    ([0.0, 0.0], 0.0, 0.0, 1),
    ([1.0, math.nan, 0.1], 0.0, 0.5, 3),
])
def test_knee_hand_cases(values, target, limit, expected):
    """The knee is the smallest N from which the curve stays within the limit."""
    assert sweep.knee(values, target, limit) == expected


def test_limits_convert_pixels_at_the_corner():
    """Theta and scale limits are the pixel tolerance over the half diagonal."""
    result = sweep.SweepResult([], 20.0, 30.0, 641, 481)
    allowed = sweep.limits(result, 0.5, 0.2)
    assert allowed == pytest.approx({'itf': 0.2, 'rmse_scale': 0.5 / 400.0,
                                     'rmse_theta': 0.5 / 400.0, 'rmse_tx': 0.5,
                                     'rmse_ty': 0.5})


@pytest.fixture(scope='module')
def steady_sweep():
    """Return a 12-window sweep of a 100-frame 320x240 steady-pan sequence."""
    sequence = ShakySequence(320, 240, 100, seed=2, motion='steady')
    frames = [sequence.frame(index) for index in range(len(sequence))]
    return sweep.sweep(frames, sequence.stamps, 12)


def test_sweep_of_a_generated_sequence_has_the_papers_shape(steady_sweep):
    """ITF climbs to the all-samples value and flattens; each RMSE falls and flattens."""
    rows = steady_sweep.rows
    assert [row.window for row in rows] == list(range(1, 13))
    itf = np.array([row.itf for row in rows])
    assert steady_sweep.input_itf + 5.0 < itf[0] < steady_sweep.all_samples_itf - 1.0
    assert np.all(np.abs(itf[4:] - steady_sweep.all_samples_itf) < 0.5)
    assert np.ptp(itf[6:]) < 0.3 < itf[3] - itf[0]
    for name in paper_metrics.PARAMETERS:
        curve = np.array([row.rmse[name] for row in rows])
        assert curve[-3:].mean() < 0.5 * curve[:2].mean()
        assert curve[0] - curve[5] > 2.0 * np.ptp(curve[-4:])
    found = sweep.knees(steady_sweep)
    assert found['all'] is not None and 2 <= found['all'] <= 12
    assert found['all'] == max(found[key] for key in found if key != 'all')


@pytest.mark.slow
def test_sweep_tool_writes_the_csv_and_the_plot(tmp_path, capsys):
    """The tool prints the table and the knee, and writes one CSV row per N and a PNG."""
    table, image = tmp_path / 'sweep.csv', tmp_path / 'sweep.png'
    assert sweep.main(['--generated', '--size', '160x120', '--frames', '40',
                       '--max-window', '4', '--csv', str(table), '--plot', str(image)]) == 0
    printed = capsys.readouterr().out
    assert 'knee' in printed and 'all' in printed and '160x120, 40 frames' in printed
    with open(table, newline='') as stream:
        rows = list(csv.reader(stream))
    assert rows[0] == ['window', 'itf', 'rmse_scale', 'rmse_theta', 'rmse_tx', 'rmse_ty']
    assert [int(row[0]) for row in rows[1:]] == [1, 2, 3, 4]
    assert all(math.isfinite(float(value)) for row in rows[1:] for value in row)
    assert image.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_sweep_tool_reads_a_video(tmp_path, capsys):
    """A video file is swept like a generated sequence."""
    sequence = ShakySequence(160, 120, 30, seed=8)
    path = tmp_path / 'clip.mkv'
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'FFV1'), 30.0, (160, 120))
    if not writer.isOpened():
        pytest.skip('this OpenCV build cannot write FFV1')
    for index in range(len(sequence)):
        writer.write(sequence.frame(index))
    writer.release()
    assert sweep.main([str(path), '--max-window', '3']) == 0
    assert 'clip.mkv, 160x120, 30 frames' in capsys.readouterr().out


@pytest.mark.parametrize('argv', [
    [], ['clip.mp4', '--generated'], ['generated', '--max-window', '0'],
    ['generated', '--region', '0'], ['generated', '--frames', '2'],
])
def test_sweep_tool_usage_errors(argv, capsys):
    """Contradictory or out-of-range arguments are usage errors with a reason."""
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(argv)
    assert exit_info.value.code == 2
    assert 'error:' in capsys.readouterr().err
