"""
What the offline tools share: a scored run of the core, its report, plot, video and progress.

``stabilize_bag`` and ``stabilize_video`` feed frames to :class:`OfflineRun`, which wraps the
same :class:`stabilizer_ros.core.Stabilizer` the node uses and keeps the figures of the report.
"""

from collections import Counter
import json
import math
from pathlib import Path
import sys
import time
from typing import Any, Callable, Dict, List, Optional, TextIO, Tuple

import cv2
import numpy as np

from ..bridge.settings import load_params_file, Settings
from ..cli import ToolError
from ..core import Motion, StabilizedFrame, Stabilizer, StabilizerConfig
from ..evaluation import metrics
from ..evaluation.video_io import open_video_writer, to_bgr8

_PARAMETERS = ('scale', 'theta', 'tx', 'ty')


class OfflineRun:
    """Stabilize a stream with the core and keep what the report needs."""

    def __init__(self, config: StabilizerConfig) -> None:
        """
        Start a run.

        :param config: the core configuration
        """
        self.stabilizer = Stabilizer(config)
        self.itf_before = metrics.ItfMeter()
        self.itf_after = metrics.ItfMeter()
        self.steps_before = metrics.StepMeter()
        self.steps_after = metrics.StepMeter()
        self.per_frame: List[Dict[str, Any]] = []
        self.seconds: List[float] = []
        self._frames = []

    def push(self, image: np.ndarray, stamp: float, tag: Any = None) -> List[StabilizedFrame]:
        """
        Stabilize one frame.

        :param image: the frame, as the core accepts it
        :param stamp: its stamp in seconds
        :param tag: returned as the output frame's ``tag``
        :return: the frames completed by it
        :raises ValueError: when the core cannot use the frame (nothing changes)
        """
        start = time.perf_counter()
        frames = self.stabilizer.push(image, stamp, tag)
        self.seconds.append(time.perf_counter() - start)
        self.itf_before.add(image)
        self.steps_before.add(image)
        return self._record(frames)

    def flush(self) -> List[StabilizedFrame]:
        """
        End the stream.

        :return: the frames still held
        """
        return self._record(self.stabilizer.flush())

    def _record(self, frames: List[StabilizedFrame]) -> List[StabilizedFrame]:
        for frame in frames:
            self.itf_after.add(frame.image)
            self.steps_after.add(frame.image)
            self._frames.append((frame.index, frame.freeze.frozen, frame.path, frame.intention,
                                 frame.path.then(frame.correction)))
            self.per_frame.append(_frame_record(frame))
        return frames

    def report(self, rejected: Counter, interrupted: bool = False) -> Dict[str, Any]:
        """
        Return the run's figures under the report's stable keys.

        :param rejected: input frames skipped, by reason
        :param interrupted: whether the run was stopped early
        :return: the report as JSON-ready values
        """
        frozen = [{'index': r['index'], 'stamp': r['stamp'], 'reason': r['reason']}
                  for r in self.per_frame if r['frozen']]
        median = float(np.median(self.seconds)) if self.seconds else math.nan
        return {
            'frames': len(self.per_frame),
            'itf_before': _number(self.itf_before.value),
            'itf_after': _number(self.itf_after.value),
            'jitter_attenuation': _number(self._jitter_attenuation()),
            'jolts': metrics.jolt_count(self.steps_before.steps, self.steps_after.steps),
            'fps': _number(1.0 / median if median > 0 else math.nan),
            'frozen': frozen,
            'frozen_by_reason': dict(Counter(item['reason'] for item in frozen)),
            'rejected': dict(rejected),
            'segment_breaks': dict(self.stabilizer.segment_breaks),
            'interrupted': interrupted,
            'per_frame': self.per_frame,
        }

    def _jitter_attenuation(self) -> float:
        """
        Jitter of the stabilized path over that of the measured one, both against the intention.

        Without ground truth the intention is the optimal path: the stabilized path equals it
        where no clamp applied, so the figure shows how much jitter the borders let through.
        """
        kept = [position for position, item in enumerate(self._frames) if not item[1]]
        if len(kept) < 3:
            return math.nan
        paths = [item[2] for item in self._frames]
        intentions = [item[3] for item in self._frames]
        stabilized = [item[4] for item in self._frames]
        before = metrics.jitter(paths, intentions, kept)
        return metrics.jitter(stabilized, intentions, kept) / before if before > 0 else math.nan


