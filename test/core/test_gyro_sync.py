"""The gyro's time offset and mount, found from the data by matching it with vision."""

from dataclasses import replace
import math

import numpy as np
import pytest
from stabilizer_ros.core import image_center, Motion, Stabilizer, StabilizerConfig
from stabilizer_ros.core.camera_motion import focal_intrinsics
from stabilizer_ros.core.config import ImuConfig
from stabilizer_ros.core.gyro import Gyro, OPTICAL_FROM_FLU
from stabilizer_ros.core.gyro_sync import MountStatus, OffsetSync
from stabilizer_ros.evaluation.gyro_flight import RotationFlight

HALF_PI = math.pi / 2


@pytest.fixture(scope='module')
def flight():
    """Give 4 s of a small flight at 30 fps, its IMU at 400 Hz with noise and bias, rendered."""
    flight = RotationFlight(width=160, height=120, seconds=4.0)
    flight.rendered = [image for image, _ in flight]
    return flight


def run(flight: RotationFlight, offset: float, imu: ImuConfig = ImuConfig()) -> tuple:
    """Stabilize the flight with its IMU stamps moved by ``offset``; return outputs and sync."""
    stabilizer = Stabilizer(StabilizerConfig(imu=imu))
    stabilizer.intrinsics = flight.intrinsics
    for row in flight.imu:  # the generator's offset: the same samples at later IMU stamps
        assert stabilizer.add_rate(row[0] + offset, row[1:])
    outputs = [o for image, stamp in zip(flight.rendered, flight.stamps)
               for o in stabilizer.push(image, float(stamp))]
    return outputs + stabilizer.flush(), stabilizer.gyro_sync


@pytest.mark.parametrize('offset_ms', [-50, -20, 0, 15, 50])
def test_time_offset_is_found_within_a_millisecond(flight, offset_ms):
    """From imu.time_offset 0, the offset is found, converges and is used, the mount agrees."""
    offset = offset_ms / 1000.0
    outputs, sync = run(flight, offset)
    assert len(outputs) == len(flight)
    assert sync.converged and abs(sync.offset - offset) < 0.001, sync
    assert sync.in_use == sync.offset
    assert sync.mount == MountStatus.OK and sync.wrong_mounts == 0 and sync.mount_error < 5.0
    assert min(sync.correlation) > 0.9 and max(sync.residual) < 0.02


def test_fixed_offset_is_kept_when_estimation_is_off(flight):
    """imu.estimate_offset false: the offset is still found and reported, not used."""
    _, sync = run(flight, 0.03, ImuConfig(estimate_offset=False, time_offset=0.01))
    assert abs(sync.offset - 0.03) < 0.001 and sync.in_use == 0.01


@pytest.mark.parametrize('rpy', [(-math.pi, -HALF_PI, 0.0), (-HALF_PI, 0.0, 0.0)],
                         ids=['rolled_about_the_optical_axis', 'yawed_sideways'])
def test_mount_off_by_90_degrees_is_detected(flight, rpy):
    """A camera mounted 90 deg off the configured extrinsic: reported and counted, not fatal."""
    roll, pitch, yaw = rpy
    imu = ImuConfig(camera_roll=roll, camera_pitch=pitch, camera_yaw=yaw)
    outputs, sync = run(flight, 0.02, imu)
    assert len(outputs) == len(flight)
    assert sync.mount == MountStatus.WRONG and sync.wrong_mounts == sync.estimates >= 1
    assert sync.mount_error == pytest.approx(90.0, abs=5.0)
    assert np.allclose(sync.fitted_camera_from_imu, OPTICAL_FROM_FLU, atol=0.05)
    assert abs(sync.offset - 0.02) < 0.001  # the search does not rely on the mount


def test_still_camera_gives_no_estimate():
    """Without motion there is nothing to match: no offset, mount unknown."""
    sync = OffsetSync(0.0, 0.1, OPTICAL_FROM_FLU)
    gyro = Gyro()
    for index in range(2001):
        gyro.add(index / 400.0, (0.01, 0.0, 0.0))  # a bias only
    intrinsics = focal_intrinsics(144.0, 160, 120)
    for index in range(1, 120):
        assert sync.observe(gyro, (index - 1) / 30.0, index / 30.0, Motion(), intrinsics,
                            image_center(160, 120)) is None
    assert math.isnan(sync.report.offset) and sync.report.mount == MountStatus.UNKNOWN


def test_reconfiguring_the_imu_starts_the_search_again(flight):
    """A new mount or search range is judged afresh; another setting keeps the estimate."""
    stabilizer = Stabilizer()
    stabilizer.intrinsics = flight.intrinsics
    for row in flight.imu:
        stabilizer.add_rate(row[0], row[1:])
    for image, stamp in zip(flight.rendered, flight.stamps):
        stabilizer.push(image, float(stamp))
    assert stabilizer.gyro_sync.estimates >= 2
    config = stabilizer.config
    stabilizer.configure(replace(config, freeze=replace(config.freeze, max_scale=1.2)))
    assert stabilizer.gyro_sync.estimates >= 2
    stabilizer.configure(replace(config, imu=replace(config.imu, offset_search=0.2)))
    assert stabilizer.gyro_sync.estimates == 0 and stabilizer.gyro_sync.in_use == 0.0


def test_offset_beyond_the_search_range_is_not_reported(flight):
    """A true offset outside imu.offset_search gives no estimate, not the range's end."""
    _, sync = run(flight, 0.08, ImuConfig(offset_search=0.05))
    assert math.isnan(sync.offset) and sync.mount == MountStatus.UNKNOWN and sync.in_use == 0.0
