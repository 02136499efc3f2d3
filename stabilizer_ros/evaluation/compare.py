"""
``stabilizer_compare``: this package against ffmpeg vid.stab, ffmpeg deshake and ``vidstab``.

On every clip, in one run: this package with its defaults and with the paper's settings
(full-resolution estimation, black borders, no zoom), ffmpeg's vid.stab in its two passes
(``vidstabdetect``, then ``vidstabtransform`` with ``smoothing=11``: 11 frames each side, the
paper's window), ffmpeg's ``deshake`` with its defaults, and the ``vidstab`` Python package
(``smoothing_window=23``, the same span) when a Python with it is found. For each it measures
the time per frame without decoding, ITF (full frame and central region), stability scores,
cropping ratio and distortion (:mod:`stabilizer_ros.evaluation.evaluate`), and on the
generated sequence the jitter attenuation against the ground truth. It prints one table and
writes it as JSON and as a bar chart.

How each tool is run and timed is in :mod:`stabilizer_ros.evaluation.compare_tools`, how
its frames are scored in :mod:`stabilizer_ros.evaluation.compare_scoring`.
"""

import argparse
from pathlib import Path
import sys
import tempfile
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from .compare_report import table_lines, write_chart
from .compare_scoring import input_steps, input_values, score
from .compare_tools import (Clip, Ffmpeg, Missing, Result, run_ffmpeg, run_ours,
                            run_vidstab_python, SMOOTHING, vidstab_python, VIDSTAB_VENV_HINT)
from .synthetic import ShakySequence
from .video_io import load_video, open_video_writer
from ..cli import json_text, size_type, ToolError

OURS, PAPER, VIDSTAB_FFMPEG, DESHAKE, VIDSTAB_PY = (
    'stabilizer_ros', 'stabilizer_ros (paper)', 'ffmpeg vid.stab', 'ffmpeg deshake',
    'vidstab (python)')
# The paper's mode fills borders with black instead of zooming: its cropping ratio is the
# fitted scale (1 = none), and the black area it shows is not counted in it.
PAPER_CROPPING = 'black borders: crop is the fitted scale; the black area is not counted'
DELAYS = (0, 1, 3, 6)  # intention.window_after of the delay sweep, beside the default 11
DELAY_TOOLS = tuple(f'{OURS}, delay {delay}' for delay in DELAYS)
TOOLS = (OURS,) + DELAY_TOOLS + (PAPER, VIDSTAB_FFMPEG, DESHAKE, VIDSTAB_PY)
PAPER_SETTINGS = {'estimation.scale': 1.0, 'compensation.border': 'black',
                  'compensation.zoom': 1.0, 'intention.filter': 'moving_average'}


def generated_clip(folder: Path, frames: int, width: int = 1280, height: int = 720) -> Clip:
    """
    Write the generated ground-truth sequence as a lossless video and return it.

    :param folder: where ``generated_1280x720.mkv`` goes
    :param frames: its length
    :param width: frame width
    :param height: frame height
    :return: the clip, with the sequence as its truth
    """
    sequence = ShakySequence(width, height, frames, seed=11)
    name = f'generated_{width}x{height}'
    path = folder / f'{name}.mkv'
    writer = open_video_writer(path, sequence.fps, (width, height))
    for index in range(frames):
        writer.write(sequence.frame(index))
    writer.release()
    decoded, _ = load_video(path)  # what every tool sees: the file, decoded
    return Clip(name, path, decoded, sequence.fps, sequence)


def video_clip(path: Path) -> Clip:
    """
    Decode a video file.

    :param path: the file
    :return: the clip
    :raises ToolError: when OpenCV reads no frame of it
    """
    try:
        frames, fps = load_video(path) if path.is_file() else ([], 0.0)
    except ToolError:
        frames = []
    if not frames:
        raise ToolError(f'{path}: no video frame could be read')
    return Clip(path.name, path, frames, fps)


