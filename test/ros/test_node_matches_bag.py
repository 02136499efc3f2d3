"""The live node and stabilize_bag give the same frames and motion for the same input."""

from bagtools import read_topics, TOPIC, write_ros2_bag
from geometry_msgs.msg import TransformStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rostools import camera_info_message, image_message, RosHarness, wait_until
from sensor_msgs.msg import CameraInfo, Image
from stabilizer_ros.bridge.settings import Settings
from stabilizer_ros.core import Motion
from stabilizer_ros.evaluation.synthetic import FreezeBurst, ShakySequence
from stabilizer_ros.offline import stabilize_bag as bag_tool
from stabilizer_ros.ros.node import StabilizerNode

pytestmark = pytest.mark.ros


@pytest.mark.slow
def test_node_and_bag_tool_agree_frame_for_frame(tmp_path):
    """Same parameters, same frames: identical images, corrections and camera_info."""
    sequence = ShakySequence(320, 240, 36, seed=12,
                             bursts=[FreezeBurst(10, 3, Motion(tx=0.13 * 320))])
    values = {'freeze.max_rotation': 0.05, 'intention.window_after': 7,
              'compensation.border': 'reflect'}
    k = np.array([[290.0, 0.0, 161.0], [0.0, 295.0, 118.0], [0.0, 0.0, 1.0]])
    write_ros2_bag(tmp_path / 'in', sequence, camera_k=k)
    bag_tool.stabilize_bag(tmp_path / 'in', tmp_path / 'out', TOPIC,
                           Settings().with_values(values))
    offline = read_topics(tmp_path / 'out')

    harness = RosHarness()
    try:
        node = harness.add_node(StabilizerNode(
            context=harness.context, namespace=harness.namespace,
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
            # Long enough that a slow moment of a loaded machine cannot split the stream in
            # two segments, which the bag tool, reading without a clock, never does.
            + [Parameter('flush_timeout', value=2.0)]))
        images = harness.record(Image, 'stabilized/image_raw')
        corrections = harness.record(TransformStamped, 'stabilizer/correction')
        infos = harness.record(CameraInfo, 'stabilized/camera_info')
        info_publisher = harness.subscribed_publisher(CameraInfo, 'camera_info')
        publisher = harness.subscribed_publisher(Image, 'image_raw')
        for image, stamp in sequence:
            publisher.publish(image_message(image, stamp, frame_id='cam'))
            info_publisher.publish(camera_info_message(k, stamp, 320, 240, frame_id='cam'))
        assert wait_until(lambda: len(images) == len(corrections) == len(infos) == 36)
        assert node.get_parameter('intention.window_after').value == 7
    finally:
        harness.close()
    for live, (_, recorded) in zip(images, offline['/cam/stabilized/image_raw']):
        assert np.array_equal(np.frombuffer(live.data, np.uint8), np.asarray(recorded.data))
    for live, (_, recorded) in zip(corrections, offline['/cam/stabilizer/correction']):
        a, b = live.transform, recorded.transform
        assert (a.translation.x, a.translation.y, a.translation.z, a.rotation.z) == \
            pytest.approx((b.translation.x, b.translation.y, b.translation.z, b.rotation.z),
                          abs=1e-12)
    recorded_infos = offline['/cam/stabilized/camera_info']
    assert len(recorded_infos) == 36
    for live, (_, recorded) in zip(infos, recorded_infos):
        assert live.header.stamp.sec == recorded.header.stamp.sec
        assert live.header.stamp.nanosec == recorded.header.stamp.nanosec
        assert np.abs(np.asarray(live.p) - recorded.p).max() < 1e-12
        assert np.abs(np.asarray(live.k) - recorded.k).max() < 1e-12
