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

Timing. This package is timed around ``push``/``flush`` on frames decoded beforehand, with one
OpenCV thread. ffmpeg runs with its default threads to a null sink; the time of a decode-only
run of the same file is taken off (each run timed three times, the median kept). ``vidstab``
is timed around ``VidStab.stabilize`` less a decode-only and an encode-only pass in its own
process. CPU seconds are reported beside wall seconds, since ffmpeg may use both cores.
"""

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from . import metrics
from .evaluate import (EvaluationError, json_ready, read_video, read_video_file,
                       StreamMeter)
from .synthetic import ShakySequence
from .video_io import open_video_writer
from ..cli import ToolError
from ..core import Stabilizer, StabilizerConfig
from ..core.geometry import image_center, Motion

OURS, PAPER, VIDSTAB_FFMPEG, DESHAKE, VIDSTAB_PY = (
    'stabilizer_ros', 'stabilizer_ros (paper)', 'ffmpeg vid.stab', 'ffmpeg deshake',
    'vidstab (python)')
DELAYS = (0, 1, 3, 6)  # intention.window_after of the delay sweep, beside the default 11
DELAY_TOOLS = tuple(f'{OURS}, delay {delay}' for delay in DELAYS)
TOOLS = (OURS,) + DELAY_TOOLS + (PAPER, VIDSTAB_FFMPEG, DESHAKE, VIDSTAB_PY)
PAPER_SETTINGS = {'estimation.scale': 1.0, 'compensation.border': 'black',
                  'compensation.zoom': 1.0, 'intention.filter': 'moving_average'}
SMOOTHING = 11  # frames each side, as the paper's window
FFMPEG_REPEATS = 3  # a short clip's pass less its decode is small: take a median
VIDSTAB_PY_WINDOW = 2 * SMOOTHING + 1
VIDSTAB_VENV_HINT = ('python3 -m venv .venv-vidstab && .venv-vidstab/bin/pip install vidstab '
                     "'numpy<2' 'opencv-python-headless<4.11'")
METRIC_KEYS = ('itf', 'itf_central', 'stability_translation', 'stability_rotation',
               'cropping_ratio', 'distortion')


@dataclass
class Clip:
    """A clip to compare on: its file, its decoded frames, and the truth when generated."""

    name: str
    path: Path
    frames: List[np.ndarray]
    fps: float
    truth: Optional[ShakySequence] = None

    @property
    def size(self) -> str:
        """Return ``WIDTHxHEIGHT``."""
        height, width = self.frames[0].shape[:2]
        return f'{width}x{height}'


@dataclass
class Result:
    """One tool's run on one clip."""

    frames: int = 0
    seconds: float = math.nan  # wall, decoding left out
    cpu_seconds: float = math.nan
    values: Dict[str, float] = field(default_factory=dict)
    note: str = ''

    @property
    def fps(self) -> float:
        """Return frames per wall second, decoding left out."""
        return self.frames / self.seconds if self.seconds > 0 else math.nan


class Missing(Exception):
    """A tool that cannot run here, with the sentence that says what is missing."""


# -- clips ------------------------------------------------------------------------------------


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
    decoded = list(read_video(path))  # what every tool sees: the file, decoded
    return Clip(name, path, decoded, sequence.fps, sequence)


def video_clip(path: Path) -> Clip:
    """
    Decode a video file.

    :param path: the file
    :return: the clip
    :raises ToolError: when OpenCV reads no frame of it
    """
    try:
        frames, fps = read_video_file(path) if path.is_file() else ([], 0.0)
    except EvaluationError:
        frames = []
    if not frames:
        raise ToolError(f'{path}: no video frame could be read')
    return Clip(path.name, path, frames, fps)


