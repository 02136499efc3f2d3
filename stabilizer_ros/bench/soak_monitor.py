"""
The monitor of ``stabilizer_soak``: every camera's output and its node's diagnostics and RSS.

It subscribes to every ``stabilized/image_raw`` (the header stamp of each frame and when it came)
and to ``/diagnostics`` in a thread of its own, and samples every node at an interval.
"""

from dataclasses import dataclass, field
import math
import struct
import threading
import time
from typing import Any, Dict, List, Tuple

import numpy as np

from .processes import NodeProcess


@dataclass
class MonitoredCamera:
    """What the monitor knows of one camera and its node."""

    index: int
    node: NodeProcess
    received: List[Tuple[int, float]] = field(default_factory=list)  # (stamp ns, wall time)
    diagnostics: Dict[str, str] = field(default_factory=dict)
    samples: List[Dict[str, float]] = field(default_factory=list)


class Monitor:
    """Subscribe to every camera's output and to /diagnostics, in a thread of its own."""

    def __init__(self, namespace: str, cameras: List[MonitoredCamera]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Image

        self._rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('soak_monitor', namespace=namespace)
        self.cameras = cameras
        self._lock = threading.Lock()
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._subscriptions = [
            self.node.create_subscription(
                Image, f'cam{camera.index}/stabilized/image_raw',
                lambda raw, camera=camera: self._image(camera, raw), qos, raw=True)
            for camera in cameras]
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 50)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def _image(self, camera: MonitoredCamera, raw: bytes) -> None:
        endian = '<' if raw[1] == 1 else '>'
        seconds, nanoseconds = struct.unpack_from(endian + 'iI', raw, 4)
        with self._lock:
            camera.received.append((seconds * 1_000_000_000 + nanoseconds, time.time()))

    def _diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            for camera in self.cameras:
                if status.hardware_id == camera.node.name:
                    with self._lock:
                        camera.diagnostics = {pair.key: pair.value for pair in status.values}

    def matched(self) -> bool:
        """Tell whether every output subscription has found its node."""
        return all(sub.get_publisher_count() > 0 for sub in self._subscriptions)

    def snapshot(self, camera: MonitoredCamera,
                 since: int) -> Tuple[Dict[str, str], int, List[Tuple[int, float]]]:
        """
        Return a camera's latest diagnostics, its received count, and what it received lately.

        :param camera: the camera
        :param since: how many received frames the caller has seen already
        :return: diagnostics, count, the ``(stamp ns, wall time)`` of frames ``since`` onwards
        """
        with self._lock:
            return (dict(camera.diagnostics), len(camera.received),
                    camera.received[since:])

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self._executor.shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def diagnostic_number(values: Dict[str, str], key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def sample_rows(monitor: Monitor, started: float, interval: float,
                last_received: Dict[int, int]) -> List[str]:
    """Take one sample of every camera; return the table rows."""
    rows = []
    now = time.time()
    for camera in monitor.cameras:
        values, count, received = monitor.snapshot(camera, last_received.get(camera.index, 0))
        recent = [wall - stamp / 1e9 for stamp, wall in received]
        last_received[camera.index] = count
        sample = {
            't': time.monotonic() - started, 'rss_mib': camera.node.rss_mib(),
            'frames_in': diagnostic_number(values, 'frames_in'),
            'frames_out': diagnostic_number(values, 'frames_out'),
            'dropped': diagnostic_number(values, 'frames_dropped'),
            'rejected': diagnostic_number(values, 'frames_rejected'),
            'in_hz': diagnostic_number(values, 'input_rate_hz'),
            'out_hz': diagnostic_number(values, 'output_rate_hz'),
            'p50_ms': diagnostic_number(values, 'processing_ms_median'),
            'p95_ms': diagnostic_number(values, 'processing_ms_p95'), 'received': count,
            'recv_hz': len(recent) / interval,
            'age_p95_ms': float(np.percentile(recent, 95) * 1e3) if recent else math.nan,
            'wall': now}
        camera.samples.append(sample)
        rows.append(f'{sample["t"]:7.1f} cam{camera.index:<2d} {sample["frames_in"]:8.0f} '
                    f'{sample["frames_out"]:8.0f} {sample["received"]:8d} '
                    f'{sample["dropped"]:7.0f} {sample["in_hz"]:7.1f} {sample["out_hz"]:7.1f} '
                    f'{sample["p50_ms"]:7.2f} {sample["p95_ms"]:7.2f} '
                    f'{sample["age_p95_ms"]:8.0f} {sample["rss_mib"]:8.1f}')
    return rows


SAMPLE_HEADER = (f'{"t [s]":>7} {"camera":<5} {"in":>8} {"out":>8} {"recv":>8} '
                 f'{"dropped":>7} {"in Hz":>7} {"out Hz":>7} {"p50 ms":>7} {"p95 ms":>7} '
                 f'{"age p95":>8} {"RSS MiB":>8}')


def drain(monitor: Monitor, timeout: float = 60.0) -> None:
    """Wait until every node has put out what it took and the monitor received it."""
    deadline = time.monotonic() + timeout
    stable_since, last = time.monotonic(), None
    while time.monotonic() < deadline:
        state = [monitor.snapshot(camera, len(camera.received))[:2]
                 for camera in monitor.cameras]
        counts = [(values.get('frames_in'), values.get('frames_out'), count)
                  for values, count in state]
        if counts != last:
            stable_since, last = time.monotonic(), counts
        done = all(values.get('frames_out') is not None and
                   int(values['frames_out']) == count and
                   int(values['frames_in']) == int(values['frames_out']) +
                   int(values.get('frames_rejected', '0'))
                   for values, count in state)
        if done and time.monotonic() - stable_since > 2.0:
            return
        time.sleep(0.2)
