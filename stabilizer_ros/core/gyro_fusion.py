"""
The gyro and vision together: the gyro's bias found online, and their fused frame steps.

Vision has no drift but is noisy (more so in the dark or in blur); the gyro has little noise
but a bias. For a frame vision measured, the gyro's homography is fitted to the very points
the tracker matched, so the two similarities differ only by what the gyro misses: its bias
error, the scene's parallax and zoom as the camera moves, and vision's noise. That residual
does two things. Turned into a rate (roll about the optical axis by ``theta``, pitch and yaw
by ``ty`` and ``tx`` over the focal length) it is one sample of the bias; a robust mean of the
recent samples is the bias taken off the rates. And low-passed over frames, it is added to the
gyro's similarity over the whole image to give the frame's step: the gyro's low noise at the
frame rate, vision's (slow) translation and zoom, and no drift (a complementary filter).
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Deque, List, Optional, Tuple

import cv2
import numpy as np

from .camera_motion import agrees, homography_motion, rotation_about
from .config import ImuConfig
from .estimation import EstimateStatus, MotionEstimate, MotionEstimator
from .geometry import Center, image_center, Motion

# The bias follows about the last this many samples (frames): 10 s at 30 fps; the bias
# drifts slower than that.
_BIAS_WINDOW = 300
# Frames with a bias sample before the bias is applied (their median).
_BIAS_START = 15
# A sample's deviation from the mean counts up to this many spreads (an outlier no more).
_BIAS_SPREAD = 3.0
_LEAST_SPREAD = 1e-5  # rad/s
# A measurement is used only when the points the tracker matched fit the gyro's homography
# moved by one similarity within this many pixels RMS: more is parallax, or a bad track.
_RIGID_RMS = 1.5
# Frames the agreement share is taken over.
_AGREEMENT_WINDOW = 90
_MIN_MATCHES = 6
_ROTATION_STEP = 1e-4  # rad, for the image's response to a small rotation


@dataclass(frozen=True)
class FusionStatus:
    """
    What the fusion knows: the gyro's bias, and how well the gyro and vision agree.

    ``bias`` is the rate bias in the IMU frame (rad/s, ``(x, y, z)``) taken off the samples,
    zero until ``samples`` reach a start; ``agreement`` the share of the last measured frames
    whose visual motion matched the gyro's (NaN before any); ``fused`` the frames stepped by
    the fusion so far.
    """

    bias: Tuple[float, float, float]
    samples: int
    agreement: float
    fused: int


class GyroFusion:
    """The online bias estimate and the fused step of each frame vision measured."""

    def __init__(self, config: ImuConfig) -> None:
        """
        Start with no bias and no residual.

        :param config: the gyro's configuration (``fusion_gain``)
        """
        self.config = config
        self._samples = 0
        self._first: List[Tuple[float, ...]] = []
        self._agreement: Deque[bool] = deque(maxlen=_AGREEMENT_WINDOW)
        self._agreed = 0  # the True among them: the node asks for the share every frame
        # Per axis, in floats: numpy's per-call cost is far above the arithmetic on 3-vectors.
        self._bias: Tuple[float, ...] = (0.0,) * 3
        self._spread: Tuple[float, ...] = (0.0,) * 3
        self._residual: Tuple[float, ...] = (0.0,) * 4  # low-passed (log_scale, theta, tx, ty)
        self._size: Optional[Tuple[int, int]] = None
        self._fused = 0
        self._response: Optional[Tuple[tuple, Tuple[Tuple[float, ...], ...]]] = None

    @property
    def bias(self) -> Tuple[float, ...]:
        """Return the bias estimate taken off the rates (IMU frame, rad/s, ``(x, y, z)``)."""
        return self._bias

    def status(self) -> FusionStatus:
        """
        Return a snapshot of the estimates.

        :return: the bias, the samples behind it, the agreement and the frames fused
        """
        agreement = self._agreed / len(self._agreement) if self._agreement else math.nan
        return FusionStatus(self._bias, self._samples, agreement, self._fused)

    def fuse(self, estimate: MotionEstimate, matches: Optional[Tuple[np.ndarray, np.ndarray]],
             homography: np.ndarray, interval: float, gyro: Motion,
             camera: Tuple[np.ndarray, np.ndarray, Center, Tuple[int, int]]) -> Optional[Motion]:
        """
        Fuse a frame's visual measurement with the gyro's, and learn the bias from them.

        :param estimate: the tracker's estimate of the frame
        :param matches: its inlier point pairs, Nx2 float arrays, full-resolution pixels
        :param homography: the gyro's ``cur_from_prev`` (bias taken off)
        :param interval: seconds since the previous frame
        :param gyro: the similarity of ``homography`` over the whole image
        :param camera: ``(K, camera_from_imu, image centre, (width, height))``
        :return: the fused ``cur_from_prev``; None when vision and gyro disagree, or the
            measurement cannot be compared (the frame then keeps its visual step)
        """
        intrinsics, camera_from_imu, center, size = camera
        if estimate.status != EstimateStatus.OK or matches is None \
                or len(matches[0]) < _MIN_MATCHES or interval <= 0.0:
            return None
        if size != self._size:  # a new stream: the residual was in other pixels
            self._size, self._residual = size, (0.0,) * 4
        before, after = matches
        mapped = cv2.perspectiveTransform(before.reshape(-1, 1, 2), homography).reshape(-1, 2)
        sums = _Sums((before, mapped, after), center)
        # The residual takes the gyro's points to the tracked ones; more than one similarity
        # leaves is parallax (near objects) or a bad track. Then the gyro's motion on the
        # points must match the tracker's.
        scale, theta, tx, ty, spread = sums.similarity(1, 2)
        agreed = spread <= _RIGID_RMS and \
            agrees(estimate.motion, Motion(*sums.similarity(0, 1)[:4]), size)
        agreement = self._agreement
        if len(agreement) == _AGREEMENT_WINDOW:
            self._agreed -= agreement[0]
        agreement.append(agreed)
        self._agreed += agreed
        if not agreed:
            return None
        self._learn_bias(theta, tx, ty, interval, intrinsics, camera_from_imu, center)
        gain, (low_scale, low_theta, low_tx, low_ty) = self.config.fusion_gain, self._residual
        log_scale = low_scale + gain * (math.log(scale) - low_scale)
        theta, tx, ty = (low_theta + gain * (theta - low_theta), low_tx + gain * (tx - low_tx),
                         low_ty + gain * (ty - low_ty))
        self._residual = (log_scale, theta, tx, ty)
        self._fused += 1
        return gyro.then(Motion(math.exp(log_scale), theta, tx, ty))

    def _learn_bias(self, theta: float, tx: float, ty: float, interval: float,
                    intrinsics: np.ndarray, camera_from_imu: np.ndarray, center: Center) -> None:
        """
        Take one bias sample from a residual's rotation and shift: a clipped running mean.

        The first :data:`_BIAS_START` give a median and a robust spread; after them each moves
        the mean by its deviation clipped to :data:`_BIAS_SPREAD` spreads, over the last
        :data:`_BIAS_WINDOW` or so.
        """
        theta, tx, ty = theta / interval, tx / interval, ty / interval
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = self._rates(intrinsics, camera_from_imu,
                                                               center)
        # The deviations from the mean: the sample is the mean plus the rotation's rate.
        deviations = (x0 * theta + x1 * tx + x2 * ty, y0 * theta + y1 * tx + y2 * ty,
                      z0 * theta + z1 * tx + z2 * ty)
        self._samples += 1
        if self._samples <= _BIAS_START:
            self._first.append(tuple(mean + rate for mean, rate in zip(self._bias, deviations)))
            if self._samples == _BIAS_START:
                first = np.array(self._first)
                median = np.median(first, axis=0)
                self._bias = tuple(median.tolist())
                self._spread = tuple((1.4826 * np.median(np.abs(first - median), axis=0)).tolist())
            return
        weight = 1.0 / min(self._samples, _BIAS_WINDOW)
        bias, spread = [], []
        for deviation, mean, width in zip(deviations, self._bias, self._spread):
            limit = _BIAS_SPREAD * (width if width > _LEAST_SPREAD else _LEAST_SPREAD)
            deviation = limit if deviation > limit else -limit if deviation < -limit \
                else deviation
            bias.append(mean + weight * deviation)
            # The mean absolute deviation of a normal spread is 0.8 of it.
            spread.append(width + weight * (1.2533 * abs(deviation) - width))
        self._bias, self._spread = tuple(bias), tuple(spread)

    def _rates(self, intrinsics: np.ndarray, camera_from_imu: np.ndarray,
               center: Center) -> Tuple[Tuple[float, ...], ...]:
        """
        Return the matrix taking a residual's ``(theta, tx, ty)`` to the gyro's extra rotation.

        The rotation is in the IMU frame (over an interval, the bias error). The matrix inverts
        the response of the gyro's similarity to a small camera rotation about x, y and z.
        """
        key = (intrinsics.tobytes(), camera_from_imu.tobytes(), center)
        if self._response is None or self._response[0] != key:
            columns = []
            for axis in range(3):
                motion = homography_motion(intrinsics @ rotation_about(axis, _ROTATION_STEP).T
                                           @ np.linalg.inv(intrinsics), center)
                columns.append(np.array((motion.theta, motion.tx, motion.ty)) / _ROTATION_STEP)
            # Vision against the gyro is the rotation the gyro measured too much, turned about.
            matrix = -camera_from_imu.T @ np.linalg.inv(np.column_stack(columns))
            self._response = (key, tuple(map(tuple, matrix.tolist())))
        return self._response[1]


def tracked_moving(estimator: MotionEstimator, grey: np.ndarray, predicted: np.ndarray,
                   size: Tuple[int, int]) -> Optional[MotionEstimate]:
    """
    Track a frame that looks repeated, though the gyro says the camera moved.

    A dark frame differs little from the last even as it moves: the tracker, guided by the
    gyro, follows it as the gyro says, and a frame the link repeated as still.

    :param estimator: the segment's estimator (its reference becomes ``grey``)
    :param grey: the frame's estimation image
    :param predicted: the gyro's ``cur_from_prev`` homography
    :param size: the frames' ``(width, height)``
    :return: the estimate when its shift is nearer the gyro's than no shift, else None
    """
    estimate = estimator.estimate(grey, predicted)
    gyro = homography_motion(predicted, image_center(*size))
    measured = estimate.motion
    if estimate.status == EstimateStatus.OK and \
            math.hypot(measured.tx - gyro.tx, measured.ty - gyro.ty) < \
            math.hypot(measured.tx, measured.ty):
        return estimate
    return None


# The column of ones the sums take the points' counts and coordinate sums from.
_ONES = np.ones((512, 1))
_ONES.flags.writeable = False


class _Sums:
    """
    The sums behind least-squares similarities between sets of the same points.

    One matrix product gives every set's coordinate sums and every pair's cross products, so
    each fit is a few float operations, whatever the number of points.
    """

    def __init__(self, sets: Tuple[np.ndarray, ...], center: Center) -> None:
        """
        Take the sums over point sets.

        :param sets: Nx2 arrays of the same points (pixels)
        :param center: the image centre the similarities are taken about
        """
        count = len(sets[0])
        ones = _ONES[:count] if count <= len(_ONES) else np.ones((count, 1))
        # OpenCV's product of a matrix with itself: on these few columns, cheaper than matmul.
        self._products = cv2.mulTransposed(np.concatenate((*sets, ones), axis=1), True).tolist()
        self._center = complex(*center)

    def similarity(self, first: int, second: int) -> Tuple[float, float, float, float, float]:
        """
        Fit the similarity taking the points of one set to another, about the centre.

        :param first: the index of the set the points come from
        :param second: the index of the set they go to
        :return: the motion's ``(scale, theta, tx, ty)`` and the RMS distance it leaves, pixels
        """
        products = self._products
        count = products[-1][-1]
        x, y, u, v = 2 * first, 2 * first + 1, 2 * second, 2 * second + 1
        before = complex(products[x][-1], products[y][-1]) / count
        after = complex(products[u][-1], products[v][-1]) / count
        # Sums over the points less their means: |before|², |after|² and conj(before) after.
        norm_before = products[x][x] + products[y][y] - count * abs(before) ** 2
        norm_after = products[u][u] + products[v][v] - count * abs(after) ** 2
        cross = complex(products[x][u] + products[y][v], products[x][v] - products[y][u]) \
            - count * before.conjugate() * after
        if not norm_before > 0.0 or cross == 0.0:
            return 1.0, 0.0, 0.0, 0.0, math.inf  # the points on one spot: nothing to fit
        a = cross / norm_before
        b = after - self._center - a * (before - self._center)
        left = max(norm_after - abs(cross) ** 2 / norm_before, 0.0)
        return abs(a), math.atan2(a.imag, a.real), b.real, b.imag, math.sqrt(left / count)
