"""Large test sequences anyone can make from a small one.

:func:`long_clip` makes a long clip from a short one (time-warped, blended cycles).
:func:`refine` turns an animation into a finer one with the same motion and real
high-frequency detail: Loop subdivision of every frame with one connectivity, plus a fixed
displacement along the rest-pose normals that is carried in each triangle's local frame, so
the detail deforms with the surface (as skin detail rides on a skinned character). It is
how the big-mesh benchmarks are made (horse_gallop refined twice: about 135k vertices), and
it is deterministic: the same input gives the same output on every machine.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..animation import Animation
from ..errors import UsageError

__all__ = ["long_clip", "long_clip_frames", "loop_subdivision", "refine"]

#: Wavelength of the detail pattern in mean edge lengths of the finest mesh.
DETAIL_WAVELENGTH = 5.0
#: Amplitude of the detail at ``detail = 1`` in mean edge lengths of the finest mesh.
DETAIL_AMPLITUDE = 0.3
#: Plane waves summed into the detail pattern.
DETAIL_WAVES = 24


def loop_subdivision(F: np.ndarray, n_vertices: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """Return one level of Loop subdivision as a linear map and the new faces.

    Parameters
    ----------
    F : (m,3) int64
        Triangles.
    n_vertices : int
        Vertices of the coarse mesh (unreferenced ones are kept, unmoved).

    Returns
    -------
    S : (n + e, n) scipy.sparse.csr_matrix
        Fine positions are ``S @ V`` for coarse positions ``V (n,3)`` of any frame: the
        coarse vertices first (same indices), then one vertex per edge, in order of first
        appearance in ``F_fine``.
    F_fine : (4m,3) int64
        Triangle ``t = (a, b, c)`` becomes faces ``4t … 4t+3``: ``(a, ab, ca)``,
        ``(b, bc, ab)``, ``(c, ca, bc)``, ``(ab, bc, ca)`` (orientation kept; the
        children of a face stay together, so a face-order coder keeps its locality).

    Notes
    -----
    Loop's rules (Loop 1987): an edge shared by two triangles gets ``3/8`` of its ends
    and ``1/8`` of the two opposite corners, any other edge (boundary, non-manifold) its
    midpoint; an interior vertex of valence ``k`` keeps ``1 - k beta`` of itself and
    ``beta = (5/8 - (3/8 + cos(2 pi / k) / 4)^2) / k`` of each neighbour; a vertex on
    exactly two boundary edges ``3/4`` of itself and ``1/8`` of each boundary neighbour;
    any other vertex (a corner, a non-manifold vertex) stays put. Every row sums to one,
    so the map commutes with rigid motions and keeps the connectivity of every frame.
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(n_vertices)
    m = F.shape[0]
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # (3m,2), per corner
    opp = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])  # the corner opposite each half-edge
    key = np.sort(half, axis=1)
    edges, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    e = edges.shape[0]
    inner = count == 2
    rows, cols, vals = [], [], []
    # edge points
    w_end = np.where(inner, 3.0 / 8.0, 0.5)
    for c in (0, 1):
        rows.append(n + np.arange(e))
        cols.append(edges[:, c])
        vals.append(w_end)
    sel = inner[inv]
    rows.append(n + inv[sel])
    cols.append(opp[sel])
    vals.append(np.full(int(sel.sum()), 1.0 / 8.0))
    # vertex points
    nb = np.concatenate([edges, edges[:, ::-1]])  # (2e,2): vertex, neighbour
    nb_inner = np.concatenate([inner, inner])
    valence = np.bincount(nb[:, 0], minlength=n)
    n_bound = np.bincount(nb[~nb_inner, 0], minlength=n)
    interior = (valence > 0) & (n_bound == 0)
    rim = n_bound == 2
    k = np.maximum(valence, 1).astype(np.float64)
    beta = (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2.0 * np.pi / k)) ** 2) / k
    self_w = np.where(interior, 1.0 - valence * beta, np.where(rim, 0.75, 1.0))
    rows.append(np.arange(n))
    cols.append(np.arange(n))
    vals.append(self_w)
    s_int = interior[nb[:, 0]]
    rows.append(nb[s_int, 0])
    cols.append(nb[s_int, 1])
    vals.append(beta[nb[s_int, 0]])
    s_rim = rim[nb[:, 0]] & ~nb_inner
    rows.append(nb[s_rim, 0])
    cols.append(nb[s_rim, 1])
    vals.append(np.full(int(s_rim.sum()), 1.0 / 8.0))
    S = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n + e, n))
    mid = n + inv.reshape(3, m).T  # (m,3): new vertex of edge 01, 12, 20
    a, b, c = F.T
    ab, bc, ca = mid.T
    F_fine = np.stack([np.c_[a, ab, ca], np.c_[b, bc, ab], np.c_[c, ca, bc],
                       np.c_[ab, bc, ca]], axis=1).reshape(4 * m, 3)
    # Number the edge vertices in order of first appearance in the new faces, as a mesh
    # file written face by face would (the connectivity coder then meets labels in order).
    flat = F_fine.ravel()
    first = np.full(e, flat.size, dtype=np.int64)
    np.minimum.at(first, flat[flat >= n] - n, np.flatnonzero(flat >= n))
    order = np.argsort(first, kind="stable")  # order[new label - n] = old label - n
    relabel = np.concatenate([np.arange(n), n + np.argsort(order, kind="stable")])
    S = S[np.concatenate([np.arange(n), n + order])]
    return S.tocsr(), relabel[F_fine].astype(np.int64)


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(n,3)`` (zero where undefined)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for c in range(3):
        np.add.at(N, F[:, c], fn)
    ln = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, ln, out=np.zeros_like(N), where=ln > 0)


