"""The motion intention: the paper's low-pass filter, and the crop-aware smoothing."""

from dataclasses import dataclass
import functools
import math
from operator import sub
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .config import IntentionConfig
from .geometry import Motion
from .path import relative_paths


def intention_at(paths: np.ndarray, position: int, config: IntentionConfig) -> np.ndarray:
    """
    Filter the path around one frame: the paper's motion intention.

    ``paths`` holds the ``(log_scale, theta, tx, ty)`` path of the frames the window can see:
    at most ``window_before`` before ``position`` and ``window_after`` after it. A line is
    fitted through them by weighted least squares and read at ``position``. On a complete
    centred window (the paper's 11 + 11) that is exactly the paper's weighted average; where
    the window is cut at the ends of the stream, or is one-sided by configuration (causal mode),
    the line keeps a steady pan from lagging behind or running ahead, so no frame needs a
    correction larger than its jitter. The weights are the moving average's, or Gaussian for
    ``filter = gaussian``. The paths may be relative to any frame; the stabilizer uses the
    filtered frame itself.

    :param paths: Nx4 float64 path of consecutive frames
    :param position: row of ``paths`` holding the frame to filter for
    :param config: the window sizes and weights
    :return: the intended ``(log_scale, theta, tx, ty)`` for that frame
    """
    first = max(0, position - config.window_before)
    last = min(len(paths) - 1, position + config.window_after)
    offsets = np.arange(first - position, last - position + 1, dtype=np.float64)
    weights = _weights(offsets, config)
    window = paths[first:last + 1]
    total = weights.sum()
    mean_offset = weights @ offsets / total
    mean_value = weights @ window / total
    spread = weights @ (offsets - mean_offset) ** 2
    if spread <= 1e-12:
        return mean_value
    slope = (weights * (offsets - mean_offset)) @ (window - mean_value) / spread
    return mean_value - slope * mean_offset


# The intention output before a frame that the crop-aware smoothing continues from.
PAST_FRAMES = 2


def window_size(config: IntentionConfig) -> int:
    """
    Return how many frames' steps the stabilizer holds: the window, and the output past.

    :param config: the intention configuration
    :return: ``max(window_before, PAST_FRAMES) + window_after + 1``
    """
    return max(config.window_before, PAST_FRAMES) + config.window_after + 1


def paper_corrections(steps: Sequence[Motion], config: IntentionConfig) -> List[Motion]:
    """
    Return the wanted correction of every frame of a finished segment under the paper's filter.

    This is what a :class:`.stabilizer.Stabilizer` with ``filter`` ``moving_average`` or
    ``gaussian`` computes before the crop clamps it, from the same window of steps, so a path
    measured once can be filtered again with another window (``stabilizer_sweep``) to the same
    bits.

    :param steps: each frame's ``step`` (``cur_from_prev``), the segment's first one first
    :param config: the window and its weights
    :return: one ``stabilized_from_raw`` motion per frame
    """
    log_a = np.array([complex(math.log(step.scale), step.theta) for step in steps])
    b = np.array([complex(step.tx, step.ty) for step in steps])
    corrections = []
    for index in range(len(steps)):
        last = min(len(steps), index + config.window_after + 1)
        first = max(0, last - window_size(config))
        paths = relative_paths(log_a[first:last], b[first:last], index - first)
        corrections.append(Motion.from_vector(intention_at(paths, index - first, config)))
    return corrections


def _weights(offsets: np.ndarray, config: IntentionConfig) -> np.ndarray:
    if config.filter != 'gaussian':
        return np.ones_like(offsets)
    sigma = max(1.0, (config.window_before + config.window_after) / 4.0)
    return np.exp(-0.5 * (offsets / sigma) ** 2)


@dataclass(frozen=True)
class Tube:
    """
    How far the correction of a frame may reach before the output shows what the input lacks.

    ``log_scale`` and ``theta`` bound the correction's zoom and roll; ``translation`` gives
    the bound on ``|tx|`` and ``|ty|`` once the zoom and roll of the correction are known.
    ``zoom`` is the output's fixed magnification: an output step is that many input steps.
    """

    log_scale: float
    theta: float
    translation: Callable[[float, float], Tuple[float, float]]
    zoom: float = 1.0


