"""``stabilize_bag --compressed``: the compressed image topic, encoded as the node's."""

from bagtools import read_topics, TOPIC, write_ros2_bag
import cv2
import numpy as np
import pytest
from stabilizer_ros.bridge.settings import Settings
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.offline import stabilize_bag as bag_tool

FRAMES = 16
COMPRESSED_TOPIC = '/cam/stabilized/image_raw/compressed'
JPEG_PSNR = 30.0  # the bound test/bridge/test_compression.py justifies for quality 95


@pytest.fixture(scope='module')
def source(tmp_path_factory):
    """Write a short shaky sequence into a bag."""
    path = tmp_path_factory.mktemp('bag') / 'in'
    write_ros2_bag(path, ShakySequence(320, 240, FRAMES, seed=6))
    return path


def decoded_pairs(path):
    """Return each (raw image, compressed message, decoded image) of an output bag."""
    topics = read_topics(path)
    raws = [np.asarray(msg.data).reshape(240, 320, 3)
            for _, msg in topics['/cam/stabilized/image_raw']]
    assert [t for t, _ in topics[COMPRESSED_TOPIC]] == \
        [t for t, _ in topics['/cam/stabilized/image_raw']]
    return [(raw, msg, cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_UNCHANGED))
            for raw, (_, msg) in zip(raws, topics[COMPRESSED_TOPIC])], topics


def test_command_line_writes_the_compressed_topic_as_the_parameters_say(tmp_path, source):
    """--compressed with compressed_format png in the parameters file: every frame, exact."""
    params = tmp_path / 'params.yaml'
    params.write_text('stabilizer:\n  ros__parameters:\n    compressed_format: png\n')
    assert bag_tool.main([str(source), str(tmp_path / 'out'), '--compressed',
                          '--params-file', str(params)]) == 0
    pairs, topics = decoded_pairs(tmp_path / 'out')
    assert len(pairs) == FRAMES
    images = topics['/cam/stabilized/image_raw']
    for (raw, msg, image), (_, raw_msg) in zip(pairs, images):
        assert msg.format == 'bgr8; png compressed bgr8'
        assert (msg.header.stamp, msg.header.frame_id) == \
            (raw_msg.header.stamp, raw_msg.header.frame_id)
        assert np.array_equal(image, raw)


def test_jpeg_by_default_and_nothing_without_the_option(tmp_path, source):
    """JPEG at quality 95 matches each raw frame within the bound; without it, no topic."""
    report = bag_tool.stabilize_bag(source, tmp_path / 'jpeg', settings=Settings(),
                                    compressed=True)
    assert report['frames_compressed'] == FRAMES and report['compression_failed'] == 0
    assert report['output_topics']['compressed'] == COMPRESSED_TOPIC
    pairs, _ = decoded_pairs(tmp_path / 'jpeg')

    def psnr(first, second):
        error = np.mean((first.astype(float) - second.astype(float)) ** 2)
        return 10 * np.log10(255.0 ** 2 / max(error, 1e-12))

    for index, (raw, msg, image) in enumerate(pairs):
        assert msg.format == 'bgr8; jpeg compressed bgr8'
        own = psnr(image, raw)
        assert own >= JPEG_PSNR
        # It matches its own frame better than any other that looks different (through a
        # freeze the output holds still, so neighbours can be near copies of it).
        different = [psnr(image, other) for other, _, _ in pairs if psnr(raw, other) < 40.0]
        assert all(own > score for score in different)
    bag_tool.stabilize_bag(source, tmp_path / 'plain')
    assert COMPRESSED_TOPIC not in read_topics(tmp_path / 'plain')
    assert TOPIC in read_topics(tmp_path / 'plain')
