"""The canonical manifold-harmonic basis of a triangle mesh.

The basis holds the ``k`` smallest eigenpairs of ``-L phi = lambda M phi`` (cotangent
Laplacian ``L``, lumped mass ``M``), M-orthonormal: ``U^T M U = I``. The codec's decoder
recomputes it from the decoded key-frame and must get the encoder's vectors, so the result
is made *canonical*: a function of the mesh alone, not of the eigen-solver, its start
vector, the BLAS in use or its thread count.

How the basis is made canonical
-------------------------------
1. **Deterministic solve.** BLAS is pinned to one thread during the solve and the
   canonicalisation (threadpoolctl), the start vectors (ARPACK's, the Lanczos runs' of
   :mod:`~spectramesh.spectral.slicing`) are fixed hashes of the vertex indices (never the
   all-ones null vector, on which ARPACK stalls) and the tolerances are near machine
   precision. Bit-identical input then gives bit-identical output on one machine,
   whatever thread count the caller uses. Everything below makes the result stable under
   the last-bit differences of another BLAS or CPU, which a deterministic solve alone
   cannot.
2. **Null space.** Each connected component gives one zero eigenvalue. Instead of the
   solver's (arbitrarily mixed) null vectors the basis starts with the exact, M-normalised
   indicator functions of the components, ordered by their smallest vertex index; the
   solvers work on the M-orthogonal complement (deflation), which also spares Lanczos a
   many-fold eigenvalue (a mesh of 576 separate triangles). Unreferenced vertices (no
   stiffness at all) take no part: their rows of ``U`` are zero.
3. **Rayleigh-Ritz and completeness.** The solver's vectors are M-orthogonalised against
   the null space and refined by a Rayleigh-Ritz step with the exact ``L`` and ``M``, so
   whichever solver (``method``) produced them, the same subspace gives the same pairs
   (the ``"slices"`` solver does both slice by slice, and counts every slice exactly, so
   its pairs skip the global step and the check below).
   Krylov solvers can miss a copy of a repeated eigenvalue, and a decoder that misses one
   the encoder found would shift every later column; so the number of eigenvalues below
   a point in the gap after the last cluster is counted exactly (Sylvester's law of
   inertia on an ``L D L^T`` factor of ``S - x M``) and missing pairs are found by a
   deflated solve.
4. **Clusters.** Consecutive positive eigenvalues are grouped when
   ``lambda[j+1] - lambda[j] <= rtol * lambda[j+1]`` (``rtol`` = :data:`CLUSTER_RTOL`,
   1e-4). Inside a cluster the eigenvectors are not determined (exactly repeated
   eigenvalues on symmetric meshes) or are ill-determined: a relative perturbation ``e``
   of the mesh turns the eigenvectors of a pair by about ``e / gap``. With ``rtol = 1e-4``,
   the perturbations a decoder can meet (1e-16 to 1e-12 relative: another BLAS, another
   CPU) turn an unclustered vector by at most ~1e-8, while eigenvalues themselves move by
   ~``e`` only, so a gap is essentially never pushed across the threshold. On generic
   meshes few gaps are that small (level repulsion), so clusters stay short.
5. **Canonical orientation.** Each cluster's block ``Phi`` (``d`` columns) is replaced by
   ``Phi Q``, ``Q`` the orthogonal polar factor of ``B = Phi^T M P``, where ``P`` holds
   the first ``d`` probe vectors: fixed pseudo-random values in [-1, 1) hashed from the
   vertex index (bit-exact on every platform). ``Phi Q`` is the orthonormal basis of the
   cluster's eigenspace nearest to the probes (orthogonal Procrustes): it depends only on
   the eigenspace, not on the solver's basis of it, and it is well conditioned as long as
   ``B`` is far from singular. For a single vector this is "the sign that makes the
   M-inner product with probe 0 positive"; because the probe is white noise, that inner
   product is a random number of typical size ~``sqrt(mean mass)`` whatever the vector's
   symmetry (a rule keyed on the largest entry or on a smooth, symmetric function would
   face exact ties on symmetric characters). :attr:`SpectralBasis.margin` reports the
   smallest singular value of the normalised ``B`` over all clusters.
6. **Whole clusters.** A few eigenpairs beyond ``k`` are computed; when the ``k``-th
   eigenvalue's cluster goes on past ``k`` the basis is *extended* to the cluster's end
   (the returned ``k`` may exceed the request, never fall short of it). The null cluster
   is whole too: ``k`` is at least the number of components.

Eigenvalues are returned sorted; inside a cluster the columns are rotated, so their
residuals are of the order of the cluster's width.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from threadpoolctl import threadpool_limits

from ..errors import UsageError
from ..geometry.laplacian import COT_EPS, MIN_MASS, cotmatrix, massmatrix, validate_mesh
from . import slicing
from .slicing import slice_blocks
from .solvers import SOLVERS, EigenSolverError, Problem, count_below, probe_vectors, solve_arpack

__all__ = [
    "CLUSTER_RTOL",
    "METHODS",
    "EigenSolverError",
    "SpectralBasis",
    "cluster_bounds",
    "manifold_harmonics",
    "orient_clusters",
    "probe_vectors",
]

#: Relative eigenvalue gap below which consecutive eigenpairs form one cluster.
CLUSTER_RTOL = 1e-4
#: Problems up to this many (active) vertices are solved densely by ``method="auto"``.
DENSE_MAX = 500
#: The eigen-solvers (``method=``); see :mod:`~spectramesh.spectral.solvers` and
#: :mod:`~spectramesh.spectral.slicing`.
METHODS = (*SOLVERS, "slices")

# --------------------------------------------------------------------------- pipeline


def _components(S: sp.csr_matrix) -> tuple[int, np.ndarray]:
    """Connected components, labelled in the order of their smallest vertex."""
    c, lab = connected_components(S, directed=False)
    first = np.full(c, S.shape[0], dtype=np.int64)
    np.minimum.at(first, lab, np.arange(S.shape[0]))
    rank = np.empty(c, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(c)
    return c, rank[lab]


def _rayleigh_ritz(p: Problem, Y: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs of the pencil restricted to ``span(Y)`` minus ``span(Z)``.

    ``Y`` is M-orthogonalised against the (M-orthonormal) ``Z``, which annihilates the
    solver's null vectors whatever their number; the directions that remain are found
    from the eigen-decomposition of their Gram matrix (rank-revealing), then
    ``Y^T S Y`` is diagonalised on them. Returns ascending ``lam`` and M-orthonormal
    vectors.
    """
    for _ in range(2):  # twice is enough
        Y = Y - Z @ (Z.T @ (p.m[:, None] * Y))
    B = Y.T @ (p.m[:, None] * Y)
    A = Y.T @ (p.S @ Y)
    beta, Q = np.linalg.eigh(0.5 * (B + B.T))
    keep = beta > 1e-8 * beta.max()
    T = Q[:, keep] / np.sqrt(beta[keep])[None, :]
    A = T.T @ A @ T
    lam, W = np.linalg.eigh(0.5 * (A + A.T))
    return lam, Y @ (T @ W)


