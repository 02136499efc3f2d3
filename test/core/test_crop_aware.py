"""The crop-aware intention on generated paths: a shake the crop can hide is held still."""

import numpy as np

from stabilizer_ros.core import IntentionConfig
from stabilizer_ros.core.intention import CropAwareIntention, Tube

# The tube of a 640x360 frame at the default zoom 1.1 with crop_zoom, about.
TUBE = Tube(0.018, 0.014, lambda log_scale, theta: (29.0, 16.0))


def stream_intentions(paths, config, tube):
    """
    Run the intention over a stream as the stabilizer does, for paths of pure translation.

    Each frame sees its window relative to itself and the two intentions output before it
    (at the start, the earliest one stands for those before it); a translation is relative
    to another by subtraction.
    """
    smoother = CropAwareIntention(config)
    intentions = []
    for index, path in enumerate(paths):
        first = max(0, index - config.window_before)
        last = min(len(paths), index + config.window_after + 1)
        known = intentions[-2:] or [path]
        past = np.array([known[0]] * (2 - len(known)) + known) - path
        relative = smoother.intention(paths[first:last] - path, index - first, past, tube)
        intentions.append(path + relative)
    return np.array(intentions)


def shake(amplitude, swing, pause, count):
    """Return a ty shake: it rests at one side, swings to the other in ``swing`` frames."""
    values, level = [], -amplitude
    while len(values) < count:
        values += [level] * pause
        values += list(level - 2.0 * level * np.arange(1, swing + 1) / swing)
        level = -level
    paths = np.zeros((count, 4))
    paths[:, 3] = values[:count]
    return paths


def test_a_shake_the_tube_can_hide_is_held_still():
    """
    Each swing of a shake looks like a pan over the horizon, yet the output holds still.

    The shake (15 px either side of its centre, 6-frame swings between 6-frame rests) fits in
    the 16 px tube, so nothing makes the intention move; an end band narrowed by the swing's
    speed, as for a lasting pan, made it follow each swing, moving the output while the
    camera rested (the jolts of crop_zoom on 0.mkv).
    """
    paths = shake(15.0, 6, 6, 240)
    intentions = stream_intentions(paths, IntentionConfig(), TUBE)
    steady = slice(30, -30)
    corrections = intentions[steady, 3] - paths[steady, 3]
    output_steps = np.abs(np.diff(intentions[steady, 3]))
    input_steps = np.abs(np.diff(paths[steady, 3]))
    assert np.all(np.abs(corrections) <= 16.0 + 1e-9)
    assert np.sqrt(np.mean(output_steps ** 2)) < 0.1 * np.sqrt(np.mean(input_steps ** 2))
    assert np.max(output_steps - input_steps) < 0.6


def test_a_fast_turn_is_followed_not_ridden_along_the_wall():
    """
    A turn of 900 px in 30 frames, shaken, is followed: its output steadier than the input.

    No crop hides such a turn: the smoothing alone rode the tube's wall through it, the
    output showing the shake, and jumped across as it slowed (J 1.67 over the turn, steps up
    to 9.5 px off the turn's). Following the window's low-pass where the path bends by
    several tubes brings J to about 0.6 and the worst step to 4.7 px.
    """
    count, start, frames = 150, 60, 30
    progress = np.clip((np.arange(count) - start) / frames, 0.0, 1.0)
    turn = 30.0 * frames * (progress - np.sin(2 * np.pi * progress) / (2 * np.pi))
    time = np.arange(count, dtype=np.float64)
    paths = np.zeros((count, 4))
    paths[:, 2] = turn + 3.0 * np.sin(2 * np.pi * time / 7.0) + \
        1.5 * np.sin(2 * np.pi * time / 4.3 + 1.0)
    intentions = stream_intentions(paths, IntentionConfig(), TUBE)
    around = slice(start - 5, start + frames + 5)
    errors = np.diff(intentions[around, 2]) - np.diff(turn[around])
    shake_steps = np.diff(paths[around, 2]) - np.diff(turn[around])
    assert np.sqrt(np.mean(errors ** 2)) < 0.8 * np.sqrt(np.mean(shake_steps ** 2))
    assert np.max(np.abs(errors)) < 6.0
    assert np.all(np.abs(intentions[:, 2] - paths[:, 2]) <= 29.0 + 1e-9)
