"""The demo command-line tool runs, prints its summary and writes its files."""

import signal
import subprocess
import time

import cv2
import pytest
from stabilizer_ros.bench.processes import scripts_directory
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
    assert out.count('jitter attenuation') == 1, 'only the figure against the truth'
    assert 'estimated J' in out
    assert 'frames stabilized      60' in out
    assert 'all and only the injected ones' in out
    for name in ('flight_bag', 'stabilized_bag', 'report.json', 'trajectory.png',
                 'side_by_side.mp4'):
        assert (out_folder / name).exists()
    video = cv2.VideoCapture(str(out_folder / 'side_by_side.mp4'))
    assert video.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0), 'the dropped frames slow it'


@pytest.mark.slow
def test_gyro_demo_writes_the_flight_as_bag_and_video(capsys, tmp_path):
    """--gyro: a rotating flight, as a bag and as video + gyro CSV, stabilized with the gyro."""
    out_folder = tmp_path / 'demo'
    assert demo.main(['--gyro', '--frames', '45', '--size', '320x240',
                      '--out', str(out_folder)]) == 0
    out = capsys.readouterr().out
    assert 'rotating flight with a 400 Hz gyro' in out and 'frozen by stretch      none' in out
    for name in demo.WRITTEN:
        assert (out_folder / name).exists(), name
    assert (out_folder / 'flight.csv').read_text().startswith('time,gx,gy,gz\n')
    assert cv2.VideoCapture(str(out_folder / 'flight.mkv')).get(cv2.CAP_PROP_FRAME_COUNT) == 45


@pytest.mark.slow
def test_ctrl_c_exits_130_without_a_traceback(tmp_path):
    """SIGINT while the demo stabilizes stops it with status 130 and one line, no traceback."""
    process = subprocess.Popen([str(scripts_directory() / 'stabilizer_demo'),
                                '--frames', '2000', '--size', '320x240', '--out',
                                str(tmp_path / 'demo')], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / 'demo' / 'stabilized_bag').exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert 'Traceback' not in err


def test_too_few_frames_is_a_usage_error(capsys):
    """A run too short for the injected freezes is refused with a reason."""
    with pytest.raises(SystemExit) as exit_info:
        demo.main(['--frames', '20'])
    assert exit_info.value.code == 2
    assert '--frames must' in capsys.readouterr().err