def _split(lam_pos, kp, rtol, atol):
    """Cluster bounds of the positive pairs and the end of the ``kp``-th pair's cluster."""
    bounds = cluster_bounds(lam_pos, rtol, atol)
    end = int(bounds[np.searchsorted(bounds, kp - 1, side="right")]) if kp else 0
    return bounds, end


def _complete(p, Y, Z, kp, rtol, atol, *, checked):
    """Rayleigh-Ritz, clusters, and a completeness check by inertia (with repairs).

    Sylvester's law gives the number of eigenvalues below a point ``x`` in the gap after
    the ``k``-th pair's cluster; if the solver found fewer (a Krylov solver can miss a copy
    of a repeated eigenvalue), the missing pairs are the smallest ones M-orthogonal to
    those found, and a deflated solve finds them.
    """
    c = Z.shape[1]
    for _ in range(8):
        lam_pos, Upos = _rayleigh_ritz(p, Y, Z)
        bounds, end = _split(lam_pos, kp, rtol, atol)
        if checked or end == lam_pos.size:
            return lam_pos, Upos, bounds, end
        x = 0.5 * (lam_pos[end - 1] + lam_pos[end])
        missing = count_below(p, x) - (c + end)
        if missing == 0:
            return lam_pos, Upos, bounds, end
        if missing < 0:
            raise EigenSolverError(f"the solver returned {-missing} eigenpairs twice")
        found = np.concatenate([Z, Upos], axis=1)
        _, Ynew = solve_arpack(p, missing, deflate=found)
        Y = np.concatenate([Upos, Ynew], axis=1)
    raise EigenSolverError("the eigenpairs stay incomplete after repeated repairs")


