"""The demo and benchmark command-line tools run and print their tables."""

import cv2
import pytest

from stabilizer_ros.bench import benchmark
from stabilizer_ros.core.stabilizer import STAGES
from stabilizer_ros.offline import demo


@pytest.fixture(autouse=True)
def restore_opencv_threads():
    """Undo the tools' cv2.setNumThreads(1) so later tests keep their threads."""
    threads = cv2.getNumThreads()
    yield
    cv2.setNumThreads(threads)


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


def test_benchmark_runs_and_prints_a_table(capsys):
    """The benchmark exits with 0 and prints one row per stage, the total and the fps."""
    assert benchmark.main(['--frames', '30', '--sizes', '320x240']) == 0
    lines = capsys.readouterr().out.splitlines()
    header = [line for line in lines if 'median ms' in line]
    assert len(header) == 1 and 'p95 ms' in header[0]
    rows = [line.split() for line in lines if line.split()[:1] == ['320x240']]
    assert [row[1] for row in rows] == list(STAGES) + ['total', 'fps']
    for row in rows[:-1]:
        median, p95 = float(row[2]), float(row[3])
        assert 0.0 <= median <= p95
    assert float(rows[-1][2]) > 0.0


def test_benchmark_runs_another_method(capsys):
    """The benchmark accepts an estimation method and names it."""
    assert benchmark.main(['--frames', '20', '--sizes', '160x120,320x240',
                           '--method', 'orb']) == 0
    out = capsys.readouterr().out
    assert 'estimation.method=orb' in out
    assert '160x120' in out and '320x240' in out


@pytest.mark.parametrize('tool, argv', [
    (demo.main, ['--frames', '20']),
    (benchmark.main, ['--frames', '11', '--sizes', '160x120']),
])
def test_too_few_frames_is_a_usage_error(tool, argv, capsys):
    """A run too short for the injected freezes or the timed window is refused with a reason."""
    with pytest.raises(SystemExit) as exit_info:
        tool(argv)
    assert exit_info.value.code == 2
    assert '--frames must' in capsys.readouterr().err
