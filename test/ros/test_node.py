"""The stabilizer node in this process, over real rclpy and Fast DDS."""

import time
from typing import Dict, List

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TransformStamped
import numpy as np
import pytest
from rcl_interfaces.msg import Log, SetParametersResult
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rostools import image_message, node_status, RosHarness, wait_until
from sensor_msgs.msg import Image
from stabilizer_ros.bench.processes import package_file
from stabilizer_ros.bridge import conversions
from stabilizer_ros.bridge.settings import all_specs, load_params_file, Settings
from stabilizer_ros.core import Motion, Stabilizer, StabilizerConfig
from stabilizer_ros.core.jitter import JitterEstimate
from stabilizer_ros.evaluation.synthetic import FreezeBurst, ShakySequence
from stabilizer_ros.ros.intake import JITTER_FRAMES
from stabilizer_ros.ros.node import StabilizerNode
import yaml

pytestmark = pytest.mark.ros
WIDTH, HEIGHT = 320, 240


@pytest.fixture
def harness():
    """Give each test its own context on a private domain."""
    ros = RosHarness()
    yield ros
    ros.close()


def start_node(harness: RosHarness, **parameters) -> StabilizerNode:
    """Create a stabilizer node in the harness with some parameters overridden."""
    overrides = [Parameter(name, value=value) for name, value in parameters.items()]
    return harness.add_node(StabilizerNode(context=harness.context, namespace=harness.namespace,
                                           parameter_overrides=overrides))


def connect(harness: RosHarness, node: StabilizerNode, topic: str = 'image_raw',
            msg_type=Image):
    """Publish on the input topic and wait until the node has subscribed."""
    return harness.subscribed_publisher(msg_type, topic)


def status_values(msg: DiagnosticArray) -> Dict[str, str]:
    """Return the key/values of a diagnostic array's first status."""
    return {pair.key: pair.value for pair in msg.status[0].values}


def stamps(messages: List) -> List[float]:
    """Return the header stamps of messages in seconds."""
    return [conversions.stamp_seconds(msg.header.stamp) for msg in messages]


@pytest.fixture(scope='module')
def sequence():
    """Give a short shaky sequence with one freeze burst ending in a jump."""
    return ShakySequence(WIDTH, HEIGHT, 48, seed=4,
                         bursts=[FreezeBurst(20, 4, Motion(tx=0.13 * WIDTH))])


@pytest.mark.slow
def test_stream_matches_core(harness, sequence):
    """
    Every frame comes out once, in order, stamped as its source, identical to the core.

    ``/diagnostics`` gives the estimated J of what came out, as an offline run reads it.
    """
    node = start_node(harness, flush_timeout=0.3)
    images = harness.record(Image, 'stabilized/image_raw')
    intentions = harness.record(TransformStamped, 'stabilizer/motion_intention')
    freezes = harness.record(DiagnosticArray, 'stabilizer/freeze')
    everyone = harness.record(DiagnosticArray, '/diagnostics')
    publisher = connect(harness, node)
    for image, stamp in sequence:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(images) == len(sequence) and len(freezes) == len(sequence)), \
        (len(images), len(freezes))
    assert stamps(images) == pytest.approx(list(sequence.stamps), abs=1e-9)
    assert stamps(intentions) == pytest.approx(list(sequence.stamps), abs=1e-9)
    stabilizer = Stabilizer(StabilizerConfig())
    expected = [out for image, stamp in sequence for out in stabilizer.push(image, stamp)]
    expected += stabilizer.flush()
    for msg, core in zip(images, expected):
        assert msg.encoding == 'bgr8' and msg.header.frame_id == 'camera'
        received = np.frombuffer(msg.data, np.uint8).reshape(HEIGHT, WIDTH, 3)
        assert np.array_equal(received, core.image)
    for msg, core in zip(intentions, expected):
        assert msg.transform.translation.x == pytest.approx(core.intention.tx)
        assert msg.transform.translation.z == pytest.approx(core.intention.scale)
    flagged = {int(status_values(msg)['index']): status_values(msg)['reason']
               for msg in freezes if status_values(msg)['frozen'] == 'true'}
    assert flagged == sequence.expected_freezes
    offline = JitterEstimate(JITTER_FRAMES)
    for frame in expected:
        offline.add_frame(frame)
    assert wait_until(lambda: node_status(everyone, node).get('frames_out') == str(len(sequence)))
    assert node_status(everyone, node)['jitter_estimate'] == f'{offline.recent:.3f}'
    assert 0.0 < offline.recent < 0.5


def test_output_is_window_after_frames_late(harness, sequence):
    """Output lags the input by intention.window_after frames until the stream stops."""
    node = start_node(harness, flush_timeout=30.0, **{'intention.window_after': 5})
    images = harness.record(Image, 'stabilized/image_raw')
    publisher = connect(harness, node)
    for count, (image, stamp) in enumerate(list(sequence)[:12], start=1):
        publisher.publish(image_message(image, stamp))
        expected = max(0, count - 5)
        assert wait_until(lambda: len(images) >= expected, timeout=10.0)
        assert not wait_until(lambda: len(images) > expected, timeout=0.1)
    assert node.close()
    assert wait_until(lambda: len(images) == 12)


