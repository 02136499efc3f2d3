"""
A scored run of the core, as the offline tools make it, and the runner of those tools.

``stabilize_bag`` and ``stabilize_video`` feed frames to :class:`OfflineRun`, which wraps the
same :class:`stabilizer_ros.core.Stabilizer` the node uses and keeps the figures of the report
(:mod:`.report`, with the plot of :mod:`.plots`); :func:`run_tool` runs such a tool.
"""

from collections import Counter
import math
from pathlib import Path
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from .report import summary_lines, write_outputs
from ..bridge.settings import load_params_file, Settings
from ..cli import first_line, json_ready, ToolError
from ..core import Motion, StabilizedFrame, Stabilizer, StabilizerConfig
from ..core.jitter import JitterEstimate
from ..evaluation.jolts import jolt_count, StepMeter
from ..evaluation.paper_metrics import ItfMeter, PARAMETERS


class OfflineRun:
    """Stabilize a stream with the core and keep what the report needs."""

    def __init__(self, config: StabilizerConfig) -> None:
        """
        Start a run.

        :param config: the core configuration
        """
        self.stabilizer = Stabilizer(config)
        self.itf_before = ItfMeter()
        self.itf_after = ItfMeter()
        self.steps_before = StepMeter()
        self.steps_after = StepMeter()
        self.per_frame: List[Dict[str, Any]] = []
        self.seconds: List[float] = []
        self.jitter = JitterEstimate()

    @property
    def intrinsics(self) -> Optional[np.ndarray]:
        """Return the camera's K the gyro's image motion uses (see ``Stabilizer.intrinsics``)."""
        return self.stabilizer.intrinsics

    @intrinsics.setter
    def intrinsics(self, value: Optional[np.ndarray]) -> None:
        self.stabilizer.intrinsics = value

    def add_rate(self, stamp: float, rate: Sequence[float]) -> bool:
        """
        Add a gyro sample (see :meth:`stabilizer_ros.core.Stabilizer.add_rate`).

        :param stamp: IMU time in seconds
        :param rate: angular rate in the IMU frame, rad/s
        :return: whether it was kept
        """
        return self.stabilizer.add_rate(stamp, rate)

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
            self.jitter.add_frame(frame)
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
            'estimated_attenuation': _number(self.jitter.value),
            'jolts': jolt_count(self.steps_before.steps, self.steps_after.steps),
            'fps': _number(1.0 / median if median > 0 else math.nan),
            'frozen': frozen,
            'frozen_by_reason': dict(Counter(item['reason'] for item in frozen)),
            'rejected': dict(rejected),
            'segment_breaks': dict(self.stabilizer.segment_breaks),
            'interrupted': interrupted,
            'per_frame': self.per_frame,
        }


def _frame_record(frame: StabilizedFrame) -> Dict[str, Any]:
    def values(motion: Motion) -> Dict[str, float]:
        return {name: float(getattr(motion, name)) for name in PARAMETERS}

    return {'index': frame.index, 'stamp': frame.stamp, 'frozen': frame.freeze.frozen,
            'reason': frame.freeze.reason, 'inliers': frame.estimate.inliers,
            'inter_frame': values(frame.inter_frame), 'step': values(frame.step),
            'step_source': frame.step_source, 'reference': frame.reference,
            'measured': values(frame.path), 'intention': values(frame.intention),
            'correction': values(frame.correction)}


def _number(value: float) -> Optional[float]:
    return json_ready(round(float(value), 6))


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
    try:
        report = run(load_params_file(params_file) if params_file else Settings())
    except (ToolError, ValueError, OSError) as error:
        print(f'{tool}: error: {first_line(error)}', file=sys.stderr)
        return 1
    write_outputs(report, report_path, plot_path)
    print(f'{tool}: {headline(report)}')
    print('\n'.join('  ' + line for line in summary_lines(report)))
    return 130 if report['interrupted'] else 0
