"""setup.py as colcon reads it: pytest as the test runner, and entry points that exist."""

import ast
import importlib
from pathlib import Path
import re
from typing import Dict

import pytest

ROOT = Path(__file__).resolve().parents[2]


def setup_keywords() -> Dict[str, ast.expr]:
    """Return the keyword arguments of setup.py's ``setup()`` call, read without running it."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    call = next(node for node in ast.walk(tree) if isinstance(node, ast.Call)
                and getattr(node.func, 'id', None) == 'setup')
    return {keyword.arg: keyword.value for keyword in call.keywords}


def test_colcon_takes_the_pytest_route():
    """extras_require['test'] names pytest, and the tests_require setuptools dropped is gone."""
    keywords = setup_keywords()
    assert 'tests_require' not in keywords, \
        'recent setuptools ignores tests_require ("Unknown distribution option")'
    extras = keywords['extras_require']
    assert isinstance(extras, ast.Dict)
    by_name = {ast.literal_eval(key): value for key, value in zip(extras.keys, extras.values)}
    names = [re.match(r'[\w.-]+', requirement).group()
             for requirement in ast.literal_eval(by_name['test'])]
    assert 'pytest' in names


def console_scripts():
    """Return setup.py's console scripts as ``(name, module, function)``."""
    scripts = ast.literal_eval(setup_keywords()['entry_points'])['console_scripts']
    return [re.fullmatch(r'(\w+) = ([\w.]+):(\w+)', script).groups() for script in scripts]


@pytest.mark.parametrize('name, module, function', console_scripts(), ids=lambda x: x)
def test_entry_point_exists(name, module, function):
    """Every console script names a function that exists (a stale venv script would hide it)."""
    assert callable(getattr(importlib.import_module(module), function, None)), \
        f'{name} = {module}:{function}: no such function'
