"""From a ghost mesh back to the full mesh: closest points, prolongation, correspondence.

The decoder of the multi-resolution scheme knows the full mesh (its faces and a decoded
full-resolution key-frame) and the ghost (which vertices survived, and their triangles);
not the collapse record itself, which would cost ``log2 V`` bits per removed vertex. It
rebuilds the correspondence from the key-frame's geometry, exactly as the encoder does:

1. **Anchors.** Each full vertex's nearest ghost vertex *along the surface*: a
   multi-source Dijkstra over the full mesh's edges (lengths on the key-frame) from the
   ghost vertices, so a vertex on one leg never lands on the other leg. Ties: the lowest
   ghost label among the sources that reach the vertex along *tight* edges (shortest to
   within ``tau1``), whatever the heap's order.
2. **Closest points.** Each full vertex (and each full triangle's centroid) is projected
   onto the ghost triangles around its anchor (those on the anchor or on one of its ghost
   neighbours); the closest one gives a ghost triangle and barycentric coordinates.
   Ties: the lowest triangle index (the earliest corner for a centroid) among those
   within ``tau2`` of the closest.
3. **Prolongation.** ``P (n, g)``: a ghost vertex's row picks itself; any other vertex's
   row holds the barycentric coordinates of its closest point. ``P @ G`` is the ghost
   surface ``G`` sampled at the full vertices; every row sums to one.

Everything is elementwise numpy and scipy's Dijkstra on a fixed graph: the same decoded
key-frame gives the same correspondence on every run, whatever the thread count. The
tolerances (``tau1 = 1e-10 l``, ``tau2 = 1e-10 l**2``, ``l**2`` the mean squared ghost
edge length; docs/format.md, "Ghost correspondence") make the decisions stable under
last-bit rounding: another implementation, or positions moved by an ulp, give the same
anchors and triangles unless a compared difference lies within rounding of a tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..errors import InputError

__all__ = ["Correspondence", "closest_points_on_triangles", "ghost_correspondence"]

#: Points projected per batch (bounds the candidate temporaries).
BATCH = 16384

#: Ties: distances within ``TIE_RTOL * l`` (squared distances within ``TIE_RTOL * l**2``),
#: ``l**2`` the mean squared ghost edge length, count as equal (docs/format.md, "Ghost
#: correspondence").
TIE_RTOL = 1e-10


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise dot products of ``(k,3)`` arrays in the spec's order,
    ``(x0 y0 + x1 y1) + x2 y2`` (einsum's order is its own)."""
    return (x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1]) + x[:, 2] * y[:, 2]


