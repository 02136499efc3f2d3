"""
Every console script answers --help, and each mistake a user makes, in one line: no traceback.

The scripts run as the user runs them: the installed executables beside this Python, in their
own processes, on real files made in ``tmp_path``. A usage mistake exits 2, as argparse does; a
file that cannot be used exits 1; both name the problem.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import time

import cv2
import numpy as np
import pytest

from stabilizer_ros.bench.processes import scripts_directory
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.offline.demo import write_bag

ROOT = Path(__file__).resolve().parents[2]
BIN = scripts_directory()
# Each case starts console scripts of its own (about a second each here, 40 s in all).
pytestmark = pytest.mark.slow
SCRIPTS = re.findall(r"'(\w+) = stabilizer_ros\.[\w.]+:main'", (ROOT / 'setup.py').read_text())


def run(script, *args, cwd=None, timeout=120):
    """
    Run an installed console script to its end.

    :param script: the script's name, as setup.py installs it
    :param args: its arguments (paths are turned into strings)
    :param cwd: its working directory
    :param timeout: seconds before the test fails (a tool that ignored a mistake would work on)
    :return: the completed process, output as text
    """
    return subprocess.run([str(BIN / script), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ, PYTHONUNBUFFERED='1'))


def write_clip(path, frames=12, width=96, height=72):
    """
    Write a short shaky clip with OpenCV.

    :param path: the ``.avi`` (FFV1) or ``.mp4`` (MPEG-4) file
    :param frames: its length
    :param width: frame width
    :param height: frame height
    :return: the path
    """
    sequence = ShakySequence(width, height, frames, seed=3)
    codec = 'FFV1' if path.suffix == '.avi' else 'mp4v'
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), 25.0, (width, height))
    for index in range(frames):
        writer.write(sequence.frame(index))
    writer.release()
    return path


@pytest.fixture
def files(tmp_path):
    """Make the inputs of the mistakes: good ones to use wrongly, and bad ones."""
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [\n')
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'x.bag').write_text('this is a text file, not a bag\n')
    (tmp_path / 'notabag').write_text('neither is this\n')
    (tmp_path / 'broken.yaml').write_text('stabilizer:\n  ros__parameters: {freeze: [\n')
    (tmp_path / 'list.yaml').write_text('- freeze.max_scale\n- 1.1\n')
    write_clip(tmp_path / 'clip.avi')
    write_clip(tmp_path / 'clip.mp4')
    write_bag(ShakySequence(64, 48, 8, seed=1), tmp_path / 'bag')
    return tmp_path


@pytest.mark.parametrize('script', SCRIPTS)
def test_every_script_answers_help(script, tmp_path):
    """``--help`` prints the usage and exits 0, and never starts the work (not even the node)."""
    result = run(script, '--help', cwd=tmp_path, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'usage:' in result.stdout and script in result.stdout
    assert 'Traceback' not in result.stderr + result.stdout
    assert list(tmp_path.iterdir()) == []


def test_node_help_after_ros_args(tmp_path):
    """``stabilizer_node --ros-args --help`` is help too, not rcl's unknown-argument traceback."""
    result = run('stabilizer_node', '--ros-args', '--help', cwd=tmp_path, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'usage: stabilizer_node' in result.stdout and '--params-file' in result.stdout
    assert 'Traceback' not in result.stderr


PARAMS_FILE_TOOLS = {
    'stabilize_video': lambda files: ['stabilize_video', files / 'clip.avi', files / 'o.mkv'],
    'stabilize_bag': lambda files: ['stabilize_bag', files / 'bag', files / 'out'],
    'stabilizer_node': lambda files: ['stabilizer_node', '--ros-args', '-r',
                                      f'__ns:=/mistakes_{os.getpid()}'],
}
PARAMS_FILES = {'missing': ('missing.yaml', 'no such file'),
                'broken': ('broken.yaml', 'is not valid YAML'),
                'list': ('list.yaml', 'not a parameters file')}


@pytest.mark.parametrize('kind', sorted(PARAMS_FILES))
@pytest.mark.parametrize('tool', [
    pytest.param(tool, marks=[pytest.mark.ros] if tool == 'stabilizer_node' else [])
    for tool in sorted(PARAMS_FILE_TOOLS)])
def test_bad_params_file(tool, kind, files):
    """A missing, broken or list-shaped ``--params-file`` exits 1 naming the file and fault."""
    name, message = PARAMS_FILES[kind]
    command = PARAMS_FILE_TOOLS[tool](files)
    if tool == 'stabilizer_node':
        command += ['--params-file', files / name]
    else:
        command[1:1] = ['--params-file', files / name]
    result = run(*command, cwd=files, timeout=60)
    assert result.returncode == 1, result.stderr
    assert 'Traceback' not in result.stderr
    assert message in result.stderr and name in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (files / 'o.mkv').exists() and not (files / 'out').exists()


# (script and arguments, exit status, what stderr must say); {d} is the folder of the files.
MISTAKES = {
    'bag_junk_metadata': (['stabilize_bag', '{d}/junk', '{d}/out'], 1,
                          'cannot be read as a ROS 2 bag'),
    'bag_empty_folder': (['stabilize_bag', '{d}/empty', '{d}/out'], 1,
                         'is not a ROS 2 bag (an empty folder)'),
    'bag_text_file_named_bag': (['stabilize_bag', '{d}/x.bag', '{d}/out'], 1,
                                'cannot be read as a ROS 1 bag'),
    'bag_given_a_video': (['stabilize_bag', '{d}/clip.mp4', '{d}/out'], 1,
                          'for a video file use stabilize_video'),
    'bag_missing_input': (['stabilize_bag', '{d}/nothing', '{d}/out'], 1,
                          'no such file: {d}/nothing'),
    'evaluate_not_a_bag': (['stabilizer_evaluate', '{d}/notabag:/topic', '{d}/clip.avi'], 1,
                           'is not a bag'),
    'evaluate_junk_bag': (['stabilizer_evaluate', '{d}/junk:/topic', '{d}/clip.avi'], 1,
                          'cannot be read as a bag'),
    'evaluate_text_file_named_bag': (['stabilizer_evaluate', '{d}/x.bag:/topic',
                                      '{d}/clip.avi'], 1, 'cannot be read as a bag'),
    'video_missing_input': (['stabilize_video', '{d}/missing.avi', '{d}/o.mkv'], 1,
                            'no such file: {d}/missing.avi'),
    'video_output_in_missing_folder': (['stabilize_video', '{d}/clip.avi', '{d}/nodir/o.mkv'],
                                       2, 'no such folder: {d}/nodir'),
    'demo_size_not_a_size': (['stabilizer_demo', '--size', 'foo', '--out', '{d}/demo'], 2,
                             "'foo' is not WIDTHxHEIGHT"),
    'demo_size_too_small': (['stabilizer_demo', '--size', '8x8', '--out', '{d}/demo'], 2,
                            'must each be 16-8192 pixels'),
    'benchmark_size_half_given': (['stabilizer_benchmark', '--sizes', '10x'], 2,
                                  "'10x' is not WIDTHxHEIGHT"),
    'benchmark_unknown_method': (['stabilizer_benchmark', '--method', 'foo'], 2,
                                 'estimation.method must be one of klt, orb, sift, surf'),
    'node_benchmark_size_half_given': (['stabilizer_node_benchmark', '--sizes', '640x'], 2,
                                       "'640x' is not WIDTHxHEIGHT"),
    'sweep_size_zero': (['stabilizer_sweep', '--generated', '--size', '0x0'], 2,
                        'must each be 16-8192 pixels'),
    'soak_no_nodes': (['stabilizer_soak', '--nodes', '0', '--minutes', '0.01'], 2,
                      "--nodes: '0': give a whole number, 1-64"),
    'node_unknown_ros_argument': (['stabilizer_node', '--ros-args', '--bogus'], 2,
                                  'unknown ROS arguments: --bogus'),
    'video_report_in_missing_folder': (['stabilize_video', '{d}/clip.avi', '{d}/o.mkv',
                                        '--report', '{d}/nodir/r.json'], 2,
                                       '--report: no such folder: {d}/nodir'),
    'video_plot_in_missing_folder': (['stabilize_video', '{d}/clip.avi', '{d}/o.mkv',
                                      '--plot', '{d}/nodir/p.png'], 2,
                                     '--plot: no such folder: {d}/nodir'),
    'bag_report_in_missing_folder': (['stabilize_bag', '{d}/bag', '{d}/out', '--report',
                                      '{d}/nodir/r.json'], 2,
                                     '--report: no such folder: {d}/nodir'),
    'bag_video_in_missing_folder': (['stabilize_bag', '{d}/bag', '{d}/out', '--video',
                                     '{d}/nodir/v.mkv'], 2, '--video: no such folder: {d}/nodir'),
    'evaluate_json_in_missing_folder': (['stabilizer_evaluate', '{d}/clip.avi', '{d}/clip.avi',
                                         '--json', '{d}/nodir/m.json'], 2,
                                        '--json: no such folder: {d}/nodir'),
    'sweep_csv_in_missing_folder': (['stabilizer_sweep', '--generated', '--size', '64x48',
                                     '--frames', '20', '--max-window', '2', '--csv',
                                     '{d}/nodir/s.csv'], 2, '--csv: no such folder: {d}/nodir'),
    'sweep_plot_in_missing_folder': (['stabilizer_sweep', '{d}/clip.avi', '--max-window', '2',
                                      '--plot', '{d}/nodir/s.png'], 2,
                                     '--plot: no such folder: {d}/nodir'),
    'soak_json_in_missing_folder': (['stabilizer_soak', '--minutes', '0.01', '--json',
                                     '{d}/nodir/soak.json'], 2,
                                    '--json: no such folder: {d}/nodir'),
}


@pytest.mark.parametrize('case', sorted(MISTAKES))
def test_mistake_is_one_line_and_its_exit_status(case, files):
    """Each mistake gets its exit status and one line naming it, before any work."""
    command, status, message = MISTAKES[case]
    command = [part.replace('{d}', str(files)) for part in command]
    before = sorted(path.name for path in files.iterdir())
    result = run(*command, cwd=files, timeout=60)
    assert 'Traceback' not in result.stderr + result.stdout
    assert result.returncode == status, result.stderr
    assert message.replace('{d}', str(files)) in result.stderr
    problem = [line for line in result.stderr.splitlines()
               if not line.startswith(('usage:', ' ', '['))]
    assert len(problem) == 1, result.stderr
    assert sorted(path.name for path in files.iterdir()) == before, 'work started anyway'


def long_clip(path, frames=900, width=640, height=480):
    """
    Write a long clip cheaply: a smooth random texture panning and shaking.

    :param path: the ``.mp4`` to write
    :param frames: its length
    :param width: frame width
    :param height: frame height
    :return: the path
    """
    generator = np.random.default_rng(4)
    texture = cv2.GaussianBlur(generator.integers(0, 255, (height + 64, width + 64, 3),
                                                  dtype=np.uint8), (0, 0), 2.0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'mp4v'), 30.0, (width, height))
    for index in range(frames):
        x, y = (index + generator.integers(0, 4)) % 64, generator.integers(0, 8)
        writer.write(np.ascontiguousarray(texture[y:y + height, x:x + width]))
    writer.release()
    return path


