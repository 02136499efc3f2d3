"""
A deterministic shaky drone-like sequence with its ground truth.

A textured scene is filmed by a camera that follows a smooth intended path (a slow pan with a
gentle weave, roll and zoom) plus drone jitter: propeller-rate vibration, aliased to high
frame-rate frequencies, a roll wobble and a little noise. A lossy link adds freeze bursts (the
last frame repeated, after which the camera has moved on by a jump) and dropped frames (a stamp
gap). Frames are rendered on demand, so a long sequence costs no memory.
"""

from dataclasses import dataclass
import math
import struct
from typing import Dict, Iterator, List, Sequence, Tuple
import zlib

import cv2
import numpy as np

from ..core.config import FreezeConfig
from ..core.geometry import image_center, Motion

_NOISE_FIELDS = 7
MOTIONS = ('steady', 'weave')  # the intended paths a ShakySequence can follow


@dataclass(frozen=True)
class FreezeBurst:
    """``length`` frames repeat the frame before ``start``; then the camera jumps by ``jump``."""

    start: int
    length: int
    jump: Motion


@dataclass(frozen=True)
class Drop:
    """``count`` frames are lost before output frame ``start``: its stamp jumps."""

    start: int
    count: int


class ShakySequence:
    """A generated sequence: ``frame(i)``, ``stamps`` and the truth for every output frame."""

    def __init__(self, width: int = 640, height: int = 480, frames: int = 200,
                 fps: float = 30.0, seed: int = 1, jitter_px: float = 4.0,
                 bursts: Sequence[FreezeBurst] = (), drops: Sequence[Drop] = (),
                 channels: int = 3, noise: float = 1.0, motion: str = 'weave') -> None:
        """
        Lay out the sequence and its truth.

        :param width: frame width in pixels
        :param height: frame height in pixels
        :param frames: number of frames delivered (after drops)
        :param fps: nominal frame rate
        :param seed: random seed; the same seed gives the same sequence
        :param jitter_px: amplitude of the translational jitter, pixels at 640 wide
        :param bursts: freeze bursts to inject
        :param drops: dropped-frame gaps to inject
        :param channels: 1 (mono8) or 3 (bgr8)
        :param noise: standard deviation of the sensor noise, grey levels
        :param motion: the intended path: ``weave``, a slow pan with a gentle weave, roll and
            zoom; or ``steady``, the same pan alone (the setting in which the all-samples
            intention is the ideal one, as for a drone flying or hovering steadily). The
            jitter, scene, noise and events do not depend on it.
        :raises ValueError: for another ``motion``, or events that do not fit the sequence
        """
        if motion not in MOTIONS:
            raise ValueError(f'motion {motion!r}: use one of {", ".join(MOTIONS)}')
        _check_events(frames, bursts, drops)
        self.width, self.height, self.fps = width, height, fps
        self._rng = np.random.default_rng(seed)
        self._channels = channels
        self._motion = motion
        delivered = _delivered_camera_frames(frames, drops, bursts)
        camera_frames = delivered[-1] + 1
        intended, jitter = self._paths(camera_frames, jitter_px * width / 640.0)
        intended = _with_jumps(intended, delivered, bursts)
        self._shown = _shown_frames(frames, bursts)
        self.stamps = np.array([camera / fps for camera in delivered])
        self.intended_path: List[Motion] = [intended[delivered[i]] for i in range(frames)]
        self.true_path: List[Motion] = [
            Motion.from_vector(intended[delivered[self._shown[i]]].vector()
                               + jitter[delivered[self._shown[i]]]) for i in range(frames)]
        self.expected_freezes = _expected_freezes(bursts, drops)
        self._scene, self._scene_offset = self._make_scene()
        self._noise_bank = [
            (self._rng.standard_normal((height, width, 3), dtype=np.float32) * noise)
            .round().astype(np.int16) for _ in range(_NOISE_FIELDS)]

    @property
    def true_inter_frame(self) -> List[Motion]:
        """Return the true ``cur_from_prev`` of every frame (identity for the first)."""
        return [Motion()] + [self.true_path[i - 1].inverse().then(self.true_path[i])
                             for i in range(1, len(self.true_path))]

    def __len__(self) -> int:
        """Return the number of frames."""
        return len(self.true_path)

    def __iter__(self) -> Iterator[Tuple[np.ndarray, float]]:
        """Yield ``(image, stamp)`` for every frame."""
        for index in range(len(self)):
            yield self.frame(index), float(self.stamps[index])

    def frame(self, index: int) -> np.ndarray:
        """
        Render one frame.

        :param index: frame number
        :return: HxWx3 (or HxW) uint8 image
        """
        shown = self._shown[index]
        center = image_center(self.width, self.height)
        frame_from_first = self.true_path[shown].matrix(center)
        first_from_scene = np.array([[1.0, 0.0, -self._scene_offset[0]],
                                     [0.0, 1.0, -self._scene_offset[1]], [0.0, 0.0, 1.0]])
        warp = (frame_from_first @ first_from_scene)[:2]
        image = cv2.warpAffine(self._scene, warp, (self.width, self.height),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        image = cv2.add(image, self._noise_bank[shown % len(self._noise_bank)], dtype=cv2.CV_8U)
        return image if self._channels == 3 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)

    def _paths(self, count: int, amplitude: float) -> Tuple[List[Motion], np.ndarray]:
        k = np.arange(count, dtype=np.float64)
        rng = self._rng
        pan = 1.2 * self.width / 640.0
        if self._motion == 'steady':
            intended = np.stack([np.zeros(count), np.zeros(count), pan * k, np.zeros(count)],
                                axis=1)
        else:
            intended = np.stack([
                0.02 * np.sin(2 * math.pi * k / 400.0),
                0.03 * np.sin(2 * math.pi * k / 300.0),
                pan * k + 20.0 * np.sin(2 * math.pi * k / 250.0),
                15.0 * np.sin(2 * math.pi * k / 180.0 + 1.0)], axis=1)
        jitter = np.zeros((count, 4))
        for column, size in ((0, 0.002), (1, 0.004), (2, amplitude), (3, amplitude)):
            for frequency in rng.uniform(0.2, 0.48, size=3):
                phase = rng.uniform(0, 2 * math.pi)
                jitter[:, column] += size / 2.0 * np.sin(2 * math.pi * frequency * k + phase)
            jitter[:, column] += rng.normal(0.0, size / 10.0, count)
        return [Motion.from_vector(row) for row in intended], jitter

    def _make_scene(self) -> Tuple[np.ndarray, Tuple[float, float]]:
        """Texture a canvas large enough for every frame of the path."""
        corners = np.array([(0, 0), (self.width - 1, 0), (0, self.height - 1),
                            (self.width - 1, self.height - 1)], dtype=np.float64)
        center = image_center(self.width, self.height)
        reach = []
        for motion in self.true_path:
            inverse = motion.inverse().matrix(center)
            reach.append(corners @ inverse[:2, :2].T + inverse[:2, 2])
        reach = np.concatenate(reach)
        low = np.floor(reach.min(axis=0)) - 8
        high = np.ceil(reach.max(axis=0)) + 8
        scene_width, scene_height = int(high[0] - low[0]), int(high[1] - low[1])
        return texture(scene_width, scene_height, self._rng), (-low[0], -low[1])