class CropAwareIntention:
    """
    The intended path that stays inside what the crop can hide: a constrained smoothing.

    For the frame being output, the intention over a horizon of ``1 + max(window_before,
    window_after)`` frames minimises its squared velocity and acceleration, plus a very weak
    pull towards the measured path (it recentres the correction over seconds while the camera
    is still), subject to every correction staying inside the :class:`Tube`, and to the end
    of the horizon lying near the trend of the measured path (a line fitted through the
    horizon). So it holds still while the crop can absorb the motion and follows a pan
    without lagging; the band the end must lie in narrows as a lasting pan gets faster. Each
    parameter is measured in units of its tube, so one set of weights holds for any frame
    size. The past is the intention already output, so the path goes on smoothly from it;
    frames of the horizon beyond ``window_after`` are predicted from a line through the last
    ``window_before`` measured frames: its end, moving on at the line's velocity damped by
    :data:`_PREDICTION_DAMPING` a frame (no velocity after a repeated frame), so the
    intention expects the camera to come to rest and holds still longer. Every delay runs
    the same machinery; a longer delay sees more of the truth. Corrections that would leave
    the tube are pinned to its wall and the rest is solved again, so the intention bends
    early instead of being clamped late. A turn no crop hides (the window's path bending
    several tubes from its line) would ride the wall, the output showing the shake; there
    the intention follows the window's low-pass instead (:meth:`_turn`). The output is never
    shown stepping further than the camera did (:meth:`_no_faster`): a plan that leads a pan
    or carries it on after the camera slows showed jolts.
    """

    def __init__(self, config: IntentionConfig) -> None:
        """
        Set up the solver for one window configuration and one stream.

        :param config: the window sizes
        """
        self._after = config.window_after
        self._before = config.window_before
        self.horizon = 1 + max(config.window_before, config.window_after)
        first = _differences(self.horizon, (-1.0, 1.0))
        second = _differences(self.horizon, (1.0, -2.0, 1.0))
        quadratic = _VELOCITY * first.T @ first + _ACCELERATION * second.T @ second
        system = quadratic[2:, 2:] + _FOLLOW * np.eye(self.horizon)
        inverse = np.linalg.inv(system)
        # The free solution, frame-major, from the horizon's target and then the two past
        # frames: inverse @ (follow * target - coupling @ past).
        self._free = np.hstack((_FOLLOW * inverse, -inverse @ quadratic[2:, :2]))
        self._inverse_rows = inverse.tolist()
        self._trend = _line_end_weights(self.horizon)
        # How far a predicted frame lies along the measured velocity: it fades, by
        # _PREDICTION_DAMPING a frame, as a hand or a gust does not keep pushing the camera.
        self._ahead = np.cumsum(_PREDICTION_DAMPING ** np.arange(1.0, self.horizon))[:, None]
        self._tube: Optional[Tube] = None
        self._tube_unit = [1.0] * 4
        # The smoothing's offset from the turn's low-pass before the turn began.
        self._offset = [0.0] * 4
        self._shares = [0.0] * 4

    def intention(self, paths: np.ndarray, position: int, past: np.ndarray,
                  tube: Tube) -> np.ndarray:
        """
        Return the intention of the frame at ``position``, relative to that frame.

        :param paths: Nx4 measured ``(log_scale, theta, tx, ty)`` of the window's frames,
            relative to the frame at ``position`` (whose row is zero)
        :param position: the row of the frame being output
        :param past: 2x4 intention of the two frames output before it, relative to it
        :param tube: the correction's bounds
        :return: the intended ``(log_scale, theta, tx, ty)``; minus the path it is the
            correction, since the path of the frame is zero
        """
        unit = self._unit(tube)
        target = self._target(paths, position)
        free = (self._free @ np.concatenate((target, past))).T.tolist()
        (trend, slope), targets = (self._trend @ target).tolist(), target.T.tolist()
        narrowing = _PAN_NARROWING * self.horizon
        ends = [(end, width * min(max(1.0 - narrowing * abs(rate) / width, _END_BAND), 1.0))
                for end, rate, width in zip(trend, self._pan(paths, position, slope), unit)]
        zoom, roll = (self._inside(free[row], targets[row], [unit[row]] * self.horizon,
                                   *ends[row]) for row in (0, 1))
        rooms = list(zip(*map(tube.translation, map(sub, zoom, targets[0]),
                              map(sub, roll, targets[1]))))
        # Only the frame's own translation is wanted; its zoom and roll set every room.
        tx, ty = (self._inside(free[row], targets[row], rooms[row - 2], *ends[row], whole=False)
                  for row in (2, 3))
        shift = self._no_faster(paths, position, past, (tx[0], ty[0]), tube.zoom)
        shift = [min(max(value, -room[0]), room[0]) for value, room in zip(shift, rooms)]
        return self._turn(paths, position, [zoom[0], roll[0], *shift], unit, tube)

    @staticmethod
    def _no_faster(paths: np.ndarray, position: int, past: np.ndarray,
                   shift: Tuple[float, float], zoom: float) -> List[float]:
        """
        Keep the output's translation step within the input's: a jolt is an output faster.

        The output shows the intention's step magnified by the fixed ``zoom``; where that is
        more than :data:`_STEP_SLACK` beyond the measured step of the path, the step is
        shortened along its direction (the tube may still take it further).
        """
        if position == 0:
            return list(shift)
        before, path = past[-1, 2:].tolist(), paths[position - 1, 2:].tolist()
        step_x, step_y = shift[0] - before[0], shift[1] - before[1]
        length = zoom * math.hypot(step_x, step_y)
        allowed = math.hypot(*path) + _STEP_SLACK
        if length <= allowed:
            return list(shift)
        share = allowed / length
        return [before[0] + share * step_x, before[1] + share * step_y]

    def _turn(self, paths: np.ndarray, position: int, still: List[float], unit: List[float],
              tube: Tube) -> np.ndarray:
        """
        Follow a turn the crop cannot hide: the window's low-pass, where its path bends.

        Where the window's path bends away from its line by more than :data:`_TURN_START`
        tubes, the smoothing above rides the tube's wall (the output shows the shake) and
        jumps across it as the turn ends; there the intention moves to a local quartic fit
        of the window (:func:`_turn_fits`), fully at :data:`_TURN_START` + :data:`_TURN_SPAN`
        tubes. It keeps the offset the smoothing had from that fit before the turn, so the
        change makes no step.
        """
        first = max(0, position - self._before)
        seen = paths[first:position + self._after + 1]
        if len(seen) < 3:
            return np.array(still)
        quadratic, cubic, quartic, low_pass = \
            (_turn_fits(first - position, len(seen)) @ seen).tolist()
        bends = [(abs(two) + abs(three) + abs(four)) / width - _TURN_START
                 for two, three, four, width in zip(quadratic, cubic, quartic, unit)]
        offsets, shares = self._offset, self._shares
        if max(bends) <= 0.0 and not any(shares):
            self._offset = [value - fit for value, fit in zip(still, low_pass)]
            return np.array(still)
        # A turn's middle is nearly straight: the share lets go only gradually.
        self._shares = shares = [max(min(bend / _TURN_SPAN, 1.0), share - _TURN_RELEASE, 0.0)
                                 for bend, share in zip(bends, shares)]
        self._offset = [offset if share > 0.0 else value - fit
                        for offset, share, value, fit in zip(offsets, shares, still, low_pass)]
        zoom, roll, tx, ty = (value + share * (fit + offset - value) for value, share, fit, offset
                              in zip(still, shares, low_pass, offsets))
        zoom, roll = (min(max(value, -width), width) for value, width in zip((zoom, roll), unit))
        room_x, room_y = tube.translation(zoom, roll)
        return np.array((zoom, roll, min(max(tx, -room_x), room_x),
                         min(max(ty, -room_y), room_y)))

    def _pan(self, paths: np.ndarray, position: int, slope: List[float]) -> List[float]:
        """
        Return the pan rate of each parameter: the horizon's trend, if the past moved alike.

        One swing of a shake moves the horizon's trend as a pan does; a pan also moved the
        same way over the past ``window_before`` frames, a swing did not. Narrowing the end
        band for a swing made the intention follow it, moving the output while the camera
        rested (jolts), so the rate counts only where the past moved the same way.
        """
        seen = paths[max(0, position - self._before):position + 1]
        if len(seen) < 2:
            return slope
        return [rate if rate * before > 0.0 else 0.0
                for rate, before in zip(slope, _line_end(seen)[1].tolist())]

    def _unit(self, tube: Tube) -> List[float]:
        """Return the tube's half-widths, the unit of each parameter (kept per tube)."""
        if tube is not self._tube:
            # A tube of zero width (no zoom to crop) pins the intention to the path.
            self._tube, self._tube_unit = tube, [
                max(width, _NARROWEST_TUBE)
                for width in (tube.log_scale, tube.theta, *tube.translation(0.0, 0.0))]
        return self._tube_unit

    def _inside(self, free: List[float], target: List[float], room: Sequence[float],
                trend: float, band: float, whole: bool = True) -> List[float]:
        """
        Keep one parameter's free solution over the horizon inside its tube.

        Each frame's value stays within ``room`` of the target; the last frame's also within
        ``band`` of the trend. A solution that leaves is solved again with frames pinned to
        the wall it leaves by, until none leaves; each round pins the frames at least
        :data:`_PIN_SHARE` as far outside as the furthest one. The rows are short, so plain
        Python beats array calls, and each pass over a row does as much as it can: the first
        tells whether the free solution stays inside. Unless ``whole``, only the first
        frame's value is sure to be kept inside.
        """
        end_low = min(max(target[-1] - room[-1], trend - band), target[-1] + room[-1])
        end_high = max(min(target[-1] + room[-1], trend + band), end_low)
        last = len(free) - 1
        inverse = self._inverse_rows
        walls: Dict[int, float] = {}
        solution = free
        for _ in range(self.horizon):
            # How far each frame is outside; only the positive distances count.
            outside = [aim - width - value if value < aim - width else value - (aim + width)
                       for value, aim, width in zip(solution, target, room)]
            value = solution[last]
            outside[last] = end_low - value if value < end_low else value - end_high
            worst = max(outside)
            if worst <= 0.0:
                return solution
            if worst <= 1e-12:
                break
            share = _PIN_SHARE * worst
            for frame in [frame for frame, distance in enumerate(outside) if distance >= share]:
                aim, width = target[frame], room[frame]
                low, high = (end_low, end_high) if frame == last else (aim - width, aim + width)
                walls[frame] = low if solution[frame] < low else high
            frames = list(walls)
            weights = _solve([[inverse[i][j] for j in frames] for i in frames],
                             [walls[i] - free[i] for i in frames])
            solution = free
            for weight, frame in zip(weights, frames):
                # The inverse is symmetric: its row is the pinned frame's column.
                solution = [value + weight * column
                            for value, column in zip(solution, inverse[frame])]
        clamped = [aim - width if value < aim - width else aim + width if value > aim + width
                   else value for value, aim, width in zip(solution if whole else solution[:1],
                                                           target, room)]
        if whole or not last:
            value = solution[last]
            clamped[last] = end_low if value < end_low else end_high if value > end_high \
                else value
        return clamped

    def _target(self, paths: np.ndarray, position: int) -> np.ndarray:
        """Return the measured path over the horizon, predicted beyond what is seen."""
        visible = paths[position:position + min(self._after + 1, self.horizon)]
        if len(visible) == self.horizon:
            return visible
        last = position + len(visible) - 1
        if last > 0 and paths[last].tolist() == paths[last - 1].tolist():
            # A repeated frame (the path did not move): nothing new arrives, so predict stillness
            # rather than carry the earlier motion on through the freeze.
            anchor, slope = paths[last], np.zeros(4)
        else:
            anchor, slope = _line_end(paths[max(0, last - max(self._before, 1)):last + 1])
        return np.vstack((visible, anchor + self._ahead[:self.horizon - len(visible)] * slope))