# -- the tools ----------------------------------------------------------------------------------


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _self_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_ours(clip: Clip, values: Dict[str, Any]) -> Tuple[Result, List[np.ndarray]]:
    """
    Stabilize the decoded frames with the core, timing only the core, on one OpenCV thread.

    The timed pass drops each output as a sink would; the outputs are then made again (the
    core is deterministic) to be scored. Keeping them in the timed pass would time the
    kernel handing out fresh pages for every frame instead of the core.

    :param clip: the clip
    :param values: configuration values that differ from the defaults
    :return: the timing and the output frames
    """
    config = StabilizerConfig().with_values(values)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        stabilizer, frames, seconds, cpu = Stabilizer(config), 0, 0.0, _self_cpu()
        for index, image in enumerate(clip.frames):
            start = time.perf_counter()
            frames += len(stabilizer.push(image, index / clip.fps))
            seconds += time.perf_counter() - start
        start = time.perf_counter()
        frames += len(stabilizer.flush())
        seconds += time.perf_counter() - start
        cpu = _self_cpu() - cpu
    finally:
        cv2.setNumThreads(threads)
    stabilizer, outputs = Stabilizer(config), []
    for index, image in enumerate(clip.frames):
        outputs += [frame.image for frame in stabilizer.push(image, index / clip.fps)]
    outputs += [frame.image for frame in stabilizer.flush()]
    return Result(frames, seconds, cpu), outputs


class Ffmpeg:
    """The ffmpeg executable and the filters it has."""

    def __init__(self, executable: Optional[str]) -> None:
        """
        Find ffmpeg and list its filters.

        :param executable: path or name of ffmpeg
        :raises Missing: when there is no ffmpeg
        """
        found = shutil.which(executable or 'ffmpeg')
        if found is None:
            raise Missing(f'ffmpeg not found ({executable or "ffmpeg"}): install it, e.g. '
                          '`apt-get install ffmpeg`, which brings libvidstab')
        self.executable = found
        listing = subprocess.run([found, '-hide_banner', '-filters'], capture_output=True,
                                 text=True, check=False).stdout
        self.filters = {line.split()[1] for line in listing.splitlines()
                        if len(line.split()) > 2 and line.startswith(' ')}

    def require(self, *names: str) -> None:
        """
        Check that ffmpeg has these filters.

        :param names: filter names
        :raises Missing: naming the absent ones
        """
        absent = [name for name in names if name not in self.filters]
        if absent:
            raise Missing(f'{self.executable} lacks the filter(s) {", ".join(absent)}: '
                          'install an ffmpeg built with them (Debian/Ubuntu `apt-get install '
                          'ffmpeg` has libvidstab)')

    def _command(self, clip: Clip, graph: Optional[str], *output: str) -> List[str]:
        # vid.stab takes only planar YUV; the generated clip is FFV1 BGR. A no-op on the
        # usual yuv420p clips, and the decode-only run converts too, so its cost cancels.
        filters = 'format=yuv420p' + (f',{graph}' if graph else '')
        return [self.executable, '-nostdin', '-hide_banner', '-v', 'error', '-i',
                str(clip.path), '-map', '0:v:0', '-an', '-fps_mode', 'passthrough',
                '-vf', filters, *output]

    def timed(self, clip: Clip, graph: Optional[str]) -> Tuple[float, float]:
        """
        Run a filter graph (or none) over the clip into a null sink.

        :param clip: the clip
        :param graph: ``-vf`` filter graph, None to only decode
        :return: wall and CPU seconds, each the median of ``FFMPEG_REPEATS`` runs
        :raises ToolError: when ffmpeg fails
        """
        walls, cpus = [], []
        for _ in range(FFMPEG_REPEATS):
            cpu, start = _children_cpu(), time.perf_counter()
            run = subprocess.run(self._command(clip, graph, '-f', 'null', '-'),
                                 capture_output=True, text=True, check=False)
            walls.append(time.perf_counter() - start)
            cpus.append(_children_cpu() - cpu)
            if run.returncode != 0:
                raise ToolError(f'ffmpeg failed on {clip.name} ({graph}): '
                                f'{run.stderr.strip()}')
        return statistics.median(walls), statistics.median(cpus)

    def frames(self, clip: Clip, graph: str) -> List[np.ndarray]:
        """
        Return the filtered frames as BGR images.

        :param clip: the clip
        :param graph: ``-vf`` filter graph
        :return: the output frames
        :raises ToolError: when ffmpeg fails
        """
        height, width = clip.frames[0].shape[:2]
        run = subprocess.run(self._command(clip, graph, '-f', 'rawvideo', '-pix_fmt', 'bgr24',
                                           'pipe:1'), capture_output=True, check=False)
        if run.returncode != 0:
            raise ToolError(f'ffmpeg failed on {clip.name} ({graph}): '
                            f'{run.stderr.decode(errors="replace").strip()}')
        size = width * height * 3
        count = len(run.stdout) // size
        data = np.frombuffer(run.stdout, np.uint8, count * size)
        return list(data.reshape(count, height, width, 3))


