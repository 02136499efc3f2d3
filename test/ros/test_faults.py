"""
Fault injection: the stabilizer_node process through a bad camera link, over real Fast DDS.

The test process is the camera: it plays generated 320x240 frames into ``image_raw`` (reliable,
deep history) at a nominal 60 frames/s and injects one kind of fault per case, then all of them
mixed in one run (twice, the second ending with a node restart). It never lets the node fall
further behind than its queue holds: a steady frame waits while too many are in flight (on a
loaded machine), and bursts go at 10x the rate whatever. One node process serves the module
(``flush_timeout`` 0.5 s); a case is over when all its frames have come out. Each case checks
that

- every good frame comes out exactly once, in the order sent, with its stamp, frame_id,
  encoding and size, and pixel for pixel what the core makes of the same input;
- every freeze decision is the core's, and each injected fault carries the right reason;
- the node took in every message sent, counted the bad ones by reason in ``/diagnostics``,
  dropped none, restarted its pipeline where expected, and is still running;
- its RSS (``VmRSS``) stays bounded: the second mixed run peaks no higher than the first.

Frames are told apart by header stamp, cases by frame_id. A stamp going backwards or a change of
size or encoding restarts the pipeline; those frames still come out. When the stabilizer itself
restarts, frames published while no node runs cannot be received: the count is one to one over
the frames a node was there to take (the rest are reported). Should this test's camera itself
pause longer than ``flush_timeout`` (a loaded machine), the node rightly flushes there; such
flushes are accepted only after a measured pause, and reported.

``test_short_soak_in_ci_form`` is the CI form of ``stabilizer_soak``. The camera, the recorders
and the checks are in :mod:`fault_harness`, the cases' streams in :mod:`fault_scenarios`.
"""

from collections import Counter
import os
import subprocess
import sys
from typing import Callable, List

import cv2
from fault_harness import (Bad, Camera, check_case, Diagnostics, digest, Item, Listener, Nodes,
                           Outputs, parse_image, RssSampler, SUMMARY)
from fault_scenarios import (black_featureless_noise, bursts, driver_restart, drops,
                             flush_bursts, frames_of, freeze_bursts, malformed, mixed,
                             node_restart, out_of_order, resolution_and_encoding, sequence, stall)
import numpy as np
import pytest
from rostools import image_message, private_domain_id, RosHarness, set_stamp
from sensor_msgs.msg import CompressedImage

pytestmark = pytest.mark.ros
RSS_ROUND_MARGIN_MIB = 8.0


@pytest.fixture(scope='module')
def ros():
    """Give the module a context on the domain its node processes use."""
    harness = RosHarness(private_domain_id())
    yield harness
    harness.close()


@pytest.fixture(scope='module')
def nodes(ros):
    """Run one stabilizer_node process for the whole module."""
    processes = Nodes(ros)
    yield processes
    for process in [processes.main, *processes.others]:
        process.stop()
    print('\n' + '\n'.join(SUMMARY))


@pytest.fixture(scope='module')
def listener(ros):
    """Give the module a listening node with its own executor."""
    node = Listener(ros)
    yield node
    node.close()


@pytest.fixture(scope='module')
def outputs(listener, nodes):
    """Record the main node's outputs."""
    return Outputs(listener)


@pytest.fixture(scope='module')
def diagnostics(listener):
    """Record /diagnostics."""
    return Diagnostics(listener)


@pytest.fixture(scope='module')
def camera(ros, nodes, outputs, diagnostics):
    """Give the module's camera, subscribed by the node."""
    return Camera(ros, nodes, outputs)


@pytest.fixture(scope='module')
def rss(nodes):
    """Sample the main node's RSS throughout the module."""
    sampler = RssSampler(nodes)
    yield sampler
    sampler.close()


@pytest.mark.slow
def test_freeze_bursts(camera, outputs, diagnostics, nodes, rss):
    """A frame repeated 5, 20 and 60 times: repeats flagged repeated_frame, jumps by axis."""
    result = check_case('freeze_bursts', freeze_bursts(100.0), camera, outputs, diagnostics,
                        nodes, rss, breaks=Counter())
    assert result['frozen'] == {'repeated_frame': 85, 'translation_x': 1,
                                'translation_y': 1, 'rotation': 1}


@pytest.mark.slow
def test_stall_longer_than_flush_timeout(camera, outputs, diagnostics, nodes, rss):
    """The held frames come out during the stall; the stream then resumes as a new one."""
    result = check_case('stall', stall(200.0), camera, outputs, diagnostics, nodes, rss,
                        breaks=Counter())
    assert result['out'] == 60 and result['frozen'] == {}


