"""Freeze and jump detection: injected freezes are found, and frozen motion stays out."""

import math

import numpy as np
import pytest

from stabilizer_ros.core import FreezeConfig, Motion, MotionEstimate
from stabilizer_ros.core.freeze import FreezeDetector

WIDTH, HEIGHT = 640, 480
PERIOD = 1.0 / 30.0


def ok_estimate(motion, inliers=100):
    """Return a successful estimate of ``motion`` with ``inliers`` inliers."""
    return MotionEstimate(motion, inliers, 1.0, 'ok')


def decide_once(estimate, config=None):
    """Return the decision of a detector that has seen one earlier frame, a period before."""
    detector = FreezeDetector(config or FreezeConfig(), WIDTH, HEIGHT)
    detector.decide(MotionEstimate(Motion(), 0, 0.0, 'first_frame'), 0.0, math.nan)
    return detector.decide(estimate, PERIOD, 10.0)


def test_injected_freezes_are_found_with_their_reasons(injected_run):
    """The frozen output frames and their reasons are exactly the injected ones."""
    sequence, outputs = injected_run
    assert [frame.index for frame in outputs] == list(range(len(sequence)))
    frozen = {frame.index: frame.freeze.reason for frame in outputs if frame.freeze.frozen}
    assert frozen == sequence.expected_freezes


def test_injected_freeze_decisions_carry_value_and_limit(injected_run):
    """Each decision's value is the measured quantity and its limit is the configured one."""
    sequence, outputs = injected_run
    config = FreezeConfig()
    limits = {'translation_x': config.max_tx_ratio * sequence.width,
              'translation_y': config.max_ty_ratio * sequence.height,
              'rotation': config.max_rotation, 'scale': config.max_scale,
              'repeated_frame': config.repeat_threshold, 'stamp_gap': config.max_stamp_gap}
    measured = {'translation_x': lambda motion: abs(motion.tx),
                'translation_y': lambda motion: abs(motion.ty),
                'rotation': lambda motion: abs(motion.theta),
                'scale': lambda motion: motion.scale}
    for frame in outputs:
        decision = frame.freeze
        if not decision.frozen:
            assert decision.reason == 'none'
            assert math.isnan(decision.value) and math.isnan(decision.limit)
            continue
        assert decision.limit == pytest.approx(limits[decision.reason])
        if decision.reason in measured:
            assert decision.value == measured[decision.reason](frame.inter_frame)
        if decision.reason == 'scale':
            assert abs(math.log(decision.value)) > math.log(decision.limit)
        elif decision.reason == 'repeated_frame':
            assert 0.0 <= decision.value < decision.limit
        elif decision.reason == 'stamp_gap':
            periods = (sequence.stamps[frame.index] - sequence.stamps[frame.index - 1]) * 30.0
            assert decision.value == pytest.approx(periods)
        else:
            assert decision.value > decision.limit


def test_frozen_motion_does_not_enter_the_path(injected_run):
    """
    A frozen frame steps the path by a prediction (or the identity), a kept one by its own.

    The prediction is from both neighbours (``interpolated``: the next frame was kept while it
    was held), else the mean of the last five kept steps.
    """
    sequence, outputs = injected_run
    assert outputs[0].path == Motion()
    kept_steps = []
    for previous, frame, after in zip(outputs, outputs[1:], outputs[2:] + [None]):
        if frame.freeze.reason == 'repeated_frame':
            assert (frame.step, frame.step_source) == (Motion(), 'identity')
        elif frame.freeze.frozen and frame.step_source == 'interpolated':
            assert not after.freeze.frozen and after.estimate.span == 1
            between = (kept_steps[-1].vector() + after.step.vector()) / 2.0
            assert frame.step.vector() == pytest.approx(between, abs=1e-12)
        elif frame.freeze.frozen:
            predicted = np.mean([step.vector() for step in kept_steps[-5:]], axis=0)
            assert frame.step_source == 'predicted'
            assert frame.step.vector() == pytest.approx(predicted, abs=1e-12)
        else:
            assert (frame.step, frame.step_source) == (frame.inter_frame, 'measured')
            kept_steps.append(frame.step)
        expected = previous.path.then(frame.step)
        assert frame.path.vector() == pytest.approx(expected.vector(), abs=1e-9)
    jumps = [frame for frame in outputs
             if frame.freeze.reason in ('scale', 'rotation', 'translation_x', 'translation_y')]
    assert jumps
    assert all(frame.inter_frame != Motion() and frame.step != frame.inter_frame
               for frame in jumps)


def test_clean_sequence_has_no_frozen_frame(shaky_small_run):
    """On a sequence without freezes or jumps no frame is frozen."""
    assert [frame.index for frame in shaky_small_run if frame.freeze.frozen] == []
    assert all(frame.estimate.status == 'ok' for frame in shaky_small_run[1:])


