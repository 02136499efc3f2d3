"""
Camera paths inside a window of frames, relative to one frame of that window.

A similarity about the image centre is the complex map ``z -> a z + b`` with
``a = scale * exp(i theta)`` and ``b = tx + i ty`` (``z = x + i y`` centred): composing is
multiplying ``a`` and carrying ``b``, so a window's path is a cumulative sum in ``log a``.
Everything here is relative to a frame inside the window, never to the first frame of the
stream, so the values stay as small as the motion the window spans however long the stream is.
"""

import numpy as np


class StepWindow:
    """The inter-frame steps of the last ``size`` frames, kept as the complex map's terms."""

    def __init__(self, size: int) -> None:
        """
        Start an empty window.

        :param size: how many frames it holds at most
        """
        self._size = size
        # Each step is stored twice, ``size`` apart, so the window is one contiguous slice.
        self._log_a = np.zeros(2 * size, dtype=np.complex128)
        self._b = np.zeros(2 * size, dtype=np.complex128)
        self._count = 0

    def __len__(self) -> int:
        """Return how many frames the window holds."""
        return min(self._count, self._size)

    def append(self, log_scale: float, theta: float, tx: float, ty: float) -> None:
        """
        Add the step into the newest frame, ``cur_from_prev``.

        :param log_scale: its log scale
        :param theta: its roll, rad
        :param tx: its x translation, pixels
        :param ty: its y translation, pixels
        """
        slot = self._count % self._size
        self._log_a[slot] = self._log_a[slot + self._size] = complex(log_scale, theta)
        self._b[slot] = self._b[slot + self._size] = complex(tx, ty)
        self._count += 1

    def step(self, back: int) -> np.ndarray:
        """
        Return a held frame's step.

        :param back: which frame, counted back from the newest (0)
        :return: ``(log_scale, theta, tx, ty)``
        :raises IndexError: when the window does not hold that frame
        """
        if not 0 <= back < len(self):
            raise IndexError(f'step {back} back is not in a window of {len(self)}')
        slot = (self._count - 1 - back) % self._size
        log_a, b = self._log_a[slot], self._b[slot]
        return np.array([log_a.real, log_a.imag, b.real, b.imag])

    def revise(self, back: int, log_scale: float, theta: float, tx: float, ty: float) -> None:
        """
        Replace a held frame's step.

        :param back: which frame, counted back from the newest (0)
        :param log_scale: its new log scale
        :param theta: its new roll, rad
        :param tx: its new x translation, pixels
        :param ty: its new y translation, pixels
        :raises IndexError: when the window does not hold that frame
        """
        if not 0 <= back < len(self):
            raise IndexError(f'step {back} back is not in a window of {len(self)}')
        slot = (self._count - 1 - back) % self._size
        self._log_a[slot] = self._log_a[slot + self._size] = complex(log_scale, theta)
        self._b[slot] = self._b[slot + self._size] = complex(tx, ty)

    def paths(self, reference: int) -> np.ndarray:
        """
        Return every held frame's ``cur_from_reference``, oldest first.

        :param reference: the row (0 the oldest held frame) the paths are relative to
        :return: Nx4 float64 ``(log_scale, theta, tx, ty)``
        """
        held = len(self)
        start = (self._count - held) % self._size
        return relative_paths(self._log_a[start:start + held], self._b[start:start + held],
                              reference)


def relative_paths(log_a: np.ndarray, b: np.ndarray, reference: int) -> np.ndarray:
    """
    Return the ``cur_from_reference`` of consecutive frames from their inter-frame steps.

    :param log_a: ``log_scale + i theta`` of each frame's ``cur_from_prev`` (the first, the
        step into the first frame, is not used)
    :param b: ``tx + i ty`` of each frame's ``cur_from_prev``
    :param reference: the row the paths are relative to
    :return: Nx4 float64 ``(log_scale, theta, tx, ty)``
    """
    # The first step cancels out of every relative path, so it needs no zeroing; and the
    # offsets, summed in the reference's frame, never meet a scale from outside the window.
    result = np.empty((len(log_a), 2), dtype=np.complex128)
    log_relative = np.add.accumulate(log_a, out=result[:, 0])
    log_relative -= log_relative[reference]
    scale = np.exp(log_relative)
    offsets = np.add.accumulate(b / scale)
    offsets -= offsets[reference]
    np.multiply(scale, offsets, out=result[:, 1])
    return result.view(np.float64)
