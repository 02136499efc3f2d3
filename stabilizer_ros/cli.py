"""
What every command-line tool shares: reading sizes and counts, checking paths, writing JSON.

A mistake on the command line is refused by the tool's argparse parser (exit status 2) before
any work starts, with a sentence naming the problem and what to do; a file that exists but
cannot be used is the tool's own error (exit status 1). Neither is ever a Python traceback.
"""

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Iterable, List, Mapping, Optional, Tuple

MIN_SIDE = 16  # the core's smallest frame side (Stabilizer refuses smaller images)
MAX_SIDE = 8192  # beyond 8K a generated frame only exhausts memory
INTERRUPTED = 130  # exit status after Ctrl-C, as a shell reports SIGINT
BAG_METADATA = 'metadata.yaml'
VIDEO_SUFFIXES = ('.avi', '.mkv', '.mov', '.mp4', '.m4v', '.webm', '.mpg', '.mpeg', '.wmv')


class ToolError(Exception):
    """A problem with the user's input or options, reported without a traceback."""


def parse_size(text: str, low: int = MIN_SIDE, high: int = MAX_SIDE) -> Tuple[int, int]:
    """
    Read ``WIDTHxHEIGHT``.

    :param text: such as ``640x480`` (``X`` also accepted)
    :param low: smallest width and height
    :param high: largest width and height
    :return: ``(width, height)``
    :raises ValueError: when the text is not two whole numbers in range around an ``x``
    """
    parts = text.strip().lower().split('x')
    if len(parts) != 2 or not all(part.isdigit() for part in parts):
        raise ValueError(f'{text!r} is not WIDTHxHEIGHT: give two whole numbers, such as '
                         '640x480')
    width, height = int(parts[0]), int(parts[1])
    if not (low <= width <= high and low <= height <= high):
        raise ValueError(f'{text!r}: width and height must each be {low}-{high} pixels')
    return width, height


def size_type(low: int = MIN_SIDE) -> Callable[[str], Tuple[int, int]]:
    """
    Return an argparse ``type`` that reads one ``WIDTHxHEIGHT``.

    :param low: smallest width and height
    :return: the converter; argparse turns its errors into a usage error
    """
    def convert(text: str) -> Tuple[int, int]:
        try:
            return parse_size(text, low)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from error

    return convert


def sizes_type(low: int = MIN_SIDE) -> Callable[[str], List[Tuple[int, int]]]:
    """
    Return an argparse ``type`` that reads a comma-separated list of ``WIDTHxHEIGHT``.

    :param low: smallest width and height
    :return: the converter, giving a non-empty list of ``(width, height)``
    """
    one = size_type(low)

    def convert(text: str) -> List[Tuple[int, int]]:
        return [one(part) for part in text.split(',')]

    return convert


def int_type(low: int, high: Optional[int] = None) -> Callable[[str], int]:
    """
    Return an argparse ``type`` for a whole number in a range.

    :param low: the smallest value
    :param high: the largest value, or None for no limit
    :return: the converter
    """
    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value > high):
            limit = f'at least {low}' if high is None else f'{low}-{high}'
            raise argparse.ArgumentTypeError(f'{text!r}: give a whole number, {limit}')
        return value

    return convert


def format_size(size: Tuple[int, int]) -> str:
    """
    Write a size back as ``WIDTHxHEIGHT``.

    :param size: ``(width, height)``
    :return: such as ``640x480``
    """
    return f'{size[0]}x{size[1]}'


def same_path(first: Path, second: Path) -> bool:
    """
    Tell whether two paths name the same file or folder, through links and relative paths.

    :param first: a path, existing or not
    :param second: another
    :return: True when both lead to one file (or would)
    """
    try:
        if os.path.samefile(first, second):
            return True
    except OSError:
        pass
    return Path(os.path.realpath(first)) == Path(os.path.realpath(second))


def inside(path: Path, folder: Path) -> bool:
    """
    Tell whether a path lies within a folder (or is it), through links and relative paths.

    :param path: a path, existing or not
    :param folder: the folder
    :return: True when ``path`` is ``folder`` or below it
    """
    resolved, base = Path(os.path.realpath(path)), Path(os.path.realpath(folder))
    return resolved == base or base in resolved.parents or same_path(path, folder)


def input_problem(path: Path) -> Optional[str]:
    """
    Say what is wrong with an input path that must exist.

    :param path: the input
    :return: ``no such file: PATH`` when it does not exist, else None
    """
    return None if path.exists() else f'no such file: {path}'


