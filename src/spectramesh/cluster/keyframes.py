"""Key-frames of pose clusters (Chen et al. 3.1.3).

Method 1 (the default): the cluster's medoid frame. Method 2: the cluster's average shape
in edge-length / dihedral-angle space (the "edge shape space"), projected back to vertex
positions by Gauss–Newton.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..geometry.cholesky import SPDSolver
from ..geometry.gradients import cross
from ..geometry.rigid import apply_rigid, rigid_transform
from .kmedoids import Clustering

__all__ = ["EdgeTopology", "average_keyframe", "edge_topology", "keyframes",
           "medoid_keyframes"]


class EdgeTopology:
    """Edges of a triangle mesh and, for interior edges, their two wing vertices.

    Attributes
    ----------
    edges : (E, 2) int64
        Unique undirected edges, ``i < j``.
    hinges : (D, 4) int64
        For every edge with exactly two faces: ``(i, j, k, l)``, where ``(i, j, k)`` is a
        face containing the directed edge ``i -> j`` and ``l`` the other face's third
        vertex. Boundary and non-manifold edges have no hinge (no dihedral angle).
    """

    def __init__(self, edges: np.ndarray, hinges: np.ndarray) -> None:
        self.edges = edges
        self.hinges = hinges


def edge_topology(F) -> EdgeTopology:
    """Return the :class:`EdgeTopology` of triangles ``F (m, 3)``."""
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise InputError(f"F must be an integer array of shape (m, 3), got {F.shape}")
    F = F.astype(np.int64)
    src = F.ravel()                                   # half-edge f, c: F[f, c] -> F[f, c+1]
    dst = F[:, [1, 2, 0]].ravel()
    opp = F[:, [2, 0, 1]].ravel()
    key = np.stack([np.minimum(src, dst), np.maximum(src, dst)], axis=1)
    edges, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")           # half-edges grouped by edge
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    two = np.flatnonzero(count == 2)
    a = order[start[two]]
    b = order[start[two] + 1]
    hinges = np.stack([src[a], dst[a], opp[a], opp[b]], axis=1)
    return EdgeTopology(edges.astype(np.int64), hinges.astype(np.int64))


def _safe(x: np.ndarray, floor: float) -> np.ndarray:
    return np.maximum(x, floor)


def _lengths(X: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.linalg.norm(X[..., edges[:, 1], :] - X[..., edges[:, 0], :], axis=-1)


def _hinge_vectors(X, hinges):
    xi, xj, xk, xl = (X[..., hinges[:, c], :] for c in range(4))
    E = xj - xi
    N1 = cross(E, xk - xi)
    N2 = cross(xi - xj, xl - xj)
    return xi, xj, xk, xl, E, N1, N2


def _dihedrals(X: np.ndarray, hinges: np.ndarray, tiny: float) -> np.ndarray:
    """Signed angle between the two face normals about the edge, in (-pi, pi]."""
    _, _, _, _, E, N1, N2 = _hinge_vectors(X, hinges)
    e = E / _safe(np.linalg.norm(E, axis=-1, keepdims=True), tiny)
    s = np.einsum("...i,...i->...", cross(N1, N2), e)
    c = np.einsum("...i,...i->...", N1, N2)
    return np.arctan2(s, c)


def _dihedral_gradients(X: np.ndarray, hinges: np.ndarray, tiny: float) -> np.ndarray:
    """Return ``(D, 4, 3)``: the gradient of each hinge angle w.r.t. ``x_i, x_j, x_k, x_l``."""
    xi, xj, xk, xl, E, N1, N2 = _hinge_vectors(X, hinges)
    le = _safe(np.linalg.norm(E, axis=-1), tiny)[:, None]
    e = E / le
    n1 = N1 / _safe(np.einsum("di,di->d", N1, N1), tiny * tiny)[:, None]
    n2 = N2 / _safe(np.einsum("di,di->d", N2, N2), tiny * tiny)[:, None]
    gk = -le * n1
    gl = -le * n2
    gi = -(np.einsum("di,di->d", xk - xj, e)[:, None] * n1
           + np.einsum("di,di->d", xl - xj, e)[:, None] * n2)
    gj = (np.einsum("di,di->d", xk - xi, e)[:, None] * n1
          + np.einsum("di,di->d", xl - xi, e)[:, None] * n2)
    return np.stack([gi, gj, gk, gl], axis=1)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def average_keyframe(X_cluster, F, *, x0=None, bending_weight: float = 1.0,
                     max_iter: int = 6, tol: float = 1e-3) -> np.ndarray:
    """Return the average shape of frames in edge-length / dihedral-angle space.

    The target is the per-edge mean length ``l_e`` and the per-hinge circular mean
    dihedral angle ``theta_e`` over the frames; the shape is found by Gauss–Newton on

        sum_e ((|e| - l_e) / l_e)^2 + bending_weight * sum_hinges (l_e^2 / A_e)
        (theta - theta_e)^2,

    (``A_e``: mean area of the two faces at the hinge; both terms are scale-free), with
    a small Tikhonov term on the step, a backtracking line search, and at most
    ``max_iter`` iterations. The result is rigidly aligned (Kabsch) onto the start, which
    fixes the rigid motions the energy does not see.

    Parameters
    ----------
    X_cluster : (n, V, 3) array_like
        The cluster's frames, rigidly aligned.
    F : (m, 3) array_like of int
    x0 : (V, 3) array_like, optional
        Start (e.g. the medoid); the vertex-space mean of the frames by default.
    bending_weight : float
        Relative weight of the dihedral-angle term.
    max_iter : int
        Gauss–Newton iterations at most.
    tol : float
        Stop when an iteration lowers the energy by less than ``tol`` times its value.

    Returns
    -------
    (V, 3) float64

    Notes
    -----
    Zero-length edges and zero-area faces get floored denominators (finite gradients);
    boundary and non-manifold edges carry a length term only.
    """
    X = np.asarray(X_cluster, dtype=np.float64)
    if X.ndim == 2:
        X = X[None]
    if X.ndim != 3 or X.shape[2] != 3 or X.shape[0] == 0 or X.shape[1] == 0:
        raise InputError(f"X_cluster must have shape (n, V, 3), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("X_cluster contains NaN or Inf")
    nv = X.shape[1]
    topo = edge_topology(F)
    if topo.edges.size and topo.edges.max() >= nv:
        raise InputError("F refers to vertices that do not exist")
    start = X.mean(axis=0) if x0 is None else np.asarray(x0, dtype=np.float64)
    if start.shape != (nv, 3) or not np.all(np.isfinite(start)):
        raise InputError(f"x0 must be a finite ({nv}, 3) array")
    edges, hinges = topo.edges, topo.hinges
    ne, nd = edges.shape[0], hinges.shape[0]
    if ne == 0:
        return start.copy()

    lengths = _lengths(X, edges)                                   # (n, E)
    mean_len = float(lengths.mean())
    if mean_len <= 0:
        return start.copy()
    tiny = 1e-12 * mean_len
    lbar = lengths.mean(axis=0)
    lref = _safe(lbar, 1e-3 * mean_len)
    w_len = 1.0 / lref

    # Dihedral targets and weights; the hinge's edge index is found once.
    hinge_edge = np.searchsorted(edges[:, 0] * nv + edges[:, 1],
                                 np.minimum(hinges[:, 0], hinges[:, 1]) * nv
                                 + np.maximum(hinges[:, 0], hinges[:, 1]))
    if nd:
        theta = _dihedrals(X, hinges, tiny)                        # (n, D)
        tbar = np.arctan2(np.sin(theta).mean(axis=0), np.cos(theta).mean(axis=0))
        _, _, _, _, _, N1, N2 = _hinge_vectors(X, hinges)
        area = 0.25 * (np.linalg.norm(N1, axis=-1) + np.linalg.norm(N2, axis=-1)).mean(axis=0)
        area = _safe(area, 1e-6 * mean_len * mean_len)
        w_dih = np.sqrt(float(bending_weight) * lref[hinge_edge] ** 2 / area)
    else:
        tbar = np.zeros(0)
        w_dih = np.zeros(0)

    def residual(x):
        r_len = w_len * (_lengths(x, edges) - lbar)
        r_dih = w_dih * _wrap(_dihedrals(x, hinges, tiny) - tbar) if nd else np.zeros(0)
        return np.concatenate([r_len, r_dih])

    def jacobian(x):
        d = x[edges[:, 1]] - x[edges[:, 0]]
        u = d / _safe(np.linalg.norm(d, axis=1), tiny)[:, None] * w_len[:, None]
        vals = [np.concatenate([-u, u], axis=1).ravel()]
        rows = [np.repeat(np.arange(ne), 6)]
        cols = [(3 * edges[:, [0, 0, 0, 1, 1, 1]] + np.array([0, 1, 2, 0, 1, 2])).ravel()]
        if nd:
            g = _dihedral_gradients(x, hinges, tiny) * w_dih[:, None, None]   # (D, 4, 3)
            vals.append(g.ravel())
            rows.append(ne + np.repeat(np.arange(nd), 12))
            cols.append((3 * hinges[:, :, None] + np.arange(3)).ravel())
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                     np.concatenate(cols))),
                             shape=(ne + nd, 3 * nv))

    x = start.copy()
    r = residual(x)
    energy = float(r @ r)
    for _ in range(int(max_iter)):
        if energy <= 0:
            break
        J = jacobian(x)
        JtJ = (J.T @ J).tocsr()
        mu = 1e-8 * max(float(JtJ.diagonal().mean()), 1e-300)
        step = -SPDSolver(JtJ + mu * sp.eye(3 * nv, format="csr")).solve(J.T @ r)
        step = step.reshape(nv, 3)
        alpha, accepted = 1.0, False
        for _ls in range(12):                                      # backtracking
            xn = x + alpha * step
            rn = residual(xn)
            en = float(rn @ rn)
            if np.isfinite(en) and en < energy:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        done = energy - en < tol * energy
        x, r, energy = xn, rn, en
        if done:
            break
    R, t = rigid_transform(x, start)
    return apply_rigid(x, R, t)


def medoid_keyframes(X, medoids) -> np.ndarray:
    """Return the medoid frames ``X[medoids]`` as key-frames, ``(J, V, 3) float64``."""
    X = np.asarray(X, dtype=np.float64)
    medoids = np.asarray(medoids, dtype=np.int64)
    if X.ndim != 3 or medoids.ndim != 1:
        raise InputError("X must be (F, V, 3) and medoids (J,)")
    if medoids.size and (medoids.min() < 0 or medoids.max() >= X.shape[0]):
        raise InputError("medoid index out of range")
    return X[medoids].copy()


def keyframes(X, F, clustering: Clustering, *, method: str = "medoid", **kwargs) -> np.ndarray:
    """Return one key-frame per cluster, ``(J, V, 3) float64``.

    Parameters
    ----------
    X : (F, V, 3) array_like
        The aligned frames.
    F : (m, 3) array_like of int
    clustering : Clustering
        As :func:`~spectramesh.cluster.kmedoids.kmedoids` returns it.
    method : {"medoid", "average"}
        The cluster's medoid (method 1), or :func:`average_keyframe` started from the
        medoid (method 2).
    **kwargs
        Passed to :func:`average_keyframe`.
    """
    X = np.asarray(X, dtype=np.float64)
    if method == "medoid":
        return medoid_keyframes(X, clustering.medoids)
    if method == "average":
        return np.stack([
            average_keyframe(X[members], F, x0=X[m], **kwargs)
            for m, members in zip(clustering.medoids, clustering.members, strict=True)
        ])
    raise InputError(f"method must be 'medoid' or 'average', got {method!r}")
