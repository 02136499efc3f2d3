"""The offline report's truth-free jitter figure, against the truth of generated sequences."""

from collections import Counter
import dataclasses

import pytest
from stabilizer_ros.core import StabilizerConfig
from stabilizer_ros.evaluation.paper_metrics import jitter
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.offline.run import OfflineRun


def _attenuations(sequence: ShakySequence, config: StabilizerConfig):
    """Stabilize the sequence offline: the report's estimate and the truth's attenuation."""
    run = OfflineRun(config)
    frames = [frame for image, stamp in sequence for frame in run.push(image, float(stamp))]
    frames += run.flush()
    kept = [frame.index for frame in frames if not frame.freeze.frozen]
    shown = [sequence.true_path[frame.index].then(frame.correction) for frame in frames]
    truth = (jitter(shown, sequence.intended_path, kept)
             / jitter(sequence.true_path, sequence.intended_path, kept))
    return run.report(Counter())['estimated_attenuation'], truth


@pytest.mark.slow
@pytest.mark.parametrize('window_after', [11, 3, 0])
@pytest.mark.parametrize('motion, seed', [('weave', 1), ('steady', 7)])
def test_estimated_attenuation_follows_the_truth(window_after, motion, seed):
    """
    Without the truth, the report reads the jitter attenuation the truth gives, at any delay.

    It was the jitter around the run's own intention, which the crop-aware intention never
    leaves: 0.00 on every clean run.
    """
    default = StabilizerConfig()
    config = dataclasses.replace(default, intention=dataclasses.replace(
        default.intention, window_after=window_after))
    estimate, truth = _attenuations(ShakySequence(192, 144, 160, seed=seed, motion=motion),
                                    config)
    assert truth > 0.04
    assert estimate == pytest.approx(truth, abs=0.005 + 0.1 * truth)
