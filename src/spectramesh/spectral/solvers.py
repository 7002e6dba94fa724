"""Eigen-solvers for the smallest eigenpairs of ``S x = lambda diag(m) x``.

Each solver takes a :class:`Problem`, a count ``nev`` and the components' null space ``Z``
(M-orthonormal indicator vectors) and returns (at least) the ``nev`` smallest eigenpairs
off ``span(Z)``, ``(lam, Y (n,*))``, in any order and any basis of a cluster: the
caller (:mod:`spectramesh.spectral.basis`) refines them by Rayleigh-Ritz and makes them
canonical, so the solvers only need to be accurate, deterministic for a given input, and
complete: no eigenvalue below the largest one returned should be missed. Krylov
solvers can miss a copy of a repeated eigenvalue; the caller checks completeness with
:func:`count_below` and finds what is missing with ``solve_arpack(..., deflate=...)``.

- ``"dense"``: LAPACK on the dense problem; small meshes.
- ``"arpack"``: ARPACK shift-invert, shift just below 0, CHOLMOD (cholespy) factor.
- ``"bands"``: band-by-band shift-invert (Vallet & Levy 2008): the spectrum is cut into
  bands of about :data:`BAND` eigenpairs, each found around its own shift with a sparse
  LU factor of ``S - sigma M``; consecutive bands must overlap (else the shift moves
  back), and each band keeps the pairs on its side of the widest gap in the overlap. The
  cost of ARPACK grows with the square of the number of Lanczos vectors; bands keep that
  number small.

The default solver, ``"slices"`` (spectrum slicing with exact counts per slice and its
own Lanczos runs), lives in :mod:`spectramesh.spectral.slicing`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SpectrameshError

__all__ = ["BAND", "SOLVERS", "EigenSolverError", "Problem", "count_below", "probe_vectors"]

#: Eigenpairs per band of the ``"bands"`` solver.
BAND = 60
#: Shift step from one band to the next, in band widths beyond the covered top: the
#: expected overlap of consecutive bands is ``(0.5 - STEP)`` bands.
STEP = 0.3
#: Lanczos vectors per wanted eigenpair in a band (ARPACK's default is 2).
NCV = 2.0

_START_SEED = 0x0005_7A27


class EigenSolverError(SpectrameshError):
    """The eigen-solver did not converge, or returned an unusable basis."""


# --------------------------------------------------------------------------- probes


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on ``uint64`` arrays (wrapping arithmetic, bit-exact)."""
    z = x + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def probe_vectors(vertex_ids, d: int, seed: int = 0x5EC7_0A11) -> np.ndarray:
    """Return ``(len(vertex_ids), d) float64`` pseudo-random values in [-1, 1).

    Entry ``(i, j)`` is a hash of ``(vertex_ids[i], j, seed)``: exactly representable and
    identical on every platform and numpy version. With the default seed these are the
    canonical probes of :mod:`spectramesh.spectral.basis`.
    """
    v = np.asarray(vertex_ids, dtype=np.uint64)[:, None]
    j = np.arange(d, dtype=np.uint64)[None, :]
    key = _splitmix64(np.array([seed], dtype=np.uint64))
    h = _splitmix64(_splitmix64((v << np.uint64(24)) | j) ^ key)
    return (h >> np.uint64(11)).astype(np.float64) * 2.0**-52 - 1.0


# --------------------------------------------------------------------------- problem


@dataclass
class Problem:
    """The generalised problem ``S x = lambda diag(m) x`` on the vertices with stiffness.

    Attributes
    ----------
    S : (n,n) scipy.sparse.csr_matrix
        Stiffness ``-L``, symmetric positive semi-definite.
    m : (n,) float64
        Lumped masses, positive.
    ids : (n,) int64
        Index of each vertex in the caller's mesh (seeds the start vectors).
    scale : float
        Weyl estimate of the spacing of the lowest eigenvalues, ``4 pi / area``.
    """

    S: sp.csr_matrix
    m: np.ndarray
    ids: np.ndarray
    scale: float

    @property
    def n(self) -> int:
        return int(self.S.shape[0])


