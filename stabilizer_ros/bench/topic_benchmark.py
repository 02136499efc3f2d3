"""
Benchmark the stabilized camera's topics: what each costs per frame.

Stabilized frames are made first (untimed); then, per codec at the node's defaults, each frame's
encoding into an rclpy ``CompressedImage`` (the worker's cost when someone subscribes) and its
``publish`` to a reliable subscriber in this process are timed, beside the raw image's and the
stabilized ``camera_info``'s (building it from the camera's calibration and the frame's warp).
Run: ``stabilizer_topic_benchmark [--size 1280x720] [--frames 60]``.
"""

import argparse
import array
import os
import sys
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from ..bridge.compression import compressed_message
from ..bridge.conversions import array_to_image_fields
from ..bridge.messages import camera_info_message
from ..bridge.settings import NodeConfig
from ..cli import format_size, int_type, parse_size
from ..core import Stabilizer, StabilizerConfig
from ..evaluation.synthetic import ShakySequence
from ..ros.node import RCLPY_CLASSES

_PERIOD = 1.0 / 30.0  # publish at a camera's pace, so DDS is not measured saturated


def _data(values: np.ndarray) -> array.array:
    buffer = array.array('B')
    buffer.frombytes(values)
    return buffer


def stabilized_frames(width: int, height: int, frames: int) -> List[Any]:
    """
    Return the stabilized frames of a generated sequence.

    :param width: frame width
    :param height: frame height
    :param frames: number of frames
    :return: the core's output frames
    """
    stabilizer = Stabilizer(StabilizerConfig())
    outputs = [out for image, stamp in ShakySequence(width, height, frames, seed=5)
               for out in stabilizer.push(image, float(stamp))]
    return outputs + stabilizer.flush()


def _camera(width: int, height: int) -> CameraInfo:
    focal = 0.8 * width
    k = np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])
    info = CameraInfo(width=width, height=height, distortion_model='plumb_bob')
    info.d = [0.0] * 5
    info.k, info.r = k.ravel(), np.eye(3).ravel()
    info.p = np.hstack((k, np.zeros((3, 1)))).ravel()
    return info


class _Loop:
    """A publisher of each type with a reliable subscriber, in a private rclpy context."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=90 + os.getpid() % 10)  # off the tests
        self.node = rclpy.create_node('topic_benchmark', context=self.context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.received = 0
        self.publishers = {}
        for kind, topic in ((CompressedImage, 'bench/image/compressed'), (Image, 'bench/image'),
                            (CameraInfo, 'bench/camera_info')):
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


def measure(frames: List[Any], loop: _Loop) -> Dict[str, Dict[str, np.ndarray]]:
    """
    Time the compressed output per frame, per codec, the raw image's and the camera_info's.

    :param frames: stabilized frames (bgr8)
    :param loop: the publishers and subscribers
    :return: per case, arrays of per-frame milliseconds (``encode``, ``publish``) and ``kb``
    """
    camera = _camera(frames[0].image.shape[1], frames[0].image.shape[0])
    cases: Dict[str, Tuple[Any, Callable[[Any], Any]]] = {
        f'{codec} (default)': (CompressedImage, lambda frame, config=NodeConfig(
            compressed_format=codec): compressed_message(frame.image, 'bgr8', Image().header,
                                                         config, CompressedImage, _data))
        for codec in ('jpeg', 'png')}
    cases['raw Image'] = (Image, lambda frame: _raw_image(frame.image))
    cases['camera_info'] = (CameraInfo, lambda frame: camera_info_message(
        camera.header, camera, frame.warp, RCLPY_CLASSES))
    return {case: _time_case(frames, build, loop.publishers[kind])
            for case, (kind, build) in cases.items()}


def _raw_image(image: np.ndarray) -> Image:
    height, width, step, data = array_to_image_fields(image, 'bgr8')
    return Image(height=height, width=width, encoding='bgr8', step=step, data=_data(data))


def _time_case(frames: List[Any], build: Callable[[Any], Any],
               publisher: Any) -> Dict[str, np.ndarray]:
    """Build and publish one message per frame at a camera's pace, timing each part."""
    samples: Dict[str, List[float]] = {'encode': [], 'publish': [], 'kb': []}
    for frame in frames:
        start = time.perf_counter()
        msg = build(frame)
        built = time.perf_counter()
        publisher.publish(msg)
        samples['encode'].append((built - start) * 1e3)
        samples['publish'].append((time.perf_counter() - built) * 1e3)
        samples['kb'].append(len(getattr(msg, 'data', b'')) / 1e3)
        time.sleep(_PERIOD)
    return {key: np.array(values) for key, values in samples.items()}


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
    frames = stabilized_frames(*args.size, args.frames)
    cv2.setNumThreads(1)
    loop = _Loop()
    try:
        results = measure(frames, loop)
    finally:
        loop.close()
    print(f'stabilizer_ros compressed output: {format_size(args.size)} bgr8, {len(frames)} '
          f'frames per case, jpeg_quality {NodeConfig().compressed_jpeg_quality}, png_level '
          f'{NodeConfig().compressed_png_level}, OpenCV {cv2.__version__}, 1 thread; encode '
          'includes filling the rclpy message')
    print('\n'.join(table(results)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
