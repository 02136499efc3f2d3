"""
How a camera's rotation moves the image, and how that is checked against vision.

A rotation ``D`` (``prev_from_cur``, as :meth:`.gyro.Gyro.rotation` gives it) moves a static
scene point by the pixel homography ``cur_from_prev = K Dᵀ K⁻¹``; :func:`homography_motion`
fits the stabilizer's similarity to a homography on a grid over the image. :func:`agrees` and
:func:`moved_with_camera` compare the gyro's motion with what the images show.
"""

import functools
import math
from typing import Optional, Tuple

import cv2
import numpy as np

from .geometry import Center, Motion, scaled_homography

_GRID = 5  # points per side of the grid the similarity is fitted on


def _inverse(intrinsics: np.ndarray) -> np.ndarray:
    """Return ``K⁻¹``, computed once for each ``K`` (the same camera's, frame after frame)."""
    return _cached_inverse(tuple(intrinsics.ravel().tolist()))


@functools.lru_cache(maxsize=8)
def _cached_inverse(values: Tuple[float, ...]) -> np.ndarray:
    inverse = np.linalg.inv(np.reshape(values, (3, 3)))
    inverse.flags.writeable = False
    return inverse


def rotation_motion(prev_from_cur: np.ndarray, intrinsics: np.ndarray,
                    center: Center) -> Motion:
    """
    Fit the similarity ``cur_from_prev`` to the pixel motion of a pure camera rotation.

    :param prev_from_cur: ``D`` from :meth:`Gyro.rotation`
    :param intrinsics: 3x3 ``K`` of the image
    :param center: the image centre (where the similarity is taken about)
    :return: the motion, fitted on a grid over the image (exact for a roll about the axis)
    """
    return homography_motion(intrinsics @ prev_from_cur.T @ _inverse(intrinsics), center)


