"""Compensation: warp the delayed frame by the correction, hiding or filling the borders."""

from typing import Tuple

import cv2
import numpy as np

from .config import CompensationConfig
from .geometry import image_center, Motion

_BORDER_MODES = {'crop_zoom': cv2.BORDER_REPLICATE, 'black': cv2.BORDER_CONSTANT,
                 'replicate': cv2.BORDER_REPLICATE, 'reflect': cv2.BORDER_REFLECT}
_CLAMP_STEPS = 12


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
        self._zoom = Motion(scale=config.zoom)
        self._corners = ((0, 0), (width - 1, 0), (0, height - 1), (width - 1, height - 1))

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
        return correction, self._matrix(correction)[:2].copy()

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

    def _matrix(self, correction: Motion) -> np.ndarray:
        return correction.then(self._zoom).matrix(self._center)

    def _covers(self, correction: Motion) -> bool:
        """Tell whether every output corner maps back inside the input frame."""
        matrix = self._zoom.inverse().then(correction.inverse()).matrix(self._center)
        (a, b, c), (d, e, f) = matrix[:2].tolist()
        width, height = self._size
        tolerance = 1e-6
        for x, y in self._corners:
            source_x, source_y = a * x + b * y + c, d * x + e * y + f
            if not (-tolerance <= source_x <= width - 1 + tolerance
                    and -tolerance <= source_y <= height - 1 + tolerance):
                return False
        return True
