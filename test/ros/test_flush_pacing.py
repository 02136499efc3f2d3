"""
Flushed frames reach a standard subscriber, over real rclpy and Fast DDS.

A flush hands the node ``intention.window_after`` (11) frames at once, one more than the depth
of 10 that ``ros2 bag record`` and most nodes subscribe with; the node paces them out at the
stream's frame period, so such a subscriber loses none of them.
"""

import time
from typing import List

import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rostools import image_message, RosHarness, wait_until
from sensor_msgs.msg import Image
from stabilizer_ros.bridge import conversions
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.ros.node import StabilizerNode

pytestmark = pytest.mark.ros
WIDTH, HEIGHT = 320, 240
BURSTS, FRAMES, FPS = 20, 15, 100.0
FLUSH_TIMEOUT = 0.3


@pytest.fixture
def harness():
    """Give the test its own context on a private domain."""
    ros = RosHarness()
    yield ros
    ros.close()


def depth_10_subscriber(harness: RosHarness) -> List[float]:
    """Subscribe ``image_stabilized`` as ``ros2 bag record`` does; return the stamps received."""
    stamps: List[float] = []
    harness.peer.create_subscription(
        Image, 'image_stabilized',
        lambda msg: stamps.append(conversions.stamp_seconds(msg.header.stamp)),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    return stamps


def play(publisher, frames: list) -> None:
    """Publish ``(image, stamp)`` pairs at FPS, as a camera would."""
    messages = [image_message(image, stamp) for image, stamp in frames]
    start = time.monotonic()
    for index, msg in enumerate(messages):
        time.sleep(max(start + index / FPS - time.monotonic(), 0.0))
        publisher.publish(msg)


@pytest.mark.slow
def test_a_depth_10_subscriber_gets_every_flushed_frame(harness):
    """Twenty bursts, each flushed by a silence longer than flush_timeout: all 300 arrive."""
    node = harness.add_node(StabilizerNode(
        context=harness.context, namespace=harness.namespace,
        parameter_overrides=[Parameter('flush_timeout', value=FLUSH_TIMEOUT)]))
    received = depth_10_subscriber(harness)
    publisher = harness.publisher(Image, 'image_raw')
    assert wait_until(lambda: publisher.get_subscription_count() > 0
                      and node.count_subscribers('image_stabilized') > 0)
    frames = list(ShakySequence(WIDTH, HEIGHT, BURSTS * FRAMES, fps=FPS, seed=13))
    for burst in range(BURSTS):
        play(publisher, frames[burst * FRAMES:(burst + 1) * FRAMES])
        # The silence: the node flushes after FLUSH_TIMEOUT; go on once all is out (or lost).
        wait_until(lambda: len(received) >= (burst + 1) * FRAMES, timeout=2.0)
    assert received == pytest.approx([stamp for _, stamp in frames], abs=1e-9), \
        f'{len(received)} of {len(frames)} received'
