"""
Jolts: output frame steps that move the picture more than the camera did.

A frame step is how far a step moves the picture (the largest corner displacement of the
similarity fitted to the :func:`~.tracking.tracked_pairs` of two frames); a jolt is an output
step larger than the input's at the same frame by more than ``JOLT_EXCESS`` pixels.
"""

import math
from typing import List, Optional, Sequence, Tuple

import cv2
import numpy as np

from .tracking import MIN_FIT_INLIERS, RANSAC_THRESHOLD, tracked_pairs
from .video_io import to_grey8

JOLT_EXCESS = 2.0  # pixels an output frame step may exceed the input's before it is a jolt


def frame_step(source: np.ndarray, target: np.ndarray) -> float:
    """
    Return how far a frame step moves the picture: the largest corner displacement, pixels.

    A similarity is fitted (RANSAC ``estimateAffinePartial2D``, 3 pixel threshold) to the
    :func:`tracked_pairs` of the two frames; the step is the largest distance it moves one of
    the four image corners.

    :param source: the earlier frame
    :param target: the next frame, same size
    :return: pixels, NaN when no similarity could be fitted
    """
    pairs = tracked_pairs(source, target)
    if pairs is None:
        return math.nan
    matrix, mask = cv2.estimateAffinePartial2D(*pairs, method=cv2.RANSAC,
                                               ransacReprojThreshold=RANSAC_THRESHOLD)
    if matrix is None or mask is None or int(mask.sum()) < MIN_FIT_INLIERS:
        return math.nan
    height, width = source.shape[:2]
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]],
                       dtype=np.float64)
    moved = corners @ matrix[:, :2].T + matrix[:, 2]
    return float(np.max(np.linalg.norm(moved - corners, axis=1)))


class StepMeter:
    """
    Collect the :func:`frame_step` of every consecutive pair of a stream, in full-size pixels.

    Frames are tracked on a copy whose longer side is at most ``max_side`` (the steps are
    scaled back), so the meter costs little beside the stabilizer. A pair of different sizes
    (a new segment) has no step: NaN.
    """

    def __init__(self, max_side: int = 640) -> None:
        """
        Start an empty measurement.

        :param max_side: longest side the frames are tracked at, pixels
        """
        self._max_side = max_side
        self._previous: Optional[np.ndarray] = None
        self._shape: Optional[Tuple[int, ...]] = None
        self._factor = 1.0
        self.steps: List[float] = []

    def add(self, frame: np.ndarray) -> None:
        """
        Add the next frame.

        :param frame: uint8 grey, BGR or BGRA image (uint16 grey is scaled to 8 bits)
        """
        grey = to_grey8(frame)
        if grey.shape != self._shape:
            self._shape = grey.shape
            self._factor = min(1.0, self._max_side / max(grey.shape))
            if self._previous is not None:
                self.steps.append(math.nan)
            self._previous = None
        if self._factor < 1.0:
            grey = cv2.resize(grey, None, fx=self._factor, fy=self._factor,
                              interpolation=cv2.INTER_AREA)
        if self._previous is not None:
            self.steps.append(frame_step(self._previous, grey) / self._factor)
        self._previous = grey


def jolt_count(input_steps: Sequence[float], output_steps: Sequence[float],
               excess: float = JOLT_EXCESS) -> int:
    """
    Count the output steps that exceed the input's step at the same frame by ``excess``.

    A stabilizer may move the picture less than the camera did, never much more: a step it
    adds is a jolt (a clamp giving the jitter back at once, a filter overshooting). Pairs
    where either step could not be fitted do not count.

    :param input_steps: :func:`frame_step` of each input pair
    :param output_steps: :func:`frame_step` of each output pair (only the pairs both
        have count, as when a run was interrupted before its last outputs)
    :param excess: pixels an output step may exceed the input's by
    :return: the number of jolts
    """
    count = min(len(input_steps), len(output_steps))
    before = np.asarray(input_steps[:count], dtype=np.float64)
    after = np.asarray(output_steps[:count], dtype=np.float64)
    return int(np.sum(after > before + excess))