def cluster_bounds(lam: np.ndarray, rtol: float, atol: float) -> np.ndarray:
    """Return the bounds of the clusters of (numerically) repeated eigenvalues.

    Consecutive eigenvalues are in one cluster while their gap is at most
    ``rtol * |lam[i+1]| + atol``.

    Parameters
    ----------
    lam : (k,) float64
        Ascending eigenvalues.
    rtol, atol : float
        Relative and absolute gap below which two eigenvalues are one cluster.

    Returns
    -------
    (c + 1,) int64
        The start index of each of the ``c`` clusters, followed by ``k``.
    """
    gap = np.diff(lam)
    split = gap > rtol * np.abs(lam[1:]) + atol
    return np.concatenate([[0], np.flatnonzero(split) + 1, [lam.size]])


def orient_clusters(p: Problem, U: np.ndarray, bounds: np.ndarray) -> float:
    """Make the basis canonical: rotate each cluster of ``U``, in place, onto the probes.

    A single vector gets the sign that makes its product with the first probe positive;
    a cluster of ``s`` vectors is rotated by the polar factor of its products with the
    first ``s`` probes (:func:`~spectramesh.spectral.solvers.probe_vectors`).

    Parameters
    ----------
    p : Problem
        The problem ``U`` solves (its masses ``m (n,)`` and vertex ids ``ids (n,)``).
    U : (n, k) float64
        M-orthonormal vectors, modified in place (a view is fine).
    bounds : (c + 1,) int64
        The clusters of ``U``'s columns (:func:`cluster_bounds`).

    Returns
    -------
    float
        The smallest margin of the rule (the decision's distance to a tie, relative to
        the products' typical size); ``inf`` without vectors.
    """
    size = np.diff(bounds)
    if size.size == 0:
        return np.inf
    P = probe_vectors(p.ids, int(size.max()))
    MP = p.m[:, None] * P
    # Each entry of B = Phi^T M P is a sum of random terms of variance (m phi)^2 / 3: the
    # margin divides by that typical size.
    scale = np.sqrt(np.einsum("ij,ij,i->j", U, U, p.m**2 / 3.0))  # (no (n, k) temporary)
    # Single vectors (most of them): the polar factor of a 1 x 1 matrix is its sign.
    one = bounds[:-1][size == 1]
    b = (MP[:, 0] @ U)[one]
    sign = np.ones(U.shape[1])
    sign[one] = np.where(b < 0, -1.0, 1.0)
    U *= sign[None, :]  # in place, one pass
    margin = float(np.min(np.abs(b) / scale[one])) if one.size else np.inf
    for s, e in zip(bounds[:-1][size > 1], bounds[1:][size > 1], strict=True):
        B = U[:, s:e].T @ MP[:, : e - s]
        W, sv, Vt = np.linalg.svd(B)
        margin = min(margin, float(sv[-1] / np.sqrt(np.mean(scale[s:e] ** 2))))
        U[:, s:e] = U[:, s:e] @ (W @ Vt)
    return margin