@pytest.mark.slow
def test_dropped_frames(camera, outputs, diagnostics, nodes, rss):
    """Gaps in the stamps are flagged stamp_gap; nothing else is lost or flagged."""
    result = check_case('drops', drops(300.0), camera, outputs, diagnostics, nodes, rss,
                        breaks=Counter())
    assert result['frozen'] == {'stamp_gap': 2}


@pytest.mark.slow
def test_bursts_at_ten_times_the_rate(camera, outputs, diagnostics, nodes, rss):
    """Frames bunched at 10x the rate queue up and all come out; none is dropped."""
    result = check_case('bursts', bursts(400.0), camera, outputs, diagnostics, nodes, rss,
                        breaks=Counter())
    assert result['out'] == 150 and result['frozen'] == {}


@pytest.mark.slow
def test_out_of_order_and_backwards_stamps(camera, outputs, diagnostics, nodes, rss):
    """Each stamp going back restarts the pipeline; the late frames still come out."""
    result = check_case('out_of_order', out_of_order(500.0), camera, outputs, diagnostics,
                        nodes, rss, breaks=Counter(stamp_backwards=4))
    assert result['out'] == 105


@pytest.mark.slow
def test_resolution_and_encoding_changes(camera, outputs, diagnostics, nodes, rss):
    """Each change of size or pixel layout restarts the pipeline; each frame keeps its own."""
    items = resolution_and_encoding(600.0)
    check_case('resolution', items, camera, outputs, diagnostics, nodes, rss,
               breaks=Counter(size_changed=5))
    layouts = [(encoding, width) for _, encoding, width, *_ in outputs.of('resolution')[0]]
    assert layouts == ([('bgr8', 320)] * 20 + [('bgr8', 160)] * 20 + [('mono8', 320)] * 20 +
                       [('rgb8', 320)] * 20 + [('mono16', 320)] * 20 +
                       [('yuv422', 320)] * 20 + [('bgr8', 320)] * 20)


@pytest.mark.slow
def test_black_featureless_and_noise_frames(camera, outputs, diagnostics, nodes, rss):
    """Frames without features or of noise are frozen (not tracked) and come out."""
    check_case('black', black_featureless_noise(700.0), camera, outputs, diagnostics, nodes,
               rss, breaks=Counter())


@pytest.mark.slow
def test_malformed_messages(camera, outputs, diagnostics, nodes, rss):
    """Every malformed message is counted by reason; every good frame comes out."""
    result = check_case('malformed', malformed(800.0), camera, outputs, diagnostics, nodes,
                        rss, breaks=Counter())
    assert result['rejected'] == {'truncated_data': 2, 'bad_step': 1, 'oversized_data': 1,
                                  'unsupported_encoding': 3, 'zero_size': 2, 'odd_width': 1,
                                  'unusable_image': 1}


@pytest.mark.slow
def test_camera_driver_restart(camera, outputs, diagnostics, nodes, rss):
    """The publisher is destroyed and created again: frames flow again, nothing is lost."""
    result = check_case('driver_restart', driver_restart(900.0), camera, outputs, diagnostics,
                        nodes, rss, breaks=Counter())
    assert result['out'] == 60


