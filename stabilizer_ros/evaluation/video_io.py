"""
Video files for the offline and evaluation tools, and the 8-bit frames they hold.

One reader (:class:`VideoReader`, with :func:`video_frames` and :func:`load_video` for its two
uses), a writer per extension (FFV1 via ffmpeg), and the conversions of any image the core
accepts to 8-bit BGR (for files) and 8-bit grey (for the metrics). ``vidstab_worker.py`` reads
its video on its own: it runs in the ``vidstab`` venv, which cannot import this package.
"""

from pathlib import Path
import sys
from types import TracebackType
from typing import Any, Iterator, List, Optional, Tuple, Type

import cv2
import numpy as np

from ..cli import ToolError
from ..core.estimation import to_estimation_grey

VIDEO_CODECS = {'.mkv': 'FFV1', '.avi': 'FFV1', '.mp4': 'mp4v', '.mov': 'mp4v'}


def open_video_writer(path: Path, fps: float, size: tuple) -> Any:
    """
    Open a colour video writer with the codec the extension calls for.

    ``.mkv`` and ``.avi`` get FFV1 (lossless), ``.mp4``/``.mov`` MPEG-4 part 2. OpenCV writes
    FFV1 with an alpha channel nobody uses, so FFV1 goes through ffmpeg (3 channels, ``bgr0``)
    when ffmpeg is on the PATH; without it OpenCV writes it, with a warning.

    :param path: output file
    :param fps: frame rate
    :param size: ``(width, height)``
    :return: the opened writer (``write(frame)``, ``release()``, like ``cv2.VideoWriter``)
    :raises ToolError: for an unknown extension, a missing folder, or when it cannot be opened
    """
    codec = VIDEO_CODECS.get(path.suffix.lower())
    if codec is None:
        raise ToolError(f'{path}: unknown video extension; use one of '
                        f'{", ".join(sorted(VIDEO_CODECS))}')
    import shutil

    folder = path.absolute().parent
    if not folder.is_dir():
        raise ToolError(f'no such folder: {folder} (for {path}); create it first or write '
                        'somewhere else')
    if codec == 'FFV1':
        ffmpeg = shutil.which('ffmpeg')
        if ffmpeg is not None:
            return FfmpegWriter(ffmpeg, path, fps, size)
        _warn_once('ffmpeg is not on the PATH, so OpenCV writes the FFV1 video with an unused '
                   'alpha channel (a bigger file); install ffmpeg to get 3 channels')
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), fps, size)
    if not writer.isOpened():
        raise ToolError(f'{path}: OpenCV cannot write {codec} video here')
    return writer


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """
    Return a BGR uint8 copy of any image the core accepts, for video files.

    :param image: grey (8 or 16 bits), BGR or BGRA
    :return: HxWx3 uint8
    """
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.ndim == 2 or image.shape[2] == 1:
        return cv2.cvtColor(image.reshape(image.shape[:2]), cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR) if image.shape[2] == 4 else image


def to_grey8(image: np.ndarray) -> np.ndarray:
    """
    Return the 8-bit grey image of any image the core accepts, as the metrics read it.

    :param image: grey (8 or 16 bits, whose high byte is kept), BGR or BGRA
    :return: HxW uint8
    """
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    return to_estimation_grey(image, 1.0)


class VideoReader:
    """A video file opened for reading: its frame rate and stated length, then its frames."""

    def __init__(self, path: Path) -> None:
        """
        Open the file.

        :param path: any file OpenCV's video reader opens
        :raises ToolError: when OpenCV cannot open it as a video
        """
        self._capture = cv2.VideoCapture(str(path))
        if not self._capture.isOpened():
            raise ToolError(f'{path}: OpenCV cannot read this video (not a video file, or a '
                            'codec this OpenCV lacks)')
        self.fps: float = self._capture.get(cv2.CAP_PROP_FPS) or 30.0
        self.frame_count: Optional[int] = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT)) \
            or None

    def __iter__(self) -> Iterator[np.ndarray]:
        """Yield the frames not read yet, HxWx3 uint8 BGR, until the file ends."""
        while True:
            ok, frame = self._capture.read()
            if not ok:
                return
            yield frame

    def close(self) -> None:
        """Release the file."""
        self._capture.release()

    def __enter__(self) -> 'VideoReader':
        """Return the reader, to be closed on leaving the block."""
        return self

    def __exit__(self, kind: Optional[Type[BaseException]], error: Optional[BaseException],
                 trace: Optional[TracebackType]) -> None:
        """Close the reader."""
        self.close()


def video_frames(path: Path) -> Iterator[np.ndarray]:
    """
    Yield the frames of a video file one at a time (the file is opened on the first).

    :param path: any file OpenCV's video reader opens
    :return: an iterator of HxWx3 uint8 BGR frames
    :raises ToolError: when the file cannot be opened as a video
    """
    with VideoReader(path) as video:
        yield from video


