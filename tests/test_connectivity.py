"""Tests of spectramesh.coding.connectivity: the face array comes back exactly."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_file
from spectramesh.bitstream.primitives import ByteWriter
from spectramesh.coding import connectivity as conn
from spectramesh.coding.connectivity import (
    connectivity_vertex_count,
    decode_connectivity,
    encode_connectivity,
)
from spectramesh.errors import FaceIndexError, FormatError, InputError
from spectramesh.samples import synthetic


def _shuffled(V, F, seed=0):
    """The same mesh with vertex labels, face order and first corners all permuted."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))  # new label of old vertex i
    G = perm[F][rng.permutation(len(F))]
    shift = rng.integers(0, 3, len(G))
    G = np.take_along_axis(G, (np.arange(3)[None] + shift[:, None]) % 3, axis=1)
    Vn = np.empty_like(V)
    Vn[perm] = V
    return Vn, G


def _two_components():
    V1, F1 = synthetic.icosphere(1)
    V2, F2 = synthetic.grid(5, 4)
    return np.vstack([V1, V2 + 3.0]), np.vstack([F1, F2 + len(V1)])


def _non_manifold():
    """A grid with a fin: three triangles on one edge, and a bowtie vertex."""
    V, F = synthetic.grid(4, 4)
    e0, e1 = F[0, 0], F[0, 1]
    V = np.vstack([V, [[0.5, 0.0, 1.0], [2.0, 2.0, 0.0], [2.5, 2.0, 0.0]]])
    n = len(V)
    fin = [[e0, e1, n - 3], [e1, e0, n - 3]]  # both orientations of the fin's edge
    bowtie = [[15, n - 2, n - 1]]  # touches the grid at one vertex only
    return V, np.vstack([F, fin, bowtie]).astype(np.int64)


MESHES = {
    "bumpy_sphere": synthetic.bumpy_sphere(2),
    "grid": synthetic.grid(7, 5),
    "two_components": _two_components(),
    "non_manifold": _non_manifold(),
    "torus": synthetic.torus(12, 6),
}


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("shuffle", [False, True])
def test_round_trip_exact(name, shuffle):
    V, F = MESHES[name]
    if shuffle:
        V, F = _shuffled(V, F, seed=len(name))
    data = encode_connectivity(F, len(V))
    G = decode_connectivity(data, len(V))
    assert G.dtype == np.int64
    np.testing.assert_array_equal(G, F)
    assert connectivity_vertex_count(data) == len(V)


def test_rotated_corners_and_reversed_faces():
    V, F = synthetic.bumpy_sphere(2)
    F = F.copy()
    F[::3] = F[::3][:, [1, 2, 0]]
    F[1::5] = F[1::5][:, ::-1]  # inconsistent orientation too
    np.testing.assert_array_equal(decode_connectivity(encode_connectivity(F, len(V))), F)


def test_unreferenced_and_degenerate():
    V, F = synthetic.grid(5, 5)
    # vertex 0 and the last three are never used; a repeated face and a degenerate one
    F = F[(F != 0).all(axis=1)]
    F = np.vstack([F, F[:2], [[3, 3, 7]]])
    n = len(V) + 3
    np.testing.assert_array_equal(decode_connectivity(encode_connectivity(F, n), n), F)


def test_deterministic_and_coherent_order_is_cheap():
    V, F = synthetic.grid(30, 30)  # numbered row by row: locally coherent
    a = encode_connectivity(F, len(V))
    assert a == encode_connectivity(F.copy(), len(V))
    _, G = _shuffled(V, F)
    shuffled = encode_connectivity(G, len(V))
    # a coherent order codes well below a random one (which needs ~log2 V per corner)
    assert len(a) < 0.6 * len(shuffled)


def _symbols(F, n):
    """The vertex symbols the encoder emits for F (all corner and x bands)."""
    enc = conn._Encoder(n)
    for face in np.asarray(F).tolist():
        enc.face(face)
    bands = enc.finish()[2]
    return [s for b in bands[conn._X:conn._FAR] for s in b]


@pytest.mark.parametrize("walk", [False, True])
@pytest.mark.parametrize("mode", range(conn.N_FAR_MODES))
def test_every_value_mode_decodes(mode, walk):
    """Whatever mode the encoder picks for FAR / NEW values, and with walks, it decodes."""
    V, F = _shuffled(*synthetic.bumpy_sphere(2), seed=11)
    w = ByteWriter()
    force = ([mode] * conn._ROLES, [mode % conn.N_NEW_MODES] * conn._ROLES, walk)
    conn._write(w, F, len(V), force=force)
    np.testing.assert_array_equal(decode_connectivity(w.getvalue(), len(V)), F)


