"""The player's first view: which axis is up, guessed from the animation itself.

The files animated characters come in disagree (glTF and USD are +Y up, Blender and many
OBJ and point-cache exports +Z), and nothing in a vertex cache says which. The shape does:
a character stands on its feet. Cut a thin slab off the bottom of the mesh along the up
axis and it falls into several pieces (two feet, four hooves); the same slab along the
other axis (the back of a quadruped, the heels or the back of a biped) is mostly one
piece. "The tallest axis" is no rule: a horse or a fox is longer than it is tall.

:func:`guess_up` counts the connected pieces of the slabs of 5, 10, 15 and 20 % of the
height off the bottom along +Y and along +Z, on up to nine frames spread over the clip
(the median per slab), and takes the axis with more; on a tie (a sphere, a sheet) the
taller axis, and +Y between equals (the glTF convention). On the clips of
``../shared/data`` and their copies turned Z-up it is right on 14 of 16 (the open
chicken, both ways round, is wrong).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Slab thicknesses, fractions of the frame's extent along the axis.
SLABS = (0.05, 0.10, 0.15, 0.20)
#: Frames looked at, spread evenly from the first to the last.
MAX_FRAMES = 9
AXES = {"y": 1, "z": 2}


@dataclass(frozen=True)
class UpGuess:
    """The guessed up axis and what it was guessed from."""

    axis: str  # "y" or "z"
    pieces: dict  # axis -> summed median piece count of the bottom slabs
    extent: dict  # axis -> extent over all frames
    reason: str  # one sentence for the page

    def as_dict(self) -> dict:
        return {"axis": self.axis, "pieces": self.pieces, "extent": self.extent,
                "reason": self.reason}


def slab_pieces(P: np.ndarray, edges: np.ndarray, axis: int, fraction: float) -> int:
    """Connected pieces of the vertices within ``fraction`` of the extent of ``P`` from
    its bottom along ``axis`` (pieces of under 2 % of the slab's vertices, or of under 3,
    are noise and not counted)."""
    from scipy.sparse import coo_matrix  # defers scipy
    from scipy.sparse.csgraph import connected_components  # defers scipy

    x = P[:, axis]
    lo, hi = float(x.min()), float(x.max())
    inside = x <= lo + fraction * (hi - lo)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return 0
    rank = np.full(x.size, -1, dtype=np.int64)
    rank[idx] = np.arange(idx.size)
    e = edges[inside[edges[:, 0]] & inside[edges[:, 1]]]
    g = coo_matrix((np.ones(len(e)), (rank[e[:, 0]], rank[e[:, 1]])),
                   shape=(idx.size, idx.size))
    _, labels = connected_components(g, directed=False)
    sizes = np.bincount(labels)
    return int((sizes >= max(3, 0.02 * idx.size)).sum())


def guess_up(vertices: np.ndarray, faces: np.ndarray) -> UpGuess:
    """Return the up axis of an animation ``vertices (F, V, 3)`` of ``faces (T, 3)``."""
    X = np.asarray(vertices)
    faces = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    frames = np.unique(np.linspace(0, X.shape[0] - 1, min(MAX_FRAMES, X.shape[0])).astype(int))
    ext = X.max(axis=(0, 1)) - X.min(axis=(0, 1))
    pieces, extent = {}, {}
    for name, a in AXES.items():
        counts = np.array([[slab_pieces(X[f], edges, a, s) for s in SLABS] for f in frames])
        pieces[name] = float(np.median(counts, axis=0).sum())
        extent[name] = float(ext[a])
    if pieces["y"] != pieces["z"]:
        axis = "y" if pieces["y"] > pieces["z"] else "z"
        other = "z" if axis == "y" else "y"
        reason = (f"+{axis.upper()} guessed from the data: the bottom of the mesh along "
                  f"+{axis.upper()} splits into more pieces (feet) than along "
                  f"+{other.upper()} ({pieces[axis]:g} against {pieces[other]:g} over "
                  f"{len(SLABS)} slabs)")
    else:
        axis = "z" if extent["z"] > extent["y"] * (1 + 1e-9) else "y"
        reason = (f"+{axis.upper()} guessed from the data: the bottom splits alike along "
                  f"+Y and +Z, and the mesh is {'taller' if axis == 'z' else 'at least as tall'}"
                  f" along +{axis.upper()}")
    return UpGuess(axis, pieces, extent, reason)
