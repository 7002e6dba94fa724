"""Frame sources: the frames of an animation file handed out on demand (issue 24).

:func:`spectramesh.io.open_frames` returns a :class:`FrameSource` that knows the counts,
faces and timing of a clip without holding its positions, and reads ``frames(a, b)`` when
asked, so that an encoder or a converter holds one window of a long cache at a time:

==========================  =================================================================
format                      how frames are read
==========================  =================================================================
``.pc2`` / ``.mdd``         positional reads of the frame range (float32 in the file)
``.npz``                    the ``vertices`` member read from its offset (stored members) or
                            streamed through its decompressor (deflated members)
folder / glob of ``.obj``   file by file
others (glTF, USD, tar)     read whole on open, then sliced (no per-sample reader yet)
==========================  =================================================================

The point caches are read with ``pread``-style reads, not a memory map: a file truncated
while it is read then gives :class:`~spectramesh.errors.UnreadableFileError`, where a
memory map would kill the process with SIGBUS.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from ..animation import Animation
from ..errors import (
    ENVIRONMENT_ERRNOS,
    InconsistentFramesError,
    NonFiniteError,
    UnreadableFileError,
    UsageError,
)

__all__ = ["FrameSource", "InMemoryFrames", "PositionalFrames"]


class FrameSource(ABC):
    """The frames of one animation, read on demand.

    Attributes
    ----------
    n_frames, n_vertices : int
    faces : (T, 3) int64
    times : (F,) float64 or None
    fps : float or None
    name : str or None
    extras : dict
        What the whole-file reader puts in :attr:`Animation.extras` (small arrays only).
    stored_dtype : numpy.dtype
        Precision of the positions in the file (float32 for point caches).

    Notes
    -----
    Use as a context manager (or call :meth:`close`) to release the file.
    """

    stored_dtype = np.dtype(np.float64)

    def __init__(self, *, n_frames: int, faces, times=None, fps=None, name=None,
                 extras=None, first=None, label: str = "animation"):
        self.label = label
        if first is None:
            first = self._read(0, 1)
        first = np.asarray(first)
        # The Animation's own checks, once, on the first frame (faces, vertex count).
        probe = Animation(first.reshape(1, -1, 3).astype(np.float64), faces)
        self.n_frames = int(n_frames)
        self.n_vertices = probe.n_vertices
        self.faces = probe.faces
        if times is not None:
            times = np.asarray(times, dtype=np.float64).reshape(-1)
            if times.shape[0] != self.n_frames:
                raise InconsistentFramesError(
                    f"{label}: {times.shape[0]} frame times for {self.n_frames} frames")
        self.times = times
        self.fps = None if fps is None else float(fps)
        if self.fps is None and times is not None and self.n_frames > 1:
            dt = np.diff(times)
            if np.all(dt > 0) and np.ptp(dt) <= 1e-3 * dt.mean():
                self.fps = float(1.0 / dt.mean())
        self.name = name
        self.extras = dict(extras or {})

    # -- what a subclass provides -------------------------------------------------------
    @abstractmethod
    def _read(self, start: int, stop: int) -> np.ndarray:
        """Return frames ``start:stop`` as stored, ``(stop - start, V, 3)``."""

    def close(self) -> None:  # noqa: B027 - a source over memory holds no file
        """Release the file (frames can no longer be read); nothing for a source in memory."""

    # -- the public reads ---------------------------------------------------------------
    def __len__(self) -> int:
        return self.n_frames

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frames(self, start: int = 0, stop: int | None = None, *,
               dtype=np.float64) -> np.ndarray:
        """Return frames ``start:stop`` (Python slice bounds, step 1).

        Parameters
        ----------
        start, stop : int
            Frame range; ``stop`` None means to the end; negative values count from the end.
        dtype : numpy dtype
            ``float64`` (the public convention) or ``float32`` (half the memory; exact for
            point caches, which store float32).

        Returns
        -------
        (stop - start, V, 3) ndarray of ``dtype``

        Raises
        ------
        NonFiniteError
            A position in the range is NaN or Inf (names the frame).
        UnreadableFileError
            The file changed or was truncated since it was opened.
        """
        start, stop, step = slice(start, stop).indices(self.n_frames)
        if step != 1:
            raise UsageError("frames(start, stop) reads a contiguous range")
        if stop <= start:
            return np.zeros((0, self.n_vertices, 3), dtype=dtype)
        raw = self._read(start, stop)
        with np.errstate(invalid="ignore", over="ignore"):
            X = np.asarray(raw, dtype=dtype).reshape(stop - start, self.n_vertices, 3)
        bad = ~np.isfinite(X)
        if bad.any():
            f, v, _ = np.argwhere(bad)[0]
            raise NonFiniteError(
                f"{self.label}: vertex positions are NaN or Inf (first: frame "
                f"{start + int(f)}, vertex {int(v)})")
        return X

    def windows(self, size: int, *, dtype=np.float64):
        """Yield ``(start, frames)`` for consecutive windows of ``size`` frames."""
        if size <= 0:
            raise UsageError(f"window size must be positive, got {size}")
        for a in range(0, self.n_frames, size):
            yield a, self.frames(a, min(a + size, self.n_frames), dtype=dtype)

    def animation(self, *, dtype=np.float64) -> Animation:
        """Read every frame into an :class:`~spectramesh.Animation`."""
        return Animation(self.frames(dtype=dtype), self.faces, times=self.times,
                         fps=self.fps, name=self.name, extras=dict(self.extras))


class InMemoryFrames(FrameSource):
    """An Animation already read (formats without a per-frame reader yet)."""

    def __init__(self, anim: Animation, label: str | None = None):
        label = label or anim.name or "animation"
        self._X = anim.vertices
        super().__init__(n_frames=anim.n_frames, faces=anim.faces, times=anim.times,
                         fps=anim.fps, name=anim.name, extras=anim.extras,
                         first=anim.vertices[:1], label=label)

    def _read(self, start, stop):
        return self._X[start:stop]


class PositionalFrames(FrameSource):
    """Frames stored contiguously at ``offset`` in a file (point caches).

    Parameters
    ----------
    path : Path
    offset : int
        Byte offset of frame 0.
    n_frames, n_points : int
    dtype : str
        Stored scalar type (``"<f4"``, ``">f4"``, ...).
    **meta
        ``faces``, ``times``, ``fps``, ``name``, ``extras`` (see :class:`FrameSource`).
    """

    def __init__(self, path: Path, offset: int, n_frames: int, n_points: int, dtype: str,
                 **meta):
        self._path, self._offset = path, int(offset)
        self._n_points, self._dt = int(n_points), np.dtype(dtype)
        self.stored_dtype = np.dtype(self._dt.newbyteorder("="))
        self._frame_bytes = 3 * self._n_points * self._dt.itemsize
        try:
            self._fh = open(path, "rb")
        except OSError as exc:
            raise UnreadableFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
        super().__init__(n_frames=n_frames, label=str(path), **meta)

    def _read(self, start, stop):
        want = (stop - start) * self._frame_bytes
        buf = bytearray(want)
        view, got = memoryview(buf), 0
        try:
            while got < want:
                n = os.preadv(self._fh.fileno(), [view[got:]],
                              self._offset + start * self._frame_bytes + got)
                if n == 0:
                    break
                got += n
        except OSError as exc:
            if exc.errno in ENVIRONMENT_ERRNOS:
                raise
            raise UnreadableFileError(f"{self._path}: cannot read ({exc.strerror})") from None
        if got < want:
            raise UnreadableFileError(
                f"{self._path}: the file was truncated while it was read (frames {start} to "
                f"{stop - 1}: {got} of {want} bytes)")
        return np.frombuffer(buf, dtype=self._dt).reshape(stop - start, self._n_points, 3)

    def close(self):
        self._fh.close()
