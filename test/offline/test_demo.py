"""The demo command-line tool runs, prints its summary and writes its files."""

import pytest

from stabilizer_ros.offline import demo

pytestmark = pytest.mark.usefixtures('restore_opencv_threads')


@pytest.mark.slow
def test_demo_runs_and_prints_the_summary(capsys, tmp_path):
    """The demo exits with 0, prints its table and writes its bags, report, plot and video."""
    out_folder = tmp_path / 'demo'
    assert demo.main(['--frames', '60', '--size', '320x240', '--out', str(out_folder)]) == 0
    out = capsys.readouterr().out
    assert '320x240' in out and '60 frames' in out
    assert 'ITF before / after' in out
    assert 'jitter attenuation' in out
    assert 'frames stabilized      60' in out
    assert 'all and only the injected ones' in out
    for name in ('flight_bag', 'stabilized_bag', 'report.json', 'trajectory.png',
                 'side_by_side.mp4'):
        assert (out_folder / name).exists()


def test_too_few_frames_is_a_usage_error(capsys):
    """A run too short for the injected freezes is refused with a reason."""
    with pytest.raises(SystemExit) as exit_info:
        demo.main(['--frames', '20'])
    assert exit_info.value.code == 2
    assert '--frames must' in capsys.readouterr().err
