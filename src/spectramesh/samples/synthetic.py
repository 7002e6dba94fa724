"""Small meshes and animations made in code, for tests, fuzz corpora and examples."""

from __future__ import annotations

import numpy as np

from ..animation import Animation


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Return the unit icosphere: ``V (n,3) float64``, ``F (m,3) int64``.

    ``n = 10 * 4**s + 2``. The mesh is exactly symmetric, so its Laplacian has repeated
    eigenvalues (the sphere harmonics of degree l come 2l+1 at a time).
    """
    t = (1.0 + 5.0**0.5) / 2.0
    V = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    F = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    V = np.array(V, dtype=np.float64)
    F = np.array(F, dtype=np.int64)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = len(V) + inv.reshape(3, -1).T  # (m,3): midpoint of edge 01, 12, 20
        V = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
        a, b, c = F.T
        ab, bc, ca = mid.T
        F = np.concatenate(
            [np.c_[a, ab, ca], np.c_[b, bc, ab], np.c_[c, ca, bc], np.c_[ab, bc, ca]]
        )
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V, F


def grid(nx: int = 10, ny: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Return an open unit-square sheet of ``nx*ny`` vertices in the z = 0 plane."""
    x, y = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, 1, ny), indexing="xy")
    V = np.c_[x.ravel(), y.ravel(), np.zeros(nx * ny)]
    i = np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]
    i = i.ravel()
    F = np.concatenate([np.c_[i, i + 1, i + nx + 1], np.c_[i, i + nx + 1, i + nx]])
    return V, F.astype(np.int64)


def torus(n_major: int = 24, n_minor: int = 12, R: float = 1.0, r: float = 0.35):
    """Return a closed torus ``V (n,3)``, ``F (m,3)`` with n = n_major * n_minor."""
    u, v = np.meshgrid(np.arange(n_major) * 2 * np.pi / n_major,
                       np.arange(n_minor) * 2 * np.pi / n_minor, indexing="ij")
    V = np.c_[((R + r * np.cos(v)) * np.cos(u)).ravel(),
              ((R + r * np.cos(v)) * np.sin(u)).ravel(), (r * np.sin(v)).ravel()]
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = (i * n_minor + j).ravel()
    b = (((i + 1) % n_major) * n_minor + j).ravel()
    c = (((i + 1) % n_major) * n_minor + (j + 1) % n_minor).ravel()
    d = (i * n_minor + (j + 1) % n_minor).ravel()
    F = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]]).astype(np.int64)
    return V, F


def bumpy_sphere(subdivisions: int = 3, amplitude: float = 0.08, seed: int = 0):
    """Return an icosphere with smooth random bumps (no exact symmetry)."""
    V, F = icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(12, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    bumps = np.exp(-8.0 * np.sum((V[:, None, :] - centres[None]) ** 2, axis=2)) @ rng.uniform(
        -1, 1, 12
    )
    return V * (1.0 + amplitude * bumps)[:, None], F


def bend_animation(V: np.ndarray, F: np.ndarray, frames: int = 24, amount: float = 0.6,
                   seed: int = 0) -> Animation:
    """Return an animation of ``V`` bending and twisting smoothly about its y axis.

    Also moves rigidly (rotation about z, translation) so that rigid alignment matters.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, frames)
    X = np.empty((frames, len(V), 3))
    y = V[:, 1] - V[:, 1].mean()
    span = max(np.ptp(V[:, 1]), 1e-12)
    phase = rng.uniform(0, 2 * np.pi)
    for f, s in enumerate(t):
        ang = amount * np.sin(2 * np.pi * s + phase) * y / span
        c, sn = np.cos(ang), np.sin(ang)
        P = V.copy()
        P[:, 0] = c * V[:, 0] - sn * V[:, 2]
        P[:, 2] = sn * V[:, 0] + c * V[:, 2]
        P[:, 0] += 0.1 * amount * np.sin(np.pi * s) * (y / span) ** 2
        th = 0.3 * s
        Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        X[f] = P @ Rz.T + np.array([0.5 * s, 0.1 * s, 0.0])
    return Animation(X, F, fps=30.0, name="bend")
