"""Write the ghost-correspondence test vectors of the native decoder
(tests/data/correspondence_*.txt), from the Python reference
(:func:`spectramesh.geometry.prolongation.ghost_correspondence`).

Each file is whitespace-separated text: a line ``V m g t`` (full vertices, full faces,
ghost vertices, ghost faces), the 3 V positions of K (row-major, each as the 64 bits of its
float64, decimal), the 3 m full face indices, the g ghost vertices ``kept``, the 3 t ghost
faces (ghost labels); then the Python's answer: ``nnz``, P's V + 1 row pointers, its nnz
column indices and nnz values (float64 bits; CSR, sorted columns, explicit zeros kept),
the m entries of ``gt`` (-1: none) and the V anchors (-1: none). Cases: a 30 x 30 grid
with ghosts of 50 and 150 vertices (exact distance ties), a quantised bumpy sphere with a
QEM ghost of 100, and ``odd``: a bumpy sphere with a QEM ghost plus a second component no
ghost vertex reaches, an unreferenced free vertex, an unreferenced ghost vertex, a
zero-length edge, a full face and a ghost face with a repeated corner; ``random``: random
(degenerate, repeated) faces and ghost faces on a coarse lattice. Rerun from the
repository root only to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_correspondence_vectors.py
    ... make_correspondence_vectors.py --bench DIR   # DIR/correspondence_bench.txt: 10k

(``--bench``: a 10 242-vertex bumpy sphere with a QEM ghost of 2 500, not committed;
``SMSH_CORRESPONDENCE_BENCH=DIR/correspondence_bench.txt smsh_tests`` times it.)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from spectramesh.geometry.prolongation import ghost_correspondence
from spectramesh.geometry.simplify import qem_decimation
from spectramesh.samples import synthetic

OUT = Path(__file__).resolve().parent / "data"


def bits(a: np.ndarray) -> str:
    u = np.ascontiguousarray(a, np.float64).view(np.uint64).ravel()
    return " ".join(str(int(x)) for x in u)


def ints(a: np.ndarray) -> str:
    return " ".join(str(int(x)) for x in np.asarray(a).ravel())


def write(path: Path, V, F, kept, Fg) -> float:
    t0 = time.perf_counter()
    corr = ghost_correspondence(V, F, kept, Fg)
    took = time.perf_counter() - t0
    P = corr.P.tocsr()
    P.sort_indices()
    lines = [f"{V.shape[0]} {F.shape[0]} {kept.size} {Fg.shape[0]}", bits(V), ints(F),
             ints(kept), ints(Fg), str(P.nnz), ints(P.indptr), ints(P.indices), bits(P.data),
             ints(corr.face_triangle), ints(corr.anchor)]
    path.write_text("\n".join(lines) + "\n")
    print(f"{path.name}: V={V.shape[0]} g={kept.size} nnz={P.nnz} "
          f"gt none={int((corr.face_triangle < 0).sum())} "
          f"anchor none={int((corr.anchor < 0).sum())} ({took * 1e3:.1f} ms)")
    return took


def grid(g: int):
    V, F = synthetic.grid(30, 30)
    dec = qem_decimation(V, F, g)
    return V, F, dec.kept, dec.faces


def sphere():
    V, F = synthetic.bumpy_sphere(3)
    V = np.round(V * 1024) / 1024  # quantised: many equal edge lengths
    dec = qem_decimation(V, F, 100)
    return V, F, dec.kept, dec.faces


def odd():
    V, F = synthetic.bumpy_sphere(2)
    dec = qem_decimation(V, F, 40)
    kept, Fg = dec.kept.copy(), dec.faces.copy()
    n = V.shape[0]
    free = np.setdiff1d(np.arange(n), kept)
    # a zero-length edge: a free vertex moved onto a neighbour
    a = int(free[0])
    nb = int(next(x for x in F[(F == a).any(axis=1)].ravel() if x != a))
    V = V.copy()
    V[a] = V[nb]
    # a second component that no ghost vertex reaches
    G, GF = synthetic.grid(4, 4)
    V2 = np.r_[V, G + [3.0, 0.0, 0.0]]
    F2 = np.r_[F, GF + n]
    # a full face with a repeated corner, on the sphere
    F2 = np.r_[F2, [[int(free[1]), int(free[1]), int(free[2])]]]
    # an unreferenced free vertex, then an unreferenced ghost vertex
    V2 = np.r_[V2, [[0.1, 0.2, 5.0], [0.3, -0.2, 5.0]]]
    kept = np.r_[kept, V2.shape[0] - 1]
    # a ghost face with a repeated corner, on an existing ghost edge
    Fg = np.r_[Fg, [[Fg[0, 0], Fg[0, 0], Fg[0, 1]]]]
    return V2, F2, kept, Fg


def random_mesh():
    """Random faces (repeated, degenerate) on 40 vertices of a coarse lattice (coincident
    positions, exact ties everywhere), a random ghost with random faces."""
    rng = np.random.default_rng(5)
    V = rng.integers(0, 5, size=(40, 3)) * 0.25
    F = rng.integers(0, 40, size=(70, 3))
    kept = np.flatnonzero(rng.random(40) < 0.35)
    Fg = rng.integers(0, kept.size, size=(12, 3))
    return V, F, kept, Fg


def main(argv: list[str]) -> int:
    if "--bench" in argv:
        out = Path(argv[argv.index("--bench") + 1])
        V, F = synthetic.bumpy_sphere(5)
        dec = qem_decimation(V, F, 2500)
        write(out / "correspondence_bench.txt", V, F, dec.kept, dec.faces)
        took = min(_time(V, F, dec.kept, dec.faces) for _ in range(5))
        print(f"Python ghost_correspondence, best of 5: {took * 1e3:.1f} ms")
        return 0
    OUT.mkdir(exist_ok=True)
    for name, make in [("grid50", lambda: grid(50)), ("grid150", lambda: grid(150)),
                       ("sphere", sphere), ("odd", odd), ("random", random_mesh)]:
        write(OUT / f"correspondence_{name}.txt", *make())
    return 0


def _time(V, F, kept, Fg) -> float:
    t0 = time.perf_counter()
    ghost_correspondence(V, F, kept, Fg)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
