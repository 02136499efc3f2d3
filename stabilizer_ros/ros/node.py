"""
The ``stabilizer`` node: a thin ROS 2 adapter over :class:`stabilizer_ros.core.Stabilizer`.

The subscription callback only queues messages; one worker thread decodes, stabilizes and
publishes, so the executor stays free for parameter services and timers however slow a frame
is. The queue is bounded: when processing falls behind, the oldest waiting frame is dropped and
counted.
"""

import array
import threading
import time
from typing import Any, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, Imu

from .intake import Intake, RateLimitedLog
from .parameters import descriptor
from ..bridge import conversions
from ..bridge.camera_info import CameraInfoBuffer, sibling_camera_info
from ..bridge.compression import compressed_message, CompressionError, TRANSPORT
from ..bridge.messages import frame_messages, IMAGE_TOPIC, MessageClasses, MOTION_TOPICS
from ..bridge.pacing import Pacer
from ..bridge.settings import all_specs, NODE_NAME, Settings
from ..bridge.stream import ImageStream, StreamFrame
from ..core import Stabilizer
from ..core.estimation import check_available
from ..core.frame import StepSource

_WAITING_INTERVAL = 5.0  # seconds between the lines saying what input the node waits for
_ACK_TIMEOUT = 3.0  # seconds to wait for subscribers to acknowledge the last frames
_IMU_DEPTH = 1000  # gyro samples the reader holds between two frames: 2.5 s at 400 Hz
_SMALL_DEPTH = 1000  # history of the per-frame motion and freeze topics: 3 s at 300 fps
_JOIN_TIMEOUT = 30.0  # seconds for the worker to finish the queue at shutdown
_PACING_BOUND = 2.0  # seconds the paced frames may take to leave at shutdown
# Parameters rclpy and the middleware declare or read themselves.
_ROS_OWN_NAMES = {'use_sim_time', 'start_type_description_service'}
_ROS_OWN_PREFIXES = ('qos_overrides.',)


def _image_data(data: np.ndarray) -> array.array:
    buffer = array.array('B')
    buffer.frombytes(data)
    return buffer


def _size(image: np.ndarray) -> Tuple[int, int]:
    return image.shape[1], image.shape[0]


RCLPY_CLASSES = MessageClasses(
    image=Image, transform_stamped=TransformStamped, transform=Transform, vector3=Vector3,
    quaternion=Quaternion, diagnostic_array=DiagnosticArray,
    diagnostic_status=DiagnosticStatus, key_value=KeyValue, camera_info=CameraInfo,
    image_data=_image_data)