# The smoothing's weights, every parameter in units of its tube; the end band, in the same
# units, is 1 (the whole tube) for a still camera and narrows to _END_BAND as it pans faster.
_VELOCITY = 1.0
_ACCELERATION = 1.0
_FOLLOW = 4e-6
_END_BAND = 0.1
_PAN_NARROWING = 1.0
# How far, in output pixels, the output's translation step may exceed the input's.
_STEP_SLACK = 0.25
_NARROWEST_TUBE = 1e-9
# A path bending this many tubes from the window's line starts to follow the turn's low-pass,
# fully at _TURN_START + _TURN_SPAN.
_TURN_START = 4.0
_TURN_SPAN = 0.25
# How much of the share of the turn's low-pass a frame may let go of.
_TURN_RELEASE = 0.1
# Each round pins the frames at least this share as far outside as the furthest one.
_PIN_SHARE = 0.5
# The measured velocity's share that goes on into each further predicted frame.
_PREDICTION_DAMPING = 0.4


def _differences(horizon: int, stencil: Tuple[float, ...]) -> np.ndarray:
    """Return one difference row per frame of the horizon over ``[x-2, x-1, x0, ...]``."""
    rows = np.zeros((horizon, horizon + 2))
    for row in range(horizon):
        rows[row, row + 3 - len(stencil):row + 3] = stencil
    return rows


