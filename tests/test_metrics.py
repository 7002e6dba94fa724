"""Tests of spectramesh.metrics: KG, LR (ARAP), STED and the vertex-distance helpers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spectramesh import Animation
from spectramesh.errors import InputError
from spectramesh.metrics import (
    bbox_diagonal,
    bpvf,
    kg_error,
    kg_per_frame,
    lr_energy,
    lr_energy_and_reference,
    lr_error,
    lr_errors,
    lr_per_frame,
    lr_per_vertex,
    lr_rel,
    max_bbox,
    per_frame_error,
    per_vertex_error,
    rms_bbox,
    sted,
    sted_frames,
    sted_parts,
    sted_per_frame,
)
from spectramesh.samples import synthetic


@pytest.fixture(scope="module")
def anim() -> Animation:
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=6)


def noisy(A: np.ndarray, sigma: float, seed: int = 1) -> np.ndarray:
    return A + np.random.default_rng(seed).normal(scale=sigma, size=A.shape)


def random_rigid(X: np.ndarray, seed: int = 2) -> np.ndarray:
    """Move every frame of ``X`` by its own random rotation and translation."""
    rng = np.random.default_rng(seed)
    Q = Rotation.random(X.shape[0], random_state=seed).as_matrix()
    t = rng.normal(scale=3.0, size=(X.shape[0], 1, 3))
    return np.einsum("fij,fvj->fvi", Q, X) + t


# ------------------------------------------------------------------------------ KG


def test_kg_zero_for_identical(anim):
    assert kg_error(anim, anim.vertices.copy()) == 0.0


def test_kg_offset_closed_form(anim):
    A = anim.vertices
    d = np.array([0.01, -0.02, 0.005])
    den = np.sqrt(sum(((X - X.mean(axis=0)) ** 2).sum() for X in A))
    expected = 100.0 * np.sqrt(A.shape[0] * A.shape[1]) * np.linalg.norm(d) / den
    assert kg_error(A, A + d) == pytest.approx(expected, rel=1e-12)


def test_kg_unchanged_when_both_scaled_or_moved(anim):
    A = anim.vertices
    B = noisy(A, 1e-2)
    ref = kg_error(A, B)
    assert kg_error(7.5 * A, 7.5 * B) == pytest.approx(ref, rel=1e-12)
    assert kg_error(A + 100.0, B + 100.0) == pytest.approx(ref, rel=1e-9)


def test_kg_per_frame_is_each_frame_alone(anim):
    A = anim.vertices
    B = noisy(A, 1e-2)
    per = kg_per_frame(A, B)
    assert per.shape == (A.shape[0],)
    for f in (0, 3):
        assert per[f] == pytest.approx(kg_error(A[f:f + 1], B[f:f + 1]), rel=1e-12)
    assert np.all(kg_per_frame(A, A.copy()) == 0.0)
    P = A.copy()
    P[2] = 1.0  # a frame that is one point has no KG
    assert np.isnan(kg_per_frame(P, P + 0.1)[2])


def test_kg_uses_per_frame_centroid():
    # Two frames far apart: a temporal-mean reading of E(A) would see a huge spread.
    base = np.random.default_rng(0).normal(size=(50, 3))
    A = np.stack([base, base + 1000.0])
    B = A + 0.01
    expected = 100.0 * 0.01 * np.sqrt(3 * 100) / np.linalg.norm(base - base.mean(0)) / np.sqrt(2)
    assert kg_error(A, B) == pytest.approx(expected, rel=1e-9)


def test_kg_shape_mismatch_raises(anim):
    with pytest.raises(InputError):
        kg_error(anim.vertices, anim.vertices[:-1])
    with pytest.raises(InputError):
        kg_error(anim.vertices, anim.vertices[:, :-1])
    with pytest.raises(InputError):
        kg_error(np.zeros((2, 5, 3)), np.zeros((2, 5, 3)))  # a single point every frame


# ----------------------------------------------------------------- distance helpers


def test_pointwise_helpers(anim):
    A = anim.vertices
    d = np.array([0.03, 0.0, -0.04])  # |d| = 0.05
    np.testing.assert_allclose(per_frame_error(A, A + d), 0.05, rtol=1e-12)
    np.testing.assert_allclose(per_vertex_error(A, A + d), 0.05, rtol=1e-12)
    assert per_frame_error(A, A).shape == (A.shape[0],)
    assert per_vertex_error(A, A).shape == (A.shape[1],)
    X = A.reshape(-1, 3)
    diag = np.linalg.norm(X.max(0) - X.min(0))
    assert bbox_diagonal(anim) == pytest.approx(diag)
    assert rms_bbox(A, A + d) == pytest.approx(100 * 0.05 / diag, rel=1e-12)
    B = A.copy()
    B[3, 7] += [0.0, 0.2, 0.0]
    assert max_bbox(A, B) == pytest.approx(100 * 0.2 / diag, rel=1e-9)
    assert rms_bbox(A, B) < max_bbox(A, B)


def test_bpvf():
    assert bpvf(1000, 10, 100) == pytest.approx(8.0)
    with pytest.raises(InputError):
        bpvf(10, 0, 5)
    with pytest.raises(InputError):
        bpvf(-1, 3, 5)


# ------------------------------------------------------------------------------ LR


def ring_neighbours(F: np.ndarray, n: int) -> list[set[int]]:
    nb: list[set[int]] = [set() for _ in range(n)]
    for tri in F:
        for a in tri:
            for b in tri:
                if a != b:
                    nb[a].add(int(b))
    return nb


def ball_neighbours(X: np.ndarray, eps: float) -> list[set[int]]:
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    return [set(np.flatnonzero(D[i] < eps).tolist()) - {i} for i in range(len(X))]


def brute_energy(Xa: np.ndarray, Xb: np.ndarray, nb: list[set[int]]) -> float:
    """Eq. (10) with a loop per vertex; the rotation from scipy's Wahba solver."""
    total = 0.0
    for i, Ni in enumerate(nb):
        if not Ni:
            continue
        js = sorted(Ni)
        w = np.array([1.0 / (len(Ni) + len(nb[j])) for j in js])
        e = np.array([Xa[i] - Xa[j] for j in js])
        ep = np.array([Xb[i] - Xb[j] for j in js])
        if len(js) == 1:
            R = Rotation.align_vectors(ep, e)[0].as_matrix()
        else:
            R = Rotation.align_vectors(ep, e, weights=w)[0].as_matrix()
        assert np.linalg.det(R) == pytest.approx(1.0)
        for wj, a, b in zip(w, e, ep, strict=True):
            total += wj * float(np.sum((R @ a - b) ** 2))
    return total


