"""
The camera's rotation between two frames from a gyro's stamped angular rates.

Rates are in the IMU's frame, rad/s; ``camera_from_imu`` (3x3) turns them into the camera's
optical frame (x right, y down, z forward). ``time_offset`` is added to a frame's stamp to get
the IMU time of the same instant. Between two frames the rates, linear between samples, are
integrated with the exponential map, giving ``D``, the camera's rotation ``prev_from_cur`` in
the sense of ``world_from_cur = world_from_prev · D``. A static scene point then moves by the
pixel homography ``cur_from_prev = K Dᵀ K⁻¹``, and :func:`rotation_motion` fits the
stabilizer's similarity to it.
"""

from collections import deque
import math
from typing import Deque, Optional, Tuple

import cv2
import numpy as np

from .config import ImuConfig
from .geometry import Center, image_center, Motion

# The optical frame of a camera looking along an FLU body's x axis (REP 103 body, REP 103
# optical: x right, y down, z forward): camera x = -body y, camera y = -body z, camera z = body x.
OPTICAL_FROM_FLU = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
# Samples kept: 10 s at 1 kHz, far more than any frame interval needs.
_KEPT = 10_000
_GRID = 5  # points per side of the grid the similarity is fitted on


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
        self.mount(camera_from_imu, time_offset)
        self._stamps: Deque[float] = deque(maxlen=_KEPT)
        self._rates: Deque[np.ndarray] = deque(maxlen=_KEPT)

    def mount(self, camera_from_imu: np.ndarray, time_offset: float) -> None:
        """
        Set the extrinsic rotation and time offset; the samples kept apply under the new ones.

        :param camera_from_imu: 3x3 rotation taking IMU-frame vectors to the camera's frame
        :param time_offset: seconds added to a frame stamp to give the IMU's time of it
        :raises ValueError: when ``camera_from_imu`` is not a rotation (nothing changes)
        """
        rotation = np.asarray(camera_from_imu, dtype=np.float64)
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3),
                                                       atol=1e-6) \
                or np.linalg.det(rotation) < 0:
            raise ValueError('camera_from_imu must be a 3x3 rotation matrix')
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
        rate = np.asarray(rate, dtype=np.float64).reshape(3)
        if not (math.isfinite(stamp) and np.isfinite(rate).all()) \
                or (self._stamps and stamp <= self._stamps[-1]):
            return False
        self._stamps.append(float(stamp))
        self._rates.append(rate)
        return True

    def recent(self, stamp: float, within: float = 1.0) -> bool:
        """
        Tell whether samples are coming: the last one within ``within`` s of a frame's time.

        :param stamp: a frame stamp
        :param within: seconds
        :return: whether the gyro is live around that frame
        """
        return bool(self._stamps) and abs(stamp + self.time_offset - self._stamps[-1]) < within

    def reaches(self, stamp: float) -> bool:
        """
        Tell whether a sample at or after a frame's time is in (so its interval can be integrated).

        :param stamp: a frame stamp
        :return: whether the last sample is at or after ``stamp`` in IMU time
        """
        return bool(self._stamps) and self._stamps[-1] >= stamp + self.time_offset

    def covers(self, start: float, end: float, max_gap: float = 0.05) -> bool:
        """
        Tell whether the samples span ``[start, end]`` (frame stamps) without a longer gap.

        :param start: the earlier frame's stamp
        :param end: the later frame's stamp
        :param max_gap: the longest interval between samples allowed, seconds
        :return: whether :meth:`rotation` can integrate the interval
        """
        start, end = start + self.time_offset, end + self.time_offset
        stamps = np.fromiter(self._stamps, dtype=np.float64, count=len(self._stamps))
        if stamps.size < 2 or stamps[0] > start or stamps[-1] < end:
            return False
        inside = stamps[(stamps >= start) & (stamps <= end)]
        edges = np.concatenate(([start], inside, [end]))
        return bool(np.diff(edges).max(initial=0.0) <= max_gap)

    def rotation(self, start: float, end: float) -> np.ndarray:
        """
        Integrate the camera's rotation between two frame stamps.

        :param start: the earlier frame's stamp
        :param end: the later frame's stamp
        :return: ``D``, 3x3, with ``world_from_cur = world_from_prev · D``
        :raises ValueError: when the samples do not cover the interval
        """
        if not self.covers(start, end, max_gap=math.inf):
            raise ValueError(f'no gyro samples around {start:.6f}..{end:.6f} s')
        start, end = start + self.time_offset, end + self.time_offset
        stamps = np.fromiter(self._stamps, dtype=np.float64, count=len(self._stamps))
        rates = np.array(self._rates)
        inside = stamps[(stamps > start) & (stamps < end)]
        edges = np.concatenate(([start], inside, [end]))
        middles = (edges[:-1] + edges[1:]) / 2.0
        middle_rates = np.column_stack([np.interp(middles, stamps, rates[:, axis])
                                        for axis in range(3)])
        total = np.eye(3)
        for rate, duration in zip(middle_rates, np.diff(edges)):
            total = total @ cv2.Rodrigues(rate * duration)[0]
        return self.camera_from_imu @ total @ self.camera_from_imu.T

    def image_motion(self, start: float, end: float, intrinsics: np.ndarray,
                     size: Tuple[int, int], max_gap: float) -> Optional[Motion]:
        """
        Return the camera rotation's image motion between two frames, if the samples cover it.

        :param start: the previous frame's stamp
        :param end: the current frame's stamp
        :param intrinsics: 3x3 ``K`` of the images
        :param size: the images' ``(width, height)``
        :param max_gap: the longest interval between samples integrated over, seconds
        :return: the ``cur_from_prev`` motion, or None
        """
        if not self.covers(start, end, max_gap):
            return None
        return rotation_motion(self.rotation(start, end), intrinsics, image_center(*size))


