"""Shared fixtures: small generated sequences and a helper that runs a stabilizer over them."""

import cv2
import pytest

from stabilizer_ros.core import Motion, Stabilizer
from stabilizer_ros.evaluation.synthetic import Drop, FreezeBurst, ShakySequence

SMALL_WIDTH, SMALL_HEIGHT = 320, 240


def run_stabilizer(frames, config=None, stabilizer=None):
    """
    Push every ``(image, stamp)`` of ``frames`` into a stabilizer, then flush it.

    :param frames: iterable of ``(image, stamp)``, such as a :class:`ShakySequence`
    :param config: configuration of a new stabilizer (ignored when ``stabilizer`` is given)
    :param stabilizer: an existing stabilizer to use instead of a new one
    :return: every output frame, in the order they were returned
    """
    stabilizer = stabilizer if stabilizer is not None else Stabilizer(config)
    outputs = []
    for image, stamp in frames:
        outputs.extend(stabilizer.push(image, float(stamp)))
    outputs.extend(stabilizer.flush())
    return outputs


def _injected(kind):
    """Return the freeze bursts and drops of one named test scenario at 320x240."""
    width, height = SMALL_WIDTH, SMALL_HEIGHT
    if kind == 'translation':
        return {'bursts': [FreezeBurst(15, 4, Motion(tx=0.13 * width)),
                           FreezeBurst(40, 6, Motion(ty=-0.14 * height))],
                'drops': [Drop(60, 4)]}
    if kind == 'scale_rotation':
        return {'bursts': [FreezeBurst(20, 3, Motion(scale=1.1)),
                           FreezeBurst(45, 2, Motion(theta=-0.12))],
                'drops': [Drop(30, 3), Drop(65, 10)]}
    return {'bursts': [FreezeBurst(20, 3, Motion(scale=1 / 1.1)),
                       FreezeBurst(45, 2, Motion(theta=0.12)),
                       FreezeBurst(60, 1, Motion(tx=-0.13 * width))]}


@pytest.fixture
def restore_opencv_threads():
    """Undo a tool's cv2.setNumThreads(1) so later tests keep their threads."""
    threads = cv2.getNumThreads()
    yield
    cv2.setNumThreads(threads)


@pytest.fixture(name='run_stabilizer', scope='session')
def run_stabilizer_fixture():
    """Provide :func:`run_stabilizer` to the tests."""
    return run_stabilizer


@pytest.fixture(scope='session')
def shaky_small():
    """Return a clean 320x240 colour sequence of 90 frames."""
    return ShakySequence(SMALL_WIDTH, SMALL_HEIGHT, 90, seed=1)


@pytest.fixture(scope='session')
def shaky_small_frames(shaky_small):
    """Return the rendered ``(image, stamp)`` pairs of :func:`shaky_small`."""
    return list(shaky_small)


@pytest.fixture(scope='session')
def shaky_small_run(shaky_small_frames):
    """Return the outputs of a default stabilizer over :func:`shaky_small`."""
    return run_stabilizer(shaky_small_frames)


@pytest.fixture(scope='session')
def shaky_vga():
    """Return a clean 640x480 colour sequence of 60 frames, for estimation accuracy."""
    return ShakySequence(640, 480, 60, seed=3)


@pytest.fixture(scope='session')
def shaky_vga_frames(shaky_vga):
    """Return the rendered images of :func:`shaky_vga`."""
    return [shaky_vga.frame(index) for index in range(len(shaky_vga))]


@pytest.fixture(scope='session')
def very_shaky_small():
    """Return a 320x240 sequence with three times the usual jitter, for border tests."""
    return ShakySequence(SMALL_WIDTH, SMALL_HEIGHT, 60, seed=2, jitter_px=12.0)


@pytest.fixture(scope='session', params=[
    ('translation', 3), ('translation', 1), ('scale_rotation', 3), ('shrink_roll_pan', 3)],
    ids=lambda param: f'{param[0]}-{"bgr8" if param[1] == 3 else "mono8"}')
def injected_sequence(request):
    """Return an 80-frame 320x240 sequence with freeze bursts (and drops) injected."""
    kind, channels = request.param
    return ShakySequence(SMALL_WIDTH, SMALL_HEIGHT, 80, seed=4, channels=channels,
                         **_injected(kind))


@pytest.fixture(scope='session')
def injected_run(injected_sequence):
    """Return the sequence of :func:`injected_sequence` and a default stabilizer's outputs."""
    return injected_sequence, run_stabilizer(injected_sequence)
