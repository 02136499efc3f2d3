"""
``stabilizer_sweep``: the paper's exhaustive search for the intention window size.

For N = 1 .. ``--max-window`` the input is stabilized with N frames before and N after each
frame in the intention window. For every N it reports the ITF of the result and the RMSE of
each motion parameter of its intention against the all-samples intention (the paper's eq. 11;
:func:`~stabilizer_ros.evaluation.paper_metrics.all_samples_intention`), plots them as the
paper's Fig. 3 (ITF) and Fig. 4 (RMSE), and reports the knee: the smallest N from which every
curve stays within a stated tolerance of the all-samples result: the ITF within
``--tolerance-db`` of the all-samples ITF, and each RMSE under ``--tolerance-px`` of
displacement at the frame corner (see :func:`limits` and :func:`knee`).

The motion is measured once: the measured steps (and each freeze decision) do not depend on
the window (but for a gap of two or three failed frames at N under 3: the stabilizer with that
N interpolates only the frames of it that it still holds). Per N only the intention is
filtered again and the frames warped again, with the core's own filter
(:func:`~stabilizer_ros.core.intention.paper_corrections`) and compensator, which gives
exactly what a :class:`~stabilizer_ros.core.Stabilizer` with that window and the paper's filter
outputs (a ``crop_aware`` configuration is swept with ``moving_average``), but for the frames
it output while a failed frame's prediction stood, before the frame after that one came and
the stabilizer stepped it anew from both neighbours (``interpolated``).
"""

import argparse
from pathlib import Path
import sys
import time
from typing import Dict, Iterator, List, Optional, Sequence

import numpy as np

from .paper_metrics import all_samples_intention, itf, parameter_rmse
from .sweep_report import format_table, plot, SweepResult, SweepRow, write_csv
from .synthetic import MOTIONS, ShakySequence
from .video_io import load_video
from ..cli import check_paths, input_problem, INTERRUPTED, size_type, ToolError
from ..core import Motion, Stabilizer, StabilizerConfig
from ..core.compensation import Compensator
from ..core.intention import paper_corrections

PAPER_FILTERS = ('moving_average', 'gaussian')


def measure_steps(frames: Sequence[np.ndarray], stamps: Sequence[float],
                  config: StabilizerConfig) -> List[Motion]:
    """
    Run the stabilizer once and return the step its path took at every frame.

    :param frames: the input images
    :param stamps: their times, seconds
    :param config: the stabilizer configuration (its window does not change the steps)
    :return: one ``cur_from_prev`` per frame (frozen frames: interpolated, predicted or the
        identity)
    :raises ValueError: when the stream breaks into segments (size change, stamp backwards)
    """
    stabilizer = Stabilizer(config)
    outputs = []
    for image, stamp in zip(frames, stamps):
        outputs.extend(stabilizer.push(image, float(stamp)))
    outputs.extend(stabilizer.flush())
    if stabilizer.segment_breaks:
        raise ValueError('the input breaks into segments '
                         f'({dict(stabilizer.segment_breaks)}); sweep one segment at a time')
    return [frame.step for frame in outputs]


def cumulative_path(steps: Sequence[Motion]) -> List[Motion]:
    """
    Chain the steps into the ``cur_from_first`` path of a clip.

    :param steps: one ``cur_from_prev`` per frame (the first is not used)
    :return: one motion per frame, the first the identity
    """
    path = [Motion()]
    for step in steps[1:]:
        path.append(path[-1].then(step))
    return path


def paper_config(config: StabilizerConfig, window: int) -> StabilizerConfig:
    """
    Return the configuration with N frames before and N after, and the paper's filter.

    :param config: the configuration (a ``crop_aware`` filter becomes ``moving_average``)
    :param window: N
    :return: the configuration the sweep filters with
    """
    weights = config.intention.filter
    return config.with_values({
        'intention.window_before': window, 'intention.window_after': window,
        'intention.filter': weights if weights in PAPER_FILTERS else 'moving_average'})


def window_corrections(steps: Sequence[Motion], window: int,
                       config: StabilizerConfig) -> List[Motion]:
    """
    Filter the path with N frames before and N after, exactly as the stabilizer would.

    :param steps: the measured steps, one per frame
    :param window: N
    :param config: the configuration (see :func:`paper_config`)
    :return: the wanted correction of every frame, before the crop clamps it
    """
    return paper_corrections(steps, paper_config(config, window).intention)


