"""
The KLT tracks the fitted metrics read, and the homography fitted to them.

Every pair of frames is tracked afresh at full size: corners (``goodFeaturesToTrack``) of the
first, tracked into the second with pyramidal Lucas-Kanade and kept when tracking back lands
within 1 pixel. This is not the core's :class:`~stabilizer_ros.core.estimation.KltEstimator`:
that one is tuned for speed on the downscaled estimation image (small windows, a one-level
backward check) and carries its points from frame to frame, whereas a metric must measure any
tool's output the same way, without sharing the errors of the estimator it scores.
"""

from typing import Optional, Tuple

import cv2
import numpy as np

from .video_io import to_grey8

MIN_FIT_INLIERS = 10
RANSAC_THRESHOLD = 3.0  # pixels
_FIT_CORNERS = 400
_FIT_QUALITY = 0.01
_FIT_LK_WINDOW = (21, 21)
_FIT_LK_LEVELS = 4
_FIT_LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
_FIT_FORWARD_BACKWARD_LIMIT = 1.0  # pixels


def fit_homography(source: np.ndarray, target: np.ndarray) -> Optional[np.ndarray]:
    """
    Fit the homography ``target_from_source`` between two frames of the same size.

    Corners of ``source`` (``goodFeaturesToTrack``) are tracked into ``target`` with pyramidal
    Lucas-Kanade, kept when tracking back lands within 1 pixel, and fitted with RANSAC
    ``findHomography`` (3 pixel threshold).

    :param source: uint8 grey, BGR or BGRA image (uint16 grey is scaled to 8 bits)
    :param target: image of the same size
    :return: 3x3 float64 pixel matrix normalised to ``H[2, 2] = 1``, or None when fewer than
        ``MIN_FIT_INLIERS`` tracks support it
    :raises ValueError: when the frames differ in size
    """
    pairs = tracked_pairs(source, target)
    if pairs is None:
        return None
    matrix, mask = cv2.findHomography(*pairs, cv2.RANSAC, RANSAC_THRESHOLD, maxIters=2000,
                                      confidence=0.995)
    if matrix is None or mask is None or int(mask.sum()) < MIN_FIT_INLIERS \
            or abs(matrix[2, 2]) < 1e-12:
        return None
    return matrix / matrix[2, 2]


def tracked_pairs(source: np.ndarray,
                  target: np.ndarray) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """
    Track corners of ``source`` into ``target``: the point pairs the fitted metrics use.

    Corners (``goodFeaturesToTrack``) are tracked with pyramidal Lucas-Kanade and kept when
    tracking back lands within 1 pixel.

    :param source: uint8 grey, BGR or BGRA image (uint16 grey is scaled to 8 bits)
    :param target: image of the same size
    :return: Nx2 float32 points in ``source`` and in ``target``, or None when fewer than
        ``MIN_FIT_INLIERS`` were tracked
    :raises ValueError: when the frames differ in size
    """
    first, second = to_grey8(source), to_grey8(target)
    if first.shape != second.shape:
        raise ValueError(f'frames of different sizes: {first.shape} and {second.shape}')
    min_distance = max(4.0, min(first.shape) / 40.0)
    corners = cv2.goodFeaturesToTrack(first, _FIT_CORNERS, _FIT_QUALITY, min_distance,
                                      blockSize=5)
    if corners is None or len(corners) < MIN_FIT_INLIERS:
        return None
    forward, status, _ = cv2.calcOpticalFlowPyrLK(
        first, second, corners, None, winSize=_FIT_LK_WINDOW, maxLevel=_FIT_LK_LEVELS,
        criteria=_FIT_LK_CRITERIA)
    backward, back_status, _ = cv2.calcOpticalFlowPyrLK(
        second, first, forward, None, winSize=_FIT_LK_WINDOW, maxLevel=_FIT_LK_LEVELS,
        criteria=_FIT_LK_CRITERIA)
    error = np.linalg.norm((backward - corners).reshape(-1, 2), axis=1)
    good = (status.ravel() == 1) & (back_status.ravel() == 1) & \
        (error < _FIT_FORWARD_BACKWARD_LIMIT)
    if good.sum() < MIN_FIT_INLIERS:
        return None
    return corners.reshape(-1, 2)[good], forward.reshape(-1, 2)[good]
