"""The static coder of the key-frames: quantised positions, predicted along the mesh.

All key-frames share one quantisation grid (``origin`` + ``step`` of a cube around all of
them, stored as float64), so that later ones can be predicted from earlier ones on
integers. The decoded positions are ``q * step + origin`` computed by this module in
float64 on both sides: the encoder returns exactly what :func:`decode_keyframes` gives,
bit for bit, on any machine (elementwise IEEE operations only, no library's float output).
The vertex order is the caller's; the faces are only read (code them with
:mod:`spectramesh.coding.connectivity`).

Prediction follows a traversal that the decoder repeats from ``F`` alone
(:func:`coding_order`): a greedy walk that always codes next the vertex with the most
parallelograms over vertices already coded (then the most coded neighbours, then the
lowest index), one component after another. Each vertex is predicted by the rounded mean
of all those parallelograms ``q[a] + q[b] - q[c]`` (multi-way parallelogram prediction;
4-16 % fewer bits than one parallelogram along a breadth-first walk on the real
sequences), or of its coded neighbours where it has none. Per key-frame the encoder picks
the cheapest of

===========  ========================================================================
mode         residual coded
===========  ========================================================================
INTRA        ``q_j - P(q_j)`` (parallelogram; the only mode of the first key-frame)
DELTA        ``q_j - q_{j-1}``
PARA_DELTA   ``(q_j - P(q_j)) - (q_{j-1} - P(q_{j-1}))``: the previous key-frame's
             parallelogram errors are the prediction of this one's
===========  ========================================================================

and codes the three coordinate bands with :mod:`spectramesh.coding.entropy`.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ..bitstream.primitives import ByteReader, ByteWriter
from ..errors import FaceIndexError, InputError, NonFiniteError
from . import entropy

__all__ = [
    "DEFAULT_BITS",
    "KeyframeMode",
    "Traversal",
    "coding_order",
    "decode_keyframes",
    "dequantize",
    "legacy_coding_order",
    "encode_keyframes",
    "quantization_grid",
    "quantize",
    "read_keyframes",
    "write_keyframes",
]

DEFAULT_BITS = 12
#: Traversal methods, fixed forever: 0 = breadth-first, one parallelogram (format 1.0
#: streams, whose payload starts with the bits byte); 1 = greedy multi-parallelogram
#: (:func:`coding_order`), whose payload starts with ``METHOD_TAG | 1``, then bits.
METHOD_TAG = 0x80
METHOD_GREEDY = 1
MIN_BITS, MAX_BITS = 4, 24
MAX_KEYFRAMES = 1 << 16


class KeyframeMode(IntEnum):
    """How one key-frame is predicted. Values are fixed forever."""

    INTRA = 0
    DELTA = 1
    PARA_DELTA = 2


# --------------------------------------------------------------------------- traversal


@dataclass(frozen=True)
class Traversal:
    """The prediction structure of a mesh, a pure function of ``(F, n_vertices)``.

    Vertex ``v`` is predicted as the rounded mean of its *terms*
    ``q[a] + q[b] - q[c]``: its parallelograms over faces already coded, or, where there
    is none, its coded neighbours (terms ``(u, n, n)``) or the previous vertex; index
    ``n`` is a virtual vertex at the origin of the grid. The mean of ``k`` terms summing
    to ``S`` is ``floor((S + k // 2) / k)``, in integers.

    Attributes
    ----------
    waves : list of (k,) int64 arrays
        Vertices in coding order, grouped so that each group depends only on earlier
        groups: the decoder rebuilds one group per vectorised step.
    indptr : (n+1,) int64 array
        Terms of vertex ``v``: ``terms[indptr[v]:indptr[v+1]]``.
    terms : (T,3) int64 array
        ``(a, b, c)`` per term, indices in ``0..n``.
    """

    waves: list
    indptr: np.ndarray
    terms: np.ndarray

    @property
    def order(self) -> np.ndarray:
        """(n,) int64: every vertex once, in coding order."""
        return np.concatenate(self.waves) if self.waves else np.zeros(0, np.int64)

    def _mean(self, qx: np.ndarray, verts: np.ndarray) -> np.ndarray:
        """Rounded mean of the terms of ``verts`` over ``qx`` ((n+1, d), row n zero)."""
        lo, hi = self.indptr[verts], self.indptr[verts + 1]
        k = hi - lo
        rows = np.repeat(lo - np.cumsum(k) + k, k) + np.arange(int(k.sum()))
        t = self.terms[rows]
        vals = qx[t[:, 0]] + qx[t[:, 1]] - qx[t[:, 2]]
        S = np.add.reduceat(vals, np.cumsum(k) - k, axis=0)
        return np.floor_divide(S + (k // 2)[:, None], k[:, None])

    def predict(self, q: np.ndarray) -> np.ndarray:
        """Return ``P(q)``, the prediction of every vertex from the others, ``(n,d)``."""
        n = len(self.indptr) - 1
        if n == 0:
            return q.copy()
        qx = np.concatenate([q, np.zeros((1, q.shape[1]), q.dtype)])
        return self._mean(qx, np.arange(n))

    def reconstruct(self, residual: np.ndarray, offset: np.ndarray | None = None) -> np.ndarray:
        """Inverse of ``q - P(q) - offset``: rebuild ``q (n,d)`` wave by wave."""
        n = len(self.indptr) - 1
        qx = np.zeros((n + 1, residual.shape[1]), dtype=np.int64)
        base = residual if offset is None else residual + offset
        for w in self.waves:
            qx[w] = base[w] + self._mean(qx, w)
        return qx[:n]


def _parallelograms(F: np.ndarray) -> np.ndarray:
    """Every parallelogram ``(v, a, b, c)`` of the mesh: faces ``(a, b, v)`` and
    ``(a, b, c)`` (any orientation) share the edge ``ab``; ``(P,4)`` int64, sorted.

    An edge of k faces gives all k (k - 1) ordered pairs; degenerate faces give none.
    """
    m = len(F)
    if m == 0:
        return np.zeros((0, 4), dtype=np.int64)
    a = F.ravel()
    b = F[:, [1, 2, 0]].ravel()
    v = F[:, [2, 0, 1]].ravel()
    ok = (a != b) & (v != a) & (v != b)
    a, b, v = a[ok], b[ok], v[ok]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    srt = np.lexsort((v, hi, lo))
    lo, hi, v = lo[srt], hi[srt], v[srt]
    new = np.ones(lo.size, dtype=bool)
    new[1:] = (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])
    gstart = np.flatnonzero(new)
    gid = np.cumsum(new) - 1
    size = np.diff(np.append(gstart, lo.size))[gid]
    src = np.repeat(np.arange(lo.size), size)
    dst = gstart[gid[src]] + np.arange(src.size) - np.repeat(np.cumsum(size) - size, size)
    keep = v[src] != v[dst]
    src, dst = src[keep], dst[keep]
    P = np.stack([v[src], lo[src], hi[src], v[dst]], axis=1)
    return P[np.lexsort(P.T[::-1])]


def _csr(owner: np.ndarray, values: np.ndarray, n: int) -> tuple[list, list]:
    """Per owner 0..n-1, the list of its ``values`` (rows already sorted by owner)."""
    ptr = np.searchsorted(owner, np.arange(n + 1)).tolist()
    vals = values.tolist()
    return ptr, vals


def coding_order(F, n_vertices: int) -> Traversal:
    """Return the traversal that orders and predicts the vertices of the mesh ``F``.

    Greedy, deterministic by construction (integer keys only): the next vertex is the one
    with the most parallelograms over vertices already coded, then the most coded
    neighbours, then the lowest index; a new component starts at its lowest vertex.
    Unreferenced vertices come last, predicted from the last coded vertex.

    Parameters
    ----------
    F : (m,3) integer array
    n_vertices : int

    Returns
    -------
    Traversal
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = int(n_vertices)
    P = _parallelograms(F)
    # neighbours (undirected, no self loops), and the parallelograms each vertex is in
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    key = np.unique(np.concatenate([e[:, 0] * n + e[:, 1], e[:, 1] * n + e[:, 0]]))
    e = np.stack([key // n, key % n], axis=1)  # sorted by (vertex, neighbour)
    nb_ptr, nb = _csr(e[:, 0], e[:, 1], n)
    member = np.concatenate([P[:, 1], P[:, 2], P[:, 3]])
    pid = np.tile(np.arange(len(P)), 3)
    srt = np.argsort(member, kind="stable")
    in_ptr, in_p = _csr(member[srt], pid[srt], n)
    owner = P[:, 0].tolist()
    need = [3] * len(P)
    avail = [0] * n
    nbdone = [0] * n
    done = [False] * n
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    order: list[int] = []
    heap: list[tuple[int, int, int]] = []
    push, pop = heapq.heappush, heapq.heappop
    for start in np.flatnonzero(used).tolist():
        if done[start]:
            continue
        push(heap, (0, 0, start))
        while heap:
            na, nn, v = pop(heap)
            if done[v] or na != -avail[v] or nn != -nbdone[v]:
                continue  # a stale entry
            done[v] = True
            order.append(v)
            for i in range(in_ptr[v], in_ptr[v + 1]):
                p = in_p[i]
                need[p] -= 1
                if need[p] == 0:
                    w = owner[p]
                    if not done[w]:
                        avail[w] += 1
                        push(heap, (-avail[w], -nbdone[w], w))
            for i in range(nb_ptr[v], nb_ptr[v + 1]):
                u = nb[i]
                if not done[u]:
                    nbdone[u] += 1
                    push(heap, (-avail[u], -nbdone[u], u))
    rest = np.flatnonzero(~used)
    pos = np.empty(n + 1, dtype=np.int64)
    pos[order] = np.arange(len(order))
    pos[rest] = len(order) + np.arange(rest.size)
    pos[n] = -1  # the virtual vertex comes first
    # terms: parallelograms over earlier vertices; else earlier neighbours; else the
    # previous vertex (the virtual one for the very first)
    ok = pos[P[:, 1:]].max(axis=1) < pos[P[:, 0]]
    par = P[ok]
    has = np.zeros(n, dtype=bool)
    has[par[:, 0]] = True
    en = e[(pos[e[:, 1]] < pos[e[:, 0]]) & ~has[e[:, 0]]]
    hasn = has.copy()
    hasn[en[:, 0]] = True
    seq = np.concatenate([np.array(order, dtype=np.int64), rest])
    prev = np.concatenate([[n], seq[:-1]])
    lone = ~hasn[seq]
    virt = np.full(len(en), n)
    T = np.concatenate([
        par,
        np.stack([en[:, 0], en[:, 1], virt, virt], axis=1),
        np.stack([seq[lone], prev[lone], np.full(lone.sum(), n), np.full(lone.sum(), n)],
                 axis=1),
    ]).astype(np.int64)
    T = T[np.lexsort(T.T[::-1])]
    indptr = np.searchsorted(T[:, 0], np.arange(n + 1))
    terms = T[:, 1:]
    # waves: one more than the deepest vertex a vertex's terms use
    depth = np.zeros(n + 1, dtype=np.int64)
    depth[n] = -1
    tl = terms.tolist()
    ip = indptr.tolist()
    dl = depth.tolist()
    for v in seq.tolist():
        d = -1
        for i in range(ip[v], ip[v + 1]):
            a, b, c = tl[i]
            d = max(d, dl[a], dl[b], dl[c])
        dl[v] = d + 1
    depth = np.array(dl[:n], dtype=np.int64)
    srt = np.lexsort((pos[:n], depth))
    cuts = np.flatnonzero(np.diff(depth[srt])) + 1
    waves = np.split(srt.astype(np.int64), cuts) if n else []
    return Traversal(waves, indptr.astype(np.int64), terms)


def _face_adjacency(F: np.ndarray):
    """CSR adjacency across shared edges: for face f, rows ``indptr[f]:indptr[f+1]`` of
    ``(slot, neighbour)``, sorted by (slot, neighbour). An edge of k faces links all pairs.
    """
    m = len(F)
    hf = np.repeat(np.arange(m, dtype=np.int64), 3)
    hs = np.tile(np.arange(3, dtype=np.int64), m)
    a = F.ravel()
    b = F[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    srt = np.lexsort((hs, hf, hi, lo))
    lo_s, hi_s = lo[srt], hi[srt]
    new = np.ones(srt.size, dtype=bool)
    new[1:] = (lo_s[1:] != lo_s[:-1]) | (hi_s[1:] != hi_s[:-1])
    gstart = np.flatnonzero(new)
    gsize = np.diff(np.append(gstart, srt.size))
    gid = np.cumsum(new) - 1
    size = gsize[gid]  # per sorted record: size of its edge group
    src = np.repeat(np.arange(srt.size), size)
    within = np.arange(src.size) - np.repeat(np.cumsum(size) - size, size)
    dst = gstart[gid[src]] + within
    src_f, src_s, dst_f = hf[srt[src]], hs[srt[src]], hf[srt[dst]]
    keep = (src_f != dst_f) & (a[srt[src]] != b[srt[src]])  # no self links, no 0-length edges
    src_f, src_s, dst_f = src_f[keep], src_s[keep], dst_f[keep]
    o = np.lexsort((dst_f, src_s, src_f))
    src_f, src_s, dst_f = src_f[o], src_s[o], dst_f[o]
    indptr = np.searchsorted(src_f, np.arange(m + 1))
    return indptr, src_s, dst_f


def legacy_coding_order(F, n_vertices: int) -> Traversal:
    """Return the traversal of key-frame method 0 (format 1.0 streams; decoding only).

    Breadth-first over the faces across shared edges; the root of each component is its
    lowest-numbered face; children in order of (parent, edge slot, face index); each
    vertex has one term, the parallelogram over the face it was reached from. Unreferenced
    vertices come last, predicted from the last coded vertex.

    Parameters
    ----------
    F : (m,3) integer array
    n_vertices : int

    Returns
    -------
    Traversal
    """
    F = np.asarray(F, dtype=np.int64)
    n, m = int(n_vertices), len(F)
    indptr, nb_slot, nb_face = _face_adjacency(F) if m else (np.zeros(1, np.int64),) * 3
    A = np.full(n, n, dtype=np.int64)
    B, C = A.copy(), A.copy()
    visited = np.zeros(m, dtype=bool)
    introduced = np.zeros(n, dtype=bool)
    waves = []
    last = n  # the last vertex of a root chain (virtual at first)
    ptr = 0
    while True:
        while ptr < m and visited[ptr]:
            ptr += 1
        if ptr == m:
            break
        visited[ptr] = True
        for v in F[ptr].tolist():  # the root face: a chain, one vertex per wave
            if not introduced[v]:
                introduced[v] = True
                A[v] = B[v] = C[v] = last
                last = v
                waves.append(np.array([v], dtype=np.int64))
        frontier = np.array([ptr], dtype=np.int64)
        while frontier.size:
            lens = indptr[frontier + 1] - indptr[frontier]
            rows = np.repeat(indptr[frontier] - np.cumsum(lens) + lens, lens) + np.arange(
                lens.sum())
            parent = np.repeat(frontier, lens)
            slot, child = nb_slot[rows], nb_face[rows]
            free = ~visited[child]
            parent, slot, child = parent[free], slot[free], child[free]
            if not child.size:
                break
            _, first = np.unique(child, return_index=True)
            first.sort()  # keep the walk's order: (parent, slot, face)
            parent, slot, child = parent[first], slot[first], child[first]
            visited[child] = True
            # new vertices of this level, first occurrence wins, in corner order
            cv = F[child].ravel()
            cand = np.flatnonzero(~introduced[cv])
            _, fi = np.unique(cv[cand], return_index=True)
            pick = cand[np.sort(fi)]
            v = cv[pick]
            if v.size:
                p, s = parent[pick // 3], slot[pick // 3]
                A[v] = F[p, s]
                B[v] = F[p, (s + 1) % 3]
                C[v] = F[p, (s + 2) % 3]
                introduced[v] = True
                waves.append(v)
            frontier = child
        last = int(waves[-1][-1]) if waves else n
    rest = np.flatnonzero(~introduced)
    if rest.size:
        A[rest] = B[rest] = C[rest] = last
        waves.append(rest.astype(np.int64))
    terms = np.stack([A, B, C], axis=1)
    return Traversal(waves, np.arange(n + 1, dtype=np.int64), terms)


# --------------------------------------------------------------------------- quantisation


def quantization_grid(keys: np.ndarray, bits: int = DEFAULT_BITS) -> tuple[np.ndarray, float]:
    """Return the common grid of the key-frames: ``origin (3,) float64`` and ``step``.

    The grid is a cube: ``step = largest extent / (2**bits - 1)`` over all key-frames, so
    that every coordinate is within ``step / 2`` of a grid point.
    """
    keys = np.asarray(keys, dtype=np.float64).reshape(-1, 3)
    origin = keys.min(axis=0)
    extent = float((keys.max(axis=0) - origin).max())
    step = extent / float((1 << bits) - 1) if extent > 0 else 1.0
    return origin, step


def dequantize(q: np.ndarray, origin: np.ndarray, step: float) -> np.ndarray:
    """Return the positions of grid points ``q (..., 3)``: ``q * step + origin`` in float64."""
    return q.astype(np.float64) * np.float64(step) + np.asarray(origin, dtype=np.float64)


def quantize(keys: np.ndarray, origin: np.ndarray, step: float, bits: int) -> np.ndarray:
    """Grid indices ``(..., 3) int64`` of ``keys`` on the grid ``origin + step * q``, clipped
    to ``[0, 2^bits)``; :func:`dequantize` is its inverse on the grid."""
    q = np.rint((keys - origin) / step).astype(np.int64)
    return np.clip(q, 0, (1 << bits) - 1)


# --------------------------------------------------------------------------- coding


def _check(keys, F) -> tuple[np.ndarray, np.ndarray]:
    keys = np.asarray(keys, dtype=np.float64)
    if keys.ndim == 2:
        keys = keys[None]
    if keys.ndim != 3 or keys.shape[2] != 3 or keys.shape[0] == 0 or keys.shape[1] == 0:
        raise InputError(f"key-frames must be a (J,V,3) array, got shape {keys.shape}")
    if keys.shape[0] > MAX_KEYFRAMES:
        raise InputError(f"at most {MAX_KEYFRAMES} key-frames, got {keys.shape[0]}")
    if not np.isfinite(keys).all():
        raise NonFiniteError("key-frame positions contain NaN or Inf")
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or F.dtype.kind not in "iu":
        raise InputError(f"faces must be an (m,3) integer array, got {F.dtype} {F.shape}")
    F = F.astype(np.int64)
    if F.size and (F.min() < 0 or F.max() >= keys.shape[1]):
        raise FaceIndexError(f"face indices must be in [0, {keys.shape[1]})")
    return keys, F


def _residual(mode: KeyframeMode, q, q_prev, tr: Traversal) -> np.ndarray:
    if mode == KeyframeMode.INTRA:
        return q - tr.predict(q)
    if mode == KeyframeMode.DELTA:
        return q - q_prev
    return (q - tr.predict(q)) - (q_prev - tr.predict(q_prev))


def _rebuild(mode: KeyframeMode, r, q_prev, tr: Traversal) -> np.ndarray:
    if mode == KeyframeMode.INTRA:
        return tr.reconstruct(r)
    if mode == KeyframeMode.DELTA:
        return r + q_prev
    return tr.reconstruct(r, q_prev - tr.predict(q_prev))


def write_keyframes(writer: ByteWriter, keys, F, *, bits: int = DEFAULT_BITS,
                    modes=None) -> np.ndarray:
    """Append the coded key-frames to ``writer``; return them as decoded.

    See :func:`encode_keyframes`. ``modes`` (one :class:`KeyframeMode` per key-frame)
    forces the prediction, for measurements; by default the cheapest is chosen.
    """
    keys, F = _check(keys, F)
    if not MIN_BITS <= int(bits) <= MAX_BITS:
        raise InputError(f"bits must be in [{MIN_BITS}, {MAX_BITS}], got {bits}")
    bits = int(bits)
    J, n, _ = keys.shape
    origin, step = quantization_grid(keys, bits)
    q = quantize(keys, origin, step, bits)
    tr = coding_order(F, n)
    order = tr.order
    writer.u8(METHOD_TAG | METHOD_GREEDY).u8(bits).varint(J)
    for x in origin:
        writer.f64(float(x))
    writer.f64(step)
    for j in range(J):
        options = [KeyframeMode.INTRA] if j == 0 else list(KeyframeMode)
        if modes is not None:
            options = [KeyframeMode(modes[j])]
            if j == 0 and options[0] != KeyframeMode.INTRA:
                raise InputError("the first key-frame can only be coded INTRA")
        best = None
        for mode in options:
            r = _residual(mode, q[j], q[j - 1] if j else None, tr)[order]
            cost = sum(entropy.code_length_bits(r[:, c]) for c in range(3))
            if best is None or cost < best[0]:
                best = (cost, mode, r)
        _, mode, r = best
        writer.u8(int(mode))
        entropy.write_bands(writer, [r[:, 0], r[:, 1], r[:, 2]])
    return dequantize(q, origin, step)


def encode_keyframes(keys, F, *, bits: int = DEFAULT_BITS) -> tuple[bytes, np.ndarray]:
    """Return the coded key-frames and the key-frames exactly as the decoder will get them.

    Parameters
    ----------
    keys : (J,V,3) float array
        Key-frame positions (one (V,3) array is taken as J = 1), finite.
    F : (m,3) integer array
        The faces (the prediction structure; not stored here).
    bits : int
        Quantisation bits per coordinate over the common bounding cube (4-24).

    Returns
    -------
    data : bytes
        Deterministic: the same input gives the same bytes.
    decoded : (J,V,3) float64 array
        Bit-identical to ``decode_keyframes(data, F, V)``; within ``step / 2`` of
        ``keys`` per coordinate.
    """
    w = ByteWriter()
    decoded = write_keyframes(w, keys, F, bits=bits)
    return w.getvalue(), decoded


#: Fewest bytes one key-frame can take (mode byte, three band headers).
MIN_KEYFRAME_BYTES = 9
#: Decoded positions stay below this magnitude (no overflow in ``q * step + origin``).
MAX_ABS_POSITION = 1e300


def read_keyframes(reader: ByteReader, F, n_vertices: int,
                   n_keyframes: int | None = None) -> np.ndarray:
    """Read key-frames written by :func:`write_keyframes`: ``(J,V,3)`` float64.

    ``n_keyframes``, when given, is the count the caller expects (the cluster count): any
    other is refused before anything is allocated. Raises only FormatError subclasses on
    defective bytes.
    """
    F = np.asarray(F, dtype=np.int64)
    n = int(n_vertices)
    at = reader.pos
    bits = reader.u8("key-frame method or quantisation bits")
    order_of = legacy_coding_order
    if bits == METHOD_TAG | METHOD_GREEDY:
        order_of = coding_order
        at = reader.pos
        bits = reader.u8("quantisation bits")
    if not MIN_BITS <= bits <= MAX_BITS:
        raise reader.corrupt(f"quantisation bits {bits} outside [{MIN_BITS}, {MAX_BITS}]",
                             at=at)
    at = reader.pos
    J = reader.varint("key-frame count", max_value=MAX_KEYFRAMES)
    if J == 0:
        raise reader.corrupt("no key-frames", at=at)
    if n_keyframes is not None and J != n_keyframes:
        raise reader.corrupt(f"{J} key-frames, the stream has {n_keyframes} clusters", at=at)
    if J * MIN_KEYFRAME_BYTES > reader.remaining:
        raise reader.truncated(f"{J} key-frames", J * MIN_KEYFRAME_BYTES)
    at = reader.pos
    origin = np.array([reader.f64("grid origin") for _ in range(3)])
    step = reader.f64("grid step")
    if not step > 0:
        raise reader.corrupt(f"grid step {step} is not positive", at=at + 24)
    if np.abs(origin).max() + step * float((1 << bits) - 1) > MAX_ABS_POSITION:
        raise reader.corrupt("grid origin and step put positions beyond 1e300", at=at)
    if 3 * n > entropy.MAX_COUNT:
        raise reader.corrupt(f"{n} vertices: more than one payload can hold")
    tr = order_of(F, n)
    order = tr.order
    top = (1 << bits) - 1
    q = np.zeros((J, n, 3), dtype=np.int64)
    for j in range(J):
        at = reader.pos
        mode = reader.u8("key-frame mode")
        if mode >= len(KeyframeMode) or (j == 0 and mode != KeyframeMode.INTRA):
            raise reader.corrupt(f"key-frame {j}: invalid mode {mode}", at=at)
        bands = entropy.read_bands(reader, [n, n, n])
        r = np.empty((n, 3), dtype=np.int64)
        r[order] = np.stack(bands, axis=1)
        # a residual far outside the grid cannot come from a valid encoder; bounding it
        # also keeps the integer rebuild far from overflow
        if n and np.abs(r).max() > 4 * top:
            raise reader.corrupt(f"key-frame {j}: residual outside the grid", at=at)
        qj = _rebuild(KeyframeMode(mode), r, q[j - 1] if j else None, tr)
        if n and (qj.min() < 0 or qj.max() > top):
            raise reader.corrupt(f"key-frame {j}: position outside the grid", at=at)
        q[j] = qj
    return dequantize(q, origin, step)


def decode_keyframes(data: bytes | memoryview, F, n_vertices: int,
                     n_keyframes: int | None = None, *, section: str = "KEYFRAMES",
                     base_offset: int = 0) -> np.ndarray:
    """Decode the output of :func:`encode_keyframes`; every byte must be used.

    Parameters
    ----------
    data : bytes
    F : (m,3) int64 array
        The same faces as given to the encoder (decoded connectivity).
    n_vertices : int
    n_keyframes : int, optional
        The key-frame count the stream must hold (checked before allocating).
    section, base_offset
        Where ``data`` sits in the stream, for error messages.

    Returns
    -------
    (J,V,3) float64 array
        Bit-identical to the encoder's ``decoded``.
    """
    r = ByteReader(data, section=section, base_offset=base_offset)
    out = read_keyframes(r, F, n_vertices, n_keyframes)
    r.expect_end("KEYFRAMES")
    return out
