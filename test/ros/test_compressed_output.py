"""The node's compressed output, stabilized/image_raw/compressed, over real rclpy and Fast DDS."""

from typing import List

import cv2
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rostools import image_message, node_status, RosHarness, wait_until
from sensor_msgs.msg import CompressedImage, Image
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.ros.node import StabilizerNode

pytestmark = pytest.mark.ros
WIDTH, HEIGHT, FRAMES = 320, 240, 20
COMPRESSED_TOPIC = 'stabilized/image_raw/compressed'
JPEG_PSNR = 30.0  # the bound test/bridge/test_compression.py justifies for quality 95


@pytest.fixture
def harness():
    """Give each test its own context on a private domain."""
    ros = RosHarness()
    yield ros
    ros.close()


@pytest.fixture(scope='module')
def frames():
    """Give a short shaky sequence."""
    return list(ShakySequence(WIDTH, HEIGHT, FRAMES, seed=5))


def start_node(harness: RosHarness, cli_args: List[str] = (), **parameters) -> StabilizerNode:
    """Create a stabilizer node in the harness with some parameters overridden."""
    overrides = [Parameter(name, value=value) for name, value in parameters.items()]
    return harness.add_node(StabilizerNode(
        context=harness.context, namespace=harness.namespace, parameter_overrides=overrides,
        cli_args=['--ros-args', *cli_args] if cli_args else None))


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Return the PSNR of two 8-bit images, in dB."""
    error = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float('inf') if error == 0 else 10.0 * np.log10(255.0 ** 2 / error)


@pytest.mark.parametrize('codec', ['jpeg', 'png'])
def test_compressed_output_decodes_to_the_stabilized_image(harness, frames, codec):
    """Frame for frame, the compressed image is the raw one: PNG exactly, JPEG within PSNR."""
    diagnostics = harness.record(DiagnosticArray, '/diagnostics')
    node = start_node(harness, flush_timeout=0.3)
    if codec == 'png':  # set at run time, before the first frame
        assert node.set_parameters([Parameter('compressed_format', value='png')])[0].successful
    images = harness.record(Image, 'stabilized/image_raw')
    compressed = harness.record(CompressedImage, COMPRESSED_TOPIC)
    topic = f'{harness.namespace}/{COMPRESSED_TOPIC}'
    assert wait_until(lambda: node.count_subscribers(topic) == 1)
    publisher = harness.subscribed_publisher(Image, 'image_raw')
    for image, stamp in frames:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(images) == FRAMES and len(compressed) == FRAMES), \
        (len(images), len(compressed))
    raws = [np.frombuffer(msg.data, np.uint8).reshape(HEIGHT, WIDTH, 3) for msg in images]
    for index, (msg, raw) in enumerate(zip(compressed, images)):
        assert msg.header == raw.header
        assert msg.format == f'bgr8; {codec} compressed bgr8'
        decoded = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if codec == 'png':
            assert np.array_equal(decoded, raws[index])
        else:
            own = psnr(decoded, raws[index])
            # Closer to its own frame than to any that looks different (a held freeze makes
            # near copies).
            assert own >= JPEG_PSNR and all(own > psnr(decoded, each) for each in raws
                                            if psnr(raws[index], each) < 40.0)
    assert wait_until(lambda: node_status(diagnostics, node).get(
        'frames_compressed') == str(FRAMES), timeout=5.0)
    assert node_status(diagnostics, node)['compression_failed'] == '0'


def test_nothing_is_encoded_without_a_subscriber(harness, frames):
    """With no subscriber on the compressed topic, every raw frame goes out and none is encoded."""
    diagnostics = harness.record(DiagnosticArray, '/diagnostics')
    node = start_node(harness, flush_timeout=0.3)
    images = harness.record(Image, 'stabilized/image_raw')
    topic = f'{harness.namespace}/{COMPRESSED_TOPIC}'
    assert wait_until(lambda: harness.peer.count_publishers(topic) == 1)
    publisher = harness.subscribed_publisher(Image, 'image_raw')
    for image, stamp in frames:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(images) == FRAMES)

    def reported() -> bool:
        return node_status(diagnostics, node).get('frames_out') == str(FRAMES)

    assert wait_until(reported, timeout=5.0)
    assert node_status(diagnostics, node)['frames_compressed'] == '0'


def test_compressed_parameters_are_checked(harness):
    """Out-of-range or unknown values are refused with the reason; a valid one is taken."""
    node = start_node(harness, compressed_jpeg_quality=80)
    assert node.get_parameter('compressed_jpeg_quality').value == 80
    for name, value in (('compressed_png_level', 10), ('compressed_png_level', -1),
                        ('compressed_jpeg_quality', 0), ('compressed_format', 'tiff')):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason, (name, result.reason)
    reason = node.set_parameters([Parameter('compressed_png_level', value=10)])[0].reason
    assert 'Max: 9' in reason  # rclpy checks the descriptor's range first
    assert node.get_parameter('compressed_png_level').value == 3
    assert node.set_parameters([Parameter('compressed_png_level', value=9)])[0].successful
    assert node.get_parameter('compressed_png_level').value == 9


def test_remapping_the_image_topic_moves_its_compressed_sibling(harness):
    """The compressed topic is <resolved image topic>/compressed, as image_transport names it."""
    start_node(harness, cli_args=['-r', 'stabilized/image_raw:=moved/image'])
    moved = f'{harness.namespace}/moved/image'
    assert wait_until(lambda: harness.peer.count_publishers(f'{moved}/compressed') == 1)
    assert harness.peer.count_publishers(moved) == 1
    assert harness.peer.count_publishers(f'{harness.namespace}/{COMPRESSED_TOPIC}') == 0
