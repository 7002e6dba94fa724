"""Tests of spectramesh.coding.keyframes: closed-loop key-frames on a common grid."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_file
from spectramesh.bitstream.primitives import ByteWriter
from spectramesh.coding import entropy
from spectramesh.coding.connectivity import decode_connectivity, encode_connectivity
from spectramesh.coding.keyframes import (
    KeyframeMode,
    coding_order,
    decode_keyframes,
    dequantize,
    encode_keyframes,
    legacy_coding_order,
    quantization_grid,
    write_keyframes,
)
from spectramesh.errors import FormatError, InputError, NonFiniteError
from spectramesh.samples import synthetic
from test_connectivity import MESHES, _shuffled


def _keys(V, F, J=3, seed=0):
    if J == 1:
        return V[None].copy()
    return synthetic.bend_animation(V, F, frames=J, seed=seed).vertices


def _step(keys, bits):
    return quantization_grid(keys, bits)[1]


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("shuffle", [False, True])
def test_round_trip_on_the_grid(name, shuffle):
    V, F = MESHES[name]
    if shuffle:
        V, F = _shuffled(V, F, seed=3)
    keys = _keys(V, F, J=3)
    data, dec = encode_keyframes(keys, F, bits=12)
    out = decode_keyframes(data, F, len(V))
    assert out.dtype == np.float64 and out.shape == keys.shape
    assert np.array_equal(out, dec)  # bit-identical, not just close
    step = _step(keys, 12)
    assert np.abs(dec - keys).max() <= 0.5 * step * (1 + 1e-9)


def test_full_static_chain_restores_faces_and_order():
    """Connectivity + key-frames of a shuffled mesh: the caller's labels come back."""
    V, F = _shuffled(*synthetic.bumpy_sphere(2), seed=5)
    keys = _keys(V, F, J=2)
    conn = encode_connectivity(F, len(V))
    data, dec = encode_keyframes(keys, F)
    G = decode_connectivity(conn, len(V))
    np.testing.assert_array_equal(G, F)
    out = decode_keyframes(data, G, len(V))
    assert np.array_equal(out, dec)
    # vertex i of the output is vertex i of the input
    assert np.abs(out - keys).max() <= 0.5 * _step(keys, 12) * (1 + 1e-9)


def test_unreferenced_vertex_and_single_keyframe():
    V, F = synthetic.grid(6, 6)
    V = np.vstack([V, [[5.0, -2.0, 1.0], [0.0, 0.0, 3.0]]])  # two unused vertices
    data, dec = encode_keyframes(V, F, bits=10)  # (V,3) is one key-frame
    assert dec.shape == (1, len(V), 3)
    out = decode_keyframes(data, F, len(V))
    assert np.array_equal(out, dec)
    assert np.abs(out[0] - V).max() <= 0.5 * _step(V, 10) * (1 + 1e-9)


def test_traversal_covers_every_vertex_once_and_depends_backwards():
    V, F = MESHES["non_manifold"]
    n = len(V) + 2
    tr = coding_order(F, n)
    order = tr.order
    assert np.array_equal(np.sort(order), np.arange(n))
    wave = np.empty(n + 1, dtype=np.int64)
    wave[n] = -1  # the virtual vertex
    for i, w in enumerate(tr.waves):
        wave[w] = i
    k = np.diff(tr.indptr)
    assert (k >= 1).all()  # every vertex has a prediction
    owner = np.repeat(np.arange(n), k)
    for dep in tr.terms.T:
        assert (wave[dep] < wave[owner]).all()


def test_multi_parallelogram_beats_one():
    """The greedy traversal predicts better than format 1.0's breadth-first one."""
    V, F = synthetic.bumpy_sphere(3)
    q = np.rint(V / quantization_grid(V, 12)[1]).astype(np.int64)
    cost = {}
    for name, order_of in (("greedy", coding_order), ("bfs", legacy_coding_order)):
        tr = order_of(F, len(V))
        r = (q - tr.predict(q))[tr.order]
        assert np.array_equal(tr.reconstruct(q - tr.predict(q)), q)
        cost[name] = sum(entropy.code_length_bits(r[:, c]) for c in range(3))
    assert cost["greedy"] < 0.97 * cost["bfs"]


def test_format_1_0_payload_still_decodes():
    """A method-0 payload (bits byte first, breadth-first traversal) decodes exactly."""
    V, F = synthetic.bumpy_sphere(2)
    keys = _keys(V, F, J=2)
    bits = 12
    origin, step = quantization_grid(keys, bits)
    q = np.clip(np.rint((keys - origin) / step), 0, (1 << bits) - 1).astype(np.int64)
    tr = legacy_coding_order(F, len(V))
    w = ByteWriter()
    w.u8(bits).varint(len(keys))
    for x in origin:
        w.f64(float(x))
    w.f64(step)
    for j in range(len(keys)):  # INTRA, then DELTA
        r = (q[j] - tr.predict(q[j]) if j == 0 else q[j] - q[j - 1])[tr.order]
        w.u8(KeyframeMode.INTRA if j == 0 else KeyframeMode.DELTA)
        entropy.write_bands(w, list(r.T))
    out = decode_keyframes(w.getvalue(), F, len(V))
    assert np.array_equal(out, dequantize(q, origin, step))


