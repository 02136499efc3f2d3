"""
``stabilizer_evaluate``: score a stabilized video against its original, with no ground truth.

ORIGINAL and STABILIZED are each a video file or ``BAG:TOPIC``: a ROS 1 ``.bag`` file or a
ROS 2 bag directory, and a ``sensor_msgs/Image`` or ``CompressedImage`` topic in it. For both
videos it prints the ITF (full frame and central region) and the translation and rotation
stability scores, and for the stabilized one the cropping ratio and distortion
(:mod:`~stabilizer_ros.evaluation.paper_metrics` and
:mod:`~stabilizer_ros.evaluation.standard_metrics` define each). Frame i of the stabilized
video is paired with frame i of the original; when both are bags, frames are paired by header
stamp instead, so a dropped message does not shift every later pair.
"""

import argparse
import math
from pathlib import Path
import sys
from typing import Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from .paper_metrics import ItfMeter
from .standard_metrics import CroppingMeter, StabilityMeter
from .video_io import video_frames
from ..bridge.conversions import decode
from ..cli import bag_problem, check_paths, first_line, INTERRUPTED, json_text, ToolError

BAG_SUFFIXES = ('.bag', '.db3', '.mcap')
IMAGE_TYPE = 'sensor_msgs/msg/Image'
COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
Keyed = Tuple[int, np.ndarray]


class EvaluationError(ToolError):
    """A source that cannot be read, with a sentence for the user."""


def parse_source(text: str) -> Tuple[Path, Optional[str]]:
    """
    Split a source argument into a path and, for a bag, a topic.

    A path that exists and is not a bag is a video. Otherwise the argument is split at the
    first ``:`` whose left part exists (so a topic may hold ``:`` and a path need not).

    :param text: ``video.mp4``, ``recording.bag:/camera/image_raw`` or ``bag_dir:/topic``
    :return: ``(path, None)`` for a video, ``(path, topic)`` for a bag
    :raises EvaluationError: when no path of the argument exists, or a bag lacks its topic
    """
    path = Path(text)
    if path.is_file() and path.suffix not in BAG_SUFFIXES:
        return path, None
    for index, character in enumerate(text):
        if character == ':' and index and Path(text[:index]).exists():
            topic = text[index + 1:]
            if not topic:
                break
            return Path(text[:index]), topic
    if path.exists():
        raise EvaluationError(f'{text} is a bag: name its image topic as {text}:TOPIC')
    raise EvaluationError(f'no such file: {text} (give a video file, or BAG:TOPIC)')


def read_bag(path: Path, topic: str) -> Iterator[Keyed]:
    """
    Yield the images of one bag topic with their header stamps, in bag order.

    :param path: a ROS 1 ``.bag`` file, or a ROS 2 bag directory (or its ``.db3``/``.mcap``)
    :param topic: an Image or CompressedImage topic (the leading ``/`` may be left out)
    :return: an iterator of ``(stamp in ns, image)``
    :raises EvaluationError: when the path is not a readable bag, or the topic is missing or
        holds no images
    """
    from rosbags.highlevel import AnyReader, AnyReaderError  # only bags need rosbags
    from rosbags.typesys import get_typestore, Stores

    if path.is_file() and path.suffix in BAG_SUFFIXES[1:]:
        path = path.parent
    problem = bag_problem(path, 'a video file is named without :TOPIC')
    if problem is not None:
        raise EvaluationError(problem)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as error:
        raise EvaluationError(f'{path} cannot be read as a bag ({first_line(error)}); give a '
                              'ROS 1 .bag file or a ROS 2 bag folder') from None
    try:
        connections = [c for c in reader.connections
                       if c.topic.lstrip('/') == topic.lstrip('/')]
        images = [c for c in connections if c.msgtype in (IMAGE_TYPE, COMPRESSED_TYPE)]
        if not images:
            found = sorted({c.topic for c in reader.connections
                            if c.msgtype in (IMAGE_TYPE, COMPRESSED_TYPE)})
            what = 'is not in' if not connections else 'holds no images in'
            raise EvaluationError(f'topic {topic} {what} {path}; its image topics: '
                                  f'{", ".join(found) or "none"}')
        for connection, _, raw in reader.messages(connections=images):
            msg = reader.deserialize(raw, connection.msgtype)
            image, _ = decode(msg, compressed=connection.msgtype == COMPRESSED_TYPE)
            yield int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec), \
                image
    finally:
        reader.close()


