"""
Scenarios of the fault tests: the items each case plays, one kind of fault per case.

Every scenario is a function of ``base``, the stamp (seconds) its first frame gets, returning
the items of :mod:`fault_harness` to play: generated 320x240 frames at the nominal rate with
their expected freeze decisions, and the faults injected among them. :func:`mixed` joins all of
them into one stream.
"""

from typing import Any, Callable, Dict, List, Optional, Sequence

import cv2
from fault_harness import (Bad, DriverRestart, FROZEN, Good, Item, KEPT, LONGEST_BURST,
                           NodeRestart, NOMINAL_FPS, Stall)
import numpy as np
from rostools import image_message
from sensor_msgs.msg import Image
from stabilizer_ros.core import Motion
from stabilizer_ros.evaluation.synthetic import Drop, FreezeBurst, ShakySequence

WIDTH, HEIGHT = 320, 240


def frames_of(sequence: ShakySequence, base: float, indices: Optional[Sequence[int]] = None,
              truths: Optional[Dict[int, str]] = None, **fields: Any) -> List[Good]:
    """Return good frames of a sequence, stamped ``base`` + its stamps."""
    indices = range(len(sequence)) if indices is None else indices
    truths = {} if truths is None else truths
    return [Good(lambda i=i: sequence.frame(i), base + float(sequence.stamps[i]),
                 truth=truths.get(i, KEPT), **fields) for i in indices]


def sequence(frames: int, seed: int, **kwargs: Any) -> ShakySequence:
    """Return a 320x240 sequence at the nominal rate."""
    return ShakySequence(kwargs.pop('width', WIDTH), kwargs.pop('height', HEIGHT), frames,
                         fps=NOMINAL_FPS, seed=seed, **kwargs)


def freeze_bursts(base: float) -> List[Item]:
    """Return the same frame repeated 5, 20 and 60 times, each ending in a jump."""
    shaky = sequence(200, 21, bursts=[FreezeBurst(20, 5, Motion(tx=0.13 * WIDTH)),
                                      FreezeBurst(45, 20, Motion(ty=-0.14 * HEIGHT)),
                                      FreezeBurst(100, 60, Motion(theta=0.12))])
    return frames_of(shaky, base, truths=shaky.expected_freezes)


def stall(base: float) -> List[Item]:
    """Return 30 frames, no frames for 4 x flush_timeout, then 30 more."""
    frames = frames_of(sequence(60, 22), base)
    return frames[:30] + [Stall()] + frames[30:]


def drops(base: float) -> List[Item]:
    """Return a stream with 3 and then 10 frames lost (stamp gaps)."""
    shaky = sequence(90, 23, drops=[Drop(20, 3), Drop(50, 10)])
    return frames_of(shaky, base, truths=shaky.expected_freezes)


def bursts(base: float) -> List[Item]:
    """Return bursts of LONGEST_BURST (30) and 20 frames at 10x the rate (under queue_size)."""
    shaky = sequence(150, 24)
    return [Good(good.render, good.stamp, truth=KEPT,
                 burst=30 <= i < 30 + LONGEST_BURST or 100 <= i < 120)
            for i, good in enumerate(frames_of(shaky, base))]


def out_of_order(base: float) -> List[Item]:
    """Return swapped pairs, a frame three late, and a jump back (a looping bag)."""
    shaky = sequence(90, 25)
    order = list(range(90))
    for index in (20, 45):
        order[index], order[index + 1] = order[index + 1], order[index]
    order[60:65] = [61, 62, 63, 60, 64]
    return frames_of(shaky, base, order) + frames_of(shaky, base - 5.0, range(15))


def resolution_and_encoding(base: float) -> List[Item]:
    """Return blocks of 20 frames: bgr8, 160x120, mono8, rgb8, mono16, yuv422, then bgr8."""
    shaky, small = sequence(140, 26), sequence(20, 27, width=160, height=120)

    def converted(index: int, encoding: str) -> Callable[[], np.ndarray]:
        def render() -> np.ndarray:
            bgr = shaky.frame(index)
            grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
            return {'mono8': grey, 'mono16': grey.astype(np.uint16) * 257,
                    'rgb8': np.ascontiguousarray(bgr[:, :, ::-1])}.get(encoding, bgr)
        return render

    period = 1.0 / NOMINAL_FPS
    items: List[Item] = []
    for block, encoding in enumerate(('bgr8', 'small', 'mono8', 'rgb8', 'mono16', 'yuv422',
                                      'bgr8')):
        for offset in range(20):
            index = block * 20 + offset
            stamp = base + index * period
            if encoding == 'small':
                items.append(Good(lambda i=offset: small.frame(i), stamp, truth=KEPT))
            else:
                items.append(Good(converted(index, encoding), stamp, encoding, truth=KEPT))
    return items


