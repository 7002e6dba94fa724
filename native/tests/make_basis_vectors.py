"""Write the canonical-basis test vectors of the native decoder (tests/data/basis_*.bin).

Each file is little-endian float64: ``V, nnz, k_requested, k`` then the stiffness
triplets ``(row, col, value) x nnz`` (``S = -L``, exact zeros dropped), the masses
``m (V)``, the reference basis ``U (V x k, row-major)`` and its eigenvalues ``(k)``, as
spectramesh.spectral.SpectralBasis computes them. Rerun (from the repository root) only
to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_basis_vectors.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from spectramesh.geometry.laplacian import cotmatrix, massmatrix
from spectramesh.samples.synthetic import bumpy_sphere, grid
from spectramesh.spectral import SpectralBasis

OUT = Path(__file__).parent / "data"


def write(name: str, V, F, k: int, mass: str = "voronoi") -> None:
    L = cotmatrix(V, F)
    L.eliminate_zeros()
    S = sp.coo_matrix(-L)
    m = massmatrix(V, F, mass).diagonal()
    b = SpectralBasis(V, F, k, mass=mass)
    head = np.array([V.shape[0], S.nnz, k, b.k], dtype=np.float64)
    trip = np.stack([S.row.astype(np.float64), S.col.astype(np.float64), S.data], axis=1)
    body = np.concatenate([head, trip.ravel(), m, b.U.ravel(), b.evals])
    (OUT / f"basis_{name}.bin").write_bytes(body.astype("<f8").tobytes())
    print(name, V.shape[0], "vertices, k", k, "->", b.k, "clusters", np.diff(b.clusters).max())


def main() -> None:
    V, F = bumpy_sphere(2)
    write("sphere_dense", V, F, 40)
    V, F = bumpy_sphere(3)
    write("sphere_slices", V, F, 150)
    V, F = grid(16, 16)  # symmetric: repeated eigenvalues, dense
    write("grid_dense", V, F, 60)
    V, F = grid(30, 30)  # symmetric: repeated eigenvalues, slices
    write("grid_slices", V, F, 100)
    if len(sys.argv) > 1:  # a large case, kept out of the repository
        d = np.load(sys.argv[1])
        write("big", d["vertices"][0].astype(np.float64), d["faces"].astype(np.int64), int(sys.argv[2]))


if __name__ == "__main__":
    main()
