"""The streaming stabilizer: one output frame per input frame, ``window_after`` frames late."""

from collections import Counter, deque
from dataclasses import dataclass, replace
import math
import numbers
import time
from typing import Any, Deque, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .camera_motion import agrees, focal_intrinsics, homography_motion, moved_with_camera
from .compensation import Compensator
from .config import StabilizerConfig
from .estimation import (check_available, EstimateStatus, FIRST_FRAME, make_estimator,
                         MotionEstimate, REPEATED, to_estimation_grey)
from .frame import SegmentBreak, StabilizedFrame, StepSource
from .freeze import FreezeDecision, FreezeDetector, FreezeReason, mean_abs_difference
from .gap import bridge_gap
from .geometry import IDENTITY, image_center, Motion
from .gyro import camera_from_imu, Gyro
from .gyro_fusion import FusionStatus, GyroFusion, tracked_moving
from .gyro_sync import OffsetSync, SyncReport
from .intention import CropAwareIntention, intention_at, PAST_FRAMES, window_size
from .path import StepWindow

STAGES = ('prepare', 'estimate', 'filter', 'warp')
# The reported path and intention start again from the identity every this many frames.
REFERENCE_SPAN = 300
# Frames that may wait for the gyro samples up to their stamp before they are measured.
MAX_GYRO_WAIT = 3
# A failed or rejected frame steps the path by the mean of this many last kept steps.
PREDICTION_STEPS = 5


@dataclass(frozen=True)
class _Pending:
    image: np.ndarray
    index: int
    stamp: float
    estimate: MotionEstimate
    freeze: FreezeDecision
    step: Motion
    step_source: str
    reference: int
    path: Motion
    tag: Any


class _Segment:
    """
    The state of one continuous stream of same-size frames.

    All of it is bounded: the inter-frame steps of the frames the window sees, the last
    corrections output, the last kept steps, and the reported path since the reference.
    """

    def __init__(self, config: StabilizerConfig, image: np.ndarray, first_index: int) -> None:
        height, width = image.shape[:2]
        intention = config.intention
        self.size = (width, height)
        self.signature = (image.shape, image.dtype)
        self.estimator = make_estimator(config.estimation)
        self.detector = FreezeDetector(config.freeze, width, height)
        self.compensator = Compensator(config.compensation, width, height)
        self.smoother = CropAwareIntention(intention) \
            if intention.filter == 'crop_aware' else None
        self.steps = StepWindow(window_size(intention))
        # The last corrections output: ``(log_scale, theta, tx, ty)``, then ``scale e^(i theta)``
        # as its real and imaginary parts.
        self.corrections: Deque[Tuple[float, ...]] = deque(maxlen=PAST_FRAMES)
        self.repeating = False  # whether the last frame output repeated the one before
        self.kept_steps: Deque[np.ndarray] = deque(maxlen=PREDICTION_STEPS)
        self.gap = 0  # how many frames in a row, up to the last, were predicted
        self.emitted = IDENTITY  # the path of the last frame output
        self.pending: Deque[_Pending] = deque()
        self.reference = first_index
        self.path = IDENTITY
        self.grey: Optional[np.ndarray] = None
        self.last_image: Optional[np.ndarray] = None
        self.last_stamp = -math.inf


