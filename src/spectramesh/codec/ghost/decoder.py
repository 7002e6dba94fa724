"""The ghost scheme's decoder: the inner stream decoded by the single-resolution decoder
(the ghost frames), the full faces and the detail key-frames, then each detail
key-frame's detail carried onto its ghost frames by deformation transfer
(:class:`~spectramesh.transfer.detail.DetailTransfer`, from the correspondence of
:func:`~spectramesh.geometry.prolongation.ghost_correspondence`)."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator

import numpy as np

from ...animation import Animation
from ...bitstream import SectionTag, read_container
from ...coding.connectivity import decode_connectivity
from ...coding.keyframes import decode_keyframes
from ...errors import CorruptStreamError, DecodeLimitError, FormatError, UsageError
from ...geometry.prolongation import ghost_correspondence
from ...runtime.parallel import run_in_background, run_tasks
from ...transfer.detail import DetailTransfer
from ..decoder import decode, decode_frames, frame_selection, guard
from ..limits import check_ghost_limits, ghost_memory
from ..params import MAX_ELEMENTS_PER_BYTE, MAX_VERTEX_FRAMES_PER_BYTE, StreamParams, read_params
from ..stream import ParsedStream, stream_info
from .format import GhostFlags, is_ghost_stream, read_ghost


def detail_state(K, faces, kept, ghost_faces, reimpose: bool, rest) -> DetailTransfer:
    """The transfer of detail key-frame ``K``: the correspondence of the full mesh and its
    ghost from ``K``, then the factored detail transfer (the encoder's reconstruction
    builds the same); ``rest``: the decoded ghost of its frame."""
    corr = ghost_correspondence(K, faces, kept, ghost_faces)
    return DetailTransfer(K, faces, kept, ghost_faces, corr, reimpose=reimpose, rest=rest)


def _transfer_task(K, faces, kept, ghost_faces, reimpose: bool, rest, G) -> np.ndarray:
    """One detail key-frame's frames (a worker task)."""
    return detail_state(K, faces, kept, ghost_faces, reimpose, rest).transfer(G)


class GhostDecoder:
    """A parsed ghost stream: full connectivity, ghost record, detail key-frames.

    Parameters
    ----------
    data : bytes-like
        The stream.
    """

    def __init__(self, data):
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
        return detail_state(self.keys[d], self.faces, self.ghost.kept, self.ghost_faces,
                             self.reimpose, rest)


def _guard(fn, *args, where=("GHOST", None)):
    """The decoder's guard (:func:`spectramesh.codec.decoder.guard`), located in GHOST by
    default."""
    return guard(fn, *args, where=where)


def _inner_decode(data, **options) -> Animation:
    """Decode an inner stream as the entry would (a ghost stream there is refused by
    :class:`GhostDecoder`)."""
    return (decode_ghost if is_ghost_stream(data) else decode)(data, **options)


def _inner_frames(data, frames, **options) -> Iterator[tuple[int, np.ndarray]]:
    """:func:`_inner_decode` for streaming."""
    return (decode_ghost_frames if is_ghost_stream(data) else decode_frames)(data, frames,
                                                                               **options)


def decode_ghost(data, *, frames=None, progress=False, workers: int | None = None,
                 limits=None) -> Animation:
    """Decode a ghost stream (see :func:`spectramesh.codec.decode`; ``limits``: a
    :class:`~spectramesh.codec.limits.DecodeLimits`, for the full mesh and the inner
    stream)."""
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
    job = run_in_background(_faces_task, bytes(mv), p.n_vertices, p.n_faces, workers=workers)
    try:
        inner = _inner_decode(bytes(g.inner), frames=need, progress=progress, workers=workers,
                              limits=limits)
    except BaseException:
        job.abort()
        raise
    faces = job.result()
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
    # the inner decode holds the rest poses' frames too: the times of the selection only
    times = None if inner.times is None else inner.times[np.searchsorted(need, sel)]
    return Animation(X, dec.faces, times=times, fps=inner.fps, name=inner.name)


def _faces_task(data: bytes, n_vertices: int, n_faces: int) -> np.ndarray:
    """Decode the full faces (a worker task)."""
    return _guard(decode_connectivity, data, n_vertices, n_faces, where=("CONNECTIVITY", None))


def _guarded_transfer(*args):
    return _guard(_transfer_task, *args)


def ghost_faces(data, *, limits=None) -> np.ndarray:
    """Return the full mesh's faces of a ghost stream (its CONNECTIVITY), nothing else
    decoded."""
    dec = _guard(GhostDecoder, data)
    check_ghost_limits(dec.params.n_vertices, 1, limits, transfers=1)
    return _guard(lambda: dec.faces, where=("CONNECTIVITY", None))


def decode_ghost_frames(data, frames=None, *, max_states: int = 1, limits=None
                        ) -> Iterator[tuple[int, np.ndarray]]:
    """Yield decoded frames of a ghost stream one at a time (see
    :func:`spectramesh.codec.decode_frames`): memory holds ``max_states`` detail
    transfers and the inner decoder's states, not the animation."""
    dec = _guard(GhostDecoder, data)
    p, g = dec.params, dec.ghost
    sel = frame_selection(frames, p.n_frames)
    states: OrderedDict[int, DetailTransfer] = OrderedDict()
    max_states = max(1, int(max_states))
    check_ghost_limits(p.n_vertices, min(int(sel.size), 1), limits, transfers=max_states)
    keys = _guard(lambda: dec.keys) if sel.size else None  # and the full faces
    for f, Gf in _inner_frames(bytes(g.inner), sel, max_states=max_states, limits=limits):
        d = int(g.labels[f])
        if f == g.details[d]:
            yield f, keys[d].copy()
            continue
        if d in states:
            states.move_to_end(d)
        else:
            while len(states) >= max_states:
                states.popitem(last=False)
            rest = _inner_decode(bytes(g.inner), frames=[int(g.details[d])], workers=1,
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
    dec = GhostDecoder(data)
    p, g = dec.params, dec.ghost
    inner_bytes = bytes(g.inner)
    inner = (ghost_stream_info if is_ghost_stream(inner_bytes) else stream_info)(inner_bytes)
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
