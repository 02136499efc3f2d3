"""The stabilized camera_info over real Fast DDS: P' = A·P, and a 3-D point lands on its pixel."""

import math
import time

import cv2
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rostools import camera_info_message, image_message, RosHarness, wait_until
from sensor_msgs.msg import CameraInfo, Image
from stabilizer_ros.bridge import conversions
from stabilizer_ros.core import image_center, Motion
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.ros.node import StabilizerNode

pytestmark = pytest.mark.ros
WIDTH, HEIGHT = 320, 240
FOCAL_X, FOCAL_Y = 300.0, 310.0
K = np.array([[FOCAL_X, 0.0, 158.0], [0.0, FOCAL_Y, 121.0], [0.0, 0.0, 1.0]])
P = np.hstack((K, [[0.0], [0.0], [0.0]]))
POINT = np.array([0.12, -0.1, 1.0, 1.0])  # camera frame, metres; projects onto pixel (194, 90)
GREEN = (0, 255, 0)


def start_node(harness: RosHarness) -> StabilizerNode:
    """Start a stabilizer node that flushes soon after its input stops."""
    return harness.add_node(StabilizerNode(
        context=harness.context, namespace=harness.namespace,
        parameter_overrides=[Parameter('flush_timeout', value=0.3)]))


@pytest.fixture
def harness():
    """Give each test its own context on a private domain."""
    ros = RosHarness()
    yield ros
    ros.close()


def camera_info(stamp: float) -> CameraInfo:
    """Return the camera's calibration: a rectified pinhole camera with fx != fy."""
    return camera_info_message(K, stamp, WIDTH, HEIGHT)


def with_marker(image: np.ndarray) -> np.ndarray:
    """Return a grey frame in bgr8 with the projection of ``POINT`` drawn as a green disc."""
    colour = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    u, v, w = P @ POINT
    cv2.circle(colour, (round(u / w), round(v / w)), 3, GREEN, -1, lineType=cv2.LINE_AA)
    return colour


def marker_centre(image: np.ndarray) -> np.ndarray:
    """Return the centroid of the green disc in a stabilized frame."""
    blue, green, red = (image[..., channel].astype(np.float64) for channel in range(3))
    weight = np.maximum(green - np.maximum(blue, red), 0.0)
    weight[weight < 40] = 0.0
    rows, columns = np.indices(weight.shape)
    total = weight.sum()
    assert total > 0, 'the marker is not in the stabilized frame'
    return np.array([(weight * columns).sum() / total, (weight * rows).sum() / total])


def correction_matrix(msg: TransformStamped) -> np.ndarray:
    """Rebuild the 3x3 output_from_input pixel matrix from a ``~/correction`` message."""
    translation, rotation = msg.transform.translation, msg.transform.rotation
    theta = 2.0 * math.atan2(rotation.z, rotation.w)
    return Motion(translation.z, theta, translation.x, translation.y).matrix(
        image_center(WIDTH, HEIGHT))


def test_stabilized_camera_info_moves_with_the_warp(harness):
    """Each stabilized camera_info has the frame's header, P' = A·P, and projects the point."""
    start_node(harness)
    images = harness.record(Image, 'stabilized/image_raw')
    infos = harness.record(CameraInfo, 'stabilized/camera_info')
    corrections = harness.record(TransformStamped, 'stabilizer/correction')
    info_publisher = harness.subscribed_publisher(CameraInfo, 'camera_info')
    image_publisher = harness.subscribed_publisher(Image, 'image_raw')
    sequence = ShakySequence(WIDTH, HEIGHT, 40, seed=3, channels=1, jitter_px=6.0)
    for image, stamp in sequence:
        info_publisher.publish(camera_info(stamp))
        image_publisher.publish(image_message(with_marker(image), stamp))
    count = len(sequence)
    assert wait_until(lambda: len(images) == count and len(infos) == count
                      and len(corrections) == count), (len(images), len(infos))
    moved = 0.0
    for image, info, correction in zip(images, infos, corrections):
        assert info.header == image.header == correction.header
        assert (info.width, info.height, info.distortion_model) == (WIDTH, HEIGHT, 'plumb_bob')
        assert list(info.d) == [0.0] * 5
        warp = correction_matrix(correction)
        p = np.asarray(info.p).reshape(3, 4)
        assert np.abs(p - warp @ P).max() < 1e-9
        k, r = np.asarray(info.k).reshape(3, 3), np.asarray(info.r).reshape(3, 3)
        assert k[1, 0] == k[2, 0] == k[2, 1] == 0.0 and k[2, 2] == 1.0
        assert np.abs(k @ r.T - warp @ K).max() < 1e-9
        assert np.abs(r @ r.T - np.eye(3)).max() < 1e-12
        u, v, w = p @ POINT
        projected = np.array([u / w, v / w])
        pixels = np.frombuffer(image.data, np.uint8).reshape(HEIGHT, WIDTH, 3)
        assert np.linalg.norm(marker_centre(pixels) - projected) < 0.5
        raw_u, raw_v, raw_w = P @ POINT
        moved = max(moved, np.linalg.norm(projected - (raw_u / raw_w, raw_v / raw_w)))
    assert moved > 2.0, 'the warp never moved the point: the test would not see a wrong P'


def test_no_camera_info_in_none_out(harness):
    """Without the camera's camera_info nothing is published on the stabilized one."""
    start_node(harness)
    images = harness.record(Image, 'stabilized/image_raw')
    infos = harness.record(CameraInfo, 'stabilized/camera_info')
    publisher = harness.subscribed_publisher(Image, 'image_raw')
    sequence = ShakySequence(WIDTH, HEIGHT, 15, seed=3)
    for image, stamp in sequence:
        publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(images) == len(sequence))
    time.sleep(0.5)
    assert infos == []


def test_camera_info_of_another_size_is_not_moved(harness):
    """A calibration for another resolution is counted, and no camera_info goes out."""
    start_node(harness)
    images = harness.record(Image, 'stabilized/image_raw')
    infos = harness.record(CameraInfo, 'stabilized/camera_info')
    diagnostics = harness.record(DiagnosticArray, '/diagnostics')
    info_publisher = harness.subscribed_publisher(CameraInfo, 'camera_info')
    image_publisher = harness.subscribed_publisher(Image, 'image_raw')
    sequence = ShakySequence(WIDTH, HEIGHT, 15, seed=3)
    for image, stamp in sequence:
        wrong = camera_info(stamp)
        wrong.width, wrong.height = 2 * WIDTH, 2 * HEIGHT
        info_publisher.publish(wrong)
        image_publisher.publish(image_message(image, stamp))
    assert wait_until(lambda: len(images) == len(sequence))

    def mismatched() -> int:
        values = [{pair.key: pair.value for pair in msg.status[0].values}
                  for msg in list(diagnostics)]
        return max([int(each.get('camera_info_mismatched', 0)) for each in values] or [0])

    assert wait_until(lambda: mismatched() == len(sequence), timeout=5.0), mismatched()
    assert infos == []
    assert conversions.stamp_seconds(images[-1].header.stamp) == \
        pytest.approx(sequence.stamps[-1], abs=1e-9)
