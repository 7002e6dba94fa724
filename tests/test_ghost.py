"""The multi-resolution ("ghost") scheme and the refined test sequences, on small meshes."""

from __future__ import annotations

import numpy as np
import pytest

import spectramesh
from spectramesh import metrics
from spectramesh.animation import Animation
from spectramesh.codec import ghost as ghost_mod
from spectramesh.errors import FormatError, UsageError
from spectramesh.geometry.prolongation import closest_points_on_triangles, ghost_correspondence
from spectramesh.geometry.simplify import collapse_record, decimation_from_record
from spectramesh.samples import synthetic
from spectramesh.samples.datasets import loop_subdivision, refine


@pytest.fixture(scope="module")
def coarse() -> Animation:
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=12, amount=0.8)


@pytest.fixture(scope="module")
def refined(coarse) -> Animation:
    return refine(coarse, levels=2, detail=1.0)


@pytest.fixture(scope="module")
def coded(refined) -> tuple[bytes, dict]:
    stats: dict = {}
    data = spectramesh.encode(refined, ghost=400, tool="vertex", pca_step=5e-4, stats=stats,
                              workers=1)
    return data, stats


@pytest.fixture(scope="module")
def stream(coded) -> bytes:
    return coded[0]


# --------------------------------------------------------------------------- refine


def test_loop_subdivision_counts_rows_and_planarity():
    V, F = synthetic.icosphere(1)
    S, F2 = loop_subdivision(F, len(V))
    e = len(np.unique(np.sort(np.concatenate([F[:, :2], F[:, 1:], F[:, ::2]]), axis=1),
                      axis=0))
    assert S.shape == (len(V) + e, len(V)) and F2.shape == (4 * len(F), 3)
    np.testing.assert_allclose(S.sum(axis=1).A1, 1.0, atol=1e-15)  # affine: rows sum to one
    assert np.array_equal(np.unique(F2), np.arange(len(V) + e))
    # a flat sheet stays flat and keeps its boundary on the unit square
    Vg, Fg = synthetic.grid(6, 5)
    S, _ = loop_subdivision(Fg, len(Vg))
    W = S @ Vg
    assert np.abs(W[:, 2]).max() == 0.0
    assert W[:, :2].min() >= 0.0 and W[:, :2].max() <= 1.0
    # the children of face t are faces 4t..4t+3 and share its orientation
    n0 = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    S, F2 = loop_subdivision(F, len(V))
    W = S @ V
    n1 = np.cross(W[F2[:, 1]] - W[F2[:, 0]], W[F2[:, 2]] - W[F2[:, 0]])
    assert (np.einsum("ij,ij->i", np.repeat(n0, 4, axis=0), n1) > 0).all()


def test_refine_detail_rides_on_the_surface(coarse):
    # frames that are rigid copies of frame 0 refine to rigid copies of refined frame 0:
    # the detail turns with the surface
    X0 = coarse.vertices[0]
    th = np.linspace(0, 1.2, 4)
    R = np.stack([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
                  for a in th])
    rigid = Animation(np.einsum("fij,nj->fni", R, X0) + np.array([0.3, -0.2, 1.0]),
                      coarse.faces)
    out = refine(rigid, levels=1, detail=2.0)
    Y0 = out.vertices[0]
    for f in range(1, 4):
        expect = (Y0 - np.array([0.3, -0.2, 1.0])) @ np.linalg.inv(R[0]).T @ R[f].T \
            + np.array([0.3, -0.2, 1.0])
        assert np.abs(out.vertices[f] - expect).max() < 1e-12 * 10
    # detail is what it says: zero gives the plain subdivision, and it scales linearly
    plain = refine(coarse, levels=1, detail=0.0)
    S, F1 = loop_subdivision(coarse.faces, coarse.n_vertices)
    np.testing.assert_allclose(plain.vertices[3], S @ coarse.vertices[3], atol=1e-14)
    one = refine(coarse, levels=1, detail=1.0).vertices - plain.vertices
    two = refine(coarse, levels=1, detail=2.0).vertices - plain.vertices
    np.testing.assert_allclose(two, 2.0 * one, atol=1e-12)
    assert np.array_equal(plain.faces, F1)
    assert np.abs(one).max() > 0
    # deterministic
    assert np.array_equal(refine(coarse, 1, 1.0).vertices, refine(coarse, 1, 1.0).vertices)


def test_refine_rejects_bad_arguments(coarse):
    with pytest.raises(UsageError):
        refine(coarse, levels=-1)
    with pytest.raises(UsageError):
        refine(coarse, levels=1, detail=float("nan"))
    with pytest.raises(UsageError):
        refine(coarse.vertices, levels=1)


# --------------------------------------------------------------------------- decimation