def cpu_seconds(pid):
    """
    Return the CPU time a process has used so far.

    :param pid: the process
    :return: user and system time in seconds (0 once it is gone)
    """
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _interruptible() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt(command, cwd, busy=2.0):
    """
    Start a console script, send it SIGINT (Ctrl-C) once it is at work, and wait for its end.

    The script is at work once it has used ``busy`` seconds of CPU (its imports take about half
    a second), however loaded the machine is.

    :param command: the script's name and arguments
    :param cwd: its working directory
    :param busy: CPU seconds before the SIGINT
    :return: exit status, stdout, stderr
    """
    # As from a terminal: a job started in the background by a script (as CI may run this)
    # inherits SIGINT ignored, and a process that ignores it is right to go on.
    process = subprocess.Popen([str(BIN / command[0]), *map(str, command[1:])], cwd=cwd,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=_interruptible)
    deadline = time.monotonic() + 60.0
    while process.poll() is None and cpu_seconds(process.pid) < busy and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, 'finished before the interrupt: make the work longer'
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    return process.returncode, out, err


def test_ctrl_c_in_evaluate_exits_130_with_the_frames_read(tmp_path):
    """Ctrl-C stops stabilizer_evaluate with 130, no traceback, scoring the frames read."""
    clip = long_clip(tmp_path / 'long.mp4')
    code, out, err = interrupt(['stabilizer_evaluate', clip, clip, '--json',
                                tmp_path / 'm.json'], tmp_path)
    assert 'Traceback' not in err
    assert code == 130, err
    assert 'interrupted' in err and 'ITF, full frame' in out
    assert (tmp_path / 'm.json').exists()


def test_ctrl_c_in_sweep_exits_130(tmp_path):
    """Ctrl-C stops stabilizer_sweep with 130 and one line, no traceback, no partial CSV."""
    code, _, err = interrupt(['stabilizer_sweep', '--generated', '--frames', '300',
                              '--max-window', '30', '--csv', tmp_path / 's.csv'], tmp_path)
    assert 'Traceback' not in err
    assert code == 130, err
    assert 'interrupted' in err
    assert not (tmp_path / 's.csv').exists()
