"""
Fault injection: the stabilizer_node process through a bad camera link, over real Fast DDS.

The test process is the camera: it plays generated 320x240 frames into ``image_raw`` (reliable,
deep history) at a nominal 60 frames/s and injects one kind of fault per case, then all of them
mixed in one run (twice, the second ending with a node restart). One node process serves the
module (``flush_timeout`` 0.5 s); a case is over when all its frames have come out. Each case
checks that

- every good frame comes out exactly once, in the order sent, with its stamp, frame_id,
  encoding and size, and pixel for pixel what the core makes of the same input;
- every freeze decision is the core's, and each injected fault carries the right reason;
- the node took in every message sent, counted the bad ones by reason in ``/diagnostics``,
  dropped none, restarted its pipeline where expected, and is still running;
- its RSS (``VmRSS``) stays bounded: the second mixed run peaks no higher than the first.

Frames are told apart by header stamp, cases by frame_id. A stamp going backwards or a change of
size or encoding restarts the pipeline; those frames still come out. When the stabilizer itself
restarts, frames published while no node runs cannot be received: the count is one to one over
the frames a node was there to take (the rest are reported). Should this test's camera itself
pause longer than ``flush_timeout`` (a loaded machine), the node rightly flushes there; such
flushes are accepted only after a measured pause, and reported.

``test_short_soak_in_ci_form`` is the CI form of ``stabilizer_soak``.
"""

from collections import Counter
from dataclasses import dataclass
import hashlib
import os
import struct
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import cv2
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rostools import image_message, private_domain_id, RosHarness, set_stamp, wait_until
from sensor_msgs.msg import CompressedImage, Image
from stabilizer_ros.bench.processes import NodeProcess
from stabilizer_ros.bridge import conversions
from stabilizer_ros.core import Motion, Stabilizer
from stabilizer_ros.core.estimation import STATUS_FIRST_FRAME
from stabilizer_ros.evaluation.synthetic import Drop, FreezeBurst, ShakySequence

WIDTH, HEIGHT = 320, 240
NOMINAL_FPS = 60.0
# How long the frames queued may take to come out during a gap in the input: on a slow
# moment of a shared CI host the node drains its backlog at a few frames a second.
DRAIN_SECONDS = 60.0
BURST_FACTOR = 10.0
FLUSH_TIMEOUT = 0.5
STALL_SECONDS = 4 * FLUSH_TIMEOUT
DRIVER_AWAY_SECONDS = 2 * FLUSH_TIMEOUT
FROZEN = '<frozen>'  # a truth: frozen, whatever the reason
KEPT = 'none'
RSS_ROUND_MARGIN_MIB = 8.0

SUMMARY: List[str] = []


# -- what a case plays ----------------------------------------------------------------------


@dataclass
class Good:
    """A good frame: it must come out."""

    render: Callable[[], np.ndarray]
    stamp: float
    encoding: str = 'bgr8'  # or 'jpeg' for a CompressedImage
    truth: Optional[str] = None  # expected freeze reason, KEPT, FROZEN, or None (unknown)
    burst: bool = False  # published at BURST_FACTOR x the nominal rate


@dataclass
class Bad:
    """A malformed message: rejected and counted by ``reason``."""

    build: Callable[[], Any]
    reason: str


@dataclass
class Stall:
    """No frames for ``seconds`` (longer than ``flush_timeout``)."""

    seconds: float = STALL_SECONDS


@dataclass
class DriverRestart:
    """The camera's publisher is destroyed, and created again ``seconds`` later."""

    seconds: float = DRIVER_AWAY_SECONDS


@dataclass
class NodeRestart:
    """SIGINT the node and start a new one while ``filler`` frames keep being published."""

    filler: Callable[[int], Good]
    tail: int = 40  # frames published once the new node has subscribed
    barrier: bool = False  # first wait until /diagnostics counts all sent so far (in a stall)


Item = Union[Good, Bad, Stall, DriverRestart, NodeRestart]
FLUSH = 'flush'  # a point in the timeline where the node must have flushed
Timeline = List[Union['Sent', str]]  # what was published, in order, and the flush points


@dataclass
class Sent:
    """One published message and when (in which phase of a node restart) it went."""

    item: Union[Good, Bad]
    msg: Any
    phase: str = 'up'  # up | stopping (SIGINT sent) | down | restarted (new node subscribed)
    time: float = 0.0  # monotonic time it was published

    @property
    def stamp(self) -> int:
        """Return the header stamp in nanoseconds."""
        return stamp_ns(self.msg.header.stamp)


def digest(data: Any) -> bytes:
    """Hash pixel data."""
    return hashlib.blake2b(memoryview(data), digest_size=16).digest()


def stamp_ns(stamp: Any) -> int:
    """Return a builtin_interfaces/Time in integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def build_message(item: Good, frame_id: str) -> Any:
    """Build the Image (or CompressedImage) message of a good frame."""
    if item.encoding == 'jpeg':
        ok, data = cv2.imencode('.jpg', item.render(), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        msg = CompressedImage(format='jpeg', data=data.tobytes())
        msg.header.frame_id = frame_id
        set_stamp(msg.header, item.stamp)
        return msg
    return image_message(item.render(), item.stamp, item.encoding, frame_id)


# -- what the test sees of the node ---------------------------------------------------------


def parse_image(raw: bytes) -> Tuple[str, int, str, int, int, bytes]:
    """
    Read a serialized sensor_msgs/Image (little-endian CDR) without building the message.

    Taking images raw keeps the test process light, so its camera stays on time.

    :param raw: the serialized message, encapsulation header first
    :return: ``(frame_id, stamp_ns, encoding, width, height, digest of the data)``
    """
    assert raw[:2] == b'\x00\x01', 'not little-endian CDR'
    body = memoryview(raw)[4:]
    offset = 0

    def uint32() -> int:
        nonlocal offset
        offset = (offset + 3) & ~3
        (value,) = struct.unpack_from('<I', body, offset)
        offset += 4
        return value

    def string() -> str:
        nonlocal offset
        length = uint32()
        text = bytes(body[offset:offset + length - 1]).decode()
        offset += length
        return text

    seconds, nanoseconds = uint32(), uint32()
    frame_id = string()
    height, width = uint32(), uint32()
    encoding = string()
    offset += 1  # is_bigendian
    uint32()  # step
    size = uint32()
    data = body[offset:offset + size]
    assert len(data) == size, 'truncated image message'
    return (frame_id, seconds * 1_000_000_000 + nanoseconds, encoding, width, height,
            digest(data))


class Listener:
    """
    A node of the harness's context that only listens, spun by its own single thread.

    Recording on the harness's multi-threaded executor starves the camera of the GIL (it
    spins while a callback runs), so the camera would fall behind its schedule.
    """

    def __init__(self, ros: RosHarness) -> None:
        """
        Create the node and start spinning it.

        :param ros: the harness
        """
        self.node = Node('test_listener', namespace=ros.namespace, context=ros.context)
        self._executor = SingleThreadedExecutor(context=ros.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop spinning and destroy the node."""
        self._executor.shutdown()
        self.node.destroy_node()