@dataclass
class _Result:
    evals: np.ndarray
    U: np.ndarray  # (n, k) with zero rows for inactive vertices
    m: np.ndarray  # (n,) masses
    clusters: np.ndarray  # cluster bounds into the columns, nulls included
    n_components: int
    margin: float
    active: np.ndarray


def _compute(V, F, k, *, mass, method, rtol, eps, min_mass) -> _Result:
    V, F = validate_mesh(V, F)
    n = V.shape[0]
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise UsageError(f"k must be a positive integer, got {k!r}")
    if method not in ("auto", *METHODS):
        raise UsageError(f"unknown eigen-solver {method!r} (use 'auto' or one of {list(METHODS)})")
    if not rtol >= 0:
        raise UsageError(f"rtol must be >= 0, got {rtol!r}")
    L = cotmatrix(V, F, eps=eps)
    m_all = massmatrix(V, F, mass, eps=eps, min_mass=min_mass).diagonal()
    L.eliminate_zeros()  # an exactly cancelled weight must not join components
    # Vertices without stiffness (unreferenced ones) are left out of the problem.
    active = np.abs(L).sum(axis=1).A1 > 0
    ids = np.flatnonzero(active)
    na = ids.size
    if na == 0:
        raise UsageError("the mesh has no triangle of positive extent: no basis")
    S = (-L)[ids][:, ids].tocsr()
    m = m_all[ids]
    if not np.all(m > 0):
        raise UsageError("vertices with stiffness but zero mass: use min_mass > 0")
    area = float(m.sum())
    p = Problem(S=S, m=m, ids=ids, scale=4.0 * np.pi / area)

    c, lab = _components(S)
    Z = np.zeros((na, c))
    Z[np.arange(na), lab] = 1.0
    Z /= np.sqrt(Z.T @ m)[None, :]

    if k > na:
        warnings.warn(f"k = {k} exceeds the {na} vertices with stiffness: using k = {na}",
                      stacklevel=3)
        k = na
    # Eigen-noise floor of the cluster rule: rounding of S at its own scale.
    atol = 64 * np.finfo(np.float64).eps * float(np.median(S.diagonal() / m))

    kp = max(k - c, 0)  # positive eigenpairs wanted
    with threadpool_limits(limits=1):
        lam_pos, Upos, bounds, end = np.zeros(0), [], np.zeros(1, int), 0
        pad = 6 + k // 50
        while kp:
            nev = min(na - c, kp + pad)
            meth = method
            if meth == "auto":
                meth = "dense" if na <= DENSE_MAX else "slices"
            if 2 * nev + 1 + c >= na:
                meth = "dense"
            if meth == "slices" and slicing.MAX_DIM * min(nev, 2 * slicing.SLICE) >= na - c:
                meth = "dense"  # a slice's Krylov space could fill the whole problem
            if meth == "slices":
                try:
                    # Complete by inertia, Rayleigh-Ritz refined: no _complete needed.
                    lam_pos, Upos = slice_blocks(p, nev, Z)  # the vectors in blocks
                    bounds, end = _split(lam_pos, kp, rtol, atol)
                except EigenSolverError:
                    if method != "auto":
                        raise
                    meth = "arpack"  # the slices did not meet their counts
            if meth != "slices":
                try:
                    _, Y = SOLVERS[meth](p, nev, Z)
                except EigenSolverError:
                    if method != "auto" or meth != "bands":
                        raise
                    _, Y = SOLVERS["arpack"](p, nev, Z)  # the bands did not fit together
                lam_pos, Upos, bounds, end = _complete(p, Y, Z, kp, rtol, atol,
                                                       checked=meth == "dense")
            if end < lam_pos.size or nev == na - c:
                break
            pad *= 2  # the k-th cluster reaches the last pair computed: compute more
        bounds = bounds[bounds <= end]
        # One (n, k) array, written once (fresh pages of a large array are slow to touch).
        U = (np.empty if na == n else np.zeros)((n, c + end))
        U_act = U if na == n else np.empty((na, c + end))
        U_act[:, :c] = Z
        col = c
        for blk in (Upos if isinstance(Upos, list) else [Upos]):
            w = min(blk.shape[1], c + end - col)
            U_act[:, col:col + w] = blk[:, :w]
            col += w
        del Upos
        margin = orient_clusters(p, U_act[:, c:], bounds) if end else np.inf  # in place (a view)
        if na < n:
            U[ids] = U_act
    evals = np.concatenate([np.zeros(c), lam_pos[:end]])
    clusters = np.concatenate([[0, c], c + bounds[1:]]) if end else np.array([0, c])
    return _Result(evals=evals, U=U, m=m_all, clusters=clusters, n_components=c,
                   margin=margin, active=active)


