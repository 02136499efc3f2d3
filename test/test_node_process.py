"""The stabilizer_node executable as its own process, reached over Fast DDS."""

import os
from pathlib import Path
import signal
import subprocess

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from rostools import image_message, private_domain_id, RosHarness, wait_until
from sensor_msgs.msg import Image
from stabilizer_ros.bench.processes import node_command
from stabilizer_ros.bridge import conversions
from stabilizer_ros.evaluation.synthetic import ShakySequence

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def harness():
    """Give the test a context on the domain the node process will use."""
    ros = RosHarness(private_domain_id())
    yield ros
    ros.close()


def call(harness: RosHarness, client, request):
    """Call a service and wait for its answer."""
    assert client.wait_for_service(timeout_sec=20.0), 'the node offers no parameter service'
    future = client.call_async(request)
    assert wait_until(future.done, timeout=10.0)
    return future.result()


def test_process_serves_parameters_and_flushes_on_sigint(harness):
    """Frames flow between processes, parameters change over the service, SIGINT flushes."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()))
    process = subprocess.Popen(node_command(harness.namespace, '--params-file',
                                            str(ROOT / 'config' / 'stabilizer.yaml'),
                                            '-p', 'flush_timeout:=30.0'),
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    try:
        images = harness.record(Image, 'image_stabilized')
        freezes = harness.record(DiagnosticArray, 'stabilizer/freeze')
        publisher = harness.publisher(Image, 'image_raw')
        assert wait_until(lambda: publisher.get_subscription_count() > 0, timeout=30.0)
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
        assert wait_until(lambda: len(images) == 30 and len(freezes) == 30)
        assert [conversions.stamp_seconds(m.header.stamp) for m in images] == \
            pytest.approx(list(sequence.stamps), abs=1e-9)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
