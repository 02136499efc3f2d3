"""
Benchmark the node end to end: camera process -> stabilizer_node process -> subscriber process.

The camera publishes generated bgr8 frames at a fixed rate (reliable, as image_transport
does) and records when each went out; the subscriber records when each stabilized frame
arrived. Latency excludes the window: frame i is complete once frame i + window_after has been
published, so its latency is ``received(i) - published(i + window_after)``. Run once with the
default middleware settings and once with the shipped large shared-memory profile.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from .processes import (add_role_arguments, CameraPublisher, fastdds_profile, node_command,
                        NODE_WINDOW_AFTER, paced)
from ..cli import format_size, parse_size, sizes_type


def _camera(args: argparse.Namespace) -> None:
    camera = CameraPublisher(args.namespace, ['image_raw'], *parse_size(args.size), wait=30.0,
                             settle=1.0)
    published = []
    for index in paced(args.frames, args.fps):
        camera.publish(index, round(index / args.fps * 1e9) + 1_000_000_000)
        published.append(time.time())
    camera.close()
    Path(args.output).write_text(json.dumps(published))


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

    node.create_subscription(Image, 'stabilized/image_raw', keep,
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
    window = NODE_WINDOW_AFTER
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
    add_role_arguments(parser, ('camera', 'sink'))
    parser.add_argument('--size', help=argparse.SUPPRESS)
    parser.add_argument('--frames', type=int, help=argparse.SUPPRESS)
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
    if frames <= NODE_WINDOW_AFTER:
        parser.error(f'--seconds x --fps must exceed {NODE_WINDOW_AFTER} frames, the window the '
                     'latency skips')
    rows: List[str] = [f'{"size":>9} {"profile":>9} {"sent":>5} {"recv":>5} {"lost":>5} '
                       f'{"cam fps":>8} {"out fps":>8} {"lat med ms":>10} {"lat p95 ms":>10}']
    for size in map(format_size, args.sizes):
        for name, profile in (('default', None), ('large_shm', fastdds_profile())):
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