class Stabilizer:
    """
    Stabilize a stream frame by frame with the paper's method.

    ``push`` measures a frame, detects freezes and returns the frames whose future window is
    complete; ``flush`` returns the rest and ends the stream. A change of frame size, channels
    or dtype, or a stamp going backwards, ends the current segment (its frames are flushed
    first, in the same ``push``) and starts a new one; ``segment_breaks`` counts them by reason.
    ``stage_seconds`` holds the time the last ``push`` spent in each of ``STAGES``.
    The stabilizer keeps a reference to each input image until it has been output.
    """

    def __init__(self, config: Optional[StabilizerConfig] = None) -> None:
        """
        Create a stabilizer.

        :param config: the configuration (defaults to the paper's settings)
        :raises ValueError: when the configured estimation method is unavailable
        """
        self._config = config or StabilizerConfig()
        imu = self._config.imu
        self._gyro = Gyro(camera_from_imu(imu), imu.time_offset)
        self._sync = OffsetSync(imu.time_offset, imu.offset_search, self._gyro.camera_from_imu)
        self._fusion = GyroFusion(imu)
        # The camera's K for the gyro's image motion (its camera_info); None: the focal length.
        self.intrinsics: Optional[np.ndarray] = None
        # The K of imu.focal_length and the images' size, with the two.
        self._focal: Optional[Tuple[Tuple[float, Tuple[int, int]], np.ndarray]] = None
        # Frames waiting for the gyro samples up to their stamp (none without a gyro).
        self._waiting: Deque[Tuple[np.ndarray, float, Any]] = deque()
        self._segment: Optional[_Segment] = None
        self._frames_in = 0
        check_available(self._config.estimation)
        self.segment_breaks: Counter = Counter()
        self.stage_seconds: Dict[str, float] = dict.fromkeys(STAGES, 0.0)

    @property
    def config(self) -> StabilizerConfig:
        """Return the configuration in use."""
        return self._config

    @property
    def gyro_sync(self) -> SyncReport:
        """Return the gyro's time offset found from the data, its agreement and mount."""
        return replace(self._sync.report, in_use=self._gyro.time_offset)

    @property
    def gyro_fusion(self) -> FusionStatus:
        """Return the gyro's bias estimate and its agreement with vision (see GyroFusion)."""
        return self._fusion.status()

    @property
    def frames_in(self) -> int:
        """Return how many frames were accepted: the index the next accepted frame gets."""
        return self._frames_in + len(self._waiting)

    def configure(self, config: StabilizerConfig) -> List[StabilizedFrame]:
        """
        Switch to a new configuration from the next frame on.

        A change of the intention window ends the segment (its frames are flushed and
        returned); other changes keep the path and the frames held.

        :param config: the new configuration
        :return: frames flushed by the change (often none)
        :raises ValueError: when the new estimation method is unavailable (nothing changes)
        """
        estimator = make_estimator(config.estimation)
        flushed = self.flush() if config.intention != self._config.intention else []
        segment = self._segment
        if segment is not None and config.estimation != self._config.estimation:
            segment.grey = to_estimation_grey(segment.last_image, config.estimation.scale)
            segment.estimator = estimator
            estimator.start(segment.grey, segment.size)
        if segment is not None:
            segment.detector.config = config.freeze
            segment.compensator = Compensator(config.compensation, *segment.size)
        if config.imu != self._config.imu:
            imu = config.imu
            self._gyro.mount(camera_from_imu(imu), imu.time_offset)
            self._sync = OffsetSync(imu.time_offset, imu.offset_search,
                                    self._gyro.camera_from_imu)
        self._fusion.config = config.imu
        self._config = config
        return flushed

    def add_rate(self, stamp: float, rate: Sequence[float]) -> bool:
        """
        Add a gyro sample; frames that vision fails or rejects then move by the gyro.

        Add samples as they come, interleaved with the frames. While samples come (one within
        a second of a frame's stamp), a frame is measured at the first push (or flush) that
        finds the samples up to its stamp in, waiting at most :data:`MAX_GYRO_WAIT` frames:
        live and recorded input then give the same result for samples up to that late.
        Without samples, nothing changes.

        :param stamp: the sample's IMU time in seconds (``imu.time_offset`` relates it to
            frame stamps)
        :param rate: angular rate ``(x, y, z)`` in the IMU frame, rad/s
        :return: False (the sample is dropped) when it is not finite or not after the last one
        """
        return self._gyro.add(stamp, rate)

    def push(self, image: np.ndarray, stamp: float, tag: Any = None) -> List[StabilizedFrame]:
        """
        Add a frame; return the frames that are now complete, oldest first.

        :param image: HxW or HxWxC (C in 1, 3, 4) array, uint8 or uint16
        :param stamp: the frame's time in seconds
        :param tag: anything, returned as the output frame's ``tag``
        :return: zero or more stabilized frames
        :raises ValueError: when the image or stamp cannot be used (nothing is changed)
        """
        _check_input(image, stamp)
        self._waiting.append((image, stamp, tag))
        outputs = []
        while self._waiting and (len(self._waiting) > MAX_GYRO_WAIT or
                                 not self._gyro.recent(stamp) or
                                 self._gyro.reaches(self._waiting[0][1])):
            outputs += self._take(*self._waiting.popleft())
        return outputs

    def _take_waiting(self) -> List[StabilizedFrame]:
        outputs = []
        while self._waiting:
            outputs += self._take(*self._waiting.popleft())
        return outputs

    def _take(self, image: np.ndarray, stamp: float, tag: Any) -> List[StabilizedFrame]:
        """Measure a frame and return the frames it completes."""
        self.stage_seconds = dict.fromkeys(STAGES, 0.0)
        outputs = self._break_segment_if_needed(image, stamp)
        start = time.perf_counter()
        segment = self._segment
        predicted, predicted_motion = self._gyro_prediction(segment, stamp)
        grey = to_estimation_grey(image, self._config.estimation.scale)
        prepared = time.perf_counter()
        estimate, difference = self._measure(segment, grey, predicted)
        decision = segment.detector.decide(estimate, stamp, difference)
        gyro = None if predicted is None or not decision.frozen else predicted_motion or \
            homography_motion(predicted, image_center(*segment.size))
        if gyro is not None and decision.reason in _LIMITS and \
                agrees(estimate.motion, gyro, segment.size):
            decision = FreezeDecision(False, FreezeReason.NONE)  # a fast turn, not a jump
        step, source, decision = _gyro_step(segment, decision, gyro) or \
            (*_path_step(segment, estimate, decision), decision)
        if source == StepSource.MEASURED and predicted is not None and self._config.imu.fusion \
                and estimate.span == 1:
            step, source = self._fused_step(segment, estimate, predicted, predicted_motion,
                                            stamp) or (step, source)
        step = self._advance_path(segment, step, source,
                                  estimate.span if source == StepSource.MEASURED else 1)
        if source in (StepSource.MEASURED, StepSource.FUSED) and estimate.span == 1:
            self._sync_gyro(segment, stamp, estimate.motion)
        segment.pending.append(_Pending(image, self._frames_in, stamp, estimate, decision,
                                        step, source, segment.reference, segment.path, tag))
        segment.grey, segment.last_image, segment.last_stamp = grey, image, stamp
        self._frames_in += 1
        measured = time.perf_counter()
        self.stage_seconds['prepare'] = prepared - start
        self.stage_seconds['estimate'] = measured - prepared
        while len(segment.pending) > self._config.intention.window_after:
            outputs.append(self._emit(segment))
        return outputs

    def flush(self) -> List[StabilizedFrame]:
        """
        Return every frame still held and end the stream; the next push starts a new one.

        :return: the remaining frames, oldest first
        """
        return self._take_waiting() + self._end_segment()

    def _end_segment(self) -> List[StabilizedFrame]:
        segment, self._segment = self._segment, None
        outputs = []
        while segment is not None and segment.pending:
            outputs.append(self._emit(segment))
        return outputs

    def _break_segment_if_needed(self, image: np.ndarray,
                                 stamp: float) -> List[StabilizedFrame]:
        segment = self._segment
        reason = None
        if segment is not None and segment.signature != (image.shape, image.dtype):
            reason = SegmentBreak.SIZE_CHANGED
        elif segment is not None and stamp < segment.last_stamp:
            reason = SegmentBreak.STAMP_BACKWARDS
        outputs = []
        if reason is not None:
            self.segment_breaks[reason] += 1
            outputs = self._end_segment()
        if self._segment is None:
            self._segment = _Segment(self._config, image, self._frames_in)
        return outputs

    def _advance_path(self, segment: _Segment, step: Motion, source: str, span: int) -> Motion:
        """Step the path by a frame's step, a kept one first ending a gap (:mod:`.gap`)."""
        kept = segment.kept_steps
        if source in _KEPT:
            step = bridge_gap(segment.pending, segment.steps,
                              kept[-2] if len(kept) > 1 else None, step, span, segment.gap,
                              segment.emitted)
            kept[-1] = step.vector()
            segment.path = segment.pending[-1].path if segment.pending else segment.path
        segment.gap = segment.gap + 1 if source == StepSource.PREDICTED else 0
        segment.steps.append(math.log(step.scale), step.theta, step.tx, step.ty)
        if self._frames_in - segment.reference >= REFERENCE_SPAN:
            segment.reference, segment.path = self._frames_in, IDENTITY
        else:
            segment.path = segment.path.then(step)
        return step

    def _fused_step(self, segment: _Segment, estimate: MotionEstimate, predicted: np.ndarray,
                    predicted_motion: Motion, stamp: float) -> Optional[Tuple[Motion, str]]:
        """
        Fuse a measured frame's step with the gyro's; the bias learnt applies from now on.

        The fused step is the frame's kept step: :meth:`_advance_path` keeps it.
        """
        camera = (self._gyro_intrinsics(segment.size), self._gyro.camera_from_imu,
                  image_center(*segment.size), segment.size)
        fused = self._fusion.fuse(estimate, segment.estimator.matches, predicted,
                                  stamp - segment.last_stamp, predicted_motion, camera)
        if self._gyro.bias is not self._fusion.bias:
            self._gyro.bias = self._fusion.bias
        return None if fused is None else (fused, StepSource.FUSED)

    def _gyro_prediction(self, segment: _Segment,
                         stamp: float) -> Tuple[Optional[np.ndarray], Optional[Motion]]:
        """
        Return the gyro's ``cur_from_prev`` homography since the last frame, if it has one.

        With fusion, its similarity over the image too (every measured frame fuses it). Both
        are made before the frame's image work, in the caches the samples' hand-over warmed.

        :return: the homography and the similarity, or None for what is not made
        """
        intrinsics = self._gyro_intrinsics(segment.size)
        if intrinsics is None or segment.grey is None or not math.isfinite(segment.last_stamp):
            return None, None
        homography = self._gyro.image_homography(segment.last_stamp, stamp, intrinsics,
                                                 self._config.imu.max_gap)
        if homography is None or not self._config.imu.fusion:
            return homography, None
        return homography, homography_motion(homography, image_center(*segment.size))

    def _sync_gyro(self, segment: _Segment, stamp: float, motion: Motion) -> None:
        """Give the offset search a measured frame; use the offset it finds, when so set."""
        intrinsics = self._gyro_intrinsics(segment.size)
        report = None if intrinsics is None else self._sync.observe(
            self._gyro, segment.last_stamp, stamp, motion, intrinsics,
            image_center(*segment.size))
        if report is not None and report.converged and self._config.imu.estimate_offset:
            self._gyro.mount(self._gyro.camera_from_imu, report.offset)

    def _gyro_intrinsics(self, size: Tuple[int, int]) -> Optional[np.ndarray]:
        if self.intrinsics is not None:
            return self.intrinsics
        focal = self._config.imu.focal_length
        if focal <= 0.0:
            return None
        if self._focal is None or self._focal[0] != (focal, size):  # made once, used thrice
            intrinsics = focal_intrinsics(focal, *size)
            intrinsics.flags.writeable = False
            self._focal = ((focal, size), intrinsics)
        return self._focal[1]

    def _measure(self, segment: _Segment, grey: np.ndarray,
                 predicted: Optional[np.ndarray]) -> Tuple[MotionEstimate, float]:
        if segment.grey is None:
            segment.estimator.start(grey, segment.size)
            return FIRST_FRAME, math.nan
        difference = mean_abs_difference(grey, segment.grey)
        if segment.detector.is_repeat(difference) and \
                not moved_with_camera(grey, segment.grey, predicted, segment.size):
            moved = tracked_moving(segment.estimator, grey, predicted, segment.size) \
                if predicted is not None and self._config.imu.fusion else None
            if moved is None:
                segment.estimator.repeated()
            return moved or REPEATED, difference
        return segment.estimator.estimate(grey, predicted), difference

    def _emit(self, segment: _Segment) -> StabilizedFrame:
        start = time.perf_counter()
        frame = segment.pending.popleft()
        segment.emitted = frame.path
        position = len(segment.steps) - 1 - len(segment.pending)
        paths = segment.steps.paths(position)
        if segment.smoother is None:
            intended = intention_at(paths, position, self._config.intention)
        elif _holds(segment, frame):
            intended = segment.corrections[-1][:4]
        else:
            intended = segment.smoother.intention(
                paths, position, _past(segment, paths, position), segment.compensator.tube)
        # The frame's own path is the identity, so its intention is the wanted correction.
        wanted = Motion.from_vector(intended)
        correction, warp = segment.compensator.warp_for(wanted)
        log_scale, theta = math.log(correction.scale), correction.theta
        scale = math.exp(log_scale)
        segment.corrections.append((log_scale, theta, correction.tx, correction.ty,
                                    scale * math.cos(theta), scale * math.sin(theta)))
        segment.repeating = frame.freeze.reason == FreezeReason.REPEATED
        filtered = time.perf_counter()
        image = segment.compensator.apply(frame.image, warp)
        self.stage_seconds['filter'] += filtered - start
        self.stage_seconds['warp'] += time.perf_counter() - filtered
        return StabilizedFrame(
            image=image, index=frame.index, stamp=frame.stamp,
            inter_frame=frame.estimate.motion, estimate=frame.estimate, freeze=frame.freeze,
            step=frame.step, step_source=frame.step_source, reference=frame.reference,
            path=frame.path, intention=frame.path.then(wanted),
            correction=correction, warp=warp, tag=frame.tag)


