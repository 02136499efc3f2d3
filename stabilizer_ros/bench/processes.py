"""
The processes the benchmarks and the process tests run: a node, and a camera that feeds it.

:class:`NodeProcess` is a ``stabilizer_node`` process with its log; :class:`CameraPublisher`
is the camera role of ``stabilizer_node_benchmark`` and ``stabilizer_soak``: it publishes
generated bgr8 frames (:func:`camera_payloads`, played in a loop), reliable as image_transport
does, at a fixed rate (:func:`paced`).
"""

import argparse
import array
import math
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, Iterator, List, Optional, Sequence

from ..core import StabilizerConfig

DISTINCT_FRAMES = 40
# The frames a node with its default parameters holds back: its output delay.
NODE_WINDOW_AFTER = StabilizerConfig().intention.window_after
PACKAGE = 'stabilizer_ros'


def package_file(*parts: str) -> Path:
    """
    Find one of the package's share files (``config/``, ``launch/``) beside the running code.

    The source tree is looked at when the package runs from one (a checkout, ``pip install
    -e``), then the share directory of an ament install (colcon, a ROS distribution), then
    ``share/`` of this Python's prefix (``pip install`` without ``-e``).

    :param parts: the path inside the share directory, e.g. ``('config', 'stabilizer.yaml')``
    :return: the existing file
    :raises FileNotFoundError: when none of the places has it
    """
    candidates = [Path(__file__).resolve().parents[2].joinpath(*parts)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory(PACKAGE)).joinpath(*parts))
    except (ImportError, LookupError, OSError, ValueError):
        pass
    candidates.append(Path(sys.prefix, 'share', PACKAGE).joinpath(*parts))
    found = next((path for path in candidates if path.exists()), None)
    if found is None:
        raise FileNotFoundError(f'{PACKAGE} has no {"/".join(parts)}; looked at '
                                + ', '.join(map(str, candidates)))
    return found


def fastdds_profile() -> Optional[Path]:
    """
    Find the shipped large shared-memory Fast DDS profile (see :func:`package_file`).

    :return: ``config/fastdds_large_shm.xml``, or None when the package has none
    """
    try:
        return package_file('config', 'fastdds_large_shm.xml')
    except FileNotFoundError:
        return None


def scripts_directory() -> Path:
    """
    Find the folder of the package's installed executables (its console scripts).

    Beside this Python after a ``pip install``; in the ament install's ``lib/stabilizer_ros``
    (where ``ros2 run`` looks) after a colcon build.

    :return: the folder holding ``stabilizer_node``, or the one beside this Python when none does
    """
    candidates = [Path(sys.executable).parent]
    try:
        from ament_index_python.packages import get_package_prefix
        candidates.append(Path(get_package_prefix(PACKAGE), 'lib', PACKAGE))
    except (ImportError, LookupError, OSError, ValueError):
        pass
    return next((folder for folder in candidates if (folder / 'stabilizer_node').exists()),
                candidates[0])


def node_command(namespace: str, *extra: str) -> List[str]:
    """
    Return the command line of a ``stabilizer_node`` in ``namespace``.

    The installed executable is used when there is one (:func:`scripts_directory`), the module
    otherwise.

    :param namespace: the node's namespace (``-r __ns:=...``)
    :param extra: further ``--ros-args`` arguments (``-p``, ``-r``, ``--params-file``)
    :return: the command
    """
    script = scripts_directory() / 'stabilizer_node'
    program = [str(script)] if script.exists() else [sys.executable, '-m',
                                                     'stabilizer_ros.ros.stabilizer_node']
    return program + ['--ros-args', '-r', f'__ns:={namespace}', *extra]


def rss_mib(pid: int) -> float:
    """
    Return the resident set size of a process.

    :param pid: process id
    :return: ``VmRSS`` in MiB, NaN when the process is gone
    """
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


