"""Inter-frame motion estimation: features, matching and the RANSAC model fit."""

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import StrEnum
import functools
from typing import Optional, Tuple

import cv2
import numpy as np

from .config import EstimationConfig
from .geometry import IDENTITY, image_center, Motion, scaled_homography


class EstimateStatus(StrEnum):
    """How an estimate came about: measured, or why there is no measurement."""

    OK = 'ok'
    FIRST_FRAME = 'first_frame'
    REPEATED = 'repeated_frame'
    TOO_FEW_FEATURES = 'too_few_features'
    FIT_FAILED = 'fit_failed'


_MIN_SAMPLE = {'translation': 1, 'similarity': 2, 'affine': 3}
_LK_WINDOW = (9, 9)
_LK_LEVELS = 3
_LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 10, 0.03)
_FORWARD_BACKWARD_LIMIT = 0.5  # estimation-image pixels
_REDETECT_FRACTION = 0.5
_KEEP_FRACTION = 0.8
_RATIO_TEST = 0.8
_TRANSLATION_HYPOTHESES = 200


@dataclass(frozen=True)
class MotionEstimate:
    """
    One inter-frame measurement: ``motion`` is ``cur_from_prev`` at full resolution.

    ``span`` is how many frame steps it spans: 1, or more when the frames before it failed
    without features and it was measured from the last frame that had some (``motion`` is
    then ``cur_from_that_frame``).
    """

    motion: Motion
    inliers: int
    inlier_ratio: float
    status: str
    span: int = 1


FIRST_FRAME = MotionEstimate(IDENTITY, 0, 0.0, EstimateStatus.FIRST_FRAME)
REPEATED = MotionEstimate(IDENTITY, 0, 0.0, EstimateStatus.REPEATED)


def to_estimation_grey(image: np.ndarray, scale: float) -> np.ndarray:
    """
    Return the 8-bit grey copy, downscaled by ``scale``, that motion is estimated on.

    Channel order does not matter for estimation, so 3 and 4 channels are read as BGR(A).
    16-bit images are stretched from their own minimum to maximum. The grey conversion comes
    first, so that only one channel is downscaled.

    :param image: HxW, HxWx1, HxWx3 or HxWx4 array, uint8 or uint16
    :param scale: downscale factor in (0, 1]
    :return: HxW uint8 array
    """
    if image.ndim == 3 and image.shape[2] == 3:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif image.ndim == 3 and image.shape[2] == 4:
        grey = cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    else:
        grey = image.reshape(image.shape[:2])
    if scale < 1.0:
        height, width = grey.shape
        size = (max(16, round(width * scale)), max(16, round(height * scale)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    if grey.dtype != np.uint8:
        grey = cv2.normalize(grey, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)
    return grey


def fit_model(prev_points: np.ndarray, cur_points: np.ndarray, model: str,
              threshold: float) -> Tuple[Optional[np.ndarray], np.ndarray]:
    """
    Fit ``cur_from_prev`` to point pairs with RANSAC.

    :param prev_points: Nx2 float32 points in the previous image
    :param cur_points: Nx2 float32 matching points in the current image
    :param model: ``similarity``, ``translation`` or ``affine``
    :param threshold: inlier distance in the points' pixels
    :return: 2x3 float64 matrix (or None when the fit failed) and the Nx1 boolean inlier mask
    """
    if model == 'translation':
        return _fit_translation(prev_points, cur_points, threshold)
    fit = cv2.estimateAffinePartial2D if model == 'similarity' else cv2.estimateAffine2D
    matrix, mask = fit(prev_points, cur_points, method=cv2.RANSAC,
                       ransacReprojThreshold=threshold, maxIters=500, confidence=0.995,
                       refineIters=10)
    if matrix is None or mask is None:
        return None, np.zeros(len(prev_points), dtype=bool)
    return matrix, mask.ravel().astype(bool)


def _fit_translation(prev_points: np.ndarray, cur_points: np.ndarray,
                     threshold: float) -> Tuple[Optional[np.ndarray], np.ndarray]:
    """Try evenly spread pairs' shifts as hypotheses; refine on the best one's inliers."""
    shifts = (cur_points - prev_points).astype(np.float64)
    step = max(1, len(shifts) // _TRANSLATION_HYPOTHESES)
    distance = np.linalg.norm(shifts[::step, None, :] - shifts[None, :, :], axis=2)
    support = distance < threshold
    inliers = support[np.argmax(support.sum(axis=1))]
    tx, ty = shifts[inliers].mean(axis=0)
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty]]), inliers


