"""Video files for the offline and evaluation tools: a writer per extension, FFV1 via ffmpeg."""

from pathlib import Path
import sys
from typing import Any

import cv2
import numpy as np

from ..cli import ToolError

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
