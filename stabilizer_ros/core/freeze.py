"""Video freeze and jump detection: which frames' motion must stay out of the filter."""

from collections import deque
from dataclasses import dataclass
from enum import StrEnum
import math
import statistics
from typing import Optional, Tuple

import cv2
import numpy as np

from .config import FreezeConfig
from .estimation import EstimateStatus, MotionEstimate


class FreezeReason(StrEnum):
    """Why a frame is frozen (``NONE`` when it is kept)."""

    NONE = 'none'
    REPEATED = EstimateStatus.REPEATED.value
    STAMP_GAP = 'stamp_gap'
    TOO_FEW_INLIERS = 'too_few_inliers'
    SCALE = 'scale'
    ROTATION = 'rotation'
    TX = 'translation_x'
    TY = 'translation_y'
    # Not a freeze: the visual estimate failed or was rejected, and the gyro's rotation
    # stands in for it (``value`` is the frame's visual reason, see ``MotionEstimate``).
    GYRO = 'gyro'


_PERIOD_HISTORY = 31


@dataclass(frozen=True)
class FreezeDecision:
    """
    Whether a frame is a freeze or jump, why, and the value that crossed which limit.

    ``reason`` is ``none`` for a kept frame, an estimation status (``too_few_features``,
    ``fit_failed``) or a :class:`FreezeReason`. ``value`` and ``limit`` are NaN
    when no limit was involved; a limit's ``value`` is per frame step (an estimate spanning
    failed frames is shared out evenly over them).
    """

    frozen: bool
    reason: str
    value: float = math.nan
    limit: float = math.nan


KEPT = FreezeDecision(False, FreezeReason.NONE)


def mean_abs_difference(grey: np.ndarray, previous: np.ndarray) -> float:
    """
    Return the mean absolute difference of two same-size uint8 images, in grey levels.

    :param grey: the current estimation image
    :param previous: the previous estimation image
    :return: mean of ``|grey - previous|``
    """
    return float(cv2.mean(cv2.absdiff(grey, previous))[0])


class FreezeDetector:
    """Apply the paper's limits, the repeated-frame test and the stamp-gap test to each frame."""

    def __init__(self, config: FreezeConfig, width: int, height: int) -> None:
        """
        Set up the detector for one stream.

        :param config: the freeze configuration
        :param width: frame width in pixels, for the tx limit
        :param height: frame height in pixels, for the ty limit
        """
        self.config = config
        self._size = (width, height)
        self._periods: deque = deque(maxlen=_PERIOD_HISTORY)
        self._last_stamp: Optional[float] = None

    def is_repeat(self, difference: float) -> bool:
        """
        Tell whether a frame repeats the previous one.

        :param difference: the frames' mean absolute grey difference
        :return: True when the repeat test is enabled and the difference is under it
        """
        return difference < self.config.repeat_threshold

    def decide(self, estimate: MotionEstimate, stamp: float,
               difference: float) -> FreezeDecision:
        """
        Decide whether the frame is frozen, and record its stamp.

        :param estimate: the frame's inter-frame estimate
        :param stamp: the frame's stamp in seconds
        :param difference: mean absolute grey difference to the previous frame
        :return: the decision
        """
        gap = self._gap_in_periods(stamp)
        if estimate.status == EstimateStatus.FIRST_FRAME:
            return KEPT
        if estimate.status == EstimateStatus.REPEATED:
            return FreezeDecision(True, FreezeReason.REPEATED, difference,
                                  self.config.repeat_threshold)
        if gap > self.config.max_stamp_gap:
            return FreezeDecision(True, FreezeReason.STAMP_GAP, gap, self.config.max_stamp_gap)
        if estimate.status != EstimateStatus.OK:
            return FreezeDecision(True, estimate.status, float(estimate.inliers))
        if estimate.inliers < self.config.min_inliers:
            return FreezeDecision(True, FreezeReason.TOO_FEW_INLIERS, float(estimate.inliers),
                                  float(self.config.min_inliers))
        return self._check_limits(estimate)

    def _check_limits(self, estimate: MotionEstimate) -> FreezeDecision:
        # The limits are for one frame step: a motion across failed frames is shared out.
        motion, config = estimate.motion, self.config
        if estimate.span > 1:
            motion = motion.scaled(1.0 / estimate.span)
        width, height = self._size
        checks: Tuple[Tuple[str, bool, float, float], ...] = (
            (FreezeReason.SCALE, abs(math.log(motion.scale)) > math.log(config.max_scale),
             motion.scale, config.max_scale),
            (FreezeReason.ROTATION, abs(motion.theta) > config.max_rotation,
             abs(motion.theta), config.max_rotation),
            (FreezeReason.TX, abs(motion.tx) > config.max_tx_ratio * width,
             abs(motion.tx), config.max_tx_ratio * width),
            (FreezeReason.TY, abs(motion.ty) > config.max_ty_ratio * height,
             abs(motion.ty), config.max_ty_ratio * height),
        )
        for reason, exceeded, value, limit in checks:
            if exceeded:
                return FreezeDecision(True, reason, value, limit)
        return KEPT

    def _gap_in_periods(self, stamp: float) -> float:
        """Return the gap to the last stamp in median frame periods (0 until one is known)."""
        last, self._last_stamp = self._last_stamp, stamp
        if last is None or stamp <= last:
            return 0.0
        period = stamp - last
        median = statistics.median(self._periods) if self._periods else math.inf
        self._periods.append(period)
        return period / median