class MotionEstimator(ABC):
    """
    Measure ``cur_from_prev`` between consecutive estimation images.

    The reference image is the last one that had features: a black or featureless frame is
    measured as failed and skipped, so the next frame is measured against the frame before it.
    """

    def __init__(self, config: EstimationConfig) -> None:
        """
        Set up the estimator.

        :param config: the estimation configuration
        :raises ValueError: when the method is not available in this OpenCV build
        """
        self._config = config
        self._reference_size: Optional[Tuple[int, int]] = None
        self._full_size: Optional[Tuple[int, int]] = None
        # The last fit's inlier pairs (previous, current), Nx2 full-resolution pixels; None
        # when it failed.
        self.matches: Optional[Tuple[np.ndarray, np.ndarray]] = None
        # How many frames failed since the reference image: the next estimate spans one more.
        self._skipped = 0

    def start(self, grey: np.ndarray, full_size: Tuple[int, int]) -> None:
        """
        Begin a stream with its first estimation image.

        :param grey: the estimation image of the first frame
        :param full_size: ``(width, height)`` of the full-resolution frames
        """
        self._full_size = full_size
        self._skipped = 0
        self._set_reference(grey)

    @abstractmethod
    def estimate(self, grey: np.ndarray, prior: Optional[np.ndarray] = None) -> MotionEstimate:
        """
        Measure the motion from the reference image to ``grey`` and make ``grey`` the reference.

        :param grey: the estimation image of the current frame
        :param prior: a predicted 3x3 ``cur_from_prev`` homography in full-resolution pixels
            (the gyro's), or None
        :return: the estimate, in full-resolution pixels
        """

    def repeated(self) -> None:
        """Note a frame not measured as it repeats the last: a failed frame's repeat fails too."""
        if self._skipped:
            self._skipped += 1

    @abstractmethod
    def _set_reference(self, grey: np.ndarray) -> None:
        """Make ``grey`` the reference image without measuring anything."""

    def _result(self, prev_points: np.ndarray, cur_points: np.ndarray,
                grey: np.ndarray) -> Tuple[MotionEstimate, np.ndarray]:
        """Fit the model and express it at full resolution about the image centre."""
        count = len(prev_points)
        self.matches = None
        if count < _MIN_SAMPLE[self._config.model]:
            few = MotionEstimate(IDENTITY, 0, 0.0, EstimateStatus.TOO_FEW_FEATURES)
            return few, np.zeros(0, bool)
        small_height, small_width = grey.shape
        full_width, full_height = self._full_size
        threshold = self._config.ransac_threshold * small_width / full_width
        matrix, inliers = fit_model(prev_points, cur_points, self._config.model, threshold)
        if matrix is None:
            return MotionEstimate(IDENTITY, 0, 0.0, EstimateStatus.FIT_FAILED), inliers
        small = Motion.from_matrix(matrix, image_center(small_width, small_height))
        motion = Motion(small.scale, small.theta, small.tx * full_width / small_width,
                        small.ty * full_height / small_height)
        count_in = int(inliers.sum())
        factors = np.array((full_width / small_width, full_height / small_height))
        self.matches = (prev_points[inliers] * factors, cur_points[inliers] * factors)
        return MotionEstimate(motion, count_in, count_in / count, EstimateStatus.OK,
                              self._skipped + 1), inliers

    def _moved_reference(self, moved: bool) -> None:
        """Count the frames since the reference image: none when it moved to this one."""
        self._skipped = 0 if moved else self._skipped + 1