# --------------------------------------------------------------------------- public API


def manifold_harmonics(V, F, k: int, *, mass: str = "voronoi", method: str = "auto",
                       rtol: float = CLUSTER_RTOL, eps: float = COT_EPS,
                       min_mass: float = MIN_MASS) -> tuple[np.ndarray, np.ndarray]:
    """Return the canonical manifold-harmonic basis: the smallest eigenpairs of ``-L, M``.

    Parameters
    ----------
    V : (n,3) array_like of float
        Vertex positions (for the codec: the decoded key-frame, bit-identical on both
        sides).
    F : (m,3) array_like of int
        Triangles, 0-based.
    k : int
        Number of eigenpairs wanted. Clamped (with a warning) to the number of vertices
        that have stiffness; extended to the end of the cluster of (nearly) equal
        eigenvalues that the ``k``-th one belongs to, and to at least the number of
        connected components. See the module docstring.
    mass : {"voronoi", "barycentric"}
        Mass matrix (:func:`spectramesh.geometry.massmatrix`).
    method : {"auto", "dense", "arpack", "bands", "slices"}
        Eigen-solver (:mod:`spectramesh.spectral.solvers`,
        :mod:`spectramesh.spectral.slicing`). All give the same canonical basis to solver
        accuracy (columns agree to ~1e-10), so encoder and decoder may use different ones.
        ``"auto"``: dense LAPACK up to :data:`DENSE_MAX` vertices, else ``"slices"``
        (spectrum slicing: one shift-invert Lanczos run per slice of ~60 eigenpairs, each
        slice's count exact by inertia), falling back to ``"arpack"`` should a slice not
        meet its count. ``"arpack"`` is one ARPACK shift-invert run with a CHOLMOD factor
        (the reference); ``"bands"`` the band-by-band shift-invert of ARPACK runs. At
        K = 600 on 10k vertices ``"slices"`` is about 10x faster than ``"arpack"`` and 2x
        faster than ``"bands"`` (one BLAS thread; ``spectramesh.spectral.bench``).
    rtol : float
        Relative eigenvalue gap below which eigenpairs are clustered
        (:data:`CLUSTER_RTOL`).
    eps, min_mass : float
        Passed to :func:`~spectramesh.geometry.cotmatrix` /
        :func:`~spectramesh.geometry.massmatrix`.

    Returns
    -------
    evals : (k,) float64
        Eigenvalues, ascending, ``>= 0``; exact zeros for the components' null space.
    U : (n,k) float64
        M-orthonormal basis (``U.T @ M @ U = I``); rows of unreferenced vertices are zero.

    Raises
    ------
    InputError
        For a malformed mesh.
    UsageError
        For a bad ``k``, ``method`` or ``rtol``.
    EigenSolverError
        When the eigen-solver fails.
    """
    r = _compute(V, F, k, mass=mass, method=method, rtol=rtol, eps=eps, min_mass=min_mass)
    return r.evals, r.U


