"""The trajectory plot of an offline run: measured path against motion intention."""

from pathlib import Path
from typing import Any, Dict, List, Tuple

from ..core import Motion
from ..evaluation.paper_metrics import PARAMETERS

_UNITS = {'scale': '', 'theta': ' (rad)', 'tx': ' (px)', 'ty': ' (px)'}


def write_plot(report: Dict[str, Any], path: Path) -> None:
    """
    Write the trajectory plot of a report as a PNG (see :func:`trajectory_figure`).

    :param report: output of :meth:`OfflineRun.report`
    :param path: the PNG to write
    """
    from matplotlib import pyplot

    figure = trajectory_figure(report)
    figure.savefig(path, dpi=90)
    pyplot.close(figure)


def trajectory_figure(report: Dict[str, Any]) -> Any:
    """
    Plot, per parameter, the measured path against the intention, and the applied correction.

    Frozen frames are marked on the path (and named in the legend only when there are some);
    the title names the clip (the report's ``source``).

    :param report: output of :meth:`OfflineRun.report`
    :return: the matplotlib figure (close it with ``pyplot.close``)
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    frames = report['per_frame']
    index = [r['index'] for r in frames]
    measured, intended = _from_first_reference(frames)
    figure, axes = pyplot.subplots(4, 2, figsize=(13, 9), sharex=True,
                                   gridspec_kw={'width_ratios': [3, 2]})
    frozen = [position for position, r in enumerate(frames) if r['frozen']]
    for (path_axis, correction_axis), name in zip(axes, PARAMETERS):
        path_axis.plot(index, [getattr(m, name) for m in measured], label='measured path', lw=1)
        path_axis.plot(index, [getattr(m, name) for m in intended], label='motion intention',
                       lw=1.5)
        if frozen:
            path_axis.scatter([index[p] for p in frozen],
                              [getattr(measured[p], name) for p in frozen],
                              color='red', s=12, zorder=3, label='frozen frame')
        correction_axis.plot(index, [r['correction'][name] for r in frames], color='green',
                             lw=1, label='applied correction')
        path_axis.set_ylabel(name + _UNITS[name])
        for axis in (path_axis, correction_axis):
            axis.grid(alpha=0.3)
    axes[0][0].legend(loc='best', fontsize=8)
    axes[0][1].legend(loc='best', fontsize=8)
    axes[0][0].set_title('cumulative motion')
    axes[0][1].set_title('correction applied to each frame (stabilized from raw)')
    for axis in axes[-1]:
        axis.set_xlabel('frame')
    figure.suptitle(f'{report.get("source", "stabilized clip")}: {len(frames)} frames, '
                    f'{len(frozen)} frozen')
    figure.tight_layout()
    return figure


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
