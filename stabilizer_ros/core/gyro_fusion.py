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
        # The residual takes the gyro's points to the tracked ones; more than one similarity
        # leaves is parallax (near objects) or a bad track. Then the gyro's motion on the
        # points must match the tracker's.
        (scale, theta, tx, ty, spread), on_points = _fits(before, mapped, after, center)
        agreed = spread <= _RIGID_RMS and agrees(estimate.motion, on_points, size)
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


def _fits(before: np.ndarray, mapped: np.ndarray, after: np.ndarray,
          center: Center) -> Tuple[Tuple[float, ...], Motion]:
    """
    Fit the least-squares similarities, about the centre, between three sets of the same points.

    One matrix product gives every set's coordinate sums and every pair's cross products, so
    each fit is a few float operations, whatever the number of points.

    :param before: the points in the previous frame, Nx2 (pixels)
    :param mapped: where the gyro's homography takes them
    :param after: where the tracker found them
    :param center: the image centre the similarities are taken about
    :return: ``mapped`` to ``after`` as ``(scale, theta, tx, ty)`` and the RMS distance it
        leaves (pixels), and the motion of ``before`` to ``mapped``
    """
    points = len(before)
    ones = _ONES[:points] if points <= len(_ONES) else np.ones((points, 1))
    # OpenCV's product of a matrix with itself: on these few columns, cheaper than matmul.
    rows = cv2.mulTransposed(np.concatenate((before, mapped, after, ones), axis=1),
                             True).tolist()
    # The last row: the coordinate sums and the count; the first four: the cross products.
    (bx, by, mx, my, ax, ay, count), row_x, row_y, row_u, row_v = rows[6], *rows[:4]
    norm_before, norm_mapped = row_x[0] + row_y[1], row_u[2] + row_v[3]
    norm_after = rows[4][4] + rows[5][5]
    residual = _fit((mx, my, norm_mapped), (ax, ay, norm_after),
                    (row_u[4] + row_v[5], row_u[5] - row_v[4]), count, center)
    gyro = _fit((bx, by, norm_before), (mx, my, norm_mapped),
                (row_x[2] + row_y[3], row_x[3] - row_y[2]), count, center)
    return residual, Motion(*gyro[:4])


def _fit(first: Tuple[float, float, float], second: Tuple[float, float, float],
         cross: Tuple[float, float], count: float,
         center: Center) -> Tuple[float, float, float, float, float]:
    """
    Fit the similarity taking one set of points to another from their sums, in floats.

    :param first: the sums of the points the similarity takes: ``x``, ``y`` and ``x² + y²``
    :param second: those of the points they go to
    :param cross: the sum of conj(first point) · second point, real and imaginary parts
    :param count: the number of points
    :param center: the image centre the similarity is taken about
    :return: ``(scale, theta, tx, ty)`` and the RMS distance the fit leaves, pixels
    """
    (sum_x, sum_y, norm_before), (sum_u, sum_v, norm_after), (real, imag) = first, second, cross
    x, y, u, v = sum_x / count, sum_y / count, sum_u / count, sum_v / count
    # About the means: the norms and conj(before) after, a = cross / norm_before.
    norm_before -= count * (x * x + y * y)
    norm_after -= count * (u * u + v * v)
    real -= count * (x * u + y * v)
    imag -= count * (x * v - y * u)
    if not norm_before > 0.0 or real == imag == 0.0:
        return 1.0, 0.0, 0.0, 0.0, math.inf  # the points on one spot: nothing to fit
    a_real, a_imag = real / norm_before, imag / norm_before
    x, y = x - center[0], y - center[1]
    left = max(norm_after - (real * real + imag * imag) / norm_before, 0.0)
    return math.hypot(a_real, a_imag), math.atan2(a_imag, a_real), \
        u - center[0] - (a_real * x - a_imag * y), v - center[1] - (a_real * y + a_imag * x), \
        math.sqrt(left / count)
