"""The canonical manifold-harmonic basis: accuracy, canonicity, degenerate input."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from conftest import shared_file
from spectramesh.errors import UsageError
from spectramesh.geometry import cotmatrix, massmatrix
from spectramesh.samples import synthetic
from spectramesh.spectral import SpectralBasis, manifold_harmonics, probe_vectors, slicing, solvers
from spectramesh.spectral import basis as basis_mod
from spectramesh.spectral.bench import compare, reference_eigsh

TOL_U = 1e-6  # column-by-column agreement of two canonical bases
METHODS = ("dense", "arpack", "bands", "slices")


@pytest.fixture
def small_bands(monkeypatch):
    """Make the band and slice solvers use several small bands / slices on small meshes."""
    monkeypatch.setattr(solvers, "BAND", 16)
    monkeypatch.setattr(slicing, "SLICE", 16)


def _perturbed(V, rel=1e-12, seed=7):
    rng = np.random.default_rng(seed)
    return V * (1.0 + rel * rng.uniform(-1.0, 1.0, V.shape))


def _test_function(V):
    x, y, z = V.T
    return np.c_[np.sin(2 * x) + y * z, np.cos(3 * y) * x, z**2 - x * y]


def _diag(V):
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def _two_spheres():
    V1, F1 = synthetic.bumpy_sphere(1, seed=1)
    V2, F2 = synthetic.icosphere(1)
    V = np.vstack([V1, 0.5 * V2 + 3.0])
    return V, np.vstack([F1, F2 + len(V1)])


def _messy_mesh():
    """Open sheet + zero-area and coincident triangles + unreferenced vertex + 2nd part."""
    V, F = synthetic.grid(12, 9)
    rng = np.random.default_rng(3)
    V[:, 2] = 0.05 * rng.normal(size=len(V))
    n = len(V)
    W, G = synthetic.icosphere(1)
    V = np.vstack([V, 0.5 * (V[0] + V[1]), V[5], [[7.0, 7, 7]], 0.2 * W + [3.0, 0, 0]])
    F = np.vstack([F,
                   [[0, 1, n]],  # collinear: zero area
                   [[4, 5, n + 1]],  # vertex n+1 coincides with vertex 5
                   [[2, 3, 14]], [[2, 3, 14]],  # edge (2, 3) is now non-manifold
                   G + n + 3])  # vertex n+2 is unreferenced
    return V, F, n + 2


# --------------------------------------------------------------------------- accuracy


def test_matches_dense_reference():
    V, F = synthetic.bumpy_sphere(1, seed=2)
    S = -cotmatrix(V, F).toarray()
    M = massmatrix(V, F).toarray()
    ref_l, ref_U = sla.eigh(S, M)
    lam, U = manifold_harmonics(V, F, 20)
    k = U.shape[1]
    assert k >= 20
    assert np.allclose(lam, ref_l[:k], rtol=1e-9, atol=1e-12)
    assert np.allclose(U.T @ M @ U, np.eye(k), atol=1e-12)
    # Same subspace: principal angles of the M^(1/2)-scaled spans.
    r = np.sqrt(np.diag(M))[:, None]
    angles = sla.subspace_angles(r * U, r * ref_U[:, :k])
    assert angles.max() < 1e-8


@pytest.mark.parametrize("method", METHODS)
def test_orthonormal_and_residuals(method, small_bands):
    V, F = synthetic.bumpy_sphere(3)
    b = SpectralBasis(V, F, 60, method=method)
    S, M = -cotmatrix(V, F), b.M
    assert b.k >= 60 and b.U.shape == (len(V), b.k)
    assert np.abs(b.U.T @ M @ b.U - np.eye(b.k)).max() < 1e-11
    R = S @ b.U - (M @ b.U) * b.evals
    size = np.diff(b.clusters)
    for s, e in zip(b.clusters[:-1], b.clusters[1:], strict=True):
        width = b.evals[e - 1] - b.evals[s]
        bound = 1e-9 * max(b.evals[e - 1], 1.0) + width
        assert np.abs(R[:, s:e]).max() <= bound * np.abs(M @ b.U[:, s:e]).max() * 4
    assert np.all(np.diff(b.evals) >= 0) and b.evals[0] == 0.0
    assert size.sum() == b.k


def test_solvers_give_the_same_canonical_basis(small_bands):
    V, F = synthetic.bumpy_sphere(3, seed=5)
    bases = [SpectralBasis(V, F, 70, method=m) for m in METHODS]
    for b in bases[1:]:
        assert b.k == bases[0].k
        assert np.abs(b.U - bases[0].U).max() < 1e-8


# --------------------------------------------------------------------------- canonicity


@pytest.mark.parametrize("mesh", ["icosphere", "torus"])
def test_repeated_eigenvalues_are_canonical(mesh, small_bands):
    V, F = synthetic.icosphere(3) if mesh == "icosphere" else synthetic.torus()
    bases = [SpectralBasis(V, F, 50, method=m) for m in METHODS]
    b = bases[0]
    size = np.diff(b.clusters)
    assert size.max() >= (3 if mesh == "icosphere" else 2)  # exact multiplicities found
    for s, e in zip(b.clusters[1:-1], b.clusters[2:], strict=True):
        assert b.evals[e - 1] - b.evals[s] <= 1e-4 * b.evals[e - 1]
    for other in bases[1:]:
        assert other.k == b.k
        assert np.abs(other.U - b.U).max() < TOL_U


@pytest.mark.parametrize("mesh", ["bumpy", "icosphere", "torus", "sheet", "components"])
def test_perturbed_keyframe_gives_the_same_basis(mesh):
    V, F = {"bumpy": lambda: synthetic.bumpy_sphere(3), "icosphere": lambda: synthetic.icosphere(3),
            "torus": synthetic.torus, "sheet": lambda: synthetic.grid(20, 15),
            "components": _two_spheres}[mesh]()
    for method in ("auto", "arpack", "slices"):
        a = SpectralBasis(V, F, 60, method=method)
        b = SpectralBasis(_perturbed(V), F, 60, method=method)
        assert a.k == b.k
        assert np.abs(a.U - b.U).max() < TOL_U
        X = _test_function(V)
        assert np.abs(a.lowpass(X) - b.lowpass(X)).max() < 1e-6 * _diag(V)
        assert np.abs(a.project(X) - b.project(X)).max() < 1e-6 * _diag(V)


@pytest.mark.parametrize("method", ["bands", "slices"])
def test_perturbed_keyframe_larger_mesh(method, small_bands):
    V, F = synthetic.bumpy_sphere(4, seed=11)  # 2562 vertices
    a = SpectralBasis(V, F, 100, method=method)
    b = SpectralBasis(_perturbed(V), F, 100, method=method)
    assert a.k == b.k and np.abs(a.U - b.U).max() < TOL_U
    X = _test_function(V)
    assert np.abs(a.lowpass(X) - b.lowpass(X)).max() < 1e-6 * _diag(V)


def test_rigid_motion_and_face_order_do_not_change_the_basis():
    V, F = synthetic.bumpy_sphere(3, seed=4)
    a = SpectralBasis(V, F, 50)
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
    rng = np.random.default_rng(0)
    Fp = np.roll(F[rng.permutation(len(F))], 2, axis=1)
    b = SpectralBasis(V @ R.T + [1.5, -2.0, 0.25], Fp, 50)
    assert a.k == b.k and np.abs(a.U - b.U).max() < TOL_U
    s = 3.7
    c = SpectralBasis(s * V, F, 50)
    assert np.allclose(c.evals, a.evals / s**2, rtol=1e-9, atol=1e-12)
    assert np.abs(s * c.U - a.U).max() < TOL_U


def test_canonical_orientation_rule():
    V, F = synthetic.icosphere(3)
    b = SpectralBasis(V, F, 40)
    ids = np.arange(len(V))
    for s, e in zip(b.clusters[1:-1], b.clusters[2:], strict=True):
        B = b.U[:, s:e].T @ (b.mass[:, None] * probe_vectors(ids, e - s))
        assert np.allclose(B, B.T, atol=1e-10)  # Procrustes: symmetric ...
        assert np.linalg.eigvalsh(B).min() > 0  # ... positive definite
    assert b.margin > 1e-4


@pytest.mark.parametrize("method", ["arpack", "slices"])
@pytest.mark.parametrize("threads", [1, 2])
def test_bit_identical_across_thread_limits(threads, method):
    V, F = synthetic.bumpy_sphere(3, seed=9)
    ref = SpectralBasis(V, F, 40, method=method).U
    with threadpool_limits(limits=threads):
        U = SpectralBasis(V, F, 40, method=method).U
    assert np.array_equal(U, ref)


_SCRIPT = """
import hashlib, numpy as np
from spectramesh.samples import synthetic
from spectramesh.spectral import SpectralBasis
V, F = synthetic.bumpy_sphere(3, seed=9)
for method in ("arpack", "bands", "slices"):
    U = SpectralBasis(V, F, 100, method=method).U
    print(hashlib.sha256(np.ascontiguousarray(U).tobytes()).hexdigest())
