"""Decoder limits: what a stream may ask of the decoder before it is refused.

A valid stream can be small and still ask for a large animation: a flat 250 x 250 grid,
2 frames, one cluster of 1000 bases is a 14.6 KB stream whose decode builds a
62 500 x 1000 basis (50 s, 1.9 GB: 130 000 times its size). That is legitimate for a
trusted file and a decompression bomb for a service that decodes what it is sent. Like
Pillow's ``MAX_IMAGE_PIXELS``, the decoder therefore refuses, before any expensive step
(connectivity, key-frames, bases), a stream whose cost exceeds limits the caller can
raise:

=============================  =================  ===================================
limit                          default            what it bounds
=============================  =================  ===================================
``max_vertices``               2^22 (4 194 304)   the mesh: connectivity decoding,
                                                  every per-vertex array
``max_vertices_x_bases``       ``max_memory``/32  one cluster's basis (V x k float64
                               (2^27 at 4 GiB)    and the eigen-solver's work with it)
``max_frames_x_vertices``      ``max_memory``/32  the decoded positions (F x V x 3
                               (2^27 at 4 GiB)    float64) of the frames asked for
``max_memory``                 4 GiB              the estimated peak memory the decode
                                                  adds (:func:`decode_cost`)
=============================  =================  ===================================

``None`` lifts a limit (:meth:`DecodeLimits.unlimited` lifts all). The memory estimate
is a model fitted to measured peaks (``24 V k + 6 KiB V`` a cluster's basis and solver,
``176 n V`` its n decoded frames, ``48 F V`` the output gathered), within about 30 % of
the measured peak and above it for large bases. Clusters decoded at once by worker
processes add up, and the decoder uses fewer workers rather than exceed ``max_memory``
(it refuses only when one worker would).
:func:`spectramesh.codec.stream_info` reports the estimate; ``spectramesh decode
--max-vertices N --max-memory 8G`` and ``decode(data, max_memory="8G")`` raise the limits.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import DecodeLimitError, UsageError
from ..runtime.sizes import parse_size

__all__ = ["DecodeCost", "DecodeLimits", "check_ghost_limits", "check_limits", "decode_cost",
           "ghost_memory", "resolve_limits"]

#: Default ``max_vertices``.
DEFAULT_MAX_VERTICES = 1 << 22
#: Default ``max_memory``, bytes.
DEFAULT_MAX_MEMORY = 4 << 30

# Memory model, bytes (fitted to peaks measured on grids of 2 500 to 62 500 vertices,
# 100 to 1 000 bases, 2 to 200 frames; see docs/robustness.md).
_PER_VK = 24  # a cluster's basis and its projection, per vertex and basis vector
_PER_V = 6144  # per vertex: faces, Laplacian, mass, solver work, Cholesky factor
_PER_NV = 176  # per decoded vertex-frame inside a cluster (reconstruction, transfer)
_PER_FV = 48  # per decoded vertex-frame gathered (the output and its pieces)

@dataclass(frozen=True)
class DecodeLimits:
    """Limits on what a stream may make the decoder do (see the module notes).

    Attributes
    ----------
    max_vertices : int or None
    max_vertices_x_bases : int or None
        Default (None given to :func:`resolve_limits`): ``max_memory // 32``.
    max_frames_x_vertices : int or None
        Default: ``max_memory // 32``.
    max_memory : int or None
        Bytes.
    """

    max_vertices: int | None = DEFAULT_MAX_VERTICES
    max_vertices_x_bases: int | None = DEFAULT_MAX_MEMORY // 32
    max_frames_x_vertices: int | None = DEFAULT_MAX_MEMORY // 32
    max_memory: int | None = DEFAULT_MAX_MEMORY

    @classmethod
    def unlimited(cls) -> DecodeLimits:
        """No limit at all (trusted streams only)."""
        return cls(None, None, None, None)


def resolve_limits(limits: DecodeLimits | None = None, *, max_vertices=None, max_memory=None,
                   max_vertices_x_bases=None, max_frames_x_vertices=None) -> DecodeLimits:
    """Return ``limits`` (default :class:`DecodeLimits`) with the given fields replaced
    (None: keep the field).

    ``max_memory`` may be a size string (``"8G"``). When ``max_memory`` is given and the
    two products are not, they follow it (``max_memory // 32``), so that raising the
    memory limit is enough to decode a large stream.
    """
    out = limits if limits is not None else DecodeLimits()
    if not isinstance(out, DecodeLimits):
        raise UsageError(f"limits must be a DecodeLimits, got {type(out).__name__}")
    changes = {}
    if max_memory is not None:
        mem = parse_size(max_memory)
        changes["max_memory"] = mem
        changes["max_vertices_x_bases"] = changes["max_frames_x_vertices"] = mem // 32
    for name, v in (("max_vertices", max_vertices),
                    ("max_vertices_x_bases", max_vertices_x_bases),
                    ("max_frames_x_vertices", max_frames_x_vertices)):
        if v is None:
            continue
        try:
            v = int(v)
        except (TypeError, ValueError):
            raise UsageError(f"{name} must be an integer, got {v!r}") from None
        if v < 0:
            raise UsageError(f"{name} must be >= 0, got {v}")
        changes[name] = v
    return replace(out, **changes) if changes else out


@dataclass(frozen=True)
class DecodeCost:
    """What decoding a stream (or some of its frames) will take, from PARAMS and CLUSTERS.

    Attributes
    ----------
    vertices, faces, clusters : int
    frames : int
        Frames to be decoded.
    max_bases : int
        The largest basis of the clusters to be decoded (0 when none has one).
    vertices_x_bases : int
        ``vertices * max_bases``: one cluster's basis.
    frames_x_vertices : int
        Decoded positions held at once (one frame's when streaming).
    memory_bytes : int
        Estimated peak memory the decode adds, with ``workers`` clusters at once.
    workers : int
        Clusters decoded at once (worker processes).
    memory_per_worker : int
        What one more cluster decoded at once adds (the largest cluster's share).
    """

    vertices: int
    faces: int
    clusters: int
    frames: int
    max_bases: int
    vertices_x_bases: int
    frames_x_vertices: int
    memory_bytes: int
    workers: int
    memory_per_worker: int

    def as_dict(self) -> dict:
        """JSON-ready fields."""
        return {k: int(v) for k, v in self.__dict__.items()}


def _spectral(c) -> bool:
    """Whether a cluster builds a basis (format 1.1 tools; 1.0 clusters all do)."""
    tool = getattr(c, "tool", None)
    return True if tool is None else bool(tool.spectral)


def _cluster_bytes(V: int, c, n: int) -> int:
    """A cluster's share: its basis and n decoded frames; a vertex-domain cluster
    (format 1.1 VERTEX_PCA) has no basis but decodes its whole block of all its frames,
    whose factors have at most min(V, 3 frames) columns."""
    if _spectral(c):
        return _PER_VK * V * int(c.k) + _PER_NV * n * V
    m = int(c.frames.size)
    return _PER_NV * m * V + 8 * V * min(V, 3 * m)


def decode_cost(stream, frames: np.ndarray | None = None, workers: int = 1, *,
                streaming: bool = False) -> DecodeCost:
    """Return the cost of decoding ``frames`` of a parsed stream with ``workers``
    clusters at once.

    Parameters
    ----------
    stream : ParsedStream
        PARAMS and CLUSTERS parsed (nothing decoded yet).
    frames : (n,) int64, optional
        Frame indices to decode (default all); only their clusters count.
    workers : int
        Clusters decoded at once (worker processes, or the cluster states that
        :func:`~spectramesh.codec.decode_frames` keeps).
    streaming : bool
        One frame at a time (:func:`~spectramesh.codec.decode_frames`): frames are not
        gathered.
    """
    p = stream.params
    V, F = int(p.n_vertices), int(p.n_frames)
    sel = np.arange(F) if frames is None else np.unique(np.asarray(frames, dtype=np.int64))
    counts = np.bincount(stream.labels[sel], minlength=len(stream.clusters)) if sel.size \
        else np.zeros(len(stream.clusters), dtype=np.int64)
    out_frames = min(int(sel.size), 1) if streaming else int(sel.size)
    per = sorted((_cluster_bytes(V, c, min(int(n), 1) if streaming else int(n))
                  for c, n in zip(stream.clusters, counts, strict=True) if n), reverse=True)
    ks = [int(c.k) for c, n in zip(stream.clusters, counts, strict=True) if n and _spectral(c)]
    w = max(1, min(int(workers), len(per) or 1))
    fixed = _PER_V * V + _PER_FV * out_frames * V
    return DecodeCost(
        vertices=V, faces=int(p.n_faces), clusters=len(per), frames=int(sel.size),
        max_bases=max(ks, default=0), vertices_x_bases=V * max(ks, default=0),
        frames_x_vertices=out_frames * V,
        memory_bytes=int(fixed + sum(per[:w])), workers=w,
        memory_per_worker=int(per[0]) if per else 0)


def _fmt(n: int) -> str:
    for unit, shift in (("GiB", 30), ("MiB", 20), ("KiB", 10)):
        if n >= 1 << shift:
            return f"{n / (1 << shift):.3g} {unit}"
    return f"{n} bytes"


def _size_option(n: int) -> str:
    """``n`` bytes as a ``--max-memory`` value, rounded up."""
    for suffix, shift in (("G", 30), ("M", 20), ("K", 10)):
        if n >= 1 << shift:
            return f"{-(-n >> shift) if n % (1 << shift) else n >> shift}{suffix}"
    return str(n)


def _refuse(what: str, cap: int, how: str) -> None:
    raise DecodeLimitError(f"the stream asks for {what}, more than the decoder's limit "
                           f"of {cap:,}; if you trust it, raise the limit ({how})")


def check_limits(stream, limits: DecodeLimits | None, frames: np.ndarray | None = None,
                 workers: int = 1, *, streaming: bool = False) -> DecodeCost:
    """Refuse a stream beyond ``limits``; return its cost with the worker count to use.

    The worker count is lowered (to 1 at least) when the clusters decoded at once would
    exceed ``max_memory``; only a decode that exceeds it with one worker is refused.

    Raises
    ------
    DecodeLimitError
        Naming the limit, the stream's figure, and the option that raises the limit.
    """
    lim = limits if limits is not None else DecodeLimits()
    cost = decode_cost(stream, frames, workers, streaming=streaming)
    one = decode_cost(stream, frames, 1, streaming=streaming)
    # What --max-memory must be for every memory-derived limit to pass at once.
    need = max(one.memory_bytes, 32 * cost.vertices_x_bases, 32 * cost.frames_x_vertices)
    raise_memory = f"--max-memory {_size_option(need)}, or max_memory={need}"

    if lim.max_vertices is not None and cost.vertices > lim.max_vertices:
        _refuse(f"{cost.vertices:,} vertices", lim.max_vertices,
               f"--max-vertices {cost.vertices}, or max_vertices={cost.vertices}")
    if lim.max_vertices_x_bases is not None and cost.vertices_x_bases > lim.max_vertices_x_bases:
        _refuse(f"a basis of {cost.vertices:,} vertices x {cost.max_bases:,} "
               f"({cost.vertices_x_bases:,} values)", lim.max_vertices_x_bases, raise_memory)
    if lim.max_frames_x_vertices is not None and \
            cost.frames_x_vertices > lim.max_frames_x_vertices:
        _refuse(f"{cost.frames:,} frames x {cost.vertices:,} vertices "
               f"({cost.frames_x_vertices:,} positions)", lim.max_frames_x_vertices,
               raise_memory + "; or decode fewer frames (--frames)")
    if lim.max_memory is not None and cost.memory_bytes > lim.max_memory:
        if one.memory_bytes > lim.max_memory:
            raise DecodeLimitError(
                f"decoding this stream would take about {_fmt(one.memory_bytes)} of memory "
                f"({cost.frames:,} frames x {cost.vertices:,} vertices, bases of up to "
                f"{cost.max_bases:,}), more than the limit of {_fmt(lim.max_memory)}; if "
                f"you trust it, raise the limit ({raise_memory})")
        w = cost.workers
        while w > 1 and cost.memory_bytes > lim.max_memory:
            w -= 1
            cost = decode_cost(stream, frames, w, streaming=streaming)
    return cost


def ghost_memory(n_vertices: int, n_frames: int, transfers: int = 1) -> int:
    """Estimated bytes the full mesh of a ghost stream adds to a decode of ``n_frames``
    frames with ``transfers`` detail transfers at once (the inner stream's own cost
    apart): a factored Laplacian per transfer, like a cluster's solver, and the frames
    made and gathered."""
    V, n = int(n_vertices), int(n_frames)
    return _PER_V * V * max(1, int(transfers)) + (_PER_FV + _PER_NV) * n * V


def check_ghost_limits(n_vertices: int, n_frames: int, limits: DecodeLimits | None, *,
                       transfers: int = 1) -> None:
    """Refuse a ghost stream (``codec/ghost/``) whose full mesh is beyond ``limits``.

    The inner stream (the ghost) is checked by the inner decode itself; this bounds what
    the full mesh adds: its vertices, the ``n_frames`` decoded positions, and
    ``transfers`` detail transfers at once (each a factored Laplacian of the full mesh,
    the same per-vertex cost as a cluster's solver).

    Raises
    ------
    DecodeLimitError
        Naming the limit, the stream's figure, and the option that raises the limit.
    """
    lim = limits if limits is not None else DecodeLimits()
    V, n = int(n_vertices), int(n_frames)
    memory = ghost_memory(V, n, transfers)
    need = max(memory, 32 * n * V)
    raise_memory = f"--max-memory {_size_option(need)}, or max_memory={need}"
    if lim.max_vertices is not None and V > lim.max_vertices:
        _refuse(f"{V:,} vertices", lim.max_vertices, f"--max-vertices {V}, or max_vertices={V}")
    if lim.max_frames_x_vertices is not None and n * V > lim.max_frames_x_vertices:
        _refuse(f"{n:,} frames x {V:,} vertices ({n * V:,} positions)",
                lim.max_frames_x_vertices, raise_memory + "; or decode fewer frames (--frames)")
    if lim.max_memory is not None and memory > lim.max_memory:
        raise DecodeLimitError(
            f"decoding this stream would take about {_fmt(memory)} of memory ({n:,} frames "
            f"x {V:,} vertices), more than the limit of {_fmt(lim.max_memory)}; if you "
            f"trust it, raise the limit ({raise_memory})")
