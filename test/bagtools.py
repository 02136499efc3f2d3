"""Helpers for tests over bags written here with rosbags: image messages, writing, reading."""

from pathlib import Path
from typing import Optional

import cv2
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

ROS2 = get_typestore(Stores.ROS2_JAZZY)
TOPIC = '/cam/image_raw'


def image_msg(types, image: np.ndarray, stamp: float, compressed: bool = False):
    """Build a (compressed) image message of a typestore."""
    t = types.types
    sec, nanosec = divmod(round(stamp * 1e9), 1_000_000_000)
    fields = {'stamp': t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
              'frame_id': 'cam'}
    if 'seq' in [name for name, _ in types.fielddefs['std_msgs/msg/Header'][1]]:
        fields['seq'] = 0
    header = t['std_msgs/msg/Header'](**fields)
    if compressed:
        data = np.frombuffer(cv2.imencode('.jpg', image)[1].tobytes(), np.uint8)
        return t['sensor_msgs/msg/CompressedImage'](header=header, format='jpeg', data=data)
    return t['sensor_msgs/msg/Image'](header=header, height=image.shape[0],
                                      width=image.shape[1], encoding='bgr8', is_bigendian=0,
                                      step=image.shape[1] * 3, data=image.reshape(-1))


def camera_info_msg(types, stamp: float, width: int, height: int, k: np.ndarray):
    """Build a rectified pinhole camera's CameraInfo of a typestore, ``P = [K | 0]``."""
    t = types.types
    sec, nanosec = divmod(round(stamp * 1e9), 1_000_000_000)
    header = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
        sec=sec, nanosec=nanosec), frame_id='cam')
    roi = t['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return t['sensor_msgs/msg/CameraInfo'](
        header=header, height=height, width=width, distortion_model='plumb_bob',
        d=np.zeros(5), k=k.ravel(), r=np.eye(3).ravel(),
        p=np.hstack((k, np.zeros((3, 1)))).ravel(), binning_x=0, binning_y=0, roi=roi)


def write_ros2_bag(path: Path, sequence, storage: str = 'sqlite3', compressed: bool = False,
                   corrupt: tuple = (), topic: str = TOPIC,
                   camera_k: Optional[np.ndarray] = None) -> None:
    """
    Write the sequence and a chatter topic into a ROS 2 bag.

    With ``camera_k`` each frame's CameraInfo follows it on the image topic's sibling.
    """
    msgtype = 'sensor_msgs/msg/CompressedImage' if compressed else 'sensor_msgs/msg/Image'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        images = writer.add_connection(topic, msgtype, typestore=ROS2)
        chatter = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=ROS2)
        info_type = 'sensor_msgs/msg/CameraInfo'
        infos = None if camera_k is None else writer.add_connection(
            topic.rsplit('/', 1)[0] + '/camera_info', info_type, typestore=ROS2)
        for index, (image, stamp) in enumerate(sequence):
            log_time = round(stamp * 1e9)
            raw = ROS2.serialize_cdr(image_msg(ROS2, image, stamp, compressed), msgtype)
            writer.write(images, log_time, raw[:40] if index in corrupt else raw)
            writer.write(chatter, log_time + 1, ROS2.serialize_cdr(
                ROS2.types['std_msgs/msg/String'](data=f'hello {index}'), 'std_msgs/msg/String'))
            if infos is not None:
                writer.write(infos, log_time + 2, ROS2.serialize_cdr(camera_info_msg(
                    ROS2, stamp, image.shape[1], image.shape[0], camera_k), info_type))


def read_topics(path: Path) -> dict:
    """Return every topic's deserialized messages (None where corrupt) and bag times."""
    topics = {}
    with AnyReader([path], default_typestore=ROS2) as reader:
        for connection, log_time, raw in reader.messages():
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except AnyReaderError:
                msg = None
            topics.setdefault(connection.topic, []).append((log_time, msg))
    return topics
