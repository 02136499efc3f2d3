"""
The gyro's time offset and mount, found by matching its rotation with the visual one.

Each frame vision measured gives the camera's rotation between two stamps: the similarity's
``tx``, ``ty`` and ``theta`` map back to a rotation vector through the Jacobian of
:func:`.camera_motion.rotation_motion` at the identity (the fit over the image that turns the
gyro's rotation into the stabilizer's motion, inverted). The gyro gives the same rotation over
the same interval moved by the offset. As Gyroflow's sync does, the offset is searched over a
span of recent frames: a coarse scan of the range, then a parabola through the cost about its
lowest point for the sub-millisecond value. Both sides are turned into mean rates over each
interval with their mean over the span removed (a constant gyro bias drops out), and the cost
at an offset is what remains of vision after the best rotation of the gyro's rates onto it (the
orthogonal Procrustes fit): so the offset is found whatever the mount, and the fitted rotation,
set against the configured ``camera_from_imu``, tells a wrong mount.
"""

from collections import deque
from dataclasses import dataclass, replace
import math
from typing import Any, Deque, Dict, Optional, Tuple

import numpy as np

from .camera_motion import rotation_about, rotation_motion, rotation_vector
from .geometry import Center, Motion
from .gyro import Gyro

# Frames kept for the search, and the fewest a first estimate needs.
SPAN = 120
MIN_FRAMES = 45
# The search re-runs every this many frames added (the cost is paid once per run), four
# times as often until it converges (and twice as seldom after each that found nothing).
EVERY = 60
COARSE_STEP = 0.004  # s between the offsets of the coarse scan
# The parabola is fitted to the cost at these offsets about the coarse minimum.
FINE_STEP = 0.0005
_FINE_POINTS = 17
_FINE_HALF = FINE_STEP * (_FINE_POINTS // 2)
# Below this spread of the visual rate (rad/s, per axis summed) the camera is too still.
_MIN_MOTION = 0.02
# The least share of the visual rate the fitted gyro explains for an estimate to count.
_MIN_EXPLAINED = 0.5
# A mount is wrong when the fitted one is this far off (deg) and fits this much better.
_MOUNT_ANGLE = 30.0
_MOUNT_GAIN = 2.0
# Two consecutive estimates this close (s) make the offset converged; from then on the scan
# covers only this much (s) either side of the last one.
_CONVERGED = 0.001
_FOLLOW = 0.012
_PROBE = 1e-3  # rad, the rotation the Jacobian is taken over
# The longest wait (frames added) between searches after searches that found nothing: a gyro
# that does not explain the video (another camera's, a wrong topic) costs little then.
_LONGEST_WAIT = 2 * EVERY


class MountStatus:
    """What the data say of the configured ``camera_from_imu``."""

    UNKNOWN = 'unknown'
    OK = 'ok'
    WRONG = 'wrong'


@dataclass(frozen=True)
class SyncReport:
    """
    The last estimate of the gyro's time offset and how gyro and vision agree there.

    ``offset`` (s) is what to add to a frame stamp for the IMU time, nan before a first
    estimate; ``converged`` is whether the last two estimates agree within 1 ms. Per camera
    axis (x: pitch, y: yaw, z: roll), ``correlation`` is that of the gyro's rate under the
    configured mount with the visual one, and ``residual`` the RMS of their difference
    (rad/s). ``mount`` is one of :class:`MountStatus`; ``mount_error`` is the angle (deg)
    between the configured mount and the one fitted to the data, and ``fitted_camera_from_imu``
    that fit. ``frames`` counts the frame intervals the estimate used, ``estimates`` the
    estimates made and ``wrong_mounts`` those that found the mount wrong. ``in_use`` is the
    offset the gyro is integrated under now (the stabilizer fills it in).
    """

    offset: float = math.nan
    converged: bool = False
    frames: int = 0
    correlation: Tuple[float, float, float] = (math.nan,) * 3
    residual: Tuple[float, float, float] = (math.nan,) * 3
    mount: str = MountStatus.UNKNOWN
    mount_error: float = math.nan
    fitted_camera_from_imu: Optional[np.ndarray] = None
    estimates: int = 0
    wrong_mounts: int = 0
    in_use: float = math.nan

    def figures(self) -> Dict[str, Any]:
        """
        Return the report for people: ms, deg, rounded, nan as None (JSON-ready).

        :return: ``time_offset_ms`` (in use), ``found_offset_ms``, ``offset_converged``,
            ``agreement`` and ``residual_rad_s`` (x, y, z), ``mount``, ``mount_error_deg``,
            ``mount_wrong`` (estimates that found it wrong) and ``estimates``
        """
        return {
            'time_offset_ms': _rounded(self.in_use * 1e3, 3),
            'found_offset_ms': _rounded(self.offset * 1e3, 3),
            'offset_converged': self.converged,
            'agreement': [_rounded(value, 3) for value in self.correlation],
            'residual_rad_s': [_rounded(value, 4) for value in self.residual],
            'mount': self.mount, 'mount_error_deg': _rounded(self.mount_error, 1),
            'mount_wrong': self.wrong_mounts, 'estimates': self.estimates,
        }


def _rounded(value: float, digits: int) -> Optional[float]:
    return round(float(value), digits) if math.isfinite(value) else None


class OffsetSync:
    """Collect the visual rotations of measured frames and search the gyro's offset."""

    def __init__(self, center: float, search: float, camera_from_imu: np.ndarray) -> None:
        """
        Start with no frames.

        :param center: the offset (s) the search is centred on: the configured one
        :param search: half the width (s) of the range searched
        :param camera_from_imu: the configured mount, judged against the data
        """
        self.center, self.search = float(center), float(search)
        self.camera_from_imu = np.asarray(camera_from_imu, dtype=np.float64)
        # Rows of (start, end, x, y, z): each interval's visual mean rate, camera frame.
        self._frames: Deque[Tuple[float, ...]] = deque(maxlen=SPAN)
        self._added = 0
        # Searches in a row that scanned and found nothing: each doubles the wait for the next.
        self._misses = 0
        # The last K and centre's key and the inverse Jacobian of rotation_motion there.
        self._jacobian: Tuple[Any, Tuple[Tuple[float, ...], ...]] = (None, ())
        self.report = SyncReport()

    def observe(self, gyro: Gyro, start: float, end: float, motion: Motion,
                intrinsics: np.ndarray, center: Center) -> Optional[SyncReport]:
        """
        Keep a measured frame's rotation when there is a gyro; search when due.

        :param gyro: the gyro, under the offset in use
        :param start: the previous frame's stamp
        :param end: this frame's stamp
        :param motion: the measured ``cur_from_prev`` between them
        :param intrinsics: 3x3 ``K`` of the images
        :param center: the image centre the motion is about
        :return: a new report when a search ran and found the offset, else None
        """
        if len(gyro) < 2:
            return None
        self.add(start, end, motion, intrinsics, center)
        if not self.due() or not gyro.reaches(end):
            return None
        # The samples any offset searched reaches, no more: copying all costs more than the search.
        samples = gyro.samples(self._frames[0][0] + self.center - self.search,
                               self._frames[-1][1] + self.center + self.search)
        return self.estimate(*samples, end + gyro.time_offset)

    def add(self, start: float, end: float, motion: Motion, intrinsics: np.ndarray,
            center: Center) -> None:
        """
        Keep one frame's visual rotation.

        :param start: the previous frame's stamp
        :param end: this frame's stamp
        :param motion: the measured ``cur_from_prev`` between them
        :param intrinsics: 3x3 ``K`` of the images
        :param center: the image centre the motion is about
        """
        frames = self._frames
        if not end > start or (frames and start < frames[-1][0]):
            frames.clear()
        key = (intrinsics.tobytes(), *center)
        if self._jacobian[0] != key:
            self._jacobian = (key, _inverse_jacobian(intrinsics, center))
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = self._jacobian[1]
        tx, ty, theta, interval = motion.tx, motion.ty, motion.theta, end - start
        frames.append((start, end, (x0 * tx + x1 * ty + x2 * theta) / interval,
                       (y0 * tx + y1 * ty + y2 * theta) / interval,
                       (z0 * tx + z1 * ty + z2 * theta) / interval))
        self._added += 1

    def due(self) -> bool:
        """Tell whether enough frames came since the last search for a new one."""
        every = EVERY if self.report.converged else EVERY // 4
        every = min(every << self._misses, _LONGEST_WAIT)
        return len(self._frames) >= MIN_FRAMES and self._added >= every

    def estimate(self, stamps: np.ndarray, rates: np.ndarray,
                 reach: float) -> Optional[SyncReport]:
        """
        Search the offset on the frames whose whole range the gyro's samples cover.

        Only samples up to ``reach`` are used, so the result does not depend on how far
        ahead of the frames the samples happened to arrive.

        :param stamps: the gyro's sample stamps (IMU time), increasing
        :param rates: its rates, IMU frame, Nx3
        :param reach: IMU time the samples are known to reach (the current frame's)
        :return: the new report (also kept as ``report``), or None when the frames or
            samples do not allow one
        """
        if len(stamps) < 2 or not self._frames:
            return None
        frames = np.array(self._frames)
        high, low = self.center + self.search, self.center - self.search
        frames = frames[(frames[:, 1] + high <= min(reach, stamps[-1]))
                        & (frames[:, 0] + low >= stamps[0])]
        if len(frames) < MIN_FRAMES:
            return None  # tried again at the next frame
        self._added = 0
        vision = frames[:, 2:] - frames[:, 2:].mean(axis=0)
        if np.sqrt((vision ** 2).mean(axis=0)).sum() < _MIN_MOTION:
            return None
        first = max(int(np.searchsorted(stamps, frames[0, 0] + low)) - 1, 0)
        last = int(np.searchsorted(stamps, frames[-1, 1] + high)) + 1
        report = self._search(_integral(stamps[first:last], rates[first:last]), frames,
                              vision, low, high)
        self._misses = 0 if report is not None else min(self._misses + 1, 8)
        return report

    def _search(self, integral: Tuple[np.ndarray, np.ndarray], frames: np.ndarray,
                vision: np.ndarray, low: float, high: float) -> Optional[SyncReport]:
        """Scan the offsets from ``low`` to ``high``, refine the best; report it if it fits."""
        following = self.report.converged  # then only the scan about the last offset
        if following:
            low = max(low, self.report.offset - _FOLLOW)
            high = min(high, self.report.offset + _FOLLOW)
        offsets = np.linspace(low, high, int(round((high - low) / COARSE_STEP)) + 1)
        costs = _costs(_gyro_rates(integral, frames, offsets), vision)
        best = int(np.argmin(costs))
        if best in (0, len(offsets) - 1):  # the offset may lie beyond the range
            if following:  # it moved: scan the whole range again next time
                self.report = replace(self.report, converged=False)
            return None
        offset = _refine(integral, frames, vision, float(offsets[best]))
        if offset is None:
            return None
        return self._judge(integral, frames, vision, offset)

    def _judge(self, integral: Tuple[np.ndarray, np.ndarray], frames: np.ndarray,
               vision: np.ndarray, offset: float) -> Optional[SyncReport]:
        """Report the agreement and the mount at the offset found."""
        gyro = _gyro_rates(integral, frames, np.array([offset]))[0]
        cost = float(_costs(gyro[None], vision)[0])
        spread = float((vision ** 2).sum())
        if cost > (1.0 - _MIN_EXPLAINED) * spread:
            return None  # the gyro does not explain the visual rotation: no estimate
        configured = gyro @ self.camera_from_imu.T
        difference = vision - configured
        fitted = _fitted(gyro, vision)
        error = math.degrees(np.linalg.norm(rotation_vector(fitted @ self.camera_from_imu.T)))
        wrong = error > _MOUNT_ANGLE and (difference ** 2).sum() > _MOUNT_GAIN * cost
        previous = self.report.offset
        self.report = SyncReport(
            offset=offset, converged=bool(abs(offset - previous) <= _CONVERGED),
            frames=len(frames),
            correlation=tuple(_correlation(configured[:, axis], vision[:, axis])
                              for axis in range(3)),
            residual=tuple(np.sqrt((difference ** 2).mean(axis=0)).tolist()),
            mount=MountStatus.WRONG if wrong else MountStatus.OK, mount_error=error,
            fitted_camera_from_imu=fitted, estimates=self.report.estimates + 1,
            wrong_mounts=self.report.wrong_mounts + wrong)
        return self.report


def _refine(integral: Tuple[np.ndarray, np.ndarray], frames: np.ndarray, vision: np.ndarray,
            coarse: float) -> Optional[float]:
    """Fit a parabola to the cost about the coarse minimum; return its vertex, if inside."""
    shifts = FINE_STEP * (np.arange(_FINE_POINTS) - _FINE_POINTS // 2)
    costs = _costs(_gyro_rates(integral, frames, coarse + shifts), vision)
    a, b, _ = np.polyfit(shifts, costs, 2)
    if a <= 0.0:
        return None
    vertex = -b / (2.0 * a)
    return coarse + vertex if abs(vertex) <= _FINE_HALF else None


def _integral(stamps: np.ndarray, rates: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return the running integral of the rates (trapezoids) at the sample stamps."""
    steps = (rates[1:] + rates[:-1]) / 2.0 * np.diff(stamps)[:, None]
    return stamps, np.vstack((np.zeros(3), np.cumsum(steps, axis=0)))


def _gyro_rates(integral: Tuple[np.ndarray, np.ndarray], frames: np.ndarray,
                offsets: np.ndarray) -> np.ndarray:
    """
    Return the gyro's mean rate over each frame interval at each offset, mean removed.

    First order in the rotation (no exponential map): a frame interval's rotation is small,
    and the search needs its shape in time, not its last digit.

    :return: offsets x frames x 3
    """
    stamps, total = integral
    # Consecutive frames share a stamp: interpolate at each stamp once, one axis at a time
    # (numpy gathers single values far faster than rows).
    times, inverse = np.unique(frames[:, :2], return_inverse=True)
    moved = (times[None, :] + offsets[:, None]).ravel()
    after = np.clip(np.searchsorted(stamps, moved), 1, len(stamps) - 1)
    before = after - 1
    weight = (moved - stamps[before]) / (stamps[after] - stamps[before])
    keep = 1.0 - weight
    inverse = inverse.reshape(-1, 2)
    spans = frames[:, 1] - frames[:, 0]
    rates = np.empty((len(offsets), len(frames), 3))
    for axis in range(3):
        column = np.ascontiguousarray(total[:, axis])
        values = (column[before] * keep + column[after] * weight).reshape(len(offsets), -1)
        rates[:, :, axis] = (values[:, inverse[:, 1]] - values[:, inverse[:, 0]]) / spans
    return rates - rates.mean(axis=1, keepdims=True)


def _costs(gyro: np.ndarray, vision: np.ndarray) -> np.ndarray:
    """
    Return what remains of vision's rates after the best rotation of the gyro's onto them.

    The orthogonal Procrustes fit at every offset at once: the residual sum of squares is
    the two sums of squares less twice the sum of the cross matrix's singular values, the
    smallest turned negative when the best orthogonal map would be a reflection.

    :param gyro: OxFx3, mean removed
    :param vision: Fx3, mean removed
    :return: the residual sum of squares per offset
    """
    cross = np.transpose(gyro, (0, 2, 1)) @ vision  # the sum of g vᵀ per offset
    singular = np.linalg.svd(cross, compute_uv=False)
    singular[:, 2] *= np.sign(np.linalg.det(cross))
    return np.einsum('ofi,ofi->o', gyro, gyro) + np.einsum('fi,fi->', vision, vision) \
        - 2.0 * singular.sum(axis=1)


def _fitted(gyro: np.ndarray, vision: np.ndarray) -> np.ndarray:
    """
    Return the rotation of the gyro's rates that best fits vision's (``camera_from_imu``).

    :param gyro: Fx3, mean removed
    :param vision: Fx3, mean removed
    :return: 3x3
    """
    u, _, vt = np.linalg.svd(gyro.T @ vision)
    u[:, 2] *= np.sign(np.linalg.det(u @ vt))
    return (u @ vt).T


def _correlation(first: np.ndarray, second: np.ndarray) -> float:
    norms = float(np.linalg.norm(first) * np.linalg.norm(second))
    return float(first @ second) / norms if norms > 0.0 else math.nan


def _inverse_jacobian(intrinsics: np.ndarray, center: Center) -> Tuple[Tuple[float, ...], ...]:
    """Return the map from a small motion's ``(tx, ty, theta)`` to the rotation vector (rows)."""
    matrix = np.array(intrinsics, dtype=np.float64).reshape(3, 3)
    columns = []
    for axis in range(3):
        motion = rotation_motion(rotation_about(axis, _PROBE), matrix, center)
        columns.append(np.array((motion.tx, motion.ty, motion.theta)) / _PROBE)
    return tuple(map(tuple, np.linalg.inv(np.column_stack(columns)).tolist()))
