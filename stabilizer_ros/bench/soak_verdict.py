"""The verdict of ``stabilizer_soak``: what each camera's node did with each phase's frames."""

import argparse
import math
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .processes import NODE_WINDOW_AFTER
from .soak_monitor import MonitoredCamera

_RSS_GROWTH_LIMIT = 5.0  # percent, first sample of a phase to its last
_AGE_LIMIT = 1.0  # seconds beyond the window delay: output older than that is late


def phase_result(camera: MonitoredCamera, phase: Dict[str, Any], fps: float) -> Dict[str, Any]:
    """Count what one camera's node did with the frames of one phase."""
    start, end = int(phase['start'] * 1e9), int(phase['end'] * 1e9) + 1
    stamps = [stamp for stamp, _ in camera.received]
    inside = [(stamp, wall) for stamp, wall in camera.received if start <= stamp <= end]
    ages = np.array([wall - stamp / 1e9 for stamp, wall in inside]) if inside else np.zeros(0)
    # From the first sample with output on: before it the node has not yet warmed up.
    samples = [s for s in camera.samples if phase['start'] <= s['wall'] <= phase['end'] + 1.0
               and s['frames_out'] > 0]
    rss = [s['rss_mib'] for s in samples if s['rss_mib'] == s['rss_mib']]
    half = len(rss) // 2
    return {
        'camera': camera.index, 'fps': phase['fps'], 'achieved_fps': phase['achieved_fps'],
        'sent': phase['sent'], 'received': len(inside),
        'ordered': all(a < b for a, b in zip(stamps, stamps[1:])),
        'age_ms_median': float(np.median(ages) * 1e3) if ages.size else math.nan,
        'age_ms_p95': float(np.percentile(ages, 95) * 1e3) if ages.size else math.nan,
        'window_ms': NODE_WINDOW_AFTER / fps * 1e3,
        'p95_ms_max': max((s['p95_ms'] for s in samples if not math.isnan(s['p95_ms'])),
                          default=math.nan),
        'out_hz_median': float(np.median([s['recv_hz'] for s in samples])) if samples
        else math.nan,
        'rss_first_mib': rss[0] if rss else math.nan, 'rss_last_mib': rss[-1] if rss
        else math.nan, 'rss_max_mib': max(rss) if rss else math.nan,
        'rss_growth_pct': (rss[-1] - rss[0]) / rss[0] * 100 if len(rss) > 1 else math.nan,
        'rss_growth_second_half_pct': ((rss[-1] - rss[half]) / rss[half] * 100
                                       if len(rss) > 3 else math.nan),
    }


def print_results(results: List[Dict[str, Any]]) -> None:
    print(f'\n{"phase":<11} {"cam":>3} {"fps":>6} {"sent":>7} {"recv":>7} {"lost":>6} '
          f'{"ordered":>7} {"age med":>8} {"age p95":>8} {"p95 ms":>7} {"RSS first":>9} '
          f'{"last":>7} {"max":>7} {"growth%":>7}')
    for row in results:
        print(f'{row["phase"]:<11} {row["camera"]:>3} {row["achieved_fps"]:6.1f} '
              f'{row["sent"]:7d} {row["received"]:7d} {row["sent"] - row["received"]:6d} '
              f'{str(row["ordered"]):>7} {row["age_ms_median"]:8.0f} {row["age_ms_p95"]:8.0f} '
              f'{row["p95_ms_max"]:7.2f} {row["rss_first_mib"]:9.1f} {row["rss_last_mib"]:7.1f} '
              f'{row["rss_max_mib"]:7.1f} {row["rss_growth_pct"]:7.2f}')


def verdict(args: argparse.Namespace, results: List[Dict[str, Any]],
            cameras: List[MonitoredCamera],
            exit_codes: List[Optional[int]]) -> Tuple[bool, List[str]]:
    """Judge the run; return whether it passed and the reasons."""
    lines = []
    passed = all(code == 0 for code in exit_codes)
    lines.append(f'node exit codes after SIGINT: {exit_codes}')
    for camera in cameras:
        values = camera.diagnostics
        lines.append(f'cam{camera.index}: node frames_in {values.get("frames_in")}, frames_out '
                     f'{values.get("frames_out")}, dropped {values.get("frames_dropped")}, '
                     f'rejected {values.get("frames_rejected")}, received '
                     f'{len(camera.received)}')
    for row in results:
        ok_all = row['received'] == row['sent'] and row['ordered']
        on_time = row['age_ms_p95'] <= row['window_ms'] + _AGE_LIMIT * 1e3
        name = f'{row["phase"]} cam{row["camera"]}'
        if row['phase'] == 'overload':
            bounded = not row['rss_growth_second_half_pct'] > _RSS_GROWTH_LIMIT
            drops = row['sent'] - row['received']
            good = bounded and row['ordered']
            lines.append(f'{name}: {row["achieved_fps"]:.1f} fps in, {row["out_hz_median"]:.1f} '
                         f'out, {drops} of {row["sent"]} not output (dropped and counted), '
                         f'ordered {row["ordered"]}, age p95 {row["age_ms_p95"]:.0f} ms, RSS '
                         f'{row["rss_first_mib"]:.0f} -> {row["rss_max_mib"]:.0f} MiB (second '
                         f'half {row["rss_growth_second_half_pct"]:+.2f} %): '
                         f'{"bounded" if bounded else "GROWING"}')
        elif row['phase'] in ('sustained', 'recovery') or row['phase'].startswith('stage'):
            growth_ok = (row['phase'] != 'sustained' or
                         not row['rss_growth_pct'] > _RSS_GROWTH_LIMIT)
            good = ok_all and on_time and growth_ok
            lines.append(f'{name}: {row["sent"]} in, {row["received"]} out, age p95 '
                         f'{row["age_ms_p95"]:.0f} ms (window {row["window_ms"]:.0f} ms), '
                         f'p95 {row["p95_ms_max"]:.2f} ms, RSS growth '
                         f'{row["rss_growth_pct"]:+.2f} %: {"keeps up" if good else "FAILS"}')
        else:
            good = True
        passed = passed and good
    stages = {}
    for row in results:
        if row['phase'].startswith('stage') or row['phase'] == 'sustained':
            keep = stages.setdefault(row['fps'], True)
            stages[row['fps']] = keep and row['received'] == row['sent'] and row['ordered'] and \
                row['age_ms_p95'] <= row['window_ms'] + _AGE_LIMIT * 1e3
    kept = [fps for fps, ok in stages.items() if ok]
    if args.nodes > 1 or len(stages) > 1:
        best = max(kept, default=0.0)
        lines.append(f'{args.nodes} node(s) at {args.size}: every node keeps up up to {best:g} '
                     f'fps each = {best * args.nodes:g} frames/s in aggregate'
                     + (f'; at {min(set(stages) - set(kept)):g} fps some fall behind'
                        if set(stages) - set(kept) else ''))
    return passed, lines