def _check_events(frames: int, bursts: Sequence[FreezeBurst], drops: Sequence[Drop]) -> None:
    for burst in bursts:
        if burst.start < 1 or burst.start + burst.length >= frames or burst.length < 1:
            raise ValueError(f'a freeze burst needs a frame before it and its jump frame after '
                             f'it: {burst} does not fit in {frames} frames')
    for drop in drops:
        if not 1 <= drop.start < frames or drop.count + 1 <= FreezeConfig().max_stamp_gap:
            raise ValueError(f'a drop must be inside the sequence and lose more than '
                             f'{FreezeConfig().max_stamp_gap - 1:g} frames, so the default '
                             f'freeze.max_stamp_gap flags it: {drop}')


def _delivered_camera_frames(frames: int, drops: Sequence[Drop],
                             bursts: Sequence[FreezeBurst]) -> List[int]:
    """Map each delivered frame to the camera frame it was taken at."""
    lost = {drop.start: drop.count for drop in drops}
    camera, delivered = 0, []
    for index in range(frames):
        camera += lost.get(index, 0)
        delivered.append(camera)
        camera += 1
    return delivered


def _with_jumps(intended: List[Motion], delivered: List[int],
                bursts: Sequence[FreezeBurst]) -> List[Motion]:
    """Add each burst's jump to the intended path from the end of the burst on."""
    result = list(intended)
    for burst in bursts:
        first = delivered[burst.start + burst.length]
        offset = burst.jump.vector()
        for camera in range(first, len(result)):
            result[camera] = Motion.from_vector(result[camera].vector() + offset)
    return result