class StabilizerNode(Node):
    """Subscribe ``image_raw`` and ``camera_info``; publish the stabilized camera and motions."""

    def __init__(self, **kwargs: Any) -> None:
        """
        Declare the parameters, create the publishers and start the worker.

        :param kwargs: passed to :class:`rclpy.node.Node` (``parameter_overrides``, ...)
        """
        super().__init__(NODE_NAME, **kwargs)
        self._specs = all_specs()
        self._settings = self._declare_parameters()
        self._accepted = self._settings
        self._stabilizer = Stabilizer(self._settings.core)
        self._stream = ImageStream(self._stabilizer, self._settings.node.input_compressed,
                                   self._settings.node.max_image_pixels)
        self._intake = Intake(self._settings.node.queue_size)
        self._log = RateLimitedLog(self.get_logger())
        self._warn_unknown_overrides()
        self._create_publishers()
        compressed = self._settings.node.input_compressed
        self._input_name = 'image_raw/compressed' if compressed else 'image_raw'
        self._input_type = CompressedImage if compressed else Image
        self._input_topic = self.resolve_topic_name(self._input_name)
        self._input = None
        self._cameras = CameraInfoBuffer()  # under the intake's lock
        self._camera_info_topic = sibling_camera_info(self._input_topic)
        # Best effort reads a reliable or a best-effort publisher; a lost calibration is no loss.
        self._camera_info_sub = self.create_subscription(
            CameraInfo, self._camera_info_topic, self._on_camera_info,
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.BEST_EFFORT))
        self._imu_topic = self.resolve_topic_name('imu')
        self._imu_node, self._imu_subscription = self._start_imu_reader()
        self._waiting_logged: Optional[float] = None
        # Steady timers: with use_sim_time and no /clock yet, ROS-time timers would never fire.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._connect_timer = self.create_timer(0.2, self._connect_input, clock=steady)
        self._diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._accept_parameters)
        self._pacer: Pacer[StreamFrame] = Pacer()  # the worker's alone
        self._worker = threading.Thread(target=self._work, name='stabilizer', daemon=True)
        self._worker.start()
        self._connect_input()

    # -- set-up ---------------------------------------------------------------------------

    def _declare_parameters(self) -> Settings:
        for name, spec in self._specs.items():
            self.declare_parameter(name, spec.default, descriptor(spec))
        values = {name: self.get_parameter(name).value for name in self._specs}
        return Settings().with_values(values)

    def _warn_unknown_overrides(self) -> None:
        """Name every override (``-p``, ``--params-file``) that is not one of our parameters."""
        # rclpy keeps the overrides it was given, and ignores those never declared.
        overrides = getattr(self, '_parameter_overrides', {})
        unknown = sorted(name for name in overrides
                         if name not in self._specs and not name.startswith(_ROS_OWN_PREFIXES)
                         and name not in _ROS_OWN_NAMES)
        for name in unknown:
            self.get_logger().warning(
                f'ignored parameter {name!r}: {NODE_NAME} has no such parameter (a typo? see '
                'config/stabilizer.yaml for every name)')

    def _create_publishers(self) -> None:
        window = self._settings.core.intention
        depth = max(10, window.window_after + self._settings.node.queue_size + 2)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=ReliabilityPolicy.RELIABLE)
        # The small per-frame messages keep a deep history: one lost on the way (with Fast DDS
        # defaults, when a burst of images overruns the 512 KB shared-memory segment) is sent
        # again at the next heartbeat, up to 3 s later, which a shallow history no longer holds.
        small = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(depth, _SMALL_DEPTH),
                           reliability=ReliabilityPolicy.RELIABLE)
        overrides = QoSOverridingOptions.with_default_policies()
        self._image_pub = self.create_publisher(Image, IMAGE_TOPIC, qos,
                                                qos_overriding_options=overrides)
        # image_transport's sibling of the image topic as remapped, as a CameraPublisher names it.
        self._camera_info_pub = self.create_publisher(
            CameraInfo, sibling_camera_info(self.resolve_topic_name(IMAGE_TOPIC)), qos,
            qos_overriding_options=overrides)
        self._motion_pubs = {
            name: self.create_publisher(TransformStamped, '~/' + name, small,
                                        qos_overriding_options=overrides)
            for name in MOTION_TOPICS}
        self._freeze_pub = self.create_publisher(DiagnosticArray, '~/freeze', small,
                                                 qos_overriding_options=overrides)
        self._compressed_pub = self._create_compressed_publisher(qos, overrides)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def _create_compressed_publisher(self, qos: QoSProfile,
                                     overrides: QoSOverridingOptions) -> Any:
        """Publish the image_transport sibling, which a remap of the image topic moves too."""
        topic = f'{self.resolve_topic_name(IMAGE_TOPIC)}/{TRANSPORT}'
        return self.create_publisher(CompressedImage, topic, qos,
                                     qos_overriding_options=overrides)

    def _connect_input(self) -> None:
        """Subscribe once a publisher is seen, with its reliability (as image_pipeline does)."""
        if self._input is not None:
            return
        publishers = self.get_publishers_info_by_topic(self._input_topic)
        if not publishers:
            self._log_waiting()
            return
        reliable = all(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                       for info in publishers)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._settings.node.queue_size,
                         reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        self._input = self.create_subscription(
            self._input_type, self._input_name, self._on_image, qos,
            qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self._connect_timer.cancel()
        self.get_logger().info(
            f'subscribed {self._input_topic} '
            f'({"reliable" if reliable else "best effort"}, matching its publishers)')

    def _log_waiting(self) -> None:
        """Name the topic waited for: at start-up, then every few seconds until it is published."""
        now = time.monotonic()
        if self._waiting_logged is not None and now - self._waiting_logged < _WAITING_INTERVAL:
            return
        self._waiting_logged = now
        self.get_logger().info(
            f'waiting for a publisher on {self._input_topic} ({self._input_type.__name__}); '
            'will subscribe matching its reliability')

    # -- parameters -----------------------------------------------------------------------

    def _check_parameters(self, parameters: List[Any]) -> SetParametersResult:
        """Validate a change, without applying it: a later callback may still refuse it."""
        try:
            self._changed_settings(parameters)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _accept_parameters(self, parameters: List[Any]) -> None:
        """Hand a change that every callback accepted to the worker, for its next frame."""
        settings = self._changed_settings(parameters)
        if settings is not self._accepted:
            self._accepted = settings
            self._intake.offer_settings(settings)

    def _changed_settings(self, parameters: List[Any]) -> Settings:
        changes = {p.name: p.value for p in parameters if p.name in self._specs}
        if not changes:
            return self._accepted
        settings = self._accepted.with_values(changes)
        check_available(settings.core.estimation)
        return settings

    # -- input ----------------------------------------------------------------------------

    def _on_camera_info(self, msg: Any) -> None:
        with self._intake.lock:
            self._cameras.add(msg)

    def _start_imu_reader(self) -> Tuple[Node, Any]:
        """
        Subscribe the gyro on a node of its own that no executor spins.

        The worker takes the samples straight from the subscription before each frame. An
        executor turn per sample (rclpy's executor takes one message per subscription per turn)
        costs more than half a millisecond of Python, and at 400 Hz in a thread of its own it
        kept the interpreter lock from the worker: a 320x240 frame took 25 instead of 9 ms.
        The reader subscribes the topic as this node resolves it (its remaps), and ignores the
        command line's arguments, so it cannot be renamed onto this node.
        """
        reader = Node(f'{self.get_name()}_imu', namespace=self.get_namespace(),
                      context=self.context, use_global_arguments=False,
                      start_parameter_services=False, enable_rosout=False)
        subscription = reader.create_subscription(
            Imu, self._imu_topic, _never_called,
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_IMU_DEPTH,
                       reliability=ReliabilityPolicy.BEST_EFFORT))
        return reader, subscription

    def _take_imu(self) -> List[bytes]:
        """Take every gyro sample the reader holds, oldest first, serialized."""
        samples: List[bytes] = []
        handle = self._imu_subscription.handle
        try:
            with handle:
                while len(samples) < _IMU_DEPTH:
                    taken = handle.take_message(Imu, True)  # raw: only 2 fields read
                    if taken is None:
                        break
                    samples.append(taken[0])
        except _rclpy.InvalidHandle:
            pass  # the node is being destroyed
        return samples

    def _on_image(self, msg: Any) -> None:
        if self._intake.put(msg):
            self._log.warning('dropped', 'processing is behind: dropped the oldest waiting '
                              'frame')

    # -- worker ---------------------------------------------------------------------------

    def _work(self) -> None:
        flush_at = time.monotonic() + self._settings.node.flush_timeout
        while True:
            msg, stopping = self._intake.take(self._wait(flush_at))
            if stopping:
                break
            silent = msg is None and time.monotonic() >= flush_at
            try:
                self._step(msg, silent)
            except Exception as error:  # noqa: B902, the worker must outlive any one frame
                self._count_rejected(conversions.RejectReason.INTERNAL_ERROR,
                                     f'{type(error).__name__}: {error}')
            if msg is not None or silent:
                flush_at = time.monotonic() + self._settings.node.flush_timeout
        self._hand_over_imu()
        self._pacer.add(self._apply_settings() + self._stream.flush(), time.monotonic(),
                        own_slot=False)
        self._finish_publishing()

    def _wait(self, flush_at: float) -> float:
        """Return the seconds until the next paced frame or, if sooner, the silence flush."""
        now = time.monotonic()
        paced = self._pacer.wait(now)
        until_flush = flush_at - now
        return max(until_flush if paced is None else min(paced, until_flush), 0.0)

    def _step(self, msg: Optional[Any], silent: bool) -> None:
        """Process a message, or flush after a silence, or publish the paced frames now due."""
        if msg is not None:
            self._pacer.took_in(time.monotonic())
            self._process(msg)
        else:
            if silent:
                self._hand_over_imu()  # the samples up to the last frames' stamps, as offline
            self._publish_frames(self._stream.flush() if silent else [], own_slot=False)

    def _count_rejected(self, reason: str, detail: str) -> None:
        with self._intake.lock:
            self._intake.rejected[reason] += 1
        self._log.warning(reason, f'rejected a frame ({reason}): {detail}')

    def _apply_settings(self) -> List[StreamFrame]:
        settings = self._intake.take_settings()
        if settings is None:
            return []
        flushed = self._stream.outputs(self._stabilizer.configure(settings.core))
        self._stream.max_pixels = settings.node.max_image_pixels
        self._settings = settings
        return flushed

    def _process(self, msg: Any) -> None:
        start = time.perf_counter()
        outputs = self._apply_settings()
        self._hand_over_imu()
        with self._intake.lock:
            camera = self._cameras.latest()
        try:
            outputs += self._stream.push(msg, camera=camera)
        except conversions.BadImage as error:
            self._count_rejected(error.reason, str(error))
        self._publish_frames(outputs)
        with self._intake.lock:
            self._intake.processing.append(time.perf_counter() - start)
            self._intake.segment_breaks = dict(self._stabilizer.segment_breaks)
            self._intake.gyro_fusion = self._stabilizer.gyro_fusion
        self._report_gyro_sync()

    def _report_gyro_sync(self) -> None:
        """Keep the gyro's offset and mount figures for the diagnostics; warn of a wrong mount."""
        sync = self._stabilizer.gyro_sync
        with self._intake.lock:
            wrong = sync.wrong_mounts > self._intake.gyro_sync.wrong_mounts
            self._intake.gyro_sync = sync
        if wrong:
            axes = np.array2string(sync.fitted_camera_from_imu, precision=2, separator=', ')
            self._log.warning('imu_mount', f'the gyro matches vision only under another mount '
                              f'({sync.mount_error:.0f} deg from imu.camera_roll/pitch/yaw): '
                              f'check them; camera_from_imu fitted to the data: {axes}')

    def _hand_over_imu(self) -> None:
        """Give the core the gyro samples that came since the last frame, in arrival order."""
        samples = self._take_imu()
        refused = sum(not self._add_imu(sample) for sample in samples)
        with self._intake.lock:
            self._intake.imu_in += len(samples)
            self._intake.imu_refused += refused
        if refused:
            self._log.warning('imu', f'refused {refused} gyro sample(s): not finite, not '
                              'after the last one (out of order or repeated stamps), or not '
                              'CDR')

    def _add_imu(self, raw: bytes) -> bool:
        try:
            return self._stream.add_imu(raw)
        except ValueError:
            return False

    # -- output ---------------------------------------------------------------------------

    def _publish_frames(self, frames: List[StreamFrame], own_slot: bool = True) -> None:
        """
        Queue frames behind those still waiting, and publish the ones whose turn has come.

        :param frames: output frames, oldest first
        :param own_slot: whether an input's push gave them (its one out may leave at once)
        """
        now = time.monotonic()
        self._pacer.add(frames, now, own_slot)
        for item in self._pacer.release(now):
            self._publish_frame(item)

    def _finish_publishing(self) -> None:
        """Publish every frame still waiting, paced, the last within ``_PACING_BOUND`` s."""
        deadline = time.monotonic() + _PACING_BOUND
        while len(self._pacer):
            now = time.monotonic()
            period = min(self._pacer.period(), max(deadline - now, 0.0) / len(self._pacer))
            for item in self._pacer.release(now, period):
                self._publish_frame(item)
            time.sleep(self._pacer.wait(time.monotonic()) or 0.0)

    def _publish_frame(self, item: StreamFrame) -> None:
        with self._intake.lock:
            self._intake.frames_out += 1
            self._intake.frozen = item.frozen_total
            self._intake.frames_gyro += item.frame.step_source == StepSource.GYRO
            self._intake.jitter.add_frame(item.frame)
            mismatched = self._cameras.mismatched
            camera = self._cameras.for_frame(item.frame.stamp, *_size(item.frame.image))
            if self._cameras.mismatched > mismatched:
                self._log.warning('camera_info', self._cameras.problem)
        messages = frame_messages(item.frame, item.header, item.encoding, RCLPY_CLASSES,
                                  self.get_name(), item.frozen_run, item.frozen_total, camera)
        self._image_pub.publish(messages['image'])
        if camera is not None:
            self._camera_info_pub.publish(messages['camera_info'])
        self._publish_compressed(item)
        for topic in MOTION_TOPICS:
            self._motion_pubs[topic].publish(messages[topic])
        self._freeze_pub.publish(messages['freeze'])

    def _publish_compressed(self, item: StreamFrame) -> None:
        """Encode and publish the compressed image, only while someone subscribes to it."""
        if not self._compressed_pub.get_subscription_count():
            return
        try:
            msg = compressed_message(item.frame.image, item.encoding, item.header,
                                     self._settings.node, CompressedImage, _image_data)
        except CompressionError as error:
            with self._intake.lock:
                self._intake.compression_failed += 1
            self._log.warning('compression', f'published a frame without its compressed '
                              f'image: {error}')
            return
        self._compressed_pub.publish(msg)
        with self._intake.lock:
            self._intake.compressed += 1

    def _publish_diagnostics(self) -> None:
        values, problems = self._intake.report()
        values['input_topic'] = self._input_topic
        values['camera_info_topic'] = self._camera_info_topic
        with self._intake.lock:
            values['camera_info_mismatched'] = str(self._cameras.mismatched)
        waiting = self._input is None
        message = ('frames dropped or rejected' if problems
                   else f'waiting for input on {self._input_topic}' if waiting else 'ok')
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if problems or waiting else DiagnosticStatus.OK,
            name=f'{self.get_name()}: stabilizer', hardware_id=self.get_fully_qualified_name(),
            message=message, values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(msg)

    # -- shutdown -------------------------------------------------------------------------

    def destroy_node(self) -> None:
        """Destroy the gyro reader, then the node."""
        self._imu_node.destroy_node()
        super().destroy_node()

    def close(self, timeout: float = _ACK_TIMEOUT) -> bool:
        """
        Process what is queued, flush the held frames, and wait for them to be acknowledged.

        The flushed frames leave at the stream's pace, all within ``_PACING_BOUND`` seconds,
        before the wait for acknowledgements starts.

        :param timeout: seconds to wait for the subscribers' acknowledgements
        :return: True when every reliable subscriber acknowledged everything
        """
        self._intake.stop()
        self._worker.join(_JOIN_TIMEOUT)
        if self._worker.is_alive():
            self.get_logger().error(f'the worker did not finish within {_JOIN_TIMEOUT:.0f} s; '
                                    'frames it still held are lost')
        acked = [publisher.wait_for_all_acked(Duration(seconds=timeout))
                 for publisher in [self._image_pub, self._camera_info_pub, self._freeze_pub,
                                   self._compressed_pub,
                                   *self._motion_pubs.values()]]
        return all(acked)


def _never_called(msg: Any) -> None:
    """Stand in for the gyro subscription's callback: no executor spins its node."""