def closest_points_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray,
                                c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return barycentric coordinates ``(k,3)`` and squared distances ``(k,)`` of the
    closest point to ``p[i]`` on triangle ``(a[i], b[i], c[i])`` (all ``(k,3)``).

    Ericson's region test (Real-Time Collision Detection, 5.1.5), vectorised; a
    degenerate triangle gives its closest corner or edge point.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = _dot(ab, ap)
    d2 = _dot(ac, ap)
    bp = p - b
    d3 = _dot(ab, bp)
    d4 = _dot(ac, bp)
    cp = p - c
    d5 = _dot(ab, cp)
    d6 = _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    k = p.shape[0]
    zero, one = np.zeros(k), np.ones(k)
    with np.errstate(divide="ignore", invalid="ignore"):  # 0/0 cases are repaired below
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = va + vb + vc
        v, u = vb / den, vc / den
        # regions in Ericson's order; the first that holds wins
        cond = [(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3),
                (vc <= 0) & (d1 >= 0) & (d3 <= 0), (d6 >= 0) & (d5 <= d6),
                (vb <= 0) & (d2 >= 0) & (d6 <= 0),
                (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.isfinite(v) & np.isfinite(u)]
        wb = np.select(cond, [zero, one, t_ab, zero, zero, 1 - t_bc, v], 0.0)
        wc = np.select(cond, [zero, zero, zero, one, t_ac, t_bc, u], 0.0)
        wa = np.select(cond, [one, zero, 1 - t_ab, zero, 1 - t_ac, zero, 1 - v - u], 1.0)
    w = np.stack([wa, wb, wc], axis=1)  # none holds: a degenerate triangle, corner a
    bad = ~np.isfinite(w).all(axis=1)  # 0/0 on a degenerate triangle's edge: corner a
    w[bad] = (1.0, 0.0, 0.0)
    q = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    r = q - p
    return w, _dot(r, r)


@dataclass
class Correspondence:
    """How the full mesh sits on its ghost (see the module docstring).

    Attributes
    ----------
    P : (n, g) scipy.sparse.csr_matrix
        Prolongation; ``P @ G`` samples the ghost surface ``G (g, 3)`` at the full
        vertices; rows of ghost vertices are unit rows.
    face_triangle : (m,) int64
        The ghost triangle each full triangle follows: of those its corners project onto,
        the one closest to its centroid (``-1`` where its corners have none).
    anchor : (n,) int64
        Each full vertex's ghost vertex along the surface (``-1`` where none is
        reachable).
    """

    P: sp.csr_matrix
    face_triangle: np.ndarray
    anchor: np.ndarray


def _edges(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct undirected edges ``(e, 2)`` (``a < b``, sorted) of ``F`` and their
    lengths ``max(|V_a - V_b|, DBL_MIN)`` (a zero length still connects: Dijkstra treats
    explicit zeros as absent)."""
    n = V.shape[0]
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = np.unique(e[:, 0] * n + e[:, 1])
    e = np.c_[key // n, key % n]
    d = V[e[:, 0]] - V[e[:, 1]]
    w = np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2])
    return e, np.maximum(w, np.finfo(np.float64).tiny)


def tie_tolerances(Vg: np.ndarray, Fg: np.ndarray) -> tuple[float, float]:
    """``(tau1, tau2)``: within ``tau1`` two distances, within ``tau2`` two squared
    distances, count as equal. ``1e-10 * l`` and ``1e-10 * l**2``, with ``l**2`` the mean
    over the ghost faces and their three edges of the squared edge length."""
    if not Fg.size:
        return 0.0, 0.0
    T = Vg[Fg]
    E = np.concatenate([T[:, 1] - T[:, 0], T[:, 2] - T[:, 1], T[:, 0] - T[:, 2]])
    l2 = float(np.mean(_dot(E, E)))
    return TIE_RTOL * float(np.sqrt(l2)), TIE_RTOL * l2


def _anchors(V: np.ndarray, F: np.ndarray, sources: np.ndarray, source_label: np.ndarray,
             tau1: float) -> np.ndarray:
    """Each vertex's anchor (a ghost label, ``-1``: no source reaches it): the lowest
    label among the sources from which it is reachable along tight edges (see
    :func:`ghost_correspondence`)."""
    n = V.shape[0]
    anchor = np.full(n, -1, dtype=np.int64)
    if not sources.size or not F.size:
        anchor[sources] = source_label
        return anchor
    e, w = _edges(V, F)
    graph = sp.csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                          shape=(n, n))
    # 1. exact distances: d(v) = min over paths of the floating-point sum from the source
    d = dijkstra(graph, directed=False, indices=sources, min_only=True)
    # 2. tight directed edges u -> v: d(u), d(v) finite, fl(d(u) + len) <= fl(d(v) + tau1)
    u = np.r_[e[:, 0], e[:, 1]]
    v = np.r_[e[:, 1], e[:, 0]]
    ww = np.r_[w, w]
    with np.errstate(invalid="ignore", over="ignore"):
        tight = np.isfinite(d[u]) & np.isfinite(d[v]) & ((d[u] + ww) <= (d[v] + tau1))
    u, v = u[tight], v[tight]
    # 3. lowest source label reaching each vertex along tight edges: a Dijkstra from a
    # super-source S with S -> s of weight 1 + label(s) (n + 1) and tight edges of weight
    # 1 minimises the label first (a path has at most n - 1 tight edges)
    if (int(source_label.max()) + 2) * (n + 1) >= 2**53:  # the sums must stay exact
        raise InputError(f"a mesh of {n} vertices is too large for the anchor search")
    S = n
    rows = np.r_[np.full(sources.size, S), u]
    cols = np.r_[sources, v]
    vals = np.r_[1.0 + source_label.astype(np.float64) * (n + 1), np.ones(u.size)]
    T = sp.csr_matrix((vals, (rows, cols)), shape=(n + 1, n + 1))
    reach = dijkstra(T, directed=True, indices=S)[:n]
    ok = np.isfinite(reach)
    anchor[ok] = ((reach[ok] - 1.0) // (n + 1)).astype(np.int64)
    return anchor


def _candidates(Fg: np.ndarray, g: int) -> sp.csr_matrix:
    """``(g, t)`` pattern: the ghost triangles on a ghost vertex or on its neighbours."""
    t = Fg.shape[0]
    A = sp.csr_matrix((np.ones(3 * t), (Fg.ravel(), np.repeat(np.arange(t), 3))),
                      shape=(g, t))
    C = (A @ A.T) @ A
    C.data[:] = 1.0
    C.sort_indices()
    return C.tocsr()


def _project(points: np.ndarray, anchors: np.ndarray, C: sp.csr_matrix, Vg: np.ndarray,
             Fg: np.ndarray, tau2: float) -> tuple[np.ndarray, np.ndarray]:
    """Closest ghost triangle ``(k,)`` and barycentrics ``(k,3)`` of each point among the
    candidates of its anchor: the lowest triangle index among those within ``tau2`` of
    the smallest squared distance."""
    k = points.shape[0]
    tri = np.full(k, -1, dtype=np.int64)
    bary = np.zeros((k, 3))
    for s in range(0, k, BATCH):
        sl = slice(s, min(k, s + BATCH))
        an = anchors[sl]
        ok = an >= 0
        idx = np.flatnonzero(ok) + s
        if not idx.size:
            continue
        rows = anchors[idx]
        cnt = (C.indptr[rows + 1] - C.indptr[rows]).astype(np.int64)
        if not cnt.sum():
            continue
        owner = np.repeat(np.arange(idx.size), cnt)
        start = np.repeat(C.indptr[rows].astype(np.int64) - np.cumsum(cnt) + cnt, cnt)
        cand = C.indices[start + np.arange(int(cnt.sum()))].astype(np.int64)
        T = Fg[cand]
        w, d2 = closest_points_on_triangles(points[idx[owner]], Vg[T[:, 0]], Vg[T[:, 1]],
                                            Vg[T[:, 2]])
        # per point: the lowest triangle index within tau2 of the smallest distance
        # (candidates are grouped by point, each group in increasing triangle order)
        starts = np.cumsum(cnt) - cnt
        has = cnt > 0
        dmin = np.minimum.reduceat(d2, starts[has])
        hit = np.flatnonzero(d2 <= np.repeat(dmin + tau2, cnt[has]))
        _, pos = np.unique(owner[hit], return_index=True)
        best = hit[pos]
        tri[idx[has]] = cand[best]
        bary[idx[has]] = w[best]
    return tri, bary


def _closest_of(points: np.ndarray, cand: np.ndarray, Vg: np.ndarray,
                Fg: np.ndarray, tau2: float) -> np.ndarray:
    """The closest of a few candidate ghost triangles ``cand (k, c)`` (``-1``: none) to
    each point; ``-1`` where there is no candidate. The first column within ``tau2`` of
    the smallest squared distance wins."""
    k, c = cand.shape
    D = np.full((k, c), np.inf)
    for j in range(c):
        t = cand[:, j]
        ok = t >= 0
        T = Fg[t[ok]]
        _, D[ok, j] = closest_points_on_triangles(points[ok], Vg[T[:, 0]], Vg[T[:, 1]],
                                                  Vg[T[:, 2]])
    best = np.full(k, -1, dtype=np.int64)
    has = (cand >= 0).any(axis=1)
    if c and has.any():
        Dh = D[has]
        j = np.argmax(Dh <= Dh.min(axis=1, keepdims=True) + tau2, axis=1)
        best[has] = cand[has][np.arange(j.size), j]
    return best


def ghost_correspondence(V: np.ndarray, F: np.ndarray, kept: np.ndarray,
                         ghost_faces: np.ndarray) -> Correspondence:
    """Return the correspondence of a full mesh and its ghost, from one frame's geometry.

    Parameters
    ----------
    V : (n,3) float64
        A frame of the full mesh (the decoder's: a decoded full-resolution key-frame).
    F : (m,3) int64
        Full triangles.
    kept : (g,) int64
        Full index of each ghost vertex (increasing).
    ghost_faces : (t,3) int64
        Ghost triangles, in ghost labels.

    Returns
    -------
    Correspondence
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    kept = np.asarray(kept, dtype=np.int64)
    Fg = np.asarray(ghost_faces, dtype=np.int64)
    n, g = V.shape[0], kept.size
    if g == 0 or kept.min() < 0 or kept.max() >= n or np.any(np.diff(kept) <= 0):
        raise InputError("ghost vertices must be increasing indices of the full mesh")
    if F.size and (F.min() < 0 or F.max() >= n):
        raise InputError("full faces must index the full mesh's vertices")
    if Fg.size and (Fg.min() < 0 or Fg.max() >= g):
        raise InputError("ghost faces must index the ghost's vertices")
    Vg = V[kept]
    label = np.full(n, -1, dtype=np.int64)
    label[kept] = np.arange(g)
    on_tri = np.zeros(g, dtype=bool)
    if Fg.size:
        on_tri[Fg.ravel()] = True
    tau1, tau2 = tie_tolerances(Vg, Fg)
    sources = kept[on_tri]
    anchor = _anchors(V, F, sources, label[sources], tau1)
    anchor[kept] = np.arange(g)  # a ghost vertex is its own anchor

    C = _candidates(Fg, g) if Fg.size else sp.csr_matrix((g, 0))
    free = np.flatnonzero(label < 0)
    tri, bary = _project(V[free], anchor[free], C, Vg, Fg, tau2)
    rows = [kept, np.repeat(free[tri >= 0], 3)]
    cols = [np.arange(g), Fg[tri[tri >= 0]].ravel() if Fg.size else np.zeros(0, np.int64)]
    vals = [np.ones(g), bary[tri >= 0].ravel()]
    # a vertex whose anchor has no ghost triangle follows its anchor (or stays put, -1)
    lone = free[(tri < 0) & (anchor[free] >= 0)]
    rows.append(lone)
    cols.append(anchor[lone])
    vals.append(np.ones(lone.size))
    P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, g))
    P.sum_duplicates()
    # A full triangle follows the ghost triangle closest to its centroid among those its
    # corners project onto (a ghost vertex: the ghost triangles on it).
    vtri = np.full(n, -1, dtype=np.int64)
    vtri[free] = tri
    if Fg.size:
        first = np.full(g, -1, dtype=np.int64)
        order = np.argsort(Fg.ravel(), kind="stable")
        first[Fg.ravel()[order][::-1]] = (order // 3)[::-1]  # lowest ghost triangle on it
        vtri[kept] = first
    ftri = _closest_of(V[F].mean(axis=1), vtri[F], Vg, Fg, tau2)
    return Correspondence(P=P.tocsr(), face_triangle=ftri, anchor=anchor)