def test_symbols_for_odd_meshes():
    """Closed fans referenced again (FARX), repeated corners (D*), walks: all exact."""
    V, F = synthetic.icosphere(2)
    n = len(V)
    # a closed sphere, then again faces of vertices whose fans are closed, then
    # degenerate faces
    G = np.vstack([F, F[:7][:, ::-1], [[5, 5, 9], [9, 9, 9], [3, 8, 8]]])
    syms = _symbols(G, n)
    assert conn.FARX in syms and conn.D0 in syms and conn.D1 in syms
    np.testing.assert_array_equal(decode_connectivity(encode_connectivity(G, n), n), G)


def test_random_face_arrays():
    """Arbitrary integer triples (any repeats, any orientation) come back exactly."""
    rng = np.random.default_rng(7)
    for _ in range(60):
        n = int(rng.integers(1, 40))
        F = rng.integers(0, n, size=(int(rng.integers(0, 60)), 3))
        extra = int(rng.integers(0, 3))
        data = encode_connectivity(F, n + extra)
        G = decode_connectivity(data, n + extra, len(F))
        assert G.shape == (len(F), 3)
        np.testing.assert_array_equal(G, F)


def test_empty_face_list():
    data = encode_connectivity(np.zeros((0, 3), dtype=np.int64), 4)
    G = decode_connectivity(data, 4, 0)
    assert G.shape == (0, 3) and G.dtype == np.int64


def test_frozen_stream_connectivity_decodes():
    """The frozen 1.0 stream's connectivity decodes to its stored faces, and every
    truncation of it is refused."""
    from pathlib import Path

    from spectramesh.bitstream import SectionTag, read_container

    fixtures = Path(__file__).parent / "fixtures"
    data = (fixtures / "v1_0_bend.smsh").read_bytes()
    expected = np.load(fixtures / "v1_0_bend_decoded.npz")["faces"]
    (payload,) = [mv for tag, mv in read_container(data)[1] if tag == SectionTag.CONNECTIVITY]
    assert payload[0] == conn.METHOD_GATED
    G = decode_connectivity(payload)
    np.testing.assert_array_equal(G, expected)
    for cut in range(0, len(payload), 7):
        with pytest.raises(FormatError):
            decode_connectivity(payload[:cut])


def test_bad_input():
    with pytest.raises(FaceIndexError):
        encode_connectivity(np.array([[0, 1, 5]]), 5)
    with pytest.raises(InputError):
        encode_connectivity(np.zeros((3, 4), dtype=np.int64), 5)


def test_truncated_and_corrupt_raise_format_errors():
    V, F = synthetic.bumpy_sphere(1)
    data = encode_connectivity(F, len(V))
    for cut in range(len(data)):
        with pytest.raises(FormatError):
            decode_connectivity(data[:cut], len(V))
    with pytest.raises(FormatError):
        decode_connectivity(data + b"\0", len(V))
    with pytest.raises(FormatError):
        decode_connectivity(data, len(V) + 1)
    with pytest.raises(FormatError):
        decode_connectivity(data, n_faces=len(F) + 1)
    rng = np.random.default_rng(1)
    for _ in range(300):  # flipped bytes: a FormatError or some face array, nothing else
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
        try:
            G = decode_connectivity(bytes(b))
        except FormatError:
            continue
        assert G.ndim == 2 and G.shape[1] == 3


@pytest.mark.parametrize("rel,bound", [
    ("horse_gallop/horse_gallop.npz", 17.0),  # measured 14.9 bits per vertex
    ("chicken_crossing/chicken_crossing.npz", 30.0),  # 27.3 (open, 41 components)
    ("cesium_man/cesium_man.npz", 16.5),  # 14.3 (UV seams, 138 components)
])
def test_real_faces_exact_and_size(rel, bound):
    d = np.load(shared_file(rel))
    F = d["faces"].astype(np.int64)
    n = d["vertices"].shape[1]
    data = encode_connectivity(F, n)
    np.testing.assert_array_equal(decode_connectivity(data, n), F)
    assert len(data) * 8 / n < bound
    # the caller's order is what costs: a canonical one (faces sorted) would not be
    # cheaper to the point of hiding a broken predictor
    _, G = _shuffled(np.zeros((n, 3)), F, seed=2)
    assert len(data) < 0.7 * len(encode_connectivity(G, n))