class SpectralBasis:
    """A canonical manifold-harmonic basis that projects and reconstructs many frames.

    Parameters
    ----------
    V, F, k
        As for :func:`manifold_harmonics`.
    **opts
        ``mass``, ``method``, ``rtol``, ``eps``, ``min_mass`` as for
        :func:`manifold_harmonics`.

    Attributes
    ----------
    evals : (k,) float64
        Eigenvalues, ascending.
    U : (n,k) float64
        The basis, ``U.T @ M @ U = I``.
    mass : (n,) float64
        The diagonal of ``M``.
    k : int
        Number of basis vectors actually used (see :func:`manifold_harmonics`).
    k_requested : int
        The ``k`` asked for.
    clusters : (c+1,) int64
        Column bounds of the clusters: cluster ``i`` is ``U[:, clusters[i]:clusters[i+1]]``
        (the null space of the components is cluster 0).
    n_components : int
        Number of connected components (zero eigenvalues).
    margin : float
        Smallest singular value of the normalised probe matrix over the clusters: the
        decision margin of the canonical orientation (``O(1)`` is healthy; only a value
        near the relative size of perturbations, ~1e-10, could make it unstable).
    active : (n,) bool
        Vertices that take part (have stiffness); the others have zero rows in ``U``.
    """

    def __init__(self, V, F, k: int, **opts):
        r = _compute(V, F, k, mass=opts.pop("mass", "voronoi"),
                     method=opts.pop("method", "auto"), rtol=opts.pop("rtol", CLUSTER_RTOL),
                     eps=opts.pop("eps", COT_EPS), min_mass=opts.pop("min_mass", MIN_MASS))
        if opts:
            raise UsageError(f"unknown options {sorted(opts)}")
        self.evals = r.evals
        self.U = r.U
        self.mass = r.m
        self.k = int(r.U.shape[1])
        self.k_requested = int(k)
        self.clusters = r.clusters
        self.n_components = r.n_components
        self.margin = r.margin
        self.active = r.active
        self._UtM = None

    @property
    def n(self) -> int:
        """Number of vertices."""
        return int(self.U.shape[0])

    @property
    def M(self) -> sp.csr_matrix:
        """The mass matrix, ``(n,n)`` sparse diagonal."""
        return sp.csr_matrix(sp.diags(self.mass, format="csr"))

    @property
    def UtM(self) -> np.ndarray:
        """``U.T @ M``, ``(k,n)``, computed once."""
        if self._UtM is None:
            self._UtM = np.ascontiguousarray((self.U * self.mass[:, None]).T)
        return self._UtM

    def _check(self, X, axis_len: int, what: str) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim not in (2, 3) or X.shape[-2] != axis_len:
            raise UsageError(f"{what} must have shape (..., {axis_len}, d), got {X.shape}")
        return X

    def project(self, X) -> np.ndarray:
        """Return the coefficients ``C = U^T M X``.

        Parameters
        ----------
        X : (n,d) or (frames,n,d) array_like of float
            Per-vertex values (positions: ``d = 3``) of one or many frames.

        Returns
        -------
        C : (k,d) or (frames,k,d) float64

        Notes
        -----
        One matrix product (numpy/BLAS, not pinned): its last bits may depend on the BLAS
        thread count, unlike the basis itself.
        """
        X = self._check(X, self.n, "X")
        return _apply(self.UtM, X)

    def reconstruct(self, C) -> np.ndarray:
        """Return ``X = U C``, ``(n,d)`` or ``(frames,n,d)`` for ``C (k,d)`` / ``(frames,k,d)``."""
        C = self._check(C, self.k, "C")
        return _apply(self.U, C)

    def lowpass(self, X) -> np.ndarray:
        """Return ``U U^T M X``: ``X`` filtered to the span of the basis."""
        return self.reconstruct(self.project(X))


def _apply(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``A @ X`` for ``X (r,d)`` or ``(frames,r,d)``, as one matrix product."""
    if X.ndim == 2:
        return A @ X
    f, r, d = X.shape
    Y = A @ X.transpose(1, 0, 2).reshape(r, f * d)
    return np.ascontiguousarray(Y.reshape(A.shape[0], f, d).transpose(1, 0, 2))
