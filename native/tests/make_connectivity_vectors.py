"""Write the CONNECTIVITY test vectors of the native decoder (tests/data/connectivity_*).

Each ``connectivity_NAME.bin`` is a CONNECTIVITY payload the Python writes (method 1, the
default; ``any_*``: method 2, each focus rule and ESC reference forced; ``legacy_*``:
method 0, by the small format-1.0 encoder below, which the package no longer has), beside ``connectivity_NAME.txt``: a line ``n_vertices n_faces``, then one face per
line, exactly as ``decode_connectivity`` returns them. Rerun from the repository root
only to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_connectivity_vectors.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spectramesh.bitstream.primitives import ByteWriter
from spectramesh.coding import connectivity as C
from spectramesh.coding import conquest
from spectramesh.coding.entropy import write_bands
from spectramesh.samples import synthetic

OUT = Path(__file__).resolve().parent / "data"


def encode_in_order(F: np.ndarray, n: int) -> bytes:
    """Method 0 (format 1.0), the mirror of ``connectivity._read_in_order``."""
    st = C._LegacyState()
    m = len(F)
    sym = np.zeros((3, m), np.int64)
    ranks, new_d, seen_d = [], [], []
    for t, face in enumerate(F.tolist()):
        done = [0, 0, 0]
        for k, v in enumerate(face):
            cand = st.candidates(k, done)
            if v not in st.seen and v == st.last_new + 1:
                s = 0
            elif v in cand:
                s = 1 + cand.index(v)
            elif v in st.cache:
                s = C._L_CACHE_SYM
                ranks.append(len(st.cache) - 1 - st.cache.index(v))
            elif v not in st.seen:
                s = C._L_EXPL_NEW
                new_d.append(v - st.last_new - 1)
            else:
                s = C._L_EXPL_SEEN
                seen_d.append(v - st.prev[k])
            sym[k, t] = s
            done[k] = v
            st.mark(v)
        st.close_face(face)
    w = ByteWriter()
    w.u8(C.METHOD_IN_ORDER).varint(n).varint(m)
    write_bands(w, [sym[0]])
    for k in (1, 2):
        write_bands(w, [sym[k][sym[k - 1] == c] for c in range(C._L_N_SYMBOLS)])
    write_bands(w, [np.array(b, np.int64) for b in (ranks, new_d, seen_d)])
    return w.getvalue()


def cases() -> dict[str, tuple[np.ndarray, int]]:
    rng = np.random.default_rng(21)
    V, sphere = synthetic.bumpy_sphere(2, seed=3)
    n = len(V)
    grid = []
    for i in range(6):
        for j in range(7):
            a, b, c, d = i * 8 + j, i * 8 + j + 1, (i + 1) * 8 + j, (i + 1) * 8 + j + 1
            grid += [[a, b, d], [a, d, c]]
    grid = np.array(grid)
    two = np.concatenate([sphere, sphere + n])
    nonmanifold = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 0, 5], [2, 1, 6], [0, 2, 6]])
    odd = np.array([[0, 1, 2], [0, 1, 2], [2, 1, 0], [3, 3, 4], [4, 4, 4], [5, 6, 5],
                    [9, 7, 8], [0, 1, 2]])
    soup = rng.integers(0, 300, size=(200, 3))
    perm = rng.permutation(n)
    shuffled = perm[sphere][rng.permutation(len(sphere))]
    shuffled = np.roll(shuffled, 1, axis=1)
    return {
        "sphere": (sphere, n),
        "grid": (grid, 56),
        "two_spheres": (two, 2 * n),
        "isolated": (sphere + 3, n + 7),
        "nonmanifold": (nonmanifold, 7),
        "degenerate": (odd, 12),
        "soup": (soup, 300),
        "shuffled": (shuffled, n),
        "empty": (np.zeros((0, 3), np.int64), 5),
        "any_sphere_r0_e0": (sphere, n),
        "any_sphere_r1_e4": (sphere, n),
        "any_shuffled_r0_e2": (shuffled, n),
        "any_shuffled_r1_e1": (shuffled, n),
        "any_two_spheres_r1_e3": (two, 2 * n),
        "any_grid_r0_e4": (grid, 56),
        "any_nonmanifold_r0_e1": (nonmanifold, 7),
        "any_nonmanifold_r1_e0": (nonmanifold, 7),
        "any_degenerate_r0_e3": (odd, 12),
        "any_soup_r1_e2": (soup, 300),
        "any_soup_r0_e0": (soup, 300),
        "any_isolated_r0_e0": (sphere + 3, n + 7),
        "legacy_sphere": (sphere, n),
        "legacy_soup": (soup, 300),
        "legacy_degenerate": (odd, 12),
    }


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, (F, n) in cases().items():
        F = np.asarray(F, np.int64)
        if name.startswith("any"):
            rule, esc = int(name[-4]), int(name[-1])
            w = ByteWriter()
            want = conquest.write_any_order(w, F, n, rule=rule, esc_mode=esc)
            data = w.getvalue()
        else:
            want = F
            data = encode_in_order(F, n) if name.startswith("legacy") else \
                C.encode_connectivity(F, n)
        got = C.decode_connectivity(data, n, len(F))
        assert np.array_equal(got, want), name
        (OUT / f"connectivity_{name}.bin").write_bytes(data)
        lines = [f"{n} {len(F)}"] + [" ".join(map(str, f)) for f in got.tolist()]
        (OUT / f"connectivity_{name}.txt").write_text("\n".join(lines) + "\n")
        print(name, len(data), "bytes")


if __name__ == "__main__":
    main()