def load_video(path: Path) -> Tuple[List[np.ndarray], float]:
    """
    Read every frame of a video file into memory, with its frame rate.

    :param path: any file OpenCV's video reader opens
    :return: the frames and the frame rate (30 fps when the file does not say)
    :raises ToolError: when the file cannot be opened as a video
    """
    with VideoReader(path) as video:
        return list(video), video.fps


_WARNED = set()


def _warn_once(text: str) -> None:
    if text not in _WARNED:
        _WARNED.add(text)
        print(f'warning: {text}', file=sys.stderr)


class FfmpegWriter:
    """A ``cv2.VideoWriter`` look-alike that pipes BGR frames into ffmpeg's FFV1 encoder."""

    def __init__(self, ffmpeg: str, path: Path, fps: float, size: tuple) -> None:
        """
        Start ffmpeg, reading raw ``bgr24`` frames and writing lossless FFV1 in ``bgr0``.

        ffmpeg runs in a session of its own, so Ctrl-C reaches only the tool, which then
        writes the frames it still holds and closes the file.

        :param ffmpeg: the ffmpeg executable
        :param path: output file
        :param fps: frame rate
        :param size: ``(width, height)``
        :raises ToolError: when ffmpeg cannot be started
        """
        from fractions import Fraction
        import subprocess
        import tempfile

        self._path, self._size = path, (int(size[0]), int(size[1]))
        self._log = tempfile.TemporaryFile()
        rate = Fraction(fps).limit_denominator(100_000)
        command = [ffmpeg, '-hide_banner', '-nostdin', '-loglevel', 'error', '-y',
                   '-f', 'rawvideo', '-pix_fmt', 'bgr24', '-s', f'{self._size[0]}x'
                   f'{self._size[1]}', '-r', f'{rate.numerator}/{rate.denominator}', '-i', '-',
                   '-an', '-c:v', 'ffv1', '-pix_fmt', 'bgr0', str(path)]
        try:
            self._process = subprocess.Popen(command, stdin=subprocess.PIPE,
                                             stdout=subprocess.DEVNULL, stderr=self._log,
                                             start_new_session=True)
        except OSError as error:
            self._log.close()
            raise ToolError(f'{path}: cannot start ffmpeg to write FFV1: {error}') from error

    def isOpened(self) -> bool:  # noqa: N802, the name cv2.VideoWriter gives it
        """
        Tell whether ffmpeg still takes frames.

        :return: True while it runs
        """
        return self._process.poll() is None

    def write(self, frame: np.ndarray) -> None:
        """
        Add one frame; a frame of another size is scaled to the video's.

        :param frame: HxWx3 (or HxW) uint8
        :raises ToolError: when ffmpeg stopped
        """
        frame = to_bgr8(frame)
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size, interpolation=cv2.INTER_AREA)
        try:
            self._process.stdin.write(np.ascontiguousarray(frame).tobytes())
        except (BrokenPipeError, ValueError) as error:
            raise ToolError(f'{self._path}: ffmpeg stopped writing: {self._error()}') \
                from error

    def release(self) -> None:
        """
        Finish the file and wait for ffmpeg.

        :raises ToolError: when ffmpeg failed
        """
        if self._process.stdin.closed:
            return
        try:
            self._process.stdin.close()
        except BrokenPipeError:
            pass
        code = self._process.wait()
        message = self._error()
        self._log.close()
        if code != 0:
            raise ToolError(f'{self._path}: ffmpeg could not write the video: {message}')

    def _error(self) -> str:
        if self._log.closed:
            return 'see above'
        self._log.seek(0)
        text = self._log.read().decode(errors='replace').strip()
        return text.splitlines()[-1] if text else 'no message'


def _label(image: np.ndarray, text: str, left: int) -> None:
    """Write ``text`` in the top-left corner of a half, white on a dark outline."""
    scale = max(0.4, image.shape[0] / 600)
    origin = (left + int(8 * scale), int(24 * scale))
    for colour, thickness in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, colour,
                    max(1, int(thickness * scale)), cv2.LINE_AA)


class SideBySide:
    """Write original | stabilized frames into one video, labelled, opened at the first frame."""

    def __init__(self, path: Path, fps: float) -> None:
        """
        Prepare the writer.

        :param path: output video
        :param fps: frame rate
        """
        self._path, self._fps = path, fps
        self._writer: Optional[cv2.VideoWriter] = None
        self._size: Optional[tuple] = None

    def write(self, original: np.ndarray, stabilized: np.ndarray) -> None:
        """
        Add one pair; pairs of another size than the first are scaled to it.

        :param original: the input frame
        :param stabilized: its output
        """
        pair = np.hstack([to_bgr8(original), to_bgr8(stabilized)])
        half = original.shape[1]
        for text, left in (('original', 0), ('stabilized', half)):
            _label(pair, text, left)
        if self._writer is None:
            self._size = (pair.shape[1], pair.shape[0])
            self._writer = open_video_writer(self._path, self._fps, self._size)
        if (pair.shape[1], pair.shape[0]) != self._size:
            pair = cv2.resize(pair, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(pair)

    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.release()
