"""
The main job on an embedded default: stabilize a generated shaky drone-like sequence.

Nothing is downloaded: the sequence, with freezes and a dropped-frame gap injected, is made on
the spot with its ground truth, run through the core, and scored with the paper's metrics.
"""

import argparse
from collections import Counter
import sys
import time
from typing import List, Optional, Sequence

import cv2
import numpy as np

from .core import metrics
from .core import Motion, StabilizedFrame, Stabilizer, StabilizerConfig
from .core.synthetic import Drop, FreezeBurst, ShakySequence


def demo_sequence(width: int = 640, height: int = 480, frames: int = 240,
                  seed: int = 7) -> ShakySequence:
    """
    Return the demo's sequence: two freeze bursts ending in jumps and one dropped-frame gap.

    :param width: frame width in pixels
    :param height: frame height in pixels
    :param frames: number of frames
    :param seed: random seed
    :return: the sequence
    """
    bursts = [FreezeBurst(frames // 4, 6, Motion(tx=0.13 * width)),
              FreezeBurst(frames // 2, 10, Motion(ty=-0.14 * height))]
    return ShakySequence(width, height, frames, seed=seed, bursts=bursts,
                         drops=[Drop(3 * frames // 4, 4)])


def run(sequence: ShakySequence, config: StabilizerConfig) -> List[StabilizedFrame]:
    """
    Stabilize a sequence with the streaming API.

    :param sequence: the frames and stamps
    :param config: the stabilizer configuration
    :return: one output per input frame, in order
    """
    stabilizer = Stabilizer(config)
    outputs = []
    for image, stamp in sequence:
        outputs.extend(stabilizer.push(image, stamp))
    outputs.extend(stabilizer.flush())
    return outputs


def summary(sequence: ShakySequence, outputs: Sequence[StabilizedFrame],
            seconds_per_frame: float) -> List[str]:
    """
    Score a run against the sequence's truth.

    :param sequence: the generated sequence
    :param outputs: the stabilizer's outputs for it
    :param seconds_per_frame: median processing time per frame
    :return: lines of the summary table
    """
    flagged = Counter(frame.freeze.reason for frame in outputs if frame.freeze.frozen)
    injected = Counter(sequence.expected_freezes.values())
    kept = [frame.index for frame in outputs if not frame.freeze.frozen and frame.index > 0]
    truth = sequence.true_inter_frame
    stabilized_path = [sequence.true_path[f.index].then(f.correction) for f in outputs]
    attenuation = (metrics.jitter(stabilized_path, sequence.intended_path, kept)
                   / metrics.jitter(sequence.true_path, sequence.intended_path, kept))
    errors = {name: metrics.rmse([getattr(outputs[i].inter_frame, name) for i in kept],
                                 [getattr(truth[i], name) for i in kept])
              for name in ('tx', 'ty', 'theta', 'scale')}
    itf_before = metrics.itf(sequence.frame(i) for i in range(len(sequence)))
    itf_after = metrics.itf(frame.image for frame in outputs)
    return [
        f'frames in / out             {len(sequence)} / {len(outputs)}',
        f'frozen frames (reason)      {_counts(flagged)}',
        f'injected freezes            {_counts(injected)}',
        f'ITF before / after          {itf_before:.2f} dB / {itf_after:.2f} dB',
        f'jitter attenuation          {attenuation:.3f} (the paper reaches < 0.1)',
        'inter-frame RMSE vs truth   tx {tx:.3f} px, ty {ty:.3f} px, theta {theta:.5f} rad, '
        'scale {scale:.5f}'.format(**errors),
        f'core time                   {seconds_per_frame * 1e3:.2f} ms/frame median '
        f'({1.0 / seconds_per_frame:.0f} fps, one OpenCV thread)',
    ]


def _counts(counter: Counter) -> str:
    return ', '.join(f'{reason} {count}' for reason, count in sorted(counter.items())) or 'none'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the demo and print its summary table.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--frames', type=int, default=240, help='sequence length (>= 40)')
    parser.add_argument('--size', default='640x480', help='WIDTHxHEIGHT')
    parser.add_argument('--seed', type=int, default=7, help='random seed of the sequence')
    args = parser.parse_args(argv)
    if args.frames < 40:
        parser.error('--frames must be at least 40, to hold the injected freezes')
    width, height = (int(v) for v in args.size.lower().split('x'))
    cv2.setNumThreads(1)
    sequence = demo_sequence(width, height, args.frames, args.seed)
    config = StabilizerConfig()
    stabilizer, times, outputs = Stabilizer(config), [], []
    for image, stamp in sequence:
        start = time.perf_counter()
        outputs.extend(stabilizer.push(image, stamp))
        times.append(time.perf_counter() - start)
    outputs.extend(stabilizer.flush())
    print(f'stabilizer_ros demo: generated {width}x{height} shaky drone-like sequence, '
          f'{len(sequence)} frames at {sequence.fps:g} fps, seed {args.seed}')
    for line in summary(sequence, outputs, float(np.median(times))):
        print('  ' + line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
