"""Pose clustering and key-frames (spectramesh.cluster)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from spectramesh.cluster import (
    average_keyframe,
    edge_topology,
    frame_distances,
    keyframes,
    kmedoids,
    medoid_keyframes,
)
from spectramesh.cluster.keyframes import _dihedral_gradients, _dihedrals
from spectramesh.errors import InputError
from spectramesh.geometry.rigid import align_frames, rigid_alignment
from spectramesh.samples.synthetic import bend_animation, bumpy_sphere, grid


def _groups(seed=0, n_per=(6, 9, 5), dim=30):
    """Frames from three well-separated groups, interleaved in time."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(3, dim)) * 20
    truth = np.concatenate([np.full(n, g) for g, n in enumerate(n_per)])
    truth = truth[rng.permutation(truth.size)]
    X = centres[truth] + rng.normal(size=(truth.size, dim))
    return X, truth


def test_kmedoids_separated_groups_and_canonical_order():
    X, truth = _groups()
    res = kmedoids(X, 3)
    labels, medoids = res.labels, res.medoids
    # Same partition as the truth (up to renaming).
    pairs = {(int(a), int(b)) for a, b in zip(truth, labels, strict=True)}
    assert len(pairs) == 3
    # Canonical numbering: by first frame; members in time order; medoids are members.
    firsts = [int(np.flatnonzero(labels == j)[0]) for j in range(3)]
    assert firsts == sorted(firsts) and labels[0] == 0
    for j, members in enumerate(res.members):
        np.testing.assert_array_equal(members, np.flatnonzero(labels == j))
        assert labels[medoids[j]] == j
    D = cdist(X, X, "cityblock")
    assert res.cost == pytest.approx(D[np.arange(len(X)), medoids[labels]].sum())


def test_kmedoids_is_deterministic():
    X, _ = _groups(seed=1)
    a = kmedoids(X, 4)
    b = kmedoids(X.copy(), 4)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.medoids, b.medoids)
    c = kmedoids(X, 4, init="k-medoids++", seed=3)
    d = kmedoids(X, 4, init="k-medoids++", seed=3)
    np.testing.assert_array_equal(c.labels, d.labels)


def test_medoids_minimise_within_cluster_distance():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(40, 12))
    res = kmedoids(X, 5)
    D = cdist(X, X, "cityblock")
    for j, members in enumerate(res.members):
        sub = D[np.ix_(members, members)].sum(axis=0)
        assert sub[list(members).index(res.medoids[j])] == pytest.approx(sub.min())


def test_kmedoids_matches_exhaustive_search_on_small_problem():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(10, 4))
    D = cdist(X, X, "cityblock")
    best = min(D[:, list(c)].min(axis=1).sum() for c in itertools.combinations(range(10), 3))
    assert kmedoids(X, 3).cost == pytest.approx(best, rel=1e-12)


def test_l1_metric_is_used():
    # The L1 medoid of these five points is point 1; the L2 medoid is point 2.
    X = np.array([[2.0, 0.0], [1.0, 5.0], [4.0, 5.0], [5.0, 5.0], [1.0, 2.0]])
    assert kmedoids(X, 1).medoids.tolist() == [1]
    assert kmedoids(X, 1, metric="l2").medoids.tolist() == [2]
    D = frame_distances(X)
    np.testing.assert_allclose(D, np.abs(X[:, None] - X[None]).sum(axis=2))
    assert kmedoids(D, 1, metric="precomputed").medoids.tolist() == [1]


def test_frames_as_meshes():
    V, F = bumpy_sphere(1)
    X = bend_animation(V, F, frames=8).vertices
    res = kmedoids(X, 2)
    np.testing.assert_array_equal(res.labels, kmedoids(X.reshape(8, -1), 2).labels)


def test_n_clusters_clamped_with_warning():
    X, _ = _groups(n_per=(2, 2, 1))
    with pytest.warns(UserWarning, match="exceeds"):
        res = kmedoids(X, 9)
    assert len(res.medoids) == 5
    assert sorted(res.medoids.tolist()) == list(range(5))
    assert res.cost == 0
    with pytest.raises(InputError):
        kmedoids(X, 0)


def test_identical_frames_no_empty_cluster():
    X = np.ones((6, 9))
    res = kmedoids(X, 3)
    assert len(res.medoids) == 3 and len(set(res.medoids.tolist())) == 3
    assert all(len(m) >= 1 for m in res.members)
    assert sum(len(m) for m in res.members) == 6


