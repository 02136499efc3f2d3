"""
Benchmark the core: per-frame time by stage at several resolutions, one OpenCV thread.

Frames are generated and rendered before timing starts, so only the stabilizer is measured.
"""

import argparse
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..cli import format_size, int_type, sizes_type
from ..core import Stabilizer, StabilizerConfig
from ..core.camera_motion import focal_intrinsics
from ..core.stabilizer import STAGES
from ..evaluation.synthetic import ShakySequence

DEFAULT_SIZES = ('640x480', '1280x720', '1920x1080')


def measure(width: int, height: int, frames: int, config: StabilizerConfig,
            seed: int = 5, gyro_rate: float = 0.0) -> Dict[str, np.ndarray]:
    """
    Time every push of a generated sequence, in seconds, overall and per stage.

    With a gyro, a vision-only twin is pushed every frame too, before or after by turns, and
    ``gyro_cost`` pairs the two frame by frame in this thread's CPU time: on a shared machine
    the difference of two wall-clock times is mostly the other processes' turns.

    :param width: frame width in pixels
    :param height: frame height in pixels
    :param frames: number of frames
    :param config: the stabilizer configuration
    :param seed: random seed of the sequence
    :param gyro_rate: gyro samples per second fed beside the frames (0: vision alone); their
        hand-over to the core counts in ``total``
    :return: arrays of per-frame seconds keyed by stage name and ``total``, and with a gyro
        ``gyro_cost``: its CPU time less the twin's
    """
    sequence = ShakySequence(width, height, frames, seed=seed)
    images = [sequence.frame(index) for index in range(frames)]
    timed = _Timed(config, sequence.stamps, width, height, gyro_rate)
    twin = _Timed(config, sequence.stamps, width, height, 0.0) if gyro_rate else None
    samples: Dict[str, List[float]] = {name: [] for name in STAGES + ('total',)}
    cost: List[float] = []
    for index, (image, stamp) in enumerate(zip(images, sequence.stamps)):
        first, second = (twin, timed) if index % 2 else (timed, twin)
        seconds = {run: run.push(image, float(stamp)) for run in (first, second) if run}
        samples['total'].append(seconds[timed][0])
        for name in STAGES:
            samples[name].append(timed.stabilizer.stage_seconds[name])
        if twin is not None:
            cost.append(seconds[timed][1] - seconds[twin][1])
    if cost:
        samples['gyro_cost'] = cost
    skip = config.intention.window_after
    return {name: np.array(values[skip:]) for name, values in samples.items()}


class _Timed:
    """A stabilizer and its gyro's samples, pushed one frame at a time."""

    def __init__(self, config: StabilizerConfig, stamps: np.ndarray, width: int, height: int,
                 gyro_rate: float) -> None:
        self.stabilizer = Stabilizer(config)
        self._gyro = np.arange(-0.5, stamps[-1] + 0.5, 1.0 / gyro_rate).tolist() \
            if gyro_rate else []
        if gyro_rate:
            self.stabilizer.intrinsics = focal_intrinsics(0.9 * width, width, height)
        self._taken = 0

    def push(self, image: np.ndarray, stamp: float) -> Tuple[float, float]:
        """Hand over the gyro samples up to ``stamp``, push the frame: wall and CPU seconds."""
        start, cpu = time.perf_counter(), time.thread_time()
        while self._taken < len(self._gyro) and self._gyro[self._taken] <= stamp:
            self.stabilizer.add_rate(self._gyro[self._taken], (0.01, -0.02, 0.005))
            self._taken += 1
        self.stabilizer.push(image, stamp)
        return time.perf_counter() - start, time.thread_time() - cpu


def table(results: Dict[str, Dict[str, np.ndarray]]) -> List[str]:
    """
    Format medians and 95th percentiles in milliseconds (``gyro_cost`` too, when measured).

    :param results: per size, the output of :func:`measure`
    :return: lines of the table
    """
    header = f'{"size":>10} {"stage":>9} {"median ms":>10} {"p95 ms":>8}'
    lines = [header, '-' * len(header)]
    for size, samples in results.items():
        for name in STAGES + ('total', 'gyro_cost'):
            if name not in samples:
                continue
            values = samples[name] * 1e3
            lines.append(f'{size:>10} {name:>9} {np.median(values):>10.2f} '
                         f'{np.percentile(values, 95):>8.2f}')
        fps = 1.0 / np.median(samples['total'])
        lines.append(f'{size:>10} {"fps":>9} {fps:>10.0f}')
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the benchmark and print the table.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--frames', type=int_type(1), default=200, help='frames per resolution')
    parser.add_argument('--sizes', type=sizes_type(), default=','.join(DEFAULT_SIZES),
                        help='comma-separated WIDTHxHEIGHT list')
    parser.add_argument('--method', default='klt', help='estimation.method')
    parser.add_argument('--gyro-rate', type=int_type(0, 10000), default=0, metavar='HZ',
                        help='also feed a gyro at this rate (the gyro-aided path); 0: none')
    args = parser.parse_args(argv)
    if args.frames <= StabilizerConfig().intention.window_after:
        parser.error('--frames must exceed intention.window_after, whose first frames '
                     'produce no output and are not timed')
    try:
        config = StabilizerConfig().with_values({'estimation.method': args.method})
        Stabilizer(config)
    except ValueError as error:
        parser.error(f'--method: {error}')
    cv2.setNumThreads(1)
    results = {}
    for width, height in args.sizes:
        results[format_size((width, height))] = measure(width, height, args.frames, config,
                                                        gyro_rate=args.gyro_rate)
    gyro = f', gyro {args.gyro_rate} Hz' if args.gyro_rate else ''
    print(f'stabilizer_ros core benchmark: estimation.method={args.method}{gyro}, '
          f'{args.frames} frames per size, OpenCV {cv2.__version__}, 1 thread')
    print('\n'.join(table(results)))
    if args.gyro_rate:
        print('gyro_cost: CPU ms of the gyro path less that of a vision-only twin on the same '
              'frame, the two pushed by turns')
    return 0


if __name__ == '__main__':
    sys.exit(main())