# The sources of a step that tells how the camera moved: the end of a gap of predicted ones.
_KEPT = (StepSource.MEASURED, StepSource.FUSED, StepSource.GYRO)
# The jump limits a measurement that agrees with the gyro may pass: a fast turn.
_LIMITS = (FreezeReason.SCALE, FreezeReason.ROTATION, FreezeReason.TX, FreezeReason.TY)


def _gyro_step(segment: _Segment, decision: FreezeDecision,
               motion: Optional[Motion]) -> Optional[Tuple[Motion, str, FreezeDecision]]:
    """
    Stand the gyro's motion in for a frame that vision failed or rejected.

    A repeated frame is not: its image did not move whatever the camera did.
    """
    if motion is None or not decision.frozen or decision.reason == FreezeReason.REPEATED:
        return None
    segment.kept_steps.append(motion.vector())
    kept = FreezeDecision(False, FreezeReason.GYRO, decision.value, decision.limit)
    return motion, StepSource.GYRO, kept


def _path_step(segment: _Segment, estimate: MotionEstimate,
               decision: FreezeDecision) -> Tuple[Motion, str]:
    """Return the step the path moves by for a frame, and where it comes from."""
    if estimate.status == EstimateStatus.FIRST_FRAME or decision.reason == FreezeReason.REPEATED:
        return IDENTITY, StepSource.IDENTITY
    if not decision.frozen:
        segment.kept_steps.append(estimate.motion.vector())
        return estimate.motion, StepSource.MEASURED
    if not segment.kept_steps:
        return IDENTITY, StepSource.IDENTITY
    return Motion.from_vector(np.mean(segment.kept_steps, axis=0)), StepSource.PREDICTED


