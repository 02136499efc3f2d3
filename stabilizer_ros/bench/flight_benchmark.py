"""
Benchmark a long forward flight: the stabilizer must hold at its end as at its start.

A generated flight (:class:`~stabilizer_ros.evaluation.synthetic.ForwardFlight`) zooms in by 0.5 %
a frame, pans and rolls with drone jitter, for as many minutes as asked. Every minute it
prints the jitter attenuation against the truth, the largest value any output frame carries
(path, intention, correction, warp), the filter stage's median time and the process's RSS.
"""

import argparse
import resource
import sys
import time
from typing import Dict, List, Optional, Sequence

import cv2
import numpy as np

from ..cli import int_type, INTERRUPTED, size_type
from ..core import Motion, StabilizedFrame, Stabilizer, StabilizerConfig
from ..evaluation.paper_metrics import step_jitter
from ..evaluation.synthetic import ForwardFlight, pose_step


def attenuation(flight: ForwardFlight, corrections: Dict[int, Motion], first: int,
                last: int) -> float:
    """
    Return J_stabilized / J_original against the truth over output frames ``first..last``.

    :param flight: the flight
    :param corrections: the applied correction of at least frames ``first - 1 .. last``
    :param first: the first frame whose step counts
    :param last: the last frame whose step counts
    :return: the ratio (below 1 is better)
    """
    shown, camera, intended = [], [], []
    for index in range(first, last + 1):
        step = pose_step(flight.true(index - 1), flight.true(index))
        camera.append(step)
        shown.append(corrections[index - 1].inverse().then(step).then(corrections[index]))
        intended.append(pose_step(flight.intended(index - 1), flight.intended(index)))
    return step_jitter(shown, intended) / step_jitter(camera, intended)


def largest_value(frame: StabilizedFrame) -> float:
    """
    Return the largest magnitude among the numbers an output frame carries (inf if any is not).

    :param frame: the output frame
    :return: the largest ``|value|`` of its motions and warp
    """
    values = np.concatenate([motion.vector() for motion in
                             (frame.inter_frame, frame.step, frame.path, frame.intention,
                              frame.correction)] + [frame.warp.ravel()])
    return float(np.abs(values).max()) if np.isfinite(values).all() else float('inf')


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Fly, and print a line a minute.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--minutes', type=int_type(2), default=60, help='length of the flight')
    parser.add_argument('--fps', type=int_type(1), default=30, help='frame rate')
    parser.add_argument('--size', type=size_type(), default='160x120', help='WIDTHxHEIGHT')
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    width, height = args.size
    flight = ForwardFlight(width, height, fps=float(args.fps), seed=3)
    stabilizer = Stabilizer(StabilizerConfig())
    minute = 60 * args.fps
    corrections: Dict[int, Motion] = {}
    filter_ms: List[float] = []
    largest = 0.0
    print(f'forward flight {width}x{height} at {args.fps} fps, zoom-in 0.5 % a frame, '
          f'{args.minutes} min; J = jitter attenuation against the truth')
    print(f'{"minute":>6} {"J":>7} {"largest value":>14} {"filter ms":>10} {"RSS MB":>7}')
    delay = stabilizer.config.intention.window_after
    start = time.perf_counter()
    try:
        for index in range(args.minutes * minute + delay + 1):
            for frame in stabilizer.push(flight.frame(index), index / args.fps):
                corrections[frame.index] = frame.correction
                corrections.pop(frame.index - minute - 1, None)
                largest = max(largest, largest_value(frame))
            filter_ms.append(stabilizer.stage_seconds['filter'] * 1e3)
            done = index - delay
            if done >= minute and done % minute == 0:
                value = attenuation(flight, corrections, done - minute + 1, done)
                rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
                print(f'{done // minute:>6} {value:>7.3f} {largest:>14.1f} '
                      f'{np.median(filter_ms):>10.3f} {rss:>7.0f}', flush=True)
                filter_ms, largest = [], 0.0
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return INTERRUPTED
    print(f'{args.minutes * minute} frames in {time.perf_counter() - start:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
