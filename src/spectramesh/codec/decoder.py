"""The single-resolution decoder (Chen et al. section 3.3): bases rebuilt from the decoded
key-frames, low-frequency poses, deformation transfer of the key-frame's details, rigid
motion. The stream is read by :mod:`~spectramesh.codec.stream`, each cluster decoded by
:mod:`~spectramesh.codec.coders`; the entry (:mod:`~spectramesh.codec.api`) sends ghost
streams to :mod:`~spectramesh.codec.ghost` instead."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator

import numpy as np
from threadpoolctl import threadpool_limits

from ..animation import Animation
from ..bitstream import SectionTag
from ..coding.connectivity import decode_connectivity
from ..coding.keyframes import coding_order, decode_keyframes
from ..coding.motion import decode_motion
from ..errors import CorruptStreamError, FormatError, SpectrameshError, UsageError
from ..geometry.rigid import apply_rigid
from ..runtime.parallel import default_workers, progress_bar, run_tasks
from .coders import ClusterState, decode_cluster
from .isolated import isolated_vertices
from .limits import DecodeLimits, check_limits, resolve_limits
from .params import StreamParams
from .stream import ParsedStream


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


def _guarded_cluster(*args):
    return guard(decode_cluster, *args, where=(f"COEFFICIENTS (cluster {args[0]})", args[5]))


def guard(fn, *args, where=("stream", None)):
    """Run a decoding step ``fn(*args)``; anything but a FormatError becomes
    CorruptStreamError, located at ``where`` (``(section name, offset)``). Every decoder
    (this one, the ghost scheme's) runs its steps through it.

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
    """Decompress a single-resolution ``.smsh`` stream, or only some of its frames.

    The parameters, result and errors are those of :func:`spectramesh.codec.decode`,
    which takes ghost streams too and calls this for the others.
    """
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    stream = guard(ParsedStream, data)
    p = stream.params
    sel = frame_selection(frames, p.n_frames)
    n_jobs = len(np.unique(stream.labels[sel])) if sel.size else 1
    cost = check_limits(stream, lim, sel, default_workers(n_jobs) if workers is None
                        else max(1, int(workers)))
    dec = guard(Decoder, stream)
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


def stream_faces(data: bytes | bytearray | memoryview, *,
                 limits: DecodeLimits | None = None) -> np.ndarray:
    """Return the faces of a single-resolution stream (see
    :func:`spectramesh.codec.stream_faces`)."""
    stream = guard(ParsedStream, data)
    check_limits(stream, limits, np.arange(min(1, stream.params.n_frames)), 1, streaming=True)
    return guard(Decoder, stream).faces


def decode_frames(data: bytes | bytearray | memoryview, frames=None, *,
                  max_states: int = 1, limits: DecodeLimits | None = None,
                  max_vertices: int | None = None, max_memory: int | str | None = None
                  ) -> Iterator[tuple[int, np.ndarray]]:
    """Yield decoded frames of a single-resolution stream one at a time, in order, for
    streaming playback (:func:`spectramesh.codec.decode_frames` takes ghost streams too).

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
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    stream = guard(ParsedStream, data)
    p = stream.params
    sel = frame_selection(frames, p.n_frames)
    max_states = max(1, int(max_states))
    check_limits(stream, lim, sel, max_states, streaming=True)  # max_states held at once
    dec = guard(Decoder, stream)
    states: OrderedDict[int, ClusterState] = OrderedDict()
    labels = dec.stream.labels
    iso = dec.stream.isolated
    for f in sel.tolist():
        j = int(labels[f])
        # BLAS on one thread, as in decode()'s cluster tasks: a frame's bits do not depend on
        # the thread count (not across the yield: that is the caller's). They equal
        # decode()'s to rounding only (~1e-15): the basis product of one frame and that of
        # a cluster's frames at once sum in different orders.
        with threadpool_limits(limits=1):
            if j in states:
                states.move_to_end(j)
            else:
                while len(states) >= max_states:
                    states.popitem(last=False)
                states[j] = guard(ClusterState, *dec.cluster_task(j))
            fr = np.array([f], dtype=np.int64)
            _, Y = guard(states[j].frames, fr)
            W = dec.frames_to_world(fr, Y)[0]
            if iso is not None:
                W[iso[0]] = apply_rigid(iso[1][f], dec.R[f], dec.t[f])
        yield f, W + np.asarray(p.origin)
