"""
Load and soak runs of ``stabilizer_node``: sustained load, overload, several cameras.

``stabilizer_soak`` starts one node process per camera (namespace ``/soak_<pid>/cam<k>``, its
``image_raw`` remapped to the camera's ``camera/image_raw``), one camera process that publishes
generated bgr8 frames for every camera at a fixed rate (reliable, stamped with the wall clock),
and subscribes to every ``stabilized/image_raw`` itself. Every ``--interval`` seconds it samples
each node's RSS (``VmRSS`` of ``/proc/<pid>/status``) and its ``/diagnostics`` and prints a
row; at the end it prints a verdict per phase and camera: frames sent, taken in, out and
received, dropped, order, output age, processing p95, RSS growth.

- default: sustained load (``--size 1280x720 --fps 30 --minutes 10``): every frame out, none
  dropped, RSS growth under 5 %;
- ``--overload``: a calibration phase at ``--fps`` measures what the node can process, the
  camera then publishes at twice that for ``--minutes``, then at ``--fps`` again: memory
  bounded, drops counted, output ordered and of bounded age, and it catches up;
- ``--nodes N``: N cameras and N nodes at ``--fps`` each; ``--fps 30,60`` runs one phase per
  rate, each ``--minutes`` long, to find the aggregate rate at which every node keeps up.

Every process gets the same Fast DDS profile: the shipped large shared-memory one
(``config/fastdds_large_shm.xml``) unless ``--default-transport``. Exit code 0 when the verdict
is a pass.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

from .processes import (add_role_arguments, CameraPublisher, fastdds_profile, NodeProcess,
                        paced)
from .soak_monitor import (diagnostic_number, drain, Monitor, MonitoredCamera, SAMPLE_HEADER,
                           sample_rows)
from .soak_verdict import phase_result, print_results, verdict
from ..cli import check_paths, int_type, json_text, parse_size

_FLUSH_TIMEOUT = 1.0
_CALIBRATION_SECONDS = 10.0
_RECOVERY_SECONDS = 20.0


def _camera(args: argparse.Namespace) -> None:
    """Publish every camera's frames through the phases, then write what was sent."""
    camera = CameraPublisher(args.namespace, [f'cam{k}/camera/image_raw'
                                              for k in range(args.cameras)],
                             *parse_size(args.size), wait=60.0, settle=0.5)
    report = []
    index = 0
    for seconds, fps in _phases(args.phases):
        start_wall, start = time.time(), time.monotonic()
        ticks = max(1, round(seconds * fps))
        for _ in paced(ticks, fps):
            camera.publish(index)
            index += 1
        report.append({'fps': fps, 'seconds': seconds, 'start': start_wall, 'end': time.time(),
                       'sent': ticks, 'achieved_fps': ticks / (time.monotonic() - start)})
    camera.close()
    Path(args.output).write_text(json.dumps(report))


def _phases(text: str) -> List[Tuple[float, float]]:
    """Parse ``SECONDS@FPS,SECONDS@FPS,...``."""
    phases = []
    for part in text.split(','):
        seconds, fps = part.split('@')
        phases.append((float(seconds), float(fps)))
    return phases


def _run_camera(args: argparse.Namespace, namespace: str, phases: Sequence[Tuple[float, float]],
                env: Dict[str, str], folder: str, monitor: Monitor, started: float,
                last_received: Dict[int, int]) -> List[Dict[str, Any]]:
    """Run the camera process through ``phases``, sampling meanwhile; return its report."""
    output = Path(folder) / f'camera_{time.monotonic_ns()}.json'
    camera = subprocess.Popen(
        [sys.executable, '-m', 'stabilizer_ros.bench.soak', '--role', 'camera',
         '--size', args.size, '--cameras', str(args.nodes), '--namespace', namespace,
         '--output', str(output),
         '--phases', ','.join(f'{seconds}@{fps}' for seconds, fps in phases)], env=env)
    next_sample = time.monotonic() + args.interval
    while camera.poll() is None:
        time.sleep(0.1)
        if time.monotonic() >= next_sample:
            print('\n'.join(sample_rows(monitor, started, args.interval, last_received)),
                  flush=True)
            next_sample += args.interval
    if camera.returncode != 0:
        raise RuntimeError(f'the camera process failed ({camera.returncode})')
    return json.loads(output.read_text())


