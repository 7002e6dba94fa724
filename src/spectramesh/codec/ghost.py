"""The multi-resolution ("ghost") scheme of Chen et al. 3.3 (Fig. 8), for big meshes.

Encoder:

1. The reference frame (frame 0) is decimated by quadric-error edge collapses
   (:mod:`spectramesh.geometry.simplify`) to about ``N`` vertices; the same collapses,
   replayed as half-edge collapses, give every frame's ghost ``X[f, kept]``: one
   connectivity for the whole sequence.
2. The ghost sequence is coded by the codec itself, any tool, rate control included: the
   *inner stream*, a complete stream of the ghost animation (decodable alone: a preview).
3. A few full-resolution *detail key-frames* (the medoids of a pose clustering of the
   ghost frames) are coded with the static key-frame coder
   (:mod:`spectramesh.coding.keyframes`) and decoded again, so that everything after
   works from what the decoder will have.
4. The decoder's reconstruction is run: the correspondence of the full mesh and its
   ghost from each decoded detail key-frame
   (:func:`~spectramesh.geometry.prolongation.ghost_correspondence`), then the key-frame's
   detail carried onto each decoded ghost frame by deformation transfer
   (:class:`~spectramesh.transfer.detail.DetailTransfer`). Rate control targets are
   translated to the ghost (the transfer's own error floor taken off, the full mesh's
   overhead taken out of a size budget) and checked on the full-resolution result; a
   missed target is corrected once.

Stream: ``PARAMS`` (the full mesh's counts), ``CONNECTIVITY`` (the full faces), ``GHOST``
(the ghost vertices, the detail key-frames and the inner stream); layout in
docs/format.md. A decoder rebuilds the correspondence itself, from the decoded detail
key-frames: the collapse record is not sent.
"""

from __future__ import annotations

import time
import warnings
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from enum import IntFlag

import numpy as np
from threadpoolctl import threadpool_limits

from ..animation import Animation
from ..bitstream import ByteReader, ByteWriter, SectionTag, read_container, write_container
from ..coding import entropy
from ..coding.connectivity import (
    decode_connectivity,
    encode_connectivity,
    encode_connectivity_any_order,
)
from ..coding.keyframes import decode_keyframes, dequantize, encode_keyframes, quantization_grid
from ..errors import CorruptStreamError, FormatError, UsageError
from ..geometry.prolongation import ghost_correspondence
from ..geometry.simplify import qem_decimation
from ..runtime.parallel import run_tasks
from ..transfer.detail import DetailTransfer
from .params import (
    MAX_CLUSTERS,
    MAX_ELEMENTS_PER_BYTE,
    MAX_VERTEX_FRAMES_PER_BYTE,
    EncodeParams,
    StreamParams,
    read_params,
    write_params,
)

__all__ = ["AUTO_GHOST_VERTICES", "DEFAULT_GHOST_VERTICES", "GhostFlags", "GhostStream",
           "decode_ghost", "decode_ghost_frames", "encode_ghost", "ghost_stream_info",
           "ghost_target", "is_ghost_stream"]

#: Ghost size of ``ghost=True`` / ``--ghost`` without a count (the paper's ~10k).
DEFAULT_GHOST_VERTICES = 10000
#: Meshes above this many vertices take the ghost scheme unless told otherwise (measured:
#: docs/big-meshes.md; below it the full-resolution codec is affordable and better).
#: The command line's help repeats it.
AUTO_GHOST_VERTICES = 60000
#: A ghost has at most this fraction of the mesh's vertices (else it saves nothing).
MAX_GHOST_FRACTION = 0.5
#: Layout byte of the GHOST payload.
GHOST_LAYOUT = 0
#: A full-resolution result between this fraction of the target and the target is taken
#: (measured on horse_gallop refined twice: a second search from 0.78 % to 0.91 % KG saved
#: 1.2 % of the bytes and doubled the encoder's time).
ACCEPT = 0.6
#: Detail key-frames at most (each is a full-resolution key-frame).
MAX_DETAILS = 256
#: Share of the KG target that the detail key-frames' quantisation may take (their
#: errors add in quadrature: 0.35 is 12 % of the squared budget).
DETAIL_SHARE = 0.35
#: Fewest bits of a full-resolution key-frame.
MIN_DETAIL_BITS = 6
#: Most frames per detail key-frame before another one is added by default.
FRAMES_PER_DETAIL = 64


class GhostFlags(IntFlag):
    """Flags of the GHOST payload. Bits are fixed forever."""

    NONE = 0
    REIMPOSE = 1  #: put the decoded ghost positions back after the transfer


# --------------------------------------------------------------------------- choice


