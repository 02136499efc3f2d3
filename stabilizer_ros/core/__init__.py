"""
The ROS-free stabilization core (numpy and OpenCV only).

Geometry convention, followed by every module:

- Pixel coordinates are ``(x, y)``: x to the right, y down, ``(0, 0)`` the centre of the
  top-left pixel. Matrices are float64, 2x3 or 3x3 homogeneous, and named by what they map:
  ``cur_from_prev`` takes a point of the previous frame to the current frame.
- A :class:`Motion` is a similarity about the image centre ``c = ((w-1)/2, (h-1)/2)``:
  ``x_to - c = scale * R(theta) @ (x_from - c) + (tx, ty)``, with
  ``R(theta) = [[cos, -sin], [sin, cos]]``, so zoom and roll do not leak into tx and ty.
- ``inter_frame`` and ``step`` are ``cur_from_prev``; ``path`` and ``intention`` are
  ``cur_from_reference`` and ``intended_from_reference``, relative to a reference frame that
  moves on every ``REFERENCE_SPAN`` frames; the filter itself works on the window's steps,
  relative to the frame it filters; ``correction`` is ``stabilized_from_raw``;
  ``warp`` is the 2x3 ``output_from_input`` matrix handed to ``cv2.warpAffine``.
- The filter works on ``(log_scale, theta, tx, ty)``.
"""

from .config import (CompensationConfig, EstimationConfig, FreezeConfig, ImuConfig,
                     IntentionConfig, parameter_specs, ParameterSpec, StabilizerConfig)
from .estimation import MotionEstimate
from .frame import StabilizedFrame
from .freeze import FreezeDecision
from .geometry import image_center, Motion
from .stabilizer import Stabilizer

__all__ = [
    'CompensationConfig', 'EstimationConfig', 'FreezeConfig', 'FreezeDecision', 'ImuConfig',
    'IntentionConfig', 'Motion', 'MotionEstimate', 'ParameterSpec', 'StabilizedFrame',
    'Stabilizer', 'StabilizerConfig', 'image_center', 'parameter_specs',
]