def run_ffmpeg(ffmpeg: Ffmpeg, clip: Clip, passes: Sequence[str],
               decode: Tuple[float, float]) -> Tuple[Result, List[np.ndarray]]:
    """
    Time the passes (each less one decode) and read the last one's frames.

    :param ffmpeg: ffmpeg
    :param clip: the clip
    :param passes: filter graphs run in turn; the last one makes the output
    :param decode: wall and CPU seconds of a decode-only run
    :return: the timing and the output frames
    """
    seconds = cpu = 0.0
    for graph in passes:
        wall, used = ffmpeg.timed(clip, graph)
        seconds += max(wall - decode[0], 1e-6)
        cpu += max(used - decode[1], 0.0)
    outputs = ffmpeg.frames(clip, passes[-1])
    return Result(len(outputs), seconds, cpu), outputs


def vidstab_python(explicit: Optional[str]) -> str:
    """
    Find a Python that has the ``vidstab`` package.

    :param explicit: ``--vidstab-python``, else ``$STABILIZER_VIDSTAB_PYTHON``, else
        ``.venv-vidstab/bin/python`` under the working directory
    :return: its path
    :raises Missing: when there is none, saying how to make one
    """
    candidate = explicit or os.environ.get('STABILIZER_VIDSTAB_PYTHON') or \
        str(Path('.venv-vidstab') / 'bin' / 'python')
    if not Path(candidate).exists():
        raise Missing(f'no Python with vidstab at {candidate}; it pins numpy below 2, so make '
                      f'it a venv of its own: {VIDSTAB_VENV_HINT}, or pass --vidstab-python')
    probe = subprocess.run([candidate, '-c', 'import vidstab'], capture_output=True, text=True,
                           check=False)
    if probe.returncode != 0:
        raise Missing(f'{candidate} cannot import vidstab: '
                      f'{probe.stderr.strip().splitlines()[-1] if probe.stderr else "?"}; '
                      f'make its venv with: {VIDSTAB_VENV_HINT}')
    return candidate


