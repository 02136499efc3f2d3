"""
The filter stage's fast code against straightforward reference implementations, bit for bit.

The crop-aware solver, the path window and the clamp are tuned for speed (plain floats,
loops that stop early, small systems unrolled); each must give exactly the bits of the plain
code kept here. A change of the algorithm changes both.
"""

import math
from typing import Dict, List

import numpy as np
import pytest

from stabilizer_ros.core import IntentionConfig
from stabilizer_ros.core.compensation import Compensator
from stabilizer_ros.core.config import CompensationConfig
from stabilizer_ros.core.geometry import Motion
from stabilizer_ros.core.intention import _solve, CropAwareIntention
from stabilizer_ros.core.path import relative_paths, StepWindow


def reference_solve(matrix: List[List[float]], rhs: List[float]) -> List[float]:
    """Solve by Gaussian elimination, every column updated, no special case."""
    size = len(rhs)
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


class ReferenceIntention(CropAwareIntention):
    """The crop-aware intention written plainly: every bound listed, every room computed."""

    pinned_rows = 0

    def intention(self, paths, position, past, tube):
        """Return the intention as :class:`CropAwareIntention` defines it."""
        unit = self._unit(tube)
        target = self._target(paths, position)
        free = (self._free @ np.concatenate((target, past))).T.tolist()
        (trend, slope), targets = (self._trend @ target).tolist(), target.T.tolist()
        narrowing = 1.0 * self.horizon
        ends = [(end, width * min(max(1.0 - narrowing * abs(rate) / width, 0.1), 1.0))
                for end, rate, width in zip(trend, self._pan(paths, position, slope), unit)]
        zoom, roll = (self._inside(free[row], targets[row], [unit[row]] * self.horizon,
                                   *ends[row]) for row in (0, 1))
        rooms = list(zip(*(tube.translation(zoom_value - zoom_target, roll_value - roll_target)
                           for zoom_value, zoom_target, roll_value, roll_target
                           in zip(zoom, targets[0], roll, targets[1]))))
        tx, ty = (self._inside(free[row], targets[row], rooms[row - 2], *ends[row])
                  for row in (2, 3))
        shift = [tx[0], ty[0]]
        if position:
            steps = [value - before for value, before in zip(shift, past[-1, 2:].tolist())]
            length = tube.zoom * math.hypot(*steps)
            allowed = math.hypot(*paths[position - 1, 2:].tolist()) + 0.25
            if length > allowed:
                shift = [before + allowed / length * step
                         for before, step in zip(past[-1, 2:].tolist(), steps)]
        shift = [min(max(value, -room[0]), room[0]) for value, room in zip(shift, rooms)]
        return self._turn(paths, position, [zoom[0], roll[0], *shift], unit, tube)

    def _inside(self, free, target, room, trend, band):
        low = [value - width for value, width in zip(target, room)]
        high = [value + width for value, width in zip(target, room)]
        low[-1] = min(max(low[-1], trend - band), high[-1])
        high[-1] = max(min(high[-1], trend + band), low[-1])
        if all(lo <= value <= hi for lo, value, hi in zip(low, free, high)):
            return free
        ReferenceIntention.pinned_rows += 1
        return [min(max(value, lo), hi)
                for lo, value, hi in zip(low, self._pinned(free, low, high), high)]

    def _pinned(self, free, low, high):
        inverse = self._inverse_rows
        walls: Dict[int, float] = {}
        solution = free
        for _ in range(self.horizon):
            outside = [lo - value if value < lo else value - hi
                       for lo, value, hi in zip(low, solution, high)]
            worst = max(outside)
            if worst <= 1e-12:
                break
            for frame, distance in enumerate(outside):
                if distance >= 0.5 * worst:
                    walls[frame] = low[frame] if solution[frame] < low[frame] else high[frame]
            frames = list(walls)
            weights = reference_solve([[inverse[i][j] for j in frames] for i in frames],
                                      [walls[i] - free[i] for i in frames])
            solution = free
            for weight, frame in zip(weights, frames):
                solution = [value + weight * column
                            for value, column in zip(solution, inverse[frame])]
        return solution


def random_window(rng: np.random.Generator, count: int, tube_units: List[float]) -> np.ndarray:
    """Return a window's path: a drift and jitter about as wide as the tube, often wider."""
    drift = rng.normal(0.0, 0.3, 4) * tube_units
    jitter = rng.normal(0.0, 1.0, (count, 4)) * rng.uniform(0.1, 1.5) * tube_units
    steps = drift + jitter
    if rng.random() < 0.1:
        steps[rng.integers(count):] = 0.0  # a freeze: the path stops
    return np.cumsum(steps, axis=0)


