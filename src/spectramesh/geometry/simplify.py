"""Quadric-error edge collapses (Garland & Heckbert 1997) and the ghost mesh they leave.

The multi-resolution scheme (Chen et al. 3.3) decimates the reference frame of an
animation and applies the same collapses to every frame, so that the decimated "ghost"
sequence keeps one connectivity. The collapses are chosen by ``fast-simplification`` (the
pyvista project's wrapper of Sven Forstmann's Fast-Quadric-Mesh-Simplification), the one
maintained library installable from wheels that returns its collapse record: pairs
``(i0, i1)``, "``i1`` was merged into ``i0``", in order. pyfqmr and pymeshlab return
only the decimated mesh.

The record is replayed here as *half-edge* collapses: a ghost vertex is one of the
original vertices (the survivor of its collapses) and keeps that vertex's position in
every frame, as the paper does ("for a vertex on the ghost mesh, we choose the nearest one
of these vertices as its corresponding vertex on the original mesh"). The ghost of any
frame is then the plain selection ``X[kept]``, a linear and exactly repeatable map; the
library's optimal vertex placement is not used.
"""

from __future__ import annotations

from dataclasses import dataclass

import fast_simplification
import numpy as np

from ..errors import InputError, UsageError

__all__ = ["Decimation", "collapse_record", "decimation_from_record", "qem_decimation"]


@dataclass(frozen=True)
class Decimation:
    """The ghost mesh of a decimation: which vertices survive, and their triangles.

    Attributes
    ----------
    kept : (g,) int64
        Full-mesh index of each ghost vertex, increasing: ghost frame ``f`` is
        ``X[f, kept]``.
    faces : (t,3) int64
        Ghost triangles in ghost labels ``0 .. g-1`` (orientation of the full mesh kept).
    representative : (n,) int64 or None
        Ghost label that each full-mesh vertex was collapsed into (``-1`` for vertices on
        no triangle), where the collapse record is known (the encoder's side).
    """

    kept: np.ndarray
    faces: np.ndarray
    representative: np.ndarray | None = None

    @property
    def n_ghost(self) -> int:
        return int(self.kept.size)

    def ghost_frames(self, X: np.ndarray) -> np.ndarray:
        """Return the ghost of frames ``X (F, n, 3)`` or ``(n, 3)``: ``X[..., kept, :]``."""
        return np.ascontiguousarray(np.asarray(X)[..., self.kept, :])


def collapse_record(V: np.ndarray, F: np.ndarray, n_target: int, *,
                    aggressiveness: float = 7.0) -> np.ndarray:
    """Return the QEM collapse record that decimates ``V, F`` to about ``n_target`` vertices.

    Parameters
    ----------
    V : (n,3) float64
        The reference frame.
    F : (m,3) int64
    n_target : int
        Vertices wanted on the triangles of the decimated mesh (the library stops at a
        triangle count: about ``2 * n_target`` on a closed surface).
    aggressiveness : float
        ``fast_simplification``'s ``agg`` (7: its default).

    Returns
    -------
    (c,2) int64
        ``(i0, i1)`` per collapse, in order: ``i1`` is merged into ``i0``.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    used = np.unique(F)
    if n_target >= used.size:
        return np.zeros((0, 2), dtype=np.int64)
    # Faces per vertex of the mesh, so that the triangle target gives about n_target.
    target_faces = int(max(4, round(F.shape[0] * n_target / used.size)))
    # Unreferenced vertices take no part (the library requires referenced ones only).
    if used.size < V.shape[0]:
        local = np.full(V.shape[0], -1, dtype=np.int64)
        local[used] = np.arange(used.size)
        _, _, rec = fast_simplification.simplify(
            V[used], local[F].astype(np.int32), target_count=target_faces, agg=aggressiveness,
            return_collapses=True)
        return used[np.asarray(rec, dtype=np.int64)].reshape(-1, 2)
    _, _, rec = fast_simplification.simplify(V, F.astype(np.int32), target_count=target_faces,
                                             agg=aggressiveness, return_collapses=True)
    return np.asarray(rec, dtype=np.int64).reshape(-1, 2)


def decimation_from_record(F: np.ndarray, n_vertices: int, record: np.ndarray) -> Decimation:
    """Replay a collapse record as half-edge collapses; return the ghost mesh.

    Each collapse ``(i0, i1)`` sends every triangle corner at ``i1`` to ``i0``; triangles
    that lose a corner disappear, and of triangles that become copies of one another
    (same three vertices) the first stays. Vertices on no triangle of the full mesh stay
    in the ghost as vertices on no triangle (they are coded as such). A survivor left on
    no ghost triangle (a part collapsed to nothing) stays too, for the vertices merged
    into it.

    Parameters
    ----------
    F : (m,3) int64
    n_vertices : int
    record : (c,2) int64
        From :func:`collapse_record`.
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(n_vertices)
    record = np.asarray(record, dtype=np.int64).reshape(-1, 2)
    if record.size and (record.min() < 0 or record.max() >= n):
        raise InputError("the collapse record names vertices outside the mesh")
    parent = np.arange(n, dtype=np.int64)
    # i1 is removed by its collapse and never collapses again: one write per removal,
    # then pointer jumping resolves chains (i1 -> i0 -> ...) to their survivor.
    if record.size:
        if np.unique(record[:, 1]).size != record.shape[0]:
            raise InputError("the collapse record removes a vertex twice")
        parent[record[:, 1]] = record[:, 0]
    for _ in range(64):
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    else:
        raise InputError("the collapse record has a cycle")
    G = parent[F]
    ok = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 2] != G[:, 0])
    G = G[ok]
    _, first = np.unique(np.sort(G, axis=1), axis=0, return_index=True)
    G = G[np.sort(first)]
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    survivor = parent == np.arange(n)
    kept = np.flatnonzero(survivor)  # survivors with or without ghost triangles
    label = np.full(n, -1, dtype=np.int64)
    label[kept] = np.arange(kept.size)
    rep = np.where(used, label[parent], -1)
    return Decimation(kept=kept, faces=label[G], representative=rep)


def qem_decimation(V: np.ndarray, F: np.ndarray, n_target: int) -> Decimation:
    """Return the ghost mesh of ``V, F`` with about ``n_target`` vertices on triangles.

    One-off form of :func:`collapse_record` and :func:`decimation_from_record`.
    """
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"V must have shape (n, 3), got {V.shape}")
    if isinstance(n_target, bool) or int(n_target) != n_target or n_target < 4:
        raise UsageError(f"the ghost needs at least 4 vertices, got {n_target!r}")
    rec = collapse_record(V, F, int(n_target))
    return decimation_from_record(F, V.shape[0], rec)
