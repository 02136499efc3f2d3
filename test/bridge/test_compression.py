"""
The compressed output's encoder, on real rosbags message classes (no rclpy).

The expected ``format`` strings are compressed_image_transport's (its CompressedPublisher:
``<encoding>; jpeg compressed bgr8|mono8``, ``<encoding>; png compressed bgr8|bgra8|``), and
every payload is decoded with OpenCV, as its CompressedSubscriber does.
"""

import cv2
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from stabilizer_ros.bridge.compression import compress, compressed_message, CompressionError
from stabilizer_ros.bridge.settings import NodeConfig
from stabilizer_ros.evaluation.synthetic import ShakySequence

ROS2 = get_typestore(Stores.ROS2_JAZZY)
COMPRESSED = 'sensor_msgs/msg/CompressedImage'
JPEG, PNG = NodeConfig(), NodeConfig(compressed_format='png')
# JPEG at the default quality 95: the luma error alone is over 45 dB on these frames, but
# OpenCV's 4:2:0 chroma subsampling smears the synthetic scene's sharp colour edges: 32.0-34.8 dB
# on raw frames of four seeds, 36.0-36.3 on stabilized ones (the zoom's interpolation softens
# them). 30 dB leaves 2 dB of margin and still refuses a neighbouring frame (26.2-28.5 dB).
JPEG_COLOUR_PSNR = 30.0
JPEG_GREY_PSNR = 45.0


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 255.0) -> float:
    """Return the peak signal-to-noise ratio of two images, in dB."""
    error = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float('inf') if error == 0 else 10.0 * np.log10(peak ** 2 / error)


@pytest.fixture(scope='module')
def frame():
    """Give a textured bgr8 frame of the synthetic camera."""
    image, _ = next(iter(ShakySequence(320, 240, 1, seed=3)))
    return image


def decoded(data: np.ndarray) -> np.ndarray:
    """Decode a payload as compressed_image_transport's subscriber does."""
    return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)


@pytest.mark.parametrize('encoding, config, expected', [
    ('bgr8', JPEG, 'bgr8; jpeg compressed bgr8'), ('rgb8', JPEG, 'rgb8; jpeg compressed bgr8'),
    ('bgra8', JPEG, 'bgra8; jpeg compressed bgr8'),
    ('mono8', JPEG, 'mono8; jpeg compressed mono8'),
    ('mono16', JPEG, 'mono16; jpeg compressed mono8'), ('bgr8', PNG, 'bgr8; png compressed bgr8'),
    ('rgba8', PNG, 'rgba8; png compressed bgra8'), ('mono8', PNG, 'mono8; png compressed '),
    ('mono16', PNG, 'mono16; png compressed '), ('16UC1', PNG, '16UC1; png compressed '),
    ('yuv422', JPEG, 'bgr8; jpeg compressed bgr8'), ('yuyv', PNG, 'bgr8; png compressed bgr8'),
    ('8UC3', PNG, 'bgr8; png compressed bgr8'), ('8UC4', JPEG, 'bgra8; jpeg compressed bgr8'),
])
def test_format_is_compressed_image_transports(frame, encoding, config, expected):
    """The format names the encoding its subscriber restores, the codec and what it holds."""
    image = {1: cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), 3: frame,
             4: cv2.cvtColor(frame, cv2.COLOR_BGR2BGRA)}[_channels(encoding)]
    if '16' in encoding:
        image = image.astype(np.uint16) * 257
    form, data = compress(image, encoding, config)
    assert form == expected
    assert data.dtype == np.uint8 and data.ndim == 1 and decoded(data) is not None


def _channels(encoding: str) -> int:
    if encoding.startswith(('mono', '8UC1', '16UC1')):
        return 1
    return 4 if encoding in ('bgra8', 'rgba8', '8UC4') else 3


def test_png_is_exact_in_every_layout(frame):
    """PNG gives back every pixel: colour as BGR(A), 16-bit grey with its 16 bits."""
    grey16 = (cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 251 + 7)
    bgra = cv2.cvtColor(frame, cv2.COLOR_BGR2BGRA)
    bgra[:, :, 3] = np.arange(320, dtype=np.uint8)[None, :]
    assert np.array_equal(decoded(compress(frame, 'bgr8', PNG)[1]), frame)
    assert np.array_equal(decoded(compress(frame[:, :, ::-1].copy(), 'rgb8', PNG)[1]), frame)
    assert np.array_equal(decoded(compress(bgra, 'bgra8', PNG)[1]), bgra)
    restored = decoded(compress(grey16, 'mono16', PNG)[1])
    assert restored.dtype == np.uint16 and np.array_equal(restored, grey16)


@pytest.mark.parametrize('level', [0, 9])
def test_png_level_trades_size_only(frame, level):
    """Any level decodes to the same pixels; level 9 is smaller than level 0."""
    data = compress(frame, 'bgr8', NodeConfig(compressed_format='png',
                                              compressed_png_level=level))[1]
    assert np.array_equal(decoded(data), frame)
    if level == 9:
        stored = compress(frame, 'bgr8', NodeConfig(compressed_format='png',
                                                    compressed_png_level=0))[1]
        assert data.size < stored.size


def test_jpeg_is_close_and_quality_matters(frame):
    """JPEG at the default quality stays within the PSNR bound; a lower quality is smaller."""
    data = compress(frame, 'bgr8', JPEG)[1]
    assert psnr(decoded(data), frame) >= JPEG_COLOUR_PSNR
    rgb = decoded(compress(frame[:, :, ::-1].copy(), 'rgb8', JPEG)[1])
    assert psnr(rgb, frame) >= JPEG_COLOUR_PSNR  # stored as BGR, as the format says
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    assert psnr(decoded(compress(grey, 'mono8', JPEG)[1]), grey) >= JPEG_GREY_PSNR
    low = compress(frame, 'bgr8', NodeConfig(compressed_jpeg_quality=20))[1]
    assert low.size < data.size and psnr(decoded(low), frame) < psnr(decoded(data), frame)


def test_jpeg_of_16_bit_grey_is_its_8_bit_scaling(frame):
    """JPEG holds 8 bits: mono16 is scaled by 255/65535 first, as cv_bridge's mono16 -> mono8."""
    grey16 = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257
    restored = decoded(compress(grey16, 'mono16', JPEG)[1])
    assert restored.dtype == np.uint8
    assert psnr(restored, cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)) >= JPEG_GREY_PSNR


def test_an_image_jpeg_cannot_hold_is_an_error_png_is_not():
    """A side over libjpeg's 65500 pixels is a CompressionError naming the limit."""
    wide = np.zeros((2, 70_000), np.uint8)
    with pytest.raises(CompressionError, match='at most 65500 pixels'):
        compress(wide, 'mono8', JPEG)
    assert np.array_equal(decoded(compress(wide, 'mono8', PNG)[1]), wide)


def test_message_keeps_the_header_through_cdr(frame):
    """The rosbags message holds the header, format and payload a bag reader gets back."""
    stamp = ROS2.types['builtin_interfaces/msg/Time'](sec=12, nanosec=5)
    header = ROS2.types['std_msgs/msg/Header'](stamp=stamp, frame_id='cam')
    msg = compressed_message(frame, 'bgr8', header, PNG, ROS2.types[COMPRESSED], np.array)
    back = ROS2.deserialize_cdr(ROS2.serialize_cdr(msg, COMPRESSED), COMPRESSED)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == \
        (12, 5, 'cam')
    assert back.format == 'bgr8; png compressed bgr8'
    assert np.array_equal(decoded(np.asarray(back.data, np.uint8)), frame)
