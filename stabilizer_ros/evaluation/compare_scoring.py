"""
Score a tool's output frames on a clip: metrics, jolts and jitter against the truth.

The metrics are :class:`stabilizer_ros.evaluation.evaluate.StreamMeter`'s, with the cropping
ratio and distortion of every (input, output) pair, the jolts against the input's frame
steps, and on a generated clip the jitter attenuation against its ground truth.
"""

import math
import statistics
from typing import Dict, List, Sequence

import numpy as np

from .compare_tools import Clip, Result
from .evaluate import StreamMeter
from .jolts import jolt_count, StepMeter
from .paper_metrics import jitter
from .standard_metrics import CroppingMeter
from ..core.geometry import image_center, Motion


def score(clip: Clip, result: Result, outputs: List[np.ndarray], region: float,
          input_steps: Sequence[float]) -> None:
    """
    Fill in a result's metrics from its output frames.

    The input's own metrics are the same for every tool, so only the output stream and the
    (input, output) pairs are scored here (:func:`input_values` scores the input once).

    :param clip: the clip (input frames and truth)
    :param result: the result to fill in
    :param outputs: the tool's output frames, one per input frame
    :param region: central region of the central ITF
    :param input_steps: the input's frame steps (:class:`StepMeter`), for the jolts
    """
    stream, cropping, steps = StreamMeter(region), CroppingMeter(), StepMeter()
    for index, output in enumerate(outputs):
        stream.add(output)
        steps.add(output)
        if index < len(clip.frames):
            cropping.add(clip.frames[index], output)
    result.values = {**stream.values(), 'cropping_ratio': cropping.cropping_ratio,
                     'distortion': cropping.distortion,
                     'jolts': jolt_count(input_steps, steps.steps)}
    if clip.truth is not None:
        result.values['jitter_attenuation'] = jitter_attenuation(clip, cropping)


def input_steps(clip: Clip) -> List[float]:
    """
    Return the input's frame steps, which every tool's jolts are counted against.

    :param clip: the clip
    :return: one :func:`jolts.frame_step` per consecutive pair, pixels
    """
    meter = StepMeter()
    for frame in clip.frames:
        meter.add(frame)
    return meter.steps


def input_values(clip: Clip, region: float) -> Dict[str, float]:
    """
    Return the input's own metrics (no cropping or distortion: nothing was done to it).

    :param clip: the clip
    :param region: central region of the central ITF
    :return: the metrics
    """
    stream = StreamMeter(region)
    for frame in clip.frames:
        stream.add(frame)
    return stream.values()


def jitter_attenuation(clip: Clip, cropping: CroppingMeter) -> float:
    """
    Return J_output / J_input against the truth, for any tool, from its frames alone.

    The path an output frame shows is the true camera path followed by that frame's fitted
    ``output_from_input`` similarity, and then by the inverse of the tool's fixed zoom (the
    median fitted scale): jitter is measured in input pixels, so a tool that zooms more is
    not charged for magnifying what it leaves.

    :param clip: the generated clip
    :param cropping: the meter that fitted every (input, output) pair of the tool
    :return: the ratio (NaN when too few pairs could be fitted)
    """
    truth = clip.truth
    height, width = clip.frames[0].shape[:2]
    center = image_center(width, height)
    fitted = {index: Motion.from_matrix(matrix, center)
              for index, matrix in enumerate(cropping.output_from_input) if matrix is not None}
    if len(fitted) < 3:
        return math.nan
    unzoom = Motion(scale=1.0 / statistics.median(motion.scale for motion in fitted.values()))
    shown = [truth.true_path[i].then(fitted[i]).then(unzoom) if i in fitted else Motion()
             for i in range(len(truth))]
    before = jitter(truth.true_path, truth.intended_path)
    return jitter(shown, truth.intended_path, sorted(fitted)) / before
