"""Full-resolution detail carried onto ghost poses (the decoder of Chen et al. 3.3, Fig. 8).

Sumner & Popović's deformation transfer between two *different* meshes, with a triangle
correspondence: the source is the ghost (at rest: the decoded ghost of the key-frame's
frame, or ``K[kept]``; deformed: a decoded ghost frame ``G``), the target the full
key-frame ``K``, and each full triangle follows the ghost triangle its centroid lies on
(:func:`~spectramesh.geometry.prolongation.ghost_correspondence`).

Per frame, the ghost triangles' deformation gradients ``Q`` (with the fourth,
normal-offset vertex, :func:`~spectramesh.geometry.gradients.deformation_gradients`) give
each full triangle ``t`` the wanted gradient ``P_t Q_g(t)^T`` (``P_t`` the projector onto
``t``'s plane in ``K``), and the full positions solve the Poisson problem
``min sum_t area_t ||grad x|_t - P_t Q_g(t)^T||^2``, whose matrix is the cotangent
Laplacian of ``K``: factored once, back-substituted for many frames at a time.

The transfer integrates gradients, so far from where it is pinned it drifts; with
``reimpose`` the ghost positions, which the stream carries exactly, are put back:
``x <- x + P (G - x[kept])`` with the prolongation ``P``, which leaves the detail and makes
every ghost vertex land on its decoded position (the analogue of re-imposing the
transmitted low frequencies, :func:`~spectramesh.transfer.reimpose_low_frequencies`).
The Poisson problem fixes the positions only up to a translation per connected part,
and not at all at a vertex that only triangles flattened by quantisation touch (they
carry no weight): a weak prior, ``PRIOR`` times the median stiffness, ties each vertex to
the key-frame moved with the ghost surface, ``x0 = K + P (G - rest)``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..geometry.cholesky import SPDSolver
from ..geometry.gradients import doublearea_normals, grad, source_inverses, triangle_frames
from ..geometry.laplacian import COT_EPS
from ..geometry.prolongation import Correspondence

__all__ = ["MIN_QUALITY", "PRIOR", "DetailTransfer"]

#: Ghost triangles whose doubled area is below this fraction of their longest edge squared
#: at rest (a smallest angle of about 1 degree) give no gradient (see ``set_rest``).
MIN_QUALITY = 0.02
#: Weight of the prior ``x0`` relative to the median stiffness per unit mass: far below
#: every well-connected vertex's own (the detail is the Poisson problem's), far above a
#: vertex's that only flattened triangles touch.
PRIOR = 1e-6


class DetailTransfer:
    """Carry a full-resolution key-frame's detail onto ghost frames; factors once.

    Parameters
    ----------
    K : (n,3) float64
        The full-resolution key-frame (decoded, bit-identical on both sides).
    F : (m,3) int64
        Full triangles.
    kept : (g,) int64
        Full index of each ghost vertex.
    ghost_faces : (t,3) int64
        Ghost triangles in ghost labels.
    corr : Correspondence
        From :func:`~spectramesh.geometry.prolongation.ghost_correspondence` on ``K``.
    reimpose : bool
        Put the ghost positions back after the solve (see the module docstring).
    rest : (g,3) float64, optional
        The ghost's pose at rest (default ``K[kept]``). The codec passes the *decoded*
        ghost of the key-frame's own frame: then the transfer is exactly the identity
        there, and the key-frame's quantisation (which can flatten small ghost
        triangles, and moves every ghost vertex by up to half a step) does not enter the
        ghost's deformation gradients.
    rel_eps : float
        Relative Tikhonov weight of the ghost's deformation gradients.
    chunk : int
        Frames per back-substitution (bounds the ``chunk x m x 3 x 3`` temporaries).
    """

    def __init__(self, K, F, kept, ghost_faces, corr: Correspondence, *, reimpose: bool = True,
                 rest=None, smooth: int = 0, rel_eps: float = 1e-12, chunk: int = 8) -> None:
        K = np.asarray(K, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        if K.ndim != 2 or K.shape[1] != 3:
            raise InputError(f"K must have shape (n, 3), got {K.shape}")
        n, m = K.shape[0], F.shape[0]
        self.K, self.F, self.n = K, F, n
        self.kept = np.asarray(kept, dtype=np.int64)
        self.Fg = np.asarray(ghost_faces, dtype=np.int64)
        self.corr = corr
        self.reimpose = bool(reimpose)
        self.chunk = max(1, int(chunk))
        _, area0 = grad(K, F)
        min_area = 1e-12 * float(area0.mean()) if m else 0.0
        G, area = grad(K, F, min_area=min_area)
        # slivers down-weighted as in DeformationTransfer (cotangents bounded)
        e = K[F[:, [1, 2, 0]]] - K[F]
        lmax2 = np.einsum("mij,mij->mi", e, e).max(axis=1) if m else np.zeros(0)
        dbl = 2.0 * area
        s = np.divide(dbl, np.maximum(dbl, COT_EPS * lmax2), out=np.zeros(m), where=dbl > 0)
        tri_w = area * s * s
        self._G = G
        self._GtW = (G.T @ sp.diags(np.repeat(tri_w, 3))).tocsr()
        L = (self._GtW @ G).tocsr()
        self._Pt = (G @ K).reshape(m, 3, 3)  # tangent projector of each full triangle
        # A weak prior ties every vertex to the key-frame moved with the ghost surface,
        # x0 = K + P (G - rest): it fixes the translation and holds a vertex that only
        # flattened (weightless) triangles touch, where the Poisson problem says nothing.
        mass = np.bincount(F.ravel(), weights=np.repeat(area0 / 3.0, 3), minlength=n)
        mass = np.maximum(mass, 1e-12 * max(float(mass.mean()), 1e-300))
        d = L.diagonal()
        ratio = d[d > 0] / mass[d > 0]
        self._prior = PRIOR * (float(np.median(ratio)) if ratio.size else 1.0) * mass
        self._solver = SPDSolver(L + sp.diags(self._prior))
        self._rel_eps = float(rel_eps)
        self.smooth = int(smooth)
        # one averaging pass over each ghost vertex and its ghost neighbours
        g = self.kept.size
        Fg = self.Fg
        A = sp.csr_matrix((np.ones(6 * Fg.shape[0]),
                           (Fg[:, [0, 1, 2, 1, 2, 0]].ravel(), Fg[:, [1, 2, 0, 0, 1, 2]].ravel())),
                          shape=(g, g))
        A.data[:] = 1.0
        A = A + sp.identity(g, format="csr")
        A.data[:] = 1.0
        self._avg = sp.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A
        self._map = corr.face_triangle
        self._lost = self._map < 0
        self.set_rest(K[self.kept] if rest is None else rest)

    def set_rest(self, S) -> None:
        """Make ``S (g,3)`` the ghost's pose at rest (the factor is kept: it depends only
        on ``K``)."""
        S = np.asarray(S, dtype=np.float64)
        if S.shape != (self.kept.size, 3):
            raise InputError(f"the ghost at rest must have shape ({self.kept.size}, 3), "
                             f"got {S.shape}")
        self.rest = S
        self._Es, self._Ainv, self._delta = source_inverses(S, self.Fg, self._rel_eps)
        self._K_minus_PS0 = self.K - self.corr.P @ S
        # A ghost triangle that is a sliver at rest (coding noise can make one), or that
        # faces away from the full triangle that follows it, has no gradient to trust:
        # those full triangles follow the prior x0's gradient instead.
        a, b, c = (S[self.Fg[:, i]] for i in range(3))
        ng = doublearea_normals(S, self.Fg)
        l2 = np.max([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)],
                    axis=0)
        quality = np.divide(np.linalg.norm(ng, axis=1), l2, out=np.zeros(len(l2)),
                            where=l2 > 0)
        K, F = self.K, self.F
        nK = doublearea_normals(K, F)
        g = np.maximum(self._map, 0)
        agree = np.einsum("ij,ij->i", nK, ng[g]) > 0
        self._bad = self._lost | (quality[g] < MIN_QUALITY) | ~agree
        self._bad_rows = np.flatnonzero(np.repeat(self._bad, 3))

    def gradients(self, G: np.ndarray) -> np.ndarray:
        """Deformation gradients ``(frames, t, 3, 3)`` of the ghost from rest to ``G``
        (its displacement smoothed by :attr:`smooth` passes first)."""
        if self.smooth:
            D = (np.asarray(G) - self.rest).transpose(1, 0, 2).reshape(self.kept.size, -1)
            for _ in range(self.smooth):
                D = self._avg @ D
            G = self.rest + D.reshape(self.kept.size, -1, 3).transpose(1, 0, 2)
        Ed = triangle_frames(G, self.Fg)
        B = np.matmul(Ed, np.swapaxes(self._Es, -1, -2)) + self._delta * np.eye(3)
        return np.matmul(B, self._Ainv)

    def transfer(self, G) -> np.ndarray:
        """Return the full frames ``(frames, n, 3)`` for ghost frames ``G (frames, g, 3)``."""
        G = np.asarray(G, dtype=np.float64)
        single = G.ndim == 2
        if single:
            G = G[None]
        if G.ndim != 3 or G.shape[1:] != (self.kept.size, 3):
            raise InputError(f"ghost frames must have shape (frames, {self.kept.size}, 3), "
                             f"got {G.shape}")
        out = np.empty((G.shape[0], self.n, 3))
        for s in range(0, G.shape[0], self.chunk):
            out[s:s + self.chunk] = self._solve(G[s:s + self.chunk])
        return out[0] if single else out

    def _solve(self, G: np.ndarray) -> np.ndarray:
        nf, n, m = G.shape[0], self.n, self.F.shape[0]
        Q = self.gradients(G)                                    # (nf, t, 3, 3)
        Qf = Q[:, np.maximum(self._map, 0)]                      # (nf, m, 3, 3)
        D = np.matmul(self._Pt[None], np.swapaxes(Qf, -1, -2))  # (nf, m, 3, 3)
        del Qf
        q = D.transpose(1, 2, 0, 3).reshape(3 * m, 3 * nf)      # rows 3t+a, cols (frame, xyz)
        del D
        P = self.corr.P
        X0 = np.stack([P @ G[f] for f in range(nf)]) + self._K_minus_PS0  # (nf, n, 3)
        X0 = X0.transpose(1, 0, 2).reshape(n, 3 * nf)
        if self._bad_rows.size:
            q[self._bad_rows] = self._G[self._bad_rows] @ X0
        b = self._GtW @ q + self._prior[:, None] * X0
        X = self._solver.solve(b).reshape(n, nf, 3).transpose(1, 0, 2)
        if self.reimpose:
            for f in range(nf):
                X[f] += P @ (G[f] - X[f, self.kept])
        return np.ascontiguousarray(X)
