"""What keeps small parts of a mesh as precise as the rest (encoder side; no format change).

A mesh of components of very different sizes (a body and a button, a sphere and a
speck) used to decode with errors far above the usual on the small parts. Two causes,
both fixed here, each by a choice only the encoder makes:

1. **Vertices merged by the key-frame grid.** Key-frames are quantised on one grid over
   the whole animation (``step = extent / (2^bits - 1)``). A part smaller than a step has
   all its vertices rounded onto one grid point: its edges have zero length, so its
   vertices have no stiffness, take no part in the basis (zero rows of ``U``) and decode
   to nothing like their positions (a 1e-3 sphere beside a unit one, 11 bits: 33 % of
   the diagonal). :func:`separate_merged_vertices` moves such vertices by one grid step,
   so that every vertex keeps an edge of non-zero length; the error this adds is at most
   one step, the key-frame's own precision.
2. **Component translations in an area-weighted basis.** The basis is M-orthonormal: a
   coefficient error ``d`` moves the vertices of mode ``u`` by ``d * u``. Each component
   has one null mode (its indicator, ``1 / sqrt(a_c)`` on it, area ``a_c``), so a
   component of a millionth of the area moves by a thousand times the error that a
   mode of the whole mesh causes. The other modes of a small component do not amplify
   the error on balance: they have eigenvalues ``A / a_c`` times higher, so a basis of
   ``k`` vectors holds about ``k a_c / A`` of them (Weyl's law), and the per-vertex
   error ``d^2 k / A`` is the same on every part. Only the null modes break that
   balance, and only when ``a_c < A / k``. :func:`null_band` gives the null modes a
   band of their own with the step ``q * sqrt(k a_min / A)`` (the step ``q`` of the
   first band when every component has at least ``A / k`` of the area, as on most
   meshes; then nothing changes).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..coding.coefficients import default_bands, default_steps
from ..coding.keyframes import (
    MAX_BITS,
    dequantize,
    encode_keyframes,
    quantization_grid,
    quantize,
)
from ..geometry.laplacian import cotmatrix

__all__ = ["band_steps", "code_keyframes", "keyframe_bits", "null_band",
           "separate_merged_vertices"]


def _edges(F: np.ndarray) -> np.ndarray:
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return E[E[:, 0] != E[:, 1]]


def _components(F: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """Face-connected components: ``(count, label (n,))``; unreferenced vertices -1."""
    E = _edges(F)
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    c, lab = connected_components(A, directed=False)
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    lab = np.where(used, lab, -1)
    keep = np.unique(lab[used])
    remap = np.full(c, -1)
    remap[keep] = np.arange(keep.size)
    return int(keep.size), np.where(used, remap[np.maximum(lab, 0)], -1)


def keyframe_bits(keys: np.ndarray, F: np.ndarray, bits: int) -> tuple[int, str | None]:
    """Return the key-frame bits to use (at least ``bits``, at most 24) so that no
    component of the mesh is flattened by the grid, and why they were raised (or None).

    A component is kept when the grid step is at most half its second-largest extent
    (its width), in every key-frame: then it spans at least two grid steps in two
    directions and keeps an area, a stiffness and a well-conditioned basis. Components
    already flat in the input (a line, a point) are not counted.

    Parameters
    ----------
    keys : (J,V,3) float64
    F : (T,3) int64
    bits : int
        The bits asked for.

    Returns
    -------
    bits : int
    reason : str or None
        A one-line explanation when the bits were raised.
    """
    keys = np.asarray(keys, dtype=np.float64)
    if keys.ndim == 2:
        keys = keys[None]
    bits = int(bits)
    F = np.asarray(F, dtype=np.int64)
    n = keys.shape[1]
    if F.size == 0 or bits >= MAX_BITS:
        return bits, None
    count, lab = _components(F, n)
    if count <= 1:
        return bits, None  # the grid spans the one component: 2^bits steps across it
    extent = float(np.ptp(keys.reshape(-1, 3), axis=0).max())
    if not extent > 0:
        return bits, None
    order = np.argsort(lab, kind="stable")
    order = order[lab[order] >= 0]
    starts = np.searchsorted(lab[order], np.arange(count))
    width = np.full(count, np.inf)
    for K in keys:
        P = K[order]
        lo = np.minimum.reduceat(P, starts, axis=0)
        hi = np.maximum.reduceat(P, starts, axis=0)
        width = np.minimum(width, np.sort(hi - lo, axis=1)[:, 1])
    width = np.where(width > 0, width, np.inf)  # flat in the input: nothing to keep
    c = int(np.argmin(width))
    if not np.isfinite(width[c]):
        return bits, None
    need = int(np.ceil(np.log2(2.0 * extent / width[c] + 1.0)))
    if need <= bits:
        return bits, None
    got = min(need, MAX_BITS)
    members = np.flatnonzero(lab == c)
    centre = keys[0, members].mean(axis=0)
    return got, (f"keyframe_bits raised from {bits} to {got}: a component of "
                 f"{members.size} vertices near ({centre[0]:.4g}, {centre[1]:.4g}, "
                 f"{centre[2]:.4g}) is {width[c]:.3g} wide, {extent / width[c]:.3g} times "
                 "less than the animation's extent"
                 + ("" if need <= MAX_BITS else f" (it needs {need} bits; 24 is the most)"))


def _active(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Vertices with stiffness, ``(n,) bool``: those the basis does not leave out (a
    vertex whose triangles all give its edges zero cotangent weight has a zero row)."""
    L = cotmatrix(P, F)
    return np.abs(L).sum(axis=1).A1 > 0


