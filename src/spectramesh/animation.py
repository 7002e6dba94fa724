"""The :class:`Animation` container: one connectivity, positions per frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import (
    EmptyAnimationError,
    FaceIndexError,
    InconsistentFramesError,
    InputError,
    NonFiniteError,
)


@dataclass
class Animation:
    """An animated triangle mesh with fixed connectivity.

    Parameters
    ----------
    vertices : (F, V, 3) float64
        Vertex positions of every frame.
    faces : (T, 3) int64
        Triangles, 0-based indices into the vertices; the same for every frame.
    times : (F,) float64, optional
        Time of each frame in seconds.
    fps : float, optional
        Nominal frame rate; derived from ``times`` when those are evenly spaced.
    name : str, optional
        A label (clip name, file stem).
    extras : dict
        Side arrays a reader produced (for example ``authored_to_welded``, the
        ``(n_authored,)`` index map of a welded glTF bake).

    Raises
    ------
    InputError
        (subclasses) when the arrays do not form a valid animation.
    """

    vertices: np.ndarray
    faces: np.ndarray
    times: np.ndarray | None = None
    fps: float | None = None
    name: str | None = None
    extras: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices, self.faces = validate(self.vertices, self.faces)
        if self.times is not None:
            try:
                if getattr(getattr(self.times, "dtype", None), "kind", "f") not in "fiu":
                    raise TypeError(f"dtype {self.times.dtype}")
                t = np.asarray(self.times, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise InputError(f"frame times are not numbers ({exc})") from None
            if t.shape[0] != self.vertices.shape[0]:
                raise InconsistentFramesError(
                    f"{t.shape[0]} frame times for {self.vertices.shape[0]} frames"
                )
            if not np.all(np.isfinite(t)):
                raise NonFiniteError("frame times contain NaN or Inf")
            self.times = t
            if self.fps is None and t.shape[0] > 1:
                dt = np.diff(t)
                if np.all(dt > 0) and np.ptp(dt) <= 1e-3 * dt.mean():
                    self.fps = float(1.0 / dt.mean())
        if self.fps is not None:
            try:
                self.fps = float(self.fps)
            except (TypeError, ValueError):
                raise InputError(f"fps must be a positive number, got {self.fps!r}") from None
            if not np.isfinite(self.fps) or self.fps <= 0:
                raise InputError(f"fps must be a positive number, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[1])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def frame_times(self) -> np.ndarray:
        """Return ``(F,) float64`` times: the stored ones, else ``i / fps`` (fps 30 if unknown)."""
        if self.times is not None:
            return self.times
        return np.arange(self.n_frames, dtype=np.float64) / (self.fps or 30.0)


def validate(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert animation arrays to the public conventions.

    Parameters
    ----------
    vertices : array_like, (F, V, 3) or (V, 3)
        Positions; a single ``(V, 3)`` frame is promoted to one frame.
    faces : array_like, (T, 3)
        Triangle indices.

    Returns
    -------
    vertices : (F, V, 3) float64
    faces : (T, 3) int64

    Raises
    ------
    EmptyAnimationError, InconsistentFramesError, FaceIndexError, NonFiniteError
    """
    kind = getattr(getattr(vertices, "dtype", None), "kind", "f")
    if kind not in "fiu":  # complex (its imaginary part would be dropped), text, objects
        raise InconsistentFramesError(f"vertices must be real numbers, got dtype "
                                      f"{vertices.dtype}")
    try:
        with np.errstate(invalid="ignore"):  # a signalling NaN: refused as non-finite below
            X = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        msg = f"vertices do not form a (frames, V, 3) array: {exc}"
        raise InconsistentFramesError(msg) from None
    if X.ndim == 2:
        X = X[None]
    if X.ndim != 3 or X.shape[-1] != 3:
        raise InconsistentFramesError(f"vertices must have shape (frames, V, 3), got {X.shape}")
    if X.shape[0] == 0:
        raise EmptyAnimationError("the animation has no frames")
    if X.shape[1] == 0:
        raise EmptyAnimationError("the animation has no vertices")
    bad = ~np.isfinite(X)
    if bad.any():
        f, v, _ = np.argwhere(bad)[0]
        raise NonFiniteError(
            f"{int(bad.any(axis=2).sum())} vertex positions are NaN or Inf "
            f"(first: frame {f}, vertex {v})"
        )
    try:
        Fa = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise InconsistentFramesError(f"faces do not form a (T, 3) array: {exc}") from None
    if Fa.ndim != 2 or Fa.shape[1] != 3:
        raise InconsistentFramesError(f"faces must have shape (T, 3), got {Fa.shape}")
    if Fa.shape[0] == 0:
        raise EmptyAnimationError("the animation has no faces")
    if Fa.dtype.kind == "f":
        if not np.all(np.isfinite(Fa)) or np.any(Fa != np.round(Fa)):
            raise FaceIndexError("face indices must be integers")
    elif Fa.dtype.kind not in "iu":
        raise FaceIndexError(f"face indices must be integers, got dtype {Fa.dtype}")
    Fa = Fa.astype(np.int64)
    lo, hi = int(Fa.min()), int(Fa.max())
    if lo < 0 or hi >= X.shape[1]:
        t = int(np.argwhere((Fa < 0) | (Fa >= X.shape[1]))[0, 0])
        raise FaceIndexError(
            f"face {t} refers to vertex {Fa[t].tolist()}, outside 0..{X.shape[1] - 1}"
        )
    return np.ascontiguousarray(X), np.ascontiguousarray(Fa)
