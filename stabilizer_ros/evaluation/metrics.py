"""
Stabilization quality metrics, with their units and references.

The paper's metrics (equation numbers are the paper's):

- ITF, the inter-frame transformation fidelity (eq. 5-7): the mean PSNR (dB) of consecutive
  grey frames, optionally on a centred region so the borders do not count.
- Jitter (eq. 9-10): with ``e_j`` the difference between the derived and the optimal
  (ground-truth or intended) translation of frame j, the RMS (pixels) of its frame-to-frame
  change ``e_j - e_(j-1)``. Taking the change keeps the step a removed jump leaves, and slow
  drift, from counting as jitter. Jitter attenuation is ``J_stabilized / J_original``: below 1
  is better, the paper reaches < 0.1.
- RMSE of estimated against ground-truth global motion (eq. 8), and of the intention filtered
  with an N-sample window against the one filtered with all samples (eq. 11), for each of the
  four parameters: scale (ratio), theta (rad), tx and ty (pixels).

The standard objective metrics of the stabilization literature, from their definitions in
Liu, Yuan, Tan and Sun, "Bundled camera paths for video stabilization", ACM TOG 32(4), 2013,
as later used by DIFRINT (Choi and Kweon, ACM TOG 39(1), 2020) and DUT (Xu et al., IEEE TIP
31, 2022). Each is unitless, in [0, 1], and higher is better:

- Cropping ratio: for every frame, 1 / scale of the homography fitted from the input frame to
  its output frame, clipped to 1, averaged over frames.
- Distortion: for every frame, the smaller over the larger singular value of that homography's
  affine part; the worst (smallest) frame.
- Stability score: the output path (homographies between consecutive output frames,
  accumulated) as translation x, y and rotation angle series; the energy of their 2nd-6th
  frequency components (the DC term being the 1st) over the energy of all components but DC.
  Translation is the smaller of the x and y scores.

Where this departs from the published code (DIFRINT's ``metrics.py``, which DUT reuses):

- Homographies are fitted to KLT tracks (``goodFeaturesToTrack`` and pyramidal Lucas-Kanade
  with a forward-backward check) with RANSAC ``findHomography``, not to SIFT/SURF matches:
  free of the non-free modules and faster; on textured frames it is as accurate.
- Scale is ``sqrt(|det A|)`` of the affine part ``A``, the geometric mean of its singular
  values; the code's ``sqrt(A00 * A11)`` shrinks with rotation (it is ``s cos(theta)``) and so
  reports a rolled frame as zoomed. For a similarity both agree at theta = 0.
- 1 / scale is clipped to 1 per frame, then averaged; the code averages, then clips, so a frame
  that zooms out can hide one that crops (and its running ``1.0 / CR_seq`` re-inverts the
  earlier frames' values at every frame).
- Distortion uses singular values, not eigenvalues: the eigenvalues of a rotated matrix are
  complex and can hide its anisotropy (``diag(1.2, 0.8)`` turned by 90 degrees has two of equal
  modulus); the singular values measure the anisotropic scaling Liu et al. describe, whatever
  the rotation.
- The path is composed in order (``cur_from_first = cur_from_prev @ prev_from_first``; the code
  multiplies the other way round, which only agrees when the steps commute) and read about the
  image centre, as every motion in this package is, so a roll does not show as translation.
  It has one sample per frame, the first frame's being the identity.
- Translation is scored on x and y separately, the score being the smaller: the code scores the
  magnitude ``sqrt(tx^2 + ty^2)``, which folds a path swinging about zero onto itself and so
  doubles its frequencies. Rotation is ``atan2`` of the similarity part, unwrapped (the code
  reads ``atan2(A00, A11)``, about 45 degrees whatever the roll).
- Frequency components are those strictly between DC and Nyquist, ``1 .. (n - 1) // 2``, as in
  the code; the low band is components ``1 .. 5`` of ``numpy.fft.fft``: the code's
  ``fft[1:][:5]``, the 2nd to 6th counting DC as the 1st.
"""

import math
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..core.geometry import Center, image_center, Motion

PARAMETERS = ('scale', 'theta', 'tx', 'ty')
LOW_COMPONENTS = 5
MIN_FIT_INLIERS = 10
JOLT_EXCESS = 2.0  # pixels an output frame step may exceed the input's before it is a jolt
STILL_SIGNAL = 1e-6  # std below which a path series counts as still (pixels or rad)
_FIT_CORNERS = 400
_FIT_QUALITY = 0.01
_FIT_LK_WINDOW = (21, 21)
_FIT_LK_LEVELS = 4
_FIT_LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
_FIT_FORWARD_BACKWARD_LIMIT = 1.0  # pixels
_FIT_RANSAC_THRESHOLD = 3.0  # pixels