class Outputs:
    """Every stabilized image and freeze decision of one node, keyed by frame_id."""

    def __init__(self, listener: Listener, prefix: str = '') -> None:
        """
        Subscribe reliably with deep history; keep stamps, layout and a hash of the pixels.

        :param listener: the node to subscribe with
        :param prefix: relative namespace of the node's topics (``''`` or ``'jpeg/'``)
        """
        self.images: Dict[str, List[Tuple[int, str, int, int, bytes]]] = {}
        self.freezes: Dict[str, List[Tuple[int, bool, str, bool]]] = {}
        self._lock = threading.Lock()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._subscriptions = [
            listener.node.create_subscription(Image, prefix + 'image_stabilized', self._image,
                                              qos, raw=True),
            listener.node.create_subscription(DiagnosticArray, prefix + 'stabilizer/freeze',
                                              self._freeze, qos)]

    def matched(self) -> bool:
        """Tell whether both subscriptions are matched with a publisher."""
        return all(sub.get_publisher_count() > 0 for sub in self._subscriptions)

    def _image(self, raw: bytes) -> None:
        frame_id, *fields = parse_image(raw)
        with self._lock:
            self.images.setdefault(frame_id, []).append(tuple(fields))

    def _freeze(self, msg: DiagnosticArray) -> None:
        values = {pair.key: pair.value for pair in msg.status[0].values}
        frozen = values['frozen'] == 'true'  # kept with no inliers: the first of a segment
        with self._lock:
            self.freezes.setdefault(msg.header.frame_id, []).append(
                (stamp_ns(msg.header.stamp), frozen, values['reason'],
                 not frozen and values['inliers'] == '0'))

    def count(self, frame_id: str) -> Tuple[int, int]:
        """Return how many images and freeze decisions of ``frame_id`` came out."""
        with self._lock:
            return (len(self.images.get(frame_id, ())), len(self.freezes.get(frame_id, ())))

    def of(self, frame_id: str) -> Tuple[list, list]:
        """Return copies of the images and freeze decisions of ``frame_id``."""
        with self._lock:
            return list(self.images.get(frame_id, ())), list(self.freezes.get(frame_id, ()))


