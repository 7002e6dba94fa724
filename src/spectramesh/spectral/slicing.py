"""Spectrum slicing: the smallest eigenpairs of ``S x = lambda diag(m) x``, slice by slice.

The ``"slices"`` solver of :mod:`spectramesh.spectral.basis` (the default above
:data:`~spectramesh.spectral.basis.DENSE_MAX` vertices). One shift-invert Krylov run over
all ``k`` wanted eigenpairs (ARPACK, the reference) costs ``O(n k^2)`` in
orthogonalisation and converges slowly at the top of the range, where the eigenvalues of
``(S - sigma M)^-1 M`` crowd together. Cut into slices of about :data:`SLICE` eigenpairs,
every Krylov basis stays small and the cost grows linearly with ``k``.

How it works
------------
1. **Shifts from Weyl's law.** A surface of area ``A`` has about ``A lambda / 4 pi``
   eigenvalues below ``lambda``; the shifts ``y_0 < y_1 < ...`` are placed about
   :data:`SLICE` eigenvalues apart by that law, corrected by the counts met so far (and
   halved while a slice would hold more than twice as many).
2. **Exact counts.** Each shift is factored once, ``S - y M = L D L^T`` (SuperLU in
   symmetric mode with diagonal pivots, one fill-reducing ordering for all shifts, a
   backward-error check), and by Sylvester's law of inertia its number of negative pivots
   is the number ``N(y)`` of eigenvalues below ``y``: every slice knows exactly how many
   eigenpairs it must find.
3. **One Lanczos run per shift.** Shift-invert Lanczos with that factor, in the M inner
   product, with full re-orthogonalisation: classical Gram-Schmidt once per step, and the
   second pass batched over the vectors since the last one (the projected matrix
   corrected for it, so the Krylov relation stays exact), at an interval adapted to keep
   the loss of orthogonality below :data:`LOSS`; the components' null space deflated in
   the first slice; the start vector hashed from the vertex indices. A run goes on until
   every Ritz value in its window -- from the middle between the previous shift and this
   one to the middle between this one and the next, widened by :data:`OVERLAP` slices --
   has converged to :data:`TOL`, the converged ones below the shift are exactly as many
   as the counts leave to be found there, and convergence has passed the window's top
   (the next slice's count checks that part).
   Single-vector Lanczos cannot find a second copy of an exactly repeated eigenvalue
   (symmetric meshes) until its Krylov space breaks down (then it continues from a fresh
   vector). A run that converges everything it sees yet falls short of its count is
   repeated with the next block size of :data:`BLOCKS`, its window widened down to the
   previous shift (where the count is known), in case the previous run missed copies
   above its shift.
4. **Stitching.** Consecutive windows overlap; each pair is cut in the widest relative
   gap between eigenvalues in the overlap, so no cluster of nearly equal eigenvalues is
   split. Each slice's vectors are M-orthogonalised against the previous slice's (their
   small overlap sits near the cut) and refined by a Rayleigh-Ritz step with the exact
   ``S`` and ``M``, which also gives the eigenvalues (residuals ~1e-11 relative).
5. **Top.** The last slice ends at a counted point ``top``: every eigenvalue below it is
   returned, complete by the count.

Everything is deterministic for bit-identical input (the caller pins BLAS to one thread).
Slices that cannot meet their counts raise
:class:`~spectramesh.spectral.solvers.EigenSolverError`; the caller then falls back to
ARPACK.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .solvers import EigenSolverError, Problem, probe_vectors

__all__ = ["BLOCKS", "LOSS", "OVERLAP", "REORTH", "SLICE", "TOL", "slice_blocks", "solve_slices"]

#: Eigenpairs per slice (by Weyl's law).
SLICE = 60
#: Margin added on each side of a window, in slices.
OVERLAP = 0.03
#: Block sizes tried in turn by a slice's Lanczos run (see the module docstring).
BLOCKS = (1, 4, 8)
#: Convergence: Lanczos residual below ``TOL * |theta|`` for ``theta = 1 / (lambda - y)``.
TOL = 1e-12
#: Most Lanczos vectors between the batched second Gram-Schmidt passes.
REORTH = 16
#: Loss of orthogonality tolerated between second passes (their interval adapts to it).
LOSS = 1e-13
#: At most this many Lanczos vectors per eigenpair expected in a window (plus some).
MAX_DIM = 5.0

_START_SEED = 0x0005_7A27 + 0x100


class _Pencil:
    """``S - y M`` for many shifts ``y``, all factored in one fill-reducing order.

    The Lanczos runs work in that (permuted) order, so the solves need no copies.
    """

    def __init__(self, p: Problem, Z: np.ndarray, y0: float):
        A = (p.S - sp.diags(y0 * p.m)).tocsc()
        try:
            perm = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                             options={"SymmetricMode": True}).perm_c
        except RuntimeError:  # an exact zero pivot at y0: then any order will do
            perm = np.arange(p.n)
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        self.p, self.perm, self.inv = p, perm, inv  # x_perm = x[inv], x = x_perm[perm]
        S = p.S[inv][:, inv].tocsc()
        S.sort_indices()
        self.S, self.m, self.dS = S, p.m[inv], S.diagonal()
        self.Snorm = float(abs(S).sum(axis=0).max())  # ||S||_1 = ||S||_inf
        self.ids, self.Z = p.ids[inv], Z[inv]

    def factor(self, y: float):
        """Return ``(N(y), lu, y)``: the count, the factor, and ``y`` (moved off an
        eigenvalue where the factor was singular or unstable)."""
        for attempt in range(6):
            A = self.S.copy()
            A.setdiag(self.dS - y * self.m)
            try:
                lu = spla.splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                               options={"SymmetricMode": True})
            except RuntimeError:
                lu = None
            anorm = self.Snorm + abs(y) * float(self.m.max())
            if lu is not None and np.array_equal(lu.perm_r, lu.perm_c) and _stable(A, lu, anorm):
                return int(np.count_nonzero(lu.U.diagonal() < 0)), lu, y
            y += (1e-7 + 1e-4 * attempt) * max(abs(y), self.p.scale)
        raise EigenSolverError(f"could not factor S - y M near y = {y:.6g}")


def _stable(A: sp.csc_matrix, lu, anorm: float) -> bool:
    """Backward-error check of an ``L D L^T`` factor made without pivoting
    (``anorm >= ||A||_inf``)."""
    b = np.cos(np.arange(A.shape[0], dtype=np.float64))
    x = lu.solve(b)
    if not np.all(np.isfinite(x)):
        return False
    r = A @ x - b
    return float(np.abs(r).max()) <= 1e-10 * (anorm * float(np.abs(x).max()) + 1.0)


class _Workspace:
    """The Lanczos basis and projected matrix, reused from run to run (touching fresh
    pages of a large array costs more than the arithmetic on it)."""

    def __init__(self, n: int):
        self.n, self.Q, self.H = n, np.zeros((n, 0), order="F"), np.zeros((0, 0))

    def get(self, cols: int):
        if self.Q.shape[1] < cols:
            cols = max(cols, self.Q.shape[1] * 5 // 4)
            self.Q = np.zeros((self.n, cols), order="F")
            self.H = np.zeros((cols, cols))
        H = self.H[:cols, :cols]
        H[...] = 0.0
        return self.Q[:, :cols], H


def _next_block(W, sm, others, seed, n0=None):
    """``(q, R)``: M-orthonormal ``q`` (scaled by ``sm``) with ``W = (q / sm) R``.

    Directions that ``W`` lacks -- a breakdown: its columns are below ``1e-10`` of their
    norms ``n0`` before orthogonalisation, or dependent -- are replaced by fresh ones
    M-orthogonal to ``others`` (with no coupling in ``R``). Raises
    :class:`EigenSolverError` when no fresh direction is left.
    """
    tiny = np.finfo(float).tiny
    ref = np.maximum(n0 if n0 is not None else np.sqrt(np.sum((sm * W) ** 2, axis=0)), tiny)
    if W.shape[1] == 1:
        r = float(np.linalg.norm(sm[:, 0] * W[:, 0]))
        if r > 1e-10 * ref[0]:
            return sm * W / r, np.array([[r]])
        good = np.zeros(1, dtype=bool)
        U = np.zeros_like(W)
    else:
        q, R = np.linalg.qr(sm * W)
        if np.abs(np.diag(R)).min() > 1e-10 * ref.max():
            return q, R
        U, sv, _ = np.linalg.svd(sm * W, full_matrices=False)
        good = sv > 1e-10 * ref.max()
    # Breakdown (an invariant subspace): keep what W spans, add fresh directions.
    F = probe_vectors(np.arange(W.shape[0]), int((~good).sum()), seed) / sm
    m = sm * sm
    f0 = np.sqrt(np.sum(m * F * F, axis=0))
    for _ in range(2):
        for O in (*others, U[:, good] / sm):
            F -= O @ (O.T @ (m * F))
    if np.any(np.sqrt(np.sum(m * F * F, axis=0)) < 1e-6 * f0):
        raise EigenSolverError("slice solver: the Krylov space exhausted the problem")
    q = np.concatenate([U[:, good], np.linalg.qr(sm * F)[0]], axis=1)
    return q, q.T @ (sm * W)


def _second_pass(Q, H, m, a, k, b):
    """The second Gram-Schmidt pass for ``Q[:, a:k+b]`` against ``Q[:, :a]``, batched.

    One pass leaves a vector M-orthogonal to the basis to ~1e-15, but that error would
    grow from step to step. Correcting ``Q_B -> Q_B - Q_A C`` (``C = Q_A^T M Q_B``) is the
    change of basis ``Q' = Q G``, ``G = I - E`` with ``E[A, B] = C`` (``E^2 = 0``); the
    Krylov relation ``T Q[:, :k] = Q[:, :k+b] H[:k+b, :k]`` then holds with
    ``H' = (I + E) H (I - E)``, which keeps ``H`` exact rather than off by ``|C| ||T||``
    (much, for eigenvalues far from the shift).
    """
    QA, QB = Q[:, :a], Q[:, a:k + b]
    C = QA.T @ (m * QB)
    QB -= QA @ C
    Hk = H[:k + b, :k]
    Hk[:, a:k] -= Hk[:, :a] @ C[:, :k - a]  # H (I - E): columns of B below k
    Hk[:a, :] += C @ Hk[a:k + b, :]  # (I + E) H: rows of A
    return float(np.abs(C).max())


def _lanczos(pen: _Pencil, lu, y, lo, hi, need_lo, top, need_top, b, expect, seed, ws):
    """One (block) shift-invert Lanczos run around ``y``, in the pencil's order.

    Returns ``(lam, X, ok)``: the converged Ritz pairs with ``lo <= lambda <= hi``
    (``lam = y + 1 / theta``, ``X`` M-orthonormal, permuted) and whether the counts were
    met: ``need_lo`` converged in ``[lo, y)`` and, for the last slice (``top`` given),
    ``need_top`` in ``[y, top)``; otherwise some converged Ritz value above ``hi``.
    """
    n = pen.p.n
    m = pen.m[:, None]
    sm = np.sqrt(m)
    first = lo <= 0  # the first slice: nothing below it but the null space
    Z = pen.Z if first else pen.Z[:, :0]  # only the first slice reaches lambda = 0
    others = (Z,) if Z.shape[1] else ()
    room = n - pen.Z.shape[1]  # dimension of the space off the null space
    maxdim = min(-(-int(MAX_DIM * expect + 8 * b) // b) * b, room - room % b)
    if maxdim < b:
        raise EigenSolverError("slice solver: the problem is too small for a Lanczos run")
    Q, H = ws.get(maxdim + b)
    X = probe_vectors(pen.ids, b, seed)
    for O in others:
        X -= O @ (O.T @ (m * X))
    Q[:, :b] = _next_block(X, sm, others, seed)[0] / sm
    k = clean = b
    every = max(b, 8)  # Lanczos vectors between second passes (adapted)
    # A run needs about (1.7 + b/4) Lanczos vectors per eigenpair of its window.
    nextcheck = max(int((1.4 + 0.25 * b) * expect) // b * b, 2 * b)
    mv, t = pen.m, np.empty(n)  # (a work vector: fresh ones cost page faults)
    while True:
        Qk = Q[:, :k]
        exhausted = k + b > maxdim
        if b == 1:  # the common case, with as few temporaries as possible
            np.multiply(mv, Q[:, k - 1], out=t)
            w = lu.solve(t)
            for O in others:
                w -= O @ (O.T @ (mv * w))
            np.multiply(mv, w, out=t)
            n0 = float(np.sqrt(w @ t))
            C = Qk.T @ t  # classical Gram-Schmidt, once: the second pass is batched ...
            w -= Qk @ C
            np.multiply(mv, w, out=t)
            r = float(np.sqrt(w @ t))
            if r < 0.25 * n0:
                C2 = Qk.T @ t  # ... unless w lay mostly in span(Q): then at once
                w -= Qk @ C2
                C += C2
                np.multiply(mv, w, out=t)
                r = float(np.sqrt(w @ t))
            H[:k, k - 1] = C
            if r > 1e-10 * n0:
                R = np.array([[r]])
                if not exhausted:
                    np.divide(w, r, out=Q[:, k])
            else:  # a breakdown
                q, R = _next_block(w[:, None], sm, (*others, Qk), seed + k, np.array([n0]))
                if not exhausted:
                    Q[:, k:k + 1] = q / sm
        else:
            W = lu.solve(m * Q[:, k - b:k])
            for O in others:
                W -= O @ (O.T @ (m * W))
            n0 = np.sqrt(np.sum(m * W * W, axis=0))
            C = Qk.T @ (m * W)
            W -= Qk @ C
            if np.any(np.sqrt(np.sum(m * W * W, axis=0)) < 0.25 * n0):
                C2 = Qk.T @ (m * W)
                W -= Qk @ C2
                C += C2
            H[:k, k - b:k] = C
            q, R = _next_block(W, sm, (*others, Qk), seed + k, n0)
            if not exhausted:
                Q[:, k:k + b] = q / sm
        if not exhausted:
            H[k:k + b, k - b:k] = R
            if k + b - clean >= every:
                # The loss of orthogonality grows geometrically between second passes, at
                # a problem-dependent rate: keep it below ~1e-14 by adapting their interval
                # (a loss once in the basis would only grow).
                loss = _second_pass(Q, H, m, clean, k, b)
                if loss > 1e-8:  # the basis is no longer fit to go on: give up this run
                    return np.zeros(0), np.zeros((n, 0)), False
                if loss > LOSS:
                    every = max(b, every // 2)
                elif loss < 0.01 * LOSS:
                    every = min(REORTH, 2 * every)
                clean = k + b
        if k >= nextcheck or exhausted:
            Hk = H[:k, :k]
            theta, Y = np.linalg.eigh(0.5 * (Hk + Hk.T))
            lam = y + 1.0 / theta
            conv = np.linalg.norm(R @ Y[k - b:k], axis=0) <= TOL * np.abs(theta)
            win = (lam >= lo) & (lam <= hi)
            unconv = int(np.count_nonzero(win & ~conv))
            got_lo = int(np.count_nonzero(conv & (lam >= lo) & (lam < y)))
            if top is None:
                got_top, need = 0, 0
                passed = bool(np.any(conv & (lam > hi)))
            else:
                got_top = int(np.count_nonzero(conv & (lam >= y) & (lam < top)))
                need, passed = need_top, True
            if got_lo > need_lo or got_top > need:
                raise EigenSolverError("slice solver: more eigenvalues than counted")
            short = max(need_lo - got_lo, need - got_top)
            ok = unconv == 0 and passed and short == 0
            # Everything in sight converged, yet some are missing: copies of a repeated
            # eigenvalue, which a single-vector run cannot find (nor a block run more
            # copies than its block size).
            stuck = (unconv == 0 and passed and short > 0
                     and (first or bool(np.any(conv & (lam < lo)))))
            if ok or exhausted or stuck:
                sel = win & conv
                return lam[sel], Qk @ Y[:, sel], ok
            nextcheck = k + max(b, int(1.8 * max(unconv, short, 1)) // b * b)
        k += b


def _cut(lam_prev, lam, lo, hi, tol):
    """A point in ``[lo, hi]`` in the widest relative gap of the two runs' eigenvalues."""
    u = np.unique(np.concatenate([[-np.inf], lam_prev[lam_prev >= lo], lam[lam <= hi], [np.inf]]))
    meets = np.flatnonzero((u[1:] >= lo) & (u[:-1] <= hi))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = 1.0 - u[meets] / u[meets + 1]
    g = int(meets[np.argmax(np.nan_to_num(rel, nan=np.inf))])
    a, b = max(u[g], lo), min(u[g + 1], hi)  # the gap, clipped to the overlap
    return float(np.clip(0.5 * (a + b), lo + tol, hi - tol))


