"""
The calibration of the stabilized image: the camera's ``camera_info`` moved by a frame's warp.

A stabilized frame is its source warped by ``A``, the 3x3 ``output_from_input`` pixel matrix
(correction and zoom). For a rectified image (``D`` zero) the projection is then exactly
``P' = A·P``. ``K`` is kept upper triangular as ROS requires: ``A·K`` is split into
``K'·Q`` (an RQ decomposition), ``Q`` being a rotation about the optical axis, which goes into
the rectification, ``R' = R·Qᵀ``, so rectifying the stabilized image with ``K', D, R', P'``
maps it onto itself. ``D``, the size, binning and ROI are unchanged. For a distorted image the
result is exact for a radially symmetric model (``plumb_bob``'s k1, k2, k3, ``equidistant``),
since those commute with a rotation about the optical axis, and approximate for tangential
terms (p1, p2) and rational models.
"""

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from . import conversions

CAMERA_INFO = 'camera_info'
# How many calibrations, by stamp, are kept to pair with the frames still held.
_KEPT = 256


@dataclass(frozen=True)
class Calibration:
    """The stabilized image's ``K``, ``R`` and ``P`` (3x3, 3x3 and 3x4 float64)."""

    k: np.ndarray
    r: np.ndarray
    p: np.ndarray


def sibling_camera_info(image_topic: str) -> str:
    """
    Name the camera_info topic of an image topic, as image_transport does.

    :param image_topic: a resolved image topic, e.g. ``/cam/image_raw`` (or its
        ``/compressed`` transport)
    :return: e.g. ``/cam/camera_info``
    """
    base = image_topic[:-len('/compressed')] if image_topic.endswith('/compressed') \
        else image_topic
    namespace, _, _ = base.rpartition('/')
    return f'{namespace}/{CAMERA_INFO}' if namespace or base.startswith('/') else CAMERA_INFO


def stabilized_calibration(info: Any, warp: np.ndarray) -> Calibration:
    """
    Move a camera's calibration by a frame's warp.

    :param info: the camera's ``sensor_msgs/CameraInfo`` (any library's class)
    :param warp: 2x3 or 3x3 ``output_from_input`` pixel matrix of the published image
    :return: the stabilized image's ``K``, ``R`` and ``P``
    """
    output_from_input = _full_resolution(_square(warp), info)
    k = np.asarray(info.k, dtype=np.float64).reshape(3, 3)
    r = np.asarray(info.r, dtype=np.float64).reshape(3, 3)
    p = np.asarray(info.p, dtype=np.float64).reshape(3, 4)
    if not np.any(k):
        # An uncalibrated camera (K all zero, as camera_info_manager sends) stays uncalibrated.
        return Calibration(k, r, output_from_input @ p)
    intrinsics, rotation = _rq(output_from_input @ k)
    return Calibration(intrinsics, r @ rotation.T, output_from_input @ p)


def _square(warp: np.ndarray) -> np.ndarray:
    matrix = np.eye(3)
    matrix[:2] = np.asarray(warp, dtype=np.float64)[:2]
    return matrix


def _full_resolution(warp: np.ndarray, info: Any) -> np.ndarray:
    """Express a warp of the published image in the full-resolution pixels ``K, P`` use."""
    binning_x = max(int(info.binning_x), 1)
    binning_y = max(int(info.binning_y), 1)
    roi = info.roi
    if binning_x == binning_y == 1 and not roi.x_offset and not roi.y_offset:
        return warp
    published_from_full = _published_from_full(info)
    return np.linalg.inv(published_from_full) @ warp @ published_from_full


def _published_from_full(info: Any) -> np.ndarray:
    binning_x = max(int(info.binning_x), 1)
    binning_y = max(int(info.binning_y), 1)
    roi = info.roi
    return np.array([[1.0 / binning_x, 0.0, -roi.x_offset / binning_x],
                     [0.0, 1.0 / binning_y, -roi.y_offset / binning_y], [0.0, 0.0, 1.0]])


def _rq(matrix: np.ndarray) -> tuple:
    """Split a 3x3 matrix into upper triangular (positive diagonal) times a rotation."""
    flip = np.flipud(np.eye(3))
    q, r = np.linalg.qr((flip @ matrix).T)
    upper = flip @ r.T @ flip
    rotation = flip @ q.T
    signs = np.diag(np.sign(np.diag(upper)))
    upper, rotation = upper @ signs, signs @ rotation
    return upper / upper[2, 2], rotation


class CameraInfoBuffer:
    """
    The camera's latest calibrations, to pair each frame with the one of its stamp.

    ``mismatched`` counts the frames whose calibration was for another image size (none is
    published for them); ``problem`` says why the last one was.
    """

    def __init__(self) -> None:
        """Start with none."""
        self._by_stamp: 'OrderedDict[float, Any]' = OrderedDict()
        self.mismatched = 0
        self.problem = ''

    def add(self, info: Any) -> None:
        """
        Keep a camera_info message.

        :param info: the camera's ``sensor_msgs/CameraInfo``
        """
        stamp = conversions.stamp_seconds(info.header.stamp)
        self._by_stamp.pop(stamp, None)
        self._by_stamp[stamp] = info
        while len(self._by_stamp) > _KEPT:
            self._by_stamp.popitem(last=False)

    def latest(self) -> Optional[Any]:
        """
        Return the last calibration received.

        :return: a camera_info message, or None
        """
        return next(reversed(self._by_stamp.values())) if self._by_stamp else None

    def for_frame(self, stamp: float, width: int, height: int) -> Optional[Any]:
        """
        Return the calibration of a frame: the one with its stamp, else the latest received.

        :param stamp: the frame's stamp in seconds
        :param width: the frame's width in pixels
        :param height: the frame's height
        :return: a camera_info message, or None when none was received or it describes
            another image size
        """
        if not self._by_stamp:
            return None
        info = self._by_stamp.get(stamp, next(reversed(self._by_stamp.values())))
        size = published_size(info)
        if size != (width, height):
            self.mismatched += 1
            self.problem = (f'camera_info is for {size[0]}x{size[1]} images, the frame is '
                            f'{width}x{height}: no stabilized camera_info for it')
            return None
        return info


def image_intrinsics(info: Any) -> Optional[np.ndarray]:
    """
    Return ``K`` in the pixels of the published image (after the ROI and binning).

    :param info: a ``sensor_msgs/CameraInfo``
    :return: 3x3 intrinsics, or None for an uncalibrated camera (``K`` all zero)
    """
    k = np.asarray(info.k, dtype=np.float64).reshape(3, 3)
    if not np.any(k):
        return None
    return _published_from_full(info) @ k


def published_size(info: Any) -> tuple:
    """
    Return the size of the images a camera_info describes, after its ROI and binning.

    :param info: a ``sensor_msgs/CameraInfo``
    :return: ``(width, height)``
    """
    roi = info.roi
    width = roi.width if roi.width else info.width
    height = roi.height if roi.height else info.height
    return width // max(int(info.binning_x), 1), height // max(int(info.binning_y), 1)