def psnr(first: np.ndarray, second: np.ndarray, peak: float = 255.0) -> float:
    """
    Return the peak signal-to-noise ratio of two same-size images, in dB.

    :param first: image
    :param second: image of the same shape
    :param peak: the largest possible pixel value
    :return: PSNR in dB (infinite for identical images)
    """
    error = np.mean((first.astype(np.float64) - second.astype(np.float64)) ** 2)
    return float('inf') if error == 0 else float(10.0 * np.log10(peak ** 2 / error))


def central_region(image: np.ndarray, fraction: float) -> np.ndarray:
    """
    Return the centred crop holding ``fraction`` of the width and of the height.

    :param image: HxW or HxWxC image
    :param fraction: in (0, 1]
    :return: a view of the crop
    """
    height, width = image.shape[:2]
    margin_y, margin_x = round(height * (1 - fraction) / 2), round(width * (1 - fraction) / 2)
    return image[margin_y:height - margin_y, margin_x:width - margin_x]


class ItfMeter:
    """
    Accumulate the ITF of a stream frame by frame (see :func:`itf`).

    A change of frame size starts a new pair, so a resolution change does not count as a pair.
    """

    def __init__(self, region: float = 1.0) -> None:
        """
        Start an empty measurement.

        :param region: fraction of width and height, centred, that counts
        """
        self._region = region
        self._previous: Optional[np.ndarray] = None
        self._values: list = []

    def add(self, frame: np.ndarray) -> None:
        """
        Add the next frame.

        :param frame: uint8 grey, BGR or BGRA image (uint16 grey is scaled to 8 bits)
        """
        grey = _grey8(frame)
        grey = central_region(grey, self._region)
        if self._previous is not None and self._previous.shape == grey.shape:
            value = psnr(self._previous, grey)
            if np.isfinite(value):
                self._values.append(value)
        self._previous = grey

    @property
    def value(self) -> float:
        """Return the mean PSNR so far, dB (NaN before the first counted pair)."""
        return float(np.mean(self._values)) if self._values else float('nan')


def _grey8(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 3 and frame.shape[2] == 4:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY)
    elif frame.ndim == 3 and frame.shape[2] == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    else:
        frame = frame.reshape(frame.shape[:2])
    return (frame >> 8).astype(np.uint8) if frame.dtype == np.uint16 else frame


def itf(frames: Iterable[np.ndarray], region: float = 1.0) -> float:
    """
    Return the inter-frame transformation fidelity: mean PSNR of consecutive grey frames, dB.

    Identical consecutive frames are skipped, since their PSNR is infinite.

    :param frames: the sequence, uint8, grey or BGR
    :param region: fraction of width and height, centred, that counts
    :return: mean PSNR in dB (NaN for fewer than two frames)
    """
    meter = ItfMeter(region)
    for frame in frames:
        meter.add(frame)
    return meter.value


def jitter(derived: Sequence[Motion], optimal: Sequence[Motion],
           frames: Optional[Sequence[int]] = None) -> float:
    """
    Return the RMS translational jitter of a path against the optimal one, in pixels.

    With ``e_j`` the translation of frame j's derived path minus the optimal one, the jitter
    is the RMS of ``e_j - e_(j-1)`` over consecutive frames that both count.

    :param derived: the path the video shows, one motion per frame
    :param optimal: the intended path, one motion per frame
    :param frames: indices of the frames that count (all by default)
    :return: RMS frame-to-frame change of the translation error, pixels
    """
    errors = np.array([(d.tx - o.tx, d.ty - o.ty) for d, o in zip(derived, optimal)])
    counted = np.zeros(len(errors), dtype=bool)
    counted[list(range(len(errors)) if frames is None else frames)] = True
    pairs = counted[1:] & counted[:-1]
    changes = np.diff(errors, axis=0)[pairs]
    return float(np.sqrt(np.mean(np.sum(changes ** 2, axis=1))))