def run_vidstab_python(python: str, clip: Clip, folder: Path) -> Tuple[Result, List[np.ndarray]]:
    """
    Run ``vidstab`` in its own Python on the clip file and read its output.

    :param python: the Python with vidstab
    :param clip: the clip
    :param folder: scratch folder for its output file
    :return: the timing and the output frames
    :raises ToolError: when the run fails
    """
    output = folder / f'vidstab_{clip.path.stem}.avi'
    worker = Path(__file__).with_name('vidstab_worker.py')
    cpu = _children_cpu()
    run = subprocess.run([python, str(worker), str(clip.path), str(output),
                          str(VIDSTAB_PY_WINDOW)], capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise ToolError(f'vidstab failed on {clip.name}: {run.stderr.strip()[-500:]}')
    timing = json.loads(run.stdout.strip().splitlines()[-1])
    seconds = timing['seconds'] - timing['decode_seconds'] - timing['encode_seconds']
    share = seconds / (timing['seconds'] + timing['decode_seconds'] + timing['encode_seconds'])
    outputs = list(read_video(output))
    output.unlink()
    note = '' if len(outputs) == len(clip.frames) else \
        f'{len(clip.frames) - len(outputs)} frame(s) fewer out than in'
    return Result(len(outputs), max(seconds, 1e-6), (_children_cpu() - cpu) * share,
                  note=note), outputs


# -- scoring --------------------------------------------------------------------------------


def score(clip: Clip, result: Result, outputs: List[np.ndarray], region: float,
          input_steps: Sequence[float]) -> None:
    """
    Fill in a result's metrics from its output frames.

    The input's own metrics are the same for every tool, so only the output stream and the
    (input, output) pairs are scored here (:func:`input_values` scores the input once).

    :param clip: the clip (input frames and truth)
    :param result: the result to fill in
    :param outputs: the tool's output frames, one per input frame
    :param region: central region of the central ITF
    :param input_steps: the input's frame steps (:class:`metrics.StepMeter`), for the jolts
    """
    stream, cropping, steps = StreamMeter(region), metrics.CroppingMeter(), metrics.StepMeter()
    for index, output in enumerate(outputs):
        stream.add(output)
        steps.add(output)
        if index < len(clip.frames):
            cropping.add(clip.frames[index], output)
    result.values = {**stream.values(), 'cropping_ratio': cropping.cropping_ratio,
                     'distortion': cropping.distortion,
                     'jolts': metrics.jolt_count(input_steps, steps.steps)}
    if clip.truth is not None:
        result.values['jitter_attenuation'] = jitter_attenuation(clip, cropping)


def input_steps(clip: Clip) -> List[float]:
    """
    Return the input's frame steps, which every tool's jolts are counted against.

    :param clip: the clip
    :return: one :func:`metrics.frame_step` per consecutive pair, pixels
    """
    meter = metrics.StepMeter()
    for frame in clip.frames:
        meter.add(frame)
    return meter.steps


def input_values(clip: Clip, region: float) -> Dict[str, float]:
    """
    Return the input's own metrics (no cropping or distortion: nothing was done to it).

    :param clip: the clip
    :param region: central region of the central ITF
    :return: the metrics
    """
    stream = StreamMeter(region)
    for frame in clip.frames:
        stream.add(frame)
    return stream.values()


def jitter_attenuation(clip: Clip, cropping: metrics.CroppingMeter) -> float:
    """
    Return J_output / J_input against the truth, for any tool, from its frames alone.

    The path an output frame shows is the true camera path followed by that frame's fitted
    ``output_from_input`` similarity, and then by the inverse of the tool's fixed zoom (the
    median fitted scale): jitter is measured in input pixels, so a tool that zooms more is
    not charged for magnifying what it leaves.

    :param clip: the generated clip
    :param cropping: the meter that fitted every (input, output) pair of the tool
    :return: the ratio (NaN when too few pairs could be fitted)
    """
    truth = clip.truth
    height, width = clip.frames[0].shape[:2]
    center = image_center(width, height)
    fitted = {index: Motion.from_matrix(matrix, center)
              for index, matrix in enumerate(cropping.output_from_input) if matrix is not None}
    if len(fitted) < 3:
        return math.nan
    unzoom = Motion(scale=1.0 / statistics.median(motion.scale for motion in fitted.values()))
    shown = [truth.true_path[i].then(fitted[i]).then(unzoom) if i in fitted else Motion()
             for i in range(len(truth))]
    before = metrics.jitter(truth.true_path, truth.intended_path)
    return metrics.jitter(shown, truth.intended_path, sorted(fitted)) / before


# -- the run ----------------------------------------------------------------------------------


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
            score(clip, result, outputs, self.region, steps)
            entry['tools'][tool] = {'frames': result.frames, 'seconds': result.seconds,
                                    'cpu_seconds': result.cpu_seconds, 'fps': result.fps,
                                    **result.values, 'note': result.note}
        return entry


def goals(report: Dict[str, Any]) -> Dict[str, Dict[str, Any]]:
    """
    Compare this package (defaults) with vid.stab on every clip.

    :param report: the clips' entries
    :return: per clip, when both ran: the frames/s ratio (the goal's), the CPU time ratio,
        and the central ITF difference (dB)
    """
    result = {}
    for name, entry in report.items():
        ours, theirs = entry['tools'].get(OURS, {}), entry['tools'].get(VIDSTAB_FFMPEG, {})
        if 'fps' in ours and 'fps' in theirs:
            result[name] = {
                'fps_ratio': ours['fps'] / theirs['fps'],
                'cpu_ratio': theirs['cpu_seconds'] / ours['cpu_seconds'],
                'itf_central_gain_db': ours['itf_central'] - theirs['itf_central'],
                'fps_goal_met': ours['fps'] >= 4.0 * theirs['fps'],
                'itf_goal_met': ours['itf_central'] >= theirs['itf_central'] + (
                    2.0 if name.startswith('generated') else 0.0)}
    return result


# -- output -----------------------------------------------------------------------------------


def _cell(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-'
    return f'{value:.{digits}f}'


def table_lines(report: Dict[str, Any], region: float) -> List[str]:
    """
    Lay the report out as one text table, a block of rows per clip.

    :param report: the clips' entries
    :param region: central region, for the header
    :return: the lines
    """
    header = (f'{"clip / tool":<36}{"fps":>8}{"ms/frame":>9}{"cpu ms":>8}{"ITF":>7}'
              f'{f"ITF {region:.0%}":>8}{"stab T":>7}{"stab R":>7}{"crop":>6}{"dist":>6}'
              f'{"J att":>7}{"jolts":>6}')
    lines = [header, '-' * len(header)]
    for name, entry in report.items():
        lines.append(f'{name} ({entry["size"]}, {entry["frames"]} frames)')
        rows = [('input', entry['input'])] + list(entry['tools'].items())
        for tool, values in rows:
            if 'error' in values:
                lines.append(f'  {tool:<34}error: {values["error"]}')
                continue
            frames = values.get('frames')
            per_frame = (values['seconds'] / frames * 1e3) if frames else None
            cpu = (values['cpu_seconds'] / frames * 1e3) if frames else None
            lines.append(
                f'  {tool:<34}{_cell(values.get("fps"), 1):>8}{_cell(per_frame):>9}'
                f'{_cell(cpu):>8}{_cell(values.get("itf")):>7}'
                f'{_cell(values.get("itf_central")):>8}'
                f'{_cell(values.get("stability_translation")):>7}'
                f'{_cell(values.get("stability_rotation")):>7}'
                f'{_cell(values.get("cropping_ratio")):>6}{_cell(values.get("distortion")):>6}'
                f'{_cell(values.get("jitter_attenuation")):>7}'
                f'{values.get("jolts", "-"):>6}'
                + (f'  ({values["note"]})' if values.get('note') else ''))
    return lines


def write_chart(report: Dict[str, Any], path: Path, region: float) -> None:
    """
    Draw grouped bars, one panel per measure, one group per clip, one bar per tool.

    :param report: the clips' entries
    :param path: PNG file
    :param region: central region, for a panel title
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    panels = (('fps', 'frames/s (no decode)'), ('itf_central', f'ITF central {region:.0%} (dB)'),
              ('stability_translation', 'stability, translation'),
              ('cropping_ratio', 'cropping ratio'), ('distortion', 'distortion'))
    clips = list(report)
    tools = [tool for tool in ('input',) + TOOLS
             if any(tool in entry['tools'] or tool == 'input' for entry in report.values())]
    figure, axes = pyplot.subplots(len(panels), 1, figsize=(max(8, 2.2 * len(clips)), 14))
    width = 0.8 / len(tools)
    for axis, (key, title) in zip(axes, panels):
        for k, tool in enumerate(tools):
            heights = []
            for clip in clips:
                values = report[clip]['input'] if tool == 'input' else \
                    report[clip]['tools'].get(tool, {})
                value = values.get(key)
                heights.append(value if isinstance(value, float) and not math.isnan(value)
                               else 0.0)
            axis.bar(np.arange(len(clips)) + (k - (len(tools) - 1) / 2) * width, heights,
                     width, label=tool)
        axis.set_title(title)
        axis.set_xticks(np.arange(len(clips)), clips, fontsize=8)
        if key == 'fps':
            axis.set_yscale('log')
    axes[0].legend(fontsize=8, ncol=3)
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    pyplot.close(figure)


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
    parser.add_argument('--generated-size', default='1280x720', help=argparse.SUPPRESS)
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
                args.out, args.frames, *(int(v) for v in args.generated_size.split('x')))]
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
    reached = goals(report)
    for name, goal in reached.items():
        print(f'{name}: {OURS} {goal["fps_ratio"]:.1f}x the frames/s of {VIDSTAB_FFMPEG} '
              f'(goal 4x: {"met" if goal["fps_goal_met"] else "MISSED"}; '
              f'CPU time ratio {goal["cpu_ratio"]:.1f}x), ITF central '
              f'{goal["itf_central_gain_db"]:+.2f} dB (goal '
              f'{"+2 dB" if name.startswith("generated") else ">= 0"}: '
              f'{"met" if goal["itf_goal_met"] else "MISSED"})')
    for tool, reason in comparison.skipped.items():
        print(f'skipped {tool}: {reason}')
    (args.out / 'compare.json').write_text(json.dumps(json_ready(
        {'region': args.region, 'clips': report, 'goals': reached,
         'skipped': comparison.skipped}), indent=1))
    write_chart(report, args.out / 'compare.png', args.region)
    (args.out / 'compare.txt').write_text('\n'.join(lines) + '\n')
    print(f'wrote {args.out}/compare.json, compare.png, compare.txt')
    return 0


if __name__ == '__main__':
    sys.exit(main())
