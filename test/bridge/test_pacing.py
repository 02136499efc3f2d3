"""The flush pacing, on a made-up clock."""

import pytest
from stabilizer_ros.bridge.pacing import LONGEST, Pacer, SHORTEST


def pacer_at(period: float, frames: int = 10) -> Pacer:
    """Give a pacer that took in ``frames`` frames ``period`` seconds apart, the last at 0."""
    pacer = Pacer()
    for index in range(frames):
        pacer.took_in((index - frames + 1) * period)
    return pacer


def release_times(pacer: Pacer, start: float, step: float = 0.001) -> list:
    """Poll the pacer every ``step`` seconds from ``start``; return (time, frame) released."""
    released, tick = [], 0
    while len(pacer):
        now = start + tick * step
        released += [(now, frame) for frame in pacer.release(now)]
        tick += 1
    return released


def test_period_is_the_median_interval_bounded():
    """The median interval, kept within [SHORTEST, LONGEST], LONGEST before any interval."""
    assert Pacer().period() == LONGEST
    assert pacer_at(0.02).period() == pytest.approx(0.02)
    assert pacer_at(1.0).period() == LONGEST
    assert pacer_at(0.0).period() == SHORTEST
    jittery = Pacer()
    for now in [0.0, 0.03, 0.06, 0.09, 2.0, 2.031, 2.062]:
        jittery.took_in(now)
    assert jittery.period() == pytest.approx(0.03, abs=0.0011)


def test_a_flush_leaves_one_period_apart_in_order():
    """Held frames released by a silence go one per period, the first at once."""
    pacer = pacer_at(0.02)
    pacer.add(list(range(11)), 1.0, own_slot=False)
    released = release_times(pacer, 1.0)
    assert [frame for _, frame in released] == list(range(11))
    times = [time for time, _ in released]
    assert times[0] == 1.0
    gaps = [later - earlier for earlier, later in zip(times, times[1:])]
    assert all(0.02 <= gap <= 0.0211 for gap in gaps), gaps


def test_streaming_outputs_are_not_delayed():
    """One out per frame in leaves at once, however the intervals jitter."""
    pacer = pacer_at(0.02)
    for index, now in enumerate([0.02, 0.03, 0.05, 0.09, 0.091]):
        pacer.took_in(now)
        pacer.add([index], now, own_slot=True)
        assert pacer.wait(now) == 0.0
        assert pacer.release(now) == [index]


def test_a_burst_from_a_push_sends_its_first_at_once_and_paces_the_rest():
    """A segment break's flush: the first now, the others one period apart."""
    pacer = pacer_at(0.02)
    pacer.add(list(range(12)), 0.0, own_slot=True)
    assert pacer.release(0.0) == [0]
    assert pacer.wait(0.0) == pytest.approx(0.02)
    assert pacer.release(0.01) == []
    assert pacer.release(0.02) == [1]


def test_a_stream_going_on_behind_a_burst_drains_it():
    """Each input's own slot sends one more: the backlog is gone after about its length."""
    pacer = pacer_at(0.02)
    pacer.add(list(range(11)), 0.0, own_slot=True)
    sent = pacer.release(0.0)
    frame = 11
    for tick in range(1, 40):
        now = tick * 0.01
        if tick % 2 == 0:
            pacer.took_in(now)
            pacer.add([frame], now, own_slot=True)
            frame += 1
        sent += pacer.release(now)
        if not len(pacer):
            break
    assert sent == list(range(frame))
    assert now <= 0.25


def test_a_shorter_period_can_be_imposed():
    """Shutdown hurries the pace with an explicit period."""
    pacer = pacer_at(0.1)
    pacer.add(list(range(3)), 0.0, own_slot=False)
    assert pacer.release(0.0, period=0.01) == [0]
    assert pacer.wait(0.0) == pytest.approx(0.01)
    assert pacer.wait(0.02) == 0.0 and pacer.release(0.02, period=0.01) == [1]
