"""The gyro prior: integration of stamped rates, their image motion, and frames vision loses."""

from collections import Counter
import math

import numpy as np
import pytest
from stabilizer_ros.core import image_center, Stabilizer, StabilizerConfig
from stabilizer_ros.core.camera_motion import (focal_intrinsics, homography_motion,
                                               rotation_about, rotation_motion)
from stabilizer_ros.core.config import ImuConfig
from stabilizer_ros.core.gyro import camera_from_imu, Gyro, OPTICAL_FROM_FLU
from stabilizer_ros.evaluation.gyro_flight import ImuNoise, RotationFlight, Stretch

K = focal_intrinsics(500.0, 640, 480)
CENTER = image_center(640, 480)


def steady_gyro(rate, camera_from_imu=np.eye(3), seconds: float = 1.0) -> Gyro:
    """Return a gyro that measured one constant rate at 400 Hz."""
    gyro = Gyro(camera_from_imu)
    for index in range(int(seconds * 400) + 1):
        assert gyro.add(index / 400.0, rate)
    return gyro


def test_constant_rate_integrates_exactly():
    """0.5 rad/s about the optical axis for 0.1 s, between samples too, is a 0.05 rad roll."""
    rotation = steady_gyro((0.0, 0.0, 0.5)).rotation(0.1013, 0.2013)
    assert np.allclose(rotation, [[math.cos(0.05), -math.sin(0.05), 0.0],
                                  [math.sin(0.05), math.cos(0.05), 0.0], [0.0, 0.0, 1.0]],
                       atol=1e-12)


def test_image_motion_of_roll_and_yaw():
    """A roll turns the image the other way about its centre; a yaw right moves it left."""
    roll = rotation_motion(steady_gyro((0.0, 0.0, 0.5)).rotation(0.1, 0.2), K, CENTER)
    assert (roll.scale, roll.theta, roll.tx, roll.ty) == pytest.approx((1.0, -0.05, 0, 0),
                                                                       abs=1e-9)
    yaw = rotation_motion(steady_gyro((0.0, 0.3, 0.0)).rotation(0.1, 0.2), K, CENTER)
    assert yaw.tx < -500.0 * math.tan(0.03) * 0.99 and abs(yaw.ty) < 1e-9


def test_imu_frame_is_turned_into_the_camera_frame():
    """An FLU IMU's yaw (about its z, up) is the optical frame's rotation about -y."""
    gyro = steady_gyro((0.0, 0.0, 0.3), OPTICAL_FROM_FLU)
    yaw = rotation_motion(gyro.rotation(0.1, 0.2), K, CENTER)
    assert yaw.tx > 500.0 * math.tan(0.03) * 0.99  # a turn left moves the scene right


def test_bad_samples_and_gaps_are_refused():
    """Samples not after the last or not finite are dropped; a gap is not integrated over."""
    gyro = Gyro(np.eye(3))
    assert gyro.add(0.0, (0.0, 0.0, 0.0)) and gyro.add(0.01, (0.0, 0.0, 0.0))
    assert not gyro.add(0.01, (1.0, 0.0, 0.0)) and not gyro.add(0.005, (1.0, 0.0, 0.0))
    assert not gyro.add(0.02, (math.nan, 0.0, 0.0))
    assert gyro.add(0.2, (0.0, 0.0, 0.0))
    assert gyro.covers(0.0, 0.01) and not gyro.covers(0.0, 0.1)
    assert not gyro.covers(0.15, 0.3)
    assert gyro.rotation(0.15, 0.3) is None
    with pytest.raises(ValueError, match='rotation'):
        Gyro(np.diag([1.0, 1.0, -1.0]))


def test_every_non_finite_part_of_a_sample_is_refused_and_any_form_of_rate_is_taken():
    """A nan or infinite stamp or component drops the sample; arrays and numpy floats count."""
    gyro = Gyro(np.eye(3))
    assert gyro.add(0.0, (0.0, 0.0, 0.0))
    for stamp, rate in ((math.nan, (0.0, 0.0, 0.0)), (math.inf, (0.0, 0.0, 0.0)),
                        (0.01, (math.inf, 0.0, 0.0)), (0.01, (0.0, -math.inf, 0.0)),
                        (0.01, (0.0, 0.0, math.nan)), (0.01, np.array([0.0, math.inf, 0.0]))):
        assert not gyro.add(stamp, rate)
    assert gyro.add(np.float64(0.01), np.array([[0.0], [0.0], [0.5]]))
    assert gyro.add(0.02, (np.float64(0.0), 0, 0.5)) and gyro.add(0.03, [0.0, 0.0, 0.5])
    turned = gyro.rotation(0.01, 0.03)
    np.testing.assert_allclose(turned, rotation_about(2, 0.01), atol=1e-12)


