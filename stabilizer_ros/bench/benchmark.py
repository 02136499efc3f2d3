"""
Benchmark the core: per-frame time by stage at several resolutions, one OpenCV thread.

Frames are generated and rendered before timing starts, so only the stabilizer is measured.
"""

import argparse
import sys
import time
from typing import Dict, List, Optional, Sequence

import cv2
import numpy as np

from ..cli import format_size, int_type, sizes_type
from ..core import Stabilizer, StabilizerConfig
from ..core.gyro import focal_intrinsics
from ..core.stabilizer import STAGES
from ..evaluation.synthetic import ShakySequence

DEFAULT_SIZES = ('640x480', '1280x720', '1920x1080')


def measure(width: int, height: int, frames: int, config: StabilizerConfig,
            seed: int = 5, gyro_rate: float = 0.0) -> Dict[str, np.ndarray]:
    """
    Time every push of a generated sequence, in seconds, overall and per stage.

    :param width: frame width in pixels
    :param height: frame height in pixels
    :param frames: number of frames
    :param config: the stabilizer configuration
    :param seed: random seed of the sequence
    :param gyro_rate: gyro samples per second fed beside the frames (0: vision alone); their
        hand-over to the core counts in ``total``
    :return: arrays of per-frame seconds keyed by stage name and ``total``
    """
    sequence = ShakySequence(width, height, frames, seed=seed)
    images = [sequence.frame(index) for index in range(frames)]
    stabilizer = Stabilizer(config)
    gyro = np.arange(-0.5, sequence.stamps[-1] + 0.5, 1.0 / gyro_rate) if gyro_rate else []
    if gyro_rate:
        stabilizer.intrinsics = focal_intrinsics(0.9 * width, width, height)
    samples: Dict[str, List[float]] = {name: [] for name in STAGES + ('total',)}
    taken = 0
    for image, stamp in zip(images, sequence.stamps):
        start = time.perf_counter()
        while taken < len(gyro) and gyro[taken] <= stamp:
            stabilizer.add_rate(gyro[taken], (0.01, -0.02, 0.005))
            taken += 1
        stabilizer.push(image, float(stamp))
        samples['total'].append(time.perf_counter() - start)
        for name in STAGES:
            samples[name].append(stabilizer.stage_seconds[name])
    stabilizer.flush()
    skip = config.intention.window_after
    return {name: np.array(values[skip:]) for name, values in samples.items()}


def table(results: Dict[str, Dict[str, np.ndarray]]) -> List[str]:
    """
    Format medians and 95th percentiles in milliseconds.

    :param results: per size, the output of :func:`measure`
    :return: lines of the table
    """
    header = f'{"size":>10} {"stage":>9} {"median ms":>10} {"p95 ms":>8}'
    lines = [header, '-' * len(header)]
    for size, samples in results.items():
        for name in STAGES + ('total',):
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
    return 0


if __name__ == '__main__':
    sys.exit(main())
