"""
Run the ``vidstab`` Python package on one video, for ``stabilizer_compare``.

``vidstab`` pins an older numpy and OpenCV than this package, so it lives in a venv of its own
and this script is run by that venv's Python, by path: it imports only ``vidstab``, OpenCV and
the standard library. It stabilizes INPUT into OUTPUT (FFV1, lossless) with
``VidStab.stabilize`` and prints one JSON line: frames, the run's wall time, and the time of a
decode-only and an encode-only pass over the same frames, so the caller can leave both out.
"""

import json
import sys
import time

import cv2
from vidstab import VidStab


def _decode(path: str) -> list:
    capture = cv2.VideoCapture(path)
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def _no_window() -> None:
    """Stand in for ``cv2.destroyAllWindows``: no window was opened."""


def main() -> int:
    """
    Stabilize ``argv[1]`` into ``argv[2]`` with a ``argv[3]``-frame smoothing window.

    :return: process exit code
    """
    source, destination, window = sys.argv[1], sys.argv[2], int(sys.argv[3])
    start = time.perf_counter()
    frames = _decode(source)
    decode_seconds = time.perf_counter() - start
    height, width = frames[0].shape[:2]
    start = time.perf_counter()
    writer = cv2.VideoWriter(destination, cv2.VideoWriter_fourcc(*'FFV1'), 30.0, (width, height))
    for frame in frames:
        writer.write(frame)
    writer.release()
    encode_seconds = time.perf_counter() - start
    cv2.destroyAllWindows = _no_window  # it ends every run with this; headless OpenCV lacks it
    start = time.perf_counter()
    VidStab().stabilize(input_path=source, output_path=destination, smoothing_window=window,
                        output_fourcc='FFV1', border_type='black', show_progress=False)
    seconds = time.perf_counter() - start
    print(json.dumps({'frames': len(frames), 'seconds': seconds,
                      'decode_seconds': decode_seconds, 'encode_seconds': encode_seconds}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