def read_source(text: str, by_stamp: bool) -> Iterator[Keyed]:
    """
    Yield the frames of a source argument with the key they are paired by.

    :param text: a video path or ``BAG:TOPIC`` (see :func:`parse_source`)
    :param by_stamp: key bag frames by header stamp (ns) rather than by their index
    :return: an iterator of ``(key, image)``
    """
    path, topic = parse_source(text)
    if topic is None:
        yield from enumerate(video_frames(path))
    elif by_stamp:
        yield from read_bag(path, topic)
    else:
        yield from enumerate(image for _, image in read_bag(path, topic))


class StreamMeter:
    """The no-reference metrics of one stream: ITF, central ITF, stability."""

    def __init__(self, region: float) -> None:
        self.full = ItfMeter()
        self.central = ItfMeter(region)
        self.stability = StabilityMeter()

    def add(self, frame: np.ndarray) -> None:
        self.full.add(frame)
        self.central.add(frame)
        self.stability.add(frame)

    def values(self) -> Dict[str, float]:
        translation, rotation = self.stability.value
        return {'itf': self.full.value, 'itf_central': self.central.value,
                'stability_translation': translation, 'stability_rotation': rotation}


def evaluate(original: Iterable[Keyed], stabilized: Iterable[Keyed],
             region: float = 0.8) -> Tuple[Dict[str, Dict[str, float]], Dict[str, int]]:
    """
    Score two keyed frame streams; frames with equal keys are an (input, output) pair.

    Both streams are read once, side by side (merged by key, so keys must increase), and
    only the previous frame of each is kept.

    :param original: ``(key, image)`` of the input video, keys increasing
    :param stabilized: ``(key, image)`` of the stabilized video, keys increasing
    :param region: fraction of width and height, centred, of the central ITF
    :return: the metrics, ``{'original': {...}, 'stabilized': {...}}`` (NaN where undefined),
        and counts: frames of each, pairs, pairs and steps whose homography fit failed, and
        ``interrupted`` (1 when Ctrl-C stopped the reading: the metrics cover the frames read)
    """
    streams = {'original': StreamMeter(region), 'stabilized': StreamMeter(region)}
    cropping = CroppingMeter()
    frames = {'original': 0, 'stabilized': 0}
    sources = {'original': iter(original), 'stabilized': iter(stabilized)}
    current = {name: next(source, None) for name, source in sources.items()}

    def advance(name: str) -> np.ndarray:
        image = current[name][1]
        streams[name].add(image)
        frames[name] += 1
        current[name] = next(sources[name], None)
        return image

    interrupted = False
    try:
        while current['original'] is not None or current['stabilized'] is not None:
            first, second = current['original'], current['stabilized']
            if second is None or (first is not None and first[0] < second[0]):
                advance('original')
            elif first is None or second[0] < first[0]:
                advance('stabilized')
            else:
                cropping.add(advance('original'), advance('stabilized'))
    except KeyboardInterrupt:
        interrupted = True
    results = {name: meter.values() for name, meter in streams.items()}
    results['stabilized'].update(cropping_ratio=cropping.cropping_ratio,
                                 distortion=cropping.distortion)
    counts = {'frames_original': frames['original'], 'frames_stabilized': frames['stabilized'],
              'pairs': cropping.pairs + cropping.failed, 'failed_pairs': cropping.failed,
              'failed_steps_original': streams['original'].stability.failed,
              'failed_steps_stabilized': streams['stabilized'].stability.failed,
              'interrupted': int(interrupted)}
    return results, counts


