"""The package finds its share files and executables in a checkout and in an install."""

import pytest
from stabilizer_ros.bench.processes import (fastdds_profile, node_command, package_file,
                                            scripts_directory)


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


def test_scripts_directory_holds_the_console_scripts():
    """The installed executables are found: beside this Python (pip), or colcon's lib folder."""
    assert (scripts_directory() / 'stabilizer_node').is_file()
    assert node_command('/ns')[0] == str(scripts_directory() / 'stabilizer_node')
