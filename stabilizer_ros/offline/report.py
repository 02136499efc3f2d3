"""The report of an offline run: its summary table and the files it is written to."""

from pathlib import Path
from typing import Any, Dict, List, Optional

from .plots import write_plot
from ..cli import json_text
from ..core.jitter import ESTIMATE_HALF_WINDOW
from ..evaluation.jolts import JOLT_EXCESS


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
    gyro = _gyro_lines(report) if 'gyro_sync' in report else []
    return [
        f'frames stabilized      {report["frames"]}' +
        (' (interrupted)' if report['interrupted'] else ''),
        f'frozen frames          {len(report["frozen"])}' + (f' ({reasons})' if reasons else ''),
        f'rejected input         {sum(report["rejected"].values())}' +
        (f' ({rejected})' if rejected else ''),
        f'ITF before / after     {show(report["itf_before"], " dB")} / '
        f'{show(report["itf_after"], " dB")}',
        f'estimated J            {show(report["estimated_attenuation"])} (output over input '
        f'jitter around a {2 * ESTIMATE_HALF_WINDOW + 1}-frame mean of the steps)',
        f'jolts                  {report["jolts"]} (output frame steps over the input\'s by '
        f'more than {JOLT_EXCESS:g} px)',
        f'processing             {show(report["fps"])} frames/s (core, median)',
    ] + gyro


def _gyro_lines(report: Dict[str, Any]) -> List[str]:
    """Format the gyro's time offset, mount (see ``SyncReport.figures``) and bias."""
    sync = report['gyro_sync']

    def show(value: Optional[float]) -> str:
        return 'n/a' if value is None else f'{value:g}'

    found = (f'found {show(sync["found_offset_ms"])} ms'
             f'{"" if sync["offset_converged"] else ", not converged"}'
             if sync['estimates'] else 'not found: too little motion or gyro')
    mount = sync['mount'] + (' (check imu.camera_roll/pitch/yaw: the data fit a mount '
                             f'{show(sync["mount_error_deg"])} deg away)'
                             if sync['mount'] == 'wrong' else '')
    return [
        f'gyro time offset       {show(sync["time_offset_ms"])} ms in use ({found})',
        f'gyro mount             {mount}; agreement with vision (x y z) '
        f'{" ".join(show(value) for value in sync["agreement"])}',
        f'gyro bias              {" ".join(f"{value:.5f}" for value in report["gyro_bias"])} '
        f'rad/s (IMU x y z, from {report["gyro_bias_samples"]} frames); '
        f'{report["frames_fused"]} frames fused',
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
        report_path.write_text(json_text(report, indent=1))
    if plot_path is not None:
        write_plot(report, plot_path)