def test_collapse_record_gives_one_connectivity_for_every_frame(refined):
    import fast_simplification

    X, F = refined.vertices, refined.faces
    rec = collapse_record(X[0], F, 400)
    dec = decimation_from_record(F, refined.n_vertices, rec)
    g = dec.n_ghost
    assert 300 <= g <= 500
    assert np.array_equal(dec.representative[dec.kept], np.arange(g))
    assert dec.faces.min() >= 0 and dec.faces.max() < g
    assert (np.diff(np.sort(dec.faces, axis=1), axis=1) > 0).all()  # no degenerate face
    # every ghost triangle is a full triangle whose corners were collapsed onto it
    mapped = {tuple(t) for t in dec.representative[F]}
    assert all(tuple(t) in mapped for t in dec.faces)
    # the library's own replay of the record, on any frame, gives the same triangles
    for f in (0, 5, 11):
        _, tri, mapping = fast_simplification.replay_simplification(
            X[f].astype(np.float64), F.astype(np.int32), rec.astype(np.int32))
        ours = {frozenset(dec.kept[t]) for t in dec.faces}
        survivors = np.full(mapping.max() + 1, -1)
        survivors[mapping[dec.kept]] = dec.kept
        theirs = {frozenset(survivors[t]) for t in tri}
        assert ours == theirs
    # and the ghost frames are a selection of the full frames
    G = dec.ghost_frames(X)
    assert np.array_equal(G[7], X[7, dec.kept])


def test_closest_points_on_triangles_against_brute_force():
    rng = np.random.default_rng(3)
    a, b, c = (rng.normal(size=(500, 3)) for _ in range(3))
    p = rng.normal(size=(500, 3)) * 2
    w, d2 = closest_points_on_triangles(p, a, b, c)
    assert (w >= -1e-12).all() and np.allclose(w.sum(axis=1), 1.0)
    s, t = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 201))
    inside = (s + t) <= 1
    s, t = s[inside], t[inside]
    for i in range(0, 500, 25):
        pts = a[i] + s[:, None] * (b[i] - a[i]) + t[:, None] * (c[i] - a[i])
        brute = ((pts - p[i]) ** 2).sum(axis=1).min()
        assert d2[i] <= brute + 1e-12 and d2[i] >= brute - 1e-3 * (1 + brute)
    # degenerate triangles give finite answers
    w, d2 = closest_points_on_triangles(p[:3], a[:3], a[:3], a[:3])
    assert np.isfinite(w).all() and np.allclose(d2, ((p[:3] - a[:3]) ** 2).sum(axis=1))


def test_prolongation_reproduces_the_ghost_and_sums_to_one(refined):
    from spectramesh.geometry.simplify import qem_decimation

    X, F = refined.vertices, refined.faces
    dec = qem_decimation(X[0], F, 400)
    corr = ghost_correspondence(X[0], F, dec.kept, dec.faces)
    P = corr.P
    np.testing.assert_allclose(P.sum(axis=1).A1, 1.0, atol=1e-12)
    np.testing.assert_array_equal((P @ X[0, dec.kept])[dec.kept], X[0, dec.kept])
    assert (corr.face_triangle >= 0).all()
    # the ghost surface sampled at the full vertices is close to the full surface
    gap = np.linalg.norm(P @ X[0, dec.kept] - X[0], axis=1)
    assert gap.max() < 0.1 * metrics.bbox_diagonal(X[:1])


# --------------------------------------------------------------------------- codec


def test_ghost_round_trip_keeps_order_and_error(refined, coded):
    stream, st = coded
    out = spectramesh.decode(stream, workers=1)
    assert np.array_equal(out.faces, refined.faces)
    assert out.vertices.shape == refined.vertices.shape
    kg = metrics.kg_error(refined.vertices, out.vertices)
    assert abs(kg - st["reached"]["kg"]) < 1e-9 * max(kg, 1)  # the encoder ran the decoder
    assert st["ghost"]["floor_kg"] <= kg < 2.0
    # vertex order: each decoded vertex is near its own original (not a neighbour's)
    err = np.linalg.norm(out.vertices - refined.vertices, axis=2)
    assert err.max() < 0.05 * metrics.bbox_diagonal(refined.vertices)
    # the detail key-frames decode to themselves
    for f in st["ghost"]["detail_keyframes"]:
        assert np.abs(out.vertices[f] - refined.vertices[f]).max() < 1e-3
    info = spectramesh.codec.stream_info(stream)
    assert info["vertices"] == refined.n_vertices and info["ghost"]["vertices"] < 500
    assert abs(info["bpvf"] - 8 * len(stream) / refined.vertices[..., 0].size) < 1e-12