def test_flush_after_silence(harness, sequence):
    """After flush_timeout without input the held frames come out."""
    node = start_node(harness, flush_timeout=0.5)
    images = harness.record(Image, 'stabilized/image_raw')
    publisher = connect(harness, node)
    for image, stamp in list(sequence)[:15]:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(images) == 15, timeout=10.0)


def test_parameter_change_applies_and_bad_value_is_refused(harness):
    """A valid change is taken; an invalid or inconsistent one is refused with its reason."""
    node = start_node(harness)
    assert node.set_parameters([Parameter('freeze.max_scale', value=1.1)])[0].successful
    assert node.get_parameter('freeze.max_scale').value == 1.1
    for name, value in (('freeze.max_scale', 0.9), ('freeze.min_inliers', 500),
                        ('intention.filter', 'median'), ('estimation.scale', 0.0)):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and result.reason
    assert 'freeze.min_inliers' in node.set_parameters(
        [Parameter('freeze.min_inliers', value=500)])[0].reason
    assert node.get_parameter('freeze.max_scale').value == 1.1
    assert node.get_parameter('freeze.min_inliers').value == 12
    assert not node.set_parameters([Parameter('input_compressed', value=True)])[0].successful


def test_change_refused_by_another_callback_is_not_applied(harness, sequence):
    """The node applies a change only once every on-set callback accepted it (post-set)."""
    node = start_node(harness, flush_timeout=0.3, **{'intention.window_after': 0})
    node.add_on_set_parameters_callback(lambda parameters: SetParametersResult(
        successful=not any(p.name == 'freeze.max_tx_ratio' for p in parameters),
        reason='refused by another callback'))
    result = node.set_parameters([Parameter('freeze.max_tx_ratio', value=0.001)])[0]
    assert not result.successful and result.reason == 'refused by another callback'
    freezes = harness.record(DiagnosticArray, 'stabilizer/freeze')
    publisher = connect(harness, node)
    for image, stamp in list(sequence)[:10]:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(freezes) == 10)
    assert 'translation_x' not in [status_values(msg)['reason'] for msg in freezes]
    assert node.get_parameter('freeze.max_tx_ratio').value == 0.1


def test_parameter_change_reaches_the_core(harness, sequence):
    """Tightening a freeze limit at run time flags the next frames."""
    node = start_node(harness, flush_timeout=0.3, **{'intention.window_after': 0})
    freezes = harness.record(DiagnosticArray, 'stabilizer/freeze')
    publisher = connect(harness, node)
    frames = list(sequence)[:20]
    for image, stamp in frames[:10]:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(freezes) == 10)
    node.set_parameters([Parameter('freeze.max_tx_ratio', value=0.001)])
    for image, stamp in frames[10:]:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(freezes) == 20)
    reasons = [status_values(msg)['reason'] for msg in freezes]
    assert 'translation_x' not in reasons[:10]
    assert reasons[10:].count('translation_x') >= 8


def _bad_messages(good: np.ndarray) -> Dict[str, Image]:
    """Return one malformed message per rejection reason."""
    def message(**fields) -> Image:
        msg = image_message(good, 100.0)
        for key, value in fields.items():
            setattr(msg, key, value)
        return msg

    data = bytes(message().data)
    return {
        'unsupported_encoding': message(encoding='32FC1'),
        'truncated_data': message(data=data[:len(data) // 2]),
        'oversized_data': message(data=data + bytes(10)),
        'bad_step': message(step=WIDTH),
        'zero_size': message(height=0, width=0, step=0, data=b''),
        'odd_width': message(encoding='yuv422', width=7, step=14, height=2, data=bytes(28)),
        'unusable_image': message(encoding='mono8', width=8, height=8, step=8,
                                  data=bytes(64)),
    }


@pytest.mark.slow
def test_bad_input_is_counted_and_good_frames_still_come_out(harness, sequence):
    """Each malformed message is rejected by reason; every good frame comes out."""
    node = start_node(harness, flush_timeout=0.3)
    images = harness.record(Image, 'stabilized/image_raw')
    everyone = harness.record(DiagnosticArray, '/diagnostics')
    publisher = connect(harness, node)
    frames = list(sequence)[:24]
    bad = _bad_messages(frames[0][0])
    for index, (image, stamp) in enumerate(frames):
        publisher.publish(image_message(image, stamp))
        if index % 3 == 0 and bad:
            publisher.publish(bad.pop(next(iter(bad))))
    assert not bad
    assert wait_until(lambda: len(images) == len(frames))
    assert stamps(images) == pytest.approx([stamp for _, stamp in frames], abs=1e-9)

    def reported() -> bool:
        values = node_status(everyone, node)
        return values.get('frames_rejected') == '7' and values['frames_out'] == str(len(frames))

    assert wait_until(reported, timeout=10.0)
    values = node_status(everyone, node)
    for reason in _bad_messages(frames[0][0]):
        assert values[f'rejected.{reason}'] == '1'
    assert values['frames_out'] == str(len(frames))


@pytest.mark.parametrize('encoding', ['mono8', 'mono16', 'rgb8', 'bgra8', 'yuv422', 'yuyv'])
def test_encodings_keep_their_type(harness, sequence, encoding):
    """Each supported encoding comes out in the same encoding and size."""
    node = start_node(harness, flush_timeout=0.3)
    images = harness.record(Image, 'stabilized/image_raw')
    publisher = connect(harness, node)
    for image, stamp in list(sequence)[:6]:
        publisher.publish(image_message(_as_encoding(image, encoding), stamp, encoding))
    assert wait_until(lambda: len(images) == 6)
    for msg in images:
        assert (msg.encoding, msg.width, msg.height) == (encoding, WIDTH, HEIGHT)
        assert len(msg.data) == msg.step * msg.height


def _as_encoding(bgr: np.ndarray, encoding: str) -> np.ndarray:
    grey = bgr.mean(axis=2)
    return {'mono8': grey.astype(np.uint8), 'mono16': (grey * 257).astype(np.uint16),
            'rgb8': bgr[:, :, ::-1].copy(),
            'bgra8': np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)])}.get(encoding, bgr)


