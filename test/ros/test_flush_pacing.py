"""
Flushed frames reach a standard subscriber, over real rclpy and Fast DDS.

A flush hands the node ``intention.window_after`` (11) frames at once, one more than the depth
of 10 that ``ros2 bag record`` and most nodes subscribe with; the node paces them out at the
stream's frame period, so such a subscriber loses none of them.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any, List, Tuple

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rostools import image_message, private_domain_id, RosHarness, wait_until
from sensor_msgs.msg import Image
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.ros.node import StabilizerNode

pytestmark = pytest.mark.ros
WIDTH, HEIGHT = 320, 240
BURSTS, FRAMES, FPS = 20, 15, 60.0  # FPS: the fault harness's camera rate
FLUSH_TIMEOUT = 0.3
WINDOW_AFTER = 12  # the window the second test changes to: a flush while streaming
# Room for every frame a test sends: on a loaded machine the node in this process may process
# slower than the camera's 60 fps, and an input frame dropped for that is not a flush's loss.
QUEUE_SIZE = 8 * FRAMES


@pytest.fixture
def harness():
    """Give the test its own context on the private domain the subscriber's process joins."""
    ros = RosHarness(private_domain_id())
    yield ros
    ros.close()


@pytest.fixture
def depth_10_subscriber(harness: RosHarness):
    """
    Subscribe ``stabilized/image_raw`` as ``ros2 bag record`` does; give the stamps received.

    The subscriber is a process of its own, as the recorder is: in this one it would share the
    interpreter with the node under test, and wait for it.
    """
    stamps: List[float] = []
    env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()))
    recorder = subprocess.Popen(
        [sys.executable, str(Path(__file__).parents[1] / 'keep_last_recorder.py'),
         f'{harness.namespace}/stabilized/image_raw', '10'],
        env=env, stdout=subprocess.PIPE, text=True)
    assert recorder.stdout.readline().strip() == 'ready'

    def read() -> None:
        stamps.extend(float(line) for line in recorder.stdout)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    yield stamps
    recorder.send_signal(signal.SIGINT)
    recorder.wait(timeout=20.0)
    reader.join(timeout=5.0)


def play(publisher: Any, frames: List[Tuple[np.ndarray, float]]) -> None:
    """Publish ``(image, stamp)`` pairs at FPS, as a camera would."""
    messages = [image_message(image, stamp) for image, stamp in frames]
    start = time.monotonic()
    for index, msg in enumerate(messages):
        time.sleep(max(start + index / FPS - time.monotonic(), 0.0))
        publisher.publish(msg)


def assert_all_in_order(received: List[float], sent: List[float]) -> None:
    """Check that every stamp sent was received, in the order sent; name the missing ones."""
    got = {round(stamp * 1e6) for stamp in received}
    missing = [index for index, stamp in enumerate(sent) if round(stamp * 1e6) not in got]
    assert received == pytest.approx(sent, abs=1e-9), \
        f'{len(received)} of {len(sent)} received; missing (index sent) {missing}'


def connected(harness: RosHarness, flush_timeout: float) -> Tuple[StabilizerNode, Any]:
    """Start a node, and return it with a camera publisher, both matched."""
    node = harness.add_node(StabilizerNode(
        context=harness.context, namespace=harness.namespace,
        parameter_overrides=[Parameter('flush_timeout', value=flush_timeout),
                             Parameter('queue_size', value=QUEUE_SIZE)]))
    publisher = harness.publisher(Image, 'image_raw')
    assert wait_until(lambda: publisher.get_subscription_count() > 0
                      and node.count_subscribers('stabilized/image_raw') > 0)
    return node, publisher


@pytest.mark.slow
def test_a_depth_10_subscriber_gets_every_flushed_frame(harness, depth_10_subscriber):
    """Twenty bursts, each flushed by a silence longer than flush_timeout: all 300 arrive."""
    received = depth_10_subscriber
    node, publisher = connected(harness, FLUSH_TIMEOUT)
    frames = list(ShakySequence(WIDTH, HEIGHT, BURSTS * FRAMES, fps=FPS, seed=13))
    for burst in range(BURSTS):
        play(publisher, frames[burst * FRAMES:(burst + 1) * FRAMES])
        # The silence: the node flushes after FLUSH_TIMEOUT; go on once all is out (or lost).
        wait_until(lambda: len(received) >= (burst + 1) * FRAMES, timeout=2.0)
    wait_until(lambda: len(received) >= len(frames))
    assert_all_in_order(received, [stamp for _, stamp in frames])


@pytest.mark.slow
def test_flushes_while_streaming_and_at_shutdown_are_paced_too(harness, depth_10_subscriber):
    """Stamps going back, a window change, then close(): a depth-10 subscriber gets them all."""
    received = depth_10_subscriber
    node, publisher = connected(harness, flush_timeout=30.0)
    shaky = list(ShakySequence(WIDTH, HEIGHT, 8 * FRAMES, fps=FPS, seed=14))
    blocks = [[(image, stamp + 100.0 - block) for image, stamp in
               shaky[block * FRAMES:(block + 1) * FRAMES]] for block in range(8)]
    for block, frames in enumerate(blocks):
        if block == 4:
            change = Parameter('intention.window_after', value=WINDOW_AFTER)
            assert node.set_parameters([change])[0].successful
        play(publisher, frames)
    sent = [stamp for frames in blocks for _, stamp in frames]
    # All out but the window held: the node took the last frame in. Then close() flushes.
    wait_until(lambda: len(received) >= len(sent) - WINDOW_AFTER)
    assert node.close()
    wait_until(lambda: len(received) >= len(sent), timeout=5.0)
    assert_all_in_order(received, sent)