def _shown_frames(frames: int, bursts: Sequence[FreezeBurst]) -> List[int]:
    shown = list(range(frames))
    for burst in bursts:
        for index in range(burst.start, burst.start + burst.length):
            shown[index] = shown[burst.start - 1]
    return shown


def _expected_freezes(bursts: Sequence[FreezeBurst], drops: Sequence[Drop]) -> Dict[int, str]:
    """Return the frozen frames a correct detector flags, with their reasons."""
    expected = {}
    for burst in bursts:
        for index in range(burst.start, burst.start + burst.length):
            expected[index] = 'repeated_frame'
        jump = burst.jump
        expected[burst.start + burst.length] = (
            'scale' if abs(math.log(jump.scale)) > 0.0 else
            'rotation' if jump.theta else 'translation_x' if jump.tx else 'translation_y')
    for drop in drops:
        expected[drop.start] = 'stamp_gap'
    return expected


def texture(width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """
    Return a scene of multi-octave colour noise and random shapes: corners at every scale.

    :param width: width in pixels
    :param height: height in pixels
    :param rng: the random generator
    :return: HxWx3 uint8
    """
    scene = np.zeros((height, width, 3), np.float32)
    for cell, weight in ((4, 60.0), (16, 70.0), (64, 80.0)):
        small = rng.random((height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        scene += weight * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    scene = np.clip(scene, 0, 255).astype(np.uint8)
    for _ in range(width * height // 2500):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        size = int(rng.integers(4, 30))
        if rng.random() < 0.5:
            cv2.rectangle(scene, (x, y), (x + size, y + size), colour, -1)
        else:
            cv2.circle(scene, (x, y), size // 2, colour, -1)
    return scene


class ForwardFlight:
    """
    A forward flight of any length: the camera zooms into the scene without end.

    The scene is self-similar about its centre (a log-polar texture: the same pattern on
    every octave of radius), so a steady zoom-in can go on for hours while each frame is
    rendered exactly; a featureless disc hides the vanishing point, where the pattern would
    alias. The intended path zooms in by ``zoom_rate`` a frame, pans back and forth and
    rolls gently; drone jitter (vibration, roll wobble, noise) is added. The truth is kept as
    inter-frame motions, which stay bounded however long the flight is.
    """

    def __init__(self, width: int = 160, height: int = 120, fps: float = 30.0,
                 zoom_rate: float = 0.005, jitter_px: float = 1.5, seed: int = 1) -> None:
        """
        Lay out the flight.

        :param width: frame width in pixels
        :param height: frame height in pixels
        :param fps: frame rate
        :param zoom_rate: the intended zoom-in a frame, as a fraction
        :param jitter_px: amplitude of the translational jitter, pixels
        :param seed: random seed; the same seed gives the same flight
        """
        self.width, self.height, self.fps = width, height, fps
        self._log_zoom = math.log1p(zoom_rate)
        rng = np.random.default_rng(seed)
        self._jitter = [(column, size, rng.uniform(0.15, 0.45), rng.uniform(0, 2 * math.pi))
                        for column, size in ((1, 0.003), (2, jitter_px), (3, jitter_px))
                        for _ in range(3)]
        self._noise_bank = [rng.normal(0.0, 1.0, (height, width, 3)).astype(np.float32)
                            for _ in range(_NOISE_FIELDS)]
        self._texture = texture(64, 256, rng).astype(np.float32)
        ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
        self._pixels = (xs - (width - 1) / 2.0, ys - (height - 1) / 2.0)
        self._vanishing_radius = 0.12 * min(width, height)

    def intended(self, index: int) -> np.ndarray:
        """
        Return the intended ``(log_scale, theta, tx, ty)`` of the scene in frame ``index``.

        :param index: frame number
        :return: the intended camera pose, scene to image
        """
        seconds = index / self.fps
        return np.array([index * self._log_zoom, 0.02 * math.sin(2 * math.pi * seconds / 40.0),
                         0.15 * self.width * math.sin(2 * math.pi * seconds / 30.0),
                         0.1 * self.height * math.sin(2 * math.pi * seconds / 47.0)])

    def true(self, index: int) -> np.ndarray:
        """
        Return the true ``(log_scale, theta, tx, ty)``: the intended pose plus the jitter.

        :param index: frame number
        :return: the camera pose the frame was rendered with
        """
        pose = self.intended(index)
        for column, size, frequency, phase in self._jitter:
            pose[column] += size / 2.0 * math.sin(2 * math.pi * frequency * index + phase)
        return pose

    def frame(self, index: int) -> np.ndarray:
        """
        Render one frame.

        :param index: frame number
        :return: HxWx3 uint8 image
        """
        log_scale, theta, tx, ty = self.true(index)
        radius, angle = cv2.cartToPolar(self._pixels[0] - np.float32(tx),
                                        self._pixels[1] - np.float32(ty))
        octave = np.log2(np.maximum(radius, 1e-3)) - np.float32(log_scale / math.log(2.0))
        map_x = (octave - np.floor(octave)) * np.float32(64.0)
        map_y = np.mod(angle - np.float32(theta), np.float32(2 * math.pi)) \
            * np.float32(256.0 / (2 * math.pi))
        image = cv2.remap(self._texture, map_x, map_y, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_WRAP)
        disc = np.clip((radius - self._vanishing_radius) / 4.0, 0.0, 1.0)[..., None]
        image = image * disc + 128.0 * (1.0 - disc) + self._noise_bank[index % _NOISE_FIELDS]
        return np.clip(image, 0, 255).astype(np.uint8)


def pose_step(previous: np.ndarray, current: np.ndarray) -> Motion:
    """
    Return ``cur_from_prev`` between two poses given as ``(log_scale, theta, tx, ty)``.

    A pose maps the scene to the image as ``x - c = exp(log_scale) R(theta) q + t``, so the
    step is ``x' - c = a (x - c - t) + t'`` with ``a`` the change of scale and roll; it stays
    exact however large the poses' scales have grown.

    :param previous: the earlier pose
    :param current: the later pose
    :return: the inter-frame motion
    """
    scale = math.exp(current[0] - previous[0])
    turn = current[1] - previous[1]
    cos, sin = scale * math.cos(turn), scale * math.sin(turn)
    tx, ty = previous[2], previous[3]
    return Motion(scale, turn, current[2] - (cos * tx - sin * ty),
                  current[3] - (sin * tx + cos * ty))


def png_bomb(width: int, height: int) -> bytes:
    """
    Make a valid PNG of black bgr8 pixels: a few hundred bytes per megapixel to send.

    A fault case for image inputs: decoded, it takes ``width x height x 3`` bytes.

    :param width: pixels
    :param height: pixels
    :return: the PNG file's bytes
    """
    packer = zlib.compressobj(9)
    row = bytes(1 + 3 * width)  # filter byte "none", then the row's pixels
    data = b''.join(packer.compress(row) for _ in range(height)) + packer.flush()
    header = struct.pack('>IIBBBBB', width, height, 8, 2, 0, 0, 0)  # 8-bit truecolour
    return (b'\x89PNG\r\n\x1a\n' + _png_chunk(b'IHDR', header) + _png_chunk(b'IDAT', data) +
            _png_chunk(b'IEND', b''))


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    crc = zlib.crc32(kind + body) & 0xFFFFFFFF
    return struct.pack('>I', len(body)) + kind + body + struct.pack('>I', crc)
