"""
Pacing for the frames a flush releases at once, so a subscriber's keep-last queue is not overrun.

A flush (silence, shutdown, a segment break, a parameter change) hands over every held frame in
one go: 11 by default, more than the depth of 10 that ``ros2 bag record`` and most nodes
subscribe with. A :class:`Pacer` lets them leave at the stream's own pace instead: one per
period, the median interval between the last input frames, bounded to ``[SHORTEST, LONGEST]``.

The interval is measured between the times the frames were taken in, not between their stamps:
pacing is about how fast a subscriber takes messages off its queue, a wall-clock matter, and
the intake times are the pace at which it has been receiving them (the arrival pace, or the
processing pace when processing is the slower). Stamps are the camera's time: under
``ros2 bag play --rate``, simulated time or dropped frames they say nothing about that.
"""

from collections import deque
import statistics
from typing import Deque, Generic, List, Optional, TypeVar

SHORTEST = 0.001  # seconds: frames taken in back to back (a queue catching up) set no zero pace
LONGEST = 0.1  # seconds: a slow or stalled stream still flushes 11 frames in about a second
SAMPLES = 30  # intervals the median is taken over

Item = TypeVar('Item')


class Pacer(Generic[Item]):
    """
    Frames waiting to be published, released one stream period apart.

    The first frame of a burst leaves at once. A frame that an input produced in its turn (one
    in, one out) is not held up: each :meth:`add` with ``own_slot`` lets the oldest waiting
    frame leave at once too, so a stream that goes on behind a burst drains it at twice its
    rate instead of lagging behind it for good.
    """

    def __init__(self, samples: int = SAMPLES) -> None:
        """
        Start with nothing waiting and no intervals measured (the period is ``LONGEST``).

        :param samples: how many of the last intake intervals the median is taken over
        """
        self._intake: Deque[float] = deque(maxlen=samples + 1)
        self._waiting: Deque[Item] = deque()
        self._next = float('-inf')
        self._slot = False

    def __len__(self) -> int:
        """Return how many frames are waiting."""
        return len(self._waiting)

    def took_in(self, now: float) -> None:
        """
        Record that an input frame was taken in.

        :param now: monotonic seconds
        """
        self._intake.append(now)

    def period(self) -> float:
        """Return the median interval between the recent intakes, bounded; ``LONGEST`` if none."""
        times = list(self._intake)
        if len(times) < 2:
            return LONGEST
        median = statistics.median(later - earlier for earlier, later in zip(times, times[1:]))
        return min(max(median, SHORTEST), LONGEST)

    def add(self, frames: List[Item], now: float, own_slot: bool) -> None:
        """
        Queue frames behind those waiting.

        :param frames: frames in publishing order
        :param now: monotonic seconds
        :param own_slot: whether they came out of an input's push (its turn to publish one)
        """
        if not frames:
            return
        if not self._waiting:
            self._next = now + self.period() if own_slot else max(self._next, now)
        self._waiting.extend(frames)
        self._slot = self._slot or own_slot

    def release(self, now: float, period: Optional[float] = None) -> List[Item]:
        """
        Take the frames that may leave now.

        :param now: monotonic seconds
        :param period: the gap to keep after a paced frame (the measured period by default)
        :return: zero, one or two frames, oldest first
        """
        released = []
        if self._slot and self._waiting:
            released.append(self._waiting.popleft())
        self._slot = False
        if self._waiting and self._next <= now:
            released.append(self._waiting.popleft())
            self._next = now + (self.period() if period is None else period)
        return released

    def wait(self, now: float) -> Optional[float]:
        """
        Return the seconds until the next frame may leave, or None when none is waiting.

        :param now: monotonic seconds
        """
        if not self._waiting:
            return None
        return 0.0 if self._slot else max(self._next - now, 0.0)
