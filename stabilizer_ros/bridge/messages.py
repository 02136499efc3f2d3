"""
The messages published for one stabilized frame, built the same way for rclpy and rosbags.

The node fills rclpy message classes and ``stabilize_bag`` fills rosbags' classes; both take
keyword constructors with the same field names, so one function builds both and the live and
offline outputs mean the same thing field for field.
"""

from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional

import numpy as np

from . import conversions
from .camera_info import stabilized_calibration
from ..core import image_center, Motion, StabilizedFrame

MOTION_TOPICS = ('motion_intention', 'motion_measured', 'correction')
# The stabilized camera's topics, image_transport siblings in a namespace of their own (as
# image_proc's resize/ is), so its camera_info cannot be mistaken for the camera's.
IMAGE_TOPIC = 'stabilized/image_raw'


@dataclass(frozen=True)
class MessageClasses:
    """The message classes of one library, and how it wants an image's bytes."""

    image: Any
    transform_stamped: Any
    transform: Any
    vector3: Any
    quaternion: Any
    diagnostic_array: Any
    diagnostic_status: Any
    key_value: Any
    camera_info: Any
    image_data: Callable[[np.ndarray], Any]


def frame_messages(frame: StabilizedFrame, header: Any, encoding: str,
                   classes: MessageClasses, name: str, frozen_run: int,
                   frozen_total: int, camera: Optional[Any] = None) -> Dict[str, Any]:
    """
    Build every output message of one frame, stamped with its source header.

    :param frame: the core's output frame
    :param header: the source message's header (copied unchanged)
    :param encoding: the output encoding (that of the source image)
    :param classes: the message classes to fill
    :param name: the freeze status name prefix (the node's name)
    :param frozen_run: length of the frozen run this frame ends (0 when kept)
    :param frozen_total: frames frozen so far, this one included
    :param camera: the camera's ``camera_info`` for this frame, or None
    :return: messages keyed ``image``, the :data:`MOTION_TOPICS`, ``freeze`` and, with a
        ``camera``, ``camera_info``
    """
    height, width, step, data = conversions.array_to_image_fields(frame.image, encoding)
    messages = {'image': classes.image(
        header=header, height=height, width=width, encoding=encoding, is_bigendian=0,
        step=step, data=classes.image_data(data))}
    warp = Motion.from_matrix(frame.warp, image_center(width, height))
    for topic, motion in zip(MOTION_TOPICS, (frame.intention, frame.path, warp)):
        messages[topic] = _transform(header, topic, motion, classes)
    status_class = classes.diagnostic_status
    status = status_class(
        level=status_class.WARN if frame.freeze.frozen else status_class.OK,
        name=f'{name}: freeze', message=frame.freeze.reason if frame.freeze.frozen else 'kept',
        hardware_id=header.frame_id,
        values=[classes.key_value(key=key, value=value) for key, value in
                conversions.freeze_values(frame, frozen_run, frozen_total)])
    messages['freeze'] = classes.diagnostic_array(header=header, status=[status])
    if camera is not None:
        messages['camera_info'] = camera_info_message(header, camera, frame.warp, classes)
    return messages


def camera_info_message(header: Any, camera: Any, warp: np.ndarray,
                        classes: MessageClasses) -> Any:
    """
    Return the stabilized image's camera_info: the camera's, moved by the frame's warp.

    :param header: the frame's header
    :param camera: the camera's ``camera_info``
    :param warp: the frame's 2x3 ``output_from_input`` pixel matrix
    :param classes: the message classes to fill
    :return: the ``sensor_msgs/CameraInfo``
    """
    calibration = stabilized_calibration(camera, warp)
    return classes.camera_info(
        header=header, height=camera.height, width=camera.width,
        distortion_model=camera.distortion_model, d=camera.d,
        k=calibration.k.ravel(), r=calibration.r.ravel(), p=calibration.p.ravel(),
        binning_x=camera.binning_x, binning_y=camera.binning_y, roi=camera.roi)


def _transform(header: Any, topic: str, motion: Motion, classes: MessageClasses) -> Any:
    (x, y, z), (qx, qy, qz, qw) = conversions.motion_fields(motion)
    transform = classes.transform(translation=classes.vector3(x=x, y=y, z=z),
                                  rotation=classes.quaternion(x=qx, y=qy, z=qz, w=qw))
    return classes.transform_stamped(header=header, child_frame_id=f'{header.frame_id}/{topic}',
                                     transform=transform)
