"""
Benchmark the compressed output: what ``stabilized/image_raw/compressed`` costs per frame.

Stabilized frames are made first (untimed); then, per codec at the node's defaults, each frame's
encoding into an rclpy ``CompressedImage`` (the worker's cost when someone subscribes) and its
``publish`` to a reliable subscriber in this process are timed, beside the raw image's publish.
Run: ``python -m stabilizer_ros.bench.compression_benchmark [--size 1280x720] [--frames 60]``.
"""

import argparse
import array
import os
import sys
import threading
import time
from typing import Any, Dict, List, Optional, Sequence

import cv2
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image

from ..bridge.compression import compressed_message
from ..bridge.conversions import array_to_image_fields
from ..bridge.settings import NodeConfig
from ..cli import format_size, int_type, parse_size
from ..core import Stabilizer, StabilizerConfig
from ..evaluation.synthetic import ShakySequence

_PERIOD = 1.0 / 30.0  # publish at a camera's pace, so DDS is not measured saturated


def _data(values: np.ndarray) -> array.array:
    buffer = array.array('B')
    buffer.frombytes(values)
    return buffer


def stabilized_frames(width: int, height: int, frames: int) -> List[np.ndarray]:
    """
    Return the stabilized bgr8 images of a generated sequence.

    :param width: frame width
    :param height: frame height
    :param frames: number of frames
    :return: one stabilized image per frame
    """
    stabilizer = Stabilizer(StabilizerConfig())
    outputs = [out for image, stamp in ShakySequence(width, height, frames, seed=5)
               for out in stabilizer.push(image, float(stamp))]
    return [out.image for out in outputs + stabilizer.flush()]


class _Loop:
    """A publisher of each type with a reliable subscriber, in a private rclpy context."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=90 + os.getpid() % 10)  # off the tests
        self.node = rclpy.create_node('compression_benchmark', context=self.context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.received = 0
        self.publishers = {}
        for kind, topic in ((CompressedImage, 'bench/image/compressed'), (Image, 'bench/image')):
            self.publishers[kind] = self.node.create_publisher(kind, topic, qos)
            self.node.create_subscription(kind, topic, self._count, qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 10.0
        while any(not p.get_subscription_count() for p in self.publishers.values()):
            if time.monotonic() > deadline:
                raise RuntimeError('the benchmark subscribers did not match within 10 s')
            time.sleep(0.01)

    def _count(self, _: Any) -> None:
        self.received += 1

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def measure(images: List[np.ndarray], loop: _Loop) -> Dict[str, Dict[str, np.ndarray]]:
    """
    Time the compressed output per frame, per codec, and the raw image's publish.

    :param images: stabilized bgr8 images
    :param loop: the publishers and subscribers
    :return: per case, arrays of per-frame milliseconds (``encode``, ``publish``) and ``kb``
    """
    results: Dict[str, Dict[str, List[float]]] = {}
    for codec in ('jpeg', 'png'):
        config = NodeConfig(compressed_format=codec)
        samples = results.setdefault(f'{codec} (default)', {'encode': [], 'publish': [],
                                                            'kb': []})
        for image in images:
            start = time.perf_counter()
            msg = compressed_message(image, 'bgr8', Image().header, config, CompressedImage,
                                     _data)
            encoded = time.perf_counter()
            loop.publishers[CompressedImage].publish(msg)
            samples['encode'].append((encoded - start) * 1e3)
            samples['publish'].append((time.perf_counter() - encoded) * 1e3)
            samples['kb'].append(len(msg.data) / 1e3)
            time.sleep(_PERIOD)
    raw = results.setdefault('raw Image', {'encode': [], 'publish': [], 'kb': []})
    for image in images:
        start = time.perf_counter()
        height, width, step, data = array_to_image_fields(image, 'bgr8')
        msg = Image(height=height, width=width, encoding='bgr8', step=step, data=_data(data))
        built = time.perf_counter()
        loop.publishers[Image].publish(msg)
        raw['encode'].append((built - start) * 1e3)
        raw['publish'].append((time.perf_counter() - built) * 1e3)
        raw['kb'].append(len(msg.data) / 1e3)
        time.sleep(_PERIOD)
    return {case: {key: np.array(values) for key, values in samples.items()}
            for case, samples in results.items()}


def table(results: Dict[str, Dict[str, np.ndarray]]) -> List[str]:
    """
    Format the medians (and 95th percentiles of the times).

    :param results: output of :func:`measure`
    :return: lines of the table
    """
    header = (f'{"case":>15} {"encode ms":>10} {"p95":>7} {"publish ms":>11} {"p95":>7} '
              f'{"size KB":>8}')
    lines = [header, '-' * len(header)]
    for case, samples in results.items():
        encode, publish = samples['encode'], samples['publish']
        lines.append(f'{case:>15} {np.median(encode):>10.2f} {np.percentile(encode, 95):>7.2f} '
                     f'{np.median(publish):>11.2f} {np.percentile(publish, 95):>7.2f} '
                     f'{np.median(samples["kb"]):>8.0f}')
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the benchmark and print the table.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--size', type=parse_size, default=(1280, 720), help='WIDTHxHEIGHT')
    parser.add_argument('--frames', type=int_type(1, 2000), default=60,
                        help='stabilized frames per case')
    args = parser.parse_args(argv)
    images = stabilized_frames(*args.size, args.frames)
    cv2.setNumThreads(1)
    loop = _Loop()
    try:
        results = measure(images, loop)
    finally:
        loop.close()
    print(f'stabilizer_ros compressed output: {format_size(args.size)} bgr8, {len(images)} '
          f'frames per case, jpeg_quality {NodeConfig().compressed_jpeg_quality}, png_level '
          f'{NodeConfig().compressed_png_level}, OpenCV {cv2.__version__}, 1 thread; encode '
          'includes filling the rclpy message')
    print('\n'.join(table(results)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