def _holds(segment: _Segment, frame: _Pending) -> bool:
    """
    Tell whether a frame keeps the last correction: it repeats the picture, within a freeze.

    The camera stopped sending new pictures, so the output stops too (the path did not move,
    so the last correction still holds) instead of moving on through the freeze. A lone
    repeat, as a frame-rate conversion inserts, is smoothed over like any other frame.
    """
    if frame.freeze.reason != FreezeReason.REPEATED or not segment.corrections:
        return False
    following = segment.pending[0].freeze.reason if segment.pending else None
    return segment.repeating or following == FreezeReason.REPEATED


def _past(segment: _Segment, paths: np.ndarray, position: int) -> np.ndarray:
    """
    Return the intention of the frames output before ``position``, relative to it.

    Each is the frame's path followed by its correction, composed as the complex maps of
    :mod:`.path`. Where fewer frames were output, the earliest known one stands for those
    before it (at the start of a stream: the frame itself, unmoved).
    """
    corrections = segment.corrections
    known = min(PAST_FRAMES, position)
    past = paths[position - known:position].tolist() or [[0.0, 0.0, 0.0, 0.0]]
    for back in range(1, min(known, len(corrections)) + 1):
        log_scale, theta, tx, ty = past[-back]
        log_a, theta_a, tx_a, ty_a, real_a, imag_a = corrections[-back]
        past[-back] = [log_scale + log_a, theta + theta_a, real_a * tx - imag_a * ty + tx_a,
                       real_a * ty + imag_a * tx + ty_a]
    return np.array([past[0]] * (PAST_FRAMES - len(past)) + past)


def _check_input(image: np.ndarray, stamp: float) -> None:
    if not isinstance(image, np.ndarray):
        raise ValueError(f'image must be a numpy array, got {type(image).__name__}')
    channels = 1 if image.ndim == 2 else (image.shape[2] if image.ndim == 3 else 0)
    if channels not in (1, 3, 4):
        raise ValueError(f'image must be HxW or HxWxC with C in 1, 3, 4; got {image.shape}')
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise ValueError(f'image must be at least 16x16 pixels, got {image.shape[1]}x'
                         f'{image.shape[0]}')
    if image.dtype != np.uint8 and not (image.dtype == np.uint16 and channels == 1):
        raise ValueError(f'image must be uint8, or uint16 with one channel; got {image.dtype} '
                         f'with {channels}')
    if not isinstance(stamp, numbers.Real) or not math.isfinite(stamp):
        raise ValueError(f'stamp must be a finite number of seconds, got {stamp}')
