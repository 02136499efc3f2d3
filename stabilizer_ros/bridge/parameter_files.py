"""
``config/stabilizer.yaml`` and ``docs/parameters.md``, written from the parameters' specs.

Both files are checked in so users can read them, and generated so they cannot drift from the
code: ``python -m stabilizer_ros.bridge.parameter_files --write`` rewrites them after a
parameter changes, and a test fails while either differs from what this module makes.
"""

import argparse
from pathlib import Path
import sys
from typing import Any, Dict, List, Optional, Sequence

from .settings import all_specs, NODE_NAME
from ..core.config import ParameterSpec

YAML_PATH = Path('config') / 'stabilizer.yaml'
MARKDOWN_PATH = Path('docs') / 'parameters.md'
_ROS_TYPES = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}
_YAML_HEADER = f"""\
# Parameters of the {NODE_NAME} node (stabilizer_ros). Every parameter, with its default.
# Use: stabilizer_node --ros-args --params-file config/stabilizer.yaml
# The offline tools (stabilize_bag, stabilize_video) read the same file.
# Generated from the code by: python -m stabilizer_ros.bridge.parameter_files --write
"""
_MARKDOWN_HEADER = """\
# Parameters

Every parameter of the `stabilizer` node, which the offline tools (`stabilize_bag`,
`stabilize_video`) read from the same parameters file. Set them with `-p NAME:=VALUE` or
`--params-file config/stabilizer.yaml`; change them at run time with `ros2 param set` (a value
outside its range is refused with the reason, and the old value stays). A read-only parameter
needs a restart.

This file and `config/stabilizer.yaml` are generated from the code
(`stabilizer_ros/core/config.py`, `stabilizer_ros/bridge/settings.py`) by
`python -m stabilizer_ros.bridge.parameter_files --write`; a test fails when they differ.

| Parameter | Type | Default | Valid values | Description |
|---|---|---|---|---|
"""


def _yaml_value(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _valid_values(spec: ParameterSpec, separator: str) -> str:
    if spec.choices is not None:
        return separator.join(spec.choices)
    if spec.low is not None:
        return f'[{spec.low}, {spec.high}]'
    return ''


def _yaml_comment(spec: ParameterSpec) -> str:
    valid = _valid_values(spec, ' | ')
    parts = [spec.description]
    if spec.choices is not None:
        parts.append(f'({valid})')
    elif valid:
        parts.append(valid)
    if spec.read_only:
        parts.append('(read-only: needs a restart)')
    return ' '.join(parts)


def parameters_yaml() -> str:
    """
    Make ``config/stabilizer.yaml``: every parameter with its default, grouped by section.

    :return: the file's text
    """
    lines: List[str] = [_YAML_HEADER.rstrip('\n'), f'{NODE_NAME}:', '  ros__parameters:']
    section: Optional[str] = None
    for name, spec in all_specs().items():
        head, _, key = name.rpartition('.')
        if head and head != section:
            lines.append(f'    {head}:')
        section = head or None
        indent = ' ' * (6 if head else 4)
        lines += [f'{indent}# {_yaml_comment(spec)}',
                  f'{indent}{key}: {_yaml_value(spec.default)}']
    return '\n'.join(lines) + '\n'


def parameters_markdown() -> str:
    """
    Make ``docs/parameters.md``: one table row per parameter.

    :return: the file's text
    """
    rows = []
    for name, spec in all_specs().items():
        valid = _valid_values(spec, ', ')
        if spec.read_only:
            valid = f'{valid}, read-only' if valid else 'read-only'
        default = _yaml_value(spec.default)
        rows.append(f'| `{name}` | {_ROS_TYPES[spec.type]} | `{default}` | {valid} | '
                    f'{spec.description} |')
    return _MARKDOWN_HEADER + '\n'.join(rows) + '\n'


def generated_files() -> Dict[Path, str]:
    """
    Return every generated file's path, relative to the repository, and its text.

    :return: mapping of paths to texts
    """
    return {YAML_PATH: parameters_yaml(), MARKDOWN_PATH: parameters_markdown()}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Check or rewrite the generated parameter files of a source tree.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: 0 when they match (or were written), 1 when one differs
    """
    parser = argparse.ArgumentParser(prog='python -m stabilizer_ros.bridge.parameter_files',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--root', type=Path, default=Path('.'),
                        help='the repository (default: the current folder)')
    parser.add_argument('--write', action='store_true', help='rewrite the files')
    args = parser.parse_args(argv)
    stale = []
    for path, text in generated_files().items():
        target = args.root / path
        if not target.parent.is_dir():
            parser.error(f'no such folder: {target.parent}; run this from the repository')
        if target.is_file() and target.read_text() == text:
            continue
        if args.write:
            target.write_text(text)
            print(f'wrote {target}')
        else:
            stale.append(str(target))
    if stale:
        print(f'out of date: {", ".join(stale)}; rerun with --write', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