def test_kmedoids_rejects_bad_input():
    with pytest.raises(InputError):
        kmedoids(np.full((4, 3), np.nan), 2)
    with pytest.raises(InputError):
        kmedoids(np.ones((3, 4)), 2, metric="precomputed")
    with pytest.raises(InputError):
        kmedoids(np.ones((3, 4)), 2, metric="cosine")


def test_kmedoids_is_vectorised_fast():
    import time

    rng = np.random.default_rng(4)
    X = rng.normal(size=(175, 3000))
    t0 = time.perf_counter()
    kmedoids(X, 8)
    assert time.perf_counter() - t0 < 5.0


# --------------------------------------------------------------------------- key-frames


def test_edge_topology_closed_and_open():
    _, F = bumpy_sphere(1)
    topo = edge_topology(F)
    assert len(topo.edges) == 3 * len(F) // 2 and len(topo.hinges) == len(topo.edges)
    _, Fg = grid(4, 4)
    tg = edge_topology(Fg)
    n_boundary = 4 * 3
    assert len(tg.hinges) == len(tg.edges) - n_boundary


def test_dihedral_gradient_matches_finite_differences():
    V, F = bumpy_sphere(1, amplitude=0.3)
    h = edge_topology(F).hinges[:6]
    g = _dihedral_gradients(V, h, 1e-15)
    eps = 1e-6
    for d in range(len(h)):
        for c in range(4):
            for a in range(3):
                Vp, Vm = V.copy(), V.copy()
                Vp[h[d, c], a] += eps
                Vm[h[d, c], a] -= eps
                fd = (_dihedrals(Vp, h[d:d + 1], 1e-15) - _dihedrals(Vm, h[d:d + 1], 1e-15))[0]
                assert g[d, c, a] == pytest.approx(fd / (2 * eps), abs=1e-6)


def _aligned_bend(frames=6):
    V, F = bumpy_sphere(2)
    X = bend_animation(V, F, frames=frames, amount=0.8).vertices
    R, t = rigid_alignment(X, X[0])
    return align_frames(X, R, t), F


def test_average_of_identical_frames_is_that_frame():
    X, F = _aligned_bend()
    a = average_keyframe(np.stack([X[2]] * 3), F)
    np.testing.assert_allclose(a, X[2], atol=1e-10)


def test_average_of_two_frames_is_between_them():
    X, F = _aligned_bend()
    A, B = X[1], X[4]
    m = average_keyframe(np.stack([A, B]), F)
    gap = np.linalg.norm(A - B)
    assert np.linalg.norm(m - A) < 0.75 * gap and np.linalg.norm(m - B) < 0.75 * gap
    topo = edge_topology(F)
    la, lb, lm = (np.linalg.norm(Y[topo.edges[:, 1]] - Y[topo.edges[:, 0]], axis=1)
                  for Y in (A, B, m))
    # Edge lengths of the average are close to the mean lengths (much closer than A's).
    err = np.abs(lm - (la + lb) / 2).mean()
    assert err < 0.25 * np.abs(la - lb).mean() + 1e-12
    # Started from one of the frames, Gauss–Newton still lands between them.
    m2 = average_keyframe(np.stack([A, B]), F, x0=A)
    assert np.linalg.norm(m2 - B) < 0.75 * gap


def test_average_keyframe_open_mesh_and_degenerate_edge():
    V, F = grid(6, 6)
    X = np.stack([V, V + np.c_[np.zeros((36, 2)), 0.2 * V[:, 0] ** 2]])
    a = average_keyframe(X, F)
    assert np.all(np.isfinite(a))
    Xd = X.copy()
    Xd[:, 1] = Xd[:, 0]                          # a zero-length edge in every frame
    assert np.all(np.isfinite(average_keyframe(Xd, F)))
    flat = np.stack([np.c_[V[:, :2], np.zeros(36)]] * 2)
    flat[:, :, :] = 0.0                           # every vertex at one point
    assert np.all(np.isfinite(average_keyframe(flat, F)))


def test_keyframes_methods():
    X, F = _aligned_bend(frames=8)
    res = kmedoids(X, 2)
    K1 = keyframes(X, F, res)
    np.testing.assert_array_equal(K1, medoid_keyframes(X, res.medoids))
    np.testing.assert_array_equal(K1, X[res.medoids])
    K2 = keyframes(X, F, res, method="average", max_iter=3)
    assert K2.shape == K1.shape and np.all(np.isfinite(K2))
    with pytest.raises(InputError):
        keyframes(X, F, res, method="mean")
