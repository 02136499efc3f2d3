"""The report of ``stabilizer_compare``: one text table, and grouped bars as a chart."""

import math
from pathlib import Path
from typing import Any, Dict, List, Sequence

import numpy as np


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


def write_chart(report: Dict[str, Any], path: Path, region: float,
                tools: Sequence[str]) -> None:
    """
    Draw grouped bars, one panel per measure, one group per clip, one bar per tool.

    :param report: the clips' entries
    :param path: PNG file
    :param region: central region, for a panel title
    :param tools: every tool that may have run, in the order of the bars
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    panels = (('fps', 'frames/s (no decode)'), ('itf_central', f'ITF central {region:.0%} (dB)'),
              ('stability_translation', 'stability, translation'),
              ('cropping_ratio', 'cropping ratio'), ('distortion', 'distortion'))
    clips = list(report)
    tools = [tool for tool in ('input', *tools)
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
