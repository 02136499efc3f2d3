"""The result of ``stabilizer_sweep``: one row per window, and its table, CSV and plot."""

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from .paper_metrics import PARAMETERS

CSV_COLUMNS = ('window', 'itf') + tuple(f'rmse_{name}' for name in PARAMETERS)
UNITS = {'scale': 'ratio', 'theta': 'rad', 'tx': 'px', 'ty': 'px'}


@dataclass(frozen=True)
class SweepRow:
    """The result of one window size: N before and N after."""

    window: int
    itf: float
    rmse: Dict[str, float]


@dataclass(frozen=True)
class SweepResult:
    """Every window's row, the ITF of the input and of the all-samples result, the frame size."""

    rows: List[SweepRow]
    input_itf: float
    all_samples_itf: float
    width: int
    height: int

    def curves(self) -> Dict[str, Tuple[List[float], float]]:
        """
        Return each curve with its all-samples value, keyed by the CSV column name.

        :return: ``{'itf': (values for N = 1..max, all-samples ITF), 'rmse_tx': (..., 0.0)}``
        """
        curves = {'itf': ([row.itf for row in self.rows], self.all_samples_itf)}
        for name in PARAMETERS:
            curves[f'rmse_{name}'] = ([row.rmse[name] for row in self.rows], 0.0)
        return curves


def write_csv(result: SweepResult, path: Path) -> None:
    """
    Write one row per N: ``window,itf,rmse_scale,rmse_theta,rmse_tx,rmse_ty``.

    :param result: the sweep
    :param path: the CSV file to write
    """
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        for row in result.rows:
            writer.writerow([row.window, row.itf] + [row.rmse[name] for name in
                                                     PARAMETERS])


def plot(result: SweepResult, found: Dict[str, Optional[int]], allowed: Dict[str, float],
         path: Path, title: str) -> None:
    """
    Plot ITF (as the paper's Fig. 3) and each parameter's RMSE (Fig. 4) against N.

    Each panel marks its curve's knee and limit; the ITF panel also marks the overall knee.

    :param result: the sweep
    :param found: the knees from :func:`knees`
    :param allowed: the limits from :func:`limits`
    :param path: the image file to write (PNG by its suffix)
    :param title: the figure's title
    """
    from matplotlib.figure import Figure

    windows = [row.window for row in result.rows]
    figure = Figure(figsize=(10.0, 9.0), layout='constrained')
    grid = figure.add_gridspec(3, 2)
    axes = figure.add_subplot(grid[0, :])
    axes.plot(windows, [row.itf for row in result.rows], 'o-', label='N before and N after')
    axes.axhline(result.all_samples_itf, linestyle='--', color='grey', label='all samples')
    axes.axhspan(result.all_samples_itf - allowed['itf'], result.all_samples_itf
                 + allowed['itf'], color='grey', alpha=0.2, label='limit')
    axes.axhline(result.input_itf, linestyle=':', color='black', label='input')
    _mark_knee(axes, found['itf'])
    if found['all'] is not None:
        axes.axvline(found['all'], linestyle='-.', color='black',
                     label=f'knee of every curve N = {found["all"]}')
    axes.set(xlabel='window N', ylabel='ITF (dB)', title='ITF against the window (Fig. 3)')
    axes.legend(loc='lower right')
    for index, name in enumerate(PARAMETERS):
        axes = figure.add_subplot(grid[1 + index // 2, index % 2])
        axes.plot(windows, [row.rmse[name] for row in result.rows], 'o-', markersize=3)
        axes.axhline(allowed[f'rmse_{name}'], linestyle='--', color='grey', label='limit')
        _mark_knee(axes, found[f'rmse_{name}'])
        axes.legend(loc='best')
        axes.set(xlabel='window N', ylabel=f'RMSE ({UNITS[name]})',
                 title=f'{name} against the all-samples intention (Fig. 4)')
        axes.set_ylim(bottom=0.0)
    figure.suptitle(title)
    figure.savefig(path, dpi=100)


def _mark_knee(axes: Any, window: Optional[int]) -> None:
    if window is not None:
        axes.axvline(window, linestyle=':', color='red', label=f'knee N = {window}')


def format_table(result: SweepResult, found: Dict[str, Optional[int]],
                 allowed: Dict[str, float]) -> List[str]:
    """
    Lay the sweep out as text: one row per N, the all-samples row, then the knees.

    :param result: the sweep
    :param found: the knees from :func:`knees`
    :param allowed: the limits the knees were found with, from :func:`limits`
    :return: the lines
    """
    lines = [f'{"N":>4}{"ITF dB":>10}{"scale":>12}{"theta rad":>12}{"tx px":>10}{"ty px":>10}']
    for row in result.rows:
        rmse = row.rmse
        lines.append(f'{row.window:>4}{row.itf:>10.3f}{rmse["scale"]:>12.6f}'
                     f'{rmse["theta"]:>12.6f}{rmse["tx"]:>10.4f}{rmse["ty"]:>10.4f}')
    lines.append(f'{"all":>4}{result.all_samples_itf:>10.3f}{0.0:>12.6f}{0.0:>12.6f}'
                 f'{0.0:>10.4f}{0.0:>10.4f}')
    lines.append(f'input ITF {result.input_itf:.3f} dB')

    def name(window: Optional[int]) -> str:
        return 'not reached' if window is None else str(window)

    per_curve = ', '.join(f'{key} {name(value)} (limit {allowed[key]:.3g})'
                          for key, value in found.items() if key != 'all')
    lines.append(f'knee, from which every curve stays within its limit of the all-samples '
                 f'result: N = {name(found["all"])}')
    lines.append(f'  {per_curve}')
    return lines
