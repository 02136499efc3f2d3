"""
Inter-frame motion estimation against the generated sequence's ground truth.

ORB keypoints are not refined below a pixel, so its bounds are looser (0.6 px, 3e-3) than
those of KLT and SIFT (0.3 px, 1e-3).
"""

import cv2
import numpy as np
import pytest

from stabilizer_ros.core import (EstimationConfig, image_center, Motion, Stabilizer,
                                 StabilizerConfig)
from stabilizer_ros.core.estimation import make_estimator, to_estimation_grey

FAILED = {'too_few_features', 'fit_failed'}
# Median absolute error bounds: (tx and ty in px, theta in rad, scale).
BOUNDS = {'klt': (0.3, 1e-3, 1e-3), 'sift': (0.3, 1e-3, 1e-3), 'orb': (0.6, 3e-3, 3e-3)}
HAS_SURF = callable(getattr(getattr(cv2, 'xfeatures2d', None), 'SURF_create', None))


def estimate_stream(images, config):
    """Run a fresh estimator over images; return one estimate per image after the first."""
    estimator = make_estimator(config)
    height, width = images[0].shape[:2]
    estimator.start(to_estimation_grey(images[0], config.scale), (width, height))
    return [estimator.estimate(to_estimation_grey(image, config.scale)) for image in images[1:]]


def median_errors(estimates, truth):
    """Return the median absolute error of tx, ty, theta and scale over estimates that are ok."""
    pairs = [(estimate.motion, true) for estimate, true in zip(estimates, truth)
             if estimate.status == 'ok']
    return {name: float(np.median([abs(getattr(measured, name) - getattr(true, name))
                                   for measured, true in pairs]))
            for name in ('tx', 'ty', 'theta', 'scale')}


@pytest.fixture(scope='module')
def measured(shaky_vga_frames):
    """Return a function giving (cached) estimates of the 640x480 sequence per method, model."""
    cache = {}

    def measure(method, model='similarity'):
        if (method, model) not in cache:
            config = EstimationConfig(method=method, model=model)
            cache[method, model] = estimate_stream(shaky_vga_frames, config)
        return cache[method, model]
    return measure


def assert_within(errors, bounds):
    """Assert median errors are within (translation, theta, scale) bounds."""
    translation, theta, scale = bounds
    assert errors['tx'] < translation and errors['ty'] < translation, errors
    assert errors['theta'] < theta, errors
    assert errors['scale'] < scale, errors


@pytest.mark.parametrize('method', ['klt', 'orb', 'sift'])
def test_method_measures_true_inter_frame_motion(method, measured, shaky_vga):
    """Each method's inter-frame motion has a small median error against the truth."""
    estimates = measured(method)
    ok = [estimate for estimate in estimates if estimate.status == 'ok']
    assert len(ok) >= 0.9 * len(estimates)
    assert_within(median_errors(estimates, shaky_vga.true_inter_frame[1:]), BOUNDS[method])


@pytest.mark.parametrize('method', ['klt', 'sift'])
def test_affine_model_measures_true_motion(method, measured, shaky_vga):
    """The affine model, reduced to a similarity, is as accurate as the similarity model."""
    estimates = measured(method, 'affine')
    assert sum(estimate.status == 'ok' for estimate in estimates) >= 0.9 * len(estimates)
    assert_within(median_errors(estimates, shaky_vga.true_inter_frame[1:]), BOUNDS[method])


def test_translation_model_measures_only_translation(measured, shaky_vga):
    """The translation model fixes scale and roll and still follows tx and ty."""
    estimates = measured('klt', 'translation')
    ok = [estimate for estimate in estimates if estimate.status == 'ok']
    assert len(ok) >= 0.9 * len(estimates)
    assert all(estimate.motion.scale == 1.0 and estimate.motion.theta == 0.0 for estimate in ok)
    errors = median_errors(estimates, shaky_vga.true_inter_frame[1:])
    assert errors['tx'] < 0.5 and errors['ty'] < 0.5, errors


@pytest.mark.parametrize('scale', [0.5, 1.0])
@pytest.mark.parametrize('model', ['similarity', 'translation', 'affine'])
@pytest.mark.parametrize('method', ['klt', 'orb', 'sift'])
def test_pure_shift_is_measured_by_every_model(method, model, scale, shaky_vga_frames):
    """A whole-frame shift is measured in full-resolution pixels at any estimation scale."""
    first = shaky_vga_frames[0]
    height, width = first.shape[:2]
    shift = Motion(tx=5.0, ty=-3.0)
    second = cv2.warpAffine(first, shift.matrix(image_center(width, height))[:2],
                            (width, height), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REFLECT)
    config = EstimationConfig(method=method, model=model, scale=scale)
    (estimate,) = estimate_stream([first, second], config)
    tolerance = 2.0 * BOUNDS[method][0]
    assert estimate.status == 'ok'
    assert estimate.inliers >= 12 and 0.0 < estimate.inlier_ratio <= 1.0
    assert estimate.motion.tx == pytest.approx(5.0, abs=tolerance)
    assert estimate.motion.ty == pytest.approx(-3.0, abs=tolerance)
    assert estimate.motion.theta == pytest.approx(0.0, abs=2.0 * BOUNDS[method][1])
    assert estimate.motion.scale == pytest.approx(1.0, abs=2.0 * BOUNDS[method][2])


