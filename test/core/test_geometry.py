"""Similarity motions about the image centre: matrices, inverse, composition, parameters."""

import math

import numpy as np
import pytest

from stabilizer_ros.core import image_center, Motion

MOTIONS = [
    Motion(),
    Motion(tx=5.0),
    Motion(1.05, 0.1, 3.0, -2.0),
    Motion(0.9, -0.7, -12.5, 40.0),
    Motion(1.3, 2.5, 0.0, 7.0),
    Motion(0.5, -3.0, 100.0, -0.25),
]
CENTERS = [(319.5, 239.5), (0.0, 0.0), (959.5, 539.5)]


def assert_same_motion(actual, expected, tolerance=1e-9):
    """Assert two motions have the same parameters."""
    assert actual.scale == pytest.approx(expected.scale, abs=tolerance)
    assert actual.theta == pytest.approx(expected.theta, abs=tolerance)
    assert actual.tx == pytest.approx(expected.tx, abs=tolerance)
    assert actual.ty == pytest.approx(expected.ty, abs=tolerance)


@pytest.mark.parametrize('center', CENTERS)
@pytest.mark.parametrize('motion', MOTIONS)
def test_matrix_follows_the_documented_formula(motion, center):
    """The matrix maps x to c + scale * R(theta) @ (x - c) + (tx, ty)."""
    matrix = motion.matrix(center)
    assert matrix.shape == (3, 3)
    assert matrix.dtype == np.float64
    np.testing.assert_array_equal(matrix[2], [0.0, 0.0, 1.0])
    cos, sin = math.cos(motion.theta), math.sin(motion.theta)
    rotation = np.array([[cos, -sin], [sin, cos]])
    c = np.array(center)
    for point in ([0.0, 0.0], [10.0, -3.0], [640.0, 480.0], center):
        expected = c + motion.scale * rotation @ (np.array(point) - c) + (motion.tx, motion.ty)
        np.testing.assert_allclose(matrix @ [point[0], point[1], 1.0], [*expected, 1.0],
                                   atol=1e-9)


@pytest.mark.parametrize('center', CENTERS)
@pytest.mark.parametrize('motion', MOTIONS)
def test_from_matrix_inverts_matrix(motion, center):
    """A motion survives a round trip through its 3x3 and its 2x3 matrix."""
    assert_same_motion(Motion.from_matrix(motion.matrix(center), center), motion)
    assert_same_motion(Motion.from_matrix(motion.matrix(center)[:2], center), motion)


def test_from_matrix_of_affine_takes_root_of_determinant():
    """An affine matrix with shear and aspect gives scale sqrt(det) and the rotation's angle."""
    center = (100.0, 50.0)
    shear = np.array([[1.2, 0.1, 4.0], [0.0, 0.9, -1.0]])
    motion = Motion.from_matrix(shear, center)
    assert motion.scale == pytest.approx(math.sqrt(1.2 * 0.9))
    assert motion.theta == pytest.approx(math.atan2(0.0 - 0.1, 1.2 + 0.9))
    rotated = Motion(1.0, 0.3).matrix(center)
    rotated[:2, :2] *= [[1.1], [0.9]]
    assert Motion.from_matrix(rotated, center).theta == pytest.approx(0.3, abs=0.02)


@pytest.mark.parametrize('motion', MOTIONS)
def test_inverse_undoes_the_motion(motion):
    """A motion composed with its inverse, either way round, is the identity."""
    assert_same_motion(motion.then(motion.inverse()), Motion())
    assert_same_motion(motion.inverse().then(motion), Motion())
    center = CENTERS[0]
    np.testing.assert_allclose(motion.inverse().matrix(center),
                               np.linalg.inv(motion.matrix(center)), atol=1e-9)


@pytest.mark.parametrize('center', CENTERS)
@pytest.mark.parametrize('second', MOTIONS[2:5])
@pytest.mark.parametrize('first', MOTIONS[1:5])
def test_then_is_the_matrix_product(first, second, center):
    """``first.then(second)`` has the matrix ``second @ first``."""
    np.testing.assert_allclose(first.then(second).matrix(center),
                               second.matrix(center) @ first.matrix(center), atol=1e-9)


def test_then_does_not_wrap_theta():
    """Composed angles add up past pi, so a cumulative path keeps turning smoothly."""
    turn = Motion(theta=2.0)
    assert turn.then(turn).theta == pytest.approx(4.0)
    assert turn.then(turn).then(turn).inverse().theta == pytest.approx(-6.0)


@pytest.mark.parametrize('motion', MOTIONS)
def test_vector_round_trip(motion):
    """The filter-space vector is (log scale, theta, tx, ty) and converts back."""
    vector = motion.vector()
    assert vector.dtype == np.float64
    np.testing.assert_allclose(vector, [math.log(motion.scale), motion.theta, motion.tx,
                                        motion.ty])
    assert_same_motion(Motion.from_vector(vector), motion)
    assert_same_motion(Motion.from_vector(list(vector)), motion)


@pytest.mark.parametrize('motion', MOTIONS)
def test_scaled_interpolates_in_parameter_space(motion):
    """``scaled(0)`` is the identity, ``scaled(1)`` the motion, and halves add up."""
    assert_same_motion(motion.scaled(0.0), Motion())
    assert_same_motion(motion.scaled(1.0), motion)
    half = motion.scaled(0.5)
    np.testing.assert_allclose(2.0 * half.vector(), motion.vector(), atol=1e-12)
    assert half.scale == pytest.approx(math.sqrt(motion.scale))


@pytest.mark.parametrize('width, height', [(640, 480), (1920, 1080), (17, 16)])
def test_image_center(width, height):
    """The centre is ((w-1)/2, (h-1)/2), the fixed point of a roll and zoom."""
    center = image_center(width, height)
    assert center == ((width - 1) / 2.0, (height - 1) / 2.0)
    corners = np.array([[0, 0, 1], [width - 1, 0, 1], [0, height - 1, 1],
                        [width - 1, height - 1, 1]], dtype=np.float64).T
    np.testing.assert_allclose(corners.mean(axis=1)[:2], center)
    roll_zoom = Motion(1.2, 0.4).matrix(center)
    np.testing.assert_allclose(roll_zoom @ [center[0], center[1], 1.0],
                               [center[0], center[1], 1.0], atol=1e-9)