def test_default_mount_is_a_forward_camera_on_an_flu_body():
    """The imu.camera_* defaults are the optical frame of a camera looking along body x."""
    assert np.allclose(camera_from_imu(ImuConfig()), OPTICAL_FROM_FLU, atol=1e-9)
    down = camera_from_imu(ImuConfig(camera_roll=math.pi, camera_yaw=-math.pi / 2))
    assert np.allclose(down @ (0.0, 0.0, -1.0), (0.0, 0.0, 1.0), atol=1e-9)  # looks down


def gyro_of(flight: RotationFlight) -> Gyro:
    """Return a gyro fed with every sample of a flight."""
    gyro = Gyro(time_offset=flight.imu_offset)
    for row in flight.imu:
        gyro.add(row[0], row[1:])
    return gyro


def test_flight_truth_matches_its_gyro_and_its_frames():
    """The generator is consistent: an exact gyro and the tracker both find its motion."""
    flight = RotationFlight(seconds=2.0, noise=ImuNoise(white=0.0, bias=(0.0,) * 3, walk=0.0),
                            imu_offset=0.02)
    truth = flight.true_inter_frame()
    gyro = gyro_of(flight)
    size = (flight.width, flight.height)
    for index in range(1, len(flight)):
        homography = gyro.image_homography(flight.stamps[index - 1], flight.stamps[index],
                                           flight.intrinsics, max_gap=0.01)
        motion = homography_motion(homography, image_center(*size))
        # 400 Hz samples of a rate that varies at up to 9 Hz: hundredths of a pixel.
        assert np.allclose(motion.vector(), truth[index].vector(), atol=1e-2)
    stabilizer = Stabilizer(StabilizerConfig())
    outputs = [o for image, stamp in flight for o in stabilizer.push(image, stamp)]
    outputs += stabilizer.flush()
    errors = [math.hypot(o.inter_frame.tx - truth[o.index].tx,
                         o.inter_frame.ty - truth[o.index].ty)
              for o in outputs[1:] if not o.freeze.frozen]
    assert len(errors) > 0.9 * len(flight) and np.median(errors) < 0.3


@pytest.fixture(scope='module')
def hard_flight():
    """Give a flight with a featureless view, a dark stretch and a fast yaw."""
    return RotationFlight(seconds=6.0, stretches=[
        Stretch('featureless', 1.0, 1.0), Stretch('dark', 2.5, 0.7),
        Stretch('fast_yaw', 3.8, 0.8)])


def run(flight: RotationFlight, gyro: bool, config: StabilizerConfig = StabilizerConfig(),
        intrinsics: bool = True) -> list:
    """Stabilize a flight with or without its gyro (all samples added first)."""
    stabilizer = Stabilizer(config)
    if intrinsics:
        stabilizer.intrinsics = flight.intrinsics
    for row in flight.imu if gyro else []:
        assert stabilizer.add_rate(row[0], row[1:])
    outputs = [o for image, stamp in flight for o in stabilizer.push(image, stamp)]
    return outputs + stabilizer.flush()


def test_gyro_stands_in_where_vision_fails(hard_flight):
    """Featureless and too-fast frames freeze without the gyro, and move with it."""
    truth = hard_flight.true_inter_frame()
    frozen = {gyro: Counter(hard_flight.in_stretch(o.index) for o in run(hard_flight, gyro)
                            if o.freeze.frozen) for gyro in (False, True)}
    assert frozen[False]['featureless'] >= 25 and frozen[False]['fast_yaw'] >= 3
    assert frozen[True]['featureless'] == frozen[True]['fast_yaw'] == 0
    substituted = [o for o in run(hard_flight, True) if o.step_source == 'gyro']
    assert substituted and all(o.freeze.reason == 'gyro' for o in substituted)
    errors = [math.hypot(o.step.tx - truth[o.index].tx, o.step.ty - truth[o.index].ty)
              for o in substituted]
    assert max(errors) < 1.0, max(errors)