@pytest.mark.parametrize("bits", [8, 12, 16])
def test_error_bound_and_cost_grow_with_bits(bits):
    V, F = synthetic.bumpy_sphere(3)
    keys = _keys(V, F, J=2)
    data, dec = encode_keyframes(keys, F, bits=bits)
    assert np.abs(dec - keys).max() <= 0.5 * _step(keys, bits) * (1 + 1e-9)
    if bits > 8:
        assert len(data) > len(encode_keyframes(keys, F, bits=bits - 4)[0])


def test_later_keyframes_predicted_from_the_previous():
    V, F = synthetic.bumpy_sphere(3)
    keys = _keys(V, F, J=3)
    keys[2] = keys[1] + 1e-6  # almost the same pose: prediction must make it ~free
    chosen = encode_keyframes(keys, F)[0]
    w = ByteWriter()
    write_keyframes(w, keys, F, modes=[KeyframeMode.INTRA] * 3)
    assert len(chosen) < len(w)
    w2 = ByteWriter()
    write_keyframes(w2, keys[:2], F)
    assert len(chosen) - len(w2) < 0.1 * len(V)  # < ~1 bit per vertex for key-frame 2


def test_deterministic():
    V, F = synthetic.bumpy_sphere(2)
    keys = _keys(V, F)
    a, da = encode_keyframes(keys, F)
    b, db = encode_keyframes(keys.copy(), F.copy())
    assert a == b and np.array_equal(da, db)


def test_scale_invariance_of_the_relative_error():
    V, F = synthetic.bumpy_sphere(2)
    for s in (1e-8, 1.0, 1e8):
        keys = _keys(V, F) * s
        data, dec = encode_keyframes(keys, F)
        assert np.array_equal(decode_keyframes(data, F, len(V)), dec)
        assert np.abs(dec - keys).max() <= 0.5 * _step(keys, 12) * (1 + 1e-9)


def test_constant_positions():
    V, F = synthetic.grid(4, 4)
    keys = np.ones((2, len(V), 3))
    data, dec = encode_keyframes(keys, F)
    assert np.array_equal(dec, keys)
    assert np.array_equal(decode_keyframes(data, F, len(V)), dec)


def test_bad_input():
    V, F = synthetic.grid(4, 4)
    bad = V.copy()
    bad[3, 1] = np.nan
    with pytest.raises(NonFiniteError):
        encode_keyframes(bad, F)
    with pytest.raises(InputError):
        encode_keyframes(V, F, bits=2)
    with pytest.raises(InputError):
        encode_keyframes(V[:5], F)  # faces refer to vertices that do not exist
    with pytest.raises(InputError):
        write_keyframes(ByteWriter(), V, F, modes=[KeyframeMode.DELTA])


def test_truncated_and_corrupt_raise_format_errors():
    V, F = synthetic.bumpy_sphere(1)
    data, _ = encode_keyframes(_keys(V, F, J=2), F)
    for cut in range(len(data)):
        with pytest.raises(FormatError):
            decode_keyframes(data[:cut], F, len(V))
    with pytest.raises(FormatError):
        decode_keyframes(data + b"\0", F, len(V))
    rng = np.random.default_rng(2)
    for _ in range(200):
        b = bytearray(data)
        b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
        try:
            out = decode_keyframes(bytes(b), F, len(V))
        except FormatError:
            continue
        assert out.shape[1:] == (len(V), 3)


@pytest.mark.parametrize("rel,frames", [("horse_gallop/horse_gallop.npz", [0, 12]),
                                        ("chicken_crossing/chicken_crossing.npz", [0, 200])])
def test_real_sequences(rel, frames):
    d = np.load(shared_file(rel))
    F = d["faces"].astype(np.int64)
    keys = d["vertices"][frames].astype(np.float64)
    n = keys.shape[1]
    conn = encode_connectivity(F, n)
    data, dec = encode_keyframes(keys, F)
    G = decode_connectivity(conn, n)
    out = decode_keyframes(data, G, n)
    np.testing.assert_array_equal(G, F)
    assert np.array_equal(out, dec)
    assert np.abs(dec - keys).max() <= 0.5 * _step(keys, 12) * (1 + 1e-9)
    # measured: horse 14.9 + 22.5, chicken 27.2 + 33.9 bits per vertex (2 key-frames)
    assert (len(conn) + len(data)) * 8 / n < 68  # (speed: make bench, not a timed test)
