"""Per-triangle quantities of a mesh: cross products, normals and (double) areas, frames,
deformation gradients and the gradient operator.

:func:`doublearea` is the one home of the triangle areas.

These are the pieces of deformation transfer (Sumner & Popović 2004) in its Poisson
form (Botsch et al. 2006): the source's deformation is described per triangle by a
3x3 deformation gradient, built from the triangle's edge matrix with a fourth,
normal-offset vertex; the target is solved for through the gradient operator of its
piecewise-linear functions.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import InputError

__all__ = [
    "cross",
    "deformation_gradients",
    "doublearea",
    "doublearea_normals",
    "grad",
    "normal_columns",
    "source_inverses",
    "triangle_frames",
]


def _check(V, F) -> tuple[np.ndarray, np.ndarray]:
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    if V.ndim < 2 or V.shape[-1] != 3:
        raise InputError(f"V must have shape (..., n, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise InputError(f"F must be an integer array of shape (m, 3), got {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= V.shape[-2]):
        raise InputError("F refers to vertices that do not exist")
    return V, F.astype(np.int64, copy=False)


def doublearea_normals(V, F) -> np.ndarray:
    """Return the un-normalised face normals ``(v1 - v0) x (v2 - v0)``.

    Parameters
    ----------
    V : (..., n, 3) array_like
        Vertex positions; leading axes (frames) are kept.
    F : (m, 3) array_like of int

    Returns
    -------
    (..., m, 3) float64
        Normals whose length is twice the triangle's area.
    """
    V, F = _check(V, F)
    v0 = V[..., F[:, 0], :]
    return cross(V[..., F[:, 1], :] - v0, V[..., F[:, 2], :] - v0)


def doublearea(V, F) -> np.ndarray:
    """Return twice the area of every triangle (libigl's ``doublearea``).

    The length of :func:`doublearea_normals`; NaN where a corner is not finite.

    Parameters
    ----------
    V : (..., n, 3) array_like
        Vertex positions; leading axes (frames) are kept.
    F : (m, 3) array_like of int

    Returns
    -------
    (..., m) float64
        ``|(v1 - v0) x (v2 - v0)|``: halve it for the areas (``0.5 * doublearea(V, F)``,
        exact).
    """
    return np.linalg.norm(doublearea_normals(V, F), axis=-1)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the cross product over the last axis.

    The same arithmetic as ``np.cross`` (one product minus one product per component,
    bit for bit), several times faster.

    Parameters
    ----------
    a, b : (..., 3) np.ndarray
        Broadcast against each other.

    Returns
    -------
    (..., 3) float64
    """
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def normal_columns(e1: np.ndarray, e2: np.ndarray, eps: float = 0.0) -> np.ndarray:
    """Return the normal column of :func:`triangle_frames`: ``n / sqrt(|n| + eps)``.

    Parameters
    ----------
    e1, e2 : (..., 3) np.ndarray
        The triangles' edges ``v1 - v0`` and ``v2 - v0``.
    eps : float
        Added to ``|n|`` under the square root.

    Returns
    -------
    (..., 3) float64
        ``n / sqrt(|n| + eps)`` with ``n = e1 x e2``; zero where that is 0/0.
    """
    n = cross(e1, e2)
    denom = np.sqrt(np.sqrt(np.einsum("...i,...i->...", n, n)) + eps)[..., None]
    return np.divide(n, denom, out=np.zeros_like(n), where=denom > 0)


def triangle_frames(V, F, *, eps: float = 0.0) -> np.ndarray:
    """Return the edge matrix of every triangle with its fourth, normal-offset vertex.

    Column ``j`` of frame ``t`` is ``v_{j+1} - v_0`` for ``j = 0, 1`` and
    ``n / sqrt(|n|)`` for ``j = 2``, with ``n = (v1 - v0) x (v2 - v0)`` (Sumner &
    Popović's ``v4 - v1``: a normal whose length scales like an edge).

    Parameters
    ----------
    V : (..., n, 3) array_like
    F : (m, 3) array_like of int
    eps : float
        Added to ``|n|`` under the square root (by default a zero-area triangle gets a
        zero normal column: finite, never 0/0).

    Returns
    -------
    (..., m, 3, 3) float64
    """
    V, F = _check(V, F)
    v0 = V[..., F[:, 0], :]
    e1 = V[..., F[:, 1], :] - v0
    e2 = V[..., F[:, 2], :] - v0
    return np.stack([e1, e2, normal_columns(e1, e2, eps)], axis=-1)


def source_inverses(S: np.ndarray, F: np.ndarray, rel_eps: float
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    """Return the source's half of :func:`deformation_gradients`.

    Parameters
    ----------
    S : (n, 3) float64
        The source at rest.
    F : (m, 3) int64
    rel_eps : float
        Relative Tikhonov weight (see :func:`deformation_gradients`).

    Returns
    -------
    Es : (m, 3, 3) float64
        The :func:`triangle_frames` of ``S``.
    Ainv : (m, 3, 3) float64
        ``(E_S E_S^T + delta I)^{-1}``.
    delta : float
        ``rel_eps`` times the mean squared edge length of ``S`` (``rel_eps`` when that
        is zero).
    """
    Es = triangle_frames(S, F)
    e = S[F[:, [1, 2, 0]]] - S[F]
    scale = float(np.mean(np.einsum("mij,mij->mi", e, e))) if F.shape[0] else 0.0
    delta = rel_eps * scale if scale > 0 else rel_eps
    A = np.matmul(Es, np.swapaxes(Es, -1, -2)) + delta * np.eye(3)
    return Es, np.linalg.inv(A), delta


def deformation_gradients(S, D, F, *, rel_eps: float = 1e-12) -> np.ndarray:
    """Return the per-triangle deformation gradients that take ``S`` to ``D``.

    ``Q_t = E_D E_S^{-1}`` with ``E`` the :func:`triangle_frames`; computed, for every
    triangle, as the minimiser of ``||Q E_S - E_D||^2 + delta ||Q - I||^2``, i.e.
    ``Q = (E_D E_S^T + delta I)(E_S E_S^T + delta I)^{-1}``, with ``delta`` equal to
    ``rel_eps`` times the mean squared edge length of ``S``. On a regular triangle this
    is ``E_D E_S^{-1}`` up to ``O(delta / sigma_min^2)``; on a degenerate (zero-area,
    collinear) source triangle it is the identity on the directions the triangle does not
    span: finite, never NaN. ``D = S`` gives exactly ``I``.

    Parameters
    ----------
    S : (n, 3) array_like
        The source at rest.
    D : (n, 3) or (frames, n, 3) array_like
        The deformed source.
    F : (m, 3) array_like of int
    rel_eps : float
        Relative Tikhonov weight ``delta`` (see above).

    Returns
    -------
    (m, 3, 3) or (frames, m, 3, 3) float64
    """
    S, F = _check(S, F)
    D, _ = _check(D, F)
    if S.ndim != 2 or D.shape[-2:] != S.shape:
        raise InputError(f"S must be (n, 3) and D (..., n, 3) alike; got {S.shape}, {D.shape}")
    Es, Ainv, delta = source_inverses(S, F, rel_eps)
    Ed = triangle_frames(D, F)
    B = np.matmul(Ed, np.swapaxes(Es, -1, -2)) + delta * np.eye(3)
    return np.matmul(B, Ainv)


def grad(V, F, *, min_area: float = 0.0) -> tuple[sp.csr_matrix, np.ndarray]:
    """Return the gradient operator of piecewise-linear functions and the triangle areas.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    min_area : float
        Triangles with area ``<= min_area`` get zero rows (their gradient is undefined)
        and zero area.

    Returns
    -------
    G : (3m, n) scipy.sparse.csr_matrix
        Row ``3 t + a`` holds the ``a``-th component of the gradient, on triangle ``t``,
        of each vertex's hat function: for a function ``u (n,)``, ``(G @ u)[3t:3t+3]`` is
        its (constant) gradient on triangle ``t``. ``G @ V`` stacks, per triangle, the
        3x3 projector onto the triangle's plane.
    area : (m,) float64
        Triangle areas (zero where the triangle was dropped).

    Notes
    -----
    ``G.T @ diag(repeat(area, 3)) @ G`` is the cotangent Laplacian (positive
    semi-definite by construction).
    """
    V, F = _check(V, F)
    if V.ndim != 2:
        raise InputError(f"V must have shape (n, 3), got {V.shape}")
    n, m = V.shape[0], F.shape[0]
    P = V[F]                                                   # (m, 3, 3): corner, xyz
    N = doublearea_normals(V, F)
    dbl = np.linalg.norm(N, axis=1)                            # doublearea(V, F)
    ok = dbl > 2.0 * min_area
    safe = np.where(ok, dbl, 1.0)
    nhat = N / safe[:, None]
    # Gradient of the hat function of corner i: (nhat x e_i) / (2 A), e_i the edge
    # opposite i, oriented counter-clockwise (from corner i+1 to corner i+2).
    e = P[:, [2, 0, 1]] - P[:, [1, 2, 0]]                      # (m, 3, 3)
    g = cross(nhat[:, None, :], e) / safe[:, None, None]
    g[~ok] = 0.0
    rows = (3 * np.arange(m)[:, None, None] + np.arange(3)[None, None, :])  # (m, 1, 3)
    rows = np.broadcast_to(rows, (m, 3, 3))
    cols = np.broadcast_to(F[:, :, None], (m, 3, 3))
    G = sp.csr_matrix((g.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, n))
    return G, np.where(ok, 0.5 * dbl, 0.0)