class Diagnostics:
    """The nodes' ``/diagnostics``, latest first per hardware_id, with arrival times."""

    def __init__(self, listener: Listener) -> None:
        """
        Subscribe to ``/diagnostics``.

        :param listener: the node to subscribe with
        """
        self._messages: List[Tuple[float, str, Dict[str, str]]] = []
        self._lock = threading.Lock()
        listener.node.create_subscription(DiagnosticArray, '/diagnostics', self._keep, 100)

    def _keep(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {pair.key: pair.value for pair in status.values}
            with self._lock:
                self._messages.append((time.monotonic(), status.hardware_id, values))

    def wait(self, name: str, condition: Callable[[Dict[str, str]], bool] = lambda _: True,
             since: Optional[float] = None, timeout: float = 30.0) -> Dict[str, str]:
        """
        Wait for a report of node ``name``, received after ``since``, that meets ``condition``.

        :param name: the node's fully qualified name
        :param condition: test of the report's values
        :param since: monotonic time (now by default)
        :param timeout: seconds
        :return: the values of the latest report
        """
        since = time.monotonic() if since is None else since

        def latest() -> Optional[Dict[str, str]]:
            with self._lock:
                for arrival, hardware_id, values in reversed(self._messages):
                    if hardware_id == name:
                        return values if arrival > since else None
            return None

        assert wait_until(lambda: latest() is not None and condition(latest()), timeout), \
            f'no /diagnostics of {name} as expected; latest: {latest()}'
        return latest()


def counters(values: Dict[str, str]) -> Counter:
    """Return the integer counters of a /diagnostics report."""
    return Counter({key: int(value) for key, value in values.items()
                    if key.startswith(('frames_', 'rejected.', 'segment_breaks.'))})


class RssSampler:
    """Sample the main node's ``VmRSS`` every 0.2 s; the peak over any stretch of time."""

    def __init__(self, nodes: 'Nodes') -> None:
        """
        Start sampling.

        :param nodes: whose ``main`` process to sample
        """
        self._nodes = nodes
        self.samples: List[Tuple[float, int, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            process = self._nodes.main
            rss = process.rss_mib()
            if rss == rss:
                self.samples.append((time.monotonic(), process.pid, rss))

    def peak(self, since: float, until: float = float('inf')) -> float:
        """Return the highest RSS sampled between two monotonic times (MiB)."""
        return max(rss for at, _, rss in self.samples if since <= at <= until)

    def close(self) -> None:
        """Stop sampling."""
        self._stop.set()
        self._thread.join()


# -- the module's node, camera and player ---------------------------------------------------


class Nodes:
    """The module's stabilizer process (replaced when a case restarts it)."""

    def __init__(self, ros: RosHarness) -> None:
        """
        Start the main node in the harness's namespace.

        :param ros: the harness
        """
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()))
        self.namespace = ros.namespace
        self.main = self.start(self.namespace)
        self.others: List[NodeProcess] = []

    def start(self, namespace: str, *extra: str,
              env: Optional[Dict[str, str]] = None) -> NodeProcess:
        """Start a stabilizer_node process with the module's flush timeout."""
        return NodeProcess(namespace, '-p', f'flush_timeout:={FLUSH_TIMEOUT}', *extra,
                           env=env or self.env)


class Camera:
    """The camera driver: a reliable, deep-history publisher that plays a list of items."""

    def __init__(self, ros: RosHarness, nodes: Nodes, outputs: Outputs, topic: str = 'image_raw',
                 msg_type: Any = Image) -> None:
        """
        Create the publisher and wait for the node to subscribe (and its outputs to match).

        :param ros: the harness
        :param nodes: the node processes (for restarts)
        :param outputs: the node's outputs (to wait on during stalls)
        :param topic: input topic
        :param msg_type: Image or CompressedImage
        """
        self._ros, self._nodes, self._outputs = ros, nodes, outputs
        self._topic, self._type = topic, msg_type
        self.publisher = self._create()
        self.restart_exit_codes: List[Optional[int]] = []
        self.on_node_restart: Optional[Callable[[Timeline], None]] = None
        self.restart_started = 0.0  # when the last restart's new node was started
        self._next = time.monotonic()

    def _create(self) -> Any:
        publisher = self._ros.publisher(self._type, self._topic, reliable=True, depth=300)
        assert wait_until(lambda: publisher.get_subscription_count() > 0 and
                          self._outputs.matched(), timeout=30.0), 'the node never subscribed'
        return publisher

    def play(self, frame_id: str, items: Sequence[Item]) -> Timeline:
        """
        Publish the items paced at the nominal rate (bursts faster), injecting the faults.

        :param frame_id: the header frame_id of every good frame
        :param items: what to play
        :return: the timeline: every message sent and the points where the node flushed
        """
        built = [Sent(item, build_message(item, frame_id) if isinstance(item, Good)
                      else item.build()) if isinstance(item, (Good, Bad)) else item
                 for item in items]
        timeline: Timeline = []
        self.restart_exit_codes = []
        self._next = time.monotonic()
        for entry in built:
            if isinstance(entry, Sent):
                self._publish(entry)
                timeline.append(entry)
                continue
            if isinstance(entry, Stall):
                time.sleep(entry.seconds)
                self._wait_drained(frame_id, timeline, 'a stall')
                timeline.append(FLUSH)
            elif isinstance(entry, DriverRestart):
                assert self.publisher.wait_for_all_acked(Duration(seconds=10.0))
                self._ros.peer.destroy_publisher(self.publisher)
                time.sleep(entry.seconds)
                self._wait_drained(frame_id, timeline, 'the driver restart')
                self.publisher = self._create()
                timeline.append(FLUSH)
            else:
                if entry.barrier and self.on_node_restart is not None:
                    self.on_node_restart(timeline)
                timeline += self._restart_node(frame_id, entry)
            self._next = time.monotonic()
        return timeline

    def _publish(self, entry: Sent) -> None:
        burst = isinstance(entry.item, Good) and entry.item.burst
        self._next += 1.0 / (NOMINAL_FPS * (BURST_FACTOR if burst else 1.0))
        now = time.monotonic()
        if self._next < now - 0.1:
            self._next = now  # fell behind (a slow moment): do not catch up in a burst
        time.sleep(max(0.0, self._next - now))
        self.publisher.publish(entry.msg)
        entry.time = time.monotonic()

    def _wait_drained(self, frame_id: str, timeline: Timeline,
                      what: str) -> None:
        """During a gap in the input, every good frame sent so far must come out."""
        good = sum(isinstance(entry, Sent) and isinstance(entry.item, Good)
                   for entry in timeline)
        assert wait_until(lambda: self._outputs.count(frame_id) == (good, good),
                          DRAIN_SECONDS), \
            f'{what} left frames held: {self._outputs.count(frame_id)} of {good} came out'

    def _restart_node(self, frame_id: str, restart: NodeRestart) -> List[Sent]:
        """SIGINT the node, start another, and keep publishing filler frames throughout."""
        state: Dict[str, Any] = {}
        old = self._nodes.main

        def run() -> None:
            state['sigint'] = time.monotonic()
            self.restart_exit_codes.append(old.stop())
            wait_until(lambda: self.publisher.get_subscription_count() == 0, 15.0)
            self._nodes.main = self._nodes.start(self._nodes.namespace)
            state['started'] = time.monotonic()

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        assert wait_until(lambda: 'sigint' in state, 5.0)
        sent: List[Sent] = []
        restarted = 0
        for index in range(100 * restart.tail):
            if restarted >= restart.tail:
                break
            subscribed = (self.publisher.get_subscription_count() > 0 and
                          self._outputs.matched())
            phase = ('stopping' if 'started' not in state else
                     'restarted' if subscribed else 'down')
            restarted += phase == 'restarted'
            item = restart.filler(index)
            entry = Sent(item, build_message(item, frame_id), phase)
            self._publish(entry)
            sent.append(entry)
        thread.join(timeout=30.0)
        assert restarted == restart.tail, 'the new node never subscribed'
        self.restart_started = state['started']
        return sent


@pytest.fixture(scope='module')
def ros():
    """Give the module a context on the domain its node processes use."""
    harness = RosHarness(private_domain_id())
    yield harness
    harness.close()


@pytest.fixture(scope='module')
def nodes(ros):
    """Run one stabilizer_node process for the whole module."""
    processes = Nodes(ros)
    yield processes
    for process in [processes.main, *processes.others]:
        process.stop()
    print('\n' + '\n'.join(SUMMARY))


@pytest.fixture(scope='module')
def listener(ros):
    """Give the module a listening node with its own executor."""
    node = Listener(ros)
    yield node
    node.close()


@pytest.fixture(scope='module')
def outputs(listener, nodes):
    """Record the main node's outputs."""
    return Outputs(listener)


@pytest.fixture(scope='module')
def diagnostics(listener):
    """Record /diagnostics."""
    return Diagnostics(listener)


@pytest.fixture(scope='module')
def camera(ros, nodes, outputs, diagnostics):
    """Give the module's camera, subscribed by the node."""
    return Camera(ros, nodes, outputs)


@pytest.fixture(scope='module')
def rss(nodes):
    """Sample the main node's RSS throughout the module."""
    sampler = RssSampler(nodes)
    yield sampler
    sampler.close()


# -- checking a case -------------------------------------------------------------------------


def core_outputs(timeline: Timeline) -> Tuple[Dict[int, tuple], Counter, set]:
    """
    Run the core over the good frames as the node received them, flushing where it must have.

    :param timeline: the messages sent (only those the node received) and the flush points
    :return: per stamp ``(frozen, reason, encoding, width, height, digest)``, the segment
        breaks, and the stamps of the frames that began a segment
    """
    stabilizer = Stabilizer()
    layout: Dict[int, Tuple[int, str]] = {}
    results: Dict[int, tuple] = {}
    starts = set()

    def keep(frames) -> None:
        for frame in frames:
            stamp, encoding = layout.pop(frame.index)
            height, width, _, data = conversions.array_to_image_fields(frame.image, encoding)
            results[stamp] = (frame.freeze.frozen, frame.freeze.reason, encoding, width,
                              height, digest(data))
            if frame.estimate.status == STATUS_FIRST_FRAME:
                starts.add(stamp)

    for entry in timeline:
        if entry == FLUSH:
            keep(stabilizer.flush())
        elif isinstance(entry.item, Good):
            if isinstance(entry.msg, CompressedImage):
                image = conversions.compressed_to_array(entry.msg)
                encoding = conversions.encoding_of_decoded(image)
            else:
                image, encoding = conversions.image_to_array(entry.msg), entry.msg.encoding
            layout[stabilizer.frames_in] = (entry.stamp, encoding)
            keep(stabilizer.push(image, conversions.stamp_seconds(entry.msg.header.stamp)))
    keep(stabilizer.flush())
    return results, stabilizer.segment_breaks, starts


def pauses_flushed(received: Timeline, node_starts: set,
                   core_starts: set) -> Tuple[Timeline, List[int]]:
    """
    Add the flushes the node made when the camera itself paused (a slow moment of this test).

    The node restarts its pipeline on its own only after ``flush_timeout`` without input, so
    a segment start the core does not expect must follow such a pause in publishing.

    :param received: the timeline of what the node received
    :param node_starts: stamps of the node's first frames of a segment
    :param core_starts: stamps of the core's, with the expected flushes only
    :return: the timeline with the explained flushes added, and their stamps
    """
    missing = core_starts - node_starts
    assert not missing, f'the node did not restart its pipeline at {sorted(missing)}'
    extra = node_starts - core_starts
    timeline: Timeline = []
    previous = None
    for entry in received:
        if isinstance(entry, Sent):
            if entry.stamp in extra and isinstance(entry.item, Good):
                pause = entry.time - previous.time if previous is not None else 0.0
                assert pause > FLUSH_TIMEOUT - 0.15, \
                    f'the node restarted its pipeline at {entry.stamp} after only {pause:.3f} s'
                timeline.append(FLUSH)
            previous = entry
        timeline.append(entry)
    return timeline, sorted(extra)


def split_restart(timeline: Timeline,
                  out: set) -> Tuple[Timeline, Dict[str, int]]:
    """
    Check the frames sent across a node restart and leave out those no node received.

    From the last flush before the restart on, the old node takes a run of frames (up to and
    a little past SIGINT: what it had received), then none is received while no node runs,
    then the new node takes every frame, at the latest from when it has subscribed.

    :param timeline: the timeline of the case
    :param out: the stamps that came out
    :return: the timeline of what the nodes received (a flush at the gap), and the counts
    """
    phased = [index for index, entry in enumerate(timeline)
              if isinstance(entry, Sent) and entry.phase != 'up']
    if not phased:
        return timeline, {}
    flushes = [index for index, entry in enumerate(timeline[:phased[0]]) if entry == FLUSH]
    first, last = (flushes[-1] + 1 if flushes else 0), phased[-1]
    region: List[Sent] = timeline[first:last + 1]
    assert all(isinstance(entry, Sent) and isinstance(entry.item, Good) for entry in region)
    taken = [entry.stamp in out for entry in region]
    assert not all(taken), 'frames sent while no node ran came out'
    old = taken.index(False)
    new = next(index for index in range(old, len(taken) + 1)
               if all(taken[index:]))
    assert not any(taken[old:new]), 'frames were lost other than in one gap'
    lost_to_new = [entry.stamp for entry in region[:new] if entry.phase == 'restarted']
    assert not lost_to_new, f'frames sent with the new node subscribed were lost: {lost_to_new}'
    counts = {
        'sent_before_sigint_not_taken': sum(e.phase == 'up' for e in region[old:new]),
        'taken_by_old_node_after_sigint': sum(e.phase != 'up' for e in region[:old]),
        'not_received': new - old,
        'sent_while_no_node_subscribed': sum(e.phase == 'down' for e in region),
        'sent_with_new_node_subscribed': sum(e.phase == 'restarted' for e in region),
        'taken_by_new_node': len(region) - new,
    }
    received = timeline[:first] + region[:old] + [FLUSH] + region[new:] + timeline[last + 1:]
    return received, counts


def satisfies(truth: Optional[str], frozen: bool, reason: str) -> bool:
    """Tell whether a freeze decision matches the expected one."""
    if truth is None:
        return True
    if truth == FROZEN:
        return frozen
    return reason == truth and frozen == (truth != KEPT)


def check_counts(name: str, delta: Counter, sent: Sequence[Sent], breaks: Counter) -> None:
    """
    Check what /diagnostics counted over some messages sent and all received.

    :param name: the case
    :param delta: the change of the node's counters
    :param sent: the messages
    :param breaks: the segment breaks the core made of them
    """
    bad = [entry.item.reason for entry in sent if isinstance(entry.item, Bad)]
    rejected = Counter({key[len('rejected.'):]: count for key, count in delta.items()
                        if key.startswith('rejected.')})
    assert rejected == Counter(bad), f'{name}: rejected {rejected}, sent {Counter(bad)}'
    assert delta['frames_rejected'] == len(bad)
    assert delta['frames_dropped'] == 0, f'{name}: the node dropped frames'
    node_breaks = Counter({key[len('segment_breaks.'):]: count for key, count in delta.items()
                           if key.startswith('segment_breaks.')})
    assert node_breaks == breaks, f'{name}: segment breaks {node_breaks}, core {breaks}'


def wait_counted(diagnostics: Diagnostics, name: str, before: Counter, messages: int,
                 frames: int, since: Optional[float] = None) -> Counter:
    """Wait until /diagnostics has counted ``messages`` in and ``frames`` out since ``before``."""
    def done(values: Dict[str, str]) -> bool:
        return (int(values['frames_in']) - before['frames_in'],
                int(values['frames_out']) - before['frames_out']) == (messages, frames)

    return counters(diagnostics.wait(name, done, since)) - before


def check_case(name: str, items: Sequence[Item], camera: Camera, outputs: Outputs,
               diagnostics: Diagnostics, nodes: Nodes, rss: Optional[RssSampler],
               breaks: Optional[Counter] = None, node_name: Optional[str] = None) -> dict:
    """
    Play a case and check everything the node did with it.

    :param name: the case, used as frame_id
    :param items: what to play
    :param camera: the camera
    :param outputs: the node's outputs
    :param diagnostics: /diagnostics
    :param nodes: the node processes
    :param rss: the RSS sampler (None for a node it does not sample)
    :param breaks: the segment breaks the case must cause (by reason)
    :param node_name: the node's fully qualified name (the main node's by default)
    :return: what was counted, for the summary
    """
    node_name = node_name or nodes.main.name
    start = time.monotonic()
    before = counters(diagnostics.wait(node_name))
    checkpoint: Dict[str, Any] = {}

    def barrier(timeline: Timeline) -> None:
        sent = [entry for entry in timeline if isinstance(entry, Sent)]
        good = sum(isinstance(entry.item, Good) for entry in sent)
        checkpoint['sent'] = sent
        checkpoint['delta'] = wait_counted(diagnostics, node_name, before, len(sent), good)

    camera.on_node_restart = barrier
    timeline = camera.play(name, items)
    sent = [entry for entry in timeline if isinstance(entry, Sent)]
    restarted = any(entry.phase != 'up' for entry in sent)
    must = {entry.stamp for entry in sent if isinstance(entry.item, Good) and
            (entry.phase == 'restarted' or not restarted)}

    def arrived() -> bool:
        images, freezes = outputs.of(name)
        return must <= {stamp for stamp, *_ in images} and len(images) == len(freezes)

    assert wait_until(arrived, timeout=60.0), \
        f'{name}: {len(must - {stamp for stamp, *_ in outputs.of(name)[0]})} of {len(must)} ' \
        f'frames never came out; (images, freezes) out: {outputs.count(name)}'
    if restarted:
        time.sleep(2 * FLUSH_TIMEOUT)  # anything else the nodes sent has arrived by now
        assert wait_until(arrived, timeout=10.0)
    images, freezes = outputs.of(name)
    out_stamps = [stamp for stamp, *_ in images]
    received, restart_counts = split_restart(timeline, set(out_stamps))
    good = [entry for entry in received if isinstance(entry, Sent) and
            isinstance(entry.item, Good)]
    bad = [entry for entry in received if isinstance(entry, Sent) and isinstance(entry.item, Bad)]

    # Exactly once, in order, with its stamp, frame_id (the key), encoding, size and pixels.
    assert out_stamps == [entry.stamp for entry in good], f'{name}: outputs differ from inputs'
    assert [stamp for stamp, *_ in freezes] == out_stamps
    core, core_breaks, core_starts = core_outputs(received)
    received, paused = pauses_flushed(received, {stamp for stamp, *_, first in freezes if first},
                                      core_starts)
    if paused:
        core, core_breaks, _ = core_outputs(received)
    differ = [index for index, ((stamp, encoding, width, height, data), (_, frozen, reason, _))
              in enumerate(zip(images, freezes))
              if (frozen, reason, encoding, width, height, data) != core[stamp]]
    assert not differ, f'{name}: frames {differ} of {len(images)} differ from the core'
    truths = {entry.stamp: entry.item.truth for entry in good}
    order = [entry.stamp for entry in good]
    for stamp in paused:  # a pause of the camera: the next frames start afresh
        for later in order[order.index(stamp):order.index(stamp) + 4]:
            truths[later] = None
    wrong = {stamp: (truths[stamp], reason) for stamp, frozen, reason, _ in freezes
             if not satisfies(truths[stamp], frozen, reason)}
    assert not wrong, f'{name}: freeze decisions (expected, got): {wrong}'
    if breaks is not None:
        assert core_breaks == breaks, name

    # The node is alive, and its own counts agree.
    assert nodes.main.alive(), nodes.main.log()
    if restarted:
        assert camera.restart_exit_codes == [0], nodes.main.log()
        if 'delta' in checkpoint:
            check_counts(name, checkpoint['delta'], checkpoint['sent'], core_breaks)
        taken = restart_counts['taken_by_new_node']
        check_counts(name, wait_counted(diagnostics, node_name, Counter(), taken, taken,
                                        since=camera.restart_started), [], Counter())
    else:
        delta = wait_counted(diagnostics, node_name, before, len(sent), len(good))
        check_counts(name, delta, sent, core_breaks)
        assert delta['frames_frozen'] == sum(frozen for _, frozen, *_ in freezes)
    peak = rss.peak(start) if rss is not None else nodes.main.rss_mib()
    reasons = Counter(reason for _, frozen, reason, _ in freezes if frozen)
    summary = {'case': name, 'sent': len(sent), 'good_in': len(good), 'out': len(images),
               'bad': len(bad), 'frozen': dict(reasons),
               'rejected': dict(Counter(entry.item.reason for entry in bad)),
               'breaks': dict(core_breaks), 'rss_peak_mib': round(peak, 1),
               'seconds': round(time.monotonic() - start, 1), **restart_counts}
    if paused:
        summary['flushed_in_camera_pauses'] = len(paused)
    SUMMARY.append('FAULTS ' + ' '.join(f'{key}={value}' for key, value in summary.items()))
    return summary


# -- the cases --------------------------------------------------------------------------------


def frames_of(sequence: ShakySequence, base: float, indices: Optional[Sequence[int]] = None,
              truths: Optional[Dict[int, str]] = None, **fields: Any) -> List[Good]:
    """Return good frames of a sequence, stamped ``base`` + its stamps."""
    indices = range(len(sequence)) if indices is None else indices
    truths = {} if truths is None else truths
    return [Good(lambda i=i: sequence.frame(i), base + float(sequence.stamps[i]),
                 truth=truths.get(i, KEPT), **fields) for i in indices]


def sequence(frames: int, seed: int, **kwargs: Any) -> ShakySequence:
    """Return a 320x240 sequence at the nominal rate."""
    return ShakySequence(kwargs.pop('width', WIDTH), kwargs.pop('height', HEIGHT), frames,
                         fps=NOMINAL_FPS, seed=seed, **kwargs)


def freeze_bursts(base: float) -> List[Item]:
    """Return the same frame repeated 5, 20 and 60 times, each ending in a jump."""
    shaky = sequence(200, 21, bursts=[FreezeBurst(20, 5, Motion(tx=0.13 * WIDTH)),
                                      FreezeBurst(45, 20, Motion(ty=-0.14 * HEIGHT)),
                                      FreezeBurst(100, 60, Motion(theta=0.12))])
    return frames_of(shaky, base, truths=shaky.expected_freezes)


def stall(base: float) -> List[Item]:
    """Return 30 frames, no frames for 4 x flush_timeout, then 30 more."""
    frames = frames_of(sequence(60, 22), base)
    return frames[:30] + [Stall()] + frames[30:]


def drops(base: float) -> List[Item]:
    """Return a stream with 3 and then 10 frames lost (stamp gaps)."""
    shaky = sequence(90, 23, drops=[Drop(20, 3), Drop(50, 10)])
    return frames_of(shaky, base, truths=shaky.expected_freezes)


def bursts(base: float) -> List[Item]:
    """Return a stream with bursts of 30 and 20 frames at 10x the rate (under queue_size)."""
    shaky = sequence(150, 24)
    return [Good(good.render, good.stamp, truth=KEPT, burst=30 <= i < 60 or 100 <= i < 120)
            for i, good in enumerate(frames_of(shaky, base))]


def out_of_order(base: float) -> List[Item]:
    """Return swapped pairs, a frame three late, and a jump back (a looping bag)."""
    shaky = sequence(90, 25)
    order = list(range(90))
    for index in (20, 45):
        order[index], order[index + 1] = order[index + 1], order[index]
    order[60:65] = [61, 62, 63, 60, 64]
    return frames_of(shaky, base, order) + frames_of(shaky, base - 5.0, range(15))


def resolution_and_encoding(base: float) -> List[Item]:
    """Return blocks of 20 frames: bgr8, 160x120, mono8, rgb8, mono16, yuv422, then bgr8."""
    shaky, small = sequence(140, 26), sequence(20, 27, width=160, height=120)

    def converted(index: int, encoding: str) -> Callable[[], np.ndarray]:
        def render() -> np.ndarray:
            bgr = shaky.frame(index)
            grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
            return {'mono8': grey, 'mono16': grey.astype(np.uint16) * 257,
                    'rgb8': np.ascontiguousarray(bgr[:, :, ::-1])}.get(encoding, bgr)
        return render

    period = 1.0 / NOMINAL_FPS
    items: List[Item] = []
    for block, encoding in enumerate(('bgr8', 'small', 'mono8', 'rgb8', 'mono16', 'yuv422',
                                      'bgr8')):
        for offset in range(20):
            index = block * 20 + offset
            stamp = base + index * period
            if encoding == 'small':
                items.append(Good(lambda i=offset: small.frame(i), stamp, truth=KEPT))
            else:
                items.append(Good(converted(index, encoding), stamp, encoding, truth=KEPT))
    return items


def black_featureless_noise(base: float) -> List[Item]:
    """Return a stream with three black frames, two uniform grey ones and one of noise."""
    shaky = sequence(70, 28)
    frames = frames_of(shaky, base)
    black = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    grey = np.full((HEIGHT, WIDTH, 3), 128, np.uint8)
    noise = np.random.default_rng(5).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    faults = {20: (black, FROZEN), 21: (black, 'repeated_frame'),
              22: (black, 'repeated_frame'), 30: (grey, FROZEN), 31: (grey, 'repeated_frame'),
              40: (noise, FROZEN)}
    for index, (image, truth) in faults.items():
        frames[index] = Good(lambda image=image: image, frames[index].stamp, truth=truth)
    for index in (23, 32, 41, 42):  # the first frames after a fault: the core decides
        frames[index].truth = None
    return frames


def bad_messages(shaky: ShakySequence) -> List[Bad]:
    """Return one malformed message per way of being wrong (stamp 1.0 s)."""
    def message(**changes: Any) -> Callable[[], Image]:
        def build() -> Image:
            msg = image_message(shaky.frame(0), 1.0, frame_id='malformed')
            for key, value in changes.items():
                setattr(msg, key, value)
            return msg
        return build

    size = WIDTH * HEIGHT * 3
    return [
        Bad(message(data=bytes(size // 2)), 'truncated_data'),
        Bad(message(step=WIDTH * 3 + 16), 'truncated_data'),
        Bad(message(step=WIDTH), 'bad_step'),
        Bad(message(data=bytes(size + 7)), 'oversized_data'),
        Bad(message(encoding='32FC1'), 'unsupported_encoding'),
        Bad(message(encoding='bayer_whatever'), 'unsupported_encoding'),
        Bad(message(encoding=''), 'unsupported_encoding'),
        Bad(message(height=0, width=0, step=0, data=b''), 'zero_size'),
        Bad(message(height=HEIGHT, width=0, step=0, data=b''), 'zero_size'),
        Bad(message(encoding='yuv422', width=7, height=2, step=14, data=bytes(28)),
            'odd_width'),
        Bad(message(encoding='mono8', width=8, height=8, step=8, data=bytes(64)),
            'unusable_image'),
    ]


def malformed(base: float) -> List[Item]:
    """Return 44 good frames with a malformed message after every fourth."""
    shaky = sequence(44, 29)
    items: List[Item] = []
    bad = bad_messages(shaky)
    for index, good in enumerate(frames_of(shaky, base)):
        items.append(good)
        if index % 4 == 3:
            items.append(bad[index // 4])
    return items


def driver_restart(base: float) -> List[Item]:
    """Return 30 frames, the driver's publisher destroyed and created again, 30 more."""
    frames = frames_of(sequence(60, 30), base)
    return frames[:30] + [DriverRestart()] + frames[30:]


def node_restart(base: float, barrier: bool = False) -> List[Item]:
    """Return 30 frames, then frames at the nominal rate while the node is restarted."""
    shaky = sequence(2000, 31)
    return frames_of(shaky, base, range(30)) + [NodeRestart(
        lambda k: frames_of(shaky, base, [30 + k])[0], barrier=barrier)]


def test_freeze_bursts(camera, outputs, diagnostics, nodes, rss):
    """A frame repeated 5, 20 and 60 times: repeats flagged repeated_frame, jumps by axis."""
    result = check_case('freeze_bursts', freeze_bursts(100.0), camera, outputs, diagnostics,
                        nodes, rss, breaks=Counter())
    assert result['frozen'] == {'repeated_frame': 85, 'translation_x': 1,
                                'translation_y': 1, 'rotation': 1}


def test_stall_longer_than_flush_timeout(camera, outputs, diagnostics, nodes, rss):
    """The held frames come out during the stall; the stream then resumes as a new one."""
    result = check_case('stall', stall(200.0), camera, outputs, diagnostics, nodes, rss,
                        breaks=Counter())
    assert result['out'] == 60 and result['frozen'] == {}


def test_dropped_frames(camera, outputs, diagnostics, nodes, rss):
    """Gaps in the stamps are flagged stamp_gap; nothing else is lost or flagged."""
    result = check_case('drops', drops(300.0), camera, outputs, diagnostics, nodes, rss,
                        breaks=Counter())
    assert result['frozen'] == {'stamp_gap': 2}


def test_bursts_at_ten_times_the_rate(camera, outputs, diagnostics, nodes, rss):
    """Frames bunched at 10x the rate queue up and all come out; none is dropped."""
    result = check_case('bursts', bursts(400.0), camera, outputs, diagnostics, nodes, rss,
                        breaks=Counter())
    assert result['out'] == 150 and result['frozen'] == {}


def test_out_of_order_and_backwards_stamps(camera, outputs, diagnostics, nodes, rss):
    """Each stamp going back restarts the pipeline; the late frames still come out."""
    result = check_case('out_of_order', out_of_order(500.0), camera, outputs, diagnostics,
                        nodes, rss, breaks=Counter(stamp_backwards=4))
    assert result['out'] == 105


def test_resolution_and_encoding_changes(camera, outputs, diagnostics, nodes, rss):
    """Each change of size or pixel layout restarts the pipeline; each frame keeps its own."""
    items = resolution_and_encoding(600.0)
    check_case('resolution', items, camera, outputs, diagnostics, nodes, rss,
               breaks=Counter(size_changed=5))
    layouts = [(encoding, width) for _, encoding, width, *_ in outputs.of('resolution')[0]]
    assert layouts == ([('bgr8', 320)] * 20 + [('bgr8', 160)] * 20 + [('mono8', 320)] * 20 +
                       [('rgb8', 320)] * 20 + [('mono16', 320)] * 20 +
                       [('yuv422', 320)] * 20 + [('bgr8', 320)] * 20)


def test_black_featureless_and_noise_frames(camera, outputs, diagnostics, nodes, rss):
    """Frames without features or of noise are frozen (not tracked) and come out."""
    check_case('black', black_featureless_noise(700.0), camera, outputs, diagnostics, nodes,
               rss, breaks=Counter())


def test_malformed_messages(camera, outputs, diagnostics, nodes, rss):
    """Every malformed message is counted by reason; every good frame comes out."""
    result = check_case('malformed', malformed(800.0), camera, outputs, diagnostics, nodes,
                        rss, breaks=Counter())
    assert result['rejected'] == {'truncated_data': 2, 'bad_step': 1, 'oversized_data': 1,
                                  'unsupported_encoding': 3, 'zero_size': 2, 'odd_width': 1,
                                  'unusable_image': 1}


def test_camera_driver_restart(camera, outputs, diagnostics, nodes, rss):
    """The publisher is destroyed and created again: frames flow again, nothing is lost."""
    result = check_case('driver_restart', driver_restart(900.0), camera, outputs, diagnostics,
                        nodes, rss, breaks=Counter())
    assert result['out'] == 60


def test_corrupt_jpeg(ros, listener, nodes, diagnostics):
    """A compressed-input node counts undecodable data and outputs every good JPEG."""
    namespace = f'{nodes.namespace}/jpeg'
    process = nodes.start(namespace, '-p', 'input_compressed:=true')
    nodes.others.append(process)
    jpeg_outputs = Outputs(listener, 'jpeg/')
    camera = Camera(ros, nodes, jpeg_outputs, 'jpeg/image_raw/compressed', CompressedImage)
    shaky = sequence(36, 33)
    ok, data = cv2.imencode('.jpg', shaky.frame(0))
    jpeg = data.tobytes()
    noise = np.random.default_rng(9).integers(0, 256, 5000, dtype=np.uint8).tobytes()

    def compressed(payload: bytes, form: str = 'jpeg') -> Callable[[], CompressedImage]:
        def build() -> CompressedImage:
            msg = CompressedImage(format=form, data=payload)
            set_stamp(msg.header, 1.0)
            return msg
        return build

    corrupt = [Bad(compressed(jpeg[:len(jpeg) * 3 // 10]), 'undecodable_compressed'),
               Bad(compressed(jpeg[:200]), 'undecodable_compressed'),
               Bad(compressed(noise), 'undecodable_compressed'),
               Bad(compressed(jpeg[:2] + noise), 'undecodable_compressed'),
               Bad(compressed(b''), 'undecodable_compressed'),
               Bad(compressed(noise, 'png'), 'undecodable_compressed')]
    items: List[Item] = []
    for index, good in enumerate(frames_of(shaky, 1000.0, encoding='jpeg')):
        items.append(good)
        if index % 6 == 5:
            items.append(corrupt[index // 6])
    result = check_case('jpeg', items, camera, jpeg_outputs, diagnostics, nodes, None,
                        breaks=Counter(), node_name=process.name)
    assert result['rejected'] == {'undecodable_compressed': 6} and result['out'] == 36
    assert {encoding for _, encoding, *_ in jpeg_outputs.of('jpeg')[0]} == {'bgr8'}
    assert process.stop() == 0, process.log()


def flush_bursts(base: float) -> List[Item]:
    """Return 20 blocks of 15 frames, each stamped earlier than the last (a looping bag)."""
    shaky = sequence(300, 34)
    return [item for block in range(20)
            for item in frames_of(shaky, base - block, range(15 * block, 15 * block + 15))]


def test_flush_bursts_with_default_transport(ros, listener, nodes, diagnostics):
    """Nineteen flushes of 11 frames at once: no image and no per-frame message is lost."""
    namespace = f'{nodes.namespace}/defaults'
    env = {key: value for key, value in nodes.env.items()
           if key != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
    process = nodes.start(namespace, env=env)
    nodes.others.append(process)
    burst_outputs = Outputs(listener, 'defaults/')
    camera = Camera(ros, nodes, burst_outputs, 'defaults/image_raw')
    result = check_case('flush_bursts', flush_bursts(1200.0), camera, burst_outputs,
                        diagnostics, nodes, None, breaks=Counter(stamp_backwards=19),
                        node_name=process.name)
    assert result['out'] == 300
    assert process.stop() == 0, process.log()


def test_stabilizer_restart_while_the_camera_keeps_going(camera, outputs, diagnostics, nodes,
                                                         rss):
    """SIGINT flushes what the node took; a new node takes every frame once it subscribed."""
    result = check_case('node_restart', node_restart(1100.0), camera, outputs, diagnostics,
                        nodes, None)
    assert result['taken_by_new_node'] >= 40 and result['frozen'] == {}


def mixed(base: float, restart: bool) -> List[Item]:
    """Return every fault in one stream (the node restart last), stamps moving on."""
    parts = (freeze_bursts, bursts, malformed, out_of_order, stall, resolution_and_encoding,
             drops, driver_restart, black_featureless_noise)
    items: List[Item] = []
    for part in parts:
        goods = [item for item in items if isinstance(item, Good)]
        start = (max(good.stamp for good in goods) if goods else base) + 1.0 / NOMINAL_FPS
        new = part(0.0)
        first = min(item.stamp for item in new if isinstance(item, Good))
        shifted = part(start - first)
        for item in [item for item in shifted if isinstance(item, Good)][:2]:
            item.truth = None  # it follows another part's last frame
        items += shifted
    if restart:
        items += [Stall()] + node_restart(base + 1000.0, barrier=True)[-1:]
    return items


def test_all_faults_mixed(camera, outputs, diagnostics, nodes, rss):
    """All faults in one stream, twice: nothing lost, the second run peaks no higher in RSS."""
    first = check_case('mixed_1', mixed(2000.0, False), camera, outputs, diagnostics, nodes,
                       rss)
    second = check_case('mixed_2', mixed(4000.0, True), camera, outputs, diagnostics, nodes,
                        rss)
    assert second['rss_peak_mib'] <= first['rss_peak_mib'] + RSS_ROUND_MARGIN_MIB
    assert second['taken_by_new_node'] >= 40


def test_raw_image_parsing_reads_what_rclpy_serializes():
    """The recorder's CDR reader gets the fields rclpy would deserialize."""
    from rclpy.serialization import serialize_message
    image = np.arange(7 * 5 * 3, dtype=np.uint8).reshape(5, 7, 3)
    for frame_id in ('', 'a', 'abcd', 'camera_frame'):
        msg = image_message(image, 12.000000345, 'rgb8', frame_id)
        assert parse_image(serialize_message(msg)) == (
            frame_id, 12_000_000_345, 'rgb8', 7, 5, digest(image.tobytes()))


def test_short_soak_in_ci_form():
    """
    stabilizer_soak, CI form: 320x240 bgr8 at 30 fps for 21 s, all out, RSS flat.

    Not 720p: a CI machine of this kind measured 8 ms for one 720p warpAffine (the reference
    figure is 3 ms) and, on a slow moment of its host, 28 ms a frame in the node at 640x480;
    there neither this package nor its previous release keeps up with 720p at 30 fps. The
    test asserts the behaviour (every frame out, memory flat) at a load such a machine
    carries; ``stabilizer_soak`` measures 720p and more.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()))
    run = subprocess.run(
        [sys.executable, '-m', 'stabilizer_ros.bench.soak', '--size', '320x240', '--fps', '30',
         '--minutes', '0.35', '--interval', '4'], env=env, capture_output=True, text=True,
        timeout=240)
    print(run.stdout[-3000:])
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert 'verdict: PASS' in run.stdout
    assert 'sustained cam0: 630 in, 630 out' in run.stdout
