"""Mesh checks: one JSON-ready report of what is wrong (or unusual) with a triangle mesh."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import FaceIndexError, InputError
from .gradients import doublearea


def _as_mesh(V, F) -> tuple[np.ndarray, np.ndarray]:
    try:
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F)
    except (TypeError, ValueError) as exc:
        raise InputError(f"not a mesh: {exc}") from None
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"V must have shape (n, 3), got {V.shape}")
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"F must have shape (m, 3), got {F.shape}")
    if F.dtype.kind not in "iu":
        if F.dtype.kind != "f" or not np.all(np.isfinite(F)) or np.any(F != np.round(F)):
            raise FaceIndexError("face indices must be integers")
    F = F.astype(np.int64)
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise FaceIndexError(f"face indices outside 0..{V.shape[0] - 1}")
    return V, F


def mesh_report(V, F, area_tol: float = 1e-14) -> dict:
    """Return counts and flags describing the mesh ``(V, F)``; every value is JSON-ready.

    Parameters
    ----------
    V : (n, 3) array_like of float
        Vertex positions.
    F : (m, 3) array_like of int
        Triangles, 0-based.
    area_tol : float
        A triangle counts as degenerate when its area is at most
        ``area_tol * diagonal**2`` (``diagonal`` of the bounding box of the referenced
        vertices); triangles with a repeated index always count.

    Returns
    -------
    dict
        ``vertices``, ``faces``; ``degenerate_faces`` (zero area; includes the
        ``duplicate_index_faces``, which use a vertex twice); ``duplicate_faces`` (extra copies of
        a triangle, any orientation); ``unreferenced_vertices``; ``non_finite_vertices``;
        ``edges``; ``boundary_edges`` (used by one face) and ``boundary_loops`` (connected
        pieces of the boundary); ``non_manifold_edges`` (used by more than two faces);
        ``non_manifold_vertices`` (faces around the vertex form more than one fan, as at a
        bow-tie; the fans meeting at a non-manifold edge are counted as that edge only);
        ``inconsistent_edges`` (two faces traverse their shared edge the same way:
        a flipped face); ``is_oriented``; ``connected_components`` (of the referenced
        vertices); ``euler_characteristic`` (referenced vertices - edges + faces);
        ``genus`` (for a closed oriented manifold, else None); ``bbox_min``, ``bbox_max``,
        ``bbox_diagonal`` (over referenced vertices); ``is_closed_manifold``.

    Raises
    ------
    InputError
        When ``V`` or ``F`` is not an ``(n, 3)`` / ``(m, 3)`` array, or ``F`` holds
        indices outside ``0..n-1`` (:class:`~spectramesh.errors.FaceIndexError`).
    """
    V, F = _as_mesh(V, F)
    n, m = V.shape[0], F.shape[0]

    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    n_used = int(used.sum())
    finite = np.all(np.isfinite(V), axis=1)
    P = V[used & finite]
    lo = P.min(axis=0) if P.size else np.zeros(3)
    hi = P.max(axis=0) if P.size else np.zeros(3)
    diag = float(np.linalg.norm(hi - lo))

    dup_index = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    with np.errstate(invalid="ignore", over="ignore"):
        area = 0.5 * doublearea(V, F)
    degenerate = dup_index | ~(area > area_tol * diag * diag)
    sorted_faces = np.sort(F, axis=1)
    n_distinct = np.unique(sorted_faces, axis=0).shape[0] if m else 0

    # Half-edges a -> b of the proper triangles; an undirected key per edge.
    good = F[~dup_index]
    a = good.ravel()
    b = good[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * n + np.maximum(a, b)
    keys, inverse, uses = np.unique(key, return_inverse=True, return_counts=True)
    n_edges = int(keys.size)
    boundary = uses == 1
    # Orientation: +1 for a half-edge running low -> high, -1 otherwise; the two faces of a
    # consistently oriented manifold edge cancel.
    direction = np.bincount(inverse, weights=np.where(a < b, 1.0, -1.0), minlength=n_edges)
    inconsistent = int(np.count_nonzero((uses == 2) & (np.abs(direction) == 2)))

    ends = np.stack([keys // n, keys % n], axis=1)
    be = ends[boundary]
    if be.size:
        g = sp.coo_matrix((np.ones(len(be)), (be[:, 0], be[:, 1])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        boundary_loops = int(np.unique(lab[np.unique(be)]).size)
    else:
        boundary_loops = 0

    n_comp = 0
    if ends.size or n_used:
        g = sp.coo_matrix((np.ones(len(ends)), (ends[:, 0], ends[:, 1])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        n_comp = int(np.unique(lab[used]).size)

    nm_vertices = _non_manifold_vertices(good, n)

    chi = n_used - n_edges + m
    closed = bool(
        m > 0
        and not boundary.any()
        and not (uses > 2).any()
        and nm_vertices == 0
        and not dup_index.any()
        and n_distinct == m
    )
    genus = None
    if closed and inconsistent == 0 and (2 * n_comp - chi) % 2 == 0:
        genus = (2 * n_comp - chi) // 2

    return {
        "vertices": int(n),
        "faces": int(m),
        "degenerate_faces": int(degenerate.sum()),
        "duplicate_index_faces": int(dup_index.sum()),
        "duplicate_faces": int(m - n_distinct),
        "unreferenced_vertices": int(n - n_used),
        "non_finite_vertices": int((~finite).sum()),
        "edges": n_edges,
        "boundary_edges": int(boundary.sum()),
        "boundary_loops": boundary_loops,
        "non_manifold_edges": int((uses > 2).sum()),
        "non_manifold_vertices": nm_vertices,
        "inconsistent_edges": inconsistent,
        "is_oriented": inconsistent == 0,
        "connected_components": n_comp,
        "euler_characteristic": int(chi),
        "genus": None if genus is None else int(genus),
        "bbox_min": [float(x) for x in lo],
        "bbox_max": [float(x) for x in hi],
        "bbox_diagonal": diag,
        "is_closed_manifold": closed,
    }


def _non_manifold_vertices(F: np.ndarray, n: int) -> int:
    """Count vertices whose incident faces form more than one edge-connected fan.

    The nodes are the corners ("wedges") of the faces; two corners at the same vertex are
    joined when their faces share an edge through that vertex. A manifold vertex has all
    its corners in one component.
    """
    m = F.shape[0]
    if m == 0:
        return 0
    corner_v = F.ravel()  # corner 3 t + k is vertex F[t, k]
    t = np.repeat(np.arange(m), 3)
    k = np.tile(np.arange(3), m)
    # Each face edge (corner k -> corner k+1), keyed undirected.
    va, vb = F.ravel(), F[:, [1, 2, 0]].ravel()
    ca, cb = 3 * t + k, 3 * t + (k + 1) % 3
    key = np.minimum(va, vb) * n + np.maximum(va, vb)
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    first = np.r_[True, key_s[1:] != key_s[:-1]]
    head = order[np.maximum.accumulate(np.where(first, np.arange(key.size), 0))]
    # Join every face edge to the first face edge with the same key: same-vertex corners.
    other = order
    same = va[other] == va[head]
    ra = np.where(same, ca[other], cb[other])
    rb = np.where(same, cb[other], ca[other])
    rows = np.concatenate([ra, rb])
    cols = np.concatenate([ca[head], cb[head]])
    g = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(3 * m, 3 * m))
    _, lab = connected_components(g, directed=False)
    pairs = np.unique(corner_v * (3 * m) + lab)
    fans = np.bincount(pairs // (3 * m), minlength=n)
    return int(np.count_nonzero(fans > 1))