def _refine(p: Problem, Z, Y, prev):
    """Rayleigh-Ritz (exact ``S``, ``M``) on ``Y`` made M-orthogonal to ``Z`` and ``prev``.

    Returns ascending ``lam`` and the M-orthonormal Ritz vectors.
    """
    m = p.m[:, None]
    mY = m * Y
    if Z.shape[1]:
        C = Z.T @ mY
        Y = Y - Z @ C
        mY -= (m * Z) @ C
    if prev is not None:
        # Their overlap is at the level of the residuals (~1e-11): one pass is exact.
        Y -= prev @ (prev.T @ mY)
        mY = m * Y
    B = Y.T @ mY
    A = Y.T @ (p.S @ Y)
    lam, W = sla.eigh(0.5 * (A + A.T), 0.5 * (B + B.T))
    return lam, Y @ W


def slice_blocks(p: Problem, nev: int, Z: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Return the slices' refined eigenpairs, the vectors in one block per slice.

    :func:`solve_slices` without the concatenation (which a large basis cannot afford
    twice).

    Parameters
    ----------
    p : Problem
    nev : int
        Eigenpairs wanted (off the null space).
    Z : (n, c) array
        M-orthonormal basis of the null space (``c`` may be 0).

    Returns
    -------
    lam : (r,) float64
        Ascending, ``r >= nev``.
    blocks : list of (n, r_i) float64
        The M-orthonormal vectors of ``lam``, in order, ``sum(r_i) = r``: one block per
        slice (one block in all where the refinement reordered the eigenvalues).

    Raises
    ------
    EigenSolverError
        When a slice cannot meet its count.
    """
    c = Z.shape[1]
    target = c + int(nev)
    y = 0.5 * SLICE * p.scale
    pen = _Pencil(p, Z, y)
    N, lu, y = pen.factor(y)
    for _ in range(40):  # too many in the first slice (a near-null space, say): move down
        if N - c <= 2 * SLICE:
            break
        y *= 0.5
        N, lu, y = pen.factor(y)
    ws = _Workspace(p.n)
    lams, blocks = [], []
    done = 0  # eigenpairs kept so far (all below the last cut)

    def keep(lam, X):  # un-permute, refine against the previous slice, store
        if lam.size:
            lv, Xv = _refine(p, Z, X[pen.perm], blocks[-1] if blocks else None)
            lams.append(lv)
            blocks.append(Xv)

    prev = None  # (lam, X, hi): the previous slice's pairs above the last cut
    yprev = Nprev = None  # the previous shift and its count
    # The spectrum is >= 0; a lower bound below 0 keeps Ritz values of rounding noise out
    # (modes of stiffness 1e6 on masses 1e-8 give theta = 1/(lambda - y) near 0).
    lo = -1e-6 * y
    seed = _START_SEED
    while True:
        # The next shift, about SLICE eigenvalues up (halved while it holds too many).
        density = max(N - c, SLICE // 2) / y if y > 0 else 1.0 / p.scale
        ynext = y + SLICE / density
        top = need_top = lu_n = None
        if N + 0.6 * SLICE >= target:  # likely the last slice: count at the middle first
            tpt = 0.5 * (y + ynext)
            Nt, _, tpt = pen.factor(tpt)
            if Nt >= target and Nt - N <= SLICE:
                top, need_top, Nn = tpt, Nt - N, 2 * Nt - N
        if top is None:
            for _ in range(40):
                Nn, lu_n, ynext = pen.factor(ynext)
                if Nn - N <= 2 * SLICE:
                    break
                ynext = 0.5 * (y + ynext)
            if Nn >= target:  # this slice may be the last: count at the middle
                tpt = 0.5 * (y + ynext)
                Nt, _, tpt = pen.factor(tpt)
                if Nt >= target:
                    top, need_top = tpt, Nt - N
        margin = OVERLAP * (ynext - y)
        hi = (0.5 * (y + ynext) if top is None else top) + margin
        below = done + (0 if prev is None else int(np.count_nonzero(prev[0] < lo)))
        need_lo = N - c - below
        expect = need_lo + int((0.5 + OVERLAP) * (Nn - N)) + 1
        run_lo, run_need, run_expect, extended = lo, need_lo, expect, False
        for attempt, b in enumerate(BLOCKS):
            seed += 1
            if attempt and prev is not None and not extended:
                # Copies of a repeated eigenvalue that the previous single-vector run
                # missed above its shift show only here: on a retry, widen the window
                # down to that shift, where the count is known, and find them again.
                run_lo, run_need, extended = yprev, N - Nprev, True
                run_expect = expect + int(0.5 * (N - Nprev))
            lam, X, ok = _lanczos(pen, lu, y, run_lo, hi, run_need, top, need_top, b,
                                  run_expect, seed, ws)
            if ok:
                break
        else:
            raise EigenSolverError(f"slice solver: the slice at {y:.6g} stays incomplete")
        order = np.argsort(lam, kind="stable")
        lam, X = lam[order], X[:, order]
        if prev is not None:
            if extended:
                sel = prev[0] < yprev
            else:
                cut = _cut(prev[0], lam, lo, prev[2], 1e-9 * (ynext - y))
                if (np.count_nonzero((prev[0] >= lo) & (prev[0] <= cut))
                        != np.count_nonzero((lam >= lo) & (lam <= cut))):
                    cut = lo  # the runs disagree in the overlap: trust the counted one
                sel = prev[0] <= cut
            keep(prev[0][sel], prev[1][:, sel])
            done += int(sel.sum())
            sel = (lam >= yprev) if extended else (lam > cut)
            lam, X = lam[sel], X[:, sel]
        if top is not None:
            sel = lam < top
            keep(lam[sel], X[:, sel])
            break
        prev = (lam, X, hi)
        lo = 0.5 * (y + ynext) - margin
        yprev, Nprev = y, N
        y, N, lu = ynext, Nn, lu_n
    lam = np.concatenate(lams) if lams else np.zeros(0)
    if np.any(np.diff(lam) < 0):  # (slices are ordered; refinement moves them ~1e-14)
        order = np.argsort(lam, kind="stable")
        Y = np.concatenate(blocks, axis=1)[:, order]
        return lam[order], [Y]
    return lam, blocks


def solve_slices(p: Problem, nev: int, Z: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Smallest eigenpairs off ``span(Z)``, slice by slice (see the module docstring).

    Parameters
    ----------
    p : Problem
    nev : int
        Eigenpairs wanted (off the null space).
    Z : (n,c) array, optional
        M-orthonormal basis of the null space (the components' indicators).

    Returns
    -------
    lam : (r,) float64
        Ascending, ``r >= nev``; every eigenvalue below ``lam[-1]`` is there (inertia).
    Y : (n,r) float64
        M-orthonormal, M-orthogonal to ``Z``.

    Raises
    ------
    EigenSolverError
        When a slice cannot meet its count.
    """
    lam, blocks = slice_blocks(p, nev, np.zeros((p.n, 0)) if Z is None else Z)
    return lam, (np.concatenate(blocks, axis=1) if blocks else np.zeros((p.n, 0)))
