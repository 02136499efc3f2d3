"""Helpers for tests over real rclpy and Fast DDS: a private context, a peer node, waiting."""

import array
import os
import threading
import time
from typing import Any, Callable, Dict, List, Optional
import uuid

import numpy as np
import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from stabilizer_ros.bridge import conversions


def private_domain_id() -> int:
    """Return a DDS domain for this test process, so parallel runs do not hear each other."""
    return 40 + os.getpid() % 50


def image_message(image: np.ndarray, stamp: float, encoding: str = 'bgr8',
                  frame_id: str = 'camera') -> Image:
    """
    Build an Image message holding ``image`` (little-endian, tightly packed).

    :param image: the pixels, in the layout ``encoding`` has for the core
    :param stamp: seconds
    :param encoding: ROS encoding
    :param frame_id: header frame
    :return: the message
    """
    height, width, step, data = conversions.array_to_image_fields(image, encoding)
    msg = Image(height=height, width=width, encoding=encoding, step=step, is_bigendian=0)
    msg.header.frame_id = frame_id
    set_stamp(msg.header, stamp)
    msg.data = array.array('B', data.tobytes())
    return msg


def camera_info_message(k: np.ndarray, stamp: float, width: int, height: int,
                        frame_id: str = 'camera') -> CameraInfo:
    """
    Build the CameraInfo of a rectified pinhole camera: ``D`` zero, ``R`` identity, ``P = [K|0]``.

    :param k: 3x3 intrinsics
    :param stamp: seconds
    :param width: image width
    :param height: image height
    :param frame_id: header frame
    :return: the message
    """
    msg = CameraInfo(width=width, height=height, distortion_model='plumb_bob')
    msg.header.frame_id = frame_id
    set_stamp(msg.header, stamp)
    msg.d = [0.0] * 5
    msg.k = np.asarray(k, dtype=np.float64).ravel()
    msg.r = np.eye(3).ravel()
    msg.p = np.hstack((k, np.zeros((3, 1)))).ravel()
    return msg


def set_stamp(header: Any, stamp: float) -> None:
    """
    Set a header's stamp from seconds.

    :param header: std_msgs/Header
    :param stamp: seconds, non-negative
    """
    nanoseconds = round(stamp * 1e9)
    header.stamp.sec, header.stamp.nanosec = divmod(nanoseconds, 1_000_000_000)


def node_status(diagnostics: List[Any], node: Node) -> Dict[str, str]:
    """
    Return the key/values of a node's latest ``/diagnostics`` status (empty before one).

    :param diagnostics: the ``DiagnosticArray`` messages recorded so far
    :param node: the node, known by its fully qualified name as its ``hardware_id``
    :return: the latest status's values
    """
    ours = [msg.status[0] for msg in list(diagnostics)
            if msg.status[0].hardware_id == node.get_fully_qualified_name()]
    return {pair.key: pair.value for pair in ours[-1].values} if ours else {}


def wait_until(condition: Callable[[], bool], timeout: float = 20.0) -> bool:
    """
    Poll ``condition`` until it holds or ``timeout`` seconds pass.

    :param condition: the test
    :param timeout: seconds
    :return: whether it held
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


class RosHarness:
    """
    A private rclpy context with a peer node that publishes and records, spun in a thread.

    Everything lives in a namespace of its own, so test runs on one host never cross.
    """

    def __init__(self, domain_id: Optional[int] = None) -> None:
        """
        Start the context and the executor.

        :param domain_id: DDS domain (a private one by default)
        """
        self.namespace = f'/test_{uuid.uuid4().hex[:10]}'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id or private_domain_id())
        self.peer = Node('test_peer', namespace=self.namespace, context=self.context)
        self._nodes: List[Node] = []
        self.received: Dict[str, List[Any]] = {}
        self._lock = threading.Lock()
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.peer)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def add_node(self, node: Node) -> Node:
        """
        Spin another node of this context.

        :param node: the node
        :return: the node
        """
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def publisher(self, msg_type: Any, topic: str, reliable: bool = True, depth: int = 100):
        """
        Create a publisher on the peer node.

        :param msg_type: message class
        :param topic: topic name
        :param reliable: reliability of the publisher
        :param depth: history depth
        :return: the publisher
        """
        reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
        return self.peer.create_publisher(msg_type, topic,
                                          QoSProfile(depth=depth, reliability=reliability))

    def subscribed_publisher(self, msg_type: Any, topic: str, timeout: float = 20.0):
        """
        Create a reliable publisher and wait until a subscriber (the node under test) matches it.

        :param msg_type: message class
        :param topic: topic name
        :param timeout: seconds to wait
        :return: the publisher
        """
        publisher = self.publisher(msg_type, topic)
        assert wait_until(lambda: publisher.get_subscription_count() > 0, timeout), \
            f'nothing subscribed {topic} within {timeout:g} s'
        return publisher

    def record(self, msg_type: Any, topic: str) -> List[Any]:
        """
        Subscribe (reliable, deep history) and keep every message received.

        :param msg_type: message class
        :param topic: topic name
        :return: the list that fills up
        """
        messages = self.received.setdefault(topic, [])

        def keep(msg: Any) -> None:
            with self._lock:
                messages.append(msg)

        self.peer.create_subscription(
            msg_type, topic, keep,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        return messages

    def close(self) -> None:
        """Close and destroy the added nodes, stop spinning, and shut the context down."""
        for node in self._nodes:
            if hasattr(node, 'close'):
                node.close(timeout=0.0)
            node.destroy_node()
        self.executor.shutdown()
        self.peer.destroy_node()
        rclpy.try_shutdown(context=self.context)
