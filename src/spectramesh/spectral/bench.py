"""Benchmark of the canonical basis against the reference ``scipy.sparse.linalg.eigsh``.

:func:`compare` times :class:`~spectramesh.spectral.SpectralBasis` (the default solver)
and the reference -- ARPACK through ``eigsh`` in shift-invert mode, its own SuperLU factor,
machine-precision tolerance -- in the same process, both with BLAS pinned to one thread
(as the codec's workers run), and checks that they span the same eigenspaces.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
import tracemalloc

import numpy as np
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from ..geometry.laplacian import cotmatrix, massmatrix, validate_mesh
from .basis import SpectralBasis
from .solvers import probe_vectors

__all__ = ["compare", "reference_eigsh"]

#: Relative eigenvalue gap that delimits the subspace compared by :func:`compare`.
GAP = 1e-3


def reference_eigsh(V, F, k: int, *, mass: str = "voronoi") -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` smallest eigenpairs of ``-L, M`` by ``eigsh`` shift-invert (the reference).

    Shift just below 0 (``-0.01 * 4 pi / area``), ``which="LM"``, ``tol=0`` (machine
    precision), a fixed start vector, SuperLU factor made by ``eigsh``. Returns ascending
    ``evals (k,)`` and M-orthonormal ``U (n,k)``, the null space included.
    """
    V, F = validate_mesh(V, F)
    S = (-cotmatrix(V, F)).tocsc()
    M = massmatrix(V, F, mass).tocsc()
    sigma = -1e-2 * 4.0 * np.pi / float(M.diagonal().sum())
    v0 = probe_vectors(np.arange(S.shape[0]), 1)[:, 0]
    lam, U = spla.eigsh(S, k=k, M=M, sigma=sigma, which="LM", v0=v0, tol=0)
    order = np.argsort(lam)
    return lam[order], U[:, order]


def _peak_mb(fn):
    """Run ``fn``; return its result and the peak of the memory it allocated (MiB).

    Measured by :mod:`tracemalloc`, which sees numpy's arrays and Python objects but not
    the native storage of SuperLU's factors (a few MiB at 10k vertices, for both
    solvers). It slows allocation-heavy code: never run it around a timing.
    """
    gc.collect()
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    try:
        out = fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        if started:
            tracemalloc.stop()
    return out, (peak - base) / 2**20


def _max_angle(A, B, m) -> float:
    """Largest principal angle between ``span(A)`` and ``span(B)`` (M-orthonormal columns).

    The sines are the singular values of ``A - B B^T M A`` (M norm): an eigenvalue problem
    of size ``d`` that keeps angles of 1e-12 accurate (no SVD of an ``(n, d)`` matrix).
    """
    mm = m[:, None]
    E = A - B @ (B.T @ (mm * A))
    s2 = np.linalg.eigvalsh(E.T @ (mm * E))
    return float(np.arcsin(min(1.0, np.sqrt(max(float(s2.max()), 0.0)))))


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def compare(V, F, k: int, *, mass: str = "voronoi", method: str = "auto",
            reference: bool = True, reference_memory: bool = False) -> dict:
    """Time the canonical basis and the reference ``eigsh`` on one mesh; compare them.

    Parameters
    ----------
    V : (n,3) array_like of float
    F : (m,3) array_like of int
    k : int
        Eigenpairs asked for (the basis may extend ``k`` to a whole cluster).
    mass : str
        Mass matrix kind.
    method : str
        Solver of the basis under test (``"auto"``: the default).
    reference : bool
        Run the reference too (else only the basis is timed).
    reference_memory : bool
        Also measure the reference's peak memory, in a second (untimed) run.

    Returns
    -------
    dict
        ``n``, ``k``, ``k_basis`` (columns of the basis), ``method``, ``fast_s`` (seconds
        for :class:`SpectralBasis`: Laplacian, solve, canonicalisation), ``reference_s``
        (Laplacian and ``eigsh``), ``ratio`` (``reference_s / fast_s``), ``angle_dim`` (the
        dimension compared: the largest ``d <= k - 1`` with a relative eigenvalue gap of
        at least :data:`GAP` after it), ``max_angle`` (largest principal angle, radians,
        between the two ``d``-dimensional spans in the M inner product),
        ``max_eval_rel_err`` (over the first ``d`` positive eigenvalues), ``fast_peak_mb``
        and ``reference_peak_mb`` (peak memory allocated, by :mod:`tracemalloc` in runs
        of their own, untimed: numpy arrays and Python objects, not SuperLU's native
        factor storage; the reference's is None unless ``reference_memory``),
        ``threads`` (1). Timed runs are never traced (tracing slows allocation).
    """
    V, F = validate_mesh(V, F)
    out = {"n": int(V.shape[0]), "k": int(k), "method": method, "threads": 1}

    def fast():
        return SpectralBasis(V, F, k, mass=mass, method=method)

    def ref():
        return reference_eigsh(V, F, k, mass=mass)

    with threadpool_limits(limits=1):
        basis, out["fast_s"] = _timed(fast)
        out["k_basis"] = basis.k
        out["fast_peak_mb"] = _peak_mb(fast)[1]
        if not reference:
            return out
        (lam, U), out["reference_s"] = _timed(ref)
        out["reference_peak_mb"] = _peak_mb(ref)[1] if reference_memory else None
    out["ratio"] = out["reference_s"] / out["fast_s"]
    rel_gap = np.diff(lam) / np.maximum(lam[1:], np.finfo(float).tiny)
    gaps = np.flatnonzero(rel_gap >= GAP) + 1  # d such that lam[d] - lam[d-1] is a gap
    d = int(gaps[-1]) if gaps.size else 0
    out["angle_dim"] = d
    if d:
        out["max_angle"] = _max_angle(basis.U[:, :d], U[:, :d], basis.mass)
        c = basis.n_components
        ref_l, got = lam[c:d], basis.evals[c:d]
        out["max_eval_rel_err"] = float(np.max(np.abs(got - ref_l) / ref_l)) if ref_l.size else 0.0
    else:
        out["max_angle"] = out["max_eval_rel_err"] = float("nan")
    return out


def _main() -> None:  # pragma: no cover - manual use: python -m spectramesh.spectral.bench
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("npz", help="a .npz with vertices (frames,n,3) and faces (m,3)")
    ap.add_argument("k", type=int, nargs="+")
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--reference-memory", action="store_true")
    a = ap.parse_args()
    d = np.load(a.npz)
    V = np.asarray(d["vertices"][a.frame], dtype=np.float64)
    F = np.asarray(d["faces"], dtype=np.int64)
    for k in a.k:
        print(json.dumps(compare(V, F, k, reference=not a.no_reference,
                                 reference_memory=a.reference_memory)), flush=True)


if __name__ == "__main__":  # pragma: no cover
    _main()