def test_ghost_decode_is_identical_on_one_and_two_threads(refined):
    from threadpoolctl import threadpool_limits

    data = ghost_mod.encode_ghost(refined, 400, details=2, tool="vertex", pca_step=5e-4,
                                  workers=1)
    a = spectramesh.decode(data, workers=1).vertices
    b = spectramesh.decode(data, workers=2).vertices
    np.testing.assert_array_equal(a, b)
    with threadpool_limits(limits=2):
        c = spectramesh.decode(data, workers=1).vertices
    np.testing.assert_array_equal(a, c)
    # the encoder is deterministic too, whatever its worker count
    assert ghost_mod.encode_ghost(refined, 400, details=2, tool="vertex", pca_step=5e-4,
                                  workers=2) == data


def test_ghost_partial_and_streaming_decode_agree(stream):
    from spectramesh.codec import decode_frames

    full = spectramesh.decode(stream, workers=1).vertices
    part = spectramesh.decode(stream, frames=[9, 2, 2], workers=1).vertices
    np.testing.assert_allclose(part, full[[9, 2, 2]], atol=1e-12)
    seen = dict(decode_frames(stream))
    assert sorted(seen) == list(range(full.shape[0]))
    for f, X in seen.items():
        np.testing.assert_allclose(X, full[f], atol=1e-9)


def test_ghost_rate_control_meets_the_full_resolution_target(refined):
    stats: dict = {}
    data = spectramesh.encode(refined, ghost=400, target_kg=1.5, stats=stats, workers=1)
    kg = metrics.kg_error(refined.vertices, spectramesh.decode(data, workers=1).vertices)
    assert stats["target_met"] and kg <= 1.5
    assert abs(kg - stats["reached"]["kg"]) < 1e-9 * max(kg, 1)
    from spectramesh.cli.codec import plan_text

    assert "ghost" in plan_text(stats)


def test_ghost_choice_is_automatic_above_the_threshold(coarse):
    assert ghost_mod.ghost_target(None, ghost_mod.AUTO_GHOST_VERTICES) == 0
    assert ghost_mod.ghost_target(None, ghost_mod.AUTO_GHOST_VERTICES + 1) == \
        ghost_mod.DEFAULT_GHOST_VERTICES
    assert ghost_mod.ghost_target(True, 10 ** 6) == ghost_mod.DEFAULT_GHOST_VERTICES
    assert ghost_mod.ghost_target(True, 1000) == 250  # a quarter of a small mesh
    assert ghost_mod.ghost_target(False, 10 ** 6) == 0
    assert ghost_mod.ghost_target(0, 10 ** 6) == 0
    with pytest.raises(UsageError):
        ghost_mod.ghost_target(900, 1000)
    with pytest.raises(UsageError):
        ghost_mod.ghost_target(-3, 1000)
    stats: dict = {}
    spectramesh.encode(coarse, tool="vertex", stats=stats)  # small: no ghost
    assert "ghost" not in stats


