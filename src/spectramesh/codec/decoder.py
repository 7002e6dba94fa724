"""The decoder (Chen et al. section 3.3): bases rebuilt from the decoded key-frames,
low-frequency poses, deformation transfer of the key-frame's details, rigid motion."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..animation import Animation
from ..bitstream import SectionTag, read_container
from ..coding.coefficients import decode_cluster_coefficients
from ..coding.connectivity import decode_connectivity
from ..coding.keyframes import coding_order, decode_keyframes
from ..coding.trajectory import BlockShape, SpatialCoder, block_header, decode_block
from ..errors import CorruptStreamError, DecodeLimitError, FormatError, SpectrameshError, UsageError
from ..geometry.rigid import apply_rigid, decode_motion
from ..runtime.parallel import default_workers, progress_bar, run_tasks
from ..spectral import SpectralBasis
from ..transfer import DeformationTransfer
from .ghost import decode_ghost, decode_ghost_frames, ghost_stream_info, is_ghost_stream
from .isolated import isolated_vertices, read_isolated
from .limits import DecodeLimits, check_limits, decode_cost, resolve_limits
from .metadata import read_metadata
from .params import (
    ClusterInfo,
    ClusterTool,
    DecoderFlags,
    MassKind,
    StreamParams,
    check_stream_budget,
    read_clusters,
    read_params,
    read_tools,
    with_tools,
)

_REQUIRED = (SectionTag.PARAMS, SectionTag.CONNECTIVITY, SectionTag.KEYFRAMES,
             SectionTag.MOTION, SectionTag.CLUSTERS)


def _at_most_one(by_tag: dict, tag: SectionTag) -> bool:
    """Whether the optional-once section ``tag`` is there; twice is corrupt."""
    n = len(by_tag.get(tag, []))
    if n > 1:
        raise CorruptStreamError(f"{n} {tag.name} sections (at most one)", section=tag.name)
    return n == 1


class ParsedStream:
    """A verified stream: sections checked and small ones parsed; payloads not decoded.

    Attributes
    ----------
    params : StreamParams
    labels : (F,) int64
        Cluster of each frame.
    clusters : list of ClusterInfo
    sections : list of (SectionTag, memoryview, offset)
    """

    def __init__(self, data: bytes | bytearray | memoryview):
        header, sections = read_container(data)
        self.header = header
        offsets = header.offsets or (None,) * len(sections)
        self.sections = [(tag, mv, off) for (tag, mv), off in zip(sections, offsets,
                                                                 strict=True)]
        by_tag: dict[SectionTag, list] = {}
        for tag, mv, off in self.sections:
            by_tag.setdefault(tag, []).append((mv, off))
        for tag in _REQUIRED:
            if len(by_tag.get(tag, [])) != 1:
                raise CorruptStreamError(
                    f"a codec stream has exactly one {tag.name} section, this one has "
                    f"{len(by_tag.get(tag, []))}", section=tag.name)
        self._by_tag = by_tag
        mv, off = by_tag[SectionTag.PARAMS][0]
        self.params: StreamParams = read_params(mv, off)
        # Counts the bytes cannot justify are refused before anything is allocated.
        check_stream_budget(self.params, self.section_sizes(), len(memoryview(data).cast("B")),
                            by_tag[SectionTag.MOTION][0][1])
        mv, off = by_tag[SectionTag.CLUSTERS][0]
        self.labels, self.clusters = read_clusters(
            mv, self.params.n_frames, self.params.n_vertices, off,
            frame_choice=bool(self.params.decoder & DecoderFlags.FRAME_CHOICE))
        if _at_most_one(by_tag, SectionTag.TOOLS):
            mv, off = by_tag[SectionTag.TOOLS][0]
            tools = read_tools(mv, len(self.clusters), off)
            self.clusters = with_tools(self.clusters, tools, self.params.n_vertices,
                                       by_tag[SectionTag.CLUSTERS][0][1])
        coefs = by_tag.get(SectionTag.COEFFICIENTS, [])
        if len(coefs) != len(self.clusters):
            raise CorruptStreamError(
                f"{len(self.clusters)} clusters but {len(coefs)} COEFFICIENTS sections",
                section="COEFFICIENTS")
        self.isolated = None
        if _at_most_one(by_tag, SectionTag.ISOLATED):
            mv, off = by_tag[SectionTag.ISOLATED][0]
            self.isolated = read_isolated(mv, self.params.n_frames, self.params.n_vertices,
                                          off)
        self.name, self.times = None, None
        if SectionTag.METADATA in by_tag:
            mv, off = by_tag[SectionTag.METADATA][0]
            self.name, self.times = read_metadata(mv, self.params.n_frames, off)

    def section(self, tag: SectionTag, index: int = 0) -> tuple[memoryview, int]:
        """Return ``(payload, offset)`` of the ``index``-th section with ``tag``."""
        return self._by_tag[tag][index]

    def section_sizes(self) -> dict[str, int]:
        """Return the payload bytes per section name (repeated tags summed)."""
        sizes: dict[str, int] = {}
        for tag, mv, _ in self.sections:
            sizes[tag.name] = sizes.get(tag.name, 0) + len(mv)
        return sizes


class Decoder:
    """Decodes a parsed stream cluster by cluster (each cluster is independent).

    Parameters
    ----------
    data : bytes-like or ParsedStream
        A ``.smsh`` stream (checked against ``limits`` for its mesh and bases before
        anything is decoded), or a stream already parsed and checked.
    limits : DecodeLimits, optional
        Default :class:`~spectramesh.codec.limits.DecodeLimits`.
    """

    def __init__(self, data, *, limits: DecodeLimits | None = None):
        if isinstance(data, ParsedStream):
            self.stream = data
        else:
            self.stream = ParsedStream(data)
            check_limits(self.stream, limits, None, 1, streaming=True)
        p = self.stream.params
        mv, off = self.stream.section(SectionTag.CONNECTIVITY)
        self.faces = decode_connectivity(mv, n_vertices=p.n_vertices, n_faces=p.n_faces)
        mv, off = self.stream.section(SectionTag.KEYFRAMES)
        # One key-frame per cluster that has a basis (all of them before format 1.1).
        keyed = [j for j, c in enumerate(self.stream.clusters) if c.tool.spectral]
        self.keys: list = [None] * len(self.stream.clusters)
        if keyed:
            keys = decode_keyframes(mv, self.faces, p.n_vertices, len(keyed), base_offset=off)
            if keys.shape[0] != len(keyed):  # checked inside; kept as a guard
                raise CorruptStreamError(f"{keys.shape[0]} key-frames for {len(keyed)} "
                                         f"clusters", section="KEYFRAMES", offset=off)
            for j, K in zip(keyed, keys, strict=True):
                self.keys[j] = K
        elif len(mv):
            raise CorruptStreamError(f"{len(mv)} bytes of key-frames, but no cluster has a "
                                     f"key-frame", section="KEYFRAMES", offset=off)
        self._traversal = None
        mv, off = self.stream.section(SectionTag.MOTION)
        self.R, self.t = decode_motion(mv, p.n_frames, base_offset=off)
        iso = self.stream.isolated
        want = isolated_vertices(self.faces, p.n_vertices)
        got = iso[0] if iso is not None else np.zeros(0, np.int64)
        if not np.array_equal(got, want):
            raise CorruptStreamError(
                f"ISOLATED lists {got.size} vertices, the faces leave {want.size} unused",
                section="ISOLATED")

    @property
    def params(self) -> StreamParams:
        return self.stream.params

    @property
    def traversal(self):
        """The mesh's prediction order (vertex-domain clusters), computed once."""
        if self._traversal is None:
            self._traversal = coding_order(self.faces, self.params.n_vertices)
        return self._traversal

    def cluster_task(self, j: int) -> tuple:
        """Arguments of :func:`decode_cluster` for cluster ``j`` (picklable)."""
        mv, off = self.stream.section(SectionTag.COEFFICIENTS, j)
        p = self.stream.params
        info = self.stream.clusters[j]
        key = self.keys[j] if info.tool.spectral else self.traversal
        return (j, key, self.faces, info, bytes(mv), off, int(p.decoder), int(p.mass))

    def decode_cluster(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(frames (n,), aligned positions (n, V, 3))`` of cluster ``j``."""
        return decode_cluster(*self.cluster_task(j))

    def frames_to_world(self, frames: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Re-apply the rigid motion of ``frames`` to their aligned positions."""
        return apply_rigid(Y, self.R[frames], self.t[frames])


class ClusterState:
    """What it takes to decode any frame of one cluster: its basis, its decoded
    coefficients and its factored deformation transfer (built once, used per frame).

    Parameters
    ----------
    j : int
        Cluster index (for messages).
    K : (V,3) float64
        The cluster's decoded key-frame.
    faces : (T,3) int64
    info : ClusterInfo
        The cluster's entry of the CLUSTERS section.
    payload : bytes
        Its COEFFICIENTS section; ``offset`` is where that sits in the stream.
    decoder, mass : int
        ``PARAMS.decoder`` flags and ``PARAMS.mass``.
    """

    def __init__(self, j: int, K, faces: np.ndarray, info: ClusterInfo,
                 payload: bytes, offset: int, decoder: int, mass: int):
        self.flags = DecoderFlags(decoder)
        self.info, self.j, self.offset = info, j, offset
        self.coded = info.coded_frames
        self.dt = None
        if info.tool == ClusterTool.VERTEX_PCA:
            # ``K`` is the mesh's traversal here: no key-frame, no basis
            self.K = None
            n = int(info.k)
            shape = BlockShape(n, max(1, self.coded.size), SpatialCoder.MESH, traversal=K,
                               mean=True)
            Z = decode_block(payload, shape, info.steps, section="COEFFICIENTS",
                             base_offset=offset)
            self.Y = np.ascontiguousarray(Z.transpose(2, 0, 1))
            self.n_vertices = n
            return
        kind = "voronoi" if MassKind(mass) == MassKind.VORONOI else "barycentric"
        self.basis = SpectralBasis(K, faces, info.k_requested, mass=kind)
        if self.basis.k != info.k:
            raise CorruptStreamError(
                f"cluster {j}: the key-frame's basis has {self.basis.k} vectors, the "
                f"stream {info.k} (a key-frame that does not match its coefficients)",
                section="CLUSTERS")
        self.K = K
        self.n_vertices = K.shape[0]
        C_key = self.basis.project(K)
        if info.tool == ClusterTool.SPECTRAL_PCA:
            if self.coded.size:
                shape = BlockShape(info.k, self.coded.size, SpatialCoder.BANDS,
                                   bands=info.bands)
                Z = decode_block(payload, shape, info.steps, section="COEFFICIENTS",
                                 base_offset=offset)
                self.C = C_key + Z.transpose(2, 0, 1)
            elif len(payload):
                raise CorruptStreamError(f"cluster {j}: coefficients for no coded frame",
                                         section="COEFFICIENTS", offset=offset)
            else:
                self.C = np.zeros((0, info.k, 3))
        else:
            self.C = decode_cluster_coefficients(payload, C_key, info.steps, info.bands,
                                                 self.coded.size, info.k, base_offset=offset)
        if self.coded.size and self.flags & DecoderFlags.DEFORMATION_TRANSFER:
            self.dt = DeformationTransfer(K, faces, self.basis.reconstruct(C_key))

    def frames(self, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(frames (n,), aligned positions (n, V, 3))`` for frames of this
        cluster (default: all of them, in time order)."""
        info = self.info
        frames = info.frames if frames is None else np.asarray(frames, dtype=np.int64)
        if info.tool == ClusterTool.VERTEX_PCA:
            return frames, self.Y[np.searchsorted(self.coded, frames)]
        out = np.empty((frames.size, self.n_vertices, 3))
        pos = np.searchsorted(self.coded, frames)
        is_coded = (pos < self.coded.size) & (self.coded[np.minimum(pos, self.coded.size - 1)]
                                              == frames) if self.coded.size else \
            np.zeros(frames.size, dtype=bool)
        if is_coded.any():
            idx = pos[is_coded]
            C = self.C[idx]
            with np.errstate(all="ignore"):  # damage shows as inf/NaN, refused below
                P = self.basis.reconstruct(C)
                if self.dt is not None and np.isfinite(P).all():
                    use = np.ones(idx.size, dtype=bool) if info.transfer is None else \
                        info.transfer[idx]
                    if use.any():
                        re = (self.basis.U, self.basis.M, C[use]) \
                            if self.flags & DecoderFlags.REIMPOSE else None
                        P[use] = self.dt.transfer(P[use], reimpose=re)
            if not np.isfinite(P).all():
                raise CorruptStreamError(
                    f"cluster {self.j}: the coefficients decode to non-finite positions",
                    section="COEFFICIENTS", offset=self.offset)
            out[is_coded] = P
        out[~is_coded] = self.K  # the key frame (callers ask only for the cluster's frames)
        return frames, out


def decode_cluster(j: int, K: np.ndarray, faces: np.ndarray, info: ClusterInfo,
                   payload: bytes, offset: int, decoder: int, mass: int,
                   frames: np.ndarray | None = None):
    """Decode one cluster; return ``(frames (n,), aligned positions (n, V, 3))``.

    Parameters are those of :class:`ClusterState`, plus ``frames``: which of the
    cluster's frames to produce (default all).
    """
    return ClusterState(j, K, faces, info, payload, offset, decoder, mass).frames(frames)


def _guarded_cluster(*args):
    return _guard(decode_cluster, *args, where=(f"COEFFICIENTS (cluster {args[0]})", args[5]))


def _guard(fn, *args, where=("stream", None)):
    """Run a decoding step; anything but a FormatError becomes CorruptStreamError.

    Floating-point overflow is silent here (a key-frame of coordinates near 1e300 makes
    the transfer's ``E E^T`` overflow): damaged values show as inf/NaN, which every step
    refuses, and a user of a damaged stream sees one error, not RuntimeWarnings first.
    """
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return fn(*args)
    except FormatError:
        raise
    except (SpectrameshError, ValueError, IndexError, OverflowError, ArithmeticError,
            np.linalg.LinAlgError) as exc:
        raise CorruptStreamError(f"stream decodes to invalid data: {exc}", section=where[0],
                                 offset=where[1]) from exc


def frame_selection(frames, n_frames: int) -> np.ndarray:
    """Frame indices ``(n,) int64`` from None, a slice, a range or a sequence."""
    if frames is None:
        return np.arange(n_frames, dtype=np.int64)
    if isinstance(frames, slice):
        return np.arange(n_frames, dtype=np.int64)[frames]
    sel = np.asarray(list(frames) if isinstance(frames, range) else frames)
    if sel.ndim != 1 or (sel.size and sel.dtype.kind not in "iu"):
        raise UsageError("frames must be a slice, a range or a sequence of frame indices")
    sel = sel.astype(np.int64)
    if sel.size and (sel.min() < -n_frames or sel.max() >= n_frames):
        raise UsageError(f"frame index outside 0..{n_frames - 1}")
    return np.where(sel < 0, sel + n_frames, sel)


def decode(data: bytes | bytearray | memoryview, *, frames=None, progress: bool = False,
           workers: int | None = None, limits: DecodeLimits | None = None,
           max_vertices: int | None = None, max_memory: int | str | None = None
           ) -> Animation:
    """Decompress a ``.smsh`` stream, or only some of its frames.

    Parameters
    ----------
    data : bytes-like
        The stream, whole.
    frames : slice, range or sequence of int, optional
        Decode only these frames (random access: only the clusters that hold them are
        decoded, and only these frames of them). Default: all.
    progress : bool or callable
        Show a progress bar over the clusters (see
        :func:`~spectramesh.runtime.parallel.progress_bar`).
    workers : int, optional
        Processes for the per-cluster work (default: the usable cores, fewer when
        ``max_memory`` needs it); the result is the same whatever the count.
    limits : DecodeLimits, optional
        What the stream may ask for (default: :class:`~spectramesh.codec.limits.
        DecodeLimits`, safe for untrusted streams; ``DecodeLimits.unlimited()`` for
        none).
    max_vertices, max_memory : optional
        Replace these fields of ``limits``; ``max_memory`` in bytes or as a size
        (``"8G"``), and raising it raises the vertices x bases and frames x vertices
        limits with it.

    Returns
    -------
    Animation
        ``vertices (n,V,3) float64`` for the selected frames, in the order asked for, and
        exactly the encoder's ``faces (T,3)`` and vertex order.

    Raises
    ------
    DecodeLimitError
        The stream asks for more than ``limits`` allow (checked before any expensive
        step); the message names the limit to raise.
    FormatError
        (subclasses only) for a stream that is truncated, damaged, of an unsupported
        version, or otherwise not one this library writes.
    """
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    if is_ghost_stream(data):  # the multi-resolution scheme (codec/ghost.py)
        return decode_ghost(data, frames=frames, progress=progress, workers=workers,
                            limits=lim)
    stream = _guard(ParsedStream, data)
    p = stream.params
    sel = frame_selection(frames, p.n_frames)
    n_jobs = len(np.unique(stream.labels[sel])) if sel.size else 1
    cost = check_limits(stream, lim, sel, default_workers(n_jobs) if workers is None
                        else max(1, int(workers)))
    dec = _guard(Decoder, stream)
    want = np.unique(sel)
    X = np.empty((p.n_frames, p.n_vertices, 3)) if frames is None else {}
    labels = dec.stream.labels
    jobs = [j for j in range(len(dec.stream.clusters)) if np.isin(want, dec.stream.clusters[
        j].frames).any()] if frames is not None else list(range(len(dec.stream.clusters)))
    bar = progress_bar(progress, "decode", len(jobs))
    tasks = [dec.cluster_task(j) + ((None if frames is None else want[labels[want] == j]),)
             for j in jobs]
    results = run_tasks(_guarded_cluster, tasks, cost.workers,
                        progress=bar.update if bar else None)
    if bar:
        bar.close()
    if frames is None:
        for fr, Y in results:
            X[fr] = dec.frames_to_world(fr, Y)
    else:
        for fr, Y in results:
            W = dec.frames_to_world(fr, Y)
            X.update(zip(fr.tolist(), W, strict=True))
        X = np.stack([X[int(f)] for f in sel]) if sel.size else np.empty((0, p.n_vertices, 3))
    if dec.stream.isolated is not None:
        idx, Yi = dec.stream.isolated
        X[:, idx] = apply_rigid(Yi[sel], dec.R[sel], dec.t[sel])
    if X.shape[0] == 0:
        raise UsageError("no frame selected")
    times = dec.stream.times[sel] if dec.stream.times is not None else None
    if not np.isfinite(X).all():
        raise CorruptStreamError("the stream decodes to non-finite positions", section="MOTION")
    X += np.asarray(p.origin)
    return Animation(X, dec.faces, times=times, fps=p.fps or None, name=dec.stream.name)


def decode_frames(data: bytes | bytearray | memoryview, frames=None, *,
                  max_states: int = 1, limits: DecodeLimits | None = None,
                  max_vertices: int | None = None, max_memory: int | str | None = None
                  ) -> Iterator[tuple[int, np.ndarray]]:
    """Yield decoded frames one at a time, in order, for streaming playback.

    Memory stays bounded by ``max_states`` clusters' decoding state (a basis, its
    coefficients and one factored deformation transfer each), whatever the length of
    the animation. Clusters need not be contiguous in time: when the next frame belongs
    to a cluster whose state was dropped, that state is rebuilt (seconds: a basis), so
    allow as many states as clusters alternate in your playback to avoid rebuilds.

    Parameters
    ----------
    data : bytes-like
        The stream.
    frames : slice, range or sequence of int, optional
        The frames to yield, in the order given (default: all, in time order).
    max_states : int
        Cluster states kept at once (least recently used is dropped), at least 1.
    limits, max_vertices, max_memory : optional
        As for :func:`decode` (the memory estimate counts ``max_states`` states and
        one frame at a time).

    Yields
    ------
    index : int
        The frame index.
    vertices : (V,3) float64
        Its decoded positions, in the caller's vertex order.
    """
    from collections import OrderedDict

    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    if is_ghost_stream(data):
        yield from decode_ghost_frames(data, frames, max_states=max_states, limits=lim)
        return
    stream = _guard(ParsedStream, data)
    p = stream.params
    sel = frame_selection(frames, p.n_frames)
    max_states = max(1, int(max_states))
    check_limits(stream, lim, sel, max_states, streaming=True)  # max_states held at once
    dec = _guard(Decoder, stream)
    states: OrderedDict[int, ClusterState] = OrderedDict()
    labels = dec.stream.labels
    iso = dec.stream.isolated
    for f in sel.tolist():
        j = int(labels[f])
        if j in states:
            states.move_to_end(j)
        else:
            while len(states) >= max_states:
                states.popitem(last=False)
            states[j] = _guard(ClusterState, *dec.cluster_task(j))
        fr = np.array([f], dtype=np.int64)
        _, Y = _guard(states[j].frames, fr)
        W = dec.frames_to_world(fr, Y)[0]
        if iso is not None:
            W[iso[0]] = apply_rigid(iso[1][f], dec.R[f], dec.t[f])
        yield f, W + np.asarray(p.origin)


def stream_info(data: bytes | bytearray | memoryview) -> dict:
    """Return the header, parameters and bit budget by section, without decoding payloads.

    Returns
    -------
    dict
        JSON-ready: version, counts, clusters (frames, basis size, steps), per section
        its bytes and bits per vertex per frame, and ``decode_cost``: what a full decode
        with one worker takes (:class:`~spectramesh.codec.limits.DecodeCost`: vertices x
        bases, frames x vertices, estimated memory in bytes) and whether the default
        limits allow it.
    """
    if is_ghost_stream(data):
        return ghost_stream_info(data)
    s = ParsedStream(data)
    p = s.params
    total = len(memoryview(data).cast("B"))
    cost = decode_cost(s)
    fv = p.n_frames * p.n_vertices
    sizes = s.section_sizes()
    overhead = total - sum(sizes.values())
    budget = {name: {"bytes": b, "bpvf": 8.0 * b / fv} for name, b in sizes.items()}
    budget["container"] = {"bytes": overhead, "bpvf": 8.0 * overhead / fv}
    return {
        "version": f"{s.header.version[0]}.{s.header.version[1]}",
        "bytes": total,
        "bpvf": 8.0 * total / fv,
        "bpvf_without_connectivity": 8.0 * (total - sizes.get("CONNECTIVITY", 0)) / fv,
        "frames": p.n_frames,
        "vertices": p.n_vertices,
        "faces": p.n_faces,
        "fps": p.fps or None,
        "name": s.name,
        "keyframe": p.keyframe.name.lower(),
        "decoder": [f.name.lower() for f in DecoderFlags if f and p.decoder & f],
        "clusters": [_cluster_info(s, j, c) for j, c in enumerate(s.clusters)],
        "sections": budget,
        "decode_cost": dict(cost.as_dict(), within_default_limits=_within_defaults(s)),
    }


def _within_defaults(stream: ParsedStream) -> bool:
    try:
        check_limits(stream, None)
    except DecodeLimitError:
        return False
    return True


def _cluster_info(s: ParsedStream, j: int, c: ClusterInfo) -> dict:
    """One cluster of :func:`stream_info`: its tool and what it codes with."""
    d = {"frames": int(c.frames.size), "key_frame": c.key_frame, "tool": c.tool.name.lower(),
         "bases": c.k if c.tool.spectral else None, "bands": int(c.steps.size),
         "step_min": float(c.steps.min()), "step_max": float(c.steps.max())}
    if c.tool != ClusterTool.PREDICTIVE:
        mv, _ = s.section(SectionTag.COEFFICIENTS, j)
        if len(mv):
            try:
                d.update(block_header(mv))
            except FormatError:
                d.update(rank=None)
    return d
