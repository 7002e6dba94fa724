"""Tests of connectivity method 2 (spectramesh.coding.conquest): the same oriented faces
come back, in the coder's order, with the caller's vertex numbering."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from conftest import shared_file
from spectramesh.bitstream.primitives import ByteReader, ByteWriter
from spectramesh.coding import conquest
from spectramesh.coding.connectivity import (
    METHOD_ANY_ORDER,
    connectivity_vertex_count,
    decode_connectivity,
    encode_connectivity,
    encode_connectivity_any_order,
)
from spectramesh.errors import FaceIndexError, FormatError, InputError
from spectramesh.samples import synthetic


def _oriented_set(F) -> Counter:
    """The multiset of faces, each rotated to start at its smallest index (a flip stays a
    different face)."""
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    r = np.argmin(F, axis=1)
    G = np.take_along_axis(F, (np.arange(3)[None] + r[:, None]) % 3, axis=1)
    return Counter(map(tuple, G.tolist()))


def _round_trip(F, n) -> tuple[bytes, np.ndarray]:
    """Code ``F``, check the decoded faces against the input and the encoder's array."""
    data, G = encode_connectivity_any_order(F, n)
    assert data[0] == METHOD_ANY_ORDER
    H = decode_connectivity(data, n, len(F))
    assert H.dtype == np.int64 and H.shape == (len(F), 3)
    np.testing.assert_array_equal(H, G)  # the encoder knows the decoder's faces exactly
    assert _oriented_set(H) == _oriented_set(F)
    return data, H


def _shuffled(F, n, seed=0):
    """The same faces with labels, face order and first corners all permuted."""
    rng = np.random.default_rng(seed)
    G = rng.permutation(n)[F][rng.permutation(len(F))]
    shift = rng.integers(0, 3, len(G))
    return np.take_along_axis(G, (np.arange(3)[None] + shift[:, None]) % 3, axis=1)