@functools.lru_cache(maxsize=64)
def _line_end_weights(count: int) -> np.ndarray:
    """Return the 2xN weights giving a least-squares line's value at its last row and slope."""
    if count < 2:
        return np.array([[1.0], [0.0]])
    offsets = np.arange(count, dtype=np.float64)
    centred = offsets - offsets.mean()
    slope = centred / (centred @ centred)
    return np.vstack((np.full(count, 1.0 / count) + slope * centred[-1], slope))


@functools.lru_cache(maxsize=256)
def _turn_fits(start: int, count: int) -> np.ndarray:
    """
    Return the 4xN map from a window's rows to its bend and its low-pass.

    The rows lie at offsets ``start, start + 1, ...`` from the frame filtered. The first three
    rows of the map give the window's quadratic, cubic and quartic parts (orthogonal to its
    line and to each other), each as its largest value over the window, so their magnitudes
    add up to a bound on how far the window's path bends from its line. The last gives a
    local quartic's value at offset 0 (fewer terms for fewer rows), weighted by the tricube
    kernel over the farther end of the window: it follows a turn's acceleration where a
    line or a parabola cuts its corner.
    """
    offsets = np.arange(start, start + count, dtype=np.float64)
    terms = np.vander(offsets, min(5, count), increasing=True)
    basis = np.linalg.qr(terms)[0][:, 2:]
    parts = (basis * np.abs(basis).max(axis=0)).T
    reach = max(-start, start + count - 1) + 1.0
    kernel = (1.0 - np.abs(offsets / reach) ** 3) ** 3
    weighted = terms * kernel[:, None]
    quartic = np.linalg.solve(terms.T @ weighted, weighted.T)[0]
    return np.vstack((parts, np.zeros((3 - len(parts), count)), quartic))