@pytest.mark.slow
def test_corrupt_jpeg(ros, listener, nodes, diagnostics):
    """A compressed-input node counts undecodable data and outputs every good JPEG."""
    namespace = f'{nodes.namespace}/jpeg'
    process = nodes.start(namespace, '-p', 'input_compressed:=true')
    nodes.others.append(process)
    jpeg_outputs = Outputs(listener, 'jpeg/')
    camera = Camera(ros, nodes, jpeg_outputs, 'jpeg/image_raw/compressed', CompressedImage)
    shaky = sequence(36, 33)
    ok, data = cv2.imencode('.jpg', shaky.frame(0))
    jpeg = data.tobytes()
    noise = np.random.default_rng(9).integers(0, 256, 5000, dtype=np.uint8).tobytes()

    def compressed(payload: bytes, form: str = 'jpeg') -> Callable[[], CompressedImage]:
        def build() -> CompressedImage:
            msg = CompressedImage(format=form, data=payload)
            set_stamp(msg.header, 1.0)
            return msg
        return build

    corrupt = [Bad(compressed(jpeg[:len(jpeg) * 3 // 10]), 'undecodable_compressed'),
               Bad(compressed(jpeg[:200]), 'undecodable_compressed'),
               Bad(compressed(noise), 'undecodable_compressed'),
               Bad(compressed(jpeg[:2] + noise), 'undecodable_compressed'),
               Bad(compressed(b''), 'undecodable_compressed'),
               Bad(compressed(noise, 'png'), 'undecodable_compressed')]
    items: List[Item] = []
    for index, good in enumerate(frames_of(shaky, 1000.0, encoding='jpeg')):
        items.append(good)
        if index % 6 == 5:
            items.append(corrupt[index // 6])
    result = check_case('jpeg', items, camera, jpeg_outputs, diagnostics, nodes, None,
                        breaks=Counter(), node_name=process.name)
    assert result['rejected'] == {'undecodable_compressed': 6} and result['out'] == 36
    assert {encoding for _, encoding, *_ in jpeg_outputs.of('jpeg')[0]} == {'bgr8'}
    assert process.stop() == 0, process.log()


@pytest.mark.slow
def test_flush_bursts_with_default_transport(ros, listener, nodes, diagnostics):
    """Nineteen flushes of 11 frames at once: no image and no per-frame message is lost."""
    namespace = f'{nodes.namespace}/defaults'
    env = {key: value for key, value in nodes.env.items()
           if key != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
    process = nodes.start(namespace, env=env)
    nodes.others.append(process)
    burst_outputs = Outputs(listener, 'defaults/')
    camera = Camera(ros, nodes, burst_outputs, 'defaults/image_raw')
    result = check_case('flush_bursts', flush_bursts(1200.0), camera, burst_outputs,
                        diagnostics, nodes, None, breaks=Counter(stamp_backwards=19),
                        node_name=process.name)
    assert result['out'] == 300
    assert process.stop() == 0, process.log()


@pytest.mark.slow
def test_stabilizer_restart_while_the_camera_keeps_going(camera, outputs, diagnostics, nodes,
                                                         rss):
    """SIGINT flushes what the node took; a new node takes every frame once it subscribed."""
    result = check_case('node_restart', node_restart(1100.0), camera, outputs, diagnostics,
                        nodes, None)
    assert result['taken_by_new_node'] >= 40 and result['frozen'] == {}


@pytest.mark.slow
def test_all_faults_mixed(camera, outputs, diagnostics, nodes, rss):
    """All faults in one stream, twice: nothing lost, the second run peaks no higher in RSS."""
    first = check_case('mixed_1', mixed(2000.0, False), camera, outputs, diagnostics, nodes,
                       rss)
    second = check_case('mixed_2', mixed(4000.0, True), camera, outputs, diagnostics, nodes,
                        rss)
    assert second['rss_peak_mib'] <= first['rss_peak_mib'] + RSS_ROUND_MARGIN_MIB
    assert second['taken_by_new_node'] >= 40


def test_raw_image_parsing_reads_what_rclpy_serializes():
    """The recorder's CDR reader gets the fields rclpy would deserialize."""
    from rclpy.serialization import serialize_message
    image = np.arange(7 * 5 * 3, dtype=np.uint8).reshape(5, 7, 3)
    for frame_id in ('', 'a', 'abcd', 'camera_frame'):
        msg = image_message(image, 12.000000345, 'rgb8', frame_id)
        assert parse_image(serialize_message(msg)) == (
            frame_id, 12_000_000_345, 'rgb8', 7, 5, digest(image.tobytes()))


@pytest.mark.slow
def test_short_soak_in_ci_form():
    """
    stabilizer_soak, CI form: 320x240 bgr8 at 30 fps for 21 s, all out, RSS flat.

    Not 720p: a CI machine of this kind measured 8 ms for one 720p warpAffine (the reference
    figure is 3 ms) and, on a slow moment of its host, 28 ms a frame in the node at 640x480;
    there neither this package nor its previous release keeps up with 720p at 30 fps. The
    test asserts the behaviour (every frame out, memory flat) at a load such a machine
    carries; ``stabilizer_soak`` measures 720p and more.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()))
    run = subprocess.run(
        [sys.executable, '-m', 'stabilizer_ros.bench.soak', '--size', '320x240', '--fps', '30',
         '--minutes', '0.35', '--interval', '4'], env=env, capture_output=True, text=True,
        timeout=240)
    print(run.stdout[-3000:])
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert 'verdict: PASS' in run.stdout
    assert 'sustained cam0: 630 in, 630 out' in run.stdout
