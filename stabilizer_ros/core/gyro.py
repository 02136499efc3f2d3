"""
The camera's rotation between two frames from a gyro's stamped angular rates.

Rates are in the IMU's frame, rad/s; ``camera_from_imu`` (3x3) turns them into the camera's
optical frame (x right, y down, z forward). ``time_offset`` is added to a frame's stamp to get
the IMU time of the same instant. Between two frames the rates, linear between samples, are
integrated with the exponential map, giving ``D``, the camera's rotation ``prev_from_cur`` in
the sense of ``world_from_cur = world_from_prev · D``. A static scene point then moves by the
pixel homography ``cur_from_prev = K Dᵀ K⁻¹``, and :func:`.camera_motion.rotation_motion` fits
the stabilizer's similarity to it.
"""

import bisect
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .camera_motion import rotation_about
from .config import ImuConfig

# The optical frame of a camera looking along an FLU body's x axis (REP 103 body, REP 103
# optical: x right, y down, z forward): camera x = -body y, camera y = -body z, camera z = body x.
OPTICAL_FROM_FLU = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
# Samples kept: 8 s at 1 kHz, far more than any frame interval needs.
_KEPT = 8192
# A 3x3 matrix as rows of floats: numpy's per-call cost is far above the arithmetic on it.
_Rows = Tuple[Tuple[float, float, float], ...]


