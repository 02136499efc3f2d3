"""
Harness of the fault tests: what a case plays, the camera, the recorders and the checks.

A case is a list of items (:class:`Good` frames, :class:`Bad` messages, a :class:`Stall`, a
:class:`DriverRestart` or a :class:`NodeRestart`). The :class:`Camera` plays it into a
stabilizer_node process (:class:`Nodes`) over real Fast DDS; :class:`Outputs`,
:class:`Diagnostics` and :class:`RssSampler` record what the node does; :func:`check_case`
plays a case and checks all of it against the core run over the same input.
"""

from collections import Counter
from dataclasses import dataclass
import hashlib
import os
import struct
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import cv2
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rostools import image_message, private_domain_id, RosHarness, set_stamp, wait_until
from sensor_msgs.msg import CompressedImage, Image
from stabilizer_ros.bench.processes import NodeProcess
from stabilizer_ros.bridge import conversions
from stabilizer_ros.bridge.settings import Settings
from stabilizer_ros.core import Stabilizer
from stabilizer_ros.core.estimation import EstimateStatus

NOMINAL_FPS = 60.0
# How long the frames queued may take to come out during a gap in the input: on a slow
# moment of a shared CI host the node drains its backlog at a few frames a second.
DRAIN_SECONDS = 60.0
BURST_FACTOR = 10.0
FLUSH_TIMEOUT = 0.5
# Good frames the camera lets be in flight (sent, not yet out) before a steady frame waits. The
# node (at its defaults) holds window_after and queues queue_size: with at most this many out
# before a burst of LONGEST_BURST, a node slower than the camera on a loaded machine still drops
# none. A node that keeps up never makes the camera wait.
LONGEST_BURST = 30  # frames, the longest burst a scenario sends (fault_scenarios.bursts)
_DEFAULTS = Settings()
IN_FLIGHT = (_DEFAULTS.node.queue_size + _DEFAULTS.core.intention.window_after
             - LONGEST_BURST - 2)
ROOM_SECONDS = 2.0  # the longest a frame waits for room (frames lost to a node restart never come)
STALL_SECONDS = 4 * FLUSH_TIMEOUT
DRIVER_AWAY_SECONDS = 2 * FLUSH_TIMEOUT
FROZEN = '<frozen>'  # a truth: frozen, whatever the reason
KEPT = 'none'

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
            listener.node.create_subscription(Image, prefix + 'stabilized/image_raw', self._image,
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


# -- the node processes and the camera --------------------------------------------------------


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
        self._good_sent = 0
        self._never_out = 0  # good frames given up on (lost to a node restart)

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
        self._good_sent = self._never_out = 0
        for entry in built:
            if isinstance(entry, Sent):
                self._publish(entry, frame_id)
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

    def _publish(self, entry: Sent, frame_id: Optional[str]) -> None:
        """Publish at the nominal pace; with ``frame_id``, a steady frame waits for room."""
        good = isinstance(entry.item, Good)
        burst = good and entry.item.burst
        if frame_id is not None and good:
            if not burst:
                self._wait_room(frame_id)
            self._good_sent += 1
        self._next += 1.0 / (NOMINAL_FPS * (BURST_FACTOR if burst else 1.0))
        now = time.monotonic()
        if self._next < now - 0.1:
            self._next = now  # fell behind (a slow moment): do not catch up in a burst
        time.sleep(max(0.0, self._next - now))
        self.publisher.publish(entry.msg)
        entry.time = time.monotonic()

    def _wait_room(self, frame_id: str) -> None:
        """Hold a steady frame while more than IN_FLIGHT good frames have not come out."""
        def in_flight() -> int:
            return self._good_sent - self._never_out - self._outputs.count(frame_id)[0]

        if in_flight() <= IN_FLIGHT:
            return
        if not wait_until(lambda: in_flight() <= IN_FLIGHT, ROOM_SECONDS):
            self._never_out += in_flight() - IN_FLIGHT
        self._next = time.monotonic()  # go on at the nominal pace, not in a burst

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
            self._publish(entry, None)  # at the camera's pace: the node is going away
            # Only the new node's frames surely come out.
            self._good_sent += phase == 'restarted' and isinstance(item, Good)
            sent.append(entry)
        thread.join(timeout=30.0)
        assert restarted == restart.tail, 'the new node never subscribed'
        self.restart_started = state['started']
        return sent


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
            if frame.estimate.status == EstimateStatus.FIRST_FRAME:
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
