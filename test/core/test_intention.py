"""The motion intention filter: exact on constant and linear paths, low-pass on jitter."""

import math

import numpy as np
import pytest

from stabilizer_ros.core import IntentionConfig
from stabilizer_ros.core.intention import intention_at

WINDOWS = [(11, 11), (11, 0), (0, 11), (3, 7), (0, 0), (1, 1)]
FILTERS = ['moving_average', 'gaussian']


def stream_intentions(paths, config):
    """Filter every frame of a stream as the stabilizer sees it: with only its window."""
    results = []
    for index in range(len(paths)):
        first = max(0, index - config.window_before)
        last = min(len(paths), index + config.window_after + 1)
        results.append(intention_at(paths[first:last], index - first, config))
    return np.array(results)


@pytest.mark.parametrize('filter_name', FILTERS)
@pytest.mark.parametrize('before, after', WINDOWS)
def test_constant_path_gives_the_constant(before, after, filter_name):
    """A constant path is its own intention everywhere, ends included."""
    config = IntentionConfig(window_before=before, window_after=after, filter=filter_name)
    constant = np.array([0.01, -0.2, 35.0, -12.5])
    paths = np.tile(constant, (40, 1))
    np.testing.assert_allclose(stream_intentions(paths, config), paths, atol=1e-12)


@pytest.mark.parametrize('filter_name', FILTERS)
@pytest.mark.parametrize('before, after', WINDOWS)
def test_linear_path_is_followed_without_lag(before, after, filter_name):
    """A steady pan, roll and zoom is followed exactly, at the stream ends and when causal."""
    config = IntentionConfig(window_before=before, window_after=after, filter=filter_name)
    frames = np.arange(40, dtype=np.float64)[:, None]
    paths = np.array([0.001, 0.1, 5.0, -3.0]) + frames * np.array([0.002, -0.003, 1.5, 0.7])
    np.testing.assert_allclose(stream_intentions(paths, config), paths, atol=1e-9)


def test_whole_path_with_position_cuts_the_window_itself():
    """Given more frames than the window, only the window around the position counts."""
    config = IntentionConfig(window_before=2, window_after=2)
    paths = np.zeros((20, 4))
    paths[0] = paths[19] = 1000.0
    paths[10] = [1.0, 2.0, 3.0, 4.0]
    np.testing.assert_allclose(intention_at(paths, 10, config), paths[8:13].mean(axis=0))
    np.testing.assert_allclose(intention_at(paths, 5, config), np.zeros(4))


def test_complete_centred_window_is_the_plain_mean():
    """On a full centred window the moving average equals the window's mean."""
    config = IntentionConfig()
    rng = np.random.default_rng(3)
    paths = np.cumsum(rng.normal(size=(60, 4)), axis=0)
    for position in (11, 30, 48):
        window = paths[position - 11:position + 12]
        result = intention_at(paths, position, config)
        np.testing.assert_allclose(result, window.mean(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(intention_at(window, 11, config), result, atol=1e-12)


def test_gaussian_centred_window_is_the_weighted_mean():
    """On a full centred window the gaussian filter is a symmetric weighted mean."""
    config = IntentionConfig(filter='gaussian')
    rng = np.random.default_rng(4)
    window = rng.normal(size=(23, 4))
    result = intention_at(window, 11, config)
    assert not np.allclose(result, window.mean(axis=0))
    mirrored = intention_at(window[::-1].copy(), 11, config)
    np.testing.assert_allclose(result, mirrored, atol=1e-12)
    shifted = intention_at(window + 7.0, 11, config)
    np.testing.assert_allclose(shifted, result + 7.0, atol=1e-12)


@pytest.mark.parametrize('filter_name', FILTERS)
def test_high_frequency_jitter_is_attenuated(filter_name):
    """A 0.4 cycle-per-frame sinusoid comes out at less than a fifth of its amplitude."""
    config = IntentionConfig(filter=filter_name)
    frames = np.arange(120, dtype=np.float64)
    wave = np.sin(2 * math.pi * 0.4 * frames + 0.3)
    paths = np.stack([0.01 * wave, 0.02 * wave, 4.0 * wave, 3.0 * wave], axis=1)
    filtered = stream_intentions(paths, config)[11:-11]
    input_amplitude = np.abs(paths[11:-11]).max(axis=0)
    output_amplitude = np.abs(filtered).max(axis=0)
    assert np.all(output_amplitude * 5.0 < input_amplitude)
