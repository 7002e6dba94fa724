"""A manifold-harmonic basis computed on a ghost and carried to the full mesh.

The route of issue 10 that the paper did not try: the canonical basis of the ghost
(:class:`~spectramesh.spectral.SpectralBasis` on the decimated mesh, ``oversample * k``
vectors), prolonged to the full mesh (:func:`~spectramesh.geometry.prolongation
.ghost_correspondence`'s ``P``), then refined by one Rayleigh-Ritz step with the full
mesh's stiffness and mass: the ``k`` smallest Ritz pairs of ``span(P U_ghost)``. The
vectors are M-orthonormal on the full mesh and made canonical as the exact basis is
(clusters of Ritz values rotated onto the hashed probes), with BLAS pinned to one thread:
the same mesh and ghost give the same basis whatever the caller's thread count.

It is not the exact eigenbasis (the Ritz values lie above the eigenvalues, most near the
top), and it is not used by the codec's streams: docs/big-meshes.md measures its time and
its low-pass error against the exact basis.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from ..errors import UsageError
from ..geometry.laplacian import cotmatrix, massmatrix
from ..geometry.prolongation import ghost_correspondence
from ..geometry.simplify import qem_decimation
from .basis import CLUSTER_RTOL, SpectralBasis, cluster_bounds, orient_clusters
from .solvers import Problem

__all__ = ["ghost_ritz_basis"]


def ghost_ritz_basis(V, F, kept, ghost_faces, k: int, *, oversample: float = 1.3,
                     mass: str = "voronoi") -> tuple[np.ndarray, np.ndarray]:
    """Return ``(evals (k,), U (n,k))``: the Ritz pairs of the prolonged ghost basis.

    Parameters
    ----------
    V : (n,3) float64
        The full mesh (for the codec it would be a decoded key-frame).
    F : (m,3) int64
    kept : (g,) int64
        Full index of each ghost vertex (:class:`~spectramesh.geometry.simplify.Decimation`).
    ghost_faces : (t,3) int64
        Ghost triangles, in ghost labels.
    k : int
        Vectors wanted (at most ``g``).
    oversample : float
        Ghost vectors per wanted vector (>= 1): the Ritz step keeps the ``k`` best of
        ``oversample * k``, which makes the top ones accurate.
    mass : {"voronoi", "barycentric"}

    Returns
    -------
    evals : (k,) float64
        Ritz values, ascending.
    U : (n,k) float64
        ``U.T @ M @ U = I`` on the full mesh.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    kept = np.asarray(kept, dtype=np.int64)
    if not oversample >= 1.0:
        raise UsageError(f"oversample must be >= 1, got {oversample!r}")
    kc = int(min(kept.size, np.ceil(oversample * k)))
    if k > kc:
        raise UsageError(f"k = {k} exceeds the ghost's {kept.size} vertices")
    with threadpool_limits(limits=1):
        coarse = SpectralBasis(V[kept], ghost_faces, kc, mass=mass)
        corr = ghost_correspondence(V, F, kept, ghost_faces)
        Y = np.asarray(corr.P @ coarse.U)
        S = (-cotmatrix(V, F)).tocsr()
        m = massmatrix(V, F, mass).diagonal()
        A = Y.T @ (S @ Y)
        B = Y.T @ (m[:, None] * Y)
        lam, W = sla.eigh(0.5 * (A + A.T), 0.5 * (B + B.T), subset_by_index=[0, k - 1])
        U = Y @ W
        lam = np.maximum(lam, 0.0)
        scale = float(np.median(S.diagonal() / np.maximum(m, 1e-300)))
        bounds = cluster_bounds(lam, CLUSTER_RTOL, 64 * np.finfo(np.float64).eps * scale)
        active = np.abs(S).sum(axis=1).A1 > 0
        ids = np.flatnonzero(active)
        p = Problem(S=S[ids][:, ids], m=m[ids], ids=ids, scale=1.0)
        Ua = U[ids]
        orient_clusters(p, Ua, bounds)
        U[ids] = Ua
    return lam, U


class TwoLevelBasis(SpectralBasis):
    """:class:`~spectramesh.spectral.SpectralBasis` whose vectors come from
    :func:`ghost_ritz_basis` on a QEM ghost of ``fraction`` of the vertices (chosen on
    ``V`` itself). For measurements (docs/big-meshes.md): no stream refers to it.
    """

    def __init__(self, V, F, k: int, *, fraction: float = 0.6, oversample: float = 1.3,
                 mass: str = "voronoi"):
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        dec = qem_decimation(V, F, max(16, int(fraction * V.shape[0])))
        k = int(min(k, int(dec.n_ghost / oversample)))
        lam, U = ghost_ritz_basis(V, F, dec.kept, dec.faces, k, oversample=oversample,
                                  mass=mass)
        self.evals, self.U = lam, U
        self.mass = massmatrix(V, F, mass).diagonal()
        self.k = int(U.shape[1])
        self.k_requested = int(k)
        self.clusters = cluster_bounds(lam, CLUSTER_RTOL, 0.0)
        self.n_components = int(np.count_nonzero(lam <= 1e-12 * max(lam.max(), 1.0)))
        self.margin = float("nan")
        self.active = np.abs(cotmatrix(V, F)).sum(axis=1).A1 > 0
        self._UtM = None
