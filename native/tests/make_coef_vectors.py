"""Write the COEFFICIENTS test vectors of the native decoder (tests/data/coef_*).

Each vector is a payload (``coef_NAME.bin``) beside a text file (``coef_NAME.txt``) of
``field value value ...`` lines: what the decoder is given (the cluster's bands, steps,
C_key, the block's shape, the mesh traversal) and what the Python decoder returns
(``expect``, ``repr`` floats). Kinds: ``tracks`` (coding/coefficients.py
decode_cluster_coefficients) and ``block`` (coding/trajectory.py decode_block). Rerun
(from the repository root) only to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_coef_vectors.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spectramesh.codec import encode
from spectramesh.codec.coders import ClusterState
from spectramesh.codec.decoder import Decoder
from spectramesh.codec.params import ClusterTool
from spectramesh.coding.coefficients import (
    Predictor,
    decode_cluster_coefficients,
    default_bands,
    default_steps,
    encode_cluster_coefficients,
)
from spectramesh.coding.keyframes import coding_order
from spectramesh.coding.trajectory import (
    BlockShape,
    Layout,
    SpatialCoder,
    decode_block,
    encode_block,
)
from spectramesh.errors import (
    CorruptStreamError,
    TrailingBytesError,
    TruncatedStreamError,
    UsageError,
)
from spectramesh.samples import synthetic

OUT = Path(__file__).resolve().parent / "data"


def _line(name, values) -> str:
    vals = np.asarray(values).ravel()
    if vals.dtype.kind == "f":
        return " ".join([name] + [repr(float(v)) for v in vals])
    return " ".join([name] + [str(int(v)) for v in vals])


#: smsh_status of each error class (native/include/smsh.h); 0: decodes.
_STATUS = [(TruncatedStreamError, 1), (CorruptStreamError, 5), (TrailingBytesError, 6),
           (UsageError, 8)]


def _status(decode, data: bytes) -> int:
    try:
        decode(data)
    except Exception as exc:  # noqa: BLE001 - classified below; anything else is a bug
        for cls, code in _STATUS:
            if isinstance(exc, cls):
                return code
        raise
    return 0


def _damage(decode, payload: bytes) -> dict:
    """The Python's error class of every prefix, and of bit flips: every bit of the
    first 64 bytes, then one bit (rotating) of every later byte."""
    prefix = [_status(decode, payload[:i]) for i in range(len(payload))]
    flips = []
    for i in range(len(payload)):
        for bit in range(8) if i < 64 else [i % 8]:
            b = bytearray(payload)
            b[i] ^= 1 << bit
            flips += [i, bit, _status(decode, bytes(b))]
    return {"prefix": prefix, "flips": flips}


def _write(name: str, payload: bytes, fields: dict, decode) -> None:
    fields = {**fields, **_damage(decode, payload)}
    (OUT / f"coef_{name}.bin").write_bytes(payload)
    lines = [_line(k, v) for k, v in fields.items()]
    (OUT / f"coef_{name}.txt").write_text("\n".join(lines) + "\n")
    print(name, len(payload), "bytes")


def _tracks(rng, n, K, predictors=None, *, scale=40.0, smooth=True):
    bands = default_bands(K)
    steps = default_steps(0.5, bands)
    t = np.arange(n)[:, None, None]
    if smooth:  # periodic, drifting tracks (every predictor has something to win)
        C = scale * np.sin(0.4 * t + rng.uniform(0, 6, (1, K, 3)))
        C = C / (1 + np.arange(K))[None, :, None]
        C = C + 0.3 * t * rng.normal(size=(1, K, 3)) + rng.normal(0, 0.3, (n, K, 3))
    else:
        C = rng.normal(0, scale, (n, K, 3))
    C_key = rng.normal(0, scale, (K, 3))
    data, _ = encode_cluster_coefficients(C, C_key, steps, bands, predictors=predictors)
    def decode(d):
        return decode_cluster_coefficients(d, C_key, steps, bands, n, K)

    expect = decode(data)
    return data, decode, {"kind": [0], "n": [n], "K": [K], "widths": np.diff(bands), "steps": steps,
                  "ckey": C_key, "expect": expect}


def _grid(w: int, h: int):
    F = []
    for y in range(h - 1):
        for x in range(w - 1):
            a = y * w + x
            F += [[a, a + 1, a + w], [a + 1, a + w + 1, a + w]]
    return np.array(F, dtype=np.int64)


def _block(rng, shape: BlockShape, layout, rank, step, weight_steps, Z):
    enc = encode_block(Z, shape, rank=rank, step=step, weight_steps=weight_steps, layout=layout)
    def decode(d):
        return decode_block(d, shape, weight_steps)

    expect = decode(enc.data)
    f = {"kind": [1], "units": [shape.units], "frames": [shape.frames],
         "mesh": [int(shape.spatial == SpatialCoder.MESH)], "mean": [int(shape.mean)],
         "wsteps": np.asarray(weight_steps, dtype=np.float64)}
    if shape.spatial == SpatialCoder.BANDS:
        f["bands"] = np.asarray(shape.bands)
    else:
        tr = shape.traversal
        f["wave_ptr"] = np.cumsum([0] + [len(w) for w in tr.waves])
        f["order"] = tr.order
        f["indptr"] = tr.indptr
        f["terms"] = tr.terms
    f["expect"] = expect
    return enc.data, decode, f


def _traversal_fields(tr) -> dict:
    return {"wave_ptr": np.cumsum([0] + [len(w) for w in tr.waves]), "order": tr.order,
            "indptr": tr.indptr, "terms": tr.terms}


def _cluster(data: bytes, j: int):
    """Cluster j of an encoded stream as the Python decoder sees it: ClusterState's
    inputs (C_key from its basis) and what it holds (``C``, or ``Y`` for VERTEX_PCA)."""
    dec = Decoder(data)
    task = dec.cluster_task(j)
    state = ClusterState(*task)
    _, key, _, info, payload, _, _, _ = task
    f = {"kind": [2], "tool": [int(info.tool)], "frames": [info.frames.size],
         "key_frame": [int(info.key_frame)], "k": [int(info.k)], "widths": np.diff(info.bands),
         "steps": np.asarray(info.steps, dtype=np.float64)}
    coded = info.coded_frames.size
    if info.tool == ClusterTool.VERTEX_PCA:
        f.update(_traversal_fields(key))
        f["expect"] = state.Y
        shape = BlockShape(int(info.k), max(1, coded), SpatialCoder.MESH, traversal=key,
                           mean=True)

        def decode(d):
            return decode_block(d, shape, info.steps)
    else:
        C_key = state.basis.project(key)
        f["ckey"] = C_key
        f["expect"] = state.C
        if info.tool == ClusterTool.SPECTRAL_PCA:
            shape = BlockShape(int(info.k), coded, SpatialCoder.BANDS, bands=info.bands)

            def decode(d):
                return decode_block(d, shape, info.steps)
        else:
            def decode(d):
                return decode_cluster_coefficients(d, C_key, info.steps, info.bands, coded,
                                                   int(info.k))
    return payload, decode, f


def _frozen():
    """tests/test_native.py's animation of the frozen fixtures (162 vertices, 10 frames)."""
    V, F = synthetic.bumpy_sphere(2, seed=3)
    return synthetic.bend_animation(V, F, frames=10, seed=3)


