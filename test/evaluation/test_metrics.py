"""Quality metrics: PSNR, ITF, central region, jitter and RMSE on hand-made cases."""

import math

import cv2
import numpy as np
import pytest

from stabilizer_ros.core import image_center, Motion
from stabilizer_ros.evaluation import jolts, paper_metrics


def test_psnr_of_identical_images_is_infinite():
    """Identical images have an infinite PSNR."""
    image = np.arange(64, dtype=np.uint8).reshape(8, 8)
    assert paper_metrics.psnr(image, image.copy()) == math.inf


@pytest.mark.parametrize('difference, peak', [(10, 255.0), (1, 255.0), (100, 1000.0)])
def test_psnr_of_known_mse(difference, peak):
    """A uniform difference d gives 10 log10(peak^2 / d^2) dB."""
    first = np.full((6, 9), 20, np.uint16)
    second = first + difference
    expected = 10.0 * math.log10(peak ** 2 / difference ** 2)
    assert paper_metrics.psnr(first, second, peak) == pytest.approx(expected)
    assert paper_metrics.psnr(second, first, peak) == pytest.approx(expected)


def test_psnr_does_not_wrap_uint8():
    """Differences are taken without uint8 wrap-around."""
    first = np.zeros((4, 4), np.uint8)
    second = np.full((4, 4), 255, np.uint8)
    assert paper_metrics.psnr(first, second) == pytest.approx(0.0)


def test_itf_skips_identical_pairs():
    """Identical consecutive frames are left out of the mean PSNR."""
    first = np.full((10, 10), 50, np.uint8)
    second = np.full((10, 10), 60, np.uint8)
    third = np.full((10, 10), 80, np.uint8)
    frames = [first, first, second, second, second, third]
    expected = (paper_metrics.psnr(first, second) + paper_metrics.psnr(second, third)) / 2.0
    assert paper_metrics.itf(frames) == pytest.approx(expected)
    assert math.isnan(paper_metrics.itf([first, first, first]))
    assert math.isnan(paper_metrics.itf([first]))
    assert math.isnan(paper_metrics.itf([]))


def test_itf_converts_colour_to_grey_and_honours_region():
    """BGR frames count as their grey versions, and region limits the compared area."""
    rng = np.random.default_rng(1)
    colour = [rng.integers(0, 256, (40, 60, 3), dtype=np.uint8) for _ in range(3)]
    grey = [cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) for frame in colour]
    assert paper_metrics.itf(colour) == pytest.approx(paper_metrics.itf(grey))
    inner = [paper_metrics.central_region(frame, 0.5) for frame in grey]
    assert paper_metrics.itf(grey, region=0.5) == pytest.approx(paper_metrics.itf(inner))
    border_only = [np.pad(np.full((20, 30), 9, np.uint8), ((10, 10), (15, 15)),
                          constant_values=value) for value in (0, 100)]
    assert math.isnan(paper_metrics.itf(border_only, region=0.5))


@pytest.mark.parametrize('shape, fraction, expected', [
    ((100, 200), 0.5, (50, 100)),
    ((100, 200, 3), 0.5, (50, 100, 3)),
    ((101, 201), 1.0, (101, 201)),
    ((480, 640), 0.8, (384, 512)),
])
def test_central_region_shape(shape, fraction, expected):
    """The crop keeps the given fraction of width and height, centred."""
    image = np.zeros(shape, np.uint8)
    region = paper_metrics.central_region(image, fraction)
    assert region.shape == expected
    top = (shape[0] - expected[0]) // 2
    left = (shape[1] - expected[1]) // 2
    image[top, left] = 7
    assert np.all(region[0, 0] == 7)


def test_jitter_of_identical_paths_is_zero():
    """A path has no jitter against itself, even when it moves."""
    path = [Motion(1.0 + 0.01 * k, 0.1 * k, 3.0 * k, -k) for k in range(10)]
    assert paper_metrics.jitter(path, path) == 0.0


def test_jitter_ignores_a_constant_offset_and_a_single_step():
    """A constant offset is no jitter; one step counts once among the frame pairs."""
    optimal = [Motion(tx=float(k)) for k in range(5)]
    offset = [Motion(tx=k + 4.0, ty=-2.0) for k in range(5)]
    assert paper_metrics.jitter(offset, optimal) == pytest.approx(0.0)
    step = [Motion(tx=float(k) + (3.0 if k >= 2 else 0.0)) for k in range(5)]
    assert paper_metrics.jitter(step, optimal) == pytest.approx(math.sqrt(9.0 / 4.0))


def test_jitter_of_alternating_error_is_twice_the_amplitude():
    """An error alternating between +1 and -1 px changes by 2 px every frame."""
    optimal = [Motion(tx=2.0 * k, ty=float(k)) for k in range(12)]
    in_x = [Motion(tx=o.tx + (-1.0) ** k, ty=o.ty) for k, o in enumerate(optimal)]
    in_y = [Motion(tx=o.tx, ty=o.ty - (-1.0) ** k) for k, o in enumerate(optimal)]
    assert paper_metrics.jitter(in_x, optimal) == pytest.approx(2.0)
    assert paper_metrics.jitter(in_y, optimal) == pytest.approx(2.0)


def test_jitter_counts_only_pairs_of_counted_frames():
    """Only changes between two consecutive counted frames enter the RMS."""
    optimal = [Motion() for _ in range(6)]
    derived = [Motion(tx=value) for value in (0.0, 1.0, 100.0, 101.0, 103.0, 104.0)]
    assert paper_metrics.jitter(derived, optimal, [0, 1, 3, 4, 5]) == pytest.approx(
        math.sqrt((1.0 + 4.0 + 1.0) / 3.0))


def test_rmse_hand_case():
    """RMSE of a hand case."""
    assert paper_metrics.rmse([1.0, 2.0, 3.0], [1.0, 2.0, 5.0]) == pytest.approx(
        math.sqrt(4.0 / 3.0))
    assert paper_metrics.rmse([1, -1], [0, 0]) == pytest.approx(1.0)
    assert paper_metrics.rmse([0.5], [0.5]) == 0.0


def test_frame_step_is_the_largest_corner_displacement(shaky_vga_frames):
    """A known shift and roll of a textured frame is measured at the corners, in pixels."""
    image = shaky_vga_frames[0]
    height, width = image.shape[:2]
    motion = Motion(1.0, 0.01, 6.0, -4.0)
    moved = cv2.warpAffine(image, motion.matrix(image_center(width, height))[:2],
                           (width, height), borderMode=cv2.BORDER_REFLECT)
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]], float)
    matrix = motion.matrix(image_center(width, height))
    expected = np.linalg.norm(corners @ matrix[:2, :2].T + matrix[:2, 2] - corners, axis=1).max()
    assert jolts.frame_step(image, moved) == pytest.approx(expected, abs=0.3)
    meter = jolts.StepMeter(max_side=320)
    for frame in (image, moved, moved):
        meter.add(frame)
    assert meter.steps[0] == pytest.approx(expected, abs=0.6)
    assert meter.steps[1] == pytest.approx(0.0, abs=0.3)


def test_jolt_count_counts_only_steps_well_over_the_input():
    """A jolt is an output step more than 2 px over the input's; unfitted pairs do not count."""
    assert jolts.jolt_count([1.0, 5.0, 3.0, math.nan], [3.5, 5.0, 1.0, 9.0]) == 1
    assert jolts.jolt_count([1.0, 1.0], [4.0]) == 1