def test_without_samples_or_intrinsics_nothing_changes():
    """No gyro samples, or no K and no focal length: the vision-only result, bit for bit."""
    short = RotationFlight(seconds=1.5, stretches=[Stretch('featureless', 0.5, 0.5)])
    plain = run(short, gyro=False)
    for outputs in (run(short, gyro=False, intrinsics=True),
                    run(short, gyro=True, intrinsics=False)):
        assert [o.freeze for o in outputs] == [o.freeze for o in plain]
        assert all(np.array_equal(a.image, b.image) for a, b in zip(outputs, plain))


def test_focal_length_parameter_stands_in_for_camera_info():
    """imu.focal_length gives the gyro its K when no camera_info is there."""
    short = RotationFlight(seconds=1.5, stretches=[Stretch('featureless', 0.5, 0.5)])
    config = StabilizerConfig().with_values({'imu.focal_length': 0.9 * short.width})
    outputs = run(short, gyro=True, config=config, intrinsics=False)
    assert not any(o.freeze.frozen for o in outputs) and \
        sum(o.step_source == 'gyro' for o in outputs) >= 14


def test_late_samples_give_the_same_result(hard_flight):
    """Samples arriving up to a frame period after their frame change nothing (one frame late)."""
    stabilizer = Stabilizer(StabilizerConfig())
    stabilizer.intrinsics = hard_flight.intrinsics
    samples = list(hard_flight.imu)
    outputs = []
    latency = 0.9 / hard_flight.fps
    for image, stamp in hard_flight:
        while samples and samples[0][0] <= stamp - latency + hard_flight.imu_offset:
            stabilizer.add_rate(samples[0][0], samples.pop(0)[1:])
        outputs += stabilizer.push(image, stamp)
    for sample in samples:  # the samples that come after the last frame, before the flush
        stabilizer.add_rate(sample[0], sample[1:])
    outputs += stabilizer.flush()
    expected = run(hard_flight, gyro=True)
    assert len(outputs) == len(expected) == len(hard_flight)
    assert [o.step_source for o in outputs] == [o.step_source for o in expected]
    assert all(np.array_equal(a.image, b.image) for a, b in zip(outputs, expected))


def test_gyro_prior_lets_the_tracker_follow_a_fast_yaw():
    """A yaw of up to 90 px a frame: frozen without the gyro, followed (or bridged) with it."""
    flight = RotationFlight(seconds=2.0, stretches=[Stretch('fast_yaw', 0.6, 0.8)],
                            fast_yaw_rate=8.0)
    truth = flight.true_inter_frame()
    turning = [i for i in range(len(flight)) if flight.in_stretch(i)]
    alone = {o.index: o for o in run(flight, gyro=False)}
    helped = {o.index: o for o in run(flight, gyro=True)}
    assert sum(alone[i].freeze.frozen for i in turning) >= 8
    assert not any(helped[i].freeze.frozen for i in turning)
    worst = {name: max(math.hypot(frames[i].step.tx - truth[i].tx, frames[i].step.ty - truth[i].ty)
                       for i in turning) for name, frames in (('alone', alone), ('gyro', helped))}
    assert worst['alone'] > 40.0 and worst['gyro'] < 10.0, worst


def test_dark_frames_that_moved_are_not_repeats_but_a_frozen_link_is():
    """A dark view moving with the camera is measured; a frame the link repeated stays one."""
    flight = RotationFlight(seconds=3.0, stretches=[Stretch('dark', 1.0, 1.2)])
    dark = [i for i in range(len(flight)) if flight.in_stretch(i)]
    alone = run(flight, gyro=False)
    helped = run(flight, gyro=True)
    assert sum(alone[i].freeze.reason == 'repeated_frame' for i in dark) >= len(dark) // 2
    assert sum(helped[i].freeze.frozen for i in dark) <= len(dark) // 5

    stabilizer = Stabilizer(StabilizerConfig())
    stabilizer.intrinsics = flight.intrinsics
    for row in flight.imu:
        stabilizer.add_rate(row[0], row[1:])
    images = [flight.frame(i) for i in range(len(flight))]
    images[dark[5]] = images[dark[4]]  # the link sent the same dark frame again
    images[10] = images[9]  # and a textured one
    outputs = [o for image, stamp in zip(images, flight.stamps)
               for o in stabilizer.push(image, stamp)] + stabilizer.flush()
    assert outputs[dark[5]].freeze.reason == outputs[10].freeze.reason == 'repeated_frame'