def output_problem(path: Path, inputs: Iterable[Path] = (),
                   folder_output: bool = False) -> Optional[str]:
    """
    Say what is wrong with an output path, before any work: its folder, or an input it hits.

    Whether the output exists already is left to the tool (``--overwrite``).

    :param path: the file (or, with ``folder_output``, the folder) to write
    :param inputs: what the tool reads; the output may neither be one, hold one nor lie in one
    :param folder_output: the output is a folder the tool creates and fills
    :return: the problem as a sentence, or None
    """
    parent = Path(os.path.abspath(path)).parent
    if not parent.exists():
        return (f'no such folder: {parent} (for {path}); create it first or write '
                'somewhere else')
    if not parent.is_dir():
        return f'{parent} is not a folder (for {path})'
    if path.is_dir() and not folder_output:
        return f'{path} is a folder; name a file to write'
    for source in inputs:
        if same_path(path, source):
            return (f'{path} is the input {source}; writing it would destroy the input: '
                    'write to another path')
        if source.exists() and (inside(source, path) or (source.is_dir() and
                                                         inside(path, source))):
            where = 'holds' if inside(source, path) else 'lies in'
            return (f'{path} {where} the input {source}; writing it would damage the input: '
                    'write somewhere else')
    return None


def check_paths(parser: argparse.ArgumentParser, outputs: Mapping[str, Optional[Path]],
                inputs: Iterable[Optional[Path]] = (), folder_outputs: Iterable[str] = ()) \
        -> None:
    """
    Refuse, as a usage error, outputs in missing folders, on an input or on each other.

    :param parser: the tool's parser (its ``error`` exits with status 2)
    :param outputs: option name (as the user typed it) to the path given, or None when unused
    :param inputs: the paths the tool reads (None entries are skipped)
    :param folder_outputs: the option names whose output is a folder
    """
    sources = [path for path in inputs if path is not None]
    given = [(name, path) for name, path in outputs.items() if path is not None]
    for position, (name, path) in enumerate(given):
        problem = output_problem(path, sources, name in folder_outputs)
        if problem is not None:
            parser.error(f'{name}: {problem}')
        for other_name, other in given[:position]:
            if same_path(path, other):
                parser.error(f'{name} and {other_name} are the same path {path}: give each '
                             'its own')


def bag_problem(path: Path, video_hint: str = '') -> Optional[str]:
    """
    Say why a path cannot be a bag, from its name and folder alone.

    :param path: a ROS 2 bag folder or a ROS 1 ``.bag`` file
    :param video_hint: what to add when the path looks like a video file
    :return: the problem as a sentence, or None when it may be a bag
    """
    if not path.exists():
        return f'no such file: {path}'
    if path.is_dir():
        if (path / BAG_METADATA).is_file():
            return None
        what = 'an empty folder' if not any(path.iterdir()) else f'it has no {BAG_METADATA}'
        return (f'{path} is not a ROS 2 bag ({what}): give a bag folder, as ros2 bag record '
                'writes it, or a ROS 1 .bag file')
    if path.suffix == '.bag':
        return None
    if path.suffix in ('.db3', '.mcap'):
        return f'{path} is a file inside a ROS 2 bag: give its folder, {path.parent}'
    hint = f'; {video_hint}' if video_hint and path.suffix.lower() in VIDEO_SUFFIXES else ''
    return f'{path} is not a bag: give a ROS 2 bag folder or a ROS 1 .bag file{hint}'


def first_line(error: BaseException) -> str:
    """
    Return the first line of an exception's message, for a one-line report.

    :param error: any exception
    :return: its first non-empty line, or its type's name when it has no message
    """
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


def json_ready(value: Any) -> Any:
    """
    Replace the numbers JSON lacks (NaN, infinities) by null, in nested results.

    :param value: a number, or dicts, lists and tuples of them (nested to any depth)
    :return: the same, every non-finite float replaced by None, tuples made lists
    """
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    return None if isinstance(value, float) and not math.isfinite(value) else value


def json_text(value: Any, indent: int) -> str:
    """
    Return results as strict JSON, what every ``--json`` and report file holds.

    :param value: the results (see :func:`json_ready`)
    :param indent: spaces per level
    :return: the JSON text, NaN and infinities written as null
    """
    return json.dumps(json_ready(value), indent=indent, allow_nan=False)