"""


def test_bit_identical_across_thread_environments():
    out = []
    for n in ("1", "2"):
        env = dict(os.environ, OMP_NUM_THREADS=n, OPENBLAS_NUM_THREADS=n, MKL_NUM_THREADS=n)
        r = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                           text=True, timeout=120, check=True)
        out.append(r.stdout.split())
    assert out[0] == out[1] and len(out[0]) == 3
    V, F = synthetic.bumpy_sphere(3, seed=9)
    U = SpectralBasis(V, F, 100, method="arpack").U
    assert hashlib.sha256(np.ascontiguousarray(U).tobytes()).hexdigest() == out[0][0]


def test_missing_eigenpair_is_repaired(monkeypatch):
    V, F = synthetic.icosphere(3)
    ref = SpectralBasis(V, F, 40, method="dense")
    real = solvers.SOLVERS["arpack"]

    def lossy(p, nev, *args, **kw):  # drops a copy of a triple eigenvalue, as Lanczos can
        lam, Y = real(p, nev, *args, **kw)
        order = np.argsort(lam)
        return lam[order[np.r_[0:2, 3:nev]]], Y[:, order[np.r_[0:2, 3:nev]]]

    monkeypatch.setitem(basis_mod.SOLVERS, "arpack", lossy)
    b = SpectralBasis(V, F, 40, method="arpack")
    assert b.k == ref.k and np.abs(b.U - ref.U).max() < TOL_U


# --------------------------------------------------------------------------- slices


def test_slices_span_the_reference_subspace():
    """Principal angles against eigsh where the spectrum has a gap (the benchmark's check)."""
    V, F = synthetic.bumpy_sphere(4, seed=3)  # 2562 vertices: three slices at k = 150
    r = compare(V, F, 150)
    assert r["k_basis"] >= 150 and r["angle_dim"] >= 120
    assert r["max_angle"] < 1e-8 and r["max_eval_rel_err"] < 1e-10
    assert r["fast_s"] > 0 and r["reference_s"] > 0 and r["ratio"] > 0
    lam, U = reference_eigsh(V, F, 20)
    assert lam.shape == (20,) and U.shape == (len(V), 20) and abs(lam[0]) < 1e-8


@pytest.mark.parametrize("mesh", ["icosphere", "components"])
def test_slices_are_complete(mesh, small_bands):
    """Every eigenvalue below the last one returned, repeated ones included (inertia)."""
    V, F = synthetic.icosphere(3) if mesh == "icosphere" else _two_spheres()
    b = SpectralBasis(V, F, 120 if mesh == "icosphere" else 30, method="slices")
    S, M = -cotmatrix(V, F).toarray(), massmatrix(V, F).toarray()
    ref = sla.eigh(S, M, eigvals_only=True)
    assert np.allclose(b.evals, ref[:b.k], rtol=1e-9, atol=1e-10)
    assert b.n_components == (1 if mesh == "icosphere" else 2)


def test_slice_retry_and_fallback(monkeypatch, small_bands):
    V, F = synthetic.bumpy_sphere(3, seed=6)
    ref = SpectralBasis(V, F, 60, method="slices")
    real = slicing._lanczos
    calls = []

    def first_fails(*args):  # a single-vector run that falls short, as on symmetric meshes
        lam, X, ok = real(*args)
        calls.append(args[8])
        return lam, X, ok and (len(calls) > 1 or args[8] > 1)

    monkeypatch.setattr(slicing, "_lanczos", first_fails)
    b = SpectralBasis(V, F, 60, method="slices")
    assert calls[:2] == [1, 4] and b.k == ref.k and np.abs(b.U - ref.U).max() < TOL_U

    def failing(*args):
        raise solvers.EigenSolverError("no")

    monkeypatch.setattr(slicing, "_lanczos", failing)
    with pytest.raises(solvers.EigenSolverError):
        SpectralBasis(V, F, 60, method="slices")
    c = SpectralBasis(V, F, 60)  # "auto" falls back to ARPACK: the same canonical basis
    assert c.k == ref.k and np.abs(c.U - ref.U).max() < TOL_U


def test_slices_whole_clusters():
    V, F = synthetic.icosphere(3)
    b = SpectralBasis(V, F, 5, method="slices")
    assert b.k == 9 and b.k_requested == 5  # 1 + 3 + 5: the cluster of degree 2


# --------------------------------------------------------------------------- structure


def test_components_give_exact_indicators():
    V, F = _two_spheres()
    b = SpectralBasis(V, F, 12)
    n1 = 42
    assert b.n_components == 2 and np.all(b.evals[:2] == 0) and b.evals[2] > 0
    area1, area2 = b.mass[:n1].sum(), b.mass[n1:].sum()
    assert np.allclose(b.U[:n1, 0], 1 / np.sqrt(area1)) and np.all(b.U[n1:, 0] == 0)
    assert np.allclose(b.U[n1:, 1], 1 / np.sqrt(area2)) and np.all(b.U[:n1, 1] == 0)
    X = np.zeros((len(V), 3))
    X[:n1] = [1.0, 2.0, 3.0]
    X[n1:] = [-4.0, 0.5, 2.0]  # a translation per part is in the span
    assert np.allclose(b.lowpass(X), X)
    assert SpectralBasis(V, F, 1).k == 2  # the null space is one cluster


def test_messy_mesh_is_handled_in_bounded_time():
    V, F, unref = _messy_mesh()
    for method in METHODS:
        t = time.perf_counter()
        b = SpectralBasis(V, F, 30, method=method)
        assert time.perf_counter() - t < 20.0
        assert np.all(np.isfinite(b.U)) and np.all(np.isfinite(b.evals))
        assert b.n_components == 2
        assert not b.active[unref] and np.all(b.U[unref] == 0)
        assert np.abs(b.U.T @ b.M @ b.U - np.eye(b.k)).max() < 1e-9
    a = SpectralBasis(V, F, 30)
    c = SpectralBasis(_perturbed(V), F, 30)
    assert a.k == c.k and np.abs(a.U - c.U).max() < TOL_U


def test_k_is_clamped_extended_and_validated():
    V, F = synthetic.icosphere(0)
    with pytest.warns(UserWarning, match="exceeds"):
        lam, U = manifold_harmonics(V, F, 50)
    assert U.shape == (12, 12)
    V, F = synthetic.icosphere(2)
    assert SpectralBasis(V, F, 2).k == 4  # 1 + the triple of degree 1
    b = SpectralBasis(V, F, 5)
    assert b.k == 9 and b.k_requested == 5  # + the quintuple of degree 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert manifold_harmonics(V, F, 9)[1].shape[1] == 9
    for bad in (0, -3, 2.5, True):
        with pytest.raises(UsageError):
            SpectralBasis(V, F, bad)
    with pytest.raises(UsageError):
        SpectralBasis(V, F, 5, method="lobpcg")
    with pytest.raises(UsageError):
        SpectralBasis(V, F, 5, colour="red")


def test_project_and_reconstruct():
    V, F = synthetic.bumpy_sphere(2)
    b = SpectralBasis(V, F, 30)
    X = _test_function(V)
    Xs = np.stack([X, 2 * X, V])
    C = b.project(X)
    assert C.shape == (b.k, 3)
    Cs = b.project(Xs)
    assert Cs.shape == (3, b.k, 3) and np.allclose(Cs[0], C) and np.allclose(Cs[2], b.project(V))
    assert np.allclose(b.reconstruct(Cs)[1], b.reconstruct(2 * C))
    assert np.allclose(b.project(b.U), np.eye(b.k), atol=1e-12)
    Y = b.U @ np.random.default_rng(0).normal(size=(b.k, 3))
    assert np.allclose(b.lowpass(Y), Y)
    coarse = SpectralBasis(V, F, 5)
    assert np.linalg.norm(b.lowpass(X) - X) < np.linalg.norm(coarse.lowpass(X) - X)
    with pytest.raises(UsageError):
        b.project(X[:-1])
    with pytest.raises(UsageError):
        b.reconstruct(C[:-1])


@pytest.mark.data
def test_real_keyframe_perturbed():
    d = np.load(shared_file("cesium_man/cesium_man_welded.npz"))
    V, F = d["vertices"][0].astype(np.float64), d["faces"].astype(np.int64)
    a = SpectralBasis(V, F, 100)
    b = SpectralBasis(_perturbed(V), F, 100)
    assert a.k == b.k and np.abs(a.U - b.U).max() < TOL_U
    X = d["vertices"][len(d["vertices"]) // 2].astype(np.float64)
    assert np.abs(a.lowpass(X) - b.lowpass(X)).max() < 1e-6 * _diag(V)
