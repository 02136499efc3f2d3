"""The trajectory plot of an offline run: measured path against motion intention."""

from pathlib import Path
from typing import Any, Dict, List, Tuple

from ..core import Motion
from ..evaluation.paper_metrics import PARAMETERS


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
    for axis, name in zip(axes, PARAMETERS):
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