def _triangle_frames(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Orthonormal frames ``(..., m, 3, 3)`` of the triangles (rows: edge, bitangent,
    normal) of positions ``X (..., n, 3)``; a degenerate triangle gets the identity."""
    e1 = X[..., F[:, 1], :] - X[..., F[:, 0], :]
    e2 = X[..., F[:, 2], :] - X[..., F[:, 0], :]
    nrm = np.cross(e1, e2)
    l1 = np.linalg.norm(e1, axis=-1, keepdims=True)
    ln = np.linalg.norm(nrm, axis=-1, keepdims=True)
    ok = (l1 > 0) & (ln > 0)
    t = np.divide(e1, l1, out=np.zeros_like(e1), where=ok)
    nn = np.divide(nrm, ln, out=np.zeros_like(nrm), where=ok)
    b = np.cross(nn, t)
    R = np.stack([t, b, nn], axis=-2)
    eye = np.broadcast_to(np.eye(3), R.shape)
    return np.where(ok[..., None], R, eye)


def _detail_pattern(P: np.ndarray, wavelength: float, seed: int) -> np.ndarray:
    """A band-limited pattern ``(n,)`` of unit RMS at rest positions ``P (n,3)``: plane
    waves of one wavelength in fixed pseudo-random directions and phases."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(DETAIL_WAVES, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    phase = rng.uniform(0.0, 2.0 * np.pi, DETAIL_WAVES)
    k = 2.0 * np.pi / wavelength
    h = np.sin(k * (P @ d.T) + phase).sum(axis=1)
    return h * np.sqrt(2.0 / DETAIL_WAVES)


def refine(animation: Animation, levels: int = 2, detail: float = 1.0, *,
           seed: int = 0) -> Animation:
    """Return a finer animation: Loop-subdivided frames plus detail that rides on them.

    Parameters
    ----------
    animation : Animation
        The sequence to refine (any connectivity; its vertex order is kept: the coarse
        vertices come first at every level).
    levels : int
        Loop subdivision steps (each multiplies the triangles by four, the vertices by
        about four); 0 keeps the mesh and only adds detail.
    detail : float
        Amplitude of the detail, in units of :data:`DETAIL_AMPLITUDE` mean edge lengths of
        the finest rest mesh (0: plain subdivision).
    seed : int
        Seed of the detail pattern's directions and phases.

    Returns
    -------
    Animation
        ``vertices (F, n_fine, 3) float64``, ``faces (4**levels * T, 3) int64``, same
        times, fps and name (``"<name> refined <levels>"``).

    Notes
    -----
    The detail is the height field ``h`` of a sum of plane waves (wavelength
    :data:`DETAIL_WAVELENGTH` fine edge lengths) evaluated at the rest positions (frame 0)
    and displaced along the rest-pose vertex normals. Each fine vertex's displacement is
    written in the orthonormal frame of its first incident triangle at rest and rebuilt in
    that triangle's frame in every frame, so it turns and stretches with the surface.
    """
    if not isinstance(animation, Animation):
        raise UsageError("refine() takes an Animation")
    if isinstance(levels, bool) or int(levels) != levels or levels < 0 or levels > 6:
        raise UsageError(f"levels must be an integer in 0..6, got {levels!r}")
    if not np.isfinite(detail) or detail < 0:
        raise UsageError(f"detail must be a finite number >= 0, got {detail!r}")
    X, F = animation.vertices, animation.faces
    for _ in range(int(levels)):
        S, F = loop_subdivision(F, X.shape[1])
        nf, n = X.shape[:2]
        X = (S @ X.transpose(1, 0, 2).reshape(n, 3 * nf)).reshape(-1, nf, 3).transpose(1, 0, 2)
        X = np.ascontiguousarray(X)
    if detail > 0:
        rest = X[0]
        used = np.zeros(X.shape[1], dtype=bool)
        used[F.ravel()] = True
        edge = np.linalg.norm(rest[F[:, [1, 2, 0]]] - rest[F], axis=2).mean()
        h = detail * DETAIL_AMPLITUDE * edge * _detail_pattern(
            rest / edge, DETAIL_WAVELENGTH, seed)
        D = h[:, None] * _vertex_normals(rest, F)  # (n,3) rest displacement
        # each vertex's first incident triangle carries its displacement
        corner = np.full(X.shape[1], F.shape[0], dtype=np.int64)
        np.minimum.at(corner, F.ravel(), np.repeat(np.arange(F.shape[0]), 3))
        tri = np.where(used, corner, 0)
        R0 = _triangle_frames(rest, F)[tri]  # (n,3,3)
        local = np.einsum("nij,nj->ni", R0, D)
        local[~used] = 0.0
        out = np.empty_like(X)
        for f in range(X.shape[0]):  # one frame at a time: (m,3,3) temporaries only
            R = _triangle_frames(X[f], F)[tri]
            out[f] = X[f] + np.einsum("nji,nj->ni", R, local)
        X = out
    name = f"{animation.name} refined {levels}" if animation.name else None
    return Animation(X, F, times=animation.times, fps=animation.fps, name=name)


# --------------------------------------------------------------------------- long clips


def _playhead(n_out: int, n_src: int, rng: np.random.Generator, speed: tuple[float, float]
              ) -> np.ndarray:
    """Return ``(n_out,)`` fractional source frames: a ping-pong play of ``n_src`` frames at
    a rate that drifts smoothly within ``speed`` (no two cycles alike)."""
    lo, hi = speed
    knots = max(4, n_out // 50 + 2)  # a new rate every ~50 frames, smoothly interpolated
    rates = rng.uniform(lo, hi, size=knots)
    rate = np.interp(np.linspace(0, knots - 1, n_out), np.arange(knots), rates)
    u = rng.uniform(0, n_src - 1) + np.concatenate([[0.0], np.cumsum(rate[:-1])])
    period = 2.0 * (n_src - 1)
    u = np.mod(u, period)
    return np.where(u <= n_src - 1, u, period - u)  # forward, then back: continuous


def long_clip_frames(animation: Animation, n_frames: int, *, seed: int = 0,
                     speed: tuple[float, float] = (0.6, 1.5), blend: float = 0.4,
                     chunk: int = 256):
    """Yield a long clip made from ``animation`` chunk by chunk (see :func:`long_clip`):
    ``(start, frames (m, V, 3) float64)``, so a caller can write it without holding it.
    The arguments are checked at the call, not at the first frame."""
    X = animation.vertices
    n_src = X.shape[0]
    if isinstance(n_frames, bool) or int(n_frames) != n_frames or n_frames < 1:
        raise UsageError(f"n_frames must be a positive integer, got {n_frames!r}")
    if n_src < 2:
        raise UsageError("a long clip needs a source of at least 2 frames")
    lo, hi = speed
    if not (0 < lo <= hi) or not np.isfinite(hi):
        raise UsageError(f"speed must be (low, high) with 0 < low <= high, got {speed!r}")
    if not 0 <= blend <= 0.5:
        raise UsageError(f"blend must be in [0, 0.5], got {blend!r}")
    n_frames = int(n_frames)
    rng = np.random.default_rng(seed)
    heads = [_playhead(n_frames, n_src, rng, (lo, hi)) for _ in range(2)]
    # the second voice's weight drifts slowly between 0 and ``blend``
    knots = max(4, n_frames // 80 + 2)
    wk = rng.uniform(0, blend, size=knots)
    w = np.interp(np.linspace(0, knots - 1, n_frames), np.arange(knots), wk)

    def sample(u: np.ndarray) -> np.ndarray:
        i = np.minimum(np.floor(u).astype(np.int64), n_src - 2)
        s = (u - i)[:, None, None]
        return (1.0 - s) * X[i] + s * X[i + 1]

    def chunks():
        for a in range(0, n_frames, chunk):
            b = min(a + chunk, n_frames)
            ww = w[a:b, None, None]
            yield a, (1.0 - ww) * sample(heads[0][a:b]) + ww * sample(heads[1][a:b])

    return chunks()


def long_clip(animation: Animation, n_frames: int, *, seed: int = 0,
              speed: tuple[float, float] = (0.6, 1.5), blend: float = 0.4) -> Animation:
    """Return a long clip made from a short one: time-warped, blended cycles.

    Two play-heads run through the source forward and back (ping-pong: no jump at the
    ends) at rates that drift smoothly within ``speed``; the output blends their
    (linearly interpolated) poses with a weight that drifts in ``[0, blend]``. No two
    cycles repeat, motion stays continuous, and the poses stay those of the source's
    family: a long simulation-like cache from a short clip, deterministically.

    Parameters
    ----------
    animation : Animation
        The source clip (at least 2 frames).
    n_frames : int
        Frames of the result.
    seed : int
        Seed of the rates, phases and blend weights.
    speed : (float, float)
        Range of the play rate, in source frames per output frame.
    blend : float
        Largest weight of the second play-head, in ``[0, 0.5]``.

    Returns
    -------
    Animation
        ``vertices (n_frames, V, 3) float64``, the source's faces and fps, name
        ``"<name> long <n_frames>"``. For clips too big to hold, write
        :func:`long_clip_frames` to a file chunk by chunk instead.
    """
    if not isinstance(animation, Animation):
        raise UsageError("long_clip() takes an Animation")
    parts = long_clip_frames(animation, n_frames, seed=seed, speed=speed, blend=blend)
    X = np.empty((int(n_frames), animation.n_vertices, 3))
    for a, Y in parts:
        X[a:a + Y.shape[0]] = Y
    return Animation(X, animation.faces, fps=animation.fps,
                     name=f"{animation.name or 'clip'} long {int(n_frames)}")