class NodeProcess:
    """A ``stabilizer_node`` process, its output in a log file."""

    def __init__(self, namespace: str, *extra: str,
                 env: Optional[Dict[str, str]] = None) -> None:
        """
        Start the process.

        :param namespace: the node's namespace
        :param extra: further ``--ros-args`` arguments
        :param env: environment (this process's by default)
        """
        self.namespace = namespace
        self.name = f'{namespace.rstrip("/")}/stabilizer'
        self._log = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen(node_command(namespace, *extra), env=env,
                                        stdout=self._log, stderr=subprocess.STDOUT, text=True)

    @property
    def pid(self) -> int:
        """Return the process id."""
        return self.process.pid

    def alive(self) -> bool:
        """Return whether the process still runs."""
        return self.process.poll() is None

    def rss_mib(self) -> float:
        """Return the process's resident set size in MiB (NaN once it exited)."""
        return rss_mib(self.pid)

    def log(self, last: int = 4000) -> str:
        """
        Return the end of what the process printed.

        :param last: characters to return at most
        :return: the text
        """
        self._log.flush()
        self._log.seek(0)
        return self._log.read()[-last:]

    def stop(self, timeout: float = 30.0) -> Optional[int]:
        """
        Send SIGINT (the node flushes and exits) and wait; kill it when it does not exit.

        :param timeout: seconds to wait for the exit
        :return: the exit code, None when it had to be killed
        """
        if self.alive():
            self.process.send_signal(signal.SIGINT)
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return None


def camera_payloads(width: int, height: int) -> List[array.array]:
    """
    Render the camera processes' frames once, as ready ``Image.data`` buffers.

    :param width: frame width
    :param height: frame height
    :return: ``DISTINCT_FRAMES`` bgr8 buffers of a generated sequence, played in a loop
    """
    from ..evaluation.synthetic import ShakySequence

    sequence = ShakySequence(width, height, DISTINCT_FRAMES, seed=3)
    payloads = []
    for index in range(DISTINCT_FRAMES):
        buffer = array.array('B')
        buffer.frombytes(sequence.frame(index).tobytes())
        payloads.append(buffer)
    return payloads


def add_role_arguments(parser: argparse.ArgumentParser, roles: Sequence[str]) -> None:
    """
    Add the hidden options with which a benchmark starts its own role processes.

    :param parser: the benchmark's parser
    :param roles: the ``--role`` values, each naming a process the benchmark runs itself as
    """
    parser.add_argument('--role', choices=roles, help=argparse.SUPPRESS)
    parser.add_argument('--namespace', help=argparse.SUPPRESS)
    parser.add_argument('--output', help=argparse.SUPPRESS)


def paced(count: int, fps: float) -> Iterator[int]:
    """
    Yield ``0 .. count - 1``, each at its tick of a fixed rate from the first.

    :param count: how many ticks
    :param fps: ticks per second
    :return: the tick numbers, each yielded no earlier than its time
    """
    start = time.monotonic()
    for tick in range(count):
        time.sleep(max(0.0, start + tick / fps - time.monotonic()))
        yield tick


class CameraPublisher:
    """A ROS node named ``camera`` publishing generated bgr8 frames on one or more topics."""

    def __init__(self, namespace: str, topics: Sequence[str], width: int, height: int,
                 wait: float, settle: float) -> None:
        """
        Start ROS, render the frames, and wait for every topic's subscriber.

        :param namespace: the node's namespace
        :param topics: the ``sensor_msgs/Image`` topics to publish on
        :param width: frame width
        :param height: frame height
        :param wait: seconds to wait at most for a subscriber on every topic
        :param settle: seconds to wait after that, for the subscriptions to settle
        """
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Image

        self._rclpy, self._image = rclpy, Image
        self._width, self._height = width, height
        self._payloads = camera_payloads(width, height)
        rclpy.init()
        self._node = rclpy.create_node('camera', namespace=namespace)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._publishers = [self._node.create_publisher(Image, topic, qos) for topic in topics]
        deadline = time.monotonic() + wait
        while (min(p.get_subscription_count() for p in self._publishers) < 1
               and time.monotonic() < deadline):
            time.sleep(0.05)
        time.sleep(settle)

    def publish(self, index: int, stamp_ns: Optional[int] = None) -> None:
        """
        Publish frame ``index`` (of the looped frames) on every topic.

        :param index: the frame's number
        :param stamp_ns: its header stamp in ns; the wall clock at each message when None
        """
        for publisher in self._publishers:
            msg = self._image(height=self._height, width=self._width, encoding='bgr8',
                              step=self._width * 3)
            msg.header.frame_id = 'camera'
            stamp = time.time_ns() if stamp_ns is None else stamp_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            msg.data = self._payloads[index % DISTINCT_FRAMES]
            publisher.publish(msg)

    def close(self) -> None:
        """Wait until every message is acknowledged (5 s at most), then stop ROS."""
        for publisher in self._publishers:
            publisher.wait_for_all_acked(self._rclpy.duration.Duration(seconds=5.0))
        self._node.destroy_node()
        self._rclpy.shutdown()