def _soak(args: argparse.Namespace) -> int:
    namespace = f'/soak_{os.getpid()}'
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(70 + os.getpid() % 30))
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    profile = None if args.default_transport else fastdds_profile()
    if profile is not None:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = \
            str(profile)
    rates = [float(value) for value in str(args.fps).split(',')]
    print(f'stabilizer_soak: {args.nodes} node(s), {args.size} bgr8, '
          f'{"overload" if args.overload else "sustained"}, rates {rates} fps, '
          f'{args.minutes:g} min per phase, Fast DDS profile: {profile or "default"}',
          flush=True)
    cameras = [MonitoredCamera(k, NodeProcess(
        f'{namespace}/cam{k}', '-r', 'image_raw:=camera/image_raw', '-p',
        f'flush_timeout:={_FLUSH_TIMEOUT}', '--log-level', 'warn', env=env))
        for k in range(args.nodes)]
    monitor = Monitor(namespace, cameras)
    results: List[Dict[str, Any]] = []
    exit_codes: List[Optional[int]] = []
    try:
        deadline = time.monotonic() + 60.0
        while not monitor.matched() and time.monotonic() < deadline:
            time.sleep(0.1)
        started, last_received = time.monotonic(), {}
        print(SAMPLE_HEADER, flush=True)
        seconds = args.minutes * 60.0
        with tempfile.TemporaryDirectory() as folder:
            if args.overload:
                calibration = _run_camera(args, namespace, [(_CALIBRATION_SECONDS, rates[0])],
                                          env, folder, monitor, started, last_received)
                drain(monitor)
                median = min(diagnostic_number(camera.diagnostics, 'processing_ms_median')
                             for camera in cameras)
                capacity = 1e3 / median
                overload = round(2.0 * capacity, 1)
                print(f'calibration: processing median {median:.2f} ms -> capacity '
                      f'{capacity:.1f} fps; overload at {overload:.1f} fps', flush=True)
                report = _run_camera(args, namespace, [(seconds, overload),
                                                       (_RECOVERY_SECONDS, rates[0])],
                                     env, folder, monitor, started, last_received)
                phases = list(zip(('calibration', 'overload', 'recovery'),
                                  calibration + report))
            else:
                report = _run_camera(args, namespace, [(seconds, fps) for fps in rates], env,
                                     folder, monitor, started, last_received)
                names = ['sustained'] if len(rates) == 1 else [
                    f'stage{k + 1}' for k in range(len(rates))]
                phases = list(zip(names, report))
            drain(monitor)
            print('\n'.join(sample_rows(monitor, started, args.interval, last_received)),
                  flush=True)
        for name, phase in phases:
            for camera in cameras:
                results.append({'phase': name, **phase_result(camera, phase, phase['fps'])})
    finally:
        for camera in cameras:
            exit_codes.append(camera.node.stop())
        monitor.close()
    print_results(results)
    passed, lines = verdict(args, results, cameras, exit_codes)
    print('\n' + '\n'.join(lines))
    print(f'verdict: {"PASS" if passed else "FAIL"}', flush=True)
    if args.json:
        Path(args.json).write_text(json_text({
            'args': vars(args), 'results': results, 'passed': passed, 'verdict': lines,
            'samples': {f'cam{c.index}': c.samples for c in cameras}}, indent=1))
    return 0 if passed else 1


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run a soak, overload or multi-camera benchmark (or the camera role) and print the verdict.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: 0 when the verdict is a pass, 1 otherwise
    """
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--size', default='1280x720', help='WIDTHxHEIGHT of the bgr8 frames')
    parser.add_argument('--fps', default='30',
                        help='frames/s per camera; a comma-separated list runs one phase each')
    parser.add_argument('--minutes', type=float, default=10.0, help='length of each phase')
    parser.add_argument('--nodes', type=int_type(1, 64), default=1,
                        help='cameras, one node each (1-64)')
    parser.add_argument('--overload', action='store_true',
                        help='calibrate, publish at 2x the capacity, then recover')
    parser.add_argument('--interval', type=float, default=10.0, help='seconds between samples')
    parser.add_argument('--default-transport', action='store_true',
                        help='Fast DDS defaults instead of the large shared-memory profile')
    parser.add_argument('--json', help='also write the results to this file')
    add_role_arguments(parser, ('camera',))
    parser.add_argument('--cameras', type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument('--phases', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'camera':
        _camera(args)
        return 0
    try:
        parse_size(args.size)
    except ValueError as error:
        parser.error(f'--size: {error}')
    try:
        rates = [float(value) for value in args.fps.split(',')]
    except ValueError:
        parser.error(f'--fps: {args.fps!r} is not a frame rate or a comma-separated list of '
                     'them, such as 30 or 30,60')
    if not all(0.0 < rate <= 1000.0 for rate in rates):
        parser.error(f'--fps: {args.fps!r}: every rate must be in (0, 1000] frames/s')
    if not (args.minutes > 0.0 and args.interval > 0.0):
        parser.error('--minutes and --interval must be positive')
    check_paths(parser, {'--json': Path(args.json) if args.json else None})
    return _soak(args)


if __name__ == '__main__':
    sys.exit(main())
