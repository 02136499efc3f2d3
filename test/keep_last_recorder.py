"""
A subscriber in a process of its own, as ``ros2 bag record`` is: it prints each image's stamp.

Run as ``python keep_last_recorder.py TOPIC DEPTH`` with ``ROS_DOMAIN_ID`` set: it subscribes
``TOPIC`` reliable with a keep-last history of ``DEPTH``, prints ``ready`` once subscribed,
then each image's stamp in seconds (``stamp_seconds``, exact), one a line, until SIGINT.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from stabilizer_ros.bridge.conversions import stamp_seconds


def main() -> None:
    """Subscribe the topic and print the stamps."""
    topic, depth = sys.argv[1], int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('keep_last_recorder')
    node.create_subscription(
        Image, topic,
        lambda msg: print(repr(stamp_seconds(msg.header.stamp)), flush=True),
        QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
