"""What the stabilizer hands back for each frame, and why a stream was cut."""

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from .estimation import MotionEstimate
from .freeze import FreezeDecision
from .geometry import Motion


class SegmentBreak(StrEnum):
    """Why the stream was cut into a new segment (the held frames flushed first)."""

    SIZE_CHANGED = 'size_changed'
    STAMP_BACKWARDS = 'stamp_backwards'


class StepSource(StrEnum):
    """Where the step a frame moves the path by comes from."""

    MEASURED = 'measured'
    PREDICTED = 'predicted'
    INTERPOLATED = 'interpolated'
    IDENTITY = 'identity'
    GYRO = 'gyro'
    FUSED = 'fused'


@dataclass(frozen=True)
class StabilizedFrame:
    """
    One output frame and everything known about it.

    ``inter_frame`` is the measured ``cur_from_prev``, kept even when the frame is frozen;
    ``step`` is the ``cur_from_prev`` the path moved by, and ``step_source`` says where it came
    from: ``measured``, ``predicted`` (a frozen frame: the mean of the last kept steps),
    ``interpolated`` (a frozen frame still held when a frame after it was kept: the steps of
    a short gap run evenly from the kept step before it to the one after it, or share the
    motion measured across it, :mod:`.gap`),
    ``gyro`` (vision failed or was rejected and the gyro's rotation stands in: the frame is
    kept, with freeze reason ``gyro``), ``fused`` (measured, and fused with the gyro's
    rotation: :mod:`.gyro_fusion`) or ``identity`` (a repeated frame, or the first).
    ``path`` and ``intention`` are ``cur_from_reference`` and ``intended_from_reference``,
    relative to frame ``reference``: the reference moves on every
    :data:`.stabilizer.REFERENCE_SPAN` frames, so both stay bounded on an unbounded stream (the
    filter itself never uses them). ``correction`` is ``stabilized_from_raw`` as applied,
    ``intention ∘ path⁻¹`` unless the crop clamped it; ``warp`` is the 2x3
    ``output_from_input`` pixel matrix, zoom included. ``tag`` is what the caller passed to
    :meth:`.Stabilizer.push` with the frame, handed back untouched (an adapter carries the
    message header in it, so nothing has to be kept beside the core).
    """

    image: np.ndarray
    index: int
    stamp: float
    inter_frame: Motion
    estimate: MotionEstimate
    freeze: FreezeDecision
    step: Motion
    step_source: str
    reference: int
    path: Motion
    intention: Motion
    correction: Motion
    warp: np.ndarray
    tag: Any = None
