"""The shared message stream (node and bag tool), without rclpy: rosbags' message classes."""

import cv2
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from stabilizer_ros.bridge.conversions import BadImage, RejectReason
from stabilizer_ros.bridge.stream import ImageStream
from stabilizer_ros.core import Motion, Stabilizer, StabilizerConfig
from stabilizer_ros.evaluation.synthetic import FreezeBurst, png_bomb, ShakySequence

TYPES = get_typestore(Stores.ROS2_JAZZY).types
WINDOW_AFTER = 3


def message(image, index, encoding='bgr8', compressed=False):
    """Build an Image (or CompressedImage) with frame_id naming the frame's index."""
    sec, nanosec = divmod(round(index / 30 * 1e9), 1_000_000_000)
    header = TYPES['std_msgs/msg/Header'](
        stamp=TYPES['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
        frame_id=f'frame{index}')
    if compressed:
        data = np.frombuffer(cv2.imencode('.png', image)[1].tobytes(), np.uint8)
        return TYPES['sensor_msgs/msg/CompressedImage'](header=header, format='png', data=data)
    channels = 1 if image.ndim == 2 else image.shape[2]
    return TYPES['sensor_msgs/msg/Image'](
        header=header, height=image.shape[0], width=image.shape[1], encoding=encoding,
        is_bigendian=0, step=image.shape[1] * channels, data=image.reshape(-1))


@pytest.fixture
def stream():
    """Give a stream over a core that holds WINDOW_AFTER frames."""
    config = StabilizerConfig().with_values({'intention.window_after': WINDOW_AFTER})
    return ImageStream(Stabilizer(config), compressed=False)


def test_each_output_carries_its_own_input(stream):
    """Every output frame comes back with its message's header, encoding, input and extra."""
    sequence = ShakySequence(160, 120, 20, seed=3)
    outputs = []
    for index in range(20):
        outputs += stream.push(message(sequence.frame(index), index), extra=index * 10)
    outputs += stream.flush()
    assert [item.header.frame_id for item in outputs] == [f'frame{i}' for i in range(20)]
    assert [item.extra for item in outputs] == [i * 10 for i in range(20)]
    assert all(item.encoding == 'bgr8' for item in outputs)
    assert all(np.array_equal(item.original, sequence.frame(item.frame.index))
               for item in outputs)


def test_rejected_messages_leave_nothing_behind(stream):
    """A message the decoder or the core refuses raises BadImage and shifts no later pairing."""
    sequence = ShakySequence(160, 120, 12, seed=4)
    outputs = []
    for index in range(12):
        msg = message(sequence.frame(index), index)
        if index == 4:
            msg.data = msg.data[:-7]
            with pytest.raises(BadImage) as truncated:
                stream.push(msg)
            assert truncated.value.reason == RejectReason.TRUNCATED
            continue
        if index == 7:
            msg = message(sequence.frame(index)[:8, :8], index)
            with pytest.raises(BadImage) as refused:
                stream.push(msg)
            assert refused.value.reason == RejectReason.REJECTED_BY_CORE
            continue
        outputs += stream.push(msg)
    outputs += stream.flush()
    expected = [index for index in range(12) if index not in (4, 7)]
    assert [item.header.frame_id for item in outputs] == [f'frame{i}' for i in expected]
    assert [item.frame.stamp for item in outputs] == pytest.approx([i / 30 for i in expected])


def test_freeze_counts_follow_the_output_order(stream):
    """frozen_run counts the frames of the current frozen run, frozen_total all so far."""
    sequence = ShakySequence(160, 120, 40, seed=5, bursts=[FreezeBurst(10, 3, Motion(tx=30.0))])
    outputs = []
    for index in range(40):
        outputs += stream.push(message(sequence.frame(index), index))
    outputs += stream.flush()
    frozen = [item.frame.freeze.frozen for item in outputs]
    run, total = 0, 0
    for item, is_frozen in zip(outputs, frozen):
        run, total = (run + 1 if is_frozen else 0), total + int(is_frozen)
        assert (item.frozen_run, item.frozen_total) == (run, total)
    assert max(item.frozen_run for item in outputs) >= 2


def test_compressed_messages_report_the_decoded_encoding():
    """A PNG of a grey image decodes to mono8, a colour one to bgr8."""
    stream = ImageStream(Stabilizer(StabilizerConfig().with_values(
        {'intention.window_after': 0})), compressed=True)
    sequence = ShakySequence(160, 120, 4, seed=6)
    colour = stream.push(message(sequence.frame(0), 0, compressed=True))
    grey = cv2.cvtColor(sequence.frame(1), cv2.COLOR_BGR2GRAY)
    stream.flush()
    mono = stream.push(message(grey, 1, compressed=True))
    assert [item.encoding for item in colour + mono] == ['bgr8', 'mono8']


def test_decompression_bomb_is_refused_from_its_header():
    """A PNG that decodes past the limit is refused by its header, and so is a raw Image."""
    stream = ImageStream(Stabilizer(StabilizerConfig()), compressed=True, max_pixels=1_000_000)
    bomb = png_bomb(2000, 1000)
    assert len(bomb) < 20_000
    header = TYPES['std_msgs/msg/Header'](stamp=TYPES['builtin_interfaces/msg/Time'](
        sec=1, nanosec=0), frame_id='bomb')
    msg = TYPES['sensor_msgs/msg/CompressedImage'](
        header=header, format='png', data=np.frombuffer(bomb, np.uint8))
    with pytest.raises(BadImage) as refused:
        stream.push(msg)
    assert refused.value.reason == RejectReason.TOO_MANY_PIXELS
    assert '2000x1000' in str(refused.value)
    stream.max_pixels = 2_000_000
    assert stream.push(msg) == [] and stream.sink.frames_in == 1
    raw = ImageStream(Stabilizer(StabilizerConfig()), compressed=False, max_pixels=1_000_000)
    huge = message(np.zeros((16, 16, 3), np.uint8), 0)
    huge.width, huge.height, huge.step = 65500, 65500, 65500 * 3
    with pytest.raises(BadImage) as declared:
        raw.push(huge)
    assert declared.value.reason == RejectReason.TOO_MANY_PIXELS


def test_jpeg_and_png_sizes_come_from_their_headers():
    """compressed_size reads baseline and progressive JPEG and PNG; other data gives None."""
    from stabilizer_ros.bridge.conversions import compressed_size
    image = np.zeros((37, 53, 3), np.uint8)
    for extension, flags in (('.png', []), ('.jpg', []),
                             ('.jpg', [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])):
        assert compressed_size(cv2.imencode(extension, image, flags)[1].tobytes()) == (53, 37)
    assert compressed_size(cv2.imencode('.bmp', image)[1].tobytes()) is None
    assert compressed_size(b'\xff\xd8\xff') is None
