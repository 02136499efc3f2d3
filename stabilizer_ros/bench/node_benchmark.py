"""
Benchmark the node end to end: camera process -> stabilizer_node process -> subscriber process.

The camera publishes generated bgr8 frames at a fixed rate (reliable, as image_transport
does) and records when each went out; the subscriber records when each stabilized frame
arrived. Latency excludes the window: frame i is complete once frame i + window_after has been
published, so its latency is ``received(i) - published(i + window_after)``. Run once with the
default middleware settings and once with the shipped large shared-memory profile.
"""

import argparse
import array
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..cli import format_size, parse_size, sizes_type

DISTINCT_FRAMES = 40


def _profile_path() -> Optional[Path]:
    """Find the shipped Fast DDS profile in the source tree or the installed share folder."""
    candidates = [Path(__file__).resolve().parents[1] / 'config' / 'fastdds_large_shm.xml']
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('stabilizer_ros')) / 'config'
                          / 'fastdds_large_shm.xml')
    except (ImportError, LookupError, OSError, ValueError):
        pass
    return next((path for path in candidates if path.exists()), None)


def node_command(namespace: str, *extra: str) -> List[str]:
    """
    Return the command line of a ``stabilizer_node`` in ``namespace``.

    The installed executable is used when it sits beside this Python, the module otherwise.

    :param namespace: the node's namespace (``-r __ns:=...``)
    :param extra: further ``--ros-args`` arguments (``-p``, ``-r``, ``--params-file``)
    :return: the command
    """
    script = Path(sys.executable).parent / 'stabilizer_node'
    program = [str(script)] if script.exists() else [sys.executable, '-m',
                                                     'stabilizer_ros.ros.node']
    return program + ['--ros-args', '-r', f'__ns:={namespace}', *extra]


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


def _camera(args: argparse.Namespace) -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    width, height = parse_size(args.size)
    payloads = camera_payloads(width, height)
    rclpy.init()
    node = rclpy.create_node('camera', namespace=args.namespace)
    publisher = node.create_publisher(
        Image, 'image_raw', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 30.0
    while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    published = []
    start = time.monotonic()
    for index in range(args.frames):
        target = start + index / args.fps
        time.sleep(max(0.0, target - time.monotonic()))
        msg = Image(height=height, width=width, encoding='bgr8', step=width * 3)
        msg.header.frame_id = 'camera'
        nanoseconds = round(index / args.fps * 1e9) + 1_000_000_000
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(nanoseconds, 1_000_000_000)
        msg.data = payloads[index % DISTINCT_FRAMES]
        publisher.publish(msg)
        published.append(time.time())
    publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    Path(args.output).write_text(json.dumps(published))
    node.destroy_node()
    rclpy.shutdown()


def _sink(args: argparse.Namespace) -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node('sink', namespace=args.namespace)
    received: Dict[int, float] = {}

    def keep(msg: Image) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 - 1.0
        received[round(stamp * args.fps)] = time.time()

    node.create_subscription(Image, 'image_stabilized', keep,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + args.frames / args.fps + 40.0
    idle_since = time.monotonic()
    while time.monotonic() < deadline and len(received) < args.frames:
        count = len(received)
        rclpy.spin_once(node, timeout_sec=0.1)
        if len(received) != count:
            idle_since = time.monotonic()
        elif received and time.monotonic() - idle_since > 5.0:
            break
    Path(args.output).write_text(json.dumps(received))
    node.destroy_node()
    rclpy.shutdown()


def run_case(size: str, fps: float, frames: int, profile: Optional[Path]) -> Dict[str, float]:
    """
    Run camera, node and subscriber as three processes and measure.

    :param size: ``WIDTHxHEIGHT``
    :param fps: camera rate
    :param frames: frames the camera sends
    :param profile: Fast DDS XML profile for all three processes, or None for the defaults
    :return: frames sent and received, sustained output rate, latency median and p95 (ms)
    """
    window = 11
    env = dict(os.environ, ROS_DOMAIN_ID=str(60 + os.getpid() % 30))
    if profile is not None:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    namespace = f'/bench_{os.getpid()}'
    with tempfile.TemporaryDirectory() as folder:
        common = ['--size', size, '--fps', str(fps), '--frames', str(frames),
                  '--namespace', namespace]
        module = [sys.executable, '-m', 'stabilizer_ros.bench.node_benchmark']
        node = subprocess.Popen(node_command(namespace, '-p', 'flush_timeout:=2.0',
                                             '--log-level', 'warn'), env=env)
        sink = subprocess.Popen(module + ['--role', 'sink', '--output',
                                          f'{folder}/sink.json'] + common, env=env)
        camera = subprocess.Popen(module + ['--role', 'camera', '--output',
                                            f'{folder}/camera.json'] + common, env=env)
        camera.wait()
        sink.wait()
        node.send_signal(2)
        node.wait(timeout=30)
        published = json.loads(Path(f'{folder}/camera.json').read_text())
        received = {int(k): v for k, v in
                    json.loads(Path(f'{folder}/sink.json').read_text()).items()}
    latencies = [received[i] - published[i + window] for i in range(frames - window)
                 if i in received]
    streamed = sorted(received[i] for i in range(frames - window) if i in received)
    span = streamed[-1] - streamed[0] if len(streamed) > 1 else 0.0
    latencies_ms = np.array(latencies or [np.nan]) * 1e3
    return {'sent': frames, 'received': len(received), 'lost': frames - len(received),
            'camera_fps': (frames - 1) / (published[-1] - published[0]),
            'output_fps': (len(streamed) - 1) / span if span else float('nan'),
            'latency_ms_median': float(np.median(latencies_ms)),
            'latency_ms_p95': float(np.percentile(latencies_ms, 95))}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the benchmark (or one of its roles) and print the table.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--sizes', type=sizes_type(), default='640x480,1280x720',
                        help='comma-separated WIDTHxHEIGHT list')
    parser.add_argument('--fps', type=float, default=60.0)
    parser.add_argument('--seconds', type=float, default=10.0, help='camera run per case')
    parser.add_argument('--role', choices=('camera', 'sink'), help=argparse.SUPPRESS)
    parser.add_argument('--size', help=argparse.SUPPRESS)
    parser.add_argument('--frames', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--namespace', help=argparse.SUPPRESS)
    parser.add_argument('--output', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'camera':
        _camera(args)
        return 0
    if args.role == 'sink':
        _sink(args)
        return 0
    if not (args.fps > 0 and args.seconds > 0):
        parser.error('--fps and --seconds must be positive')
    frames = int(args.seconds * args.fps)
    if frames <= 11:
        parser.error('--seconds x --fps must exceed 11 frames, the window the latency skips')
    rows: List[str] = [f'{"size":>9} {"profile":>9} {"sent":>5} {"recv":>5} {"lost":>5} '
                       f'{"cam fps":>8} {"out fps":>8} {"lat med ms":>10} {"lat p95 ms":>10}']
    for size in map(format_size, args.sizes):
        for name, profile in (('default', None), ('large_shm', _profile_path())):
            result = run_case(size, args.fps, frames, profile)
            rows.append(f'{size:>9} {name:>9} {result["sent"]:>5} {result["received"]:>5} '
                        f'{result["lost"]:>5} {result["camera_fps"]:>8.1f} '
                        f'{result["output_fps"]:>8.1f} '
                        f'{result["latency_ms_median"]:>10.1f} '
                        f'{result["latency_ms_p95"]:>10.1f}')
            print(rows[-1] if len(rows) > 2 else '\n'.join(rows), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