def _eigsh(p: Problem, nev: int, sigma: float, solve, seed: int, project=None, ncv=None):
    """ARPACK shift-invert around ``sigma`` with ``solve(b) = (S - sigma M)^-1 b``."""
    OPinv = spla.LinearOperator((p.n, p.n), matvec=solve, dtype=np.float64)
    v0 = probe_vectors(p.ids, 1, seed)[:, 0]
    if project is not None:
        Y, MY = project
        v0 = v0 - Y @ (MY.T @ v0)
    try:
        return spla.eigsh(p.S, k=nev, M=sp.diags(p.m).tocsr(), sigma=sigma, which="LM",
                          v0=v0, tol=0, OPinv=OPinv, maxiter=max(1000, 20 * nev),
                          ncv=None if ncv is None else min(p.n, ncv))
    except spla.ArpackNoConvergence as exc:
        raise EigenSolverError(f"ARPACK did not converge for {nev} eigenpairs: {exc}") from None


def solve_dense(p: Problem, nev: int, Z: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Smallest ``nev`` eigenpairs off ``span(Z)`` by LAPACK, shift-invert form (small problems).

    Computes the ``nev + Z.shape[1]`` smallest pairs, null space included.

    Solves ``M x = theta (S - sigma M) x`` for the largest ``theta = 1 / (lambda - sigma)``:
    the right-hand matrix is positive definite and well scaled even where masses are tiny
    and stiffnesses large (a vertex welded to another by a zero-area triangle), where the
    symmetric scaling ``M^-1/2 S M^-1/2`` would reach a condition number of ~1e16.
    """
    sigma = -1e-2 * p.scale
    B = p.S.toarray()
    B[np.diag_indices(p.n)] -= sigma * p.m
    B = 0.5 * (B + B.T)
    nev = min(p.n, nev + (0 if Z is None else Z.shape[1]))
    theta, Y = sla.eigh(np.diag(p.m), B, subset_by_index=[p.n - nev, p.n - 1])
    return sigma + 1.0 / theta, Y


def solve_arpack(p: Problem, nev: int, deflate: np.ndarray | None = None, *,
                 seed: int = _START_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Smallest ``nev`` eigenpairs by ARPACK shift-invert with a CHOLMOD factor.

    With ``deflate`` (``(n,f)``, M-orthonormal columns), the smallest ``nev`` eigenpairs
    M-orthogonal to ``span(deflate)``: the operator is restricted to that complement. The
    caller deflates the components' null space (a many-fold zero eigenvalue, on which
    Lanczos would crawl) and, on a second run, the pairs already found, so that copies of
    a repeated eigenvalue that a first run missed can be found.
    """
    # defers cholespy: only this solver needs it (SPDSolver runs without it)
    from cholespy import CholeskySolverD, MatrixType

    # A shift slightly below 0 makes S - sigma M positive definite, so Cholesky applies.
    sigma = -1e-2 * p.scale
    A = (p.S + sp.diags(-sigma * p.m)).tocsr()
    A.sort_indices()
    chol = CholeskySolverD(p.n, A.indptr.astype(np.int32), A.indices.astype(np.int32),
                           np.ascontiguousarray(A.data), MatrixType.CSR)

    def solve(b):
        b = np.ascontiguousarray(b, dtype=np.float64).reshape(p.n)
        x = np.empty_like(b)
        chol.solve(b, x)
        return x

    if deflate is None or deflate.shape[1] == 0:
        return _eigsh(p, nev, sigma, solve, seed)
    Y = deflate
    MY = p.m[:, None] * Y

    def solve_deflated(b):
        # P (S - sigma M)^-1 P^T b with the M-orthogonal projector P = I - Y Y^T M.
        b = np.ravel(b)
        x = solve(b - MY @ (Y.T @ b))
        return x - Y @ (MY.T @ x)

    return _eigsh(p, nev, sigma, solve_deflated, seed, project=(Y, MY))


def count_below(p: Problem, x: float) -> int:
    """Return the number of eigenvalues below ``x`` (Sylvester's law of inertia).

    Counts the negative pivots of an ``L D L^T`` factorisation of ``S - x M`` (SuperLU in
    symmetric mode with diagonal pivots only). ``x`` should not be an eigenvalue.
    """
    for attempt in range(4):
        A = (p.S - sp.diags(x * p.m)).tocsc()
        try:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        except RuntimeError:
            lu = None
        if lu is not None and np.array_equal(lu.perm_r, lu.perm_c):
            return int(np.count_nonzero(lu.U.diagonal() < 0))
        x += (1e-9 + 1e-6 * attempt) * max(abs(x), p.scale)  # a zero pivot: move a little
    raise EigenSolverError(f"could not count the eigenvalues below {x:.6g}")


def _band(p: Problem, nb: int, sigma: float, seed: int):
    """``nb`` eigenpairs nearest ``sigma``; return them and the radius they cover."""
    A = (p.S - sp.diags(sigma * p.m)).tocsc()
    try:
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                       options={"SymmetricMode": True})
    except RuntimeError:  # sigma hit an eigenvalue exactly: move it a little
        return _band(p, nb, sigma * (1 + 1e-7) + 1e-9 * p.scale, seed)
    lam, Y = _eigsh(p, nb, sigma, lu.solve, seed, ncv=int(NCV * nb) + 1)
    return lam, Y, float(np.max(np.abs(lam - sigma)))