ROWS = (('itf', 'ITF, full frame (dB)'), ('itf_central', 'ITF, central {region:.0%} (dB)'),
        ('stability_translation', 'stability, translation'),
        ('stability_rotation', 'stability, rotation'),
        ('cropping_ratio', 'cropping ratio'), ('distortion', 'distortion'))


def format_table(results: Dict[str, Dict[str, float]], counts: Dict[str, int],
                 region: float) -> List[str]:
    """
    Lay the metrics out as a text table, one metric a row, original and stabilized columns.

    :param results: the metrics from :func:`evaluate`
    :param counts: the counts from :func:`evaluate`
    :param region: the central region's fraction, for its row's name
    :return: the lines of the table
    """
    def cell(value: Optional[float]) -> str:
        return '-' if value is None else 'nan' if math.isnan(value) else f'{value:.4f}'

    lines = [f'{"metric":<28}{"original":>12}{"stabilized":>12}']
    for key, name in ROWS:
        lines.append(f'{name.format(region=region):<28}{cell(results["original"].get(key)):>12}'
                     f'{cell(results["stabilized"].get(key)):>12}')
    lines.append(f'{"frames":<28}{counts["frames_original"]:>12}'
                 f'{counts["frames_stabilized"]:>12}')
    lines.append(f'pairs {counts["pairs"]} (fit failed {counts["failed_pairs"]}); '
                 f'consecutive fits failed: original {counts["failed_steps_original"]}, '
                 f'stabilized {counts["failed_steps_stabilized"]}')
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Evaluate a stabilized video against its original and print the table.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: process exit code: 0, 1 when a source cannot be read, 2 on a usage mistake, 130
        when interrupted (the table then covers the frames read)
    """
    summary = __doc__.strip().splitlines()[0].replace('``', '')
    parser = argparse.ArgumentParser(description=summary)
    parser.add_argument('original', help='input video file, or BAG:TOPIC')
    parser.add_argument('stabilized', help='stabilized video file, or BAG:TOPIC')
    parser.add_argument('--region', type=float, default=0.8,
                        help='fraction of width and height, centred, of the central ITF')
    parser.add_argument('--json', type=Path, help='also write the metrics to this JSON file')
    args = parser.parse_args(argv)
    if not 0.0 < args.region <= 1.0:
        parser.error('--region must be in (0, 1]')
    try:
        sources = [parse_source(text) for text in (args.original, args.stabilized)]
    except EvaluationError as error:
        print(f'stabilizer_evaluate: {error}', file=sys.stderr)
        return 1
    check_paths(parser, {'--json': args.json}, [path for path, _ in sources])
    by_stamp = all(topic is not None for _, topic in sources)
    try:
        results, counts = evaluate(read_source(args.original, by_stamp),
                                   read_source(args.stabilized, by_stamp), args.region)
    except (ToolError, ValueError) as error:
        print(f'stabilizer_evaluate: {first_line(error)}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('stabilizer_evaluate: interrupted before any frame was scored', file=sys.stderr)
        return INTERRUPTED
    if counts['interrupted']:
        print(f'stabilizer_evaluate: interrupted: the table covers the first '
              f'{counts["frames_original"]} original and {counts["frames_stabilized"]} '
              'stabilized frames', file=sys.stderr)
    print(f'original:   {args.original}')
    print(f'stabilized: {args.stabilized} (pairs by {"stamp" if by_stamp else "frame index"})')
    for line in format_table(results, counts, args.region):
        print('  ' + line)
    if counts['frames_original'] != counts['frames_stabilized'] and not counts['interrupted']:
        print(f'  warning: {counts["frames_original"]} original frames against '
              f'{counts["frames_stabilized"]} stabilized ones', file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json_text(results, indent=2) + '\n')
    return INTERRUPTED if counts['interrupted'] else 0


if __name__ == '__main__':
    sys.exit(main())
