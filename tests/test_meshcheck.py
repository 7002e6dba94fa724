"""Tests of spectramesh.geometry.meshcheck.mesh_report on small meshes with known defects."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spectramesh.errors import FaceIndexError, InputError
from spectramesh.geometry.meshcheck import mesh_report
from spectramesh.samples import synthetic

CLEAN = {
    "degenerate_faces": 0,
    "duplicate_index_faces": 0,
    "duplicate_faces": 0,
    "unreferenced_vertices": 0,
    "boundary_edges": 0,
    "non_manifold_edges": 0,
    "non_manifold_vertices": 0,
    "inconsistent_edges": 0,
}


def check(report: dict, **expected) -> None:
    json.dumps(report)  # every value is JSON-ready
    for k, v in {**CLEAN, **expected}.items():
        assert report[k] == v, (k, report[k], v)


def test_closed_sphere_and_torus():
    V, F = synthetic.icosphere(2)
    r = mesh_report(V, F)
    check(r, euler_characteristic=2, genus=0, connected_components=1, is_closed_manifold=True)
    assert r["edges"] == 3 * len(F) // 2
    assert r["bbox_diagonal"] == pytest.approx(2 * np.sqrt(3))
    V, F = synthetic.torus()
    check(mesh_report(V, F), euler_characteristic=0, genus=1, is_closed_manifold=True)


def test_sheet_has_one_boundary_loop():
    V, F = synthetic.grid(6, 5)
    r = mesh_report(V, F)
    check(
        r,
        boundary_edges=2 * (5 + 4),
        boundary_loops=1,
        euler_characteristic=1,
        is_closed_manifold=False,
        genus=None,
    )


def test_sheet_with_a_hole_has_two_loops():
    V, F = synthetic.grid(6, 6)
    centre = V[F].mean(axis=1)
    keep = np.linalg.norm(centre[:, :2] - 0.5, axis=1) > 0.15
    r = mesh_report(V, F[keep])
    assert r["boundary_loops"] == 2
    assert r["euler_characteristic"] == 0


def test_two_components():
    V, F = synthetic.icosphere(1)
    V2 = np.vstack([V, V + 5.0])
    F2 = np.vstack([F, F + len(V)])
    check(
        mesh_report(V2, F2),
        connected_components=2,
        euler_characteristic=4,
        genus=0,
        is_closed_manifold=True,
    )


def test_non_manifold_fan():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1.0]])
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # three triangles on edge 0-1
    r = mesh_report(V, F)
    assert r["non_manifold_edges"] == 1
    assert r["is_closed_manifold"] is False


def test_bow_tie_vertex():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0.0]])
    F = np.array([[0, 1, 2], [0, 3, 4]])  # two triangles touching at vertex 0 only
    r = mesh_report(V, F)
    assert r["non_manifold_vertices"] == 1
    assert r["non_manifold_edges"] == 0
    assert r["connected_components"] == 1


def test_degenerate_faces():
    V, F = synthetic.icosphere(1)
    mid = 0.5 * (V[F[0, 0]] + V[F[0, 1]])
    V2 = np.vstack([V, mid])
    F2 = np.vstack([F, [F[0, 0], F[0, 1], len(V)], [3, 3, 5]])  # collinear; repeated index
    r = mesh_report(V2, F2)
    assert r["degenerate_faces"] == 2
    assert r["duplicate_index_faces"] == 1


def test_unreferenced_vertex_and_duplicate_face():
    V, F = synthetic.icosphere(1)
    V2 = np.vstack([V, [[9.0, 9.0, 9.0]]])
    r = mesh_report(V2, F)
    check(r, unreferenced_vertices=1, connected_components=1, genus=0)
    assert r["bbox_max"] == pytest.approx([1.0, 1.0, 1.0])  # the stray vertex is ignored
    r = mesh_report(V, np.vstack([F, F[5, ::-1]]))
    assert r["duplicate_faces"] == 1
    assert r["is_closed_manifold"] is False


def test_flipped_face():
    V, F = synthetic.icosphere(2)
    F2 = F.copy()
    F2[7] = F2[7, ::-1]
    r = mesh_report(V, F2)
    assert r["inconsistent_edges"] == 3
    assert r["is_oriented"] is False
    assert r["genus"] is None
    assert r["is_closed_manifold"] is True  # orientation is reported on its own


def test_bad_input():
    V, F = synthetic.icosphere(0)
    with pytest.raises(FaceIndexError):
        mesh_report(V, np.vstack([F, [0, 1, len(V)]]))
    with pytest.raises(InputError):
        mesh_report(V[:, :2], F)
    with pytest.raises(InputError):
        mesh_report(V, F[:, :2])
    r = mesh_report(V, np.zeros((0, 3), dtype=np.int64))
    assert r["faces"] == 0 and r["unreferenced_vertices"] == len(V)


def test_large_mesh_runs():
    V, F = synthetic.torus(400, 130)  # 104,000 faces
    r = mesh_report(V, F)
    assert r["faces"] == 104_000 and r["genus"] == 1