def solve_bands(p: Problem, nev: int, Z: np.ndarray | None = None, *,
                band: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smallest ``nev`` eigenpairs off ``span(Z)``, band by band (see the module docstring).

    ``band`` is the number of eigenpairs per band (default :data:`BAND`); up to 1.5 bands
    are computed in one ARPACK run. Only the first band, next to the null space, deflates
    ``Z``; later bands may return null vectors, which the caller projects out.
    """
    band = BAND if band is None else int(band)
    if nev <= 3 * band // 2 or 2 * band + 1 >= p.n:
        return solve_arpack(p, nev, Z)
    lam0, Y0 = solve_arpack(p, band, Z)
    lams, vecs = [lam0], [Y0]
    top = float(lam0.max())  # every eigenvalue <= top has been found
    spacing = (top - float(lam0.min())) / (band - 1)
    count = band
    floor = -np.inf  # the previous band's pairs are those above its lower cut, floor
    step = STEP
    seed = _START_SEED
    while count < nev:
        nb = band
        seed += 1
        sigma = top + step * nb * spacing
        lam, Y, r = _band(p, nb, sigma, seed)
        # The bands must overlap: all eigenvalues <= top were found before, all in
        # [lo, sigma + r] now. The margin tol keeps a cut away from an eigenvalue that
        # both bands found (up to rounding) at the edge of the overlap.
        tol = 1e-6 * max(abs(top), spacing)
        lo = max(sigma - r, floor) + tol
        hi = top - tol
        if hi - lo < tol:
            if step < 0.02:
                raise EigenSolverError(f"band solver: no overlap with the band at {top:.6g}")
            step *= 0.5  # the bands would leave a gap: move the shift back
            continue
        prev = lams[-1]
        # Cut in the widest relative gap between consecutive eigenvalues (of both bands)
        # that meets the overlap, clipped into it: pairs below stay with the previous
        # band, pairs above come from this one, and no cluster is split. The sentinels
        # stand for the empty ends. (Should a band have missed a copy of a repeated
        # eigenvalue, the caller's inertia check finds it.)
        u = np.unique(np.concatenate([[-np.inf], prev, lam, [np.inf]]))
        meets = np.flatnonzero((u[1:] >= lo) & (u[:-1] <= hi))
        g = int(meets[np.argmax(1.0 - u[meets] / u[meets + 1])])
        cut = float(np.clip(0.5 * (u[g] + u[g + 1]), lo, hi))
        keep = prev <= cut
        lams[-1], vecs[-1] = prev[keep], vecs[-1][:, keep]
        keep = lam > cut
        lams.append(lam[keep])
        vecs.append(Y[:, keep])
        count = sum(x.size for x in lams)
        spacing = (float(lam.max()) - float(lam.min())) / (nb - 1)
        top, floor = sigma + r, cut
        step = min(STEP, 2 * step)
    lam = np.concatenate(lams)
    Y = np.concatenate(vecs, axis=1)
    order = np.argsort(lam, kind="stable")[:nev]
    return lam[order], Y[:, order]


SOLVERS = {"dense": solve_dense, "arpack": solve_arpack, "bands": solve_bands}