class Comparison:
    """Every tool on every clip; tools that cannot run are skipped with their reason."""

    def __init__(self, args: argparse.Namespace, folder: Path) -> None:
        """
        Find the tools.

        :param args: the command line
        :param folder: scratch folder
        """
        self.region, self.folder = args.region, folder
        self.skipped: Dict[str, str] = {}
        self.ffmpeg: Optional[Ffmpeg] = None
        self.python: Optional[str] = None
        try:
            self.ffmpeg = Ffmpeg(args.ffmpeg)
        except Missing as missing:
            self.skipped[VIDSTAB_FFMPEG] = self.skipped[DESHAKE] = str(missing)
        if self.ffmpeg is not None:
            for tool, names in ((VIDSTAB_FFMPEG, ('vidstabdetect', 'vidstabtransform')),
                                (DESHAKE, ('deshake',))):
                try:
                    self.ffmpeg.require(*names)
                except Missing as missing:
                    self.skipped[tool] = str(missing)
        try:
            self.python = vidstab_python(args.vidstab_python)
        except Missing as missing:
            self.skipped[VIDSTAB_PY] = str(missing)

    def runs(self, clip: Clip) -> Iterator[Tuple[str, Any]]:
        """
        Yield ``(tool, thunk)`` for every tool that can run; each thunk runs it on the clip.

        :param clip: the clip
        :return: the runs, in table order
        """
        yield OURS, lambda: run_ours(clip, {})
        for delay, tool in zip(DELAYS, DELAY_TOOLS):
            yield tool, lambda delay=delay: run_ours(clip, {'intention.window_after': delay})
        yield PAPER, lambda: run_ours(clip, PAPER_SETTINGS)
        decode: Dict[str, Tuple[float, float]] = {}

        def ffmpeg_run(passes: Sequence[str]) -> Tuple[Result, List[np.ndarray]]:
            if 'decode' not in decode:
                decode['decode'] = self.ffmpeg.timed(clip, None)
            return run_ffmpeg(self.ffmpeg, clip, passes, decode['decode'])

        transforms = self.folder / f'{clip.name}.trf'
        if VIDSTAB_FFMPEG not in self.skipped:
            yield VIDSTAB_FFMPEG, lambda: ffmpeg_run(
                [f'vidstabdetect=result={transforms}',
                 f'vidstabtransform=input={transforms}:smoothing={SMOOTHING}'])
        if DESHAKE not in self.skipped:
            yield DESHAKE, lambda: ffmpeg_run(['deshake'])
        if VIDSTAB_PY not in self.skipped:
            yield VIDSTAB_PY, lambda: run_vidstab_python(self.python, clip, self.folder)

    def clip(self, clip: Clip, progress: Any = sys.stderr) -> Dict[str, Any]:
        """
        Run and score every tool on one clip.

        :param clip: the clip
        :param progress: where to say what runs
        :return: the clip's entry of the report
        """
        entry: Dict[str, Any] = {'size': clip.size, 'frames': len(clip.frames),
                                 'input': input_values(clip, self.region), 'tools': {}}
        steps = input_steps(clip)
        for tool, thunk in self.runs(clip):
            print(f'  {clip.name}: {tool} ...', file=progress, flush=True)
            try:
                result, outputs = thunk()
            except ToolError as error:
                entry['tools'][tool] = {'error': str(error)}
                continue
            if len(outputs) != len(clip.frames) and not result.note:
                result.note = f'{len(outputs)} frames out of {len(clip.frames)}'
            if tool == PAPER:
                result.note = '; '.join(filter(None, [result.note, PAPER_CROPPING]))
            score(clip, result, outputs, self.region, steps)
            entry['tools'][tool] = {'frames': result.frames, 'seconds': result.seconds,
                                    'cpu_seconds': result.cpu_seconds, 'fps': result.fps,
                                    **result.values, 'note': result.note}
        return entry


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Compare the stabilizers on the clips and write the table, JSON and chart.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0]
                                     .replace('``', ''))
    parser.add_argument('clips', nargs='*', type=Path, help='video files to compare on')
    parser.add_argument('--out', type=Path, default=Path('stabilizer_compare_output'),
                        help='folder for compare.json, compare.png and the generated clip')
    parser.add_argument('--no-generated', action='store_true',
                        help='leave out the generated 1280x720 ground-truth sequence')
    parser.add_argument('--frames', type=int, default=300,
                        help='length of the generated sequence')
    parser.add_argument('--generated-size', type=size_type(), default=(1280, 720),
                        help=argparse.SUPPRESS)
    parser.add_argument('--region', type=float, default=0.8,
                        help='fraction of width and height, centred, of the central ITF')
    parser.add_argument('--ffmpeg', help='ffmpeg executable (ffmpeg on PATH by default)')
    parser.add_argument('--vidstab-python',
                        help='a Python with the vidstab package (its own venv: '
                             f'{VIDSTAB_VENV_HINT})')
    args = parser.parse_args(argv)
    if not args.clips and args.no_generated:
        parser.error('no clip to compare on: give video files or leave out --no-generated')
    if not 0.0 < args.region <= 1.0 or args.frames < 30:
        parser.error('--region must be in (0, 1] and --frames at least 30')
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch:
        comparison = Comparison(args, Path(scratch))
        for tool, reason in comparison.skipped.items():
            print(f'stabilizer_compare: skipping {tool}: {reason}', file=sys.stderr)
        report: Dict[str, Any] = {}
        try:
            clips = [] if args.no_generated else [generated_clip(
                args.out, args.frames, *args.generated_size)]
            for path in args.clips:
                clips.append(video_clip(path))
                print(f'{path}: {len(clips[-1].frames)} frames', file=sys.stderr)
        except ToolError as error:
            print(f'stabilizer_compare: {error}', file=sys.stderr)
            return 1
        for clip in clips:
            report[clip.name] = comparison.clip(clip)
            clip.frames.clear()
    lines = table_lines(report, args.region)
    print('\n'.join(lines))
    for tool, reason in comparison.skipped.items():
        print(f'skipped {tool}: {reason}')
    (args.out / 'compare.json').write_text(json_text(
        {'region': args.region, 'clips': report, 'skipped': comparison.skipped}, indent=1))
    write_chart(report, args.out / 'compare.png', args.region, TOOLS)
    (args.out / 'compare.txt').write_text('\n'.join(lines) + '\n')
    print(f'wrote {args.out}/compare.json, compare.png, compare.txt')
    return 0


if __name__ == '__main__':
    sys.exit(main())
