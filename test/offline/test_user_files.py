"""
The tools never destroy a user's file, and write what the user expects.

An output that is the input (or holds it, or lies in it) is refused, the demo deletes only what
it wrote, and FFV1 output has the 3 channels of its frames, not 4. The console scripts run as
their own processes on real files in ``tmp_path``.
"""

import hashlib
import json
import os
from pathlib import Path
import shutil
import subprocess

import cv2
import pytest

from stabilizer_ros.bench.processes import scripts_directory
from stabilizer_ros.evaluation.synthetic import ShakySequence
from stabilizer_ros.evaluation.video_io import load_video as read_video_file
from stabilizer_ros.offline.demo import write_bag

BIN = scripts_directory()
MARKER = '.stabilizer_demo'  # the file by which the demo knows a folder it wrote


def run(script, *args, cwd=None, timeout=180):
    """
    Run an installed console script to its end.

    :param script: the script's name
    :param args: its arguments
    :param cwd: its working directory
    :param timeout: seconds before the test fails
    :return: the completed process, output as text
    """
    return subprocess.run([str(BIN / script), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def digest(path):
    """
    Fingerprint a file, or every file under a folder.

    :param path: file or folder
    :return: ``{relative path: sha256}``
    """
    files = [path] if path.is_file() else sorted(p for p in path.rglob('*') if p.is_file())
    return {str(p.relative_to(path.parent)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files}


@pytest.fixture
def clip(tmp_path):
    """Write a 30-frame 160x120 FFV1 clip, the user's only copy."""
    path = tmp_path / 'same.avi'
    sequence = ShakySequence(160, 120, 30, seed=5)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'FFV1'), 25.0, (160, 120))
    for index in range(len(sequence)):
        writer.write(sequence.frame(index))
    writer.release()
    return path


@pytest.fixture
def bag(tmp_path):
    """Record a 10-frame ROS 2 bag inside a folder of recordings."""
    path = tmp_path / 'recordings' / 'flight'
    path.parent.mkdir()
    write_bag(ShakySequence(96, 72, 10, seed=2), path)
    return path


def refused(result, *words):
    """
    Check a refusal: exit status 2, one line naming the problem, no traceback.

    :param result: the completed process
    :param words: what the message must say
    """
    assert result.returncode == 2, result.stderr
    assert 'Traceback' not in result.stderr
    error = [line for line in result.stderr.splitlines() if 'error:' in line]
    assert len(error) == 1, result.stderr
    for word in words:
        assert word in error[0], error[0]


@pytest.mark.parametrize('output', ['same.avi', './sub/../same.avi', 'link.avi', 'hard.avi'],
                         ids=['same-path', 'other-relative-path', 'symlink', 'hard-link'])
def test_video_output_that_is_the_input_is_refused(clip, tmp_path, output):
    """``stabilize_video same.avi same.avi --overwrite``, however spelled, leaves it whole."""
    (tmp_path / 'sub').mkdir()
    (tmp_path / 'link.avi').symlink_to('same.avi')
    os.link(clip, tmp_path / 'hard.avi')
    before = digest(clip)
    result = run('stabilize_video', 'same.avi', output, '--overwrite', cwd=tmp_path)
    refused(result, 'is the input', 'same.avi')
    assert digest(clip) == before


@pytest.mark.parametrize('option', ['--report', '--plot'])
def test_video_report_onto_the_input_is_refused(clip, tmp_path, option):
    """The JSON report or the plot may not be written over the input video either."""
    before = digest(clip)
    result = run('stabilize_video', clip, tmp_path / 'out.mkv', option, clip, cwd=tmp_path)
    refused(result, option, 'is the input')
    assert digest(clip) == before
    assert not (tmp_path / 'out.mkv').exists()


@pytest.mark.slow
def test_bag_output_that_is_the_input_is_refused(bag, tmp_path):
    """``stabilize_bag flight flight --overwrite`` (or through a link) leaves the bag whole."""
    before = digest(bag)
    (tmp_path / 'alias').symlink_to(bag)
    for output in (bag, tmp_path / 'alias', Path('recordings/./flight')):
        refused(run('stabilize_bag', bag, output, '--overwrite', cwd=tmp_path), 'is the input')
    assert digest(bag) == before


@pytest.mark.parametrize('where', ['output-holds-input', 'output-inside-input', 'video-inside'])
def test_bag_output_around_the_input_is_refused(bag, tmp_path, where):
    """An output folder holding the input bag, or lying in it, is refused: nothing deleted."""
    before = digest(bag.parent)
    arguments = {
        'output-holds-input': [bag, bag.parent, '--overwrite'],
        'output-inside-input': [bag, bag / 'stabilized'],
        'video-inside': [bag, tmp_path / 'out', '--video', bag / 'side.mkv'],
    }[where]
    refused(run('stabilize_bag', *arguments, cwd=tmp_path), 'the input')
    assert digest(bag.parent) == before
    assert not (tmp_path / 'out').exists()


@pytest.mark.slow
def test_bag_overwrite_replaces_only_a_bag(bag, tmp_path):
    """``--overwrite`` onto a folder of other files refuses instead of deleting the folder."""
    mine = tmp_path / 'notes'
    mine.mkdir()
    (mine / 'thesis.txt').write_text('months of work')
    result = run('stabilize_bag', bag, mine, '--overwrite', cwd=tmp_path)
    assert result.returncode == 1 and 'Traceback' not in result.stderr
    assert 'not a bag' in result.stderr and '--overwrite replaces only a bag' in result.stderr
    assert (mine / 'thesis.txt').read_text() == 'months of work'
    assert run('stabilize_bag', bag, tmp_path / 'out', cwd=tmp_path).returncode == 0
    assert run('stabilize_bag', bag, tmp_path / 'out', '--overwrite',
               cwd=tmp_path).returncode == 0


DEMO = ['--frames', '40', '--size', '96x72']


@pytest.mark.slow
def test_demo_refuses_a_folder_it_did_not_write(tmp_path):
    """``stabilizer_demo --out DIR`` on the user's folder (``.`` too) deletes nothing."""
    folder = tmp_path / 'work'
    folder.mkdir()
    (folder / 'thesis.txt').write_text('months of work')
    refused(run('stabilizer_demo', *DEMO, '--out', folder, cwd=tmp_path), 'not empty',
            MARKER)
    refused(run('stabilizer_demo', *DEMO, '--out', '.', cwd=folder), 'not empty')
    assert sorted(p.name for p in folder.iterdir()) == ['thesis.txt']
    assert (folder / 'thesis.txt').read_text() == 'months of work'
    refused(run('stabilizer_demo', *DEMO, '--out', folder / 'thesis.txt', cwd=tmp_path),
            'is a file')


@pytest.mark.slow
def test_demo_replaces_only_its_own_files(tmp_path):
    """A previous demo output is rewritten; files the user added there are kept."""
    folder = tmp_path / 'demo'
    first = run('stabilizer_demo', *DEMO, '--out', folder, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    listed = (folder / MARKER).read_text().splitlines()
    assert 'report.json' in listed and 'flight_bag/metadata.yaml' in listed
    (folder / 'my_notes.txt').write_text('keep me')
    second = run('stabilizer_demo', *DEMO, '--seed', '8', '--out', folder, cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    assert (folder / 'my_notes.txt').read_text() == 'keep me'
    assert 'seed 8' in second.stdout
    assert json.loads((folder / 'report.json').read_text())['frames'] == 40
    assert 'my_notes.txt' not in (folder / MARKER).read_text()
    (folder / 'stabilized_bag' / 'my_extra.txt').write_text('keep me too')
    refused(run('stabilizer_demo', *DEMO, '--out', folder, cwd=tmp_path), 'stabilized_bag',
            'did not write')
    assert (folder / 'stabilized_bag' / 'my_extra.txt').read_text() == 'keep me too'
    assert (folder / 'my_notes.txt').read_text() == 'keep me'


@pytest.mark.slow
@pytest.mark.skipif(shutil.which('ffprobe') is None, reason='needs ffprobe')
def test_ffv1_output_has_three_channels(clip, tmp_path):
    """FFV1 is written without the unused alpha channel, every frame there and lossless."""
    result = run('stabilize_video', clip, tmp_path / 'out.mkv', cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    probe = json.loads(subprocess.run(
        ['ffprobe', '-v', 'error', '-show_streams', '-show_pixel_formats', '-of', 'json',
         str(tmp_path / 'out.mkv')], capture_output=True, text=True, check=True).stdout)
    stream = probe['streams'][0]
    described = {item['name']: item for item in probe['pixel_formats']}[stream['pix_fmt']]
    assert stream['codec_name'] == 'ffv1'
    assert described['nb_components'] == 3 and described['flags']['alpha'] == 0
    frames, _ = read_video_file(tmp_path / 'out.mkv')
    assert len(frames) == 30 and frames[0].shape == (120, 160, 3)
    raw = 30 * 160 * 120 * 3
    assert (tmp_path / 'out.mkv').stat().st_size < raw
