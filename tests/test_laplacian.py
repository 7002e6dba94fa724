"""Cotangent Laplacian and mass matrix: properties, a loop reference, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from spectramesh.errors import FaceIndexError, InputError, NonFiniteError
from spectramesh.geometry import cotmatrix, massmatrix, vertex_areas
from spectramesh.geometry.gradients import cross, doublearea, doublearea_normals
from spectramesh.samples import synthetic


def _noisy_sphere(s=2, seed=0):
    V, F = synthetic.icosphere(s)
    rng = np.random.default_rng(seed)
    return V + 0.03 * rng.normal(size=V.shape), F


def _reference_cotmatrix(V, F):
    """Triangle by triangle, from the angles: the textbook formula."""
    n = len(V)
    L = np.zeros((n, n))
    for tri in F:
        for c in range(3):
            i, j, k = tri[c], tri[(c + 1) % 3], tri[(c + 2) % 3]
            a, b = V[j] - V[i], V[k] - V[i]
            angle = np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)
            w = 0.5 / np.tan(angle)
            L[j, k] += w
            L[k, j] += w
            L[j, j] -= w
            L[k, k] -= w
    return L


def _triangle_areas(V, F):
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(P1 - P0, P2 - P0), axis=1)


MESHES = {
    "sphere": _noisy_sphere(),
    "sheet": synthetic.grid(7, 5),
    "torus": synthetic.torus(10, 6),
}


@pytest.mark.parametrize("name", list(MESHES))
def test_cotmatrix_properties(name):
    V, F = MESHES[name]
    L = cotmatrix(V, F)
    assert isinstance(L, sp.csr_matrix) and L.shape == (len(V), len(V))
    assert L.has_sorted_indices
    scale = abs(L).max()
    assert np.abs(L @ np.ones(len(V))).max() < 1e-12 * scale
    assert (L != L.T).nnz == 0  # exactly symmetric
    ev = np.linalg.eigvalsh(L.toarray())
    assert ev.max() < 1e-12 * scale  # negative semi-definite


def test_cotmatrix_matches_angle_reference():
    V, F = _noisy_sphere(1, seed=3)
    assert np.allclose(cotmatrix(V, F).toarray(), _reference_cotmatrix(V, F), atol=1e-12)
    V, F = synthetic.grid(4, 3)
    assert np.allclose(cotmatrix(V, F).toarray(), _reference_cotmatrix(V, F), atol=1e-12)


def test_dirichlet_energy_of_linear_function_is_exact():
    # P1 elements reproduce linear functions: -f^T L f = area * |grad f|^2, and L f = 0
    # at interior vertices of a flat mesh.
    V, F = synthetic.grid(9, 6)
    rng = np.random.default_rng(1)
    V[:, :2] += 0.02 * rng.normal(size=(len(V), 2))  # irregular, still flat
    g = np.array([0.3, -1.7, 0.0])
    f = V @ g
    L = cotmatrix(V, F)
    assert np.isclose(-f @ L @ f, _triangle_areas(V, F).sum() * g @ g, rtol=1e-12)
    interior = np.ones(len(V), bool)
    interior[np.unique(np.r_[np.arange(9), np.arange(9) + 45, np.arange(0, 54, 9),
                             np.arange(8, 54, 9)])] = False
    assert np.abs((L @ f)[interior]).max() < 1e-12


@pytest.mark.parametrize("s", [1e8, 1e-8, 3.7])
def test_scale_behaviour(s):
    V, F = _noisy_sphere()
    L, M = cotmatrix(V, F), massmatrix(V, F)
    assert abs(cotmatrix(s * V, F) - L).max() < 1e-12 * abs(L).max()
    Ms = massmatrix(s * V + 5.0 * s, F)  # translated too
    assert np.allclose(Ms.diagonal(), s**2 * M.diagonal(), rtol=1e-12)


@pytest.mark.parametrize("kind", ["voronoi", "barycentric"])
def test_mass_sums_to_area(kind):
    for V, F in MESHES.values():
        M = massmatrix(V, F, kind)
        assert isinstance(M, sp.csr_matrix)
        assert (M - sp.diags(M.diagonal())).nnz == 0
        assert np.isclose(M.diagonal().sum(), _triangle_areas(V, F).sum(), rtol=1e-12)
        assert np.all(M.diagonal() > 0)


def test_mass_obtuse_and_acute_triangles():
    V = np.array([[0.0, 0, 0], [4, 0, 0], [2, 0.5, 0]])  # obtuse at vertex 2
    F = np.array([[0, 1, 2]])
    a = vertex_areas(V, F, "voronoi")
    assert np.allclose(a, [0.25, 0.25, 0.5])  # area 1: A/4, A/4, A/2
    assert np.allclose(vertex_areas(V, F, "barycentric"), 1 / 3)
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])  # equilateral
    assert np.allclose(vertex_areas(V, F, "voronoi"), np.sqrt(3) / 12)
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]])  # right angle at 0
    # The circumcentre is the hypotenuse's midpoint (1, 0.5): a 1 x 0.5 rectangle at
    # vertex 0, two triangles of area 0.25 at the others.
    assert np.allclose(vertex_areas(V, F, "voronoi"), [0.5, 0.25, 0.25])


def test_degenerate_input_stays_finite_and_semidefinite():
    V, F = synthetic.grid(4, 4)
    V = np.vstack([V, [[0.5, 0.0, 0.0], [9.0, 9.0, 9.0], [0.0, 0.0, 0.0]]])
    n = len(V)
    F = np.vstack([
        F,
        [[0, 1, n - 3]],  # collinear: zero area
        [[0, n - 1, 5]],  # vertex n-1 coincides with vertex 0
        [[2, 2, 3]],  # repeated index
        [[0, 1, 4]], [[0, 1, 4]],  # duplicate face: three faces on edge (0, 1)
    ])  # vertex n-2 is unreferenced
    L = cotmatrix(V, F)
    assert np.all(np.isfinite(L.data))
    assert abs(L).max() < 1e7  # cotangents are bounded by 1 / eps = 1e6
    assert np.abs(L @ np.ones(n)).max() < 1e-10 * abs(L).max()
    assert (L != L.T).nnz == 0
    assert np.linalg.eigvalsh(L.toarray()).max() < 1e-9 * abs(L).max()
    assert L[n - 2].nnz == 0  # unreferenced: empty row
    assert L[0, n - 1] > 1e4  # coincident corners are welded by a stiff edge
    m = massmatrix(V, F).diagonal()
    assert np.all(m > 0) and m[n - 2] < 1e-6 * m.mean()
    assert vertex_areas(V, F)[n - 2] == 0.0


def test_all_degenerate_triangle_contributes_nothing():
    V = np.zeros((3, 3))
    L = cotmatrix(V, np.array([[0, 1, 2]]))
    assert L.nnz == 0 or abs(L).max() == 0
    assert np.all(massmatrix(V, np.array([[0, 1, 2]])).diagonal() > 0)


def test_deterministic_and_order_independent():
    V, F = _noisy_sphere()
    L1, L2 = cotmatrix(V, F), cotmatrix(V, F)
    assert np.array_equal(L1.data, L2.data) and np.array_equal(L1.indices, L2.indices)
    rng = np.random.default_rng(0)
    Fp = np.roll(F[rng.permutation(len(F))], 1, axis=1)  # other face order and corners
    assert abs(cotmatrix(V, Fp) - L1).max() < 1e-14 * abs(L1).max()
    assert np.allclose(massmatrix(V, Fp).diagonal(), massmatrix(V, F).diagonal(), rtol=1e-14)


def test_bad_input_raises():
    V, F = synthetic.grid(3, 3)
    Vn = V.copy()
    Vn[2, 1] = np.nan
    with pytest.raises(NonFiniteError):
        cotmatrix(Vn, F)
    with pytest.raises(FaceIndexError):
        massmatrix(V, F + 100)
    with pytest.raises(InputError):
        cotmatrix(V[:, :2], F)
    with pytest.raises(InputError):
        massmatrix(V, F, "lumped")


def test_doublearea_is_the_np_cross_formula_bit_for_bit():
    """The one home of the triangle areas gives the bits of the expressions it replaced
    (``np.cross`` then the norm): they feed encoded bytes."""
    rng = np.random.default_rng(3)
    for scale in (1e-7, 1.0, 1e6):
        V = np.round(rng.normal(size=(60, 3)) * scale, 3)
        F = rng.integers(0, 60, size=(200, 3))
        F[:20, 1] = F[:20, 0]  # zero-area triangles
        P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        N = np.cross(P1 - P0, P2 - P0)
        assert doublearea_normals(V, F).tobytes() == N.tobytes()
        assert cross(P1 - P0, P2 - P0).tobytes() == N.tobytes()
        assert doublearea(V, F).tobytes() == np.linalg.norm(N, axis=1).tobytes()
        assert (0.5 * doublearea(V, F)).tobytes() == _triangle_areas(V, F).tobytes()
    X = rng.normal(size=(4, 60, 3))
    stacked = doublearea(X, F)
    assert stacked.shape == (4, 200)
    for f in range(4):
        assert stacked[f].tobytes() == doublearea(X[f], F).tobytes()
