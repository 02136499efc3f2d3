"""``stabilize_video``: stabilize a video file with the same core and report as the node."""

import argparse
from collections import Counter
from pathlib import Path
import sys
from typing import Any, Dict, List, Optional, Sequence

from .progress import Progress
from .run import Emitted, OfflineRun, run_tool
from ..bridge.settings import Settings
from ..cli import check_paths, input_problem, output_problem, ToolError
from ..evaluation.video_io import (open_video_writer, SideBySide, to_bgr8, VIDEO_CODECS,
                                   VideoReader)


def stabilize_video(source: Path, destination: Path, settings: Optional[Settings] = None,
                    side_by_side: bool = False, overwrite: bool = False,
                    progress_stream: Any = sys.stderr) -> Dict[str, Any]:
    """
    Stabilize a video file into another one of the same size and frame rate.

    Frames are stamped ``index / fps``.

    :param source: mp4, avi, mkv, ... file OpenCV can read
    :param destination: output file; ``.mkv``/``.avi`` are written lossless (FFV1)
    :param settings: stabilizer settings (defaults when None)
    :param side_by_side: write original | stabilized instead of the stabilized frames alone
    :param overwrite: replace an existing destination
    :param progress_stream: where the progress bar goes (shown only on a terminal)
    :return: the report (see :meth:`stabilizer_ros.offline.run.OfflineRun.report`)
    :raises ToolError: when the input is missing or cannot be read, or the output is the
        input, lies in a missing folder or exists
    """
    problem = input_problem(source) or output_problem(destination, [source])
    if problem is not None:
        raise ToolError(problem)
    if destination.exists() and not overwrite:
        raise ToolError(f'{destination} exists; pass --overwrite to replace it')
    if destination.suffix.lower() not in VIDEO_CODECS:
        raise ToolError(f'{destination}: unknown video extension; use one of '
                        f'{", ".join(sorted(VIDEO_CODECS))}')
    video = VideoReader(source)
    fps = video.fps
    run = OfflineRun((settings or Settings()).core, keep_originals=side_by_side)
    output = _Output(destination, fps, side_by_side, run)
    progress, rejected, index, interrupted = (Progress(video.frame_count, progress_stream),
                                              Counter(), 0, False)
    try:
        for frame in video:
            try:
                output.write(run.push(frame, index / fps))
            except ValueError as error:
                if not rejected:
                    print(f'warning: skipped frame {index}: {error}', file=sys.stderr)
                rejected['unusable_image'] += 1
            index += 1
            progress.update(index)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        output.write(run.flush())
        output.close()
        progress.close()
        video.close()
    if not run.per_frame:
        raise ToolError(f'{source}: no frame could be read')
    return run.report(rejected, interrupted)


class _Output:
    """The stabilized video, or the side-by-side one."""

    def __init__(self, path: Path, fps: float, side_by_side: bool, run: OfflineRun) -> None:
        self._path, self._fps, self._run = path, fps, run
        self._side = SideBySide(path, fps) if side_by_side else None
        self._writer = None

    def write(self, emitted: List[Emitted]) -> None:
        for item in emitted:
            image = item.frame.image
            if self._side is not None:
                self._side.write(self._run.originals.pop(item.frame.index), image)
                continue
            if self._writer is None:
                self._writer = open_video_writer(self._path, self._fps,
                                                 (image.shape[1], image.shape[0]))
            self._writer.write(to_bgr8(image))

    def close(self) -> None:
        if self._side is not None:
            self._side.close()
        if self._writer is not None:
            self._writer.release()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``stabilize_video``.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    :return: 0 when done, 1 on bad input, 2 on a usage mistake, 130 when interrupted
    """
    parser = argparse.ArgumentParser(prog='stabilize_video', description=__doc__.strip()
                                     .splitlines()[0].split(': ', 1)[1])
    parser.add_argument('input', type=Path, help='video file')
    parser.add_argument('output', type=Path, help='video file to write (.mkv: lossless FFV1)')
    parser.add_argument('--params-file', type=Path, help="the node's parameters YAML")
    parser.add_argument('--report', type=Path, help='write the JSON report here')
    parser.add_argument('--plot', type=Path, help='write the trajectory PNG here')
    parser.add_argument('--side-by-side', action='store_true',
                        help='write original | stabilized')
    parser.add_argument('--overwrite', action='store_true', help='replace an existing output')
    args = parser.parse_args(argv)
    check_paths(parser, {'output': args.output, '--report': args.report, '--plot': args.plot},
                [args.input, args.params_file])
    return run_tool(
        'stabilize_video', lambda settings: stabilize_video(
            args.input, args.output, settings, args.side_by_side, args.overwrite),
        args.params_file, args.report, args.plot,
        lambda report: f'{args.input} -> {args.output}')


if __name__ == '__main__':
    sys.exit(main())