def stabilized_frames(frames: Sequence[np.ndarray], corrections: Sequence[Motion],
                      config: StabilizerConfig) -> Iterator[np.ndarray]:
    """
    Warp every frame by its correction, clamped by the crop as the stabilizer does.

    :param frames: the input images
    :param corrections: one wanted ``stabilized_from_raw`` per frame
    :param config: the configuration whose compensation is used
    :return: an iterator of the output images
    """
    height, width = frames[0].shape[:2]
    compensator = Compensator(config.compensation, width, height)
    for image, correction in zip(frames, corrections):
        _, warp = compensator.warp_for(correction)
        yield compensator.apply(image, warp)


def sweep(frames: Sequence[np.ndarray], stamps: Sequence[float], max_window: int,
          config: Optional[StabilizerConfig] = None, region: float = 1.0) -> SweepResult:
    """
    Stabilize with every window N = 1 .. ``max_window`` and score each result.

    :param frames: the input images (at least 3)
    :param stamps: their times, seconds
    :param max_window: the largest N
    :param config: the stabilizer configuration apart from the window (defaults otherwise);
        the all-samples intention has moving-average weights, so keep that filter
    :param region: fraction of width and height, centred, that the ITF counts
    :return: one row per N, with the input's and the all-samples result's ITF
    """
    config = config or StabilizerConfig()
    steps = measure_steps(frames, stamps, config)
    path = cumulative_path(steps)
    ideal = all_samples_intention(path)
    rows = []
    for window in range(1, max_window + 1):
        corrections = window_corrections(steps, window, config)
        intention = [measured.then(correction)
                     for measured, correction in zip(path, corrections)]
        rows.append(SweepRow(
            window, itf(stabilized_frames(frames, corrections, config), region),
            parameter_rmse(intention, ideal)))
    ideal_corrections = [measured.inverse().then(intended)
                         for measured, intended in zip(path, ideal)]
    height, width = frames[0].shape[:2]
    return SweepResult(rows, itf(frames, region),
                       itf(stabilized_frames(frames, ideal_corrections, config), region),
                       width, height)


def limits(result: SweepResult, tolerance_px: float,
           tolerance_db: float) -> Dict[str, float]:
    """
    Return how far each curve may be from its all-samples value, in the curve's unit.

    An RMSE counts as reached when the intention it measures is, on average, less than
    ``tolerance_px`` from the all-samples one at the frame corner: tx and ty directly, theta
    and scale (``s - 1``) times the half diagonal ``r``, since a roll by theta (or a zoom by
    s) moves the corner by about ``theta * r`` (or ``(s - 1) * r``) pixels.

    :param result: the sweep (for its frame size)
    :param tolerance_px: pixels at the frame corner, for the RMSE curves
    :param tolerance_db: dB, for the ITF curve
    :return: ``{'itf': dB, 'rmse_scale': ratio, 'rmse_theta': rad, 'rmse_tx': px, ...}``
    """
    radius = float(np.hypot((result.width - 1) / 2.0, (result.height - 1) / 2.0))
    return {'itf': tolerance_db, 'rmse_scale': tolerance_px / radius,
            'rmse_theta': tolerance_px / radius, 'rmse_tx': tolerance_px,
            'rmse_ty': tolerance_px}


def knee(values: Sequence[float], target: float, limit: float) -> Optional[int]:
    """
    Return the smallest N from which a curve stays within ``limit`` of its all-samples value.

    Within means ``|value(N) - target| <= limit`` at N and at every larger N swept, so a
    curve that dips in and out again is not taken at the dip.

    :param values: the curve for N = 1, 2, ...
    :param target: its all-samples value
    :param limit: how far it may be, in its unit
    :return: N, or None when the curve is not within the limit at the largest N
    """
    found = None
    for index in range(len(values) - 1, -1, -1):
        if not abs(values[index] - target) <= limit:
            break
        found = index + 1
    return found