def test_resolution_change_and_backwards_stamp_lose_nothing(harness, sequence):
    """A new size or a stamp going back restarts the pipeline; every frame still comes out."""
    node = start_node(harness, flush_timeout=0.3)
    images = harness.record(Image, 'stabilized/image_raw')
    publisher = connect(harness, node)
    frames = list(sequence)[:10]
    small = ShakySequence(160, 120, 10, seed=9)
    sent = []
    for image, stamp in frames + list(small) + frames[:5]:
        publisher.publish(image_message(image, stamp))
        sent.append(stamp)
    assert wait_until(lambda: len(images) == len(sent))
    assert stamps(images) == pytest.approx(sent, abs=1e-9)
    assert [msg.width for msg in images] == [WIDTH] * 10 + [160] * 10 + [WIDTH] * 5


def record_log(harness: RosHarness) -> List[Log]:
    """Keep every /rosout line, including those logged before the subscription matched."""
    lines: List[Log] = []
    harness.peer.create_subscription(
        Log, '/rosout', lines.append,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return lines


@pytest.mark.slow
def test_node_says_what_it_waits_for(harness):
    """With no camera the node logs and diagnoses the topic it waits for, then subscribes it."""
    lines = record_log(harness)
    diagnostics = harness.record(DiagnosticArray, '/diagnostics')
    start = time.monotonic()
    # Under sim time with no /clock yet, as when a bag is about to be played.
    node = start_node(harness, use_sim_time=True)
    topic = f'{harness.namespace}/image_raw'

    def said(text: str) -> List[str]:
        return [line.msg for line in list(lines)
                if line.name == node.get_logger().name and text in line.msg]

    def statuses() -> List[DiagnosticStatus]:
        return [msg.status[0] for msg in list(diagnostics)
                if msg.status[0].hardware_id == node.get_fully_qualified_name()]

    assert wait_until(lambda: said(f'waiting for a publisher on {topic} (Image); will '
                                   'subscribe matching its reliability'))
    assert wait_until(lambda: statuses())
    waiting = statuses()[0]
    assert waiting.message == f'waiting for input on {topic}'
    assert waiting.level == DiagnosticStatus.WARN
    assert {pair.key: pair.value for pair in waiting.values}['input_topic'] == topic
    assert node.get_subscriptions_info_by_topic(topic) == []

    connect(harness, node)
    assert wait_until(lambda: said(f'subscribed {topic} (reliable, matching its publishers)'))
    seen = len(statuses())
    assert wait_until(lambda: len(statuses()) > seen)
    assert statuses()[-1].message == 'ok' and statuses()[-1].level == DiagnosticStatus.OK
    # Once at start-up and every 5 s, not at every 0.2 s check.
    assert 1 <= len(said('waiting for a publisher')) <= 1 + (time.monotonic() - start) / 5


def test_params_file_holds_every_parameter_with_its_default(harness):
    """config/stabilizer.yaml lists exactly the declared parameters, at their defaults."""
    path = package_file('config', 'stabilizer.yaml')
    tree = yaml.safe_load(path.read_text())['stabilizer']['ros__parameters']

    def flatten(prefix: str, values: dict) -> Dict[str, object]:
        flat = {}
        for key, value in values.items():
            name = f'{prefix}{key}'
            flat.update(flatten(name + '.', value) if isinstance(value, dict)
                        else {name: value})
        return flat

    node = start_node(harness)
    declared = {name: node.get_parameter(name).value for name in all_specs()}
    assert flatten('', tree) == declared
    assert load_params_file(path) == Settings()
