"""
A generated flight filmed by a purely rotating pinhole camera, with the gyro that flew it.

The camera's attitude follows a slow yaw pan with drone-like jitter in yaw, pitch and roll;
frames are rendered from an all-round (equirectangular) textured scene through ``K`` and the
attitude, so any rotation, however fast, has an exact image. An IMU at ``imu_rate`` measures the
body's angular rate in its own frame (FLU, ``camera_from_imu = OPTICAL_FROM_FLU``) with white
noise, a bias that drifts as a random walk, and a time offset to the frames. Stretches where
vision must fail can be laid over it: ``featureless`` (a flat grey view), ``dark`` (almost black
and motion-blurred) and ``fast_yaw`` (a yaw far beyond what the tracker follows).
"""

from dataclasses import dataclass
import math
from typing import Iterator, List, Sequence, Tuple

import cv2
import numpy as np

from .synthetic import texture
from ..core.camera_motion import focal_intrinsics, rotation_about, rotation_motion, rotation_vector
from ..core.geometry import image_center, Motion
from ..core.gyro import OPTICAL_FROM_FLU

STRETCH_KINDS = ('featureless', 'dark', 'fast_yaw')
_RATE_STEP = 1e-4  # seconds, for the attitude's numerical derivative


@dataclass(frozen=True)
class Stretch:
    """``kind`` (one of :data:`STRETCH_KINDS`) from ``start`` for ``duration`` seconds."""

    kind: str
    start: float
    duration: float

    def covers(self, time: float) -> bool:
        """
        Tell whether an instant lies in the stretch.

        :param time: seconds
        :return: whether ``start <= time < start + duration``
        """
        return self.start <= time < self.start + self.duration


@dataclass(frozen=True)
class ImuNoise:
    """The gyro's errors: white noise per sample, a bias and its random walk (rad/s)."""

    white: float = 0.002
    bias: Tuple[float, float, float] = (0.01, -0.006, 0.004)
    walk: float = 1e-4  # rad/s per square-root second


