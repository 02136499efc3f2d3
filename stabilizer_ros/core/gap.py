"""
Failed frames' steps, predicted again from both neighbours once the frame after them is kept.

A frame whose estimate failed or was rejected steps the path by the mean of the last kept
steps (``predicted``): on a pan that slows down or speeds up, that is the old speed, and the
correction follows a path the camera never took. The frame is held ``window_after`` frames
before it is output, so once the next frame is kept the held frames of a short gap are
stepped along the line from the kept step before the gap to the one after it
(``interpolated``). Frames already output keep what they had. When the frame after the gap
was measured from the frame before it (the gap's frames had no features), the measurement is
the motion across the whole gap, and the gap and the frame share it out.
"""

from dataclasses import replace
import math
from typing import Any, MutableSequence, Optional

import numpy as np

from .frame import StepSource
from .geometry import IDENTITY, Motion
from .path import StepWindow

# The longest gap the line between its neighbours stands for: beyond it the prediction stays.
MAX_GAP = 3


def gap_length(held: MutableSequence[Any]) -> int:
    """
    Return how many of the newest held frames were stepped by a prediction, in a row.

    :param held: the held frames, oldest first, each with a ``step_source``
    :return: the length of the trailing run of ``predicted`` frames
    """
    count = 0
    while count < len(held) and held[-1 - count].step_source == StepSource.PREDICTED:
        count += 1
    return count


def interpolated_steps(before: np.ndarray, after: np.ndarray, count: int) -> np.ndarray:
    """
    Return ``count`` steps evenly spaced between two kept steps, both ends excluded.

    :param before: the kept step before the gap, ``(log_scale, theta, tx, ty)``
    :param after: the kept step after it
    :param count: how many frames the gap holds
    :return: count x 4, the gap's first frame first
    """
    fractions = np.arange(1, count + 1, dtype=np.float64) / (count + 1)
    return before + np.outer(fractions, after - before)


def shared_steps(before: np.ndarray, across: np.ndarray, count: int) -> np.ndarray:
    """
    Share a motion across ``count + 1`` frames out as steps.

    Over a short gap (at most :data:`MAX_GAP` frames) the steps ``before + j d`` (``j`` from
    1) change at one rate from ``before``, as :func:`interpolated_steps` has it when the step
    after is known; over a longer one the frames share it equally.

    :param before: the kept step before the gap, ``(log_scale, theta, tx, ty)``
    :param across: the motion the frames' steps add up to
    :param count: how many frames the gap holds, before the frame that was measured
    :return: (count + 1) x 4, the gap's first frame first, the measured frame's last
    """
    frames = count + 1
    if count > MAX_GAP:
        return np.tile(across / frames, (frames, 1))
    rate = 2.0 * (across - frames * before) / (frames * (frames + 1))
    return before + np.outer(np.arange(1, frames + 1, dtype=np.float64), rate)


def bridge_gap(held: MutableSequence[Any], steps: StepWindow, before: Optional[np.ndarray],
               measured: Motion, span: int, gap: int, emitted: Motion) -> Motion:
    """
    Step the held frames of a gap anew from the kept steps on either side; return the last.

    Each held frame (a frozen dataclass with ``index``, ``reference``, ``step``,
    ``step_source`` and ``path``) of the trailing ``predicted`` run is replaced by one with
    the new step, source ``interpolated`` and its path moved to match; the window's newest
    steps, which are theirs, change with them. Only a gap of at most :data:`MAX_GAP` frames is
    interpolated: over a longer one the motion need not change evenly (a zoom that starts in
    it), and the prediction stays. A measurement that spans the gap (``span`` above 1: the
    estimator measured it from the frame before the gap) is the motion the gap's steps and the
    measured frame's add up to, at any length: it is shared out (:func:`shared_steps`), less
    the steps of any frame in its span that is not held or not predicted.

    :param held: the held frames, oldest first; the measured frame is not among them
    :param steps: the window whose newest steps are the held frames'
    :param before: the last kept step before the gap, ``(log_scale, theta, tx, ty)``, or None
    :param measured: the kept step of the frame after the gap, ``cur_from_prev`` when
        ``span`` is 1, else from the frame ``span`` steps back
    :param span: how many frame steps ``measured`` spans
    :param gap: how many frames in a row, up to the measured one, were predicted (held or not)
    :param emitted: the path of the last frame output, the one before the oldest held
    :return: the measured frame's own step
    """
    count = 0 if before is None else min(gap_length(held), gap)
    if span > 1:
        covered = min(span - 1, len(steps))
        count = min(count, covered)
        fixed = IDENTITY
        for back in range(covered - 1, count - 1, -1):
            fixed = fixed.then(Motion.from_vector(steps.step(back)))
        measured = fixed.inverse().then(measured)
        vectors = shared_steps(before, measured.vector(), count)[:-1] if count else None
    elif gap <= MAX_GAP and count:
        vectors = interpolated_steps(before, measured.vector(), gap)[gap - count:]
    else:
        count = 0
    if count == 0:
        return measured
    previous = held[-count - 1].path if count < len(held) else emitted
    moved = IDENTITY
    for offset, vector in enumerate(vectors):
        frame = held[offset - count]
        step = Motion.from_vector(vector)
        path = IDENTITY if frame.index == frame.reference else previous.then(step)
        held[offset - count] = replace(frame, step=step, step_source=StepSource.INTERPOLATED,
                                       path=path)
        steps.revise(count - 1 - offset, math.log(step.scale), step.theta, step.tx, step.ty)
        previous, moved = path, moved.then(step)
    return moved.inverse().then(measured) if span > 1 else measured