def step_jitter(derived: Sequence[Motion], optimal: Sequence[Motion]) -> float:
    """
    Return the RMS translational jitter of a stream's frame steps against the optimal ones.

    The form of :func:`jitter` for streams too long for a path from their first frame: with
    both paths given as their ``cur_from_prev`` steps, ``e_j - e_(j-1)`` is, to first order in
    the step, the difference of the steps' translations.

    :param derived: the step each frame shows, one per frame
    :param optimal: the intended step of each frame, as many
    :return: RMS difference of the steps' translations, pixels
    """
    changes = np.array([(d.tx - o.tx, d.ty - o.ty) for d, o in zip(derived, optimal)])
    return float(np.sqrt(np.mean(np.sum(changes ** 2, axis=1))))


def rmse(estimated: Sequence[float], truth: Sequence[float]) -> float:
    """
    Return the root mean square error of estimates against the truth.

    :param estimated: estimated values
    :param truth: true values, same length
    :return: RMSE in the values' unit
    """
    difference = np.asarray(estimated, dtype=np.float64) - np.asarray(truth, dtype=np.float64)
    return float(np.sqrt(np.mean(difference ** 2)))


def parameter_rmse(estimated: Sequence[Motion], reference: Sequence[Motion],
                   frames: Optional[Sequence[int]] = None) -> Dict[str, float]:
    """
    Return the RMSE of each of the four motion parameters against a reference.

    With the estimated and the ground-truth inter-frame motions this is the paper's eq. 8;
    with the intention filtered over an N-sample window and the one filtered over all samples
    (:func:`all_samples_intention`) it is eq. 11.

    :param estimated: one motion per frame
    :param reference: one motion per frame, as many
    :param frames: indices of the frames that count (all by default)
    :return: ``{'scale': ratio, 'theta': rad, 'tx': px, 'ty': px}``
    :raises ValueError: when the sequences differ in length
    """
    if len(estimated) != len(reference):
        raise ValueError(f'{len(estimated)} estimated motions against {len(reference)} '
                         'reference motions')
    indices = list(range(len(estimated)) if frames is None else frames)
    return {name: rmse([getattr(estimated[i], name) for i in indices],
                       [getattr(reference[i], name) for i in indices])
            for name in PARAMETERS}


def all_samples_intention(path: Sequence[Motion]) -> List[Motion]:
    """
    Return the motion intention filtered with a window holding every frame of the sequence.

    This is the core's filter (:func:`stabilizer_ros.core.intention.intention_at`, moving
    average weights) with ``window_before = window_after = len(path)``: the least-squares line
    through the whole ``(log_scale, theta, tx, ty)`` path, read at each frame. It is computed
    in closed form, since the configuration caps windows at 500 frames.

    :param path: the measured ``cur_from_first`` path, one motion per frame
    :return: the intended path, one motion per frame
    """
    if len(path) < 2:
        return list(path)
    values = np.array([motion.vector() for motion in path])
    offsets = np.arange(len(values), dtype=np.float64)
    centred = offsets - offsets.mean()
    mean = values.mean(axis=0)
    slope = centred @ (values - mean) / (centred @ centred)
    return [Motion.from_vector(row) for row in mean + np.outer(centred, slope)]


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
    matrix, mask = cv2.findHomography(*pairs, cv2.RANSAC, _FIT_RANSAC_THRESHOLD, maxIters=2000,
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
    first, second = _grey8(source), _grey8(target)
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


def frame_step(source: np.ndarray, target: np.ndarray) -> float:
    """
    Return how far a frame step moves the picture: the largest corner displacement, pixels.

    A similarity is fitted (RANSAC ``estimateAffinePartial2D``, 3 pixel threshold) to the
    :func:`tracked_pairs` of the two frames; the step is the largest distance it moves one of
    the four image corners.

    :param source: the earlier frame
    :param target: the next frame, same size
    :return: pixels, NaN when no similarity could be fitted
    """
    pairs = tracked_pairs(source, target)
    if pairs is None:
        return math.nan
    matrix, mask = cv2.estimateAffinePartial2D(*pairs, method=cv2.RANSAC,
                                               ransacReprojThreshold=_FIT_RANSAC_THRESHOLD)
    if matrix is None or mask is None or int(mask.sum()) < MIN_FIT_INLIERS:
        return math.nan
    height, width = source.shape[:2]
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]],
                       dtype=np.float64)
    moved = corners @ matrix[:, :2].T + matrix[:, 2]
    return float(np.max(np.linalg.norm(moved - corners, axis=1)))