def test_damaged_ghost_streams_raise_format_errors(stream):
    from spectramesh.bitstream import SectionTag, read_container, write_container

    for cut in (10, len(stream) // 3, len(stream) - 1):
        with pytest.raises(FormatError):
            spectramesh.decode(stream[:cut], workers=1)
    _, sections = read_container(stream)
    payload = bytearray(next(mv for t, mv in sections if t == SectionTag.GHOST))
    bad = payload.copy()
    bad[1] |= 0x80  # a reserved flag
    reseal = [(t, bytes(bad) if t == SectionTag.GHOST else bytes(mv)) for t, mv in sections]
    with pytest.raises(FormatError):
        spectramesh.decode(write_container(None, reseal), workers=1)
    bad = payload.copy()
    bad[0] = 7  # an unknown layout
    reseal = [(t, bytes(bad) if t == SectionTag.GHOST else bytes(mv)) for t, mv in sections]
    with pytest.raises(FormatError):
        spectramesh.decode(write_container(None, reseal), workers=1)
    # a ghost stream with a section that belongs to the inner stream
    extra = [(t, bytes(mv)) for t, mv in sections] + [(SectionTag.MOTION, b"\x00")]
    with pytest.raises(FormatError):
        spectramesh.decode(write_container(None, extra), workers=1)


def test_ghost_ritz_basis_is_canonical_and_close_to_the_exact_one(refined):
    from threadpoolctl import threadpool_limits

    from spectramesh.geometry.laplacian import massmatrix
    from spectramesh.geometry.simplify import qem_decimation
    from spectramesh.spectral import SpectralBasis
    from spectramesh.spectral.twolevel import ghost_ritz_basis

    V, F = refined.vertices[0], refined.faces
    dec = qem_decimation(V, F, 1200)
    lam, U = ghost_ritz_basis(V, F, dec.kept, dec.faces, 60)
    m = massmatrix(V, F).diagonal()
    np.testing.assert_allclose(U.T @ (m[:, None] * U), np.eye(60), atol=1e-9)
    with threadpool_limits(limits=2):
        lam2, U2 = ghost_ritz_basis(V, F, dec.kept, dec.faces, 60)
    np.testing.assert_array_equal(U, U2)
    exact = SpectralBasis(V, F, 60)
    assert (lam >= exact.evals - 1e-9 * exact.evals.max()).all()  # Ritz values lie above
    assert lam[-1] < 1.2 * exact.evals[-1]
    # the low-pass of another frame is about as good as the exact basis's
    X = refined.vertices[5]
    err = lambda B: np.sqrt((((X - B @ (B.T @ (m[:, None] * X))) ** 2).sum(1) * m).sum())
    assert err(U) < 1.1 * err(exact.U)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_cli_decode_writes_point_caches_frame_by_frame(tmp_path, refined, stream, ext):
    from spectramesh import io
    from spectramesh.cli.commands import main

    src = tmp_path / "s.smsh"
    src.write_bytes(stream)
    out = tmp_path / f"s.{ext}"
    assert main(["-q", "decode", str(src), "-o", str(out)]) == 0
    back = io.read(out, faces=refined.faces)
    full = spectramesh.decode(stream, workers=1)
    np.testing.assert_allclose(back.vertices, full.vertices.astype(np.float32), rtol=0,
                               atol=1e-6 * metrics.bbox_diagonal(full.vertices))
    part = tmp_path / f"p.{ext}"
    assert main(["-q", "decode", str(src), "-o", str(part), "--frames", "3:7"]) == 0
    assert io.read(part, faces=refined.faces).n_frames == 4
    assert main(["-q", "decode", str(src), "-o", str(part)]) != 0  # exists: not clobbered


def test_ghost_with_any_face_order_codes_the_same_faces(refined):
    stats: dict = {}
    data = spectramesh.encode(refined, ghost=400, tool="vertex", pca_step=5e-4,
                              any_face_order=True, stats=stats, workers=1)
    out = spectramesh.decode(data, workers=1)
    canon = lambda F: sorted(tuple(np.roll(t, -int(np.argmin(t)))) for t in F)
    assert canon(out.faces) == canon(refined.faces)
    kg = metrics.kg_error(refined.vertices, out.vertices)
    assert abs(kg - stats["reached"]["kg"]) < 1e-9 * max(kg, 1)
    info = spectramesh.codec.stream_info(data)
    assert info["sections"]["CONNECTIVITY"]["bytes"] < 0.9 * spectramesh.codec.stream_info(
        spectramesh.encode(refined, ghost=400, tool="vertex", pca_step=5e-4, workers=1)
    )["sections"]["CONNECTIVITY"]["bytes"]


def test_ghost_stream_declaring_a_huge_mesh_is_refused_before_allocating(stream):
    from spectramesh.bitstream import SectionTag, read_container, write_container
    from spectramesh.codec.params import read_params, write_params

    _, sections = read_container(stream)
    p = read_params(next(mv for t, mv in sections if t == SectionTag.PARAMS))
    from dataclasses import replace

    # below the output limit (frames x vertices x 3 <= 2**32), above what the bytes justify
    huge = replace(p, n_vertices=1 << 24, n_frames=60)
    assert 60 * (1 << 24) > (1 << 16) * len(stream)
    out = [(t, write_params(huge) if t == SectionTag.PARAMS else bytes(mv))
           for t, mv in sections]
    with pytest.raises(FormatError, match="expansion limit"):
        spectramesh.decode(write_container(None, out), workers=1)


def test_report_of_a_ghost_stream(tmp_path, refined, stream):
    from spectramesh.htmlreport.data import report_data

    data = report_data(refined, stream)
    assert abs(sum(v.sum() for v in data.bits.values()) - 8 * len(stream)) < 1e-6 * len(stream)
    assert data.figures["kg"] < 2.0


def test_ghost_stream_obeys_the_decoder_limits(refined, stream):
    from spectramesh.codec import decode_frames
    from spectramesh.errors import DecodeLimitError

    n = refined.n_vertices
    with pytest.raises(DecodeLimitError, match="--max-vertices"):
        spectramesh.decode(stream, max_vertices=n - 1)
    with pytest.raises(DecodeLimitError, match="--max-vertices"):
        next(decode_frames(stream, max_vertices=n - 1))
    with pytest.raises(DecodeLimitError, match="memory"):
        spectramesh.decode(stream, max_memory="1M")
    assert spectramesh.decode(stream, max_vertices=n).n_vertices == n


def test_ghost_stream_info_reports_the_full_decode_cost(refined, stream):
    from spectramesh.codec import stream_info

    cost = stream_info(stream)["decode_cost"]
    assert cost["vertices"] == refined.n_vertices
    assert cost["frames_x_vertices"] == refined.n_frames * refined.n_vertices
    assert cost["within_default_limits"] is True
    assert cost["memory_bytes"] > 48 * refined.n_frames * refined.n_vertices