def _frame_record(frame: StabilizedFrame) -> Dict[str, Any]:
    def values(motion: Motion) -> Dict[str, float]:
        return {name: float(getattr(motion, name)) for name in _PARAMETERS}

    return {'index': frame.index, 'stamp': frame.stamp, 'frozen': frame.freeze.frozen,
            'reason': frame.freeze.reason, 'inliers': frame.estimate.inliers,
            'inter_frame': values(frame.inter_frame), 'step': values(frame.step),
            'step_source': frame.step_source, 'reference': frame.reference,
            'measured': values(frame.path), 'intention': values(frame.intention),
            'correction': values(frame.correction)}


def _number(value: float) -> Optional[float]:
    return None if value is None or not math.isfinite(value) else round(float(value), 6)


def summary_lines(report: Dict[str, Any]) -> List[str]:
    """
    Format the summary table printed at the end of a run.

    :param report: output of :meth:`OfflineRun.report`
    :return: the table's lines
    """
    def show(value: Optional[float], unit: str = '') -> str:
        return 'n/a' if value is None else f'{value:.2f}{unit}'

    reasons = ', '.join(f'{k} {v}' for k, v in sorted(report['frozen_by_reason'].items()))
    rejected = ', '.join(f'{k} {v}' for k, v in sorted(report['rejected'].items()))
    return [
        f'frames stabilized      {report["frames"]}' +
        (' (interrupted)' if report['interrupted'] else ''),
        f'frozen frames          {len(report["frozen"])}' + (f' ({reasons})' if reasons else ''),
        f'rejected input         {sum(report["rejected"].values())}' +
        (f' ({rejected})' if rejected else ''),
        f'ITF before / after     {show(report["itf_before"], " dB")} / '
        f'{show(report["itf_after"], " dB")}',
        f'jitter attenuation     {show(report["jitter_attenuation"])} (stabilized / measured '
        'path, both against the intention)',
        f'jolts                  {report["jolts"]} (output frame steps over the input\'s by '
        f'more than {metrics.JOLT_EXCESS:g} px)',
        f'processing             {show(report["fps"])} frames/s (core, median)',
    ]


def write_outputs(report: Dict[str, Any], report_path: Optional[Path],
                  plot_path: Optional[Path]) -> None:
    """
    Write the JSON report and the plot when asked for.

    :param report: the run's report
    :param report_path: JSON destination or None
    :param plot_path: PNG destination or None
    """
    if report_path is not None:
        report_path.write_text(json.dumps(report, indent=1))
    if plot_path is not None:
        write_plot(report, plot_path)


