"""Style: ament_flake8 over the package, its tests and setup.py."""

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """The code follows the ament_flake8 conventions."""
    paths = [str(ROOT / name) for name in ('stabilizer_ros', 'test', 'launch', 'setup.py')]
    rc, errors = main_with_errors(argv=paths)
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
