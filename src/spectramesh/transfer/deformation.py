"""Deformation transfer (Sumner & Popović 2004) as the decoder uses it (Chen et al. 3.3).

Source at rest ``S0``: the low-frequency part of a key-frame (its projection on its own
manifold-harmonic basis). Deformed source ``P``: the low-frequency pose of a frame
(``U C``). Target at rest ``K``: the full decoded key-frame. The result is ``K`` deformed
the way ``S0`` deforms into ``P``, so the key-frame's details ride on the frame's pose.

Formulation (the Poisson form of Botsch et al. 2006, equivalent to Sumner & Popović's
with the target's fourth vertices eliminated):

- per source triangle, the deformation gradient ``Q_t`` from ``S0`` to ``P`` with the
  fourth, normal-offset vertex (:func:`~spectramesh.geometry.gradients.deformation_gradients`);
- over the target's vertices ``x``, minimise ``sum_t area_t ||grad x|_t - (Q_t P_t)^T||^2``
  with ``grad`` the gradient operator of ``K`` and ``P_t`` the projector onto target
  triangle ``t``'s plane. The normal equations ``(G^T A G) x = G^T A q`` have the cotangent
  Laplacian of ``K`` as matrix: it depends only on the target and is factored once
  (sparse Cholesky), then each frame is a back-substitution, many frames per call.

Null space: ``G^T A G`` fixes ``x`` only up to one translation per connected component.
One vertex per component is pinned while solving, then each component is translated so
that its area-weighted centroid (lumped mass of ``K``) moves from ``K``'s as that of the
source moves from ``S0`` to ``P``: ``c(x) = c(K) + c(P) - c(S0)``. When ``S0`` is ``K``'s
projection on a manifold-harmonic basis that contains the constant vector,
``c(S0) = c(K)`` and this is ``c(x) = c(P)``: the transmitted zero-frequency coefficient.
Vertices on no triangle (or only on dropped, zero-area ones) move as ``P - S0``.

Chen et al.'s transfer does not keep the transmitted low frequencies; putting them back
(:func:`reimpose_low_frequencies`, ``x <- x + U (C - U^T M x)``) halved the error on
horse_gallop in the prototype (METHOD.md). Both are offered.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from ..geometry.cholesky import SPDSolver
from ..geometry.gradients import grad, normal_columns, source_inverses
from ..geometry.laplacian import COT_EPS

__all__ = ["DeformationTransfer", "deformation_transfer", "reimpose_low_frequencies"]


def _as_frames(X, n: int, name: str) -> tuple[np.ndarray, bool]:
    X = np.asarray(X, dtype=np.float64)
    single = X.ndim == 2
    if single:
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (n, 3):
        raise InputError(f"{name} must have shape ({n}, 3) or (frames, {n}, 3), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError(f"{name} contains NaN or Inf")
    return X, single


def reimpose_low_frequencies(X, U, M, C) -> np.ndarray:
    """Return ``X`` with its low frequencies replaced: ``X + U (C - U^T M X)``.

    Parameters
    ----------
    X : (n, 3) or (frames, n, 3) array_like
        Shapes (e.g. deformation-transfer results).
    U : (n, k) array_like
        An M-orthonormal basis (``U^T M U = I``).
    M : (n, n) sparse matrix or array
        The mass matrix of the basis.
    C : (k, 3) or (frames, k, 3) array_like
        The coefficients to impose (as transmitted).

    Returns
    -------
    (n, 3) or (frames, n, 3) float64
        Shapes whose coefficients ``U^T M X'`` equal ``C``; the part of ``X`` outside the
        span of ``U`` is kept.
    """
    U = np.asarray(U, dtype=np.float64)
    if U.ndim != 2:
        raise InputError(f"U must have shape (n, k), got {U.shape}")
    n, k = U.shape
    X, single = _as_frames(X, n, "X")
    C = np.asarray(C, dtype=np.float64)
    if C.ndim == 2:
        C = C[None]
    if C.shape != (X.shape[0], k, 3):
        raise InputError(f"C must have shape ({X.shape[0]}, {k}, 3) like X, got {C.shape}")
    nf = X.shape[0]
    X2 = X.transpose(1, 0, 2).reshape(n, 3 * nf)
    C2 = C.transpose(1, 0, 2).reshape(k, 3 * nf)
    out = X2 + U @ (C2 - U.T @ (M @ X2))
    out = out.reshape(n, nf, 3).transpose(1, 0, 2)
    return out[0] if single else np.ascontiguousarray(out)


class DeformationTransfer:
    """Transfer deformations of a source onto a fixed target; factors the target once.

    Parameters
    ----------
    K : (n, 3) array_like
        The target at rest (the decoded key-frame).
    F : (m, 3) array_like of int
        Triangles, shared by source and target.
    source_rest : (n, 3) array_like
        The source at rest (the key-frame's low-frequency part ``U U^T M K``).
    min_area : float, optional
        Target triangles with area at or below this get no weight in the solve (their
        gradient is undefined); default ``1e-12`` times the mean triangle area. Thin
        triangles above it are down-weighted so that their cotangent weights stay below
        ``1 / COT_EPS``, as in :func:`~spectramesh.geometry.laplacian.cotmatrix`.
    rel_eps : float
        Relative Tikhonov weight of the source's deformation gradients (see
        :func:`~spectramesh.geometry.gradients.deformation_gradients`).
    chunk : int
        Frames handled per batch (bounds the ``frames x m x 3 x 3`` temporaries).

    Attributes
    ----------
    backend : str
        The sparse factorisation used (``"cholespy"`` or ``"splu"``).
    """

    def __init__(self, K, F, source_rest, *, min_area: float | None = None,
                 rel_eps: float = 1e-12, chunk: int = 64) -> None:
        K = np.asarray(K, dtype=np.float64)
        if K.ndim != 2 or K.shape[1] != 3 or K.shape[0] == 0:
            raise InputError(f"K must have shape (n, 3), got {K.shape}")
        n = K.shape[0]
        K, _ = _as_frames(K, n, "K")
        S0, _ = _as_frames(source_rest, n, "source_rest")
        _, area0 = grad(K[0], F)                   # validates F
        if min_area is None:
            min_area = 1e-12 * float(area0.mean()) if area0.size else 0.0
        G, area = grad(K[0], F, min_area=min_area)
        self.K = K[0]
        self.S0 = S0[0]
        self.F = np.asarray(F, dtype=np.int64)
        self.rel_eps = float(rel_eps)
        self.chunk = max(1, int(chunk))
        self.n = n
        m = self.F.shape[0]

        # Slivers: scale a triangle's weight by s^2, s = 2A / max(2A, COT_EPS * l_max^2),
        # which bounds its cotangent weights as cotmatrix does (PSD kept; a consistent
        # field, such as that of a rigid motion of the source, is still met exactly).
        e = self.K[self.F[:, [1, 2, 0]]] - self.K[self.F]
        lmax2 = np.einsum("mij,mij->mi", e, e).max(axis=1) if m else np.zeros(0)
        dbl = 2.0 * area
        s = np.divide(dbl, np.maximum(dbl, COT_EPS * lmax2), out=np.zeros(m),
                      where=dbl > 0)
        tri_w = area * s * s
        w = np.repeat(tri_w, 3)
        GtW = (G.T @ sp.diags(w)).tocsr()
        L = (GtW @ G).tocsr()

        # Desired gradient of x on target triangle t: (Q_t P_t)^T = P_t Q_t^T, with P_t
        # the target's tangent projector (G K)_t and, from deformation_gradients,
        # Q_t = (E_t E_St^T + delta I) Ainv_t, E_t the deformed source's triangle frame.
        # Hence P_t Q_t^T = Z_t E_t^T + delta P_t Ainv_t with Z_t = P_t Ainv_t E_St. The
        # edge columns of E_t are linear in P, so that part of G^T W q folds into one
        # sparse (n, n) matrix; only the normal column is computed per frame.
        Pt = (G @ self.K).reshape(m, 3, 3)
        Es, Ainv, delta = source_inverses(self.S0, self.F, self.rel_eps)
        PA = np.matmul(Pt, Ainv)
        Z = np.matmul(PA, Es)                                              # (m, 3, 3)
        rows = np.broadcast_to((3 * np.arange(m))[:, None, None] + np.arange(3)[None, :, None],
                               (m, 3, 3))
        cols = np.broadcast_to(self.F[:, None, :], (m, 3, 3))
        D = np.stack([-(Z[:, :, 0] + Z[:, :, 1]), Z[:, :, 0], Z[:, :, 1]], axis=2)
        Zop = sp.csr_matrix((D.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, n))
        self._A_lin = (GtW @ Zop).tocsr()                                  # (n, n)
        self._GtW_nrm = (GtW @ sp.diags(Z[:, :, 2].ravel())).tocsr()       # (n, 3m)
        self._b0 = GtW @ (delta * PA).reshape(3 * m, 3)                    # (n, 3)

        # Connected components of the triangles that carry weight.
        keep = tri_w > 0
        Fk = self.F[keep]
        ii = np.concatenate([Fk[:, 0], Fk[:, 1], Fk[:, 2]])
        jj = np.concatenate([Fk[:, 1], Fk[:, 2], Fk[:, 0]])
        adj = sp.coo_matrix((np.ones(ii.shape[0]), (ii, jj)), shape=(n, n)).tocsr()
        n_comp, comp = connected_components(adj, directed=False)
        # Pin the lowest-index vertex of each component.
        pins = np.full(n_comp, n, dtype=np.int64)
        np.minimum.at(pins, comp, np.arange(n))
        free = np.ones(n, dtype=bool)
        free[pins] = False
        self._free = np.flatnonzero(free)
        self._solver = SPDSolver(L[self._free][:, self._free])
        self.backend = self._solver.backend

        # Centroid weights: lumped mass of K per component; uniform where that is zero.
        mass = np.bincount(Fk.ravel(), weights=np.repeat(area[keep] / 3.0, 3), minlength=n)
        comp_mass = np.bincount(comp, weights=mass, minlength=n_comp)
        uniform = comp_mass[comp] <= 0
        wv = np.where(uniform, 1.0, mass)
        wsum = np.bincount(comp, weights=wv, minlength=n_comp)
        self._comp = comp
        self._centroid = sp.csr_matrix((wv / wsum[comp], (comp, np.arange(n))),
                                       shape=(n_comp, n))
        self.n_components = int(n_comp)
        self._offset = self._centroid @ (self.K - self.S0)                    # (n_comp, 3)

    def transfer(self, P, *, reimpose=None) -> np.ndarray:
        """Return the target deformed as the source deforms from ``source_rest`` to ``P``.

        Parameters
        ----------
        P : (n, 3) or (frames, n, 3) array_like
            The deformed source (low-frequency poses).
        reimpose : tuple (U, M, C), optional
            When given, the result's low frequencies are replaced by ``C`` (``(k, 3)`` or
            ``(frames, k, 3)``) in the basis ``U (n, k)`` with mass ``M``:
            :func:`reimpose_low_frequencies`.

        Returns
        -------
        (n, 3) or (frames, n, 3) float64
        """
        P, single = _as_frames(P, self.n, "P")
        out = np.empty_like(P)
        for s in range(0, P.shape[0], self.chunk):  # batches of frames, not of triangles
            out[s:s + self.chunk] = self._solve(P[s:s + self.chunk])
        if reimpose is not None:
            U, M, C = reimpose
            out = reimpose_low_frequencies(out, U, M, C)
        return out[0] if single else out

    def _solve(self, P: np.ndarray) -> np.ndarray:
        nf, n = P.shape[0], self.n
        P2 = P.transpose(1, 0, 2).reshape(n, 3 * nf)
        Pt = P2.reshape(n, nf, 3)
        v0 = Pt[self.F[:, 0]]
        e3 = normal_columns(Pt[self.F[:, 1]] - v0, Pt[self.F[:, 2]] - v0)   # (m, nf, 3)
        b = (self._A_lin @ P2 + self._GtW_nrm @ np.repeat(e3.reshape(-1, 3 * nf), 3, axis=0)
             + np.tile(self._b0, (1, nf)))
        x = np.zeros((n, 3 * nf))
        x[self._free] = self._solver.solve(b[self._free])
        shift = self._centroid @ (P2 - x) + np.tile(self._offset, (1, nf))
        x += shift[self._comp]
        return x.reshape(n, nf, 3).transpose(1, 0, 2)


def deformation_transfer(source_rest, P, K, F, *, reimpose=None) -> np.ndarray:
    """Return ``K`` deformed as ``source_rest`` deforms into ``P`` (one-off).

    Parameters
    ----------
    source_rest : (n, 3) array_like
    P : (n, 3) or (frames, n, 3) array_like
    K : (n, 3) array_like
    F : (m, 3) array_like of int
    reimpose : tuple (U, M, C), optional
        See :meth:`DeformationTransfer.transfer`.

    Returns
    -------
    (n, 3) or (frames, n, 3) float64

    See Also
    --------
    DeformationTransfer : factors the target once for many calls.
    """
    return DeformationTransfer(K, F, source_rest).transfer(P, reimpose=reimpose)
