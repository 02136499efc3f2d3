"""The motion intention: a low-pass filter of the cumulative camera path."""

import numpy as np

from .config import IntentionConfig


def intention_at(paths: np.ndarray, position: int, config: IntentionConfig) -> np.ndarray:
    """
    Filter the cumulative path around one frame.

    ``paths`` holds the ``(log_scale, theta, tx, ty)`` path of the frames the window can see:
    at most ``window_before`` before ``position`` and ``window_after`` after it. A line is
    fitted through them by weighted least squares and read at ``position``. On a complete
    centred window (the paper's 11 + 11) that is exactly the paper's weighted average; where
    the window is cut at the ends of the stream, or is one-sided by configuration (causal mode),
    the line keeps a steady pan from lagging behind or running ahead, so no frame needs a
    correction larger than its jitter.

    :param paths: Nx4 float64 cumulative path of consecutive frames
    :param position: row of ``paths`` holding the frame to filter for
    :param config: the window sizes and weights
    :return: the intended ``(log_scale, theta, tx, ty)`` for that frame
    """
    first = max(0, position - config.window_before)
    last = min(len(paths) - 1, position + config.window_after)
    offsets = np.arange(first - position, last - position + 1, dtype=np.float64)
    weights = _weights(offsets, config)
    window = paths[first:last + 1]
    total = weights.sum()
    mean_offset = weights @ offsets / total
    mean_value = weights @ window / total
    spread = weights @ (offsets - mean_offset) ** 2
    if spread <= 1e-12:
        return mean_value
    slope = (weights * (offsets - mean_offset)) @ (window - mean_value) / spread
    return mean_value - slope * mean_offset


def _weights(offsets: np.ndarray, config: IntentionConfig) -> np.ndarray:
    if config.filter == 'moving_average':
        return np.ones_like(offsets)
    sigma = max(1.0, (config.window_before + config.window_after) / 4.0)
    return np.exp(-0.5 * (offsets / sigma) ** 2)
