"""``stabilize_video``: stabilize a video file with the same core and report as the node."""

import argparse
from collections import Counter
import os
from pathlib import Path
import shutil
import subprocess
import sys
from typing import Any, Dict, List, Optional, Sequence

from .progress import Progress
from .run import OfflineRun, run_tool
from ..bridge.conversions import RejectReason
from ..bridge.settings import Settings
from ..cli import check_paths, input_problem, output_problem, ToolError
from ..core import StabilizedFrame
from ..evaluation.video_io import (open_video_writer, SideBySide, to_bgr8, VIDEO_CODECS,
                                   VideoReader)


def stabilize_video(source: Path, destination: Path, settings: Optional[Settings] = None,
                    side_by_side: bool = False, overwrite: bool = False,
                    progress_stream: Any = sys.stderr) -> Dict[str, Any]:
    """
    Stabilize a video file into another one of the same size and frame rate.

    Frames are stamped ``index / fps``. The source's audio track is copied into the output
    (re-encoded to AAC when the container refuses a copy); the report's ``audio`` says
    ``kept``, ``none`` or ``dropped (why)``.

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
    run = OfflineRun((settings or Settings()).core)
    output = _Output(destination, fps, side_by_side)
    progress, rejected, index, interrupted = (Progress(video.frame_count, progress_stream),
                                              Counter(), 0, False)
    try:
        for frame in video:
            try:
                output.write(run.push(frame, index / fps, tag=frame))
            except ValueError as error:
                if not rejected:
                    print(f'warning: skipped frame {index}: {error}', file=sys.stderr)
                rejected[RejectReason.REJECTED_BY_CORE] += 1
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
    audio = keep_audio(source, destination)
    if audio.startswith('dropped'):
        print(f'warning: {destination}: audio track {audio}', file=sys.stderr)
    report = run.report(rejected, interrupted)
    report.update(source=str(source), audio=audio)
    return report


def keep_audio(source: Path, destination: Path) -> str:
    """
    Copy the source's audio track into the written video, with ffmpeg.

    The output has one frame per input frame at the input's rate, so the track stays in sync.

    :param source: the input video
    :param destination: the video written (replaced by the muxed one on success)
    :return: ``kept``, ``none`` (the source has no audio) or ``dropped (why)``
    """
    ffprobe, ffmpeg = shutil.which('ffprobe'), shutil.which('ffmpeg')
    if ffprobe is None or ffmpeg is None:
        return 'dropped (ffmpeg is not on the PATH; install it to keep the audio)'
    probe = subprocess.run([ffprobe, '-v', 'error', '-select_streams', 'a', '-show_entries',
                            'stream=index', '-of', 'csv=p=0', str(source)],
                           capture_output=True, text=True)
    if probe.returncode != 0 or not probe.stdout.strip():
        return 'none' if probe.returncode == 0 else 'dropped (ffprobe cannot read the source)'
    muxed = destination.with_name(f'.{destination.stem}.audio{destination.suffix}')
    why = ''
    for audio_codec in ('copy', 'aac'):
        mux = subprocess.run([ffmpeg, '-hide_banner', '-nostdin', '-loglevel', 'error', '-y',
                              '-i', str(destination), '-i', str(source), '-map', '0:v:0',
                              '-map', '1:a', '-c:v', 'copy', '-c:a', audio_codec,
                              str(muxed)], capture_output=True, text=True)
        if mux.returncode == 0:
            os.replace(muxed, destination)
            return 'kept'
        why = (mux.stderr.strip().splitlines() or ['ffmpeg failed'])[-1]
    muxed.unlink(missing_ok=True)
    return f'dropped (ffmpeg: {why})'


class _Output:
    """The stabilized video, or the side-by-side one."""

    def __init__(self, path: Path, fps: float, side_by_side: bool) -> None:
        self._path, self._fps = path, fps
        self._side = SideBySide(path, fps) if side_by_side else None
        self._writer = None

    def write(self, frames: List[StabilizedFrame]) -> None:
        for frame in frames:
            image = frame.image
            if self._side is not None:
                self._side.write(frame.tag, image)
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
