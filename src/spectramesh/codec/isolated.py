"""The ISOLATED section: trajectories of vertices that no triangle uses.

Such vertices have no surface, so neither the spectral basis nor deformation transfer can
carry them; they are coded directly: aligned positions quantised on a uniform grid, delta
coded over time, entropy coded. Present only when the mesh has such vertices.
"""

from __future__ import annotations

import numpy as np

from ..bitstream import ByteReader, ByteWriter
from ..coding.entropy import MAX_COUNT, read_bands, write_bands


def isolated_vertices(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """Return the sorted indices ``(k,) int64`` of the vertices no face refers to."""
    used = np.zeros(n_vertices, dtype=bool)
    used[F.ravel()] = True
    return np.flatnonzero(~used).astype(np.int64)


def write_isolated(Y: np.ndarray, idx: np.ndarray, step: float) -> bytes:
    """Return the payload for aligned frames ``Y (F,V,3)`` and isolated vertices ``idx``.

    Layout: ``varint count``, ``f64 step``, one entropy band of ``count`` index deltas
    (first index, then differences), one band of ``F * count * 3`` position deltas over
    time (frame 0: the quantised position itself), in (frame, vertex, coordinate) order.
    """
    q = np.rint(Y[:, idx] / step).astype(np.int64)
    dq = np.diff(q, axis=0, prepend=np.zeros((1,) + q.shape[1:], dtype=np.int64))
    w = ByteWriter().varint(idx.size).f64(step)
    write_bands(w, [np.diff(idx, prepend=0), dq])
    return w.getvalue()


#: Decoder bounds, far above what the encoder writes (a grid of ``diag / 2**bits``
#: cells, bits <= 24): a larger integer cannot come from a valid stream, and bounding
#: it keeps the running sums within int64.
MAX_ABS_DELTA = 1 << 36
MAX_ABS_POSITION = 1 << 40


def read_isolated(data, n_frames: int, n_vertices: int, offset: int = 0):
    """Parse an ISOLATED payload; return ``(idx (k,), aligned positions (F,k,3))``.

    Raises only FormatError subclasses: besides the layout, the indices must increase
    strictly within ``0 .. V-1``, every quantised delta stay within ``2**36`` and every
    quantised position within ``2**40``, and the positions must be finite.
    """
    r = ByteReader(data, section="ISOLATED", base_offset=offset)
    count = r.varint("isolated vertex count", max_value=n_vertices)
    if n_frames * count * 3 + count > MAX_COUNT:
        raise r.corrupt(f"{count} isolated vertices over {n_frames} frames exceed the "
                        f"decoder's limit of {MAX_COUNT} values", at=0)
    at = r.pos
    step = r.f64("step")
    if not step > 0:
        raise r.corrupt(f"step {step} is not positive", at=at)
    at = r.pos
    d_idx, dq = read_bands(r, [count, n_frames * count * 3])
    r.expect_end("ISOLATED")
    if count and (d_idx[0] < 0 or (d_idx[1:] <= 0).any() or d_idx.max() >= n_vertices
                  or d_idx.sum() >= n_vertices):
        raise r.corrupt("isolated vertex indices are not increasing within 0..V-1", at=at)
    idx = np.cumsum(d_idx)
    if dq.size and np.abs(dq).max() > MAX_ABS_DELTA:
        raise r.corrupt(f"isolated position delta above {MAX_ABS_DELTA}", at=at)
    q = np.cumsum(dq.reshape(n_frames, count, 3), axis=0)  # |q| <= 2**24 * 2**36
    if q.size and np.abs(q).max() > MAX_ABS_POSITION:
        raise r.corrupt(f"isolated position above {MAX_ABS_POSITION} steps", at=at)
    with np.errstate(over="ignore", invalid="ignore"):
        Y = q * step
    if not np.isfinite(Y).all():
        raise r.corrupt(f"step {step} makes an isolated position overflow", at=at - 8)
    return idx.astype(np.int64), Y