class Gyro:
    """A window of stamped angular rates, integrated between frame stamps on request."""

    def __init__(self, camera_from_imu: np.ndarray = OPTICAL_FROM_FLU,
                 time_offset: float = 0.0) -> None:
        """
        Start with no samples.

        :param camera_from_imu: 3x3 rotation taking IMU-frame vectors to the camera's frame
        :param time_offset: seconds added to a frame stamp to give the IMU's time of it
        :raises ValueError: when ``camera_from_imu`` is not a rotation
        """
        self.camera_from_imu = OPTICAL_FROM_FLU
        self.time_offset = 0.0
        self._bias = (0.0, 0.0, 0.0)
        self.mount(camera_from_imu, time_offset)
        # The samples in plain lists, oldest first, the oldest half dropped when full: a query
        # is a binary search and a slice, and a frame's dozen samples are integrated in
        # floats (numpy's per-call cost is far above the arithmetic on a few 3-vectors).
        self._stamps: List[float] = []
        self._rates: List[Tuple[float, float, float]] = []
        # The last K's key and mount, and their K C and Cᵀ K⁻¹ (rows of floats), for
        # image_homography.
        self._pixels: Optional[Tuple[tuple, np.ndarray, _Rows, _Rows]] = None

    @property
    def bias(self) -> Tuple[float, float, float]:
        """Return the rate bias taken off every sample integrated (IMU frame, rad/s)."""
        return self._bias

    @bias.setter
    def bias(self, bias: Sequence[float]) -> None:
        """Set the rate bias from any 3-vector (a tuple, a list, an array)."""
        self._bias = _floats(bias)

    def mount(self, camera_from_imu: np.ndarray, time_offset: float) -> None:
        """
        Set the extrinsic rotation and time offset; the samples kept apply under the new ones.

        :param camera_from_imu: 3x3 rotation taking IMU-frame vectors to the camera's frame
        :param time_offset: seconds added to a frame stamp to give the IMU's time of it
        :raises ValueError: when ``camera_from_imu`` is not a rotation (nothing changes)
        """
        rotation = np.array(camera_from_imu, dtype=np.float64)
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3),
                                                       atol=1e-6) \
                or np.linalg.det(rotation) < 0:
            raise ValueError('camera_from_imu must be a 3x3 rotation matrix')
        # A read-only copy: the homography's constants are kept while it is the one in use.
        rotation.flags.writeable = False
        self.camera_from_imu = rotation
        self.time_offset = float(time_offset)

    def add(self, stamp: float, rate: np.ndarray) -> bool:
        """
        Add one sample.

        :param stamp: IMU time in seconds
        :param rate: angular rate ``(x, y, z)`` in the IMU frame, rad/s
        :return: False (and nothing kept) for a sample that is not finite or not after the
            last one
        """
        # Called for every sample (a dozen a frame at 400 Hz): x - x is 0.0 for a finite
        # float, nan otherwise.
        x, y, z = rate = _floats(rate)
        stamp, stamps = float(stamp), self._stamps
        if not (stamp - stamp) + (x - x) + (y - y) + (z - z) == 0.0 \
                or (stamps and stamp <= stamps[-1]):
            return False
        if len(stamps) == _KEPT:
            del stamps[:_KEPT // 2]
            del self._rates[:_KEPT // 2]
        stamps.append(stamp)
        self._rates.append(rate)
        return True

    def _last(self) -> float:
        return self._stamps[-1] if self._stamps else -math.inf

    def samples(self, start: float = -math.inf,
                end: float = math.inf) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return a copy of the samples kept between two IMU times, oldest first.

        :param start: IMU time; the last sample before it is the first returned
        :param end: IMU time; the first sample at or after it is the last returned
        :return: the stamps (IMU time) and the Nx3 rates (IMU frame)
        """
        first = max(bisect.bisect_left(self._stamps, start) - 1, 0)
        last = bisect.bisect_left(self._stamps, end) + 1
        return np.array(self._stamps[first:last]), \
            np.array(self._rates[first:last]).reshape(-1, 3)

    def __len__(self) -> int:
        """Return how many samples are kept."""
        return len(self._stamps)

    def recent(self, stamp: float, within: float = 1.0) -> bool:
        """
        Tell whether samples are coming: the last one within ``within`` s of a frame's time.

        :param stamp: a frame stamp
        :param within: seconds
        :return: whether the gyro is live around that frame
        """
        return abs(stamp + self.time_offset - self._last()) < within

    def reaches(self, stamp: float) -> bool:
        """
        Tell whether a sample at or after a frame's time is in (so its interval can be integrated).

        :param stamp: a frame stamp
        :return: whether the last sample is at or after ``stamp`` in IMU time
        """
        return self._last() >= stamp + self.time_offset

    def covers(self, start: float, end: float, max_gap: float = 0.05) -> bool:
        """
        Tell whether the samples span ``[start, end]`` (frame stamps) without a longer gap.

        :param start: the earlier frame's stamp
        :param end: the later frame's stamp
        :param max_gap: the longest interval between samples allowed, seconds
        :return: whether :meth:`rotation` can integrate the interval
        """
        return self._span(start, end, max_gap) is not None

    def rotation(self, start: float, end: float,
                 max_gap: float = math.inf) -> Optional[np.ndarray]:
        """
        Integrate the camera's rotation between two frame stamps.

        :param start: the earlier frame's stamp
        :param end: the later frame's stamp
        :param max_gap: the longest interval between samples integrated over, seconds
        :return: ``D``, 3x3, with ``world_from_cur = world_from_prev · D``; None when the
            samples do not cover the interval
        """
        span = self._span(start, end, max_gap)
        if span is None:
            return None
        total = np.array(_transposed(*_integrated(*span, self._bias))).T
        return self.camera_from_imu @ total @ self.camera_from_imu.T

    def _span(self, start: float, end: float, max_gap: float) -> Optional[tuple]:
        """
        Return the samples around an interval and its ends in IMU time, if covered.

        The interval is integrated between its ends and the samples strictly inside it: the
        samples returned are one before each of those edges and one after the last.
        """
        start, end = start + self.time_offset, end + self.time_offset
        # The samples in [start, end] and one either side, if any.
        kept = self._stamps
        first = bisect.bisect_right(kept, start) - 1
        last = bisect.bisect_left(kept, end) + 1
        if first < 0 or last > len(kept) or last - first < 2:
            return None
        stamps, rates = kept[first:last], self._rates[first:last]
        # No gap between the edges is longer than the interval.
        if end - start > max_gap:
            edges = [start, *stamps[1:-1], end]
            if max(later - earlier for earlier, later in zip(edges, edges[1:])) > max_gap:
                return None
        return stamps, rates, start, end

    def image_homography(self, start: float, end: float, intrinsics: np.ndarray,
                         max_gap: float) -> Optional[np.ndarray]:
        """
        Return the pixel homography ``cur_from_prev`` of the rotation between two frames.

        :param start: the previous frame's stamp
        :param end: the current frame's stamp
        :param intrinsics: 3x3 ``K`` of the images
        :param max_gap: the longest interval between samples integrated over, seconds
        :return: ``K Dᵀ K⁻¹``, or None when the samples do not cover the interval
        """
        span = self._span(start, end, max_gap)
        if span is None:
            return None
        # K Dᵀ K⁻¹ with D = C S Cᵀ: (K C) Sᵀ (Cᵀ K⁻¹), the outer two computed once.
        key, mount = (intrinsics.dtype, intrinsics.tobytes()), self.camera_from_imu
        if self._pixels is None or self._pixels[1] is not mount or self._pixels[0] != key:
            matrix = np.asarray(intrinsics, dtype=np.float64)
            self._pixels = (key, mount, _rows(matrix @ mount),
                            _rows(mount.T @ np.linalg.inv(matrix)))
        _, _, before, after = self._pixels
        turned = _product(_transposed(*_integrated(*span, self._bias)), after)
        return np.array(_product(before, turned))


def _floats(rate: Sequence[float]) -> Tuple[float, float, float]:
    """Return a 3-vector as three floats (a 3-element array of any shape too)."""
    if rate.__class__ is tuple and len(rate) == 3:
        x, y, z = rate
        if x.__class__ is float and y.__class__ is float and z.__class__ is float:
            return rate  # the common case, kept as it is: no new tuple
    if isinstance(rate, np.ndarray):
        rate = rate.reshape(3).tolist()
    x, y, z = rate
    return float(x), float(y), float(z)


def _integrated(stamps: List[float], rates: List[Tuple[float, ...]], start: float, end: float,
                bias: Tuple[float, float, float]) -> Tuple[float, float, float, float]:
    """
    Integrate rates, linear between samples, from ``start`` to ``end``.

    The edges are the two ends and the samples strictly between them. Each interval between
    two edges turns by the exponential of its middle rate times its length (exact for a
    constant rate), composed as unit quaternions in floats; between two samples the middle
    rate is their mean, the cheap case every interval but the first and the last takes.

    :param stamps: the samples' times: one at or before ``start``, those inside, one at or
        after ``end``
    :param rates: their rates
    :param start: the interval's start (IMU time)
    :param end: its end
    :param bias: the rate bias taken off every rate
    :return: the quaternion ``(w, x, y, z)`` (not normalised) of the product ``S₁ S₂ … Sₙ``
        of the intervals' rotations, in time order
    """
    if len(stamps) == 2:
        return _turn(stamps[0], stamps[1], rates[0], rates[1], start, end, bias)
    sqrt, sin, cos = math.sqrt, math.sin, math.cos
    w, qx, qy, qz = _turn(stamps[0], stamps[1], rates[0], rates[1], start, stamps[1], bias)
    d0, d1, d2 = (2.0 * offset for offset in bias)
    before, (r0, r1, r2) = stamps[1], rates[1]
    for after, (n0, n1, n2) in zip(stamps[2:-1], rates[2:-1]):
        length = (after - before) * 0.5
        vx, vy, vz = (r0 + n0 - d0) * length, (r1 + n1 - d1) * length, (r2 + n2 - d2) * length
        angle = sqrt(vx * vx + vy * vy + vz * vz)
        sine = sin(0.5 * angle) / angle if angle > 1e-8 else 0.5
        c, x, y, z = cos(0.5 * angle), vx * sine, vy * sine, vz * sine
        w, qx, qy, qz = (w * c - qx * x - qy * y - qz * z, w * x + qx * c + qy * z - qz * y,
                         w * y - qx * z + qy * c + qz * x, w * z + qx * y - qy * x + qz * c)
        before, r0, r1, r2 = after, n0, n1, n2
    c, x, y, z = _turn(before, stamps[-1], (r0, r1, r2), rates[-1], before, end, bias)
    return (w * c - qx * x - qy * y - qz * z, w * x + qx * c + qy * z - qz * y,
            w * y - qx * z + qy * c + qz * x, w * z + qx * y - qy * x + qz * c)


def _turn(before: float, after: float, first: Tuple[float, ...], second: Tuple[float, ...],
          earlier: float, later: float,
          bias: Tuple[float, float, float]) -> Tuple[float, float, float, float]:
    """Return the quaternion of ``[earlier, later]``, within samples at ``before``, ``after``."""
    share = ((earlier + later) * 0.5 - before) / (after - before)
    length = later - earlier
    (r0, r1, r2), (n0, n1, n2), (b0, b1, b2) = first, second, bias
    vx = (r0 + (n0 - r0) * share - b0) * length
    vy = (r1 + (n1 - r1) * share - b1) * length
    vz = (r2 + (n2 - r2) * share - b2) * length
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    sine = math.sin(0.5 * angle) / angle if angle > 1e-8 else 0.5
    return math.cos(0.5 * angle), vx * sine, vy * sine, vz * sine


def _transposed(w: float, x: float, y: float, z: float) -> _Rows:
    """Return the transpose of a quaternion's rotation matrix (normalised first), in rows."""
    scale = 2.0 / (w * w + x * x + y * y + z * z)
    wx, wy, wz = scale * w * x, scale * w * y, scale * w * z
    xx, xy, xz = scale * x * x, scale * x * y, scale * x * z
    yy, yz, zz = scale * y * y, scale * y * z, scale * z * z
    return ((1.0 - yy - zz, xy + wz, xz - wy), (xy - wz, 1.0 - xx - zz, yz + wx),
            (xz + wy, yz - wx, 1.0 - xx - yy))


def _rows(matrix: np.ndarray) -> _Rows:
    """Return a 3x3 matrix as rows of floats."""
    return tuple(map(tuple, matrix.tolist()))


def _product(left: _Rows, right: _Rows) -> _Rows:
    """Return the product of two 3x3 matrices given in rows of floats."""
    (a0, a1, a2), (a3, a4, a5), (a6, a7, a8) = left
    (b0, b1, b2), (b3, b4, b5), (b6, b7, b8) = right
    return ((a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7,
             a0 * b2 + a1 * b5 + a2 * b8),
            (a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7,
             a3 * b2 + a4 * b5 + a5 * b8),
            (a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7,
             a6 * b2 + a7 * b5 + a8 * b8))


def camera_from_imu(config: ImuConfig) -> np.ndarray:
    """
    Return the rotation taking IMU-frame vectors to the camera's optical frame.

    :param config: the camera's pose in the IMU frame (fixed-axis roll, pitch, yaw)
    :return: 3x3 ``camera_from_imu``
    """
    roll, pitch, yaw = config.camera_roll, config.camera_pitch, config.camera_yaw
    imu_from_camera = (rotation_about(2, yaw) @ rotation_about(1, pitch)
                       @ rotation_about(0, roll))
    return imu_from_camera.T
