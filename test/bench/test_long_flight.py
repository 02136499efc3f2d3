"""A forward flight far longer than any window: the stabilizer holds at its end as at its start."""

import math
import tracemalloc

import pytest
from stabilizer_ros.bench.flight_benchmark import attenuation, largest_value
from stabilizer_ros.core import Stabilizer, StabilizerConfig
from stabilizer_ros.evaluation.synthetic import ForwardFlight

FPS = 30.0
MINUTE = int(60 * FPS)
FRAMES = 3 * MINUTE


@pytest.mark.slow
def test_forward_flight_stabilizes_its_last_minute_as_its_first():
    """Three minutes zooming in 0.5 % a frame: attenuation, finite values and flat memory."""
    flight = ForwardFlight(160, 120, fps=FPS, zoom_rate=0.005, seed=3)
    stabilizer = Stabilizer(StabilizerConfig())
    indices, corrections, unbounded, frozen = [], [], 0, 0

    def keep(frames):
        nonlocal unbounded, frozen
        for frame in frames:
            indices.append(frame.index)
            corrections.append(frame.correction)
            unbounded += not largest_value(frame) < 10 * flight.width
            frozen += frame.freeze.frozen

    for index in range(FRAMES):
        keep(stabilizer.push(flight.frame(index), index / FPS))
        if index == MINUTE:
            tracemalloc.start()
    grown = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    keep(stabilizer.flush())
    assert indices == list(range(FRAMES))
    # The path has zoomed in by 1.005 ** 5400, beyond what a float holds as a scale.
    assert FRAMES * math.log(1.005) > math.log(1e11)
    assert unbounded == 0
    assert frozen < 0.01 * FRAMES
    first = attenuation(flight, dict(enumerate(corrections)), 1, MINUTE)
    last = attenuation(flight, dict(enumerate(corrections)), FRAMES - MINUTE, FRAMES - 1)
    assert first < 0.5
    assert abs(last - first) <= 0.1 * first
    # Two minutes of the corrections this test keeps, and nothing the stabilizer keeps.
    assert grown < 3_000_000
