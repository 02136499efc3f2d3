"""
How steady a stabilized stream is, without ground truth: the paper's jitter attenuation, streamed.

The node reports it in its diagnostics and the offline tools in their reports; with ground
truth the evaluation's metrics (:mod:`stabilizer_ros.evaluation.paper_metrics`) measure it
against the true path instead.
"""

from collections import deque
import math
from typing import Deque, List, Optional, Tuple

from .estimation import EstimateStatus
from .frame import StabilizedFrame
from .geometry import Motion

# Frames each side of the low-pass that :class:`JitterEstimate` judges against: the paper's
# window, whatever the run's.
ESTIMATE_HALF_WINDOW = 11


class JitterEstimate:
    """
    J_stabilized / J_original without ground truth, around a low-pass of the measured steps.

    Frames come in output order, each with its measured ``step`` (``cur_from_prev``), its
    ``correction`` (``stabilized_from_raw``), whether it counts (a frozen frame does not) and
    whether it starts a segment (a stream part of one frame size: its first frame has no
    step). The optimal step of a frame is the mean measured step over
    :data:`ESTIMATE_HALF_WINDOW` frames each side, cut at its segment's ends. The output's
    step is the correction of the frame after its step after the undone correction of the
    frame before. The jitter of either stream is the RMS of its steps' translation less the
    optimal one (the paper's jitter in the form of ``paper_metrics.step_jitter``), over the
    frames that count with the frame before them. The paper's filter would output that very
    low-pass, so under it the figure is what the border clamp let through.

    A frame is scored once the frames after it that its window needs have come; :attr:`value`
    also scores the last ones of the stream, with their windows cut where it ends now.
    """

    def __init__(self, span: int = 1) -> None:
        """
        Start with no frames.

        :param span: how many of the last scored frames :attr:`recent` is taken over
        """
        self._after = self._before = 0.0
        self._count = 0
        self._recent: Deque[Tuple[float, float]] = deque(maxlen=span)
        # The segment's last frames: the measured step's (tx, ty) (None for its first frame)
        # and the output step's (tx, ty) (None when it does not count).
        self._window: Deque[Tuple[Optional[Tuple[float, float]],
                                  Optional[Tuple[float, float]]]] = deque(
            maxlen=2 * ESTIMATE_HALF_WINDOW + 1)
        self._previous: Optional[Tuple[Motion, bool]] = None
        self._pending = 0  # the window's last frames, not scored yet

    def add(self, step: Motion, correction: Motion, counts: bool, first: bool) -> None:
        """
        Add the next output frame.

        :param step: its measured ``cur_from_prev``
        :param correction: its applied ``stabilized_from_raw``
        :param counts: whether it counts (not frozen)
        :param first: whether it starts a segment
        """
        if first or self._previous is None:
            for scores in self._pending_scores():
                self._take(*scores)
            self._window.clear()
            self._pending = 0
            self._window.append((None, None))
        else:
            previous, counted = self._previous
            shown = previous.inverse().then(step).then(correction)
            self._window.append(((step.tx, step.ty),
                                 (shown.tx, shown.ty) if counts and counted else None))
            self._pending += 1
        self._previous = (correction, counts)
        if self._pending > ESTIMATE_HALF_WINDOW:
            self._pending -= 1
            scores = self._score(len(self._window) - 1 - ESTIMATE_HALF_WINDOW)
            if scores is not None:
                self._take(*scores)

    def add_frame(self, frame: StabilizedFrame) -> None:
        """
        Add the next output frame of a :class:`~stabilizer_ros.core.Stabilizer`.

        :param frame: the frame
        """
        self.add(frame.step, frame.correction, not frame.freeze.frozen,
                 frame.estimate.status == EstimateStatus.FIRST_FRAME)

    @property
    def value(self) -> float:
        """Return the ratio over every frame so far (NaN with fewer than two that count)."""
        pending = self._pending_scores()
        return _ratio(self._after + sum(after for after, _ in pending),
                      self._before + sum(before for _, before in pending),
                      self._count + len(pending))

    @property
    def recent(self) -> float:
        """Return the ratio over the last ``span`` frames scored (NaN with fewer than two)."""
        return _ratio(sum(after for after, _ in self._recent),
                      sum(before for _, before in self._recent), len(self._recent))

    def _pending_scores(self) -> List[Tuple[float, float]]:
        """Score the frames not scored yet, their windows cut where the stream ends now."""
        scores = (self._score(position)
                  for position in range(len(self._window) - self._pending, len(self._window)))
        return [pair for pair in scores if pair is not None]

    def _score(self, position: int) -> Optional[Tuple[float, float]]:
        """Return the squared step errors at ``position``, output and input, if it counts."""
        measured, shown = self._window[position]
        if shown is None:
            return None
        steps = [self._window[index][0]
                 for index in range(max(0, position - ESTIMATE_HALF_WINDOW),
                                    min(len(self._window), position + ESTIMATE_HALF_WINDOW + 1))]
        steps = [step for step in steps if step is not None]
        optimal_x = sum(x for x, _ in steps) / len(steps)
        optimal_y = sum(y for _, y in steps) / len(steps)
        return ((shown[0] - optimal_x) ** 2 + (shown[1] - optimal_y) ** 2,
                (measured[0] - optimal_x) ** 2 + (measured[1] - optimal_y) ** 2)

    def _take(self, after: float, before: float) -> None:
        self._after += after
        self._before += before
        self._count += 1
        self._recent.append((after, before))


def _ratio(after: float, before: float, count: int) -> float:
    return math.sqrt(after / before) if count >= 2 and before > 0.0 else math.nan
