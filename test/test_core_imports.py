"""The ROS-free core imports nothing but the standard library, numpy, OpenCV and itself."""

import ast
from pathlib import Path
import sys

import pytest

CORE = Path(__file__).resolve().parents[1] / 'stabilizer_ros' / 'core'
CORE_FILES = sorted(CORE.glob('*.py'))
THIRD_PARTY = {'cv2', 'numpy'}
DYNAMIC_IMPORTERS = {'__import__', 'import_module'}


def _core_module_exists(name):
    """Tell whether ``name`` is a module of the core package."""
    return (CORE / f'{name}.py').is_file() or (CORE / name / '__init__.py').is_file()


def disallowed_imports(source):
    """
    Return every import of ``source`` that the core must not make.

    :param source: Python source text of a core module
    :return: the offending imports, spelled as in the source
    """
    bad = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            bad.extend(alias.name for alias in node.names
                       if alias.name.split('.')[0] not in sys.stdlib_module_names | THIRD_PARTY)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            if node.module.split('.')[0] not in sys.stdlib_module_names | THIRD_PARTY:
                bad.append(node.module)
        elif isinstance(node, ast.ImportFrom):
            spelled = '.' * node.level + (node.module or '')
            targets = [node.module.split('.')[0]] if node.module else \
                [alias.name for alias in node.names]
            if node.level != 1 or not all(_core_module_exists(name) for name in targets):
                bad.append(spelled)
        elif isinstance(node, ast.Call):
            function = node.func
            name = function.attr if isinstance(function, ast.Attribute) else \
                getattr(function, 'id', None)
            if name in DYNAMIC_IMPORTERS:
                bad.append(f'{name}(...)')
    return bad


def test_every_core_module_is_checked():
    """The core modules the package documents are all found and parsed."""
    names = {path.stem for path in CORE_FILES}
    assert {'__init__', 'compensation', 'config', 'estimation', 'freeze', 'geometry',
            'intention', 'metrics', 'stabilizer', 'synthetic'} <= names


def test_checker_flags_foreign_imports():
    """The checker itself rejects ROS, other third-party and out-of-core relative imports."""
    source = '\n'.join([
        'import os', 'import numpy as np', 'from cv2 import warpAffine', 'from . import config',
        'from .geometry import Motion', 'import rclpy', 'from sensor_msgs.msg import Image',
        'import scipy.ndimage', 'from .. import demo', 'from .missing import thing',
        'from . import nowhere', 'import importlib', 'importlib.import_module("rclpy")',
    ])
    assert disallowed_imports(source) == [
        'rclpy', 'sensor_msgs.msg', 'scipy.ndimage', '..', '.missing', '.',
        'import_module(...)']


@pytest.mark.parametrize('path', CORE_FILES, ids=lambda path: path.name)
def test_core_module_imports_only_stdlib_numpy_cv2_and_core(path):
    """A core module imports only the standard library, numpy, cv2 and sibling core modules."""
    assert disallowed_imports(path.read_text(encoding='utf-8')) == []