def _line_end(paths: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Fit a line through consecutive rows; return its value at the last row and its slope."""
    end, slope = _line_end_weights(len(paths)) @ paths
    return end, slope


def _solve(matrix: List[List[float]], rhs: List[float]) -> List[float]:
    """Solve a small symmetric positive definite system by Gaussian elimination, in place."""
    size = len(rhs)
    if size < 3:
        return _solve_small(matrix, rhs)
    for pivot in range(size):
        row = matrix[pivot]
        for below in range(pivot + 1, size):
            factor = matrix[below][pivot] / row[pivot]
            if factor:
                other = matrix[below]
                for column in range(pivot, size):
                    other[column] -= factor * row[column]
                rhs[below] -= factor * rhs[pivot]
    result = [0.0] * size
    for pivot in range(size - 1, -1, -1):
        row = matrix[pivot]
        total = rhs[pivot] - sum(row[column] * result[column]
                                 for column in range(pivot + 1, size))
        result[pivot] = total / row[pivot]
    return result


def _solve_small(matrix: List[List[float]], rhs: List[float]) -> List[float]:
    """Solve a 1x1 or 2x2 system by the very operations of :func:`_solve`, unrolled."""
    if len(rhs) == 1:
        return [rhs[0] / matrix[0][0]]
    (first, second), (third, fourth) = matrix
    factor = third / first
    if factor:
        fourth -= factor * second
        last = rhs[1] - factor * rhs[0]
    else:
        last = rhs[1]
    result = last / fourth
    # sum() of one product, as in _solve: 0 + product.
    return [(rhs[0] - sum((second * result,))) / first, result]