class RotationFlight:
    """Frames (``frame(i)``, ``stamps``), gyro samples (``imu``) and the truth of a flight."""

    def __init__(self, width: int = 320, height: int = 240, fps: float = 30.0,
                 seconds: float = 10.0, seed: int = 1, imu_rate: float = 400.0,
                 imu_offset: float = 0.0, noise: ImuNoise = ImuNoise(),
                 stretches: Sequence[Stretch] = (), pan_rate: float = 0.08,
                 fast_yaw_rate: float = 4.0) -> None:
        """
        Lay out the flight.

        :param width: frame width in pixels
        :param height: frame height
        :param fps: frame rate
        :param seconds: duration
        :param seed: random seed: the same seed gives the same flight
        :param imu_rate: gyro samples per second
        :param imu_offset: seconds added to a frame's stamp to give the IMU time of it
        :param noise: the gyro's errors
        :param stretches: where vision is made to fail
        :param pan_rate: the intended yaw rate, rad/s
        :param fast_yaw_rate: the extra yaw rate at the height of a ``fast_yaw`` stretch, rad/s
        :raises ValueError: for an unknown stretch kind
        """
        for stretch in stretches:
            if stretch.kind not in STRETCH_KINDS:
                raise ValueError(f'stretch kind {stretch.kind!r}: use one of '
                                 f'{", ".join(STRETCH_KINDS)}')
        self.width, self.height, self.fps = width, height, fps
        self.stretches = tuple(stretches)
        self.intrinsics = focal_intrinsics(0.9 * width, width, height)
        self.imu_offset = imu_offset
        self._pan_rate, self._fast_yaw_rate = pan_rate, fast_yaw_rate
        rng = np.random.default_rng(seed)
        self._jitter = [(rng.uniform(0.002, 0.006), rng.uniform(1.5, 9.0),
                         rng.uniform(0, 2 * math.pi)) for _ in range(9)]
        self.stamps = np.arange(int(round(seconds * fps))) / fps
        self.imu = self._imu(seconds, imu_rate, noise, rng)
        self._scene = texture(*self._scene_size(), rng)
        self._rays = self._pixel_rays()

    def __len__(self) -> int:
        """Return the number of frames."""
        return len(self.stamps)

    def __iter__(self) -> Iterator[Tuple[np.ndarray, float]]:
        """Yield ``(bgr8 frame, stamp)``."""
        for index, stamp in enumerate(self.stamps):
            yield self.frame(index), float(stamp)

    # -- the attitude ---------------------------------------------------------------------

    def angles(self, time: float, jitter: bool = True) -> Tuple[float, float, float]:
        """
        Return the attitude as angles about the camera's x (pitch), y (yaw) and z (roll).

        :param time: seconds
        :param jitter: whether to include the jitter (False: the intended attitude)
        :return: ``(pitch, yaw, roll)`` in rad
        """
        yaw = self._pan_rate * time + sum(self._fast_yaw(stretch, time)
                                          for stretch in self.stretches
                                          if stretch.kind == 'fast_yaw')
        pitch = roll = 0.0
        if jitter:
            shakes = [a * math.sin(2 * math.pi * f * time + p) for a, f, p in self._jitter]
            pitch, yaw, roll = sum(shakes[0:3]), yaw + sum(shakes[3:6]), sum(shakes[6:9])
        return pitch, yaw, roll

    def world_from_camera(self, time: float, jitter: bool = True) -> np.ndarray:
        """
        Return the camera's attitude as a rotation.

        :param time: seconds
        :param jitter: whether to include the jitter
        :return: 3x3 ``world_from_camera``
        """
        pitch, yaw, roll = self.angles(time, jitter)
        return rotation_about(1, yaw) @ rotation_about(0, pitch) @ rotation_about(2, roll)

    def camera_rate(self, time: float) -> np.ndarray:
        """
        Return the true angular rate in the camera's frame.

        :param time: seconds
        :return: ``(x, y, z)`` rad/s
        """
        before = self.world_from_camera(time - _RATE_STEP / 2)
        after = self.world_from_camera(time + _RATE_STEP / 2)
        return rotation_vector(before.T @ after) / _RATE_STEP

    def _fast_yaw(self, stretch: Stretch, time: float) -> float:
        """Yaw added by a fast-yaw stretch: a raised-cosine rate, its integral."""
        progress = min(max((time - stretch.start) / stretch.duration, 0.0), 1.0)
        turn = self._fast_yaw_rate * stretch.duration / 2.0
        return turn * (progress - math.sin(2 * math.pi * progress) / (2 * math.pi))

    # -- the truth ------------------------------------------------------------------------

    def true_inter_frame(self, jitter: bool = True) -> List[Motion]:
        """
        Return each frame's true ``cur_from_prev`` similarity (identity for the first).

        :param jitter: False for the intended motion
        :return: one motion per frame
        """
        center = image_center(self.width, self.height)
        motions = [Motion()]
        for before, after in zip(self.stamps[:-1], self.stamps[1:]):
            prev_from_cur = self.world_from_camera(before, jitter).T @ \
                self.world_from_camera(after, jitter)
            motions.append(rotation_motion(prev_from_cur, self.intrinsics, center))
        return motions

    def in_stretch(self, index: int) -> str:
        """
        Name the stretch a frame lies in.

        :param index: frame index
        :return: its kind, or ``''``
        """
        return next((s.kind for s in self.stretches if s.covers(self.stamps[index])), '')

    # -- the IMU --------------------------------------------------------------------------

    def _imu(self, seconds: float, rate: float, noise: ImuNoise,
             rng: np.random.Generator) -> np.ndarray:
        """Return the gyro samples: rows of ``(imu stamp, x, y, z)``, IMU frame, rad/s."""
        stamps = np.arange(0.0, seconds + 0.5, 1.0 / rate) - 0.25 + self.imu_offset
        imu_from_camera = OPTICAL_FROM_FLU.T
        true = np.array([imu_from_camera @ self.camera_rate(stamp - self.imu_offset)
                         for stamp in stamps])
        walk = np.cumsum(rng.normal(0.0, noise.walk / math.sqrt(rate), true.shape), axis=0)
        measured = true + np.array(noise.bias) + walk + rng.normal(0.0, noise.white, true.shape)
        return np.column_stack((stamps, measured))

    # -- the frames -----------------------------------------------------------------------

    def _scene_size(self) -> Tuple[int, int]:
        focal = self.intrinsics[0, 0]
        return int(round(2 * math.pi * focal)), int(round(math.pi * focal))

    def _pixel_rays(self) -> np.ndarray:
        xs, ys = np.meshgrid(np.arange(self.width, dtype=np.float64),
                             np.arange(self.height, dtype=np.float64))
        pixels = np.stack((xs, ys, np.ones_like(xs)), axis=-1)
        return pixels @ np.linalg.inv(self.intrinsics).T

    def frame(self, index: int) -> np.ndarray:
        """
        Render one frame.

        :param index: frame index
        :return: HxWx3 uint8 (bgr8)
        """
        time = float(self.stamps[index])
        kind = self.in_stretch(index)
        if kind == 'featureless':
            rng = np.random.default_rng(index)
            grey = np.clip(128 + rng.normal(0.0, 1.0, (self.height, self.width)), 0, 255)
            return cv2.cvtColor(grey.astype(np.uint8), cv2.COLOR_GRAY2BGR)
        rays = self._rays @ self.world_from_camera(time).T
        longitude = np.arctan2(rays[..., 0], rays[..., 2])
        latitude = np.arctan2(rays[..., 1], np.hypot(rays[..., 0], rays[..., 2]))
        scene_width, scene_height = self._scene_size()
        map_x = ((longitude / (2 * math.pi)) % 1.0 * scene_width).astype(np.float32)
        map_y = ((latitude / math.pi + 0.5) * scene_height).astype(np.float32)
        image = cv2.remap(self._scene, map_x, map_y, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_WRAP)
        if kind == 'dark':
            blurred = cv2.blur(image, (15, 1))
            image = cv2.convertScaleAbs(blurred, alpha=0.12)
        return image