def separate_merged_vertices(keys: np.ndarray, F: np.ndarray, bits: int) -> np.ndarray:
    """Return ``keys`` with vertices moved by one grid step where the key-frame grid
    would otherwise leave a vertex without stiffness (its neighbours rounded onto one
    point, or onto it), so that every vertex keeps a row in the basis.

    A vertex is *lost* when it has stiffness in ``keys`` and none once quantised. For
    each, the vertex or one of its neighbours on a shared grid point is moved to an
    adjacent grid point (nearest the true position first) until the vertex has
    stiffness again; a moved vertex stays within 1.5 steps of where it was. Vertices
    that set the grid's bounding box never move (the grid's origin and step must not
    change); every vertex not moved keeps its grid point.

    Parameters
    ----------
    keys : (J,V,3) float64
        The key-frames to be coded.
    F : (T,3) int64
    bits : int
        The key-frame quantisation bits.

    Returns
    -------
    (J,V,3) float64
        ``keys`` itself when no vertex would be lost (the usual case), else a copy in
        which the moved vertices sit exactly on their new grid points.
    """
    keys = np.asarray(keys, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if keys.ndim == 2:
        keys = keys[None]
    bits = int(bits)
    if F.size == 0 or not 1 <= bits <= MAX_BITS:
        return keys
    origin, step = quantization_grid(keys, bits)
    top = (1 << bits) - 1
    flat = keys.reshape(-1, 3)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    out, ring, faces_of = None, None, None
    for j in range(keys.shape[0]):
        K = keys[j]
        q0 = quantize(K, origin, step, bits)
        want = _active(K, F)
        lost = want & ~_active(dequantize(q0, origin, step), F)
        if not lost.any():
            continue
        if ring is None:
            ring, faces_of = _adjacency(F, K.shape[0])
        q = q0.copy()
        fixed = ((K == lo) | (K == hi)).any(axis=1)
        exact = (K - origin) / step
        for _ in range(4):  # a move can leave a neighbour without stiffness: repeat
            for v in np.flatnonzero(lost):
                _revive(v, q, exact, fixed, ring, faces_of[v], F, origin, step, top)
            lost = want & ~_active(dequantize(q, origin, step), F)
            if not lost.any():
                break
        if out is None:
            out = keys.copy()
        moved = (q != q0).any(axis=1)
        out[j, moved] = dequantize(q[moved], origin, step)
    return keys if out is None else out


def _adjacency(F: np.ndarray, n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Neighbours and incident faces of every vertex."""
    E = _edges(F)
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    A = (A + A.T).tocsr()
    rows = np.repeat(np.arange(len(F)), 3)
    I = sp.csr_matrix((np.ones(rows.size), (F.ravel(), rows)), shape=(n, len(F)))
    return ([A.indices[A.indptr[i]:A.indptr[i + 1]] for i in range(n)],
            [I.indices[I.indptr[i]:I.indptr[i + 1]] for i in range(n)])


def _revive(v, q, exact, fixed, ring, faces, F, origin, step, top) -> None:
    """Move ``v`` or a neighbour on a shared grid point by one step until ``v`` has
    stiffness; leave ``q`` as it was when no single move does it."""
    Fv = F[faces]
    local = np.unique(Fv)

    def alive() -> bool:
        P = dequantize(q[local], origin, step)
        idx = np.searchsorted(local, Fv)
        return bool(_active(P, idx)[np.searchsorted(local, v)])

    if alive():
        return
    crowded = [u for u in ring[v] if (q[u] == q[v]).all() or
               any((q[u] == q[w]).all() for w in ring[v] if w != u)]
    for u in (v, *crowded):
        if fixed[u]:
            continue
        off = exact[u] - q[u]
        for axis in np.argsort(-np.abs(off), kind="stable"):
            first = 1 if off[axis] >= 0 else -1
            for sign in (first, -first):
                if not 0 <= q[u, axis] + sign <= top:
                    continue
                q[u, axis] += sign
                if alive():
                    return
                q[u, axis] -= sign


#: At most this many components get a null band of their own; beyond, one band holds
#: every null mode with the finest step any of them needs.
MAX_NULL_BANDS = 32


def null_band(basis, bands: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(bands, steps)`` with the null modes of small components in bands of
    their own, quantised finely enough that each component's position is as precise as
    the rest of the mesh (see the module notes).

    Parameters
    ----------
    basis : SpectralBasis
        Its first ``n_components`` columns are the components' indicator functions.
    bands : (nb+1,) int64
        Band boundaries.
    steps : (nb,) float64
        Band steps.

    Returns
    -------
    bands, steps
        Unchanged when every component has at least ``A / k`` of the area (a single
        component, most meshes). Else the null mode of each such component gets a band
        with the step ``q * sqrt(k a_c / A)`` (``q`` the step of the band it was in;
        consecutive components of enough area share a band with ``q``), and the bands
        past the null modes keep their steps.
    """
    nc, k = int(basis.n_components), int(basis.k)
    if nc <= 1:
        return bands, steps
    m = np.asarray(basis.mass, dtype=np.float64)
    total = float(m[np.asarray(basis.active, dtype=bool)].sum())
    peak = np.abs(np.asarray(basis.U[:, :nc])).max(axis=0)  # 1 / sqrt(a_c)
    if not (total > 0 and np.all(np.isfinite(peak)) and np.all(peak > 0)):
        return bands, steps
    factor = np.minimum(1.0, np.sqrt(k / total) / peak)  # sqrt(k a_c / A), at most 1
    if not (factor < 1.0).any():
        return bands, steps
    bands = np.asarray(bands, dtype=np.int64)
    steps = np.asarray(steps, dtype=np.float64)
    band_of = np.searchsorted(bands, np.arange(k), side="right") - 1
    if nc > MAX_NULL_BANDS:
        factor = np.full(nc, factor.min())
    new_bounds, new_steps = [], []
    for c in range(nc):
        start = c == 0 or factor[c] < 1.0 or factor[c - 1] < 1.0 or band_of[c] != band_of[c - 1]
        if nc > MAX_NULL_BANDS:
            start = c == 0
        if start:
            new_bounds.append(c)
            new_steps.append(float(steps[band_of[c]] * factor[c]))
    for b in range(nc, k):
        if b == nc or band_of[b] != band_of[b - 1]:
            new_bounds.append(b)
            new_steps.append(float(steps[band_of[b]]))
    new_bounds.append(k)
    return np.array(new_bounds, dtype=np.int64), np.array(new_steps, dtype=np.float64)


def band_steps(basis, q: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the bands and steps of a cluster's coefficients: the octave bands and
    tilted steps of :mod:`~spectramesh.coding.coefficients` from the step ``q``, with the
    null modes of small components in bands of their own (:func:`null_band`). The
    bands depend on the basis alone, not on ``q``."""
    bands = default_bands(basis.k)
    return null_band(basis, bands, default_steps(q, bands, tilt=tilt))


def code_keyframes(keys: np.ndarray, F: np.ndarray, bits: int, *, warn=None):
    """Code key-frames so that small components and merged vertices survive the grid:
    the bits raised where a component needs it (:func:`keyframe_bits`), merged vertices
    moved apart (:func:`separate_merged_vertices`), then the static key-frame coder
    (:func:`~spectramesh.coding.keyframes.encode_keyframes`). The one sequence of the
    codec's key-frames, rate control's candidates and the ghost's detail key-frames.

    Parameters
    ----------
    keys : (K, V, 3) float64
    F : (T, 3) int64
    bits : int
        The bits asked for.
    warn : callable, optional
        Called with the reason when the bits were raised, before the key-frames are
        coded (the caller warns at its own stack level).

    Returns
    -------
    bits : int
        The bits used.
    data : bytes
        The KEYFRAMES payload.
    decoded : (K, V, 3) float64
        The key-frames as the decoder will have them.
    """
    bits, why = keyframe_bits(keys, F, bits)
    if why and warn is not None:
        warn(why)
    keys = separate_merged_vertices(keys, F, bits)
    data, decoded = encode_keyframes(keys, F, bits=bits)
    return bits, data, decoded