@pytest.mark.parametrize('reason, over, under', [
    ('scale', Motion(scale=1.06 * 1.001), Motion(scale=1.06 / 1.001)),
    ('scale', Motion(scale=1.0 / (1.06 * 1.001)), Motion(scale=1.001 / 1.06)),
    ('rotation', Motion(theta=0.0801), Motion(theta=0.0799)),
    ('rotation', Motion(theta=-0.0801), Motion(theta=-0.0799)),
    ('translation_x', Motion(tx=0.1 * WIDTH + 0.1), Motion(tx=0.1 * WIDTH - 0.1)),
    ('translation_x', Motion(tx=-0.1 * WIDTH - 0.1), Motion(tx=-0.1 * WIDTH + 0.1)),
    ('translation_y', Motion(ty=0.1 * HEIGHT + 0.1), Motion(ty=0.1 * HEIGHT - 0.1)),
    ('translation_y', Motion(ty=-0.1 * HEIGHT - 0.1), Motion(ty=-0.1 * HEIGHT + 0.1)),
])
def test_each_limit_freezes_just_over_and_keeps_just_under(reason, over, under):
    """A motion just over a paper limit is frozen for that reason; just under it is kept."""
    frozen = decide_once(ok_estimate(over))
    assert frozen.frozen and frozen.reason == reason
    kept = decide_once(ok_estimate(under))
    assert not kept.frozen and kept.reason == 'none'


@pytest.mark.parametrize('motion, value, limit', [
    (Motion(scale=1.1), 1.1, 1.06),
    (Motion(theta=-0.2), 0.2, 0.08),
    (Motion(tx=-70.0), 70.0, 64.0),
    (Motion(ty=50.0), 50.0, 48.0),
])
def test_limit_decision_carries_value_and_limit(motion, value, limit):
    """A limit decision reports the offending value and the limit in the same unit."""
    decision = decide_once(ok_estimate(motion))
    assert decision.value == pytest.approx(value)
    assert decision.limit == pytest.approx(limit)


def test_limits_follow_the_config_and_frame_size():
    """Changed limits and a different frame size move the thresholds."""
    config = FreezeConfig(max_tx_ratio=0.2, max_rotation=0.3)
    assert not decide_once(ok_estimate(Motion(tx=100.0, theta=0.25)), config).frozen
    assert decide_once(ok_estimate(Motion(tx=130.0)), config).reason == 'translation_x'
    detector = FreezeDetector(FreezeConfig(), 100, 100)
    detector.decide(MotionEstimate(Motion(), 0, 0.0, 'first_frame'), 0.0, math.nan)
    decision = detector.decide(ok_estimate(Motion(ty=10.5)), PERIOD, 10.0)
    assert decision.reason == 'translation_y' and decision.limit == pytest.approx(10.0)


def test_too_few_inliers():
    """Fewer inliers than min_inliers freezes the frame; exactly min_inliers keeps it."""
    config = FreezeConfig()
    decision = decide_once(ok_estimate(Motion(), inliers=config.min_inliers - 1))
    assert decision.frozen and decision.reason == 'too_few_inliers'
    assert decision.value == config.min_inliers - 1 and decision.limit == config.min_inliers
    assert not decide_once(ok_estimate(Motion(), inliers=config.min_inliers)).frozen


@pytest.mark.parametrize('status', ['too_few_features', 'fit_failed'])
def test_failed_estimate_is_frozen_with_its_status(status):
    """A failed estimate is frozen, with the estimation status as the reason."""
    decision = decide_once(MotionEstimate(Motion(), 0, 0.0, status))
    assert decision.frozen and decision.reason == status


def test_repeated_frame_and_first_frame():
    """A repeat is frozen with its difference and threshold; the first frame is kept."""
    detector = FreezeDetector(FreezeConfig(), WIDTH, HEIGHT)
    first = detector.decide(MotionEstimate(Motion(), 0, 0.0, 'first_frame'), 0.0, math.nan)
    assert not first.frozen and first.reason == 'none'
    repeat = detector.decide(MotionEstimate(Motion(), 0, 0.0, 'repeated_frame'), PERIOD, 0.2)
    assert repeat.frozen and repeat.reason == 'repeated_frame'
    assert (repeat.value, repeat.limit) == (0.2, FreezeConfig().repeat_threshold)
    assert detector.is_repeat(0.49) and not detector.is_repeat(0.5)
    assert not FreezeDetector(FreezeConfig(repeat_threshold=0.0), 64, 64).is_repeat(0.0)


@pytest.mark.parametrize('gap_periods, frozen', [(3.1, True), (10.0, True), (2.9, False),
                                                 (1.0, False)])
def test_stamp_gap(gap_periods, frozen):
    """A stamp gap over max_stamp_gap median periods freezes the frame, naming the gap."""
    detector = FreezeDetector(FreezeConfig(), WIDTH, HEIGHT)
    detector.decide(MotionEstimate(Motion(), 0, 0.0, 'first_frame'), 0.0, math.nan)
    stamp = 0.0
    for _ in range(10):
        stamp += PERIOD
        assert not detector.decide(ok_estimate(Motion()), stamp, 10.0).frozen
    decision = detector.decide(ok_estimate(Motion()), stamp + gap_periods * PERIOD, 10.0)
    assert decision.frozen == frozen
    if frozen:
        assert decision.reason == 'stamp_gap'
        assert decision.value == pytest.approx(gap_periods)
        assert decision.limit == FreezeConfig().max_stamp_gap


def test_stamp_gap_takes_precedence_over_a_jump():
    """A frame after a stamp gap is frozen for the gap even when its motion is also a jump."""
    detector = FreezeDetector(FreezeConfig(), WIDTH, HEIGHT)
    detector.decide(MotionEstimate(Motion(), 0, 0.0, 'first_frame'), 0.0, math.nan)
    detector.decide(ok_estimate(Motion()), PERIOD, 10.0)
    decision = detector.decide(ok_estimate(Motion(tx=200.0)), 6 * PERIOD, 10.0)
    assert decision.reason == 'stamp_gap'
