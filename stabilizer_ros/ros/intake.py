"""
What the node's threads share: the drop-oldest input queue and its counters, and the log.

The subscription callback puts messages, the worker takes them and counts, the diagnostics
timer reads the counts; :class:`Intake` keeps all of it under one lock.
"""

from collections import Counter, deque
import threading
import time
from typing import Any, Deque, Dict, Optional, Tuple

import numpy as np

from ..bridge.settings import Settings
from ..core.gyro_fusion import FusionStatus
from ..core.gyro_sync import SyncReport
from ..core.jitter import JitterEstimate

_LOG_INTERVAL = 5.0  # seconds between repeats of one kind of warning
_TIMING_SAMPLES = 300
JITTER_FRAMES = 300  # frames the diagnostics' estimated J is taken over: 10 s at 30 fps


class RateLimitedLog:
    """Log each kind of problem at most once per interval, with the count since."""

    def __init__(self, logger: Any) -> None:
        self._logger = logger
        self._lock = threading.Lock()
        self._last: Dict[str, float] = {}
        self._suppressed: Counter = Counter()

    def warning(self, kind: str, text: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(kind, -_LOG_INTERVAL) < _LOG_INTERVAL:
                self._suppressed[kind] += 1
                return
            repeats = self._suppressed.pop(kind, 0)
            self._last[kind] = now
        suffix = f' ({repeats} more since the last report)' if repeats else ''
        self._logger.warning(text + suffix)


class Intake:
    """
    The drop-oldest input queue, the pending settings and the counters, under one lock.

    The subscription callback puts, the worker takes and counts, the diagnostics timer reads:
    every field is touched only while holding ``lock``.
    """

    def __init__(self, capacity: int) -> None:
        self.lock = threading.Condition()
        self.capacity = capacity
        self.queue: Deque[Any] = deque()
        self.stopping = False
        self.pending: Optional[Settings] = None
        self.frames_in = 0
        self.frames_out = 0
        self.frozen = 0
        self.dropped = 0
        self.rejected: Counter = Counter()
        self.compressed = 0
        self.compression_failed = 0
        # Gyro samples the worker took from the reader and handed to the core.
        self.imu_in = 0
        self.imu_refused = 0
        self.frames_gyro = 0
        self.gyro_sync = SyncReport()
        # The core's gyro bias and agreement with vision, as of the last frame.
        self.gyro_fusion: Optional[FusionStatus] = None
        self.segment_breaks: Dict[str, int] = {}
        # The estimated J of the frames published, over the last JITTER_FRAMES scored.
        self.jitter = JitterEstimate(JITTER_FRAMES)
        self.processing: Deque[float] = deque(maxlen=_TIMING_SAMPLES)
        self.reported = (0, 0, time.monotonic())

    def put(self, msg: Any) -> bool:
        """Queue a message; return True when the oldest waiting one was dropped for it."""
        with self.lock:
            dropped = len(self.queue) >= self.capacity
            if dropped:
                self.queue.popleft()
                self.dropped += 1
            self.queue.append(msg)
            self.lock.notify()
        return dropped

    def take(self, timeout: float) -> Tuple[Optional[Any], bool]:
        """Wait for a message; return ``(message, stopping)``, message None on timeout."""
        with self.lock:
            if not self.queue and not self.stopping:
                self.lock.wait(timeout)
            if self.queue:
                self.frames_in += 1
                return self.queue.popleft(), False
            return None, self.stopping

    def stop(self) -> None:
        """Make the worker finish what is queued and stop."""
        with self.lock:
            self.stopping = True
            self.lock.notify()

    def report(self) -> Tuple[Dict[str, str], int]:
        """
        Return the diagnostics figures since the last report, and the count of lost frames.

        :return: ``(values, problems)``: the key-value figures, and the frames dropped or
            rejected since the start
        """
        with self.lock:
            now = time.monotonic()
            last_in, last_out, last_time = self.reported
            period = max(now - last_time, 1e-9)
            timings = np.array(self.processing) * 1e3
            values = {
                'input_rate_hz': f'{(self.frames_in - last_in) / period:.1f}',
                'output_rate_hz': f'{(self.frames_out - last_out) / period:.1f}',
                'processing_ms_median': f'{np.median(timings):.2f}' if timings.size else 'nan',
                'processing_ms_p95': (f'{np.percentile(timings, 95):.2f}' if timings.size
                                      else 'nan'),
                'frames_in': str(self.frames_in), 'frames_out': str(self.frames_out),
                'frames_frozen': str(self.frozen), 'frames_dropped': str(self.dropped),
                'frames_rejected': str(sum(self.rejected.values())),
                'frames_compressed': str(self.compressed),
                'compression_failed': str(self.compression_failed),
                'imu_samples': str(self.imu_in), 'imu_refused': str(self.imu_refused),
                'frames_gyro': str(self.frames_gyro),
                'jitter_estimate': f'{self.jitter.recent:.3f}',
            }
            values.update({f'imu_{key}': _diagnostic_text(value)
                           for key, value in self.gyro_sync.figures().items()})
            values.update(_fusion_values(self.gyro_fusion))
            values.update({f'rejected.{reason}': str(count)
                           for reason, count in sorted(self.rejected.items())})
            values.update({f'segment_breaks.{reason}': str(count) for reason, count in
                           sorted(self.segment_breaks.items())})
            self.reported = (self.frames_in, self.frames_out, now)
            return values, self.dropped + sum(self.rejected.values())

    def offer_settings(self, settings: Settings) -> None:
        """Hand accepted settings to the worker, for its next frame (a newer offer replaces)."""
        with self.lock:
            self.pending = settings

    def take_settings(self) -> Optional[Settings]:
        """Return the settings accepted since the last call, or None."""
        with self.lock:
            settings, self.pending = self.pending, None
        return settings


def _diagnostic_text(value: Any) -> str:
    """Write a figure as a diagnostics value: a list space-separated, None as nan."""
    if isinstance(value, list):
        return ' '.join(_diagnostic_text(item) for item in value)
    if isinstance(value, bool):
        return str(value).lower()
    return 'nan' if value is None else str(value)


def _fusion_values(status: Optional[FusionStatus]) -> Dict[str, str]:
    """Return the diagnostics of the gyro's bias estimate and its agreement with vision."""
    if status is None:
        return {}
    return {'gyro_bias': ' '.join(f'{value:.5f}' for value in status.bias),
            'gyro_bias_samples': str(status.samples),
            'gyro_agreement': f'{status.agreement:.3f}', 'frames_fused': str(status.fused)}