#: Streams of tests/test_native.py's recipes, and the cluster taken from each.
STREAMS = {
    "predictive": ({"clusters": 2, "bases": 40}, 1),
    "spectral_pca": ({"tool": "spectral", "clusters": 2, "bases": 40}, 0),
    "spectral_pca_shape": ({"tool": "spectral", "clusters": 2, "bases": 40, "rank": 4,
                            "layout": "shape"}, 1),
    "vertex_pca": ({"tool": "vertex"}, 0),
}


def main() -> None:
    OUT.mkdir(exist_ok=True)
    rng = np.random.default_rng(2107)
    for p in Predictor:
        data, dec, f = _tracks(rng, 11, 24, [p])
        _write(f"tracks_{p.name.lower()}", data, f, dec)
    data, dec, f = _tracks(rng, 30, 40)
    _write("tracks_mixed", data, f, dec)
    data, dec, f = _tracks(rng, 0, 9)
    _write("tracks_empty", data, f, dec)
    data, dec, f = _tracks(rng, 7, 5, [Predictor.LPC_TRACK], smooth=False, scale=1e6)
    _write("tracks_large", data, f, dec)

    # SPECTRAL_PCA: units = basis functions in the cluster's bands, Z = C - C_key
    K, n = 24, 13
    bands = default_bands(K)
    steps = default_steps(0.05, bands)
    t = np.arange(n)
    Z = np.sin(0.3 * t[None, None, :] + rng.uniform(0, 6, (K, 3, 1))) * \
        (4.0 / (1 + np.arange(K)))[:, None, None] + rng.normal(0, 0.01, (K, 3, n))
    shape = BlockShape(K, n, SpatialCoder.BANDS, bands=bands)
    for layout in Layout:
        data, dec, f = _block(rng, shape, layout, 6, 0.02, steps, Z)
        _write(f"spectral_{layout.name.lower()}", data, f, dec)

    # VERTEX_PCA: units = vertices of a grid, MESH coder, mean coded
    w, h = 6, 5
    V = w * h
    tr = coding_order(_grid(w, h), V)
    xy = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(V, 2).astype(float)
    n = 9
    t = np.arange(n)
    Z = np.zeros((V, 3, n))
    Z[:, 0] = xy[:, :1] + 0.2 * t
    Z[:, 1] = xy[:, 1:] * (1 + 0.05 * np.sin(t))
    Z[:, 2] = 0.3 * np.sin(0.7 * xy[:, :1] + 0.5 * t) + 0.1 * np.cos(xy[:, 1:] - t)
    Z[V // 2:, 2] += 0.8 * np.sin(t)  # one part moving on its own
    shape = BlockShape(V, n, SpatialCoder.MESH, traversal=tr, mean=True)
    for layout in Layout:
        data, dec, f = _block(rng, shape, layout, 5, 0.01, [0.01], Z)
        model = data[1 + 1 + 8 + 5 * 4 + 5]
        _write(f"vertex_{layout.name.lower()}_{'context' if model else 'plain'}", data, f, dec)
    data, dec, f = _block(rng, shape, Layout.TRAJECTORY, 1, 0.01, [0.01], Z)
    _write("vertex_rank1", data, f, dec)

    # half the mesh moving on its own: the CONTEXT weight model pays
    w, h, n, r = 12, 10, 16, 10
    V = w * h
    shape = BlockShape(V, n, SpatialCoder.MESH, traversal=coding_order(_grid(w, h), V), mean=True)
    for layout in Layout:
        for seed in range(20):
            g = np.random.default_rng(seed)
            A = g.normal(0, 1, (V, r))
            A[V // 2:] *= 0.01
            Z = (A @ g.normal(0, 1, (r, 3 * n))).reshape(V, 3, n)
            data, dec, f = _block(g, shape, layout, r, 0.05, [0.05], Z)
            if data[1 + 1 + 8 + 5 * r] == 1:
                _write(f"vertex_{layout.name.lower()}_context", data, f, dec)
                break

    anim = _frozen()
    for name, (opts, j) in STREAMS.items():
        data, dec, f = _cluster(encode(anim, workers=1, **opts), j)
        _write(f"stream_{name}", data, f, dec)


if __name__ == "__main__":
    main()