def write_plot(report: Dict[str, Any], path: Path) -> None:
    """
    Plot each parameter's measured path against the motion intention, frozen frames marked.

    :param report: output of :meth:`OfflineRun.report`
    :param path: the PNG to write
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    frames = report['per_frame']
    index = [r['index'] for r in frames]
    measured, intended = _from_first_reference(frames)
    figure, axes = pyplot.subplots(4, 1, figsize=(10, 9), sharex=True)
    units = {'scale': '', 'theta': ' (rad)', 'tx': ' (px)', 'ty': ' (px)'}
    frozen = [position for position, r in enumerate(frames) if r['frozen']]
    for axis, name in zip(axes, _PARAMETERS):
        axis.plot(index, [getattr(m, name) for m in measured], label='measured path', lw=1)
        axis.plot(index, [getattr(m, name) for m in intended], label='motion intention',
                  lw=1.5)
        axis.scatter([index[p] for p in frozen], [getattr(measured[p], name) for p in frozen],
                     color='red', s=12, zorder=3, label='frozen frame')
        axis.set_ylabel(name + units[name])
        axis.grid(alpha=0.3)
    axes[0].legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('frame')
    figure.suptitle('Cumulative motion: measured path and motion intention')
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    pyplot.close(figure)


def _from_first_reference(frames: List[Dict[str, Any]]) -> Tuple[List[Motion], List[Motion]]:
    """
    Chain the report's measured path and intention onto the first frame's reference.

    The core reports both relative to a reference frame that moves on, so that an unbounded
    stream stays bounded; a plot of one finished clip reads better as one curve. Where the
    reference moves on (or a new segment starts), the new reference frame is placed where the
    previous frame's path and its step take it.
    """
    measured: List[Motion] = []
    intended: List[Motion] = []
    offset = Motion()
    for position, record in enumerate(frames):
        if position and record['reference'] != frames[position - 1]['reference']:
            offset = measured[-1].then(Motion(**record['step']))
        measured.append(offset.then(Motion(**record['measured'])))
        intended.append(offset.then(Motion(**record['intention'])))
    return measured, intended


class SideBySide:
    """Write original | stabilized frames into one video, opened at the first frame."""

    def __init__(self, path: Path, fps: float) -> None:
        """
        Prepare the writer.

        :param path: output video
        :param fps: frame rate
        """
        self._path, self._fps = path, fps
        self._writer: Optional[cv2.VideoWriter] = None
        self._size: Optional[tuple] = None

    def write(self, original: np.ndarray, stabilized: np.ndarray) -> None:
        """
        Add one pair; pairs of another size than the first are scaled to it.

        :param original: the input frame
        :param stabilized: its output
        """
        pair = np.hstack([to_bgr8(original), to_bgr8(stabilized)])
        if self._writer is None:
            self._size = (pair.shape[1], pair.shape[0])
            self._writer = open_video_writer(self._path, self._fps, self._size)
        if (pair.shape[1], pair.shape[0]) != self._size:
            pair = cv2.resize(pair, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(pair)

    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.release()


class Progress:
    """A one-line progress bar with frames/s and ETA, shown only on a terminal."""

    def __init__(self, total: Optional[int], stream: TextIO = sys.stderr) -> None:
        """
        Start timing.

        :param total: frames expected (None when unknown)
        :param stream: where to draw
        """
        self._total, self._stream = total, stream
        self._enabled = stream.isatty()
        self._start = self._last = time.monotonic()

    def update(self, done: int) -> None:
        """
        Redraw at most five times a second.

        :param done: frames processed so far
        """
        now = time.monotonic()
        if not self._enabled or now - self._last < 0.2:
            return
        self._last = now
        rate = done / max(now - self._start, 1e-9)
        if self._total:
            fraction = min(1.0, done / self._total)
            bar = '#' * int(30 * fraction)
            eta = (self._total - done) / rate if rate > 0 else math.inf
            text = f'\r[{bar:<30}] {done}/{self._total} {rate:.1f} frames/s ETA {eta:.0f} s'
        else:
            text = f'\r{done} frames {rate:.1f} frames/s'
        self._stream.write(text)
        self._stream.flush()

    def close(self) -> None:
        """End the line."""
        if self._enabled:
            self._stream.write('\n')
            self._stream.flush()


def run_tool(tool: str, run: Callable[[Settings], Dict[str, Any]], params_file: Optional[Path],
             report_path: Optional[Path], plot_path: Optional[Path],
             headline: Callable[[Dict[str, Any]], str]) -> int:
    """
    Run an offline tool with the parameters file, then write and print its report.

    :param tool: the command's name, for messages
    :param run: stabilizes with the given settings and returns the report
    :param params_file: the node's parameters file (defaults when None)
    :param report_path: where the JSON report goes (none when None)
    :param plot_path: where the trajectory plot goes (none when None)
    :param headline: what the summary's first line says of the report
    :return: exit code: 0, 1 on an error (said on stderr), 130 when interrupted
    """
    from ..cli import first_line

    try:
        report = run(load_params_file(params_file) if params_file else Settings())
    except (ToolError, ValueError, OSError) as error:
        print(f'{tool}: error: {first_line(error)}', file=sys.stderr)
        return 1
    write_outputs(report, report_path, plot_path)
    print(f'{tool}: {headline(report)}')
    print('\n'.join('  ' + line for line in summary_lines(report)))
    return 130 if report['interrupted'] else 0
