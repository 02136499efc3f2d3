"""Compensation: warp the delayed frame by the correction, hiding or filling the borders."""

import math
from typing import Tuple

import cv2
import numpy as np

from .config import CompensationConfig
from .geometry import image_center, Motion
from .intention import Tube

_BORDER_MODES = {'crop_zoom': cv2.BORDER_REPLICATE, 'black': cv2.BORDER_CONSTANT,
                 'replicate': cv2.BORDER_REPLICATE, 'reflect': cv2.BORDER_REFLECT}
_CLAMP_STEPS = 12
# How far outside the input frame, in pixels, a source corner still counts as inside.
_COVER_TOLERANCE = 1e-6
# Fill modes accept a border: the tube reaches this fraction of the frame beyond the crop.
_FILL_ALLOWANCE = 0.1
# The shares of the crop margin that the correction's zoom and roll may take.
_SCALE_SHARE = 0.2
_ROTATION_SHARE = 0.25


class Compensator:
    """Turn a correction into the applied ``output_from_input`` warp and apply it."""

    def __init__(self, config: CompensationConfig, width: int, height: int) -> None:
        """
        Set up for one frame size.

        :param config: the compensation configuration
        :param width: frame width in pixels
        :param height: frame height in pixels
        """
        self._config = config
        self._size = (width, height)
        self._center = image_center(width, height)
        self._corners = ((0, 0), (width - 1, 0), (0, height - 1), (width - 1, height - 1))
        # Each corner's offset from the centre, and the source bounds, as _covers reads them.
        self._corner_offsets = [(x - self._center[0], y - self._center[1])
                                for x, y in self._corners]
        self._source_bounds = (width - 1 + _COVER_TOLERANCE, height - 1 + _COVER_TOLERANCE)
        self.tube = self._tube()

    def warp_for(self, correction: Motion) -> Tuple[Motion, np.ndarray]:
        """
        Return the correction actually applied and its 2x3 ``output_from_input`` matrix.

        In ``crop_zoom`` the correction is shrunk towards the identity until the zoomed output
        sees no pixel from outside the input frame.

        :param correction: the wanted ``stabilized_from_raw`` motion
        :return: the applied correction and the 2x3 float64 warp, zoom included
        """
        if self._config.border == 'crop_zoom' and not self._covers(correction):
            low, high = 0.0, 1.0
            for _ in range(_CLAMP_STEPS):
                middle = (low + high) / 2.0
                low, high = (middle, high) if self._covers(correction.scaled(middle)) \
                    else (low, middle)
            correction = correction.scaled(low)
        return correction, self._matrix(correction)

    def apply(self, image: np.ndarray, warp: np.ndarray) -> np.ndarray:
        """
        Warp ``image`` by ``warp`` with bilinear interpolation, keeping its dtype and channels.

        :param image: HxW or HxWxC array
        :param warp: 2x3 float64 ``output_from_input`` matrix
        :return: the warped image
        """
        warped = cv2.warpAffine(image, warp, self._size, flags=cv2.INTER_LINEAR,
                                borderMode=_BORDER_MODES[self._config.border], borderValue=0)
        return warped.reshape(image.shape)

    def _tube(self) -> Tube:
        """
        Return the correction's bounds that keep the zoomed output inside the input.

        The output's half-size ``(w, h)`` seen through the zoom ``z`` is ``(w, h) / z`` in the
        input; a correction ``(s, theta, t)`` keeps it inside the half-size ``(W, H)`` that
        may be seen (the frame, widened by the allowance in the fill modes) while
        ``|R(-theta) t| <= s (W, H) - ((w c + h |sn|), (w |sn| + h c)) / z`` component-wise.
        The bounds on ``|tx|, |ty|`` are the largest box inside that rotated box.
        """
        zoom = self._config.zoom
        half_width, half_height = self._center
        allowance = 0.0 if self._config.border == 'crop_zoom' else _FILL_ALLOWANCE
        seen_width = half_width + allowance * self._size[0]
        seen_height = half_height + allowance * self._size[1]
        margin_x, margin_y = seen_width - half_width / zoom, seen_height - half_height / zoom
        scale_bound = _SCALE_SHARE * min(margin_x / seen_width, margin_y / seen_height)
        theta_bound = _ROTATION_SHARE * min(margin_x * zoom / half_height,
                                            margin_y * zoom / half_width)

        # Solved for the largest box, the crop's own terms divide out: |tx| <= s (W c - H |sn|)
        # / (c^2 - sn^2) - w / z, and |ty| <= s (H c - W |sn|) / (c^2 - sn^2) - h / z.
        crop_x, crop_y = half_width / zoom, half_height / zoom

        def translation(log_scale: float, theta: float) -> Tuple[float, float]:
            cos, sin = math.cos(theta), abs(math.sin(theta))
            stretch = math.exp(log_scale) / (cos * cos - sin * sin)
            return (max(0.0, stretch * (seen_width * cos - seen_height * sin) - crop_x),
                    max(0.0, stretch * (seen_height * cos - seen_width * sin) - crop_y))

        return Tube(scale_bound, theta_bound, translation, zoom)

    def _matrix(self, correction: Motion) -> np.ndarray:
        """Return the 2x3 ``output_from_input`` of zoom after correction, about the centre."""
        zoom = self._config.zoom
        scale = zoom * correction.scale
        cos, sin = scale * math.cos(correction.theta), scale * math.sin(correction.theta)
        center_x, center_y = self._center
        return np.array([
            [cos, -sin, center_x - cos * center_x + sin * center_y + zoom * correction.tx],
            [sin, cos, center_y - sin * center_x - cos * center_y + zoom * correction.ty]])

    def _covers(self, correction: Motion) -> bool:
        """Tell whether every output corner maps back inside the input frame."""
        zoom = self._config.zoom
        scale = 1.0 / (correction.scale * zoom)
        cos, sin = scale * math.cos(correction.theta), scale * math.sin(correction.theta)
        center_x, center_y = self._center
        right, bottom = self._source_bounds
        shift_x, shift_y = zoom * correction.tx, zoom * correction.ty
        for corner_x, corner_y in self._corner_offsets:
            # input - c = R(-theta) ((output - c) - z t) / (s z)
            offset_x = corner_x - shift_x
            offset_y = corner_y - shift_y
            source_x = cos * offset_x + sin * offset_y + center_x
            source_y = -sin * offset_x + cos * offset_y + center_y
            if not (-_COVER_TOLERANCE <= source_x <= right
                    and -_COVER_TOLERANCE <= source_y <= bottom):
                return False
        return True
