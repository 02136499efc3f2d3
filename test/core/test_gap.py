"""A failed frame on a pan that slows is stepped from both neighbours, not the old speed."""

import cv2
import numpy as np
import pytest

from stabilizer_ros.core import Stabilizer, StabilizerConfig
from stabilizer_ros.core.gap import bridge_gap, interpolated_steps, MAX_GAP
from stabilizer_ros.core.geometry import Motion
from stabilizer_ros.core.path import StepWindow
from stabilizer_ros.evaluation.synthetic import texture

WIDTH, HEIGHT, FRAMES = 320, 240, 40
# The camera pans right at 30 px a frame, slowing by 0.8 px a frame every frame.
SPEEDS = np.concatenate([[0.0], np.maximum(30.0 - 0.8 * np.arange(FRAMES - 1), 2.0)])


def slowing_pan(failed, kind):
    """
    Return the frames of a pan that slows, with ``failed`` frames spoilt.

    :param failed: the indices of the frames whose estimate must fail
    :param kind: ``other``, an unrelated picture (the estimate fails, the estimator moves on
        to it), or ``black`` (no features: the next frame is measured across it)
    :return: the ``(image, stamp)`` pairs
    """
    rng = np.random.default_rng(5)
    positions = np.cumsum(SPEEDS)
    scene = texture(int(positions[-1]) + WIDTH + 16, HEIGHT + 16, rng)
    frames = []
    for index, position in enumerate(positions):
        warp = np.array([[1.0, 0.0, -8.0 - position], [0.0, 1.0, -8.0]])
        image = cv2.warpAffine(scene, warp, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR)
        if index in failed:
            image = texture(WIDTH, HEIGHT, rng) if kind == 'other' else np.zeros_like(image)
        frames.append((image, index / 30.0))
    return frames


def run(frames, window_after=11):
    """Return the outputs of a stabilizer with ``window_after`` over ``frames``."""
    stabilizer = Stabilizer(StabilizerConfig().with_values(
        {'intention.window_after': window_after}))
    outputs = []
    for image, stamp in frames:
        outputs += stabilizer.push(image, stamp)
    return outputs + stabilizer.flush()


@pytest.mark.parametrize('window_after', [3, 11])
def test_failed_frames_on_a_slowing_pan_are_stepped_from_both_neighbours(window_after):
    """Frames that fail mid-pan get steps within a pixel of the truth, marked interpolated."""
    outputs = run(slowing_pan({15, 16}, 'other'), window_after)
    # The frame after the second spoilt one is measured from it, and fails too.
    assert [frame.freeze.frozen for frame in outputs[14:19]] == [False, True, True, True, False]
    for frame in outputs[15:18]:
        assert frame.step_source == 'interpolated'
        # The mean of the last five kept steps is 2.4 px and more off: the old speed.
        assert frame.step.tx == pytest.approx(-SPEEDS[frame.index], abs=1.0)
        assert frame.step.ty == pytest.approx(0.0, abs=0.5)
    for previous, frame in zip(outputs, outputs[1:]):
        assert frame.path.vector() == pytest.approx(previous.path.then(frame.step).vector(),
                                                    abs=1e-9)


def test_a_black_frame_and_the_next_share_the_motion_measured_across_it():
    """The frame after a featureless one is measured across it: the two share that motion."""
    outputs = run(slowing_pan({15}, 'black'))
    assert outputs[15].freeze.reason == 'too_few_features'
    assert outputs[16].estimate.span == 2 and not outputs[16].freeze.frozen
    assert [frame.step_source for frame in outputs[15:17]] == ['interpolated', 'measured']
    for frame in outputs[15:17]:
        assert frame.step.tx == pytest.approx(-SPEEDS[frame.index], abs=1.0)


@pytest.mark.parametrize('window_after', [0, 11])
def test_a_measurement_across_a_dropout_is_not_counted_twice(window_after):
    """Across a black frame and its repeat, the path moves as far as the camera, not more."""
    outputs = run(slowing_pan({15, 16}, 'black'), window_after)
    assert [frame.freeze.reason for frame in outputs[15:18]] == \
        ['too_few_features', 'repeated_frame', 'none']
    assert outputs[17].estimate.span == 3
    moved = outputs[14].path.inverse().then(outputs[17].path)
    assert moved.tx == pytest.approx(-sum(SPEEDS[15:18]), abs=1.0)


def test_causal_mode_keeps_the_prediction():
    """With no frame held, nothing can be stepped again: the frame keeps its prediction."""
    outputs = run(slowing_pan({15, 16}, 'other'), 0)
    assert [frame.step_source for frame in outputs[15:17]] == ['predicted', 'predicted']


def test_interpolated_steps_run_evenly_between_the_neighbours():
    """The steps of a gap lie evenly on the line between the kept steps around it."""
    before, after = np.array([0.0, 0.0, 30.0, 3.0]), np.array([0.0, 0.0, 18.0, 0.0])
    assert interpolated_steps(before, after, 3) == pytest.approx(
        np.array([[0.0, 0.0, 27.0, 2.25], [0.0, 0.0, 24.0, 1.5], [0.0, 0.0, 21.0, 0.75]]))


def test_bridge_gap_changes_only_the_trailing_predicted_run():
    """Held frames before the run, and the window's older steps, are left as they were."""
    from stabilizer_ros.core.stabilizer import _Pending
    window = StepWindow(6)
    held = []
    for index, (tx, source) in enumerate([(10.0, 'measured'), (10.0, 'predicted'),
                                          (12.0, 'measured'), (12.0, 'predicted'),
                                          (12.0, 'predicted')]):
        window.append(0.0, 0.0, tx, 0.0)
        held.append(_Pending(None, index, 0.0, None, None, Motion(tx=tx), source, 0,
                             Motion(tx=sum(step.step.tx for step in held) + tx), None))
    assert bridge_gap(held, window, np.array([0.0, 0.0, 12.0, 0.0]),
                      Motion(tx=6.0), 1, 2, Motion()) == Motion(tx=6.0)
    assert [frame.step.tx for frame in held] == pytest.approx([10.0, 10.0, 12.0, 10.0, 8.0])
    assert [frame.step_source for frame in held] == \
        ['measured', 'predicted', 'measured', 'interpolated', 'interpolated']
    assert [frame.path.tx for frame in held] == pytest.approx([10.0, 20.0, 32.0, 42.0, 50.0])
    assert window.paths(0)[:, 2] == pytest.approx([0.0, 10.0, 22.0, 32.0, 40.0])


def test_a_long_gap_keeps_its_prediction():
    """Over more than MAX_GAP failed frames the motion need not change evenly: nothing moves."""
    spoilt = set(range(15, 15 + MAX_GAP))  # and the frame after them fails too
    outputs = run(slowing_pan(spoilt, 'other'))
    gap = [frame for frame in outputs if frame.freeze.frozen]
    assert len(gap) == MAX_GAP + 1
    assert all(frame.step_source == 'predicted' for frame in gap)
