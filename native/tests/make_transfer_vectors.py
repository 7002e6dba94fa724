"""Write the transfer test vectors of the native decoder (tests/data/transfer_*.bin).

docs/format.md "Cotangent stiffness and lumped mass", "Deformation transfer" and "Detail
transfer", computed by the Python package (geometry/laplacian.py cotmatrix, massmatrix;
transfer/deformation.py DeformationTransfer; transfer/detail.py DetailTransfer on the
correspondence of geometry/prolongation.py ghost_correspondence), on small meshes made
here: a bumpy sphere, and a jittered grid with a second component, an unreferenced
vertex, a collinear face, a face with two coincident corners, a repeated-corner face and
a sliver.

Each file is a list of named arrays: ``u32 name length, name (ASCII), u8 kind ('f':
f64, 'i': i64), u64 count, count little-endian values``; shapes are implied (positions
are V x 3 row-major, faces T x 3). Rerun (from the repository root) only to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_transfer_vectors.py

``--bench DIR`` instead writes the timing vectors (not committed) of samba (frame 0 as
the key-frame, about 10k vertices, from ../shared/data/samba/samba.npz) to DIR, for
``SMSH_TRANSFER_BENCH=DIR native/build/smsh_tests --gtest_filter='TransferTiming*'``.
"""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path

import numpy as np

from spectramesh.geometry.laplacian import cotmatrix, massmatrix
from spectramesh.geometry.prolongation import ghost_correspondence
from spectramesh.geometry.simplify import qem_decimation
from spectramesh.samples.synthetic import bumpy_sphere, grid
from spectramesh.transfer.deformation import DeformationTransfer
from spectramesh.transfer.detail import DetailTransfer

OUT = Path(__file__).resolve().parent / "data"


def write(name: str, arrays: dict, where: Path | None = None) -> None:
    out = bytearray()
    for key, val in arrays.items():
        a = np.asarray(val)
        kind = b"f" if a.dtype.kind == "f" else b"i"
        data = a.astype("<f8" if kind == b"f" else "<i8").ravel().tobytes()
        out += struct.pack("<I", len(key)) + key.encode() + kind + struct.pack("<Q", a.size)
        out += data
    path = (where or OUT) / f"transfer_{name}.bin"
    path.write_bytes(bytes(out))
    print(path.name, len(out))


def special_mesh():
    """A jittered 7 x 7 grid (obtuse triangles) plus every awkward case of the spec."""
    rng = np.random.default_rng(21)
    V, F = grid(7, 7)
    V = V + np.concatenate([rng.uniform(-0.03, 0.03, (len(V), 2)),
                            rng.uniform(-0.05, 0.05, (len(V), 1))], axis=1)
    V = list(V)
    F = [tuple(f) for f in F]
    n = len(V)
    # a second component: a tetrahedron
    tet = np.array([[2.0, 0, 0], [3, 0, 0], [2.5, 0.8, 0], [2.5, 0.3, 0.7]])
    V += list(tet)
    F += [(n, n + 2, n + 1), (n, n + 1, n + 3), (n + 1, n + 2, n + 3), (n + 2, n, n + 3)]
    # an unreferenced vertex
    V.append(np.array([5.0, 5.0, 5.0]))
    # collinear: a vertex at the midpoint of an edge of the grid
    V.append((V[0] + V[1]) / 2)
    F.append((0, len(V) - 1, 1))
    # two coincident corners (a zero-area face)
    V.append(V[5].copy())
    F.append((5, len(V) - 1, 6))
    # a repeated corner
    F.append((10, 10, 11))
    # a sliver: off the midpoint of an edge by 1e-9
    V.append((V[20] + V[21]) / 2 + np.array([0.0, 1e-9, 0.0]))
    F.append((20, 21, len(V) - 1))
    return np.array(V), np.array(F, dtype=np.int64)


def smooth(X, F, passes: int = 3) -> np.ndarray:
    """Uniform Laplacian smoothing (a stand-in for the low-frequency source at rest)."""
    n = len(X)
    nb = [set() for _ in range(n)]
    for a, b, c in F:
        for i, j in ((a, b), (b, c), (c, a)):
            if i != j:
                nb[i].add(j)
                nb[j].add(i)
    Y = X.copy()
    for _ in range(passes):
        Z = Y.copy()
        for i in range(n):
            if nb[i]:
                Z[i] = 0.5 * Y[i] + 0.5 * Y[sorted(nb[i])].mean(axis=0)
        Y = Z
    return Y


def bend(X, amount: float, twist: float, shift) -> np.ndarray:
    y = X[:, 1] - X[:, 1].mean()
    span = max(np.ptp(X[:, 1]), 1e-12)
    ang = amount * y / span
    c, s = np.cos(ang), np.sin(ang)
    P = X.copy()
    P[:, 0] = c * X[:, 0] - s * X[:, 2]
    P[:, 2] = s * X[:, 0] + c * X[:, 2]
    P[:, 0] += twist * (y / span) ** 2
    return P + np.asarray(shift)


