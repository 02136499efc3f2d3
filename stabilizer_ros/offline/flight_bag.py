"""
Record a generated :class:`RotationFlight` as a ROS 2 bag: camera, calibration and gyro.

The bag holds ``/camera/image_raw`` (bgr8), ``/camera/camera_info`` (the flight's ``K``,
rectified) and ``/imu`` (``sensor_msgs/Imu``, FLU, 400 Hz by default), each message logged when
a driver would deliver it: an image 20 ms after its exposure, a gyro sample 1 ms after.
``stabilize_bag --imu-topic /imu`` reads it as a recorded flight.
"""

from pathlib import Path
from typing import Any, Iterator, List, Tuple

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from .stabilize_bag import TYPESTORE
from ..evaluation.gyro_flight import RotationFlight

IMAGE_TOPIC = '/camera/image_raw'
CAMERA_INFO_TOPIC = '/camera/camera_info'
IMU_TOPIC = '/imu'
_IMAGE_LATENCY = 0.020
_IMU_LATENCY = 0.001
_TYPES = {IMAGE_TOPIC: 'sensor_msgs/msg/Image', CAMERA_INFO_TOPIC: 'sensor_msgs/msg/CameraInfo',
          IMU_TOPIC: 'sensor_msgs/msg/Imu'}


def write_flight_bag(flight: RotationFlight, path: Path) -> None:
    """
    Write the flight's frames, calibration and gyro samples into a new ROS 2 bag.

    :param flight: the generated flight
    :param path: the bag folder to create
    """
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connections = {topic: writer.add_connection(topic, kind, typestore=TYPESTORE)
                       for topic, kind in _TYPES.items()}
        for log_time, topic, msg in messages(flight):
            writer.write(connections[topic], log_time,
                         TYPESTORE.serialize_cdr(msg, _TYPES[topic]))


def messages(flight: RotationFlight) -> List[Tuple[int, str, Any]]:
    """
    List what a recorder of the flight would log, in its order (rosbags message classes).

    :param flight: the generated flight
    :return: ``(log time in ns, topic, message)``, by log time
    """
    return sorted(_messages(flight), key=lambda item: item[0])


def _messages(flight: RotationFlight) -> Iterator[Tuple[int, str, Any]]:
    for index, stamp in enumerate(flight.stamps):
        log_time = _nanoseconds(stamp + _IMAGE_LATENCY)
        yield log_time, IMAGE_TOPIC, _image(flight.frame(index), stamp)
        yield log_time + 1, CAMERA_INFO_TOPIC, _camera_info(flight, stamp)
    for stamp, x, y, z in flight.imu:
        true_time = stamp - flight.imu_offset
        if stamp >= 0.0 and true_time + _IMU_LATENCY >= 0.0:
            yield _nanoseconds(true_time + _IMU_LATENCY), IMU_TOPIC, _imu(stamp, (x, y, z))


def _nanoseconds(seconds: float) -> int:
    return round(seconds * 1e9)


def _header(stamp: float, frame_id: str) -> Any:
    types = TYPESTORE.types
    sec, nanosec = divmod(_nanoseconds(stamp), 1_000_000_000)
    return types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame_id)


def _image(image: np.ndarray, stamp: float) -> Any:
    return TYPESTORE.types['sensor_msgs/msg/Image'](
        header=_header(stamp, 'camera_optical'), height=image.shape[0], width=image.shape[1],
        encoding='bgr8', is_bigendian=0, step=image.shape[1] * 3, data=image.reshape(-1))


def _camera_info(flight: RotationFlight, stamp: float) -> Any:
    types = TYPESTORE.types
    roi = types['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                    do_rectify=False)
    k = flight.intrinsics
    return types['sensor_msgs/msg/CameraInfo'](
        header=_header(stamp, 'camera_optical'), height=flight.height, width=flight.width,
        distortion_model='plumb_bob', d=np.zeros(5), k=k.ravel(), r=np.eye(3).ravel(),
        p=np.hstack((k, np.zeros((3, 1)))).ravel(), binning_x=0, binning_y=0, roi=roi)


def _imu(stamp: float, rate: Tuple[float, float, float]) -> Any:
    types = TYPESTORE.types
    vector = types['geometry_msgs/msg/Vector3']
    unknown = np.zeros(9)
    unknown[0] = -1.0  # REP 145: no orientation, no acceleration in this message
    return types['sensor_msgs/msg/Imu'](
        header=_header(stamp, 'base_link'),
        orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=unknown, angular_velocity=vector(x=rate[0], y=rate[1], z=rate[2]),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vector(x=0.0, y=0.0, z=0.0), linear_acceleration_covariance=unknown)