def rotation_motion(prev_from_cur: np.ndarray, intrinsics: np.ndarray,
                    center: Center) -> Motion:
    """
    Fit the similarity ``cur_from_prev`` to the pixel motion of a pure camera rotation.

    :param prev_from_cur: ``D`` from :meth:`Gyro.rotation`
    :param intrinsics: 3x3 ``K`` of the image
    :param center: the image centre (where the similarity is taken about)
    :return: the motion, fitted on a grid over the image (exact for a roll about the axis)
    """
    homography = intrinsics @ prev_from_cur.T @ np.linalg.inv(intrinsics)
    cx, cy = center
    xs, ys = np.meshgrid(np.linspace(0.0, 2.0 * cx, _GRID), np.linspace(0.0, 2.0 * cy, _GRID))
    before = np.column_stack((xs.ravel(), ys.ravel())).reshape(-1, 1, 2)
    after = cv2.perspectiveTransform(before, homography).reshape(-1, 2)
    # Least squares in complex form about the centre: after - c = a (before - c) + b.
    origin = complex(cx, cy)
    z_before = before.reshape(-1, 2) @ (1.0, 1j) - origin
    z_after = after @ (1.0, 1j) - origin
    mean_before, mean_after = z_before.mean(), z_after.mean()
    centred = z_before - mean_before
    a = (np.conj(centred) @ (z_after - mean_after)) / (np.conj(centred) @ centred)
    b = mean_after - a * mean_before
    return Motion(abs(a), math.atan2(a.imag, a.real), b.real, b.imag)


def camera_from_imu(config: ImuConfig) -> np.ndarray:
    """
    Return the rotation taking IMU-frame vectors to the camera's optical frame.

    :param config: the camera's pose in the IMU frame (fixed-axis roll, pitch, yaw)
    :return: 3x3 ``camera_from_imu``
    """
    roll, pitch, yaw = config.camera_roll, config.camera_pitch, config.camera_yaw
    imu_from_camera = _about(2, yaw) @ _about(1, pitch) @ _about(0, roll)
    return imu_from_camera.T


def _about(axis: int, angle: float) -> np.ndarray:
    vector = np.zeros(3)
    vector[axis] = angle
    return cv2.Rodrigues(vector)[0]


def focal_intrinsics(focal: float, width: int, height: int) -> np.ndarray:
    """
    Return ``K`` for a camera known only by its focal length, principal point at the centre.

    :param focal: focal length in pixels
    :param width: image width
    :param height: image height
    :return: 3x3 intrinsics
    """
    return np.array([[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """
    Return a rotation's axis-angle vector (rad): the inverse of the exponential map.

    Exact for the tiny rotations of a sample interval too, which ``cv2.Rodrigues`` rounds to
    zero below about 1e-5 rad.

    :param rotation: 3x3 rotation
    :return: ``(x, y, z)``
    """
    rotation = np.asarray(rotation, dtype=np.float64)
    skew = np.array((rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                     rotation[1, 0] - rotation[0, 1])) / 2.0
    sine = float(np.linalg.norm(skew))
    cosine = (np.trace(rotation) - 1.0) / 2.0
    angle = math.atan2(sine, cosine)
    return skew * (angle / sine if sine > 1e-12 else 1.0)
