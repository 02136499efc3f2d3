"""The checked-in parameter files are the ones the parameters' specs generate."""

from pathlib import Path

import pytest
from stabilizer_ros.bridge.parameter_files import generated_files, main, parameters_markdown
from stabilizer_ros.bridge.settings import all_specs, load_params_file, Settings
import yaml

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize('path', sorted(generated_files()), ids=str)
def test_checked_in_file_is_generated(path):
    """config/stabilizer.yaml and docs/parameters.md equal what the specs make."""
    assert (ROOT / path).read_text() == generated_files()[path], \
        'regenerate with: python -m stabilizer_ros.bridge.parameter_files --write'


def test_generated_yaml_holds_every_default():
    """The generated parameters file loads to the default settings, and names every spec."""
    path = ROOT / 'config' / 'stabilizer.yaml'
    assert load_params_file(path) == Settings()
    section = yaml.safe_load(path.read_text())['stabilizer']['ros__parameters']
    names = {f'{key}.{sub}' if isinstance(value, dict) else key
             for key, value in section.items()
             for sub in (value if isinstance(value, dict) else [None])}
    assert names == set(all_specs())


def test_markdown_has_a_row_per_parameter_with_its_range():
    """Each parameter has one table row, with its range or choices as the spec says."""
    rows = [line for line in parameters_markdown().splitlines() if line.startswith('| `')]
    assert len(rows) == len(all_specs())
    assert '| `freeze.max_scale` | double | `1.06` | [1.001, 10.0] |' in parameters_markdown()
    assert 'klt, orb, sift, surf' in parameters_markdown()


def test_check_mode_reports_a_stale_file(tmp_path, capsys):
    """Without --write, a tree whose file differs is reported and nothing is written."""
    (tmp_path / 'config').mkdir()
    (tmp_path / 'docs').mkdir()
    stale = tmp_path / 'config' / 'stabilizer.yaml'
    stale.write_text('stabilizer: {}\n')
    assert main(['--root', str(tmp_path)]) == 1
    assert 'out of date' in capsys.readouterr().err
    assert stale.read_text() == 'stabilizer: {}\n'
    assert main(['--root', str(tmp_path), '--write']) == 0
    assert main(['--root', str(tmp_path)]) == 0
