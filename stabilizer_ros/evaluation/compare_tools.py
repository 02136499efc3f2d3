"""
The stabilizers ``stabilizer_compare`` runs, each run and timed on a clip.

This package is timed around ``push``/``flush`` on frames decoded beforehand, with one OpenCV
thread. ffmpeg runs with its default threads to a null sink; the time of a decode-only run of
the same file is taken off (each run timed three times, the median kept). ``vidstab`` is timed
around ``VidStab.stabilize`` less a decode-only and an encode-only pass in its own process.
CPU seconds are reported beside wall seconds, since ffmpeg may use both cores. A tool that
cannot run here raises :class:`Missing`, with what to install.
"""

from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import resource
import shutil
import statistics
import subprocess
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from .synthetic import ShakySequence
from .video_io import load_video
from ..cli import ToolError
from ..core import Stabilizer, StabilizerConfig

SMOOTHING = 11  # frames each side, as the paper's window
FFMPEG_REPEATS = 3  # a short clip's pass less its decode is small: take a median
VIDSTAB_PY_WINDOW = 2 * SMOOTHING + 1
VIDSTAB_VENV_HINT = ('python3 -m venv .venv-vidstab && .venv-vidstab/bin/pip install vidstab '
                     "'numpy<2' 'opencv-python-headless<4.11'")

# A tool's time below this share of the decode-only time it is measured against, or below
# RESOLVED_SECONDS, is within the scatter of two runs: reported as below resolution.
RESOLVED_SHARE = 0.1
RESOLVED_SECONDS = 0.01
BELOW_RESOLUTION = 'time below resolution: fps and ms/frame not measurable on this clip'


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


def resolved_seconds(total: float, subtracted: float) -> float:
    """
    Return a tool's own time, ``total - subtracted``, or NaN when it is below resolution.

    ``subtracted`` is a decode-only (and for vidstab encode-only) run: two runs of it scatter by
    about a tenth of it, so a remainder smaller than that (or than 10 ms) is not a measurement
    and would print as an absurd frame rate.

    :param total: seconds of the tool's run
    :param subtracted: seconds of the decode-only run
    :return: the remainder in seconds, or NaN
    """
    remainder = total - subtracted
    return remainder if remainder >= max(RESOLVED_SECONDS, RESOLVED_SHARE * subtracted) \
        else math.nan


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
        seconds += resolved_seconds(wall, decode[0])
        cpu += max(used - decode[1], 0.0)
    outputs = ffmpeg.frames(clip, passes[-1])
    if math.isnan(seconds):
        return Result(len(outputs), math.nan, math.nan, note=BELOW_RESOLUTION), outputs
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
    seconds = resolved_seconds(timing['seconds'],
                               timing['decode_seconds'] + timing['encode_seconds'])
    share = seconds / (timing['seconds'] + timing['decode_seconds'] + timing['encode_seconds'])
    outputs, _ = load_video(output)
    output.unlink()
    notes = [BELOW_RESOLUTION] if math.isnan(seconds) else []
    if len(outputs) != len(clip.frames):
        notes.append(f'{len(clip.frames) - len(outputs)} frame(s) fewer out than in')
    return Result(len(outputs), seconds, (_children_cpu() - cpu) * share,
                  note='; '.join(notes)), outputs
