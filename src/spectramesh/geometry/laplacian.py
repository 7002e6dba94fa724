"""Cotangent Laplacian and mass matrix of a triangle mesh (libigl conventions).

Both are assembled from per-triangle quantities with numpy only, in a fixed order, so the
same input gives the same bits in every run.

Degenerate triangles
--------------------
The cotangent weights of a triangle are the entries of its P1 stiffness matrix,
``E^T E / (4 A)``, where the columns of ``E`` are the triangle's three edge vectors and
``A`` its area. ``E^T E`` is a Gram matrix, hence positive semi-definite with the constant
vector in its null space, whatever the shape of the triangle; only the division by
``A`` blows up on slivers. :func:`cotmatrix` therefore divides by
``max(2 A, eps * l_max**2)`` (``l_max`` the triangle's longest edge) instead of ``2 A``.
This bounds every cotangent by ``1 / eps`` in magnitude, is invariant to scaling, keeps
each triangle's contribution positive semi-definite (it is only scaled down) and the rows
summing to zero, and leaves every triangle whose smallest angle exceeds about
``2 * eps`` radians untouched. A zero-area triangle with two coincident corners thus
welds them with a stiff (but finite) edge; one with three coincident corners contributes
nothing. Clamping the cotangents one by one instead would break positive
semi-definiteness (a needle's cotangents ``(c, c, -c)`` would become indefinite).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..animation import validate
from ..errors import InputError
from .gradients import doublearea

__all__ = ["cotmatrix", "massmatrix", "validate_mesh", "vertex_areas", "COT_EPS", "MIN_MASS"]

#: Default sliver floor of :func:`cotmatrix`: cotangents are bounded by ``1 / COT_EPS``.
COT_EPS = 1e-6
#: Default floor of :func:`massmatrix`, relative to the mean positive vertex mass.
MIN_MASS = 1e-8


def validate_mesh(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Validate one mesh, as :func:`cotmatrix` and :func:`massmatrix` do.

    Parameters
    ----------
    V : (n, 3) array_like of float
        Vertex positions (finite).
    F : (m, 3) array_like of int
        Triangles, 0-based.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64

    Raises
    ------
    InputError
        (subclasses) for malformed arrays, several frames, NaN/Inf positions or bad face
        indices (see :func:`spectramesh.animation.validate`).
    """
    X, F = validate(V, F)
    if X.shape[0] != 1:
        raise InputError(f"expected one mesh, V (n,3), got vertices of shape {X.shape}")
    return X[0], F


def _triangle_terms(V: np.ndarray, F: np.ndarray, eps: float):
    """Per-triangle edge dot products and denominators.

    Returns ``dots (m,3)``: ``dots[:, c]`` is the dot product of the two edges leaving
    corner ``c`` (``|a||b| cos theta_c``); ``dbl_area (m,)``: twice the area; ``den (m,)``:
    the floored denominator ``max(2A, eps * l_max**2, tiny)``; ``sq (m,3)``: squared
    length of the edge opposite each corner.
    """
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    # Edge opposite corner c, oriented around the triangle (they sum to zero).
    e0, e1, e2 = P2 - P1, P0 - P2, P1 - P0
    dbl_area = doublearea(V, F)  # |e2 x -e1|, the same bits
    # Edges leaving corner 0 are e2 and -e1, so the corner-0 dot product is -e1.e2, etc.
    dots = -np.stack(
        [np.einsum("ij,ij->i", e1, e2), np.einsum("ij,ij->i", e2, e0),
         np.einsum("ij,ij->i", e0, e1)], axis=1)
    sq = np.stack(
        [np.einsum("ij,ij->i", e0, e0), np.einsum("ij,ij->i", e1, e1),
         np.einsum("ij,ij->i", e2, e2)], axis=1)
    floor = np.maximum(eps * sq.max(axis=1), np.finfo(np.float64).tiny)
    den = np.maximum(dbl_area, floor)
    return dots, dbl_area, den, sq


