"""The estimated J of a stream without ground truth, on hand-made streams of steps."""

import math

import numpy as np
import pytest

from stabilizer_ros.core import Motion
from stabilizer_ros.core.jitter import ESTIMATE_HALF_WINDOW, JitterEstimate


def _pan_with_alternation(frames: int, corrected: float) -> list:
    """Return a 3 px/frame pan's steps, alternating by 1 px, and corrections that scale it."""
    steps = [Motion()] + [Motion(tx=3.0 + (-1.0) ** k) for k in range(1, frames)]
    # The correction moves the shown step by c_k - c_(k-1): (corrected - 1) times the jitter.
    corrections, total = [Motion()], 0.0
    for k in range(1, frames):
        total += (corrected - 1.0) * (-1.0) ** k
        corrections.append(Motion(tx=total))
    return [(step, correction, True, k == 0)
            for k, (step, correction) in enumerate(zip(steps, corrections))]


def _estimate(frames: list, span: int = 1) -> JitterEstimate:
    """Return an estimate fed ``(step, correction, counts, first)`` frames."""
    estimate = JitterEstimate(span)
    for frame in frames:
        estimate.add(*frame)
    return estimate


@pytest.mark.parametrize('corrected, expected', [(1.0, 1.0), (0.0, 1 / 24), (2.0, 47 / 24)])
def test_estimated_attenuation_of_an_alternating_pan(corrected, expected):
    """
    Around the 23-frame mean of the steps, the jitter shown over the jitter measured.

    Of the 23 steps around a frame, 12 alternate the other way, so their mean is 1/23 px
    against the frame's own: measured, each step is 24/23 px off it; removed, 1/23; doubled,
    47/23. Untouched, the ratio is 1 exactly; the last frames count with a window cut short.
    """
    estimate = _estimate(_pan_with_alternation(2000, corrected), span=100)
    assert estimate.value == pytest.approx(expected, rel=0.01)
    assert estimate.recent == pytest.approx(expected, rel=1e-9)


def test_estimated_attenuation_leaves_out_frozen_frames_and_segment_starts():
    """A frozen frame's step, or the first frame of a new segment, does not count."""
    calm = _pan_with_alternation(400, 0.0)
    jump = Motion(tx=500.0)
    frozen = calm[:200] + [(calm[200][0], jump, False, False)] + [
        (step, correction.then(jump), counts, first) for step, correction, counts, first
        in calm[201:]]
    assert _estimate(frozen).value == pytest.approx(_estimate(calm).value, rel=0.05)
    restarted = [(Motion(tx=-900.0) if first else step, correction.then(jump), counts, first)
                 for step, correction, counts, first in calm]
    assert _estimate(calm + restarted).value == pytest.approx(_estimate(calm).value, rel=0.01)
    assert math.isnan(_estimate(calm[:2] + calm[:1]).value)


def _whole_stream_attenuation(frames: list) -> float:
    """Compute the estimate over a finished stream directly, segment by segment."""
    half = ESTIMATE_HALF_WINDOW
    starts = [k for k, frame in enumerate(frames) if frame[3]] + [len(frames)]
    after = before = 0.0
    for start, end in zip(starts, starts[1:]):
        segment = frames[start:end]
        for row in range(1, len(segment)):
            (step, correction, counts, _), previous = segment[row], segment[row - 1]
            if not (counts and previous[2]):
                continue
            window = segment[max(1, row - half):min(len(segment), row + half + 1)]
            optimal = np.mean([(frame[0].tx, frame[0].ty) for frame in window], axis=0)
            shown = previous[1].inverse().then(step).then(correction)
            after += np.sum((np.array((shown.tx, shown.ty)) - optimal) ** 2)
            before += np.sum((np.array((step.tx, step.ty)) - optimal) ** 2)
    return math.sqrt(after / before)


def test_estimated_attenuation_streamed_is_that_of_the_whole_stream():
    """At any frame, the ratio so far is that of the stream so far, its end's windows cut."""
    rng = np.random.default_rng(3)
    frames = []
    for k in range(400):
        step = Motion(1.0 + 0.01 * rng.standard_normal(), 0.01 * rng.standard_normal(),
                      *rng.normal(2.0, 3.0, 2))
        correction = Motion(1.0, 0.01 * rng.standard_normal(), *rng.normal(0.0, 2.0, 2))
        frames.append((step, correction, k % 37 not in (5, 6), k in (0, 130, 131, 300)))
    estimate = JitterEstimate()
    for count, frame in enumerate(frames, start=1):
        estimate.add(*frame)
        if count in (4, 25, 129, 133, 250, 400):
            assert estimate.value == pytest.approx(_whole_stream_attenuation(frames[:count]),
                                                   rel=1e-12)
