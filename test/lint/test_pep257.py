"""Style: ament_pep257 over the package, its tests and setup.py."""

from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """The docstrings follow the ament_pep257 conventions."""
    paths = [str(ROOT / name) for name in ('stabilizer_ros', 'test', 'launch', 'setup.py')]
    assert main(argv=paths) == 0, 'Found code style errors / warnings'