@pytest.mark.parametrize('method', ['klt', 'sift'])
def test_roll_and_zoom_about_the_centre_do_not_leak_into_translation(method, shaky_vga_frames):
    """A roll and zoom about the image centre is measured with tx = ty = 0."""
    first = shaky_vga_frames[0]
    height, width = first.shape[:2]
    motion = Motion(scale=1.02, theta=0.03)
    second = cv2.warpAffine(first, motion.matrix(image_center(width, height))[:2],
                            (width, height), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REFLECT)
    (estimate,) = estimate_stream([first, second], EstimationConfig(method=method))
    assert estimate.status == 'ok'
    assert estimate.motion.scale == pytest.approx(1.02, abs=1e-3)
    assert estimate.motion.theta == pytest.approx(0.03, abs=1e-3)
    assert abs(estimate.motion.tx) < 0.3 and abs(estimate.motion.ty) < 0.3


@pytest.mark.skipif(HAS_SURF, reason='this OpenCV build has xfeatures2d.SURF_create')
def test_surf_without_nonfree_build_raises():
    """Asking for SURF on a build without the non-free modules raises a clear ValueError."""
    config = EstimationConfig(method='surf')
    with pytest.raises(ValueError, match='non-free'):
        make_estimator(config)
    with pytest.raises(ValueError, match='non-free'):
        Stabilizer(StabilizerConfig(estimation=config))
    stabilizer = Stabilizer()
    with pytest.raises(ValueError, match='non-free'):
        stabilizer.configure(StabilizerConfig(estimation=config))
    assert stabilizer.config.estimation.method == 'klt'


@pytest.mark.parametrize('bad_kind', ['black', 'constant'])
@pytest.mark.parametrize('method', ['klt', 'orb', 'sift'])
def test_featureless_frame_fails_and_next_is_measured_against_last_good(
        method, bad_kind, shaky_vga, shaky_vga_frames):
    """A black or flat frame fails cleanly; the next one is measured from the last good one."""
    frames = shaky_vga_frames
    bad = np.zeros_like(frames[0]) if bad_kind == 'black' else np.full_like(frames[0], 128)
    estimates = estimate_stream([frames[0], frames[1], bad, bad, frames[4]],
                                EstimationConfig(method=method))
    assert estimates[0].status == 'ok'
    assert estimates[1].status in FAILED and estimates[2].status in FAILED
    assert estimates[1].inliers == 0
    after = estimates[3]
    assert after.status == 'ok'
    assert [estimate.span for estimate in estimates] == [1, 1, 1, 3]
    truth = shaky_vga.true_path[1].inverse().then(shaky_vga.true_path[4])
    wrong = shaky_vga.true_inter_frame[4]
    tolerance = 1.5 if method == 'orb' else 0.3
    assert np.hypot(truth.tx - wrong.tx, truth.ty - wrong.ty) > 3.0 * tolerance
    assert after.motion.tx == pytest.approx(truth.tx, abs=tolerance)
    assert after.motion.ty == pytest.approx(truth.ty, abs=tolerance)
    assert after.motion.theta == pytest.approx(truth.theta, abs=5e-3)


def test_featureless_frame_in_a_stream_is_frozen(shaky_small_frames, run_stabilizer):
    """Through the stabilizer a black frame is frozen with the failed status as its reason."""
    frames = list(shaky_small_frames[:20])
    image, stamp = frames[8]
    frames[8] = (np.zeros_like(image), stamp)
    outputs = run_stabilizer(frames)
    assert [frame.index for frame in outputs] == list(range(20))
    assert outputs[8].freeze.frozen and outputs[8].freeze.reason in FAILED
    assert not any(frame.freeze.frozen for frame in outputs if frame.index != 8)
    assert outputs[9].estimate.status == 'ok'


def test_klt_tracks_on_when_detection_finds_fewer_than_half_of_max_features(
        monkeypatch, shaky_vga, shaky_vga_frames):
    """A scene with fewer corners than asked for is detected again only when tracks are lost."""
    detect = cv2.goodFeaturesToTrack
    calls = []

    def counting(*args, **kwargs):
        corners = detect(*args, **kwargs)
        calls.append(0 if corners is None else len(corners))
        return corners
    monkeypatch.setattr(cv2, 'goodFeaturesToTrack', counting)
    frames = shaky_vga_frames[:30]
    estimates = estimate_stream(frames, EstimationConfig(max_features=5000))
    assert max(calls) < 2500
    assert len(calls) <= len(frames) // 3, calls
    assert all(estimate.status == 'ok' for estimate in estimates)
    assert_within(median_errors(estimates, shaky_vga.true_inter_frame[1:30]), BOUNDS['klt'])


@pytest.mark.parametrize('shape, dtype', [
    ((48, 64), np.uint8), ((48, 64, 1), np.uint8), ((48, 64, 3), np.uint8),
    ((48, 64, 4), np.uint8), ((48, 64), np.uint16)])
@pytest.mark.parametrize('scale', [1.0, 0.5])
def test_estimation_grey_is_8bit_and_downscaled(shape, dtype, scale):
    """Every accepted layout gives an 8-bit single-channel image of the scaled size."""
    rng = np.random.default_rng(0)
    image = rng.integers(100, 1000 if dtype == np.uint16 else 200, shape).astype(dtype)
    grey = to_estimation_grey(image, scale)
    assert grey.dtype == np.uint8
    assert grey.shape == (round(48 * scale), round(64 * scale))
    if dtype == np.uint16 and scale == 1.0:
        assert (grey.min(), grey.max()) == (0, 255)
