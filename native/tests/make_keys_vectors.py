"""Write the KEYFRAMES test vectors of the native decoder (tests/data/keys_*).

Each vector is a KEYFRAMES payload (``keys_NAME.bin``) beside a text file
(``keys_NAME.txt``) and the Python's outcome of damaged payloads (``keys_NAME.err``:
``P k CLASS`` for the prefix of k bytes, ``X i b CLASS`` for bit b of byte i flipped;
CLASS an error class name or ``ok``): a line ``n_vertices n_faces J``, a line of the 3 n_faces face
indices, then J x n_vertices x 3 lines of the positions that the Python decoder
(:func:`spectramesh.coding.keyframes.decode_keyframes`) returns, each as the 64 bits of
its float64 (decimal), row-major. Method 1 payloads come from the Python encoder (every
mode forced, and its own choice) on meshes with components, unused vertices, degenerate,
repeated and non-manifold faces; method 0 (format 1.0, read only) from the fixture
v1_0_bend and from residuals made here along ``legacy_coding_order``. Rerun from the
repository root only to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_keys_vectors.py [--orders]

(``--orders``: only ``keys_sphere.order`` and ``keys_odd.order``, the residual orders of
both traversals.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from spectramesh.bitstream import SectionTag
from spectramesh.bitstream.primitives import ByteWriter
from spectramesh.codec.decoder import Decoder
from spectramesh.coding import entropy
from spectramesh.coding.keyframes import (
    coding_order,
    decode_keyframes,
    legacy_coding_order,
    quantization_grid,
    quantize,
    write_keyframes,
)
from spectramesh.errors import FormatError
from spectramesh.samples import synthetic

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent / "data"


def legacy_payload(keys: np.ndarray, F: np.ndarray, bits: int, modes: list[int]) -> bytes:
    """A method-0 payload (format 1.0: no method byte), residuals along the BFS."""
    J, n, _ = keys.shape
    origin, step = quantization_grid(keys, bits)
    q = quantize(keys, origin, step, bits)
    tr = legacy_coding_order(F, n)
    order = tr.order
    w = ByteWriter().u8(bits).varint(J)
    for x in origin:
        w.f64(float(x))
    w.f64(step)
    for j in range(J):
        if modes[j] == 0:
            r = q[j] - tr.predict(q[j])
        elif modes[j] == 1:
            r = q[j] - q[j - 1]
        else:
            r = (q[j] - tr.predict(q[j])) - (q[j - 1] - tr.predict(q[j - 1]))
        r = r[order]
        w.u8(modes[j])
        entropy.write_bands(w, [r[:, 0], r[:, 1], r[:, 2]])
    return w.getvalue()


def odd_mesh(rng) -> tuple[np.ndarray, np.ndarray]:
    """Two spheres, an unused vertex between them, a degenerate face, a repeated face,
    a fin on an edge (three faces on it) and a lone triangle."""
    V1, F1 = synthetic.bumpy_sphere(1, seed=1)
    V2, F2 = synthetic.bumpy_sphere(1, seed=2)
    n1 = len(V1)
    V = np.concatenate([V1, [[5.0, 5.0, 5.0]], V2 + 3.0, [[9, 0, 0], [9, 1, 0], [9, 0, 1],
                                                          [0, 0, 4.0]]])
    F = np.concatenate([F1, F2 + n1 + 1])
    a, b = F1[0, 0], F1[0, 1]
    tip = len(V) - 1
    t0 = n1 + 1 + len(V2)
    extra = np.array([[a, b, tip], [F1[3, 0], F1[3, 0], F1[3, 1]], F1[5], [t0, t0 + 1, t0 + 2]])
    F = np.concatenate([F, extra]).astype(np.int64)
    keys = np.stack([V + 0.05 * j * rng.normal(size=V.shape) for j in range(3)])
    return keys, F


def write(name: str, payload: bytes, F: np.ndarray, n: int) -> None:
    pos = decode_keyframes(payload, F, n)
    (OUT / f"keys_{name}.bin").write_bytes(payload)
    lines = [f"{n} {len(F)} {pos.shape[0]}", " ".join(str(int(x)) for x in F.ravel())]
    lines += [str(int(u)) for u in pos.reshape(-1).view(np.uint64)]
    (OUT / f"keys_{name}.txt").write_text("\n".join(lines) + "\n")
    # the Python's outcome of every prefix and of one bit flip per byte
    out = [f"P {k} {outcome(payload[:k], F, n)}" for k in range(len(payload))]
    for i in range(len(payload)):
        bit = (3 * i) % 8
        x = bytearray(payload)
        x[i] ^= 1 << bit
        out.append(f"X {i} {bit} {outcome(bytes(x), F, n)}")
    (OUT / f"keys_{name}.err").write_text("\n".join(out) + "\n")
    print(name, len(payload), "bytes,", pos.shape)


def outcome(data: bytes, F: np.ndarray, n: int) -> str:
    try:
        decode_keyframes(data, F, n)
    except FormatError as exc:
        return type(exc).__name__
    return "ok"


def write_orders(name: str, F: np.ndarray, n: int) -> None:
    """keys_NAME.order: the residual orders of method 1 and of method 0 (a line each)."""
    lines = [" ".join(str(int(v)) for v in order(F, n).order)
             for order in (coding_order, legacy_coding_order)]
    (OUT / f"keys_{name}.order").write_text("\n".join(lines) + "\n")


def main() -> None:
    OUT.mkdir(exist_ok=True)
    V, F = synthetic.bumpy_sphere(2, seed=3)
    write_orders("sphere", F.astype(np.int64), len(V))
    okeys, oF = odd_mesh(np.random.default_rng(4))
    write_orders("odd", oF, okeys.shape[1])
    if sys.argv[1:] == ["--orders"]:
        return
    rng = np.random.default_rng(4)
    V, F = synthetic.bumpy_sphere(2, seed=3)
    F = F.astype(np.int64)
    anim = synthetic.bend_animation(V, F, frames=6, seed=3)
    keys = anim.vertices[[0, 2, 4, 5]]
    w = ByteWriter()
    write_keyframes(w, keys, F, bits=12)
    write("sphere_auto", w.getvalue(), F, len(V))
    w = ByteWriter()
    write_keyframes(w, keys, F, bits=16, modes=[0, 1, 2, 2])
    write("sphere_modes", w.getvalue(), F, len(V))
    w = ByteWriter()
    write_keyframes(w, keys[:1], F, bits=4)
    write("sphere_bits4", w.getvalue(), F, len(V))
    okeys, oF = odd_mesh(rng)
    for modes, tag in (([0, 1, 2], "modes"), (None, "auto")):
        w = ByteWriter()
        write_keyframes(w, okeys, oF, bits=24 if tag == "modes" else 10, modes=modes)
        write(f"odd_{tag}", w.getvalue(), oF, okeys.shape[1])
    write("legacy_sphere", legacy_payload(keys, F, 12, [0, 2, 1, 2]), F, len(V))
    write("legacy_odd", legacy_payload(okeys, oF, 14, [0, 2, 1]), oF, okeys.shape[1])
    data = (ROOT / "tests" / "fixtures" / "v1_0_bend.smsh").read_bytes()
    dec = Decoder(data)
    mv, _ = dec.stream.section(SectionTag.KEYFRAMES)
    write("fixture_v1_0", bytes(mv), np.asarray(dec.faces, np.int64), dec.params.n_vertices)
    data = (ROOT / "tests" / "fixtures" / "v1_1_spectral.smsh").read_bytes()
    dec = Decoder(data)
    mv, _ = dec.stream.section(SectionTag.KEYFRAMES)
    write("fixture_v1_1", bytes(mv), np.asarray(dec.faces, np.int64), dec.params.n_vertices)


if __name__ == "__main__":
    main()
