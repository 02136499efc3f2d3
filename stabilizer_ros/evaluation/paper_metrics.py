"""
The paper's metrics (equation numbers are the paper's), with their units.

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

The standard metrics of the literature are in :mod:`.standard_metrics`, jolts in :mod:`.jolts`.
"""

from typing import Dict, Iterable, List, Optional, Sequence

import numpy as np

from .video_io import to_grey8
from ..core.geometry import Motion

PARAMETERS = ('scale', 'theta', 'tx', 'ty')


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
        grey = to_grey8(frame)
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
