"""The stabilized image's calibration, without ROS: K, R, P moved by a frame's warp."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from stabilizer_ros.bridge.camera_info import (CameraInfoBuffer, published_size,
                                               sibling_camera_info, stabilized_calibration)
from stabilizer_ros.core import image_center, Motion

K = np.array([[500.0, 0.0, 318.0], [0.0, 500.0, 242.0], [0.0, 0.0, 1.0]])
WARP = Motion(1.08, 0.06, 7.5, -4.0).matrix(image_center(640, 480))


def info(k: np.ndarray = K, stamp: float = 0.0, width: int = 640, height: int = 480,
         binning: int = 0, roi: tuple = (0, 0, 0, 0), d: tuple = (0.0,) * 5):
    """Return a camera_info-like message (the fields the bridge reads)."""
    sec, nanosec = divmod(round(stamp * 1e9), 1_000_000_000)
    x_offset, y_offset, roi_width, roi_height = roi
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec)),
        width=width, height=height, binning_x=binning, binning_y=binning, d=list(d),
        k=k.ravel(), r=np.eye(3).ravel(), p=np.hstack((k, np.zeros((3, 1)))).ravel(),
        roi=SimpleNamespace(x_offset=x_offset, y_offset=y_offset, width=roi_width,
                            height=roi_height))


def test_identity_warp_keeps_the_calibration():
    """No correction, no zoom: K, R and P come back as they were."""
    calibration = stabilized_calibration(info(), np.eye(3)[:2])
    assert np.allclose(calibration.k, K, atol=1e-12)
    assert np.allclose(calibration.r, np.eye(3), atol=1e-12)
    assert np.allclose(calibration.p, np.hstack((K, np.zeros((3, 1)))), atol=1e-12)


def test_roll_goes_into_r_and_k_stays_a_pinhole():
    """P' = A·P exactly; K' is upper triangular, square pixels stay unskewed, R' rolls back."""
    calibration = stabilized_calibration(info(), WARP[:2])
    p = np.hstack((K, np.zeros((3, 1))))
    assert np.abs(calibration.p - WARP @ p).max() < 1e-9
    assert np.abs(calibration.k @ calibration.r.T - WARP @ K).max() < 1e-9
    assert calibration.k[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert calibration.k[0, 0] == pytest.approx(1.08 * 500.0)
    assert np.arctan2(calibration.r[1, 0], calibration.r[0, 0]) == pytest.approx(-0.06)


def test_radial_distortion_is_exact():
    """A distorted camera: projecting with K', D, R' lands where the warp puts the raw pixel."""
    d = np.array([-0.28, 0.09, 0.0, 0.0, -0.01])
    calibration = stabilized_calibration(info(d=tuple(d)), WARP[:2])
    points = np.random.default_rng(2).uniform((-0.6, -0.4, 1.0), (0.6, 0.4, 3.0), (50, 3))
    raw, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, d)
    warped = cv2.perspectiveTransform(raw, WARP)
    # R' maps the stabilized camera's frame to the rectified one; points are in the latter.
    rotation, _ = cv2.Rodrigues(calibration.r.T)
    stabilized, _ = cv2.projectPoints(points, rotation, np.zeros(3), calibration.k, d)
    assert np.abs(stabilized - warped).max() < 1e-6


def test_binning_and_roi_are_full_resolution_pixels():
    """With 2x binning the warp of the published image is taken back to full resolution."""
    binned = info(width=1280, height=960, binning=2)
    calibration = stabilized_calibration(binned, WARP[:2])
    point = np.array([0.2, -0.1, 1.5, 1.0])
    raw = np.hstack((K, np.zeros((3, 1)))) @ point
    published = np.array([raw[0] / raw[2] / 2.0, raw[1] / raw[2] / 2.0, 1.0])
    expected = WARP @ published
    full = calibration.p @ point
    assert np.allclose(full[:2] / full[2] / 2.0, expected[:2], atol=1e-9)
    assert published_size(binned) == (640, 480)
    assert published_size(info(roi=(10, 20, 320, 240))) == (320, 240)


def test_uncalibrated_camera_stays_uncalibrated():
    """K all zero (camera_info_manager without a file): K stays zero, P is still moved."""
    calibration = stabilized_calibration(info(k=np.zeros((3, 3))), WARP[:2])
    assert not calibration.k.any()
    assert np.isfinite(calibration.p).all()


@pytest.mark.parametrize('image, expected', [
    ('/cam/image_raw', '/cam/camera_info'),
    ('/cam/image_raw/compressed', '/cam/camera_info'),
    ('/drone/front/stabilized/image_raw', '/drone/front/stabilized/camera_info'),
    ('/image_raw', '/camera_info'),
    ('image_raw', 'camera_info'),
])
def test_sibling_topic_names(image, expected):
    """camera_info sits beside the image topic, as image_transport names it."""
    assert sibling_camera_info(image) == expected


def test_buffer_pairs_by_stamp_and_falls_back_to_the_latest():
    """The frame's own calibration when it came, else the latest; other sizes are counted."""
    cameras = CameraInfoBuffer()
    assert cameras.for_frame(1.0, 640, 480) is None
    first, second = info(stamp=1.0), info(stamp=2.0)
    cameras.add(first)
    cameras.add(second)
    assert cameras.for_frame(1.0, 640, 480) is first
    assert cameras.for_frame(5.0, 640, 480) is second
    assert cameras.for_frame(2.0, 320, 240) is None
    assert cameras.mismatched == 1 and '640x480' in cameras.problem
    kept = [info(stamp=float(stamp)) for stamp in range(3, 1000)]
    for each in kept:
        cameras.add(each)
    assert cameras.for_frame(3.0, 640, 480) is kept[-1], 'old calibrations must be let go'
    assert cameras.for_frame(990.0, 640, 480) is kept[990 - 3]