class StepMeter:
    """
    Collect the :func:`frame_step` of every consecutive pair of a stream, in full-size pixels.

    Frames are tracked on a copy whose longer side is at most ``max_side`` (the steps are
    scaled back), so the meter costs little beside the stabilizer. A pair of different sizes
    (a new segment) has no step: NaN.
    """

    def __init__(self, max_side: int = 640) -> None:
        """
        Start an empty measurement.

        :param max_side: longest side the frames are tracked at, pixels
        """
        self._max_side = max_side
        self._previous: Optional[np.ndarray] = None
        self._shape: Optional[Tuple[int, ...]] = None
        self._factor = 1.0
        self.steps: List[float] = []

    def add(self, frame: np.ndarray) -> None:
        """
        Add the next frame.

        :param frame: uint8 grey, BGR or BGRA image (uint16 grey is scaled to 8 bits)
        """
        grey = _grey8(frame)
        if grey.shape != self._shape:
            self._shape = grey.shape
            self._factor = min(1.0, self._max_side / max(grey.shape))
            if self._previous is not None:
                self.steps.append(math.nan)
            self._previous = None
        if self._factor < 1.0:
            grey = cv2.resize(grey, None, fx=self._factor, fy=self._factor,
                              interpolation=cv2.INTER_AREA)
        if self._previous is not None:
            self.steps.append(frame_step(self._previous, grey) / self._factor)
        self._previous = grey


def jolt_count(input_steps: Sequence[float], output_steps: Sequence[float],
               excess: float = JOLT_EXCESS) -> int:
    """
    Count the output steps that exceed the input's step at the same frame by ``excess``.

    A stabilizer may move the picture less than the camera did, never much more: a step it
    adds is a jolt (a clamp giving the jitter back at once, a filter overshooting). Pairs
    where either step could not be fitted do not count.

    :param input_steps: :func:`frame_step` of each input pair
    :param output_steps: :func:`frame_step` of each output pair (only the pairs both
        have count, as when a run was interrupted before its last outputs)
    :param excess: pixels an output step may exceed the input's by
    :return: the number of jolts
    """
    count = min(len(input_steps), len(output_steps))
    before = np.asarray(input_steps[:count], dtype=np.float64)
    after = np.asarray(output_steps[:count], dtype=np.float64)
    return int(np.sum(after > before + excess))


def scale_and_distortion(homography: np.ndarray) -> Tuple[float, float]:
    """
    Return the scale and the distortion of a homography's affine part.

    :param homography: 3x3 pixel matrix (2x3 affine accepted)
    :return: ``(sqrt(|det A|), smaller / larger singular value of A)``, A the 2x2 affine part
        of the matrix normalised to ``H[2, 2] = 1``; the distortion is in [0, 1], 1 for a
        similarity
    """
    matrix = np.asarray(homography, dtype=np.float64)
    linear = matrix[:2, :2] / (matrix[2, 2] if matrix.shape[0] == 3 else 1.0)
    larger, smaller = np.linalg.svd(linear, compute_uv=False)
    if larger <= 0.0:
        return 0.0, 0.0
    return float(math.sqrt(larger * smaller)), float(smaller / larger)


def low_frequency_ratio(signal: Sequence[float], components: int = LOW_COMPONENTS) -> float:
    """
    Return the share of a path series' energy in its lowest frequencies (stability score).

    The energy ``|numpy.fft.fft(signal)[k]|^2`` of components ``k = 1 .. components`` (the
    2nd to 6th by default, DC being the 1st) over that of ``k = 1 .. (n - 1) // 2``, every
    component strictly between DC and Nyquist. A series ``sin(2 pi f k / n)`` with a whole
    number ``f`` of cycles scores 1 for ``1 <= f <= components`` and 0 above.

    :param signal: one value per frame (pixels or rad; the ratio has no unit)
    :param components: how many of the lowest non-DC components count as low
    :return: the ratio in [0, 1]; 1 for a still series (std under ``STILL_SIGNAL``), NaN
        when the series is too short to have a component above the low band
    """
    values = np.asarray(signal, dtype=np.float64)
    positive = (len(values) - 1) // 2
    if positive <= components:
        return float('nan')
    if np.std(values) < STILL_SIGNAL:
        return 1.0
    power = np.abs(np.fft.fft(values)) ** 2
    band = power[1:positive + 1]
    total = band.sum()
    if total <= 1e-12 * power[1:].sum():  # all at Nyquist: the fastest shake there is
        return 0.0
    return float(band[:components].sum() / total)