def black_featureless_noise(base: float) -> List[Item]:
    """Return a stream with three black frames, two uniform grey ones and one of noise."""
    shaky = sequence(70, 28)
    frames = frames_of(shaky, base)
    black = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    grey = np.full((HEIGHT, WIDTH, 3), 128, np.uint8)
    noise = np.random.default_rng(5).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    faults = {20: (black, FROZEN), 21: (black, 'repeated_frame'),
              22: (black, 'repeated_frame'), 30: (grey, FROZEN), 31: (grey, 'repeated_frame'),
              40: (noise, FROZEN)}
    for index, (image, truth) in faults.items():
        frames[index] = Good(lambda image=image: image, frames[index].stamp, truth=truth)
    for index in (23, 32, 41, 42):  # the first frames after a fault: the core decides
        frames[index].truth = None
    return frames


def bad_messages(shaky: ShakySequence) -> List[Bad]:
    """Return one malformed message per way of being wrong (stamp 1.0 s)."""
    def message(**changes: Any) -> Callable[[], Image]:
        def build() -> Image:
            msg = image_message(shaky.frame(0), 1.0, frame_id='malformed')
            for key, value in changes.items():
                setattr(msg, key, value)
            return msg
        return build

    size = WIDTH * HEIGHT * 3
    return [
        Bad(message(data=bytes(size // 2)), 'truncated_data'),
        Bad(message(step=WIDTH * 3 + 16), 'truncated_data'),
        Bad(message(step=WIDTH), 'bad_step'),
        Bad(message(data=bytes(size + 7)), 'oversized_data'),
        Bad(message(encoding='32FC1'), 'unsupported_encoding'),
        Bad(message(encoding='bayer_whatever'), 'unsupported_encoding'),
        Bad(message(encoding=''), 'unsupported_encoding'),
        Bad(message(height=0, width=0, step=0, data=b''), 'zero_size'),
        Bad(message(height=HEIGHT, width=0, step=0, data=b''), 'zero_size'),
        Bad(message(encoding='yuv422', width=7, height=2, step=14, data=bytes(28)),
            'odd_width'),
        Bad(message(encoding='mono8', width=8, height=8, step=8, data=bytes(64)),
            'unusable_image'),
    ]


def malformed(base: float) -> List[Item]:
    """Return 44 good frames with a malformed message after every fourth."""
    shaky = sequence(44, 29)
    items: List[Item] = []
    bad = bad_messages(shaky)
    for index, good in enumerate(frames_of(shaky, base)):
        items.append(good)
        if index % 4 == 3:
            items.append(bad[index // 4])
    return items


def driver_restart(base: float) -> List[Item]:
    """Return 30 frames, the driver's publisher destroyed and created again, 30 more."""
    frames = frames_of(sequence(60, 30), base)
    return frames[:30] + [DriverRestart()] + frames[30:]


def node_restart(base: float, barrier: bool = False) -> List[Item]:
    """Return 30 frames, then frames at the nominal rate while the node is restarted."""
    shaky = sequence(2000, 31)
    return frames_of(shaky, base, range(30)) + [NodeRestart(
        lambda k: frames_of(shaky, base, [30 + k])[0], barrier=barrier)]


def flush_bursts(base: float) -> List[Item]:
    """Return 20 blocks of 15 frames, each stamped earlier than the last (a looping bag)."""
    shaky = sequence(300, 34)
    return [item for block in range(20)
            for item in frames_of(shaky, base - block, range(15 * block, 15 * block + 15))]


def mixed(base: float, restart: bool) -> List[Item]:
    """Return every fault in one stream (the node restart last), stamps moving on."""
    parts = (freeze_bursts, bursts, malformed, out_of_order, stall, resolution_and_encoding,
             drops, driver_restart, black_featureless_noise)
    items: List[Item] = []
    for part in parts:
        goods = [item for item in items if isinstance(item, Good)]
        start = (max(good.stamp for good in goods) if goods else base) + 1.0 / NOMINAL_FPS
        new = part(0.0)
        first = min(item.stamp for item in new if isinstance(item, Good))
        shifted = part(start - first)
        for item in [item for item in shifted if isinstance(item, Good)][:2]:
            item.truth = None  # it follows another part's last frame
        items += shifted
    if restart:
        items += [Stall()] + node_restart(base + 1000.0, barrier=True)[-1:]
    return items
