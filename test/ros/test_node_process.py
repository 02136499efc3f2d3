"""The stabilizer_node executable as its own process, reached over Fast DDS."""

import os
from pathlib import Path
import signal
import subprocess

import cv2
from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from rostools import image_message, private_domain_id, RosHarness, wait_until
from sensor_msgs.msg import CompressedImage, Image
from stabilizer_ros.bench.processes import node_command, package_file
from stabilizer_ros.bridge import conversions
from stabilizer_ros.evaluation.synthetic import png_bomb, ShakySequence

pytestmark = pytest.mark.ros


@pytest.fixture
def harness():
    """Give the test a context on the domain the node process will use."""
    ros = RosHarness(private_domain_id())
    yield ros
    ros.close()


def start_node(harness: RosHarness, *extra: str) -> subprocess.Popen:
    """Start a stabilizer_node process on the harness's domain, its output in a text pipe."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()))
    return subprocess.Popen(node_command(harness.namespace, *extra), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def call(harness: RosHarness, client, request):
    """Call a service and wait for its answer."""
    assert client.wait_for_service(timeout_sec=20.0), 'the node offers no parameter service'
    future = client.call_async(request)
    assert wait_until(future.done, timeout=10.0)
    return future.result()


@pytest.mark.slow
def test_process_serves_parameters_and_flushes_on_sigint(harness, tmp_path):
    """Frames flow between processes, parameters change over the service, SIGINT flushes."""
    typos = tmp_path / 'typos.yaml'
    typos.write_text('/**:\n  ros__parameters:\n    freeze:\n      max_scal: 1.1\n')
    params = package_file('config', 'stabilizer.yaml')
    process = start_node(harness, '--params-file', str(params),
                         '--params-file', str(typos), '-p', 'flush_timeout:=30.0',
                         '-p', 'intention.window_afer:=3')
    try:
        images = harness.record(Image, 'stabilized/image_raw')
        freezes = harness.record(DiagnosticArray, 'stabilizer/freeze')
        publisher = harness.subscribed_publisher(Image, 'image_raw', timeout=30.0)
        sequence = ShakySequence(320, 240, 30, seed=6)
        for image, stamp in sequence:
            publisher.publish(image_message(image, stamp))
        assert wait_until(lambda: len(images) == 30 - 11), len(images)

        service = f'{harness.namespace}/stabilizer'
        setter = harness.peer.create_client(SetParameters, f'{service}/set_parameters')
        getter = harness.peer.create_client(GetParameters, f'{service}/get_parameters')
        good = call(harness, setter, SetParameters.Request(parameters=[
            Parameter('freeze.max_scale', value=1.2).to_parameter_msg()]))
        assert good.results[0].successful
        bad = call(harness, setter, SetParameters.Request(parameters=[
            Parameter('freeze.min_inliers', value=4000).to_parameter_msg()]))
        assert not bad.results[0].successful
        assert 'freeze.min_inliers' in bad.results[0].reason
        values = call(harness, getter, GetParameters.Request(
            names=['freeze.max_scale', 'freeze.min_inliers'])).values
        assert (values[0].double_value, values[1].integer_value) == (1.2, 12)

        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=30.0) == 0, process.stdout.read()
        output = process.stdout.read()
        for typo in ('freeze.max_scal', 'intention.window_afer'):
            assert f"ignored parameter '{typo}'" in output, output
        assert output.count('ignored parameter') == 2, output
        assert wait_until(lambda: len(images) == 30 and len(freezes) == 30)
        assert [conversions.stamp_seconds(m.header.stamp) for m in images] == \
            pytest.approx(list(sequence.stamps), abs=1e-9)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def peak_rss_mib(pid: int) -> float:
    """Return the peak resident set size (``VmHWM``) of a process, in MiB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            return int(line.split()[1]) / 1024.0
    raise AssertionError(f'no VmHWM for process {pid}')


def compressed_message(data: bytes, stamp: float) -> CompressedImage:
    """Build a CompressedImage holding PNG data."""
    msg = CompressedImage(format='png')
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round(stamp * 1e9), 1_000_000_000)
    msg.data = data
    return msg


BOMB_SIDE = 7000  # over the default max_image_pixels: 147 MB decoded, 0.1 MB sent


@pytest.fixture(scope='module')
def bomb():
    """Give a PNG bomb of BOMB_SIDE x BOMB_SIDE pixels."""
    return png_bomb(BOMB_SIDE, BOMB_SIDE)


@pytest.mark.slow
@pytest.mark.parametrize('limit', [None, BOMB_SIDE * BOMB_SIDE])
def test_decompression_bombs_leave_memory_bounded(harness, bomb, limit):
    """
    PNG bombs between good frames are refused unread; every good frame still comes out.

    The control run allows the bomb's size, so the node decodes it and its peak memory grows by
    the decoded size: the bounded run's check would fail without the limit.
    """
    extra = ['-p', 'input_compressed:=true', '-p', 'flush_timeout:=30.0']
    if limit is not None:
        extra += ['-p', f'max_image_pixels:={limit}']
    process = start_node(harness, *extra)
    try:
        images = harness.record(Image, 'stabilized/image_raw')
        diagnostics = harness.record(DiagnosticArray, '/diagnostics')
        publisher = harness.subscribed_publisher(CompressedImage, 'image_raw/compressed',
                                                 timeout=30.0)
        sequence = ShakySequence(320, 240, 40, seed=9)
        good = [cv2.imencode('.png', image)[1].tobytes() for image, _ in sequence]
        for index in range(20):
            publisher.publish(compressed_message(good[index], index / 30))
        assert wait_until(lambda: len(images) == 20 - 11, timeout=30.0), len(images)
        before = peak_rss_mib(process.pid)
        for index in range(20, 40):
            publisher.publish(compressed_message(good[index], index / 30))
            if index % 4 == 0:
                publisher.publish(compressed_message(bomb, index / 30 + 0.01))
        # Decoded, each bomb is a segment of its own: then only frames 37-39 stay held.
        total, held = (40, 11) if limit is None else (45, 3)
        # All the rest out before the SIGINT: a loaded host takes seconds per decoded bomb
        # (147 MB), longer than the node waits at shutdown for the last frames' acknowledgements.
        assert wait_until(lambda: len(images) >= total - held, timeout=60.0), len(images)
        growth = peak_rss_mib(process.pid) - before
        refused = '5' if limit is None else ''
        assert wait_until(lambda: diagnostics and status_value(
            diagnostics[-1], 'rejected.too_many_pixels') == refused, timeout=10.0)
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=30.0) == 0, process.stdout.read()
        assert wait_until(lambda: len(images) == total), (len(images), process.stdout.read())
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    decoded_mib = BOMB_SIDE * BOMB_SIDE * 3 / 2 ** 20
    if limit is None:
        print(f'peak RSS growth with 5 bombs refused: {growth:.1f} MiB')
        assert growth < decoded_mib / 3, growth
    else:
        print(f'peak RSS growth with 5 bombs decoded: {growth:.1f} MiB')
        assert growth > decoded_mib * 0.8, growth


def status_value(msg: DiagnosticArray, key: str) -> str:
    """Return one value of the node's status in a /diagnostics message ('' when absent)."""
    for status in msg.status:
        for pair in status.values:
            if pair.key == key:
                return pair.value
    return ''