def test_lr_matches_brute_force_ring1():
    V, F = synthetic.bumpy_sphere(1)
    A = synthetic.bend_animation(V, F, frames=3).vertices
    B = noisy(A, 2e-2)
    nb = ring_neighbours(F, len(V))
    ref = np.array([brute_energy(A[f], B[f], nb) for f in range(A.shape[0])])
    np.testing.assert_allclose(lr_per_frame(A, B, F), ref, rtol=1e-9)
    assert lr_error(A, B, F) == pytest.approx(ref.mean(), rel=1e-9)


def test_lr_epsilon_ball_matches_brute_force():
    V, F = synthetic.bumpy_sphere(1)
    A = synthetic.bend_animation(V, F, frames=3, amount=1.5).vertices
    B = noisy(A, 2e-2)
    eps = 0.45
    ref = [brute_energy(A[f], B[f], ball_neighbours(A[f], eps)) for f in range(A.shape[0])]
    np.testing.assert_allclose(lr_per_frame(A, B, F, neighbours=eps), ref, rtol=1e-9)
    # No faces needed for a ball; and it is not the ring.
    assert lr_error(A, B, neighbours=eps) == pytest.approx(np.mean(ref), rel=1e-9)
    assert lr_error(A, B, F) != pytest.approx(np.mean(ref), rel=1e-3)


def test_lr_zero_for_identical(anim):
    A = anim.vertices
    # Zero up to rounding: the closed form loses ~1e-16 of the edge energy.
    assert lr_rel(anim, A.copy()) <= 1e-12
    assert np.all(lr_energy(anim, A.copy()) >= 0.0)


def test_lr_unchanged_by_rigid_motion_of_decoded(anim):
    A = anim.vertices
    B = noisy(A, 5e-3)
    ref = lr_per_frame(anim, B)
    np.testing.assert_allclose(lr_per_frame(anim, random_rigid(B)), ref, rtol=1e-9)
    assert lr_rel(anim, random_rigid(A)) <= 1e-10
    eps = 0.3
    assert lr_error(A, random_rigid(B), neighbours=eps) == pytest.approx(
        lr_error(A, B, neighbours=eps), rel=1e-9
    )