def ghost_target(ghost, n_vertices: int) -> int:
    """Return the ghost vertex count that ``ghost`` asks for on a mesh of ``n_vertices``
    (0: no ghost).

    ``None``: automatic (:data:`DEFAULT_GHOST_VERTICES` above
    :data:`AUTO_GHOST_VERTICES` vertices); ``True``: the default count (a quarter of the
    vertices on meshes below four times it); ``False`` or 0: never; an int: that count
    (at most :data:`MAX_GHOST_FRACTION` of the vertices).
    """
    if ghost is None:
        return DEFAULT_GHOST_VERTICES if n_vertices > AUTO_GHOST_VERTICES else 0
    if ghost is True:
        # asked for: the default size, or a quarter of a mesh smaller than four times it
        g = min(DEFAULT_GHOST_VERTICES, n_vertices // 4)
        if g < 16:
            raise UsageError(f"a mesh of {n_vertices} vertices is too small for a ghost")
        return g
    elif ghost is False:
        return 0
    else:
        g = int(ghost)
        if g != ghost or g < 0:
            raise UsageError(f"ghost must be a vertex count >= 0 (or True/False), got {ghost!r}")
        if g == 0:
            return 0
        if g < 16:
            raise UsageError(f"a ghost of {g} vertices is too small (at least 16)")
    if g > MAX_GHOST_FRACTION * n_vertices:
        raise UsageError(f"a ghost of {g} vertices saves nothing on {n_vertices} vertices "
                         f"(at most {int(MAX_GHOST_FRACTION * 100)} %)")
    return g


# --------------------------------------------------------------------------- payload


@dataclass
class GhostStream:
    """The parsed GHOST payload.

    Attributes
    ----------
    flags : GhostFlags
    kept : (g,) int64
        Full index of each ghost vertex, increasing.
    details : (D,) int64
        The frame each detail key-frame reproduces.
    labels : (F,) int64
        The detail key-frame of each frame.
    keyframes : memoryview
        The detail key-frames' payload (``coding/keyframes.py``), at ``keyframes_at``.
    inner : memoryview
        The inner stream, at ``inner_at``.
    """

    flags: GhostFlags
    kept: np.ndarray
    details: np.ndarray
    labels: np.ndarray
    keyframes: memoryview
    keyframes_at: int
    inner: memoryview
    inner_at: int


def write_ghost(flags: GhostFlags, kept: np.ndarray, details: np.ndarray, labels: np.ndarray,
                keyframes: bytes, inner: bytes) -> bytes:
    """Return the GHOST payload (layout in docs/format.md)."""
    w = ByteWriter()
    w.u8(GHOST_LAYOUT).u8(int(flags)).varint(int(kept.size))
    gaps = np.diff(np.concatenate([[-1], kept])) - 1
    w.blob(entropy.encode_ints(gaps))
    w.varint(int(details.size))
    for f in details:
        w.varint(int(f))
    w.blob(entropy.encode_ints(labels))
    w.blob(keyframes)
    w.blob(inner)
    return w.getvalue()


def read_ghost(data, n_frames: int, n_vertices: int, offset: int = 0) -> GhostStream:
    """Parse and check a GHOST payload; raises FormatError subclasses only."""
    r = ByteReader(data, section="GHOST", base_offset=offset)
    at = r.pos
    layout = r.u8("layout")
    if layout != GHOST_LAYOUT:
        raise r.corrupt(f"unknown ghost layout {layout}", at=at)
    at = r.pos
    flags = r.u8("flags")
    if flags & ~int(GhostFlags.REIMPOSE):
        raise r.corrupt(f"ghost flags {flags:#x} set reserved bits", at=at)
    at = r.pos
    g = r.varint("ghost vertex count", max_value=n_vertices)
    if g < 3:
        raise r.corrupt(f"a ghost of {g} vertices", at=at)
    blob = r.blob("ghost vertices")
    at_k = r.offset - len(blob)
    gaps = entropy.decode_ints(blob, g, section="GHOST", base_offset=at_k)
    if gaps.min() < 0:
        raise CorruptStreamError("negative gap between ghost vertices", section="GHOST",
                                 offset=at_k)
    kept = np.cumsum(gaps + 1) - 1
    if kept[-1] >= n_vertices:
        raise CorruptStreamError(f"ghost vertex {int(kept[-1])} outside the mesh",
                                 section="GHOST", offset=at_k)
    at = r.pos
    D = r.varint("detail key-frame count", max_value=min(MAX_DETAILS, n_frames))
    if D < 1:
        raise r.corrupt("no detail key-frame", at=at)
    at = r.pos
    details = np.array([r.varint("detail frame", max_value=n_frames - 1) for _ in range(D)],
                       dtype=np.int64)
    if np.unique(details).size != D:
        raise r.corrupt("a frame is the detail key-frame of two clusters", at=at)
    blob = r.blob("detail labels")
    at_l = r.offset - len(blob)
    labels = entropy.decode_ints(blob, n_frames, section="GHOST", base_offset=at_l)
    if labels.min() < 0 or labels.max() >= D:
        raise CorruptStreamError(f"detail labels outside 0..{D - 1}", section="GHOST",
                                 offset=at_l)
    if not np.array_equal(labels[details], np.arange(D)):
        raise CorruptStreamError("a detail key-frame's frame belongs to another one",
                                 section="GHOST", offset=at_l)
    keys = r.blob("detail key-frames")
    keys_at = r.offset - len(keys)
    inner = r.blob("inner stream")
    inner_at = r.offset - len(inner)
    r.expect_end("GHOST")
    return GhostStream(GhostFlags(flags), kept, details, labels, keys, keys_at, inner, inner_at)


def is_ghost_stream(data) -> bool:
    """Whether ``data`` is a ghost stream (a valid container with a GHOST section)."""
    try:
        _, sections = read_container(data)
    except FormatError:
        return False
    return any(tag == SectionTag.GHOST for tag, _ in sections)


# --------------------------------------------------------------------------- decoder


def _detail_state(K, faces, kept, ghost_faces, reimpose: bool, rest) -> DetailTransfer:
    """The transfer of detail key-frame ``K``; ``rest``: the decoded ghost of its frame."""
    corr = ghost_correspondence(K, faces, kept, ghost_faces)
    return DetailTransfer(K, faces, kept, ghost_faces, corr, reimpose=reimpose, rest=rest)


def _transfer_task(K, faces, kept, ghost_faces, reimpose: bool, rest, G) -> np.ndarray:
    """One detail key-frame's frames (a worker task)."""
    return _detail_state(K, faces, kept, ghost_faces, reimpose, rest).transfer(G)


class GhostDecoder:
    """A parsed ghost stream: full connectivity, ghost record, detail key-frames.

    Parameters
    ----------
    data : bytes-like
        The stream.
    """

    def __init__(self, data):
        from .decoder import ParsedStream

        header, sections = read_container(data)
        self.header = header
        offsets = header.offsets or (None,) * len(sections)
        by_tag: dict = {}
        for (tag, mv), off in zip(sections, offsets, strict=True):
            by_tag.setdefault(tag, []).append((mv, off))
        for tag in (SectionTag.PARAMS, SectionTag.CONNECTIVITY, SectionTag.GHOST):
            if len(by_tag.get(tag, [])) != 1:
                raise CorruptStreamError(f"a ghost stream has exactly one {tag.name} "
                                         f"section, this one has {len(by_tag.get(tag, []))}",
                                         section=tag.name)
        extra = sorted(t.name for t in by_tag if t not in (
            SectionTag.PARAMS, SectionTag.CONNECTIVITY, SectionTag.GHOST, SectionTag.METADATA,
            SectionTag.INDEX, SectionTag.EXTENSION))
        if extra:
            raise CorruptStreamError(f"a ghost stream has no {', '.join(extra)} section "
                                     "(they belong to its inner stream)", section=extra[0])
        self.sections = [(tag, mv) for tag, mv in sections]
        mv, off = by_tag[SectionTag.PARAMS][0]
        self.params: StreamParams = read_params(mv, off)
        p = self.params
        # the decoder limits of any stream (docs/format.md), before anything is allocated
        if p.n_frames * p.n_vertices > MAX_VERTEX_FRAMES_PER_BYTE * len(memoryview(data)):
            raise CorruptStreamError(
                f"{p.n_frames} frames of {p.n_vertices} vertices from {len(data)} bytes "
                f"exceed the expansion limit of {MAX_VERTEX_FRAMES_PER_BYTE} vertex-frames "
                "per byte", section="PARAMS")
        mv, off = by_tag[SectionTag.GHOST][0]
        self.ghost = read_ghost(mv, p.n_frames, p.n_vertices, off)
        g = self.ghost
        mesh = len(by_tag[SectionTag.CONNECTIVITY][0][0]) + len(g.keyframes)
        if p.n_vertices + p.n_faces > MAX_ELEMENTS_PER_BYTE * mesh:
            raise CorruptStreamError(
                f"{p.n_vertices} vertices and {p.n_faces} faces from {mesh} bytes of "
                "connectivity and detail key-frames exceed the expansion limit",
                section="GHOST", offset=off)
        try:
            self.inner = ParsedStream(g.inner)
        except FormatError as exc:
            raise type(exc)(f"inner stream: {exc}", section="GHOST",
                            offset=g.inner_at) from None
        ip = self.inner.params
        if ip.n_frames != p.n_frames or ip.n_vertices != g.kept.size:
            raise CorruptStreamError(
                f"the inner stream has {ip.n_frames} frames of {ip.n_vertices} vertices, the "
                f"ghost {p.n_frames} of {g.kept.size}", section="GHOST", offset=g.inner_at)
        self._conn = by_tag[SectionTag.CONNECTIVITY][0]
        self._faces = self._ghost_faces = self._keys = None

    def full_faces(self) -> np.ndarray:
        """Decode the full mesh's faces (the slowest step on big meshes)."""
        mv, _ = self._conn
        return decode_connectivity(mv, n_vertices=self.params.n_vertices,
                                   n_faces=self.params.n_faces)

    @property
    def faces(self) -> np.ndarray:
        """The full mesh's faces ``(T,3)``, decoded once."""
        if self._faces is None:
            self._faces = self.full_faces()
        return self._faces

    @faces.setter
    def faces(self, F: np.ndarray) -> None:
        self._faces = F

    @property
    def ghost_faces(self) -> np.ndarray:
        """The ghost's faces (the inner stream's connectivity), decoded once."""
        if self._ghost_faces is None:
            ip = self.inner.params
            mv, _ = self.inner.section(SectionTag.CONNECTIVITY)
            self._ghost_faces = decode_connectivity(mv, n_vertices=ip.n_vertices,
                                                    n_faces=ip.n_faces)
        return self._ghost_faces

    @ghost_faces.setter
    def ghost_faces(self, F: np.ndarray) -> None:
        self._ghost_faces = F

    @property
    def keys(self) -> np.ndarray:
        """The decoded detail key-frames ``(D, n, 3)``."""
        if self._keys is None:
            g = self.ghost
            self._keys = decode_keyframes(g.keyframes, self.faces, self.params.n_vertices,
                                          int(g.details.size), section="GHOST",
                                          base_offset=g.keyframes_at)
        return self._keys

    @property
    def reimpose(self) -> bool:
        return bool(self.ghost.flags & GhostFlags.REIMPOSE)

    def state(self, d: int, rest: np.ndarray) -> DetailTransfer:
        """The detail transfer of detail key-frame ``d`` (factored: seconds); ``rest``: the
        decoded ghost of frame ``details[d]``."""
        return _detail_state(self.keys[d], self.faces, self.ghost.kept, self.ghost_faces,
                             self.reimpose, rest)


def _guard(fn, *args, where=("GHOST", None)):
    """The decoder's guard (:func:`spectramesh.codec.decoder._guard`), located in GHOST by
    default (imported late: the decoder imports this module)."""
    from .decoder import _guard as guard

    return guard(fn, *args, where=where)


def decode_ghost(data, *, frames=None, progress=False, workers: int | None = None,
                 limits=None) -> Animation:
    """Decode a ghost stream (see :func:`spectramesh.codec.decode`; ``limits``: a
    :class:`~spectramesh.codec.limits.DecodeLimits`, for the full mesh and the inner
    stream)."""
    from .decoder import decode, frame_selection
    from .limits import check_ghost_limits

    dec = _guard(GhostDecoder, data)
    p, g = dec.params, dec.ghost
    sel = frame_selection(frames, p.n_frames)
    if sel.size == 0:
        raise UsageError("no frame selected")
    want = np.unique(sel)
    n_transfers = np.unique(g.labels[want]).size
    check_ghost_limits(p.n_vertices, want.size, limits,
                       transfers=n_transfers if workers is None else
                       max(1, min(int(workers), n_transfers)))
    # the detail key-frames' own ghost frames are the transfers' rest poses
    need = np.unique(np.concatenate([want, g.details]))
    # the full faces decode in another process while this one decodes the ghost
    mv, _ = dec._conn
    pool, job = _background(_faces_task, bytes(mv), p.n_vertices, p.n_faces, workers=workers)
    try:
        inner = decode(bytes(g.inner), frames=need, progress=progress, workers=workers,
                       limits=limits)
    except BaseException:
        _abort(pool)
        raise
    faces = _finish(pool, job)
    dec.faces = faces
    dec.ghost_faces = inner.faces
    keys = _guard(lambda: dec.keys)  # the detail key-frames
    G_all = inner.vertices  # (len(need), g, 3), world positions
    G = G_all[np.searchsorted(need, want)]
    out = np.empty((want.size, p.n_vertices, 3))
    tasks, slots = [], []
    for d in range(g.details.size):
        mine = np.flatnonzero(g.labels[want] == d)
        if not mine.size:
            continue
        coded = mine[want[mine] != g.details[d]]
        out[mine[want[mine] == g.details[d]]] = keys[d]  # the detail key-frame itself
        if coded.size:
            rest = G_all[np.searchsorted(need, g.details[d])]
            tasks.append((keys[d], dec.faces, g.kept, dec.ghost_faces, dec.reimpose, rest,
                          G[coded]))
            slots.append(coded)
    results = run_tasks(_guarded_transfer, tasks, workers)
    for coded, X in zip(slots, results, strict=True):
        out[coded] = X
    if not np.isfinite(out).all():
        raise CorruptStreamError("the stream decodes to non-finite positions", section="GHOST")
    pos = np.searchsorted(want, sel)
    X = out if np.array_equal(want, sel) else out[pos]
    return Animation(X, dec.faces, times=inner.times, fps=inner.fps, name=inner.name)


def _faces_task(data: bytes, n_vertices: int, n_faces: int) -> np.ndarray:
    """Decode the full faces (a worker task)."""
    return _guard(decode_connectivity, data, n_vertices, n_faces, where=("CONNECTIVITY", None))


def _guarded_transfer(*args):
    return _guard(_transfer_task, *args)


def decode_ghost_frames(data, frames=None, *, max_states: int = 1, limits=None
                        ) -> Iterator[tuple[int, np.ndarray]]:
    """Yield decoded frames of a ghost stream one at a time (see
    :func:`spectramesh.codec.decode_frames`): memory holds ``max_states`` detail
    transfers and the inner decoder's states, not the animation."""
    from .decoder import decode, decode_frames, frame_selection
    from .limits import check_ghost_limits

    dec = _guard(GhostDecoder, data)
    p, g = dec.params, dec.ghost
    sel = frame_selection(frames, p.n_frames)
    states: OrderedDict[int, DetailTransfer] = OrderedDict()
    max_states = max(1, int(max_states))
    check_ghost_limits(p.n_vertices, min(int(sel.size), 1), limits, transfers=max_states)
    keys = _guard(lambda: dec.keys) if sel.size else None  # and the full faces
    for f, Gf in decode_frames(bytes(g.inner), sel, max_states=max_states, limits=limits):
        d = int(g.labels[f])
        if f == g.details[d]:
            yield f, keys[d].copy()
            continue
        if d in states:
            states.move_to_end(d)
        else:
            while len(states) >= max_states:
                states.popitem(last=False)
            rest = decode(bytes(g.inner), frames=[int(g.details[d])], workers=1,
                          limits=limits).vertices[0]
            states[d] = _guard(dec.state, d, rest)
        X = _guard(states[d].transfer, Gf)
        if not np.isfinite(X).all():
            raise CorruptStreamError("the stream decodes to non-finite positions",
                                     section="GHOST")
        yield f, X


def ghost_stream_info(data) -> dict:
    """:func:`spectramesh.codec.stream_info` of a ghost stream: the inner stream's
    account, the full mesh's counts, and the bit budget of both levels."""
    from .decoder import stream_info

    dec = GhostDecoder(data)
    p, g = dec.params, dec.ghost
    inner = stream_info(bytes(g.inner))
    total = len(data)
    fv = p.n_frames * p.n_vertices
    sizes: dict = {}
    for tag, mv in dec.sections:
        sizes[tag.name] = sizes.get(tag.name, 0) + len(mv)
    budget = {}
    for name, b in sizes.items():
        if name == "GHOST":
            continue
        budget[name] = {"bytes": b, "bpvf": 8.0 * b / fv}
    ghost_own = sizes["GHOST"] - len(g.inner) - len(g.keyframes)
    budget["GHOST"] = {"bytes": ghost_own, "bpvf": 8.0 * ghost_own / fv}
    budget["DETAIL_KEYFRAMES"] = {"bytes": len(g.keyframes),
                                  "bpvf": 8.0 * len(g.keyframes) / fv}
    for name, v in inner["sections"].items():
        key = f"inner {name}"
        budget[key] = {"bytes": v["bytes"], "bpvf": 8.0 * v["bytes"] / fv}
    overhead = total - sum(sizes.values())
    budget["container"] = {"bytes": overhead, "bpvf": 8.0 * overhead / fv}
    conn = sizes.get("CONNECTIVITY", 0) + inner["sections"].get("CONNECTIVITY", {}).get(
        "bytes", 0)
    out = dict(inner)
    # what a full decode takes: the inner stream's decode plus the full mesh's share
    from ..errors import DecodeLimitError
    from .limits import check_ghost_limits, ghost_memory

    ic = dict(inner.get("decode_cost", {}))
    try:
        check_ghost_limits(p.n_vertices, p.n_frames, None)
        full_ok = True
    except DecodeLimitError:
        full_ok = False
    ic.update(vertices=int(p.n_vertices), faces=int(p.n_faces),
              frames_x_vertices=int(fv),
              memory_bytes=int(ic.get("memory_bytes", 0)) + ghost_memory(p.n_vertices,
                                                                        p.n_frames),
              within_default_limits=bool(ic.get("within_default_limits", True)) and full_ok)
    out["decode_cost"] = ic
    out.update({
        "bytes": total, "bpvf": 8.0 * total / fv,
        "bpvf_without_connectivity": 8.0 * (total - conn) / fv,
        "vertices": p.n_vertices, "faces": p.n_faces,
        "ghost": {"vertices": int(g.kept.size), "faces": int(dec.inner.params.n_faces),
                  "detail_keyframes": g.details.tolist(), "reimpose": dec.reimpose,
                  "inner_bytes": len(g.inner)},
        "sections": budget,
    })
    return out


# --------------------------------------------------------------------------- encoder


def _kg(X: np.ndarray, Y: np.ndarray, denom: float) -> float:
    return 100.0 * float(np.sqrt(sum(float(((X[f] - Y[f]) ** 2).sum())
                                     for f in range(X.shape[0])))) / denom


def _kg_denominator(X: np.ndarray) -> float:
    return float(np.sqrt(sum(float(((x - x.mean(axis=0)) ** 2).sum()) for x in X))) or 1.0


def detail_bits(K: np.ndarray, F: np.ndarray, target_kg: float, denom: float, n_frames: int,
                lowest: int = 6) -> int:
    """Bits of the full-resolution key-frames for a KG target: the fewest (at least
    ``lowest``) whose quantisation error, carried into every frame by the transfer, is at
    most :data:`DETAIL_SHARE` of the target (``denom``: the animation's KG denominator).

    The transfer carries the key-frame's own error into the frames it makes (horse_gallop
    refined once, exact ghost of 3000 vertices, KG: 8 bits 0.874 %, 9 bits 0.532 %,
    10 bits 0.403 %, 11 bits 0.374 %, 12 bits 0.372 %; the key-frames' own 0.567, 0.283,
    0.141, 0.071, 0.035 %), so their errors add in quadrature with the rest.
    """
    K = np.asarray(K, dtype=np.float64)
    if K.ndim == 2:
        K = K[None]
    for bits in range(int(lowest), 25):
        origin, step = quantization_grid(K, bits)
        Kq = dequantize(np.rint((K - origin) / step), origin, step)
        err2 = float(((Kq - K) ** 2).sum()) / K.shape[0]  # per key-frame
        if 100.0 * np.sqrt(err2 * n_frames) / denom <= DETAIL_SHARE * target_kg:
            return bits
    return 24


def _detail_clusters(G: np.ndarray, count: int):
    """Detail key-frames: the medoids of ``count`` pose clusters of the ghost frames
    (aligned, L1), and each frame's cluster."""
    from ..cluster import kmedoids
    from ..geometry.rigid import align_frames, rigid_alignment

    X = G - G[0].mean(axis=0)
    R, t = rigid_alignment(X, X[0])
    Y = align_frames(X, R, t)
    cl = kmedoids(Y, max(1, min(int(count), G.shape[0])))
    return np.asarray(cl.medoids, dtype=np.int64), np.asarray(cl.labels, dtype=np.int64)


def default_details(n_frames: int) -> int:
    """Detail key-frames by default: one per :data:`FRAMES_PER_DETAIL` frames."""
    return int(max(1, min(MAX_DETAILS, -(-n_frames // FRAMES_PER_DETAIL))))


class _Reconstruction:
    """The decoder's full-resolution frames from ghost frames, on the encoder's side: one
    detail transfer per detail key-frame, factored once for every use."""

    def __init__(self, keys, F, kept, Fg, reimpose: bool, details, labels, G):
        self.keys, self.details, self.labels = keys, details, labels
        self.states = [_detail_state(keys[d], F, kept, Fg, reimpose, G[details[d]])
                       for d in range(details.size)]

    def set_ghost(self, G: np.ndarray) -> None:
        """Take the rest poses from ghost frames ``G`` (the decoded ones, as the decoder)."""
        for d, st in enumerate(self.states):
            st.set_rest(G[self.details[d]])

    def coded(self, d: int, limit: int | None = None) -> np.ndarray:
        """Frames of detail key-frame ``d`` that the transfer makes (``limit``: at most
        that many, evenly spaced)."""
        mine = np.flatnonzero(self.labels == d)
        mine = mine[mine != self.details[d]]
        if limit is not None and mine.size > limit:
            mine = mine[np.unique(np.linspace(0, mine.size - 1, limit).round().astype(int))]
        return mine

    def error2(self, X: np.ndarray, G: np.ndarray, limit: int | None = None) -> float:
        """Squared error of the reconstruction of ``X`` from ghost frames ``G`` (frames of
        a subset stand for their cluster's others when ``limit`` is given)."""
        total = 0.0
        with threadpool_limits(limits=1):  # as the decoder's tasks: the same bits
            for d in range(self.details.size):
                total += float(((X[self.details[d]] - self.keys[d]) ** 2).sum())
                everyone = self.coded(d)
                mine = self.coded(d, limit)
                if not mine.size:
                    continue
                e = sum(float(((X[f] - Y) ** 2).sum())
                        for f, Y in zip(mine, self.states[d].transfer(G[mine]), strict=True))
                total += e * everyone.size / mine.size
        return total

    def frames(self, G: np.ndarray) -> np.ndarray:
        """All full frames ``(F, n, 3)``."""
        out = np.empty((G.shape[0], self.keys.shape[1], 3))
        with threadpool_limits(limits=1):
            for d in range(self.details.size):
                out[self.details[d]] = self.keys[d]
                mine = self.coded(d)
                if mine.size:
                    out[mine] = self.states[d].transfer(G[mine])
        return out


#: Frames per detail key-frame on which the transfer's floor is measured.
FLOOR_FRAMES = 12


def encode_ghost(animation: Animation, n_ghost: int, *, stats: dict | None = None,
                 workers: int | None = None, progress=False, details: int | None = None,
                 reimpose: bool = True, **params) -> bytes:
    """Encode ``animation`` through a ghost of about ``n_ghost`` vertices (see
    :func:`_encode_ghost`); an error or Ctrl-C stops its background process at once."""
    pools: list = []
    try:
        return _encode_ghost(animation, n_ghost, pools, stats=stats, workers=workers,
                             progress=progress, details=details, reimpose=reimpose, **params)
    except BaseException:
        for pool in pools:
            _abort(pool)
        raise


def _encode_ghost(animation: Animation, n_ghost: int, pools: list, *,
                  stats: dict | None = None, workers: int | None = None, progress=False,
                  details: int | None = None, reimpose: bool = True, **params) -> bytes:
    """Encode ``animation`` through a ghost of about ``n_ghost`` vertices.

    Parameters
    ----------
    animation : Animation
    n_ghost : int
        Ghost vertices wanted (see :func:`ghost_target`).
    pools : list
        Receives the background process pools started (for the caller to stop).
    stats : dict, optional
        Filled as :func:`spectramesh.codec.encode` does, plus ``"ghost"``: the ghost's
        size, the detail key-frames and their bits, the transfer's error floor and the
        inner stream's own account.
    details : int, optional
        Detail key-frames (default :func:`default_details`).
    reimpose : bool
        Put the ghost's decoded positions back after the transfer (measured: KG 0.29 %
        against 0.96 % without, horse_gallop refined once, exact ghost).
    **params
        :class:`~spectramesh.codec.params.EncodeParams` fields; the inner stream gets
        them, with a target translated to the ghost.
    """
    from .components import keyframe_bits, separate_merged_vertices
    from .decoder import decode
    from .encoder import encode
    from .limits import DecodeLimits

    t0 = time.perf_counter()
    p = EncodeParams(**params)
    p.check()
    X, F = animation.vertices, animation.faces
    n_frames, n = X.shape[:2]
    pool = conn_job = None
    if p.any_face_order:
        # the faces in the coder's order: everything after works on the decoder's faces
        conn, F = encode_connectivity_any_order(F, n)
        F = np.asarray(F, dtype=np.int64)
    else:
        # The full connectivity in the caller's exact face order (the slowest coder on
        # big meshes) is coded by another process meanwhile.
        conn = None
        pool, conn_job = _background(encode_connectivity, F, n, workers=workers)
        pools.append(pool)
    dec = qem_decimation(X[0], F, int(n_ghost))
    kept = dec.kept
    # The ghost's faces are ours to order: the coder's own order (smaller), as the inner
    # stream's decoder will return them (the coder keeps an order it made).
    _, Fg = encode_connectivity_any_order(dec.faces, kept.size)
    Fg = np.asarray(Fg, dtype=np.int64)
    G = dec.ghost_frames(X)
    ghost_anim = Animation(G, Fg, times=animation.times, fps=animation.fps,
                           name=animation.name)

    D = default_details(n_frames) if details is None else int(details)
    if not 1 <= D <= min(MAX_DETAILS, MAX_CLUSTERS):
        raise UsageError(f"details must be in 1..{MAX_DETAILS}, got {details}")
    detail_frames, labels = _detail_clusters(G, D)
    D = detail_frames.size
    from .params import DEFAULT_TARGET_KG

    targets = p.targets
    inner_params = dict(params)
    kind = target = None
    if targets or not (p.fixed or p.tool != "auto"):
        (kind, target), = (targets or {"kg": DEFAULT_TARGET_KG}).items()
    denom = _kg_denominator(X)
    if p.keyframe_bits is not None:
        bits = int(p.keyframe_bits)
    else:  # for the KG asked for (else the default one)
        bits = detail_bits(X[detail_frames], F, target if kind == "kg" else DEFAULT_TARGET_KG,
                           denom, n_frames, MIN_DETAIL_BITS)
    # Small components and merged vertices must survive the grid (components.py), as in
    # the codec's own key-frames.
    K = X[detail_frames]
    bits, why = keyframe_bits(K, F, bits)
    if why:
        warnings.warn(why, UserWarning, stacklevel=3)
    K = separate_merged_vertices(K, F, bits)
    key_bytes, keys = encode_keyframes(K, F, bits=bits)
    del K
    rec = _Reconstruction(keys, F, kept, Fg, reimpose, detail_frames, labels, G)
    t_setup = time.perf_counter() - t0

    # The transfer's own floor: exact ghost frames, the decoded detail key-frames.
    t = time.perf_counter()
    floor = 100.0 * np.sqrt(rec.error2(X, G, FLOOR_FRAMES)) / denom
    t_floor = time.perf_counter() - t
    # the full mesh's part of the stream (the connectivity: about 14 bits a vertex)
    overhead = 14 * n // 8 + len(key_bytes) + 64 + 4 * kept.size // 8
    fv_full = n_frames * n
    fv_ghost = n_frames * kept.size

    def inner_target(scale: float) -> dict:
        """The inner stream's target for ``kind`` (``scale``: the measured ratio of the
        full result's ghost-caused error to the inner stream's own)."""
        aim = 0.93 * target
        if kind == "bpvf":
            budget = target * fv_full / 8.0 - overhead
            if budget <= 0:
                raise UsageError(f"{target:g} bpvf does not hold the full-resolution "
                                 f"key-frames and connectivity ({8 * overhead / fv_full:.3g} "
                                 "bpvf) of the ghost scheme")
            return {"target_bpvf": 8.0 * budget / fv_ghost}
        if kind == "kg":
            room = aim ** 2 - floor ** 2
            if room <= (0.2 * aim) ** 2:
                warnings.warn(f"the ghost's detail transfer alone has KG {floor:.3g} %, near "
                              f"the target {target:g} %: a larger ghost or more detail "
                              "key-frames would reach it", stacklevel=4)
                room = (0.2 * aim) ** 2
            return {"target_kg": float(np.sqrt(room)) / scale}
        return {"target_lr": max(aim - lr_floor, 0.2 * aim) / scale}

    lr_floor = 0.0
    if kind == "lr":
        from ..metrics import lr_error

        lr_floor = float(lr_error(X, rec.frames(G), F))
    for k in ("target_kg", "target_bpvf", "target_lr"):
        inner_params.pop(k, None)
    if kind is not None:
        inner_params.update(inner_target(1.0))
    inner_params["any_face_order"] = True
    attempts = []
    for _attempt in range(2):
        inner_stats: dict = {}
        inner = encode(ghost_anim, stats=inner_stats, workers=workers, progress=progress,
                       ghost=False, **inner_params)
        back = decode(inner, workers=workers, limits=DecodeLimits.unlimited())  # our own
        if not np.array_equal(back.faces, Fg):  # (the coder keeps its own order: a guard)
            raise RuntimeError("the inner stream's faces came back in another order")
        G_hat = back.vertices
        rec.set_ghost(G_hat)
        lr = None
        if kind == "lr":
            from ..metrics import lr_error

            X_hat = rec.frames(G_hat)
            kg = _kg(X, X_hat, denom)
            lr = float(lr_error(X, X_hat, F))
            del X_hat
        else:
            kg = 100.0 * np.sqrt(rec.error2(X, G_hat)) / denom
        if conn is None:
            conn = _finish(pool, conn_job)
        flags = GhostFlags.REIMPOSE if reimpose else GhostFlags.NONE
        payload = write_ghost(flags, kept, detail_frames, labels, key_bytes, inner)
        sp = read_params(_section(inner, SectionTag.PARAMS), 0)
        outer_params = StreamParams(n_frames, n, int(F.shape[0]), sp.fps, sp.keyframe,
                                    sp.decoder, sp.mass, sp.origin)
        data = write_container(None, [(SectionTag.PARAMS, write_params(outer_params)),
                                      (SectionTag.CONNECTIVITY, conn),
                                      (SectionTag.GHOST, payload)])
        reached = {"kg": kg, "bpvf": 8.0 * len(data) / fv_full}
        if lr is not None:
            reached["lr"] = lr
        attempts.append((data, inner_stats, reached,
                         {"inner_target": {k: v for k, v in inner_params.items()
                                           if k.startswith("target_")},
                          "inner_reached": inner_stats.get("reached"), "reached": reached,
                          "bytes": len(data)}))
        if kind is None or kind == "bpvf":
            break
        value = reached[kind]
        if ACCEPT * target <= value <= target:
            break  # (a second inner search for a few % of size would double the time)
        # One correction: the ghost-caused part of the error against the inner stream's.
        inner_reached = inner_stats.get("reached", {}).get(kind)
        if not inner_reached:
            break
        caused = (np.sqrt(max(value ** 2 - floor ** 2, 1e-12)) if kind == "kg"
                  else max(value - lr_floor, 1e-12))
        # (bounded: one bad estimate must not send the inner stream to either extreme)
        inner_params.update(inner_target(float(np.clip(caused / inner_reached, 0.5, 4.0))))
    # of the attempts, the smallest that meets the target, else the closest
    ok = [a for a in attempts if kind is None or a[2][kind] <= target]
    data, inner_stats, reached, _ = (min(ok, key=lambda a: len(a[0])) if ok else
                                     min(attempts, key=lambda a: a[2][kind]))
    if stats is not None:
        stats.update({k: v for k, v in inner_stats.items()
                      if k not in ("encode_s", "bytes", "reached", "target_met")})
        if kind is not None:
            stats.update(target={kind: target}, target_met=reached[kind] <= target)
        stats.update(reached=reached, bytes=len(data), encode_s=time.perf_counter() - t0)
        stats["ghost"] = {
            "vertices": int(kept.size), "of": int(n), "faces": int(Fg.shape[0]),
            "detail_keyframes": detail_frames.tolist(), "detail_bits": int(bits),
            "reimpose": bool(reimpose), "floor_kg": floor,
            "inner_bytes": len(_ghost_payload(data).inner),
            "inner_reached": inner_stats.get("reached"),
            "detail_keyframe_bytes": len(key_bytes), "connectivity_bytes": len(conn),
            "attempts": [a[3] for a in attempts], "setup_s": t_setup, "floor_s": t_floor,
            "auto": False,
        }
    return data


def _background(fn, *args, workers: int | None = None):
    """Start ``fn(*args)`` in another process (fork, where it is safe); return the pool
    and the future (or ``(None, args)`` to run it later, in this process)."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    from ..runtime.parallel import current_runner, default_workers, signals_held, worker_init

    # inline: one worker asked for, a task runner in charge (Dask), or no safe fork
    if workers == 1 or current_runner() is not None or default_workers(2) < 2 \
            or "fork" not in mp.get_all_start_methods() or os.name != "posix":
        return None, (fn, args)
    # like run_tasks' workers: it ends with this process, and Ctrl-C is this one's
    pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("fork"),
                               initializer=worker_init, initargs=(os.getpid(),))
    try:
        with signals_held():
            return pool, pool.submit(fn, *args)
    except BaseException:
        _abort(pool)
        raise


def _abort(pool) -> None:
    """Stop a :func:`_background` process now (an error or Ctrl-C), not after its job."""
    if pool is None:
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _finish(pool, job):
    """The result of :func:`_background`'s job."""
    if pool is None:
        fn, args = job
        return fn(*args)
    try:
        out = job.result()
    except BaseException:
        _abort(pool)
        raise
    pool.shutdown()
    return out


def _section(data: bytes, tag: SectionTag) -> memoryview:
    _, sections = read_container(data)
    return next(mv for t, mv in sections if t == tag)


def _ghost_payload(data: bytes) -> GhostStream:
    header, sections = read_container(data)
    p = read_params(next(mv for t, mv in sections if t == SectionTag.PARAMS))
    return read_ghost(next(mv for t, mv in sections if t == SectionTag.GHOST), p.n_frames,
                      p.n_vertices)
