"""
Similarity motions about the image centre and their pixel matrices.

See :mod:`stabilizer_ros.core` for the convention every module follows.
"""

from dataclasses import dataclass
import math
from typing import Tuple

import numpy as np

Center = Tuple[float, float]


@dataclass(frozen=True)
class Motion:
    """
    A 4-parameter similarity taken about the image centre ``c``.

    It maps ``x_from`` to ``x_to`` as ``x_to - c = scale * R(theta) @ (x_from - c) + (tx, ty)``.
    ``theta`` is not wrapped, so a cumulative path may turn past pi and still average correctly.
    """

    scale: float = 1.0
    theta: float = 0.0
    tx: float = 0.0
    ty: float = 0.0

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> 'Motion':
        """
        Build a motion from ``(log_scale, theta, tx, ty)``, the space the filter works in.

        :param vector: four numbers ``(log_scale, theta, tx, ty)``
        :return: the motion
        """
        log_scale, theta, tx, ty = map(float, vector.tolist()
                                       if isinstance(vector, np.ndarray) else vector)
        return cls(math.exp(log_scale), theta, tx, ty)

    def vector(self) -> np.ndarray:
        """
        Return ``(log_scale, theta, tx, ty)`` as float64.

        :return: the motion in the filter's parameter space
        """
        return np.array([math.log(self.scale), self.theta, self.tx, self.ty])

    def linear(self) -> np.ndarray:
        """
        Return the 2x2 linear part ``scale * R(theta)``.

        :return: 2x2 float64 matrix
        """
        cos, sin = math.cos(self.theta), math.sin(self.theta)
        return self.scale * np.array([[cos, -sin], [sin, cos]])

    def then(self, later: 'Motion') -> 'Motion':
        """
        Compose: apply ``self`` first, then ``later`` (``later ∘ self``).

        :param later: the motion applied second
        :return: the composed motion
        """
        cos, sin = later.scale * math.cos(later.theta), later.scale * math.sin(later.theta)
        return Motion(self.scale * later.scale, self.theta + later.theta,
                      cos * self.tx - sin * self.ty + later.tx,
                      sin * self.tx + cos * self.ty + later.ty)

    def inverse(self) -> 'Motion':
        """
        Return the motion that undoes this one.

        :return: the inverse motion
        """
        scale = 1.0 / self.scale
        cos, sin = scale * math.cos(self.theta), scale * math.sin(self.theta)
        return Motion(scale, -self.theta, -(cos * self.tx + sin * self.ty),
                      -(cos * self.ty - sin * self.tx))

    def scaled(self, fraction: float) -> 'Motion':
        """
        Move ``fraction`` of the way from the identity towards this motion in parameter space.

        :param fraction: 0 gives the identity, 1 gives this motion
        :return: the interpolated motion
        """
        # As fraction * vector(), in plain floats.
        return Motion(math.exp(fraction * math.log(self.scale)), fraction * self.theta,
                      fraction * self.tx, fraction * self.ty)

    def matrix(self, center: Center) -> np.ndarray:
        """
        Return the 3x3 float64 pixel matrix of this motion for an image with centre ``center``.

        :param center: ``(cx, cy)`` in pixels, ``((width - 1) / 2, (height - 1) / 2)``
        :return: 3x3 homogeneous matrix mapping ``x_from`` pixels to ``x_to`` pixels
        """
        linear = self.linear()
        c = np.asarray(center, dtype=np.float64)
        result = np.eye(3)
        result[:2, :2] = linear
        result[:2, 2] = c - linear @ c + (self.tx, self.ty)
        return result

    @classmethod
    def from_matrix(cls, matrix: np.ndarray, center: Center) -> 'Motion':
        """
        Take the closest similarity (about ``center``) of a 2x3 or 3x3 pixel matrix.

        For an affine matrix the shear and aspect are dropped: scale is the root of the
        determinant and the angle that of the rotation part.

        :param matrix: 2x3 or 3x3 float pixel matrix mapping ``x_from`` to ``x_to``
        :param center: ``(cx, cy)`` in pixels
        :return: the motion
        """
        # Plain floats: this runs once a frame, and numpy's 2x2 calls cost ten times more.
        (a, b, offset_x), (c, d, offset_y) = np.asarray(matrix, dtype=np.float64)[:2].tolist()
        center_x, center_y = center
        theta = math.atan2(c - b, a + d)
        scale = math.sqrt(max(abs(a * d - b * c), 1e-12))
        return cls(scale, theta, offset_x + a * center_x + b * center_y - center_x,
                   offset_y + c * center_x + d * center_y - center_y)


IDENTITY = Motion()


def image_center(width: int, height: int) -> Center:
    """
    Return the centre of an image in pixel coordinates.

    :param width: image width in pixels
    :param height: image height in pixels
    :return: ``((width - 1) / 2, (height - 1) / 2)``
    """
    return ((width - 1) / 2.0, (height - 1) / 2.0)


def scaled_homography(homography: np.ndarray, factor: float) -> np.ndarray:
    """
    Express a pixel homography in images scaled by ``factor``: ``S H S⁻¹``, ``S = diag(f, f, 1)``.

    :param homography: 3x3, in the full images' pixels
    :param factor: the scaled images' size over the full ones'
    :return: a new 3x3 homography
    """
    (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = np.asarray(homography).tolist()
    return np.array(((h00, h01, h02 * factor), (h10, h11, h12 * factor),
                     (h20 / factor, h21 / factor, h22)))
