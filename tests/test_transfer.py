"""Deformation transfer (spectramesh.transfer) and the per-triangle pieces it uses."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from conftest import shared_file
from spectramesh.errors import InputError
from spectramesh.geometry.cholesky import SPDSolver
from spectramesh.geometry.gradients import deformation_gradients, grad, triangle_frames
from spectramesh.geometry.rigid import align_frames, rigid_alignment
from spectramesh.samples.synthetic import bend_animation, bumpy_sphere, icosphere
from spectramesh.transfer import DeformationTransfer, deformation_transfer, reimpose_low_frequencies


def _basis(V, F, k):
    """A small M-orthonormal manifold-harmonic basis (dense), built here for the tests."""
    G, area = grad(V, F)
    L = (G.T @ sp.diags(np.repeat(area, 3)) @ G).toarray()
    mass = np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=len(V))
    _, U = scipy.linalg.eigh(L, np.diag(mass), subset_by_index=[0, k - 1])
    return U, sp.diags(mass).tocsr()


def _project(U, M, X):
    """Coefficients ``(f, k, 3)`` and low-frequency shapes ``(f, n, 3)`` of ``X``."""
    X = np.asarray(X).reshape(-1, *np.shape(X)[-2:])
    C = np.einsum("vk,fvc->fkc", U, np.stack([M @ x for x in X]))
    return C, np.einsum("vk,fkc->fvc", U, C)


@pytest.fixture(scope="module")
def setup():
    V, F = bumpy_sphere(3, amplitude=0.12)
    U, M = _basis(V, F, 30)
    X = bend_animation(V, F, frames=6, amount=0.9).vertices
    R, t = rigid_alignment(X, X[0])
    X = align_frames(X, R, t)
    return V, F, U, M, X


def _kg(A, B):
    return 100 * np.linalg.norm(A - B) / np.linalg.norm(A - A.mean(axis=-2, keepdims=True))


def test_identity_gives_target_back(setup):
    V, F, U, M, _ = setup
    S0 = _project(U, M, V)[1][0]
    dt = DeformationTransfer(V, F, S0)
    np.testing.assert_allclose(dt.transfer(S0), V, atol=1e-8)
    assert dt.backend in ("cholespy", "splu")


def test_rigid_motion_of_source_moves_target(setup):
    V, F, U, M, _ = setup
    S0 = _project(U, M, V)[1][0]                  # same mass-centroid as V (constant in U)
    R = Rotation.from_euler("xyz", [0.4, -1.1, 2.0]).as_matrix()
    c = np.array([3.0, -1.0, 0.5])
    out = deformation_transfer(S0, S0 @ R.T + c, V, F)
    np.testing.assert_allclose(out, V @ R.T + c, atol=1e-8)


def test_translation_null_space():
    V, F = bumpy_sphere(2)
    S0 = icosphere(2)[0]
    dt = DeformationTransfer(V, F, S0)
    P = S0 * 1.2 + np.sin(2 * S0) * 0.1
    a, b = dt.transfer(P), dt.transfer(P + [10.0, 0, -4])
    np.testing.assert_allclose(b - a, np.broadcast_to([10.0, 0, -4], a.shape), atol=1e-10)
    # The result's area-weighted centroid moves from K's as P's moves from S0's.
    _, area = grad(V, F)
    m = np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=len(V))
    c = lambda X: m @ X / m.sum()
    np.testing.assert_allclose(c(a), c(V) + c(P) - c(S0), atol=1e-12)


def test_two_components_and_unreferenced_vertex():
    V1, F1 = bumpy_sphere(2)
    V = np.concatenate([V1, V1 + [5.0, 0, 0], [[0.0, 9.0, 0.0]]])   # last: on no triangle
    F = np.concatenate([F1, F1 + len(V1)])
    S0 = V * 0.9
    dt = DeformationTransfer(V, F, S0)
    assert dt.n_components == 3
    np.testing.assert_allclose(dt.transfer(S0), V, atol=1e-10)
    shift = np.zeros_like(V)
    shift[len(V1):] = [0.0, 2.0, 0.0]              # move the second sphere and the lone vertex
    out = dt.transfer(S0 + shift)
    np.testing.assert_allclose(out, V + shift, atol=1e-10)


def test_batch_equals_per_frame(setup):
    V, F, U, M, X = setup
    _, P = _project(U, M, X)
    S0 = _project(U, M, V)[1][0]
    dt = DeformationTransfer(V, F, S0, chunk=4)    # several chunks
    batch = dt.transfer(P)
    single = np.stack([dt.transfer(p) for p in P])
    np.testing.assert_allclose(batch, single, atol=1e-12)


def test_fast_path_equals_reference_formulation(setup):
    V, F, U, M, X = setup
    S0 = _project(U, M, V)[1][0]
    P = _project(U, M, X[3])[1][0]
    out = DeformationTransfer(V, F, S0).transfer(P)
    # Reference: explicit gradients Q_t, least squares over the target (dense).
    G, area = grad(V, F)
    W = sp.diags(np.repeat(area, 3))
    Q = deformation_gradients(S0, P, F)
    Pt = (G @ V).reshape(-1, 3, 3)
    q = np.matmul(Pt, np.swapaxes(Q, -1, -2)).reshape(-1, 3)
    L = (G.T @ W @ G).toarray()
    x = np.linalg.lstsq(L, G.T @ (W @ q), rcond=None)[0]
    m = np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=len(V))
    x += (m @ (P - x) + m @ (V - S0)) / m.sum()
    np.testing.assert_allclose(out, x, atol=1e-9)


def test_transfer_restores_details(setup):
    V, F, U, M, X = setup
    S0 = _project(U, M, V)[1][0]
    C, P = _project(U, M, X)
    dt = DeformationTransfer(V, F, S0)
    plain = dt.transfer(P)
    both = dt.transfer(P, reimpose=(U, M, C))
    lf, e_plain, e_both = _kg(X, P), _kg(X, plain), _kg(X, both)
    assert e_plain < 0.5 * lf and e_both < 0.5 * lf
    # Re-imposing puts back exactly the transmitted coefficients.
    np.testing.assert_allclose(np.einsum("vk,fvc->fkc", U, np.stack([M @ b for b in both])),
                               C, atol=1e-9)


def test_reimpose_low_frequencies(setup):
    V, F, U, M, X = setup
    C, _ = _project(U, M, X)
    Y = X + np.random.default_rng(0).normal(size=X.shape) * 0.01
    out = reimpose_low_frequencies(Y, U, M, C)
    Cout, _ = _project(U, M, out)
    np.testing.assert_allclose(Cout, C, atol=1e-10)
    # The part outside the basis is kept.
    _, lowY = _project(U, M, Y)
    _, lowO = _project(U, M, out)
    np.testing.assert_allclose(out - lowO, Y - lowY, atol=1e-10)
    np.testing.assert_allclose(reimpose_low_frequencies(Y[0], U, M, C[0]), out[0], atol=1e-12)
    with pytest.raises(InputError):
        reimpose_low_frequencies(Y, U, M, C[:2])


def test_zero_area_triangles_stay_finite():
    V, F = bumpy_sphere(2)
    K = V.copy()
    a, b, c = F[0]
    K[c] = 0.5 * (K[a] + K[b])                     # target triangle 0 collinear: zero area
    S0 = V * 0.95
    S0[F[5, 1]] = S0[F[5, 0]]                      # source triangle 5 has two equal corners
    dt = DeformationTransfer(K, F, S0)
    P = S0 @ Rotation.from_euler("z", 0.3).as_matrix().T
    out = dt.transfer(P)
    assert np.all(np.isfinite(out))
    assert np.all(np.isfinite(dt.transfer(S0)))
    np.testing.assert_allclose(dt.transfer(S0), K, atol=1e-6)
    Q = deformation_gradients(S0, P, F)
    assert np.all(np.isfinite(Q))
    assert np.all(np.isfinite(triangle_frames(S0, F)))


def test_deformation_gradients_recover_affine_maps():
    V, F = bumpy_sphere(1)
    A = np.array([[1.2, 0.1, 0.0], [0.0, 0.9, 0.3], [0.2, 0.0, 1.1]])
    R = Rotation.from_euler("xyz", [0.3, 0.2, 0.1]).as_matrix()
    Q = deformation_gradients(V, V @ R.T + 2.0, F)
    np.testing.assert_allclose(Q, np.broadcast_to(R, Q.shape), atol=1e-10)
    # A general affine map is recovered on the tangent directions.
    Qa = deformation_gradients(V, V @ A.T, F)
    E = triangle_frames(V, F)[..., :2]
    np.testing.assert_allclose(np.matmul(Qa, E), np.matmul(A, E), atol=1e-10)
    np.testing.assert_allclose(deformation_gradients(V, V, F), np.broadcast_to(np.eye(3), Q.shape),
                               atol=1e-12)


def test_grad_operator_properties():
    V, F = bumpy_sphere(2)
    G, area = grad(V, F)
    assert G.shape == (3 * len(F), len(V))
    np.testing.assert_allclose(G @ np.ones(len(V)), 0, atol=1e-10)     # constants
    P = (G @ V).reshape(-1, 3, 3)                                    # tangent projectors
    np.testing.assert_allclose(np.matmul(P, P), P, atol=1e-10)
    np.testing.assert_allclose(np.trace(P, axis1=1, axis2=2), 2, atol=1e-10)
    assert np.all(area > 0)


def test_spd_solver_many_rhs():
    rng = np.random.default_rng(0)
    A = sp.random(40, 40, density=0.1, random_state=0)
    A = (A @ A.T + sp.eye(40)).tocsr()
    B = rng.normal(size=(40, 7))
    np.testing.assert_allclose(A @ SPDSolver(A).solve(B), B, atol=1e-10)


def test_bad_input():
    V, F = bumpy_sphere(1)
    with pytest.raises(InputError):
        DeformationTransfer(V, F, V[:-1])
    dt = DeformationTransfer(V, F, V)
    with pytest.raises(InputError):
        dt.transfer(np.full_like(V, np.nan))
    with pytest.raises(InputError):
        DeformationTransfer(V, F + len(V), V)


@pytest.mark.data
def test_horse_transfer_beats_low_frequencies():
    import scipy.sparse.linalg as spla
    from threadpoolctl import threadpool_limits

    from spectramesh.cluster import kmedoids

    d = np.load(shared_file("horse_gallop/horse_gallop.npz"))
    X = d["vertices"].astype(np.float64)
    F = d["faces"].astype(np.int64)
    R, t = rigid_alignment(X, X[0])
    X = align_frames(X, R, t)
    cl = kmedoids(X, 2)
    K = X[cl.medoids[0]]
    frames = X[cl.members[0][cl.members[0] != cl.medoids[0]][:8]]
    G, area = grad(K, F)
    L = (G.T @ sp.diags(np.repeat(area, 3)) @ G).tocsc()
    mass = np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=len(K))
    M = sp.diags(mass).tocsc()
    v0 = np.random.default_rng(0).standard_normal(len(K))
    with threadpool_limits(1):                      # two threads are slower under load
        _, U = spla.eigsh(L, k=200, M=M, sigma=-1e-6, v0=v0)
    C, P = _project(U, M, frames)
    S0 = _project(U, M, K)[1][0]
    dt = DeformationTransfer(K, F, S0)
    np.testing.assert_allclose(dt.transfer(S0), K, atol=1e-7)
    plain = dt.transfer(P)
    both = dt.transfer(P, reimpose=(U, M, C))
    assert np.all(np.isfinite(plain)) and np.all(np.isfinite(both))
    lf = _kg(frames, P)
    assert _kg(frames, plain) < 0.7 * lf and _kg(frames, both) < 0.7 * lf