def knees(result: SweepResult, tolerance_px: float = 0.25,
          tolerance_db: float = 0.25) -> Dict[str, Optional[int]]:
    """
    Return every curve's knee and, under ``all``, the largest (None if any curve has none).

    :param result: the sweep
    :param tolerance_px: pixels at the frame corner, for the RMSE curves (see :func:`limits`)
    :param tolerance_db: dB, for the ITF curve
    :return: ``{'itf': N, 'rmse_scale': N, ..., 'all': N}``
    """
    allowed = limits(result, tolerance_px, tolerance_db)
    found = {name: knee(values, target, allowed[name])
             for name, (values, target) in result.curves().items()}
    found['all'] = None if None in found.values() else max(found.values())
    return found


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the sweep and print its table; optionally write the CSV and the plot.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    summary = __doc__.strip().splitlines()[0].replace('``', '')
    parser = argparse.ArgumentParser(description=summary)
    parser.add_argument('input', nargs='?', help='a video file, or the word generated')
    parser.add_argument('--generated', action='store_true',
                        help='sweep a generated shaky sequence (as INPUT generated)')
    parser.add_argument('--max-window', type=int, default=30, help='largest N (1-500)')
    parser.add_argument('--csv', type=Path, help='write one row per N to this CSV file')
    parser.add_argument('--plot', type=Path, help='write the curves to this image (PNG)')
    parser.add_argument('--tolerance-px', type=float, default=0.25,
                        help='knee: largest RMSE against the all-samples intention, pixels '
                        'at the frame corner')
    parser.add_argument('--tolerance-db', type=float, default=0.25,
                        help='knee: largest ITF difference to the all-samples result, dB')
    parser.add_argument('--region', type=float, default=1.0,
                        help='fraction of width and height, centred, that the ITF counts')
    parser.add_argument('--motion', choices=MOTIONS, default='steady',
                        help='generated intended path: a steady pan, or the weaving pan with '
                        'roll and zoom of the demo sequence')
    parser.add_argument('--size', type=size_type(), default=(640, 480),
                        help='generated WIDTHxHEIGHT (default 640x480)')
    parser.add_argument('--frames', type=int, default=200, help='generated sequence length')
    parser.add_argument('--seed', type=int, default=1, help='generated sequence seed')
    args = parser.parse_args(argv)
    generated = args.generated or args.input == 'generated'
    if args.generated and args.input not in (None, 'generated'):
        parser.error('give a video or --generated, not both')
    if not generated and args.input is None:
        parser.error('give a video file, or generated')
    if not 1 <= args.max_window <= 500:
        parser.error('--max-window must be in 1-500')
    if not 0.0 < args.region <= 1.0:
        parser.error('--region must be in (0, 1]')
    if args.tolerance_px < 0.0 or args.tolerance_db < 0.0:
        parser.error('--tolerance-px and --tolerance-db must not be negative')
    if generated and args.frames < 3:
        parser.error('--frames must be at least 3')
    check_paths(parser, {'--csv': args.csv, '--plot': args.plot},
                [] if generated else [Path(args.input)])
    problem = None if generated else input_problem(Path(args.input))
    if problem is not None:
        print(f'stabilizer_sweep: {problem}', file=sys.stderr)
        return 1
    try:
        return _run(args, generated)
    except KeyboardInterrupt:
        print('stabilizer_sweep: interrupted; nothing written', file=sys.stderr)
        return INTERRUPTED


def _run(args: argparse.Namespace, generated: bool) -> int:
    """Sweep what the parsed arguments name, print the table and write the outputs."""
    if generated:
        width, height = args.size
        sequence = ShakySequence(width, height, args.frames, seed=args.seed, motion=args.motion)
        frames = [sequence.frame(index) for index in range(len(sequence))]
        stamps = sequence.stamps
        title = (f'generated {width}x{height}, {len(frames)} frames, {args.motion} pan, '
                 f'seed {args.seed}')
    else:
        try:
            frames, fps = load_video(Path(args.input))
        except ToolError as error:
            print(f'stabilizer_sweep: {error}', file=sys.stderr)
            return 1
        stamps = np.arange(len(frames)) / fps
        if len(frames) < 3:
            print(f'stabilizer_sweep: {args.input} has {len(frames)} frames; at least 3 are '
                  'needed', file=sys.stderr)
            return 1
        height, width = frames[0].shape[:2]
        title = f'{Path(args.input).name}, {width}x{height}, {len(frames)} frames'
    start = time.perf_counter()
    try:
        result = sweep(frames, stamps, args.max_window, region=args.region)
    except ValueError as error:
        print(f'stabilizer_sweep: {error}', file=sys.stderr)
        return 1
    allowed = limits(result, args.tolerance_px, args.tolerance_db)
    found = knees(result, args.tolerance_px, args.tolerance_db)
    print(f'stabilizer_sweep: {title}; N = 1..{args.max_window} before and after; '
          f'{time.perf_counter() - start:.1f} s')
    print('  RMSE (eq. 11) against the all-samples intention, per parameter')
    for line in format_table(result, found, allowed):
        print('  ' + line)
    if args.csv is not None:
        write_csv(result, args.csv)
    if args.plot is not None:
        plot(result, found, allowed, args.plot, title)
    return 0


if __name__ == '__main__':
    sys.exit(main())