def laplacian_vector(name, X, F) -> None:
    S = (-cotmatrix(X, F)).tocoo()
    write(name, {
        "X": X, "faces": F,
        "S_i": S.row, "S_j": S.col, "S_v": S.data,
        "mass_voronoi": massmatrix(X, F, "voronoi").diagonal(),
        "mass_barycentric": massmatrix(X, F, "barycentric").diagonal(),
    })


def dt_vector(name, K, F) -> None:
    S0 = smooth(K, F)
    Ps = [S0, bend(S0, 0.6, 0.05, [0.2, -0.1, 0.3]), bend(S0, -1.0, 0.2, [0.0, 0.0, 0.0])]
    dt = DeformationTransfer(K, F, S0)
    arrays = {"K": K, "faces": F, "S0": S0, "n": [len(Ps)]}
    for i, P in enumerate(Ps):
        arrays[f"P{i}"] = P
        arrays[f"X{i}"] = dt.transfer(P)
    write(name, arrays)


def detail_vector(name, K, F, n_ghost: int, seed: int, drop=()) -> None:
    """``drop``: full vertices on no ghost face to leave out of the ghost (a free vertex
    that no source reaches: a zero row of P)."""
    rng = np.random.default_rng(seed)
    dec = qem_decimation(K, F, n_ghost)
    kept, Fg = dec.kept, dec.faces
    for v in drop:
        i = int(np.flatnonzero(kept == v)[0])
        assert not np.any(Fg == i)
        kept = np.delete(kept, i)
        Fg = np.where(Fg > i, Fg - 1, Fg)
    corr = ghost_correspondence(K, F, kept, Fg)
    P = corr.P.tocoo()
    diag = np.linalg.norm(np.ptp(K, axis=0))
    R = K[kept] + rng.uniform(-1e-3, 1e-3, (len(kept), 3)) * diag  # "decoded": noisy
    Gs = [R, bend(R, 0.5, 0.05, [0.1, 0.2, 0.0]), bend(R, -0.8, 0.1, [0.0, 0.0, -0.3])]
    arrays = {"K": K, "faces": F, "kept": kept, "ghost_faces": Fg,
              "P_i": P.row, "P_j": P.col, "P_v": P.data, "gt": corr.face_triangle,
              "R": R, "n": [len(Gs)]}
    for reimpose in (True, False):
        dtr = DetailTransfer(K, F, kept, Fg, corr, reimpose=reimpose, rest=R)
        for i, G in enumerate(Gs):
            arrays[f"G{i}"] = G
            arrays[f"X{i}_{int(reimpose)}"] = dtr.transfer(G)
    write(name, arrays)


def bench(out: Path) -> None:
    """samba: one deformation transfer and one detail transfer, timed in Python too."""
    d = np.load(Path(__file__).resolve().parents[3] / "shared/data/samba/samba.npz")
    X, F = d["vertices"], d["faces"].astype(np.int64)
    K = X[0]
    S0 = smooth(K, F)
    P = S0 + (X[40] - X[0])  # the source moved as the animation
    t0 = time.perf_counter()
    dt = DeformationTransfer(K, F, S0)
    t1 = time.perf_counter()
    XP = dt.transfer(P)
    t2 = time.perf_counter()
    print(f"python DT: setup {t1 - t0:.3f} s, frame {1e3 * (t2 - t1):.1f} ms")
    write("bench_dt", {"K": K, "faces": F, "S0": S0, "n": [1], "P0": P, "X0": XP}, out)
    dec = qem_decimation(K, F, 1000)
    kept, Fg = dec.kept, dec.faces
    t0 = time.perf_counter()
    corr = ghost_correspondence(K, F, kept, Fg)
    t1 = time.perf_counter()
    R = K[kept]
    dtr = DetailTransfer(K, F, kept, Fg, corr, reimpose=True, rest=R)
    t2 = time.perf_counter()
    G = X[40][kept]
    XG = dtr.transfer(G)
    t3 = time.perf_counter()
    print(f"python detail: correspondence {t1 - t0:.3f} s, setup {t2 - t1:.3f} s, "
          f"frame {1e3 * (t3 - t2):.1f} ms")
    Pc = corr.P.tocoo()
    write("bench_detail", {"K": K, "faces": F, "kept": kept, "ghost_faces": Fg,
                           "P_i": Pc.row, "P_j": Pc.col, "P_v": Pc.data,
                           "gt": corr.face_triangle, "R": R, "n": [1], "G0": G, "X0_1": XG},
          out)


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--bench":
        bench(Path(sys.argv[2]))
        return
    OUT.mkdir(exist_ok=True)
    Vs, Fs = bumpy_sphere(2)
    Vx, Fx = special_mesh()
    laplacian_vector("lap_sphere", Vs, Fs)
    laplacian_vector("lap_special", Vx, Fx)
    dt_vector("dt_sphere", Vs, Fs)
    dt_vector("dt_special", Vx, Fx)
    Vb, Fb = bumpy_sphere(3)
    detail_vector("detail_sphere", Vb, Fb, 100, 1)
    detail_vector("detail_special", Vx, Fx, 24, 2, drop=[53])


if __name__ == "__main__":
    main()