def cotmatrix(V, F, *, eps: float = COT_EPS) -> sp.csr_matrix:
    """Return the cotangent Laplacian ``L (n,n)`` of a triangle mesh.

    libigl's sign convention: ``L[i, j] = (cot a_ij + cot b_ij) / 2`` off the diagonal,
    ``L[i, i] = -sum_j L[i, j]``; ``L`` is symmetric and negative semi-definite, its rows sum
    to zero, and it does not change when the mesh is scaled.

    Parameters
    ----------
    V : (n,3) array_like of float
        Vertex positions.
    F : (m,3) array_like of int
        Triangles, 0-based. Boundaries, several components, non-manifold edges and
        unreferenced vertices (an empty row) are allowed; faces with a repeated index add
        nothing.
    eps : float, optional
        Sliver floor: a triangle's cotangents are computed as ``dot / max(2 A,
        eps * l_max**2)``, which bounds them by ``1 / eps`` (see the module docstring).

    Returns
    -------
    L : (n,n) scipy.sparse.csr_matrix of float64
        With sorted indices, no duplicates and no stored zeros (an unreferenced vertex
        has an empty row).

    Raises
    ------
    InputError
        (subclasses) for malformed arrays, NaN/Inf positions or bad face indices.
    """
    V, F = validate_mesh(V, F)
    n = V.shape[0]
    dots, _, den, _ = _triangle_terms(V, F, float(eps))
    # Half the cotangent at corner c weighs the edge opposite c: (F[:, c+1], F[:, c+2]).
    w = 0.5 * dots / den[:, None]
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    w = np.concatenate([w[:, 0], w[:, 1], w[:, 2]])
    keep = i != j
    i, j, w = i[keep], j[keep], w[keep]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    # Sum the contributions of each undirected edge in input order (bincount is a
    # sequential loop), so that the result does not depend on a sparse library's sort.
    edge, inv = np.unique(lo * n + hi, return_inverse=True)
    wsum = np.bincount(inv, weights=w, minlength=edge.size)
    a, b = edge // n, edge % n
    diag = -(np.bincount(a, weights=wsum, minlength=n) + np.bincount(b, weights=wsum, minlength=n))
    rows = np.concatenate([a, b, np.arange(n)])
    cols = np.concatenate([b, a, np.arange(n)])
    vals = np.concatenate([wsum, wsum, diag])
    L = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    L.eliminate_zeros()  # e.g. the diagonal of unreferenced vertices
    L.sort_indices()
    return L


def vertex_areas(V, F, kind: str = "voronoi", *, eps: float = COT_EPS) -> np.ndarray:
    """Return the lumped area of each vertex, ``(n,) float64`` (zero if unreferenced).

    Parameters
    ----------
    V : (n,3) array_like of float
    F : (m,3) array_like of int
    kind : {"voronoi", "barycentric"}
        ``"voronoi"``: the mixed Voronoi areas of Meyer et al. 2003 (libigl's default):
        Voronoi regions in non-obtuse triangles, half / quarter of the area at the obtuse
        / other corners of obtuse ones. ``"barycentric"``: a third of each triangle's area
        to each corner. Triangles that the :func:`cotmatrix` floor treats as slivers use
        the barycentric split. Each triangle's areas sum to its area in both cases.
    eps : float, optional
        The sliver floor of :func:`cotmatrix`.
    """
    V, F = validate_mesh(V, F)
    n = V.shape[0]
    dots, dbl_area, den, sq = _triangle_terms(V, F, float(eps))
    area = 0.5 * dbl_area
    if kind == "barycentric":
        corner = np.repeat(area[:, None] / 3.0, 3, axis=1)
    elif kind == "voronoi":
        cot = dots / den[:, None]
        # Voronoi area at corner c: (|edge c,c+1|^2 cot(c+2) + |edge c,c+2|^2 cot(c+1)) / 8;
        # the edge (c, c+1) is the one opposite corner c+2.
        r1, r2 = [1, 2, 0], [2, 0, 1]
        corner = (sq[:, r2] * cot[:, r2] + sq[:, r1] * cot[:, r1]) / 8.0
        obtuse = dots < 0
        any_obtuse = obtuse.any(axis=1)
        corner[any_obtuse] = np.where(obtuse[any_obtuse], 0.5, 0.25) * area[any_obtuse, None]
        sliver = dbl_area < den
        corner[sliver] = area[sliver, None] / 3.0
    else:
        raise InputError(f"unknown mass matrix kind {kind!r} (use 'voronoi' or 'barycentric')")
    return np.bincount(F.ravel(), weights=corner.ravel(), minlength=n)


def massmatrix(V, F, kind: str = "voronoi", *, eps: float = COT_EPS,
               min_mass: float = MIN_MASS) -> sp.csr_matrix:
    """Return the lumped (diagonal) mass matrix ``M (n,n)`` of a triangle mesh.

    Parameters
    ----------
    V : (n,3) array_like of float
        Vertex positions.
    F : (m,3) array_like of int
        Triangles, 0-based.
    kind : {"voronoi", "barycentric"}
        How each triangle's area is split among its corners (see :func:`vertex_areas`).
    eps : float, optional
        The sliver floor of :func:`cotmatrix`.
    min_mass : float, optional
        Every diagonal entry is at least ``min_mass`` times the mean positive vertex
        area, so that ``M`` is positive definite even with unreferenced vertices or
        vertices whose triangles all have zero area. 0 keeps the exact areas.

    Returns
    -------
    M : (n,n) scipy.sparse.csr_matrix of float64
        Diagonal; it scales by ``s**2`` when the mesh is scaled by ``s``.
    """
    m = vertex_areas(V, F, kind, eps=eps)
    pos = m[m > 0]
    if min_mass > 0:
        m = np.maximum(m, min_mass * (pos.mean() if pos.size else 1.0))
    return sp.csr_matrix(sp.diags(m, format="csr"))
