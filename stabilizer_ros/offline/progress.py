"""The progress bar of the offline tools."""

import math
import sys
import time
from typing import Optional, TextIO


class Progress:
    """A one-line progress bar with frames/s and ETA, shown only on a terminal."""

    def __init__(self, total: Optional[int], stream: TextIO = sys.stderr) -> None:
        """
        Start timing.

        :param total: frames expected (None when unknown)
        :param stream: where to draw
        """
        self._total, self._stream = total, stream
        self._enabled = stream.isatty()
        self._start = self._last = time.monotonic()

    def update(self, done: int) -> None:
        """
        Redraw at most five times a second.

        :param done: frames processed so far
        """
        now = time.monotonic()
        if not self._enabled or now - self._last < 0.2:
            return
        self._last = now
        rate = done / max(now - self._start, 1e-9)
        if self._total:
            fraction = min(1.0, done / self._total)
            bar = '#' * int(30 * fraction)
            eta = (self._total - done) / rate if rate > 0 else math.inf
            text = f'\r[{bar:<30}] {done}/{self._total} {rate:.1f} frames/s ETA {eta:.0f} s'
        else:
            text = f'\r{done} frames {rate:.1f} frames/s'
        self._stream.write(text)
        self._stream.flush()

    def close(self) -> None:
        """End the line."""
        if self._enabled:
            self._stream.write('\n')
            self._stream.flush()