@pytest.mark.parametrize('before, after', [(11, 11), (11, 0), (11, 3), (4, 7), (1, 2), (0, 0)])
@pytest.mark.parametrize('border, zoom, size', [('crop_zoom', 1.1, (640, 480)),
                                                ('black', 1.1, (1280, 720)),
                                                ('crop_zoom', 1.0, (320, 240)),
                                                ('crop_zoom', 1.3, (176, 144))])
def test_crop_aware_intention_matches_the_plain_solver(before, after, border, zoom, size):
    """Random windows, many leaving the tube, give the plain solver's very bits."""
    config = IntentionConfig(window_before=before, window_after=after)
    tube = Compensator(CompensationConfig(border=border, zoom=zoom), *size).tube
    fast, plain = CropAwareIntention(config), ReferenceIntention(config)
    widths = (tube.log_scale, tube.theta, *tube.translation(0.0, 0.0))
    units = [max(width, 1e-3) for width in widths]
    rng = np.random.default_rng(before * 100 + after + size[0])
    ReferenceIntention.pinned_rows = 0
    cases = 60
    for _ in range(cases):
        count = max(before, 2) + after + 1 - int(rng.integers(0, 3))
        position = int(rng.integers(max(0, count - after - 1), count))
        paths = random_window(rng, count, units)
        paths = paths - paths[position]
        past = rng.normal(0.0, 0.5, (2, 4)) * units
        expected = plain.intention(paths, position, past, tube)
        np.testing.assert_array_equal(fast.intention(paths, position, past, tube), expected)
    assert ReferenceIntention.pinned_rows > cases // 2  # the walls were met, often


def test_solve_matches_plain_elimination():
    """Every system size the horizon can pin solves to the plain elimination's bits."""
    rng = np.random.default_rng(3)
    inverse = CropAwareIntention(IntentionConfig())._inverse_rows
    for size in range(1, 13):
        for _ in range(20):
            frames = sorted(rng.choice(12, size, replace=False).tolist())
            rhs = rng.normal(0.0, 10.0, size).tolist()
            system = [[inverse[i][j] for j in frames] for i in frames]
            assert _solve([row[:] for row in system], rhs[:]) == \
                reference_solve([row[:] for row in system], rhs[:])


def plain_relative_paths(log_a: np.ndarray, b: np.ndarray, reference: int) -> np.ndarray:
    """Return the relative paths with one numpy expression per quantity."""
    log_path = np.add.accumulate(log_a)
    log_relative = log_path - log_path[reference:reference + 1]
    scale = np.exp(log_relative)
    offsets = np.add.accumulate(b / scale)
    relative = scale * (offsets - offsets[reference:reference + 1])
    return np.column_stack((log_relative.real, log_relative.imag, relative.real, relative.imag))


def test_path_window_matches_plain_relative_paths():
    """The window's paths are the plain formula's bits, for every reference row."""
    rng = np.random.default_rng(4)
    window, steps = StepWindow(23), []
    for _ in range(40):
        steps.append(rng.normal(0.0, [0.01, 0.01, 5.0, 5.0]).tolist())
        window.append(*steps[-1])
        held = np.array(steps[-len(window):])
        log_a, b = held[:, 0] + 1j * held[:, 1], held[:, 2] + 1j * held[:, 3]
        for reference in range(len(window)):
            expected = plain_relative_paths(log_a, b, reference)
            np.testing.assert_array_equal(window.paths(reference), expected)
            np.testing.assert_array_equal(relative_paths(log_a, b, reference), expected)


def test_scaled_and_from_vector_match_the_vector_formula():
    """Plain-float ``scaled`` and ``from_vector`` give what the numpy vector gives."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        vector = rng.normal(0.0, [0.05, 0.05, 20.0, 20.0])
        motion = Motion(math.exp(vector[0]), *vector[1:].tolist())
        fraction = float(rng.uniform())
        plain = fraction * np.array([math.log(motion.scale), motion.theta, motion.tx,
                                     motion.ty])
        expected = Motion(math.exp(float(plain[0])), *(float(v) for v in plain[1:]))
        assert motion.scaled(fraction) == expected
        assert Motion.from_vector(vector) == Motion.from_vector(tuple(vector)) == \
            Motion(math.exp(float(vector[0])), *(float(v) for v in vector[1:]))