def homography_motion(homography: np.ndarray, center: Center) -> Motion:
    """
    Fit a similarity about ``center`` to a pixel homography, on a grid over the image.

    :param homography: 3x3 ``cur_from_prev``
    :param center: the image centre
    :return: the least-squares similarity
    """
    cx, cy = float(center[0]), float(center[1])
    columns, rows, mean_y, norm, mean_before = _grid(cx, cy)
    (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = np.asarray(homography).tolist()
    # Least squares in complex form about the centre: after - c = a (before - c) + b, so
    # ``a = Σ w after`` with the weights ``w = conj(before - mean) / Σ |before - mean|²``
    # (they sum to zero: no centre taken off), ``b = mean(after - c) - a mean(before - c)``.
    # A column's points map as ``(top + slope y) / (bottom + h21 y)``: its sums need only
    # those of 1, y and y² over the denominators.
    sum_x = sum_y = real = imag = 0.0
    for x, dx in columns:
        bottom = h20 * x + h22
        s0 = s1 = s2 = 0.0
        for y, squared in rows:
            w = bottom + h21 * y
            w = 1.0 / w if abs(w) > _EPSILON else 0.0  # as cv2.perspectiveTransform
            s0 += w
            s1 += y * w
            s2 += squared * w
        x_top, y_top = h00 * x + h02, h10 * x + h12
        # Σ after and Σ (y - mean) after over the column.
        across_x, across_y = x_top * s0 + h01 * s1, y_top * s0 + h11 * s1
        down, down_squared = s1 - mean_y * s0, s2 - mean_y * s1
        sum_x += across_x
        sum_y += across_y
        real += dx * across_x + y_top * down + h11 * down_squared
        imag += dx * across_y - x_top * down - h01 * down_squared
    a = complex(real, imag) / norm
    count = _GRID * _GRID
    b = complex(sum_x / count - cx, sum_y / count - cy) - a * mean_before
    return Motion(abs(a), math.atan2(a.imag, a.real), b.real, b.imag)


# The smallest projective denominator cv2.perspectiveTransform divides by (DBL_EPSILON).
_EPSILON = 2.220446049250313e-16


@functools.lru_cache(maxsize=16)
def _grid(cx: float, cy: float) -> Tuple[Tuple[Tuple[float, float], ...],
                                         Tuple[Tuple[float, float], ...], float, float, complex]:
    """
    Return the fitting grid about a centre and the fit's constants.

    :return: the grid's columns, each an ``x`` and its offset from the mean (for the weights);
        its rows, each a ``y`` and its square; the mean ``y``; ``Σ |before - mean|²`` over the
        grid; the mean of ``before - c``
    """
    xs = np.linspace(0.0, 2.0 * cx, _GRID)
    ys = np.linspace(0.0, 2.0 * cy, _GRID)
    mean_x, mean_y = float(xs.mean()), float(ys.mean())
    offsets_x, offsets_y = xs - mean_x, ys - mean_y
    norm = _GRID * float(offsets_x @ offsets_x + offsets_y @ offsets_y)
    columns = tuple(zip(xs.tolist(), offsets_x.tolist()))
    return columns, tuple(zip(ys.tolist(), (ys * ys).tolist())), mean_y, norm, \
        complex(mean_x - cx, mean_y - cy)


def rotation_about(axis: int, angle: float) -> np.ndarray:
    """
    Return the rotation by ``angle`` (rad, right-handed) about one coordinate axis.

    :param axis: 0, 1 or 2 for x, y or z
    :param angle: radians
    :return: 3x3 rotation matrix
    """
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


# How far a measured motion beyond the jump limits may be from the gyro's and still be kept:
# a share of the image size, and of the gyro's own motion (the similarity the tracker fits
# and the one fitted to the rotation's homography differ for a wide turn).
_AGREE_SIZE = 0.02
_AGREE_SHARE = 0.2
_AGREE_ANGLE = 0.01


def agrees(measured: Motion, gyro: Motion, size: Tuple[int, int]) -> bool:
    """
    Tell whether a visual measurement matches the gyro's motion.

    :param measured: the tracker's ``cur_from_prev``
    :param gyro: the gyro's
    :param size: the images' ``(width, height)``
    :return: whether they agree within a share of the image and of the gyro's motion
    """
    width, height = size
    return (abs(measured.tx - gyro.tx) <= _AGREE_SIZE * width + _AGREE_SHARE * abs(gyro.tx)
            and abs(measured.ty - gyro.ty) <= _AGREE_SIZE * height + _AGREE_SHARE * abs(gyro.ty)
            and abs(measured.theta - gyro.theta) <= _AGREE_ANGLE
            and abs(math.log(measured.scale / gyro.scale)) <= _AGREE_ANGLE)


def moved_with_camera(grey: np.ndarray, previous: np.ndarray,
                      predicted: Optional[np.ndarray], size: Tuple[int, int]) -> bool:
    """
    Tell whether a frame that looks repeated moved as the gyro says the camera did.

    A dark or low-contrast frame differs little from the last one even when it moved; a frame
    repeated by a frozen link does not move at all. So with the gyro's homography, the frame
    is a repeat only when it matches the last one better as it is than moved by the gyro.
    """
    if predicted is None:
        return False
    small = scaled_homography(predicted, grey.shape[1] / size[0])
    corners = np.array([[[0.0, 0.0]], [[grey.shape[1] - 1.0, grey.shape[0] - 1.0]]])
    if np.abs(cv2.perspectiveTransform(corners, small) - corners).max() < _REPEAT_MOTION:
        return False  # the camera hardly moved: the two tests cannot be told apart
    height, width = grey.shape
    moved = cv2.warpPerspective(previous, small, (width, height), flags=cv2.INTER_LINEAR)
    inside = cv2.warpPerspective(np.full_like(previous, 255), small, (width, height),
                                 flags=cv2.INTER_NEAREST)
    if cv2.countNonZero(inside) < inside.size // 4:
        return False
    still = cv2.mean(cv2.absdiff(grey, previous), mask=inside)[0]
    return cv2.mean(cv2.absdiff(grey, moved), mask=inside)[0] < still


# Below this motion (estimation-image pixels) a repeat and a still camera look alike.
_REPEAT_MOTION = 0.25
