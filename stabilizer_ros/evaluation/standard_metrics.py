"""
The standard objective metrics of the stabilization literature: cropping, distortion, stability.

From their definitions in Liu, Yuan, Tan and Sun, "Bundled camera paths for video
stabilization", ACM TOG 32(4), 2013, as later used by DIFRINT (Choi and Kweon, ACM TOG 39(1),
2020) and DUT (Xu et al., IEEE TIP 31, 2022). Each is unitless, in [0, 1], and higher is
better:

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
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .tracking import fit_homography
from .video_io import to_grey8
from ..core.geometry import Center, image_center, Motion

LOW_COMPONENTS = 5
STILL_SIGNAL = 1e-6  # std below which a path series counts as still (pixels or rad)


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
        grey = to_grey8(frame)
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
