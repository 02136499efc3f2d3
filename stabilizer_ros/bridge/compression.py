"""
The stabilized image as a ``sensor_msgs/CompressedImage``, as compressed_image_transport makes it.

The node and ``stabilize_bag`` both build the message here. ``format`` is compressed_image_
transport's: ``<encoding>; jpeg compressed bgr8`` (or ``mono8``), ``<encoding>; png compressed
bgr8`` (or ``bgra8``, or nothing after the space for grey), where ``<encoding>`` is the encoding
its subscriber restores. JPEG holds 8 bits: a 16-bit grey image is scaled to 8 bits first, as
compressed_image_transport does (through cv_bridge); PNG keeps 16 bits.
"""

from typing import Any, Callable, Tuple

import cv2
import numpy as np

from .settings import NodeConfig

TRANSPORT = 'compressed'  # the image_transport sibling: <image topic>/compressed
# Encodings the core sees as BGR(A) without a colour name of their own, and the name the
# compressed_image_transport subscriber must restore them as (its subscriber would label packed
# YUV data decoded to BGR as YUV, and take 8UC3/8UC4 for data in channels it does not convert).
_RESTORED = {'8UC3': 'bgr8', '8UC4': 'bgra8', 'yuv422': 'bgr8', 'uyvy': 'bgr8',
             'yuv422_yuy2': 'bgr8', 'yuyv': 'bgr8'}
_FROM_RGB = {3: cv2.COLOR_RGB2BGR, 4: cv2.COLOR_RGBA2BGRA}
_JPEG_MAX_SIDE = 65500  # libjpeg's JPEG_MAX_DIMENSION


class CompressionError(ValueError):
    """A stabilized image that could not be compressed (the raw one still goes out)."""


def compress(image: np.ndarray, encoding: str, config: NodeConfig) -> Tuple[str, np.ndarray]:
    """
    Encode one stabilized image as JPEG or PNG, as ``config.compressed_format`` asks.

    :param image: the core's output array, in the layout ``encoding`` has for the core
    :param encoding: the image's ROS encoding
    :param config: the node's settings (format, JPEG quality, PNG level)
    :return: the ``format`` string and the encoded bytes (uint8 array)
    :raises CompressionError: when the encoder fails (a JPEG side over 65500 pixels, ...)
    """
    size = f'{image.shape[1]}x{image.shape[0]}'
    what = f'{config.compressed_format} encoding of a {size} {encoding} image'
    if config.compressed_format == 'jpeg' and max(image.shape[:2]) > _JPEG_MAX_SIDE:
        raise CompressionError(f'{what} is impossible: JPEG sides are at most '
                               f'{_JPEG_MAX_SIDE} pixels (png has no such limit)')
    restored = _RESTORED.get(encoding, encoding)
    if encoding.startswith('rgb'):
        image = cv2.cvtColor(image, _FROM_RGB[image.shape[2]])
    if config.compressed_format == 'jpeg':
        target, pixels = _for_jpeg(image)
        extension, options = '.jpg', [cv2.IMWRITE_JPEG_QUALITY, config.compressed_jpeg_quality]
    else:
        target = '' if image.ndim == 2 else 'bgr8' if image.shape[2] == 3 else 'bgra8'
        pixels = image
        extension, options = '.png', [cv2.IMWRITE_PNG_COMPRESSION, config.compressed_png_level]
    try:
        done, data = cv2.imencode(extension, pixels, options)
    except cv2.error as error:
        raise CompressionError(f'{what} failed: {str(error).strip().splitlines()[-1]}') from None
    if not done:
        raise CompressionError(f'{what} failed')
    return f'{restored}; {config.compressed_format} compressed {target}', data.reshape(-1)


def _for_jpeg(image: np.ndarray) -> Tuple[str, np.ndarray]:
    """Return JPEG's target encoding and pixels: 8-bit grey or BGR (alpha dropped)."""
    if image.dtype == np.uint16:
        # cv_bridge's mono16 -> mono8, which compressed_image_transport's JPEG goes through.
        image = np.rint(image * (255.0 / 65535.0)).astype(np.uint8)
    if image.ndim == 2:
        return 'mono8', image
    return 'bgr8', np.ascontiguousarray(image[:, :, :3])


def compressed_message(image: np.ndarray, encoding: str, header: Any, config: NodeConfig,
                       message_class: Any, image_data: Callable[[np.ndarray], Any]) -> Any:
    """
    Build the ``CompressedImage`` of one stabilized frame, stamped with its source header.

    :param image: the core's output array
    :param encoding: its ROS encoding (that of the raw output)
    :param header: the source message's header (copied unchanged)
    :param config: the node's settings (format, JPEG quality, PNG level)
    :param message_class: the library's ``sensor_msgs/CompressedImage`` class
    :param image_data: how the library wants the bytes (:class:`MessageClasses` ``image_data``)
    :return: the message
    :raises CompressionError: when the encoder fails
    """
    form, data = compress(image, encoding, config)
    return message_class(header=header, format=form, data=image_data(data))