def stability_scores(cur_from_prev: Sequence[np.ndarray], center: Center,
                     components: int = LOW_COMPONENTS) -> Tuple[float, float]:
    """
    Return the translation and rotation stability scores of a path of inter-frame homographies.

    The steps are accumulated into ``cur_from_first`` (the first frame being the identity),
    each read as a similarity about ``center`` (:meth:`Motion.from_matrix`, the projective row
    ignored) into tx, ty and an unwrapped theta series, scored by :func:`low_frequency_ratio`.

    :param cur_from_prev: the 3x3 homography from each frame to the next (n - 1 for n frames)
    :param center: ``(cx, cy)`` the motions are read about, pixels
    :param components: how many of the lowest non-DC components count as low
    :return: ``(min(score of tx, score of ty), score of theta)``, each in [0, 1] (or NaN)
    """
    path = np.eye(3)
    series = [(0.0, 0.0, 0.0)]
    for step in cur_from_prev:
        path = np.asarray(step, dtype=np.float64) @ path
        path = path / path[2, 2]
        motion = Motion.from_matrix(path, center)
        series.append((motion.tx, motion.ty, motion.theta))
    tx, ty, theta = np.array(series).T
    translation = min(low_frequency_ratio(tx, components), low_frequency_ratio(ty, components))
    return float(translation), low_frequency_ratio(np.unwrap(theta), components)


class StabilityMeter:
    """
    Accumulate the stability scores of a stream frame by frame (see :func:`stability_scores`).

    A frame pair whose homography cannot be fitted moves the path by the identity and is
    counted in ``failed``.
    """

    def __init__(self, components: int = LOW_COMPONENTS) -> None:
        """
        Start an empty measurement.

        :param components: how many of the lowest non-DC components count as low
        """
        self._components = components
        self._previous: Optional[np.ndarray] = None
        self._steps: List[np.ndarray] = []
        self.failed = 0

    def add(self, frame: np.ndarray) -> None:
        """
        Add the next frame.

        :param frame: uint8 grey, BGR or BGRA image (uint16 grey is scaled to 8 bits)
        :raises ValueError: when the frame size changes
        """
        grey = _grey8(frame)
        if self._previous is not None:
            homography = fit_homography(self._previous, grey)
            if homography is None:
                self.failed += 1
                homography = np.eye(3)
            self._steps.append(homography)
        self._previous = grey

    @property
    def frames(self) -> int:
        """Return how many frames were added."""
        return 0 if self._previous is None else len(self._steps) + 1

    @property
    def value(self) -> Tuple[float, float]:
        """Return ``(translation, rotation)`` stability so far (NaN when too short)."""
        if self._previous is None:
            return float('nan'), float('nan')
        height, width = self._previous.shape[:2]
        return stability_scores(self._steps, image_center(width, height), self._components)


class CroppingMeter:
    """
    Accumulate cropping ratio and distortion over (input frame, output frame) pairs.

    Each pair's ``output_from_input`` homography is fitted (:func:`fit_homography`); a pair that
    cannot be fitted is left out and counted in ``failed``.
    """

    def __init__(self) -> None:
        """Start an empty measurement."""
        self._crops: List[float] = []
        self._distortions: List[float] = []
        self.output_from_input: List[Optional[np.ndarray]] = []  # per pair, None if not fitted
        self.failed = 0

    def add(self, source: np.ndarray, output: np.ndarray) -> None:
        """
        Add one input frame and the output frame made from it.

        :param source: the input frame
        :param output: the output frame, same size
        """
        homography = fit_homography(source, output)
        self.output_from_input.append(homography)
        if homography is None:
            self.failed += 1
            return
        scale, distortion = scale_and_distortion(homography)
        self._crops.append(min(1.0, 1.0 / scale) if scale > 0.0 else 0.0)
        self._distortions.append(distortion)

    @property
    def pairs(self) -> int:
        """Return how many pairs were fitted."""
        return len(self._crops)

    @property
    def cropping_ratio(self) -> float:
        """Return the mean over pairs of ``min(1, 1 / scale)`` (NaN before the first pair)."""
        return float(np.mean(self._crops)) if self._crops else float('nan')

    @property
    def distortion(self) -> float:
        """Return the worst pair's singular value ratio (NaN before the first pair)."""
        return float(np.min(self._distortions)) if self._distortions else float('nan')
