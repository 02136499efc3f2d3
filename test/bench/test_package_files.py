"""The package finds its share files where it runs from: a checkout, or an install."""

import pytest
from stabilizer_ros.bench.processes import fastdds_profile, package_file


@pytest.mark.parametrize('parts', [('config', 'stabilizer.yaml'),
                                   ('config', 'fastdds_large_shm.xml'),
                                   ('launch', 'stabilizer.launch.py'), ('package.xml',)])
def test_share_files_are_found(parts):
    """Every file setup.py installs into the share directory is found."""
    path = package_file(*parts)
    assert path.is_file() and path.parts[-len(parts):] == parts


def test_missing_file_names_the_places_looked_at():
    """A file the package does not have is an error that says where it was looked for."""
    with pytest.raises(FileNotFoundError, match=r'no config/missing\.yaml; looked at /'):
        package_file('config', 'missing.yaml')
    assert fastdds_profile() == package_file('config', 'fastdds_large_shm.xml')
