"""
Load and soak runs of ``stabilizer_node``: sustained load, overload, several cameras.

``stabilizer_soak`` starts one node process per camera (namespace ``/soak_<pid>/cam<k>``, its
``image_raw`` remapped to the camera's ``camera/image_raw``), one camera process that publishes
generated bgr8 frames for every camera at a fixed rate (reliable, stamped with the wall clock),
and subscribes to every ``image_stabilized`` itself. Every ``--interval`` seconds it samples each
node's RSS (``VmRSS`` of ``/proc/<pid>/status``) and its ``/diagnostics`` and prints a row; at
the end it prints a verdict per phase and camera: frames sent, taken in, out and received,
dropped, order, output age, processing p95, RSS growth.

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
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .node_benchmark import node_command
from ..cli import check_paths, int_type, parse_size

_WINDOW_AFTER = 11
_FLUSH_TIMEOUT = 1.0
_CALIBRATION_SECONDS = 10.0
_RECOVERY_SECONDS = 20.0
_RSS_GROWTH_LIMIT = 5.0  # percent, first sample of a phase to its last
_AGE_LIMIT = 1.0  # seconds beyond the window delay: output older than that is late
_PUBLISH_DEPTH = 10


def rss_mib(pid: int) -> float:
    """
    Return the resident set size of a process.

    :param pid: process id
    :return: ``VmRSS`` in MiB, NaN when the process is gone
    """
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


class NodeProcess:
    """A ``stabilizer_node`` process, its output in a log file."""

    def __init__(self, namespace: str, *extra: str,
                 env: Optional[Dict[str, str]] = None) -> None:
        """
        Start the process.

        :param namespace: the node's namespace
        :param extra: further ``--ros-args`` arguments
        :param env: environment (this process's by default)
        """
        self.namespace = namespace
        self.name = f'{namespace.rstrip("/")}/stabilizer'
        self._log = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen(node_command(namespace, *extra), env=env,
                                        stdout=self._log, stderr=subprocess.STDOUT, text=True)

    @property
    def pid(self) -> int:
        """Return the process id."""
        return self.process.pid

    def alive(self) -> bool:
        """Return whether the process still runs."""
        return self.process.poll() is None

    def rss_mib(self) -> float:
        """Return the process's resident set size in MiB (NaN once it exited)."""
        return rss_mib(self.pid)

    def log(self, last: int = 4000) -> str:
        """
        Return the end of what the process printed.

        :param last: characters to return at most
        :return: the text
        """
        self._log.flush()
        self._log.seek(0)
        return self._log.read()[-last:]

    def stop(self, timeout: float = 30.0) -> Optional[int]:
        """
        Send SIGINT (the node flushes and exits) and wait; kill it when it does not exit.

        :param timeout: seconds to wait for the exit
        :return: the exit code, None when it had to be killed
        """
        if self.alive():
            self.process.send_signal(signal.SIGINT)
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return None


# -- the camera process ---------------------------------------------------------------------


def _camera(args: argparse.Namespace) -> None:
    """Publish every camera's frames through the phases, then write what was sent."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from .node_benchmark import camera_payloads, DISTINCT_FRAMES

    width, height = parse_size(args.size)
    payloads = camera_payloads(width, height)
    rclpy.init()
    node = rclpy.create_node('camera', namespace=args.namespace)
    qos = QoSProfile(depth=_PUBLISH_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    publishers = [node.create_publisher(Image, f'cam{k}/camera/image_raw', qos)
                  for k in range(args.cameras)]
    deadline = time.monotonic() + 60.0
    while (min(p.get_subscription_count() for p in publishers) < 1
           and time.monotonic() < deadline):
        time.sleep(0.05)
    time.sleep(0.5)
    report = []
    index = 0
    for seconds, fps in _phases(args.phases):
        start_wall, start = time.time(), time.monotonic()
        ticks = max(1, round(seconds * fps))
        for tick in range(ticks):
            target = start + tick / fps
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for publisher in publishers:
                msg = Image(height=height, width=width, encoding='bgr8', step=width * 3)
                msg.header.frame_id = 'camera'
                stamp = time.time_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.data = payloads[index % DISTINCT_FRAMES]
                publisher.publish(msg)
            index += 1
        report.append({'fps': fps, 'seconds': seconds, 'start': start_wall, 'end': time.time(),
                       'sent': ticks, 'achieved_fps': ticks / (time.monotonic() - start)})
    for publisher in publishers:
        publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    Path(args.output).write_text(json.dumps(report))
    node.destroy_node()
    rclpy.shutdown()


def _phases(text: str) -> List[Tuple[float, float]]:
    """Parse ``SECONDS@FPS,SECONDS@FPS,...``."""
    phases = []
    for part in text.split(','):
        seconds, fps = part.split('@')
        phases.append((float(seconds), float(fps)))
    return phases


# -- the monitor ----------------------------------------------------------------------------


@dataclass
class _Camera:
    """What the monitor knows of one camera and its node."""

    index: int
    node: NodeProcess
    received: List[Tuple[int, float]] = field(default_factory=list)  # (stamp ns, wall time)
    diagnostics: Dict[str, str] = field(default_factory=dict)
    samples: List[Dict[str, float]] = field(default_factory=list)


class _Monitor:
    """Subscribe to every camera's output and to /diagnostics, in a thread of its own."""

    def __init__(self, namespace: str, cameras: List[_Camera]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Image

        self._rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('soak_monitor', namespace=namespace)
        self.cameras = cameras
        self._lock = threading.Lock()
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._subscriptions = [
            self.node.create_subscription(
                Image, f'cam{camera.index}/image_stabilized',
                lambda raw, camera=camera: self._image(camera, raw), qos, raw=True)
            for camera in cameras]
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 50)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def _image(self, camera: _Camera, raw: bytes) -> None:
        endian = '<' if raw[1] == 1 else '>'
        seconds, nanoseconds = struct.unpack_from(endian + 'iI', raw, 4)
        with self._lock:
            camera.received.append((seconds * 1_000_000_000 + nanoseconds, time.time()))

    def _diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            for camera in self.cameras:
                if status.hardware_id == camera.node.name:
                    with self._lock:
                        camera.diagnostics = {pair.key: pair.value for pair in status.values}

    def matched(self) -> bool:
        """Tell whether every output subscription has found its node."""
        return all(sub.get_publisher_count() > 0 for sub in self._subscriptions)

    def snapshot(self, camera: _Camera,
                 since: int) -> Tuple[Dict[str, str], int, List[Tuple[int, float]]]:
        """
        Return a camera's latest diagnostics, its received count, and what it received lately.

        :param camera: the camera
        :param since: how many received frames the caller has seen already
        :return: diagnostics, count, the ``(stamp ns, wall time)`` of frames ``since`` onwards
        """
        with self._lock:
            return (dict(camera.diagnostics), len(camera.received),
                    camera.received[since:])

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self._executor.shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def _number(values: Dict[str, str], key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def _sample(monitor: _Monitor, started: float, interval: float,
            last_received: Dict[int, int]) -> List[str]:
    """Take one sample of every camera; return the table rows."""
    rows = []
    now = time.time()
    for camera in monitor.cameras:
        values, count, received = monitor.snapshot(camera, last_received.get(camera.index, 0))
        recent = [wall - stamp / 1e9 for stamp, wall in received]
        last_received[camera.index] = count
        sample = {
            't': time.monotonic() - started, 'rss_mib': camera.node.rss_mib(),
            'frames_in': _number(values, 'frames_in'), 'frames_out': _number(values, 'frames_out'),
            'dropped': _number(values, 'frames_dropped'),
            'rejected': _number(values, 'frames_rejected'),
            'in_hz': _number(values, 'input_rate_hz'), 'out_hz': _number(values, 'output_rate_hz'),
            'p50_ms': _number(values, 'processing_ms_median'),
            'p95_ms': _number(values, 'processing_ms_p95'), 'received': count,
            'recv_hz': len(recent) / interval,
            'age_p95_ms': float(np.percentile(recent, 95) * 1e3) if recent else math.nan,
            'wall': now}
        camera.samples.append(sample)
        rows.append(f'{sample["t"]:7.1f} cam{camera.index:<2d} {sample["frames_in"]:8.0f} '
                    f'{sample["frames_out"]:8.0f} {sample["received"]:8d} '
                    f'{sample["dropped"]:7.0f} {sample["in_hz"]:7.1f} {sample["out_hz"]:7.1f} '
                    f'{sample["p50_ms"]:7.2f} {sample["p95_ms"]:7.2f} '
                    f'{sample["age_p95_ms"]:8.0f} {sample["rss_mib"]:8.1f}')
    return rows


_HEADER = (f'{"t [s]":>7} {"camera":<5} {"in":>8} {"out":>8} {"recv":>8} {"dropped":>7} '
           f'{"in Hz":>7} {"out Hz":>7} {"p50 ms":>7} {"p95 ms":>7} {"age p95":>8} '
           f'{"RSS MiB":>8}')


def _run_camera(args: argparse.Namespace, namespace: str, phases: Sequence[Tuple[float, float]],
                env: Dict[str, str], folder: str, monitor: _Monitor, started: float,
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
            print('\n'.join(_sample(monitor, started, args.interval, last_received)), flush=True)
            next_sample += args.interval
    if camera.returncode != 0:
        raise RuntimeError(f'the camera process failed ({camera.returncode})')
    return json.loads(output.read_text())


def _drain(monitor: _Monitor, timeout: float = 60.0) -> None:
    """Wait until every node has put out what it took and the monitor received it."""
    deadline = time.monotonic() + timeout
    stable_since, last = time.monotonic(), None
    while time.monotonic() < deadline:
        state = [monitor.snapshot(camera, len(camera.received))[:2]
                 for camera in monitor.cameras]
        counts = [(values.get('frames_in'), values.get('frames_out'), count)
                  for values, count in state]
        if counts != last:
            stable_since, last = time.monotonic(), counts
        done = all(values.get('frames_out') is not None and
                   int(values['frames_out']) == count and
                   int(values['frames_in']) == int(values['frames_out']) +
                   int(values.get('frames_rejected', '0'))
                   for values, count in state)
        if done and time.monotonic() - stable_since > 2.0:
            return
        time.sleep(0.2)


def _phase_result(camera: _Camera, phase: Dict[str, Any], fps: float) -> Dict[str, Any]:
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
        'window_ms': _WINDOW_AFTER / fps * 1e3,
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


def _print_results(results: List[Dict[str, Any]]) -> None:
    print(f'\n{"phase":<11} {"cam":>3} {"fps":>6} {"sent":>7} {"recv":>7} {"lost":>6} '
          f'{"ordered":>7} {"age med":>8} {"age p95":>8} {"p95 ms":>7} {"RSS first":>9} '
          f'{"last":>7} {"max":>7} {"growth%":>7}')
    for row in results:
        print(f'{row["phase"]:<11} {row["camera"]:>3} {row["achieved_fps"]:6.1f} '
              f'{row["sent"]:7d} {row["received"]:7d} {row["sent"] - row["received"]:6d} '
              f'{str(row["ordered"]):>7} {row["age_ms_median"]:8.0f} {row["age_ms_p95"]:8.0f} '
              f'{row["p95_ms_max"]:7.2f} {row["rss_first_mib"]:9.1f} {row["rss_last_mib"]:7.1f} '
              f'{row["rss_max_mib"]:7.1f} {row["rss_growth_pct"]:7.2f}')


def _verdict(args: argparse.Namespace, results: List[Dict[str, Any]],
             cameras: List[_Camera], exit_codes: List[Optional[int]]) -> Tuple[bool, List[str]]:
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


def _soak(args: argparse.Namespace) -> int:
    from .node_benchmark import _profile_path

    namespace = f'/soak_{os.getpid()}'
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(70 + os.getpid() % 30))
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    profile = None if args.default_transport else _profile_path()
    if profile is not None:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = \
            str(profile)
    rates = [float(value) for value in str(args.fps).split(',')]
    print(f'stabilizer_soak: {args.nodes} node(s), {args.size} bgr8, '
          f'{"overload" if args.overload else "sustained"}, rates {rates} fps, '
          f'{args.minutes:g} min per phase, Fast DDS profile: {profile or "default"}',
          flush=True)
    cameras = [_Camera(k, NodeProcess(
        f'{namespace}/cam{k}', '-r', 'image_raw:=camera/image_raw', '-p',
        f'flush_timeout:={_FLUSH_TIMEOUT}', '--log-level', 'warn', env=env))
        for k in range(args.nodes)]
    monitor = _Monitor(namespace, cameras)
    results: List[Dict[str, Any]] = []
    exit_codes: List[Optional[int]] = []
    try:
        deadline = time.monotonic() + 60.0
        while not monitor.matched() and time.monotonic() < deadline:
            time.sleep(0.1)
        started, last_received = time.monotonic(), {}
        print(_HEADER, flush=True)
        seconds = args.minutes * 60.0
        with tempfile.TemporaryDirectory() as folder:
            if args.overload:
                calibration = _run_camera(args, namespace, [(_CALIBRATION_SECONDS, rates[0])],
                                          env, folder, monitor, started, last_received)
                _drain(monitor)
                median = min(_number(camera.diagnostics, 'processing_ms_median')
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
            _drain(monitor)
            print('\n'.join(_sample(monitor, started, args.interval, last_received)),
                  flush=True)
        for name, phase in phases:
            for camera in cameras:
                results.append({'phase': name, **_phase_result(camera, phase, phase['fps'])})
    finally:
        for camera in cameras:
            exit_codes.append(camera.node.stop())
        monitor.close()
    _print_results(results)
    passed, lines = _verdict(args, results, cameras, exit_codes)
    print('\n' + '\n'.join(lines))
    print(f'verdict: {"PASS" if passed else "FAIL"}', flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({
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
    parser.add_argument('--role', choices=('camera',), help=argparse.SUPPRESS)
    parser.add_argument('--cameras', type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument('--namespace', help=argparse.SUPPRESS)
    parser.add_argument('--phases', help=argparse.SUPPRESS)
    parser.add_argument('--output', help=argparse.SUPPRESS)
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
