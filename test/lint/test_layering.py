"""
Each layer of the package imports only the layers below it, and rclpy only in the ROS glue.

The layers, bottom up: ``core`` (per frame, numpy and OpenCV only) and ``cli`` (argument
helpers, standard library only); ``bridge`` (ROS messages to arrays and back, without rclpy);
``evaluation`` (metrics, generated sequences, scoring tools); ``offline`` (bag and video tools);
``ros`` (the node), and ``bench`` on top (benchmarks of all of them, with ROS processes of
their own).
"""

import ast
from pathlib import Path
import sys
from typing import List, Set

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / 'stabilizer_ros'
ROS = {'ament_index_python', 'builtin_interfaces', 'diagnostic_msgs', 'geometry_msgs',
       'rcl_interfaces', 'rclpy', 'sensor_msgs', 'std_msgs'}
# layer: (package layers it may import, third-party modules it may import)
LAYERS = {
    'core': ({'core'}, {'cv2', 'numpy'}),
    'cli': (set(), set()),
    'bridge': ({'core', 'bridge'}, {'cv2', 'numpy', 'yaml'}),
    'evaluation': ({'core', 'cli', 'bridge', 'evaluation'},
                   {'cv2', 'matplotlib', 'numpy', 'rosbags', 'vidstab'}),
    'offline': ({'core', 'cli', 'bridge', 'evaluation', 'offline'},
                {'cv2', 'matplotlib', 'numpy', 'rosbags', 'yaml'}),
    'ros': ({'core', 'cli', 'bridge', 'ros'}, {'numpy'} | ROS),
    'bench': ({'core', 'cli', 'bridge', 'evaluation', 'ros', 'bench'}, {'cv2', 'numpy'} | ROS),
}
DYNAMIC_IMPORTERS = {'__import__', 'import_module'}


def layer_of(path: Path) -> str:
    """
    Name the layer a module of the package belongs to.

    :param path: a ``.py`` file under the package
    :return: its subpackage, or the module's own name for a top-level module
    """
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else path.stem


def _targets(node: ast.ImportFrom, layer: str) -> List[str]:
    """Name the package layers a relative import reaches, resolved from ``layer``."""
    module = node.module.split('.') if node.module else []
    if node.level == 1 and layer in LAYERS and layer != 'cli':
        return [layer]
    if node.level == 2 and module:
        return [module[0]]
    if node.level == 2:
        return [alias.name for alias in node.names]
    return ['<outside the package>']


def disallowed_imports(source: str, layer: str) -> List[str]:
    """
    Return every import of ``source`` that a module of ``layer`` must not make.

    :param source: Python source text of a module
    :param layer: the module's layer (a key of ``LAYERS``)
    :return: the offending imports, spelled as in the source
    """
    layers, third_party = LAYERS[layer]
    allowed: Set[str] = set(sys.stdlib_module_names) | third_party
    bad = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            bad.extend(alias.name for alias in node.names
                       if alias.name.split('.')[0] not in allowed)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            if node.module.split('.')[0] not in allowed:
                bad.append(node.module)
        elif isinstance(node, ast.ImportFrom):
            if not set(_targets(node, layer)) <= layers:
                bad.append('.' * node.level + (node.module or ''))
        elif isinstance(node, ast.Call):
            function = node.func
            name = function.attr if isinstance(function, ast.Attribute) else \
                getattr(function, 'id', None)
            if name in DYNAMIC_IMPORTERS:
                bad.append(f'{name}(...)')
    return bad


MODULES = sorted(path for path in PACKAGE.rglob('*.py') if path != PACKAGE / '__init__.py')


def test_every_module_has_a_layer():
    """Every module of the package sits in a known layer, and each layer has modules."""
    assert {layer_of(path) for path in MODULES} == set(LAYERS)


def test_checker_flags_what_a_layer_must_not_import():
    """The checker rejects ROS below the glue, upward imports and dynamic imports."""
    source = '\n'.join([
        'import os', 'import numpy as np', 'from . import config', 'from ..cli import first_line',
        'import rclpy', 'from ..ros.node import StabilizerNode', 'from .. import offline',
        'import importlib', 'importlib.import_module("rclpy")',
    ])
    found = disallowed_imports(source, 'bridge')
    assert sorted(found) == sorted(['..cli', 'rclpy', '..ros.node', '..', 'import_module(...)'])
    assert disallowed_imports('from rclpy.node import Node\nfrom ..bridge import messages',
                              'ros') == []
    assert disallowed_imports('import rclpy', 'evaluation') == ['rclpy']


@pytest.mark.parametrize('path', MODULES, ids=lambda path: str(path.relative_to(PACKAGE)))
def test_module_imports_only_lower_layers(path):
    """A module imports only its own layer, the layers below it and its allowed libraries."""
    assert disallowed_imports(path.read_text(), layer_of(path)) == []
