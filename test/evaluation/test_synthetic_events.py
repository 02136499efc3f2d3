"""The generated sequence refuses events it cannot render or a detector cannot flag."""

import pytest

from stabilizer_ros.core import Motion
from stabilizer_ros.evaluation.synthetic import Drop, FreezeBurst, ShakySequence


@pytest.mark.parametrize('bursts, drops', [
    ([FreezeBurst(0, 3, Motion(tx=30.0))], []),
    ([FreezeBurst(7, 3, Motion(tx=30.0))], []),
    ([], [Drop(5, 2)]),
    ([], [Drop(12, 5)]),
])
def test_events_outside_the_sequence_or_undetectable_are_refused(bursts, drops):
    """A burst with no frame before or after it, or a drop too small to flag, is an error."""
    with pytest.raises(ValueError):
        ShakySequence(160, 120, 10, bursts=bursts, drops=drops)