class KltEstimator(MotionEstimator):
    """goodFeaturesToTrack and pyramidal Lucas-Kanade with a forward-backward check."""

    def __init__(self, config: EstimationConfig) -> None:
        """
        Set up the tracker.

        :param config: the estimation configuration
        """
        super().__init__(config)
        self._grey: Optional[np.ndarray] = None
        self._points = np.zeros((0, 1, 2), np.float32)
        # How many points the last detection found: a frame with few corners is tracked on
        # until a fifth of them are lost, instead of being detected again every frame.
        self._detected = config.max_features

    def estimate(self, grey: np.ndarray, prior: Optional[np.ndarray] = None) -> MotionEstimate:
        """
        Track the reference points into ``grey`` and fit the model.

        :param grey: the estimation image of the current frame
        :param prior: a predicted ``cur_from_prev`` homography (full-resolution pixels): the
            tracks start where it puts the points, so a motion far beyond the pyramid's reach
            is still followed
        :return: the estimate, in full-resolution pixels
        """
        if self._needs_detection():
            self._points = self._detect(self._grey)
            self._detected = len(self._points)
        prev_points, cur_points = self._track(grey, self._small(prior, grey))
        result, inliers = self._result(prev_points, cur_points, grey)
        if result.status == EstimateStatus.OK:
            self._grey, self._points = grey, cur_points[inliers].reshape(-1, 1, 2)
            self._moved_reference(True)
            return result
        detected = self._detect(grey)
        if len(detected) >= _MIN_SAMPLE['affine']:
            self._grey, self._points, self._detected = grey, detected, len(detected)
        self._moved_reference(len(detected) >= _MIN_SAMPLE['affine'])
        return result

    def _set_reference(self, grey: np.ndarray) -> None:
        self._grey = grey
        self._points = np.zeros((0, 1, 2), np.float32)
        self._detected = self._config.max_features

    def _needs_detection(self) -> bool:
        """Tell whether too few points are tracked: under half the most, and a fifth lost."""
        tracked = len(self._points)
        return tracked == 0 or (tracked < _REDETECT_FRACTION * self._config.max_features
                                and tracked < _KEEP_FRACTION * self._detected)

    def _detect(self, grey: np.ndarray) -> np.ndarray:
        """Detect corners on a half-size copy: tracking refines them, and it is 4x cheaper."""
        half = cv2.pyrDown(grey)
        factor = grey.shape[1] / half.shape[1]
        min_distance = max(3.0, min(half.shape) / 25.0)
        corners = cv2.goodFeaturesToTrack(half, self._config.max_features, 0.01, min_distance,
                                          blockSize=3)
        if corners is None:
            return np.zeros((0, 1, 2), np.float32)
        return (corners * factor).astype(np.float32)

    def _small(self, prior: Optional[np.ndarray], grey: np.ndarray) -> Optional[np.ndarray]:
        """Express a full-resolution homography in the estimation image's pixels."""
        if prior is None:
            return None
        return scaled_homography(prior, grey.shape[1] / self._full_size[0])

    def _track(self, grey: np.ndarray,
               prior: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """
        Track the reference points forward, then check each track backward.

        The backward pass starts at the original point and refines on the finest level only:
        a correct track's patch pulls it back within the limit, a lost one's drifts away.
        That is a third of the cost of a second full pyramidal track.
        """
        if len(self._points) == 0:
            return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
        if prior is None:
            forward, status, _ = cv2.calcOpticalFlowPyrLK(
                self._grey, grey, self._points, None, winSize=_LK_WINDOW, maxLevel=_LK_LEVELS,
                criteria=_LK_CRITERIA)
        else:
            start = cv2.perspectiveTransform(self._points, prior).astype(np.float32)
            forward, status, _ = cv2.calcOpticalFlowPyrLK(
                self._grey, grey, self._points, start, winSize=_LK_WINDOW,
                maxLevel=_LK_LEVELS, criteria=_LK_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        backward, back_status, _ = cv2.calcOpticalFlowPyrLK(
            grey, self._grey, forward, self._points.copy(), winSize=_LK_WINDOW, maxLevel=0,
            criteria=_LK_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        drift = (backward - self._points).reshape(-1, 2)
        error = np.hypot(drift[:, 0], drift[:, 1])
        good = (status.ravel() == 1) & (back_status.ravel() == 1) & \
            (error < _FORWARD_BACKWARD_LIMIT)
        return self._points.reshape(-1, 2)[good], forward.reshape(-1, 2)[good]


class DescriptorEstimator(MotionEstimator):
    """ORB, SIFT or SURF keypoints matched by descriptor with Lowe's ratio test."""

    def __init__(self, config: EstimationConfig) -> None:
        """
        Set up the detector and matcher.

        :param config: the estimation configuration
        :raises ValueError: when SURF is asked for and this OpenCV build lacks it
        """
        super().__init__(config)
        self._detector, norm = _descriptor_detector(config)
        self._matcher = cv2.BFMatcher(norm)
        self._keypoints: tuple = ()
        self._descriptors: Optional[np.ndarray] = None

    def estimate(self, grey: np.ndarray, prior: Optional[np.ndarray] = None) -> MotionEstimate:
        """
        Match the current keypoints to the reference's and fit the model.

        :param grey: the estimation image of the current frame
        :param prior: not used: matching by descriptor has no search range to guide
        :return: the estimate, in full-resolution pixels
        """
        keypoints, descriptors = self._detector.detectAndCompute(grey, None)
        prev_points, cur_points = self._match(keypoints, descriptors)
        result, _ = self._result(prev_points, cur_points, grey)
        moved = descriptors is not None and len(keypoints) >= _MIN_SAMPLE['affine']
        if moved:
            self._keypoints, self._descriptors = keypoints, descriptors
        self._moved_reference(moved)
        return result

    def _set_reference(self, grey: np.ndarray) -> None:
        self._keypoints, self._descriptors = self._detector.detectAndCompute(grey, None)

    def _match(self, keypoints: tuple,
               descriptors: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
        if descriptors is None or self._descriptors is None or len(self._descriptors) < 2 \
                or len(descriptors) < 2:
            return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
        pairs = self._matcher.knnMatch(self._descriptors, descriptors, k=2)
        good = [pair[0] for pair in pairs
                if len(pair) == 2 and pair[0].distance < _RATIO_TEST * pair[1].distance]
        prev_points = np.float32([self._keypoints[m.queryIdx].pt for m in good]).reshape(-1, 2)
        cur_points = np.float32([keypoints[m.trainIdx].pt for m in good]).reshape(-1, 2)
        return prev_points, cur_points


def _descriptor_detector(config: EstimationConfig) -> tuple:
    if config.method == 'orb':
        return cv2.ORB_create(nfeatures=config.max_features), cv2.NORM_HAMMING
    if config.method == 'sift':
        return cv2.SIFT_create(nfeatures=config.max_features), cv2.NORM_L2
    check_available(config)
    return cv2.xfeatures2d.SURF_create(), cv2.NORM_L2


@functools.lru_cache(maxsize=None)
def _surf_available() -> bool:
    """Tell whether this OpenCV build has SURF (only builds with the non-free modules do)."""
    create = getattr(getattr(cv2, 'xfeatures2d', None), 'SURF_create', None)
    try:
        return create is not None and create() is not None
    except cv2.error:
        return False


def check_available(config: EstimationConfig) -> None:
    """
    Check that this OpenCV build has the method ``config.method`` names.

    :param config: the estimation configuration
    :raises ValueError: when it asks for SURF and the build lacks the non-free modules
    """
    if config.method == 'surf' and not _surf_available():
        raise ValueError('estimation.method surf needs an OpenCV build with the non-free '
                         'contrib modules (OPENCV_ENABLE_NONFREE); this one has none: use '
                         'klt, orb or sift')


def make_estimator(config: EstimationConfig) -> MotionEstimator:
    """
    Create the estimator that ``config.method`` names.

    :param config: the estimation configuration
    :return: a fresh estimator
    :raises ValueError: when the method is not available in this OpenCV build
    """
    if config.method == 'klt':
        return KltEstimator(config)
    return DescriptorEstimator(config)
