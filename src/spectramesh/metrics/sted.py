"""STED, the spatio-temporal edge difference of Váša & Skala (IEEE TVCG 17(2), 2011).

What this module follows, and what it assumes
---------------------------------------------
The paper, "A perception correlated comparison method for dynamic meshes", could not be
consulted while this was written (it is not in the reference corpus available here). The
structure below is the one described in the project's issue and recalled from the paper;
every detail marked as an assumption must be checked against it before STED figures from
here are compared with published ones.

* **Spatial part** ``STED_s``: for every edge the *relative edge difference*
  ``ed = (|e'| - |e|) / |e|`` (original ``e``, decoded ``e'``); for every vertex and frame
  the standard deviation of ``ed`` over the edges of a topological neighbourhood of the
  vertex, weighted by the original edge lengths; ``STED_s`` is the mean of these local
  deviations over vertices and frames. A rigid motion or a uniform scaling of a
  neighbourhood changes no deviation: only *uneven* stretching counts.
* **Temporal part** ``STED_t``: a *temporal edge* joins a vertex's positions in frames
  ``f`` and ``f + dt``; it is given a length in space-time, ``sqrt(|p_{f+dt} - p_f|^2 +
  tau^2)``, so that vertices at rest have a finite length; ``STED_t`` is the mean over
  all temporal edges of ``| |t'| - |t| | / |t|``.
* ``STED = sqrt(STED_s^2 + c^2 STED_t^2)``.

Assumptions (defaults and details not verified against the paper):

* ``w = 7``: the neighbourhood of a vertex is every edge with both ends within ``w`` hops
  (a topological radius, not a fraction of the bounding box); ``dt = 1`` frame; ``c = 0.3``.
* ``ed`` is signed (stretch and compression next to each other count as deviation).
* The space-time scale ``tau`` defaults to the mean displacement of the original's
  vertices over ``dt`` frames (so ``STED_t`` is free of units and frame rate); when the
  original does not move at all, ``1e-3`` of its bounding-box diagonal.
* Vertices with no edge in their neighbourhood (unreferenced ones), and edges of zero
  length in the original, are left out of the means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ._common import faces_of, pair_of, unique_edges
from .pointwise import bbox_diagonal

# Frames per block of the spatial part: bounds the (edges, 3 * block) temporaries.
_BLOCK_EDGE_FRAMES = 1 << 20


@dataclass(frozen=True)
class StedParts:
    """STED and its parts, with the parameters that produced them."""

    sted: float
    spatial: float
    temporal: float
    w: int
    dt: int
    c: float
    tau: float


def neighbourhood_edges(F: np.ndarray, n: int, w: int) -> tuple[np.ndarray, sp.csr_matrix]:
    """Return the edges of ``F`` and the ``(n, E)`` 0/1 matrix of each vertex's neighbourhood.

    Entry ``(v, e)`` is 1 when both ends of edge ``e`` are within ``w`` hops of ``v``.

    Returns
    -------
    edges : (E, 2) int64
    P : (n, E) scipy.sparse.csr_matrix, float64
    """
    edges = unique_edges(F)
    m = edges.shape[0]
    ones = np.ones(2 * m)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    step = sp.csr_matrix((ones, (rows, cols)), shape=(n, n)) + sp.identity(n, format="csr")
    reach = sp.identity(n, format="csr")
    for _ in range(w):
        reach = reach @ step
        reach.data[:] = 1.0  # reachability, not path counts
    inc = sp.csr_matrix((ones, (rows, np.tile(np.arange(m), 2))), shape=(n, m))
    P = (reach @ inc).tocsr()
    P.data = (P.data == 2).astype(np.float64)  # both ends reached
    P.eliminate_zeros()
    return edges, P


def _spatial(Xa, Xb, edges, P) -> tuple[np.ndarray, np.ndarray]:
    """Per frame ``(F,)``: the sum of the local deviations over vertices, and their count."""
    nf = Xa.shape[0]
    m = edges.shape[0]
    total = np.zeros(nf)
    count = np.zeros(nf, dtype=np.int64)
    step = max(1, _BLOCK_EDGE_FRAMES // max(3 * m, 1))
    for f0 in range(0, nf, step):
        sl = slice(f0, min(nf, f0 + step))
        k = sl.stop - sl.start
        La = np.linalg.norm(Xa[sl, edges[:, 0]] - Xa[sl, edges[:, 1]], axis=2)  # (k, E)
        Lb = np.linalg.norm(Xb[sl, edges[:, 0]] - Xb[sl, edges[:, 1]], axis=2)
        q = np.where(La > 0, La, 0.0)  # weights: the original lengths
        x = np.divide(Lb - La, La, out=np.zeros_like(La), where=La > 0)
        # Subtract each frame's mean first: the variance below is E[x^2] - E[x]^2, and a
        # globally even stretch would otherwise cost digits to cancellation.
        tot = q.sum(axis=1, keepdims=True)
        x -= np.divide(
            (q * x).sum(axis=1, keepdims=True), tot, out=np.zeros_like(tot), where=tot > 0
        )
        sums = np.asarray(P @ np.concatenate([q, q * x, q * x * x]).T)  # (V, 3k)
        sw, s1, s2 = sums[:, :k], sums[:, k : 2 * k], sums[:, 2 * k :]
        ok = sw > 0
        mean = np.divide(s1, sw, out=np.zeros_like(sw), where=ok)
        var = np.divide(s2, sw, out=np.zeros_like(sw), where=ok) - mean * mean
        total[sl] = np.where(ok, np.sqrt(np.clip(var, 0.0, None)), 0.0).sum(axis=0)
        count[sl] = ok.sum(axis=0)
    return total, count


def _temporal(Xa, Xb, dt: int, tau: float) -> np.ndarray:
    """``(F - dt,)``: the mean relative difference of the temporal edges ending at each
    frame ``dt..F-1``."""
    if Xa.shape[0] <= dt:
        return np.zeros(0)
    da = np.linalg.norm(Xa[dt:] - Xa[:-dt], axis=2)
    db = np.linalg.norm(Xb[dt:] - Xb[:-dt], axis=2)
    la = np.sqrt(da * da + tau * tau)
    lb = np.sqrt(db * db + tau * tau)
    return np.mean(np.abs(lb - la) / la, axis=1)


@dataclass(frozen=True)
class StedFrames:
    """STED's parts frame by frame, from one pass; :meth:`parts` gives the sequence's.

    Attributes
    ----------
    spatial_sum : (F,) float64
        Sum over the vertices of frame ``f`` of their local deviations.
    spatial_count : (F,) int64
        Vertices of frame ``f`` that have a neighbourhood (the others are left out).
    temporal : (F,) float64
        Mean relative difference of the temporal edges ending at frame ``f`` (from
        ``f - dt``); 0 for the first ``dt`` frames, which have none.
    w, dt, c, tau
        The parameters used (``tau`` resolved).
    """

    spatial_sum: np.ndarray
    spatial_count: np.ndarray
    temporal: np.ndarray
    w: int
    dt: int
    c: float
    tau: float

    @property
    def per_frame(self) -> np.ndarray:
        """``(F,) float64``: ``sqrt(s_f^2 + c^2 t_f^2)`` with ``s_f`` the mean local
        deviation of frame ``f`` (the first ``dt`` frames: ``s_f`` alone)."""
        s = np.divide(self.spatial_sum, self.spatial_count,
                      out=np.zeros_like(self.spatial_sum), where=self.spatial_count > 0)
        return np.hypot(s, self.c * self.temporal)

    def parts(self) -> StedParts:
        """Return the sequence's STED: means over every vertex of every frame, and over
        every temporal edge."""
        n = int(self.spatial_count.sum())
        s = float(self.spatial_sum.sum() / n) if n else 0.0
        t = float(self.temporal[self.dt:].mean()) if self.temporal.size > self.dt else 0.0
        return StedParts(float(np.hypot(s, self.c * t)), s, t, self.w, self.dt, self.c,
                         self.tau)


def sted_frames(
    A, B, faces=None, *, w: int = 7, dt: int = 1, c: float = 0.3, tau: float | None = None
) -> StedFrames:
    """Return STED's parts per frame (:class:`StedFrames`); parameters of :func:`sted_parts`.

    ``sted_frames(...).parts()`` is :func:`sted_parts` and ``.per_frame`` is
    :func:`sted_per_frame`, from the same single pass.
    """
    Xa, Xb = pair_of(A, B)
    F = faces_of(A, B, faces, Xa.shape[1])
    if int(w) != w or w < 1:
        raise InputError(f"w must be a positive number of hops, got {w!r}")
    if int(dt) != dt or dt < 1:
        raise InputError(f"dt must be a positive number of frames, got {dt!r}")
    if not np.isfinite(c) or c < 0:
        raise InputError(f"c must be a non-negative weight, got {c!r}")
    w, dt = int(w), int(dt)
    if tau is None:
        tau = 0.0
        if Xa.shape[0] > dt:
            tau = float(np.linalg.norm(Xa[dt:] - Xa[:-dt], axis=2).mean())
        if tau == 0.0:
            tau = 1e-3 * bbox_diagonal(Xa)
        if tau == 0.0:
            raise InputError("STED undefined: the original is a single point")
    elif not np.isfinite(tau) or tau <= 0:
        raise InputError(f"tau must be a positive length, got {tau!r}")
    edges, P = neighbourhood_edges(F, Xa.shape[1], w)
    total, count = _spatial(Xa, Xb, edges, P)
    temporal = np.zeros(Xa.shape[0])
    temporal[dt:] = _temporal(Xa, Xb, dt, float(tau))
    return StedFrames(total, count, temporal, w, dt, float(c), float(tau))


def sted_parts(
    A, B, faces=None, *, w: int = 7, dt: int = 1, c: float = 0.3, tau: float | None = None
) -> StedParts:
    """Return STED with its spatial and temporal parts (see the module notes).

    Parameters
    ----------
    A : (F, V, 3) array_like or Animation
        The original animation.
    B : (F, V, 3) array_like or Animation
        The decoded animation.
    faces : (T, 3) array_like of int, optional
        Triangles; taken from ``A`` or ``B`` when they are Animations.
    w : int
        Neighbourhood radius of the spatial part, in edge hops.
    dt : int
        Frame distance spanned by a temporal edge.
    c : float
        Weight of the temporal part.
    tau : float, optional
        Space-time length of one ``dt`` step, in units of ``A``; by default the mean
        displacement of the original's vertices over ``dt`` frames.

    Returns
    -------
    StedParts
        ``sted``, ``spatial``, ``temporal`` (all unitless), and the parameters used.
    """
    return sted_frames(A, B, faces, w=w, dt=dt, c=c, tau=tau).parts()


def sted_per_frame(
    A, B, faces=None, *, w: int = 7, dt: int = 1, c: float = 0.3, tau: float | None = None
) -> np.ndarray:
    """Return ``(F,) float64``: STED of each frame, ``sqrt(s_f^2 + c^2 t_f^2)``.

    ``s_f`` is the mean local deviation over the vertices of frame ``f``, ``t_f`` the mean
    over the temporal edges that end at frame ``f`` (from ``f - dt``); the first ``dt``
    frames have none, and their value is ``s_f`` alone. ``tau`` is the sequence's (as in
    :func:`sted_parts`), so the values are comparable along the sequence. For plots: the
    sequence's STED combines the means over all frames, not the mean of these.

    Parameters are those of :func:`sted_parts`.
    """
    return sted_frames(A, B, faces, w=w, dt=dt, c=c, tau=tau).per_frame


def sted(
    A, B, faces=None, *, w: int = 7, dt: int = 1, c: float = 0.3, tau: float | None = None
) -> float:
    """Return ``STED = sqrt(STED_s^2 + c^2 STED_t^2)``; see :func:`sted_parts`."""
    return sted_parts(A, B, faces, w=w, dt=dt, c=c, tau=tau).sted