@pytest.mark.parametrize("s", [0.5, 0.97, 2.0])
def test_lr_uniform_scaling_closed_form(anim, s):
    A, F = anim.vertices, anim.faces
    # E = (1 - s)^2 sum_i sum_{j in N_i} w_ij |v_i - v_j|^2: the best rotation is I.
    nb = ring_neighbours(F, A.shape[1])
    deg = np.array([len(x) for x in nb])
    per_frame = [
        sum(np.sum((X[i] - X[j]) ** 2) / (deg[i] + deg[j]) for i in range(len(nb)) for j in nb[i])
        for X in A
    ]
    B = s * A + np.array([1.0, -2.0, 0.5])
    assert lr_error(A, B, F) == pytest.approx((1 - s) ** 2 * np.mean(per_frame), rel=1e-9)
    assert lr_rel(A, B, F) == pytest.approx(100.0 * (1 - s) ** 2, rel=1e-9)


def test_lr_rel_is_scale_free_and_lr_is_quadratic(anim):
    A, F = anim.vertices, anim.faces
    B = noisy(A, 1e-2)
    c = 1e3
    assert lr_rel(c * A, c * B, F) == pytest.approx(lr_rel(A, B, F), rel=1e-9)
    assert lr_error(c * A, c * B, F) == pytest.approx(c * c * lr_error(A, B, F), rel=1e-9)
    assert lr_rel(c * A, c * B, neighbours=0.3 * c) == pytest.approx(
        lr_rel(A, B, neighbours=0.3), rel=1e-9
    )


def test_lr_does_not_undo_a_reflection(anim):
    A = anim.vertices
    mirror = A * np.array([-1.0, 1.0, 1.0])
    # A reflection is rigid up to orientation; an SVD without the det fix would score ~0.
    assert lr_rel(anim, mirror) > 1.0


def test_lr_per_vertex_and_frame_are_consistent(anim):
    A, F = anim.vertices, anim.faces
    B = noisy(A, 1e-2)
    E = lr_energy(A, B, F)
    assert E.shape == A.shape[:2]
    assert np.all(E >= 0)
    assert lr_per_vertex(A, B, F).sum() == pytest.approx(lr_error(A, B, F), rel=1e-12)
    assert lr_per_frame(A, B, F).mean() == pytest.approx(lr_error(A, B, F), rel=1e-12)
    # A local bump shows up at that vertex's ring, not far away.
    C = A.copy()
    C[:, 10] += 0.05
    pv = lr_per_vertex(A, C, F)
    assert int(np.argmax(pv)) == 10


def test_lr_input_errors(anim):
    A = anim.vertices
    with pytest.raises(InputError):
        lr_error(A, A)  # no faces
    with pytest.raises(InputError):
        lr_error(A, A[:, :-1], anim.faces)
    with pytest.raises(InputError):
        lr_error(anim, A, neighbours="ring2")
    with pytest.raises(InputError):
        lr_error(anim, A, neighbours=-1.0)


# ---------------------------------------------------------------------------- STED


def brute_sted_spatial(A, B, F, w):
    """STED_s with loops: BFS rings, weighted standard deviation of relative differences."""
    n = A.shape[1]
    nb = ring_neighbours(F, n)
    edges = sorted(
        {(int(min(a, b)), int(max(a, b))) for t in F for a, b in zip(t, t[[1, 2, 0]], strict=True)}
    )
    vals = []
    for f in range(A.shape[0]):
        for v in range(n):
            ring, frontier = {v}, {v}
            for _ in range(w):
                frontier = {u for x in frontier for u in nb[x]} - ring
                ring |= frontier
            es = [(a, b) for a, b in edges if a in ring and b in ring]
            la = np.array([np.linalg.norm(A[f, a] - A[f, b]) for a, b in es])
            lb = np.array([np.linalg.norm(B[f, a] - B[f, b]) for a, b in es])
            ed = (lb - la) / la
            m = np.sum(la * ed) / la.sum()
            vals.append(np.sqrt(np.sum(la * (ed - m) ** 2) / la.sum()))
    return float(np.mean(vals))


def test_sted_spatial_matches_brute_force():
    V, F = synthetic.bumpy_sphere(1)
    A = synthetic.bend_animation(V, F, frames=2).vertices
    B = noisy(A, 1e-2)
    for w in (1, 2):
        got = sted_parts(A, B, F, w=w).spatial
        assert got == pytest.approx(brute_sted_spatial(A, B, F, w), rel=1e-9)


def test_sted_zero_for_identical_and_rigid(anim):
    A = anim.vertices
    assert sted(anim, A.copy()) == 0.0
    # One rigid motion for the whole sequence changes neither edges nor temporal edges.
    Q = Rotation.random(random_state=3).as_matrix()
    p = sted_parts(anim, A @ Q.T + 5.0)
    assert p.spatial < 1e-12 and p.temporal < 1e-12


def test_sted_rises_with_noise(anim):
    A = anim.vertices
    diag = bbox_diagonal(A)
    values = [sted(anim, noisy(A, s * diag)) for s in (1e-4, 1e-3, 1e-2)]
    assert 0 < values[0] < values[1] < values[2]