def _voxel_surface(filled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of a set of unit voxels, two triangles per square, vertices welded.

    ``filled`` is a boolean (X, Y, Z) array; the outward orientation is consistent, so a
    solid with g tunnels gives a closed surface of genus g.
    """
    pad = np.pad(filled, 1)
    quads = []
    for axis in range(3):
        for sign in (1, -1):
            nb = np.roll(pad, -sign, axis=axis)
            for c in np.argwhere(pad & ~nb):
                # the square between cell c and its neighbour c + sign * e_axis
                u, w = [(axis + 1) % 3, (axis + 2) % 3]
                base = c.astype(float)
                base[axis] += 1 if sign > 0 else 0
                du, dw = np.eye(3)[u], np.eye(3)[w]
                q = [base, base + du, base + du + dw, base + dw]
                quads.append(q if sign > 0 else q[::-1])
    P = np.array(quads).reshape(-1, 3)
    V, idx = np.unique(P, axis=0, return_inverse=True)
    Q = idx.reshape(-1, 4)
    F = np.vstack([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]])
    return V, F.astype(np.int64)


def _double_torus():
    solid = np.ones((5, 3, 2), dtype=bool)
    solid[1, 1, :] = solid[3, 1, :] = False  # two tunnels
    return _voxel_surface(solid)


def _two_components():
    V1, F1 = synthetic.icosphere(1)
    V2, F2 = synthetic.grid(5, 4)
    return len(V1) + len(V2), np.vstack([F1, F2 + len(V1)])


def _non_manifold():
    """A grid with a fin (three faces on one edge, both orientations) and a bowtie."""
    V, F = synthetic.grid(4, 4)
    n = len(V)
    e0, e1 = F[0, 0], F[0, 1]
    fin = [[e0, e1, n], [e1, e0, n]]
    bowtie = [[15, n + 1, n + 2]]  # touches the grid at one vertex only
    return n + 3, np.vstack([F, fin, bowtie]).astype(np.int64)


def _odd_faces():
    """Degenerate faces, a repeated face, a face and its flip (a closed pillow), faces of
    a sphere flipped against their neighbours, unreferenced vertices."""
    V, F = synthetic.icosphere(1)
    F = F.copy()
    F[::5] = F[::5, ::-1]  # inconsistent orientation
    n = len(V) + 4
    extra = [[3, 3, 7], [9, 9, 9], [1, 2, 1], F[10], F[10], F[11][::-1],
             [n - 3, n - 2, n - 1], [n - 2, n - 3, n - 1]]
    return n + 2, np.vstack([F, extra]).astype(np.int64)


def _soup():
    rng = np.random.default_rng(3)
    return 60, rng.permutation(60).reshape(20, 3)


MESHES = {
    "bumpy_sphere": (len(synthetic.bumpy_sphere(2)[0]), synthetic.bumpy_sphere(2)[1]),
    "grid": (35, synthetic.grid(7, 5)[1]),
    "torus": (72, synthetic.torus(12, 6)[1]),
    "double_torus": (len(_double_torus()[0]), _double_torus()[1]),
    "two_components": _two_components(),
    "non_manifold": _non_manifold(),
    "odd_faces": _odd_faces(),
    "soup": _soup(),
}


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("shuffle", [False, True])
def test_same_oriented_faces_come_back(name, shuffle):
    n, F = MESHES[name]
    if shuffle:
        F = _shuffled(F, n, seed=len(name))
    data, _ = _round_trip(F, n)
    assert connectivity_vertex_count(data) == n
    assert encode_connectivity(F, n, any_order=True) == data  # deterministic, one API


@pytest.mark.parametrize("rule", range(conquest.N_RULES))
@pytest.mark.parametrize("esc_mode", range(conquest.N_ESC_MODES))
def test_every_rule_and_mode_decodes(rule, esc_mode):
    """Whichever focus rule and ESC reference the encoder picks, the stream decodes."""
    n, F = _non_manifold()
    for G in (F, _shuffled(F, n, seed=rule + 3 * esc_mode)):
        w = ByteWriter()
        faces = conquest.write_any_order(w, G, n, rule=rule, esc_mode=esc_mode)
        data = w.getvalue()
        r = ByteReader(data)
        r.u8(), r.varint(), r.varint(), r.varint()
        assert (r.u8(), r.u8()) == (rule, esc_mode)
        H = decode_connectivity(data, n)
        np.testing.assert_array_equal(H, faces)
        assert _oriented_set(H) == _oriented_set(G)


def _operations(F, n, rule=conquest.SPIRAL) -> tuple[Counter, Counter]:
    """Counts of the kind symbols and of the label symbols the encoder emits."""
    enc = conquest._Encoder(conquest.virtual_mesh(F, n), n, rule)
    enc.run()
    kinds = Counter(x for b in enc.bands[conquest._KIND:conquest._OFFSET] for x in b)
    labels = Counter(x for b in enc.bands[conquest._LAB:conquest._ESC] for x in b)
    return kinds, labels


def test_the_machine_uses_every_operation():
    """Handles merge (one per handle), boundaries get dummies, non-manifold vertices
    reuse labels, and splits happen: each path is exercised (and decodes, above)."""
    n, F = MESHES["double_torus"]
    for rule in range(conquest.N_RULES):
        kinds, _ = _operations(F, n, rule)
        assert kinds[conquest.MERGE] == 2  # genus 2
    kinds, labels = _operations(*MESHES["non_manifold"][::-1])
    assert kinds[conquest.NEWD] >= 1 and labels[conquest.REUSE] >= 1
    kinds, _ = _operations(_shuffled(*MESHES["bumpy_sphere"][::-1], seed=1),
                           MESHES["bumpy_sphere"][0])
    assert kinds[conquest.SPLIT] >= 1


def test_virtual_mesh_is_a_closed_surface():
    """Every half-edge is glued to a different one in reverse, faces have three distinct
    virtual vertices, and the input faces come first, unchanged in their labels."""
    for n, F in MESHES.values():
        VF, twin, label, m = conquest.virtual_mesh(F, n)
        assert m == len(F)
        np.testing.assert_array_equal(label[VF[:m]], F)
        assert (twin[twin] == np.arange(len(twin))).all() and (twin != np.arange(len(twin))).all()
        h = np.arange(len(twin))
        nxt = h - h % 3 + (h % 3 + 1) % 3
        flat = VF.ravel()
        np.testing.assert_array_equal(flat[twin], flat[nxt])  # reversed
        np.testing.assert_array_equal(flat[nxt[twin]], flat)
        assert (VF[:, 0] != VF[:, 1]).all() and (VF[:, 1] != VF[:, 2]).all() \
            and (VF[:, 0] != VF[:, 2]).all()
        assert (label[VF[m:]] < 0).any(axis=1).all()  # every added face has a dummy


def test_labels_in_traversal_order_cost_nothing():
    """Renumbered in the order the decoder meets them, a closed sphere costs only its
    connectivity: near the valence entropy, about 2 bits per vertex."""
    V, F = synthetic.bumpy_sphere(3)
    n = len(V)
    _, G = _round_trip(_shuffled(F, n, seed=5), n)
    first = dict.fromkeys(G.ravel().tolist())
    relabel = np.empty(n, dtype=np.int64)
    relabel[list(first)] = np.arange(n)
    data, _ = _round_trip(relabel[G], n)
    assert len(data) * 8 / n < 2.5
    # the shuffled labels themselves cost about log2(n!) / n bits
    shuffled, _ = encode_connectivity_any_order(_shuffled(F, n, seed=5), n)
    assert len(shuffled) * 8 / n > np.log2(n) - 2


def test_coherent_grid_beats_the_exact_order():
    """A row-major grid given in a poor face order: method 1 pays for the order, method 2
    does not."""
    _, F = synthetic.grid(40, 40)
    F = F[np.random.default_rng(0).permutation(len(F))]
    assert len(encode_connectivity(F, 1600, any_order=True)) \
        < 0.5 * len(encode_connectivity(F, 1600))


def test_random_face_arrays():
    """Arbitrary integer triples (any repeats, any orientation): the same multiset."""
    rng = np.random.default_rng(7)
    for _ in range(150):
        n = int(rng.integers(1, 30))
        F = rng.integers(0, n, size=(int(rng.integers(0, 50)), 3))
        _round_trip(F, n + int(rng.integers(0, 3)))


def test_small_cases():
    _round_trip(np.zeros((0, 3), dtype=np.int64), 4)
    _round_trip(np.array([[0, 0, 0]]), 1)
    _round_trip(np.array([[2, 0, 1]]), 3)
    _round_trip(np.array([[0, 1, 2], [0, 2, 1]]), 5)


def test_bad_input():
    with pytest.raises(FaceIndexError):
        encode_connectivity_any_order(np.array([[0, 1, 5]]), 5)
    with pytest.raises(InputError):
        encode_connectivity_any_order(np.zeros((3, 4), dtype=np.int64), 5)


def test_truncated_and_corrupt_raise_format_errors():
    n, F = MESHES["non_manifold"]
    data, _ = encode_connectivity_any_order(F, n)
    for cut in range(len(data)):
        with pytest.raises(FormatError):
            decode_connectivity(data[:cut], n)
    with pytest.raises(FormatError):
        decode_connectivity(data + b"\0", n)
    with pytest.raises(FormatError):
        decode_connectivity(data, n + 1)
    with pytest.raises(FormatError):
        decode_connectivity(data, n_faces=len(F) + 1)
    rng = np.random.default_rng(1)
    for _ in range(400):  # flipped bits: a FormatError or some face array, nothing else
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
        try:
            G = decode_connectivity(bytes(b))
        except FormatError:
            continue
        assert G.ndim == 2 and G.shape[1] == 3 and G.dtype == np.int64


def _header(n: int, m: int, n_comp: int, rule: int, esc: int, sizes: list[int]) -> bytes:
    w = ByteWriter()
    w.u8(METHOD_ANY_ORDER).varint(n).varint(m).varint(n_comp).u8(rule).u8(esc)
    for s in sizes:
        w.varint(s)
    return w.getvalue()


def test_hostile_headers_are_refused_before_allocating():
    sizes = [0] * conquest.N_BANDS
    for bad in (_header(10, 4, 5, 0, 0, sizes),  # more components than faces
                _header(10, 4, 0, 0, 0, sizes),  # faces but no component
                _header(10, 4, 1, conquest.N_RULES, 0, sizes),
                _header(10, 4, 1, 0, conquest.N_ESC_MODES, sizes),
                _header(10, 4, 1, 0, 0, [81] + sizes[1:]),  # beyond 20 m + 6 per component
                _header(10, 1 << 23, 1, 0, 0, [1 << 60] + sizes[1:])):
        with pytest.raises(FormatError):
            decode_connectivity(bad)
    # counts that are plausible but whose bands are missing
    with pytest.raises(FormatError):
        decode_connectivity(_header(10, 4, 1, 0, 0, [3] + sizes[1:]))


@pytest.mark.parametrize("rel,bound", [
    ("horse_gallop/horse_gallop.npz", 7.5),  # measured 7.1 bits per vertex (method 1: 14.9)
    ("jump/jump.npz", 4.2),  # 3.9 (24.7): numbered row by row, the label order rule
    ("samba/samba.npz", 9.9),  # 9.4 (25.2): a numbering with little local order
    ("chicken_crossing/chicken_crossing.npz", 8.0),  # 7.6 (27.3): 41 parts, boundaries
    ("cesium_man/cesium_man.npz", 12.5),  # 11.8 (14.3): seams, 138 parts, bowties
])
def test_real_faces_same_set_and_size(rel, bound):
    d = np.load(shared_file(rel))
    F = d["faces"].astype(np.int64)
    n = d["vertices"].shape[1]
    data, _ = _round_trip(F, n)
    assert len(data) * 8 / n < bound
