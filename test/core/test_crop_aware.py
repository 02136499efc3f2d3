"""The crop-aware intention on generated paths: a shake the crop can hide is held still."""

import numpy as np
import pytest

from stabilizer_ros.core import IntentionConfig
from stabilizer_ros.core.compensation import Compensator
from stabilizer_ros.core.config import CompensationConfig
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


# The camera's steps over fire2's pan (the failed frames' steps interpolated), px a frame.
PAN_STEPS = ((24.9, 5.0), (14.6, -2.1), (12.0, -7.8), (28.2, -2.2), (44.3, 3.5), (55.2, -0.9),
             (52.7, -3.2), (52.1, 4.2), (63.1, -1.0), (68.0, -1.1), (41.7, 6.7), (30.3, -5.9),
             (19.0, -18.5), (21.5, -5.3), (24.0, 7.9), (-2.4, -4.5), (-14.0, -14.6),
             (10.7, 1.2), (16.5, 10.9), (1.9, -5.7), (-1.6, -2.7), (9.9, 8.1), (2.7, 7.3))


@pytest.mark.parametrize('after', [0, 3, 11])
def test_a_fast_pan_is_never_shown_faster_than_it_moved(after):
    """
    The output of a fast pan that starts and ends slowly steps no further than the input.

    The output shows the intention's step magnified by the fixed zoom. The smoothing started
    fire2's pan early (its plan leads the pan into the tube, then lags) and carried it on
    after the camera slowed, so the output stepped up to 20 px further than the camera did
    (jolts). Each step is now held to the camera's; only at the tube's wall, where the
    output must follow the camera, does it show the camera's step magnified by the zoom.
    """
    compensation = CompensationConfig()
    tube = Compensator(compensation, 1280, 720).tube
    steps = np.zeros((len(PAN_STEPS) + 30, 4))
    steps[1:len(PAN_STEPS) + 1, 2:] = PAN_STEPS
    paths = np.cumsum(steps, axis=0)
    config = IntentionConfig(window_after=after)
    intentions = stream_intentions(paths, config, tube)
    output_steps = compensation.zoom * np.hypot(*np.diff(intentions[:, 2:], axis=0).T)
    input_steps = np.hypot(*np.diff(paths[:, 2:], axis=0).T)
    allowed = np.maximum(input_steps + 1.0, compensation.zoom * input_steps)
    assert np.all(output_steps <= allowed + 1e-9)