def test_sted_parts_separate_space_and_time(anim):
    A = anim.vertices
    # Each frame moved rigidly on its own: shapes intact (spatial 0), motion wrong.
    p = sted_parts(anim, random_rigid(A))
    assert p.spatial < 1e-9
    assert p.temporal > 0.1
    assert p.sted == pytest.approx(np.hypot(p.spatial, p.c * p.temporal))
    # An even scaling of every frame leaves the local deviations at zero too.
    assert sted_parts(anim, 1.3 * A).spatial < 1e-12
    assert json.dumps(p.__dict__)


def test_sted_scale_free(anim):
    A = anim.vertices
    B = noisy(A, 1e-2)
    assert sted(1e3 * A, 1e3 * B, anim.faces) == pytest.approx(sted(anim, B), rel=1e-9)


def test_sted_input_errors(anim):
    A = anim.vertices
    with pytest.raises(InputError):
        sted(A, A)
    with pytest.raises(InputError):
        sted(anim, A, w=0)
    with pytest.raises(InputError):
        sted(anim, A, dt=0)
    with pytest.raises(InputError):
        sted(anim, A, tau=-1.0)
    one = A[:1]
    assert sted_parts(one, one + 0.0, anim.faces).temporal == 0.0


def test_sted_per_frame_parts_and_locality(anim):
    A = anim.vertices
    B = A.copy()
    B[3] = noisy(A[3:4], 1e-2)[0]  # only frame 3 damaged
    per = sted_per_frame(anim, B)
    assert per.shape == (A.shape[0],)
    # Frame 3 has spatial error and a wrong temporal edge from 2; frame 4 only the
    # temporal edge from 3; the others none.
    assert per[3] > per[4] > 0
    np.testing.assert_array_equal(per[[0, 1, 2, 5]], 0.0)
    # Frame by frame, each value is the STED of that frame's parts with the sequence's tau.
    p = sted_parts(anim, B)
    one = sted_parts(A[3:4], B[3:4], anim.faces, tau=p.tau)
    assert per[3] >= one.spatial
    assert sted_per_frame(anim, B, c=0.0)[3] == pytest.approx(one.spatial, rel=1e-12)
    # The spatial means over frames are those of sted_parts (every frame has all vertices).
    assert sted_per_frame(anim, B, c=0.0).mean() == pytest.approx(p.spatial, rel=1e-12)


def test_sted_frames_is_sted_parts_and_per_frame(anim):
    B = noisy(anim.vertices, 1e-2)
    fr = sted_frames(anim, B, w=3)
    assert fr.parts() == sted_parts(anim, B, w=3)
    np.testing.assert_array_equal(fr.per_frame, sted_per_frame(anim, B, w=3))
    assert fr.temporal[0] == 0.0 and fr.spatial_count.sum() == B.shape[0] * B.shape[1]


def test_lr_energy_and_reference_give_lr_and_lr_rel(anim):
    B = noisy(anim.vertices, 1e-2)
    energy, ref = lr_energy_and_reference(anim, B)
    assert energy.shape == anim.vertices.shape[:2] and ref.shape == (anim.n_frames,)
    lr, rel = lr_errors(anim, B)
    assert energy.sum(axis=1).mean() == pytest.approx(lr, rel=1e-12)
    assert 100.0 * energy.sum() / ref.sum() == pytest.approx(rel, rel=1e-12)
    # The reference is the original's edge energy: the energy against a collapsed copy.
    np.testing.assert_allclose(ref, lr_per_frame(anim, 0.0 * B), rtol=1e-9)


# ----------------------------------------------------------------------- real data


@pytest.mark.data
def test_samba_all_metrics(shared_data):
    from spectramesh.io import read

    path = shared_data / "samba" / "samba.npz"
    if not path.exists():
        pytest.skip(f"{path} absent")
    anim = read(path)
    A = Animation(anim.vertices[:12], anim.faces)  # a few frames keep the test short
    diag = bbox_diagonal(A)
    B = noisy(A.vertices, 1e-4 * diag)
    kg = kg_error(A, B)
    lr = lr_error(A, B)
    rel = lr_rel(A, B)
    st = sted_parts(A, B)
    assert 0 < kg < 1
    assert lr > 0 and 0 < rel < 100
    assert st.sted > 0 and st.spatial > 0 and st.temporal > 0
    assert rms_bbox(A, B) == pytest.approx(100 * 1e-4 * np.sqrt(3), rel=0.05)
    assert lr_error(A, random_rigid(B)) == pytest.approx(lr, rel=1e-8)
    assert per_vertex_error(A, B).shape == (A.n_vertices,)
