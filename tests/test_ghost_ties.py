"""The tie rule of the ghost correspondence (docs/format.md, "Ghost correspondence"):
distances within ``tau1`` and squared distances within ``tau2`` are ties, broken by the
lowest ghost label, ghost face index or corner, so the correspondence is a function of
the geometry that last-bit rounding does not move."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from spectramesh.geometry.prolongation import _edges, ghost_correspondence, tie_tolerances
from spectramesh.geometry.simplify import qem_decimation
from spectramesh.samples import synthetic


def _grid_case(g: int):
    V, F = synthetic.grid(30, 30)
    dec = qem_decimation(V, F, g)
    return V, F, dec.kept, dec.faces


def _sphere_case():
    V, F = synthetic.bumpy_sphere(3)
    # quantised positions: many exactly equal edge lengths
    V = np.round(V * 1024) / 1024
    dec = qem_decimation(V, F, 100)
    return V, F, dec.kept, dec.faces


def _brute_anchors(V, F, kept, Fg):
    """One Dijkstra per source; the lowest label among the sources at the smallest
    distance (to 1e-12: the grid's tied sums of equal lengths differ by rounding)."""
    n = V.shape[0]
    e, w = _edges(V, F)
    G = sp.csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(n, n))
    on = np.zeros(kept.size, dtype=bool)
    on[Fg.ravel()] = True
    labels = np.flatnonzero(on)
    D = dijkstra(G, indices=kept[labels])
    dmin = D.min(axis=0)
    tied = D <= dmin + 1e-12
    anchor = labels[np.argmax(tied, axis=0)]
    anchor[kept] = np.arange(kept.size)
    return anchor, int((tied.sum(axis=0) > 1).sum())


@pytest.mark.parametrize("g", [20, 50, 150])
def test_grid_anchor_ties_go_to_the_lowest_label(g):
    V, F, kept, Fg = _grid_case(g)
    want, n_tied = _brute_anchors(V, F, kept, Fg)
    assert n_tied > 10  # the case has exact ties (SciPy's heap order got 49 ... 99 wrong)
    corr = ghost_correspondence(V, F, kept, Fg)
    np.testing.assert_array_equal(corr.anchor, want)


def _perturbed(V, rng):
    s = rng.integers(-1, 2, size=V.shape)
    W = V.copy()
    W[s > 0] = np.nextafter(V[s > 0], np.inf)
    W[s < 0] = np.nextafter(V[s < 0], -np.inf)
    return W


def _same(a, b, atol):
    np.testing.assert_array_equal(a.anchor, b.anchor)
    np.testing.assert_array_equal(a.face_triangle, b.face_triangle)
    np.testing.assert_array_equal(a.P.indptr, b.P.indptr)
    np.testing.assert_array_equal(a.P.indices, b.P.indices)
    np.testing.assert_allclose(a.P.data, b.P.data, rtol=0, atol=atol)


@pytest.mark.parametrize("case", ["grid50", "grid150", "sphere"])
def test_one_ulp_moves_nothing(case):
    V, F, kept, Fg = _sphere_case() if case == "sphere" else _grid_case(int(case[4:]))
    ref = ghost_correspondence(V, F, kept, Fg)
    rng = np.random.default_rng(7)
    for _ in range(4):
        _same(ref, ghost_correspondence(_perturbed(V, rng), F, kept, Fg), 1e-12)


def test_the_free_vertices_order_changes_nothing():
    """Relabelling the free vertices (the ghost labels stay) only permutes the rows:
    no dependence on a visiting order."""
    V, F, kept, Fg = _grid_case(50)
    n = V.shape[0]
    free = np.setdiff1d(np.arange(n), kept)
    rng = np.random.default_rng(1)
    new_of = np.arange(n)
    new_of[free] = rng.permutation(free)  # old index -> new index
    W = np.empty_like(V)
    W[new_of] = V
    a = ghost_correspondence(V, F, kept, Fg)
    b = ghost_correspondence(W, new_of[F], kept, Fg)
    np.testing.assert_array_equal(b.anchor[new_of], a.anchor)
    np.testing.assert_array_equal(b.face_triangle, a.face_triangle)
    assert abs(b.P[new_of] - a.P).max() == 0.0


def test_closest_face_ties_go_to_the_lowest_index_and_the_earliest_corner():
    """A unit square ghost split along its diagonal 0-2: a point above the diagonal is at
    the same distance from both ghost faces."""
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [0.5, 0.5, 0.3],    # 4: above the diagonal (a tie)
                  [0.2, 0.4, 0.1],    # 5: above the upper-left face, (0, 2, 3)
                  [0.8, 0.6, 0.2]])   # 6: above the lower-right face, (0, 1, 2)
    F = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [0, 4, 5], [2, 4, 6],
                  [5, 4, 6], [6, 4, 5]])  # the last two: centroid (0.5, 0.5, 0.2)
    kept = np.arange(4)
    lower, upper = [0, 1, 2], [0, 2, 3]
    for Fg in (np.array([lower, upper]), np.array([upper, lower])):
        corr = ghost_correspondence(V, F, kept, Fg)
        iu = 0 if Fg[0].tolist() == upper else 1
        # vertex 4: face 0 (the lowest index), whose corners hold its row
        np.testing.assert_array_equal(np.sort(corr.P[4].indices), np.sort(Fg[0]))
        np.testing.assert_allclose(corr.P[4].toarray()[0], [0.5, 0, 0.5, 0], atol=1e-15)
        # full faces 6 and 7: corners 5 (upper), 4 (face 0), 6 (lower), all at the
        # same distance from the centroid: the earliest corner's face
        assert corr.face_triangle[6] == iu
        assert corr.face_triangle[7] == 1 - iu


def test_tolerances_scale_with_the_ghost():
    V, F, kept, Fg = _grid_case(50)
    t1, t2 = tie_tolerances(V[kept], Fg)
    t1s, t2s = tie_tolerances(8.0 * V[kept], Fg)
    assert t1s == 8.0 * t1 and t2s == 64.0 * t2
    assert t1 == pytest.approx(1e-10 * np.sqrt(t2 / 1e-10))
    assert tie_tolerances(V[kept], np.zeros((0, 3), dtype=np.int64)) == (0.0, 0.0)
