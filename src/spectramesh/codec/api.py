"""The codec's entry: it chooses the multi-resolution (ghost) scheme or the
single-resolution codec, for encode (:func:`~spectramesh.codec.ghost.ghost_target` on the
mesh) and for decode, streaming decode and stream accounts (a GHOST section in the
stream). Below it, the ghost scheme (:mod:`~spectramesh.codec.ghost`) and the
single-resolution codec (:mod:`~spectramesh.codec.single`: rate control, then the plain
encoder; :mod:`~spectramesh.codec.decoder`)."""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterator

import numpy as np
from threadpoolctl import threadpool_limits

from ..animation import Animation
from ..errors import UsageError
from . import decoder as single_decoder
from . import native
from . import stream as single_stream
from .ghost import (
    decode_ghost,
    decode_ghost_frames,
    encode_ghost,
    ghost_faces,
    ghost_stream_info,
    ghost_target,
    is_ghost_stream,
)
from .limits import DecodeLimits, resolve_limits
from .params import EncodeParams
from .single import encode_single

__all__ = ["ENGINES", "decode", "decode_frames", "encode", "resolve_engine", "stream_info"]

#: The decoders :func:`decode` and :func:`decode_frames` can use (``engine=``).
ENGINES = ("auto", "python", "native")


def resolve_engine(engine: str) -> str:
    """``"python"`` or ``"native"`` for ``engine``: ``"auto"`` is native when libsmsh is
    found with its frame decode (:mod:`~spectramesh.codec.native`), else python.

    Raises
    ------
    UsageError
        An unknown engine, or ``"native"`` when libsmsh is not available (the message
        says how to build it: ``make native``).
    """
    if engine not in ENGINES:
        raise UsageError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "python":
        return engine
    why = native.why_unavailable()
    if why is None:
        return "native"
    if engine == "native":
        raise UsageError(f"the native decoder is not available: {why}")
    return "python"


def encode(animation: Animation, *, progress: bool = False, stats: dict | None = None,
           workers: int | None = None, **params) -> bytes:
    """Compress an animation into a ``.smsh`` stream.

    Parameters
    ----------
    animation : Animation
        ``vertices (F,V,3)``, ``faces (T,3)``; any connectivity (boundaries, several
        components, non-manifold edges, unreferenced vertices) is accepted.
    progress : bool or callable
        Show a progress bar over the clusters (see
        :func:`~spectramesh.runtime.parallel.progress_bar`).
    stats : dict, optional
        Filled with what the encoder chose (the plan, clusters, bases, bytes, times and,
        with rate control, the target and the quality reached).
    workers : int, optional
        Processes for the per-cluster work (default: the usable cores); the bytes are
        the same whatever the count.
    **params
        Fields of :class:`~spectramesh.codec.params.EncodeParams`: a target
        (``target_kg``, ``target_bpvf``, ``target_lr_rel`` with its ``max_kg``; the
        deprecated absolute ``target_lr``), or fixed settings (``clusters``,
        ``bases``, ``coef_step``, ``tool``, ``rank``, ``pca_step``, ...), and ``ghost``
        (the multi-resolution scheme; automatic on big meshes).

    Returns
    -------
    bytes
        The stream; :func:`spectramesh.decode` gives the animation back with the same
        faces and vertex order.
    """
    t_start = time.perf_counter()
    p = EncodeParams(**params)
    p.check()
    if p.target_lr is not None:
        warnings.warn("target_lr is in absolute LR units (length squared: they depend on "
                      "the mesh's scale) and is deprecated; use target_lr_rel (LR_rel, %)",
                      DeprecationWarning, stacklevel=2)
    if isinstance(animation, Animation):
        n_ghost = ghost_target(p.ghost, animation.n_vertices)
        if n_ghost:  # big meshes: the multi-resolution scheme (codec/ghost/)
            rest = {k: v for k, v in params.items() if k != "ghost"}
            with threadpool_limits(limits=1):  # (as encode_single: bytes independent of BLAS)
                data = encode_ghost(animation, n_ghost, stats=stats, workers=workers,
                                    progress=progress, **rest)
            if stats is not None:
                stats["ghost"]["auto"] = p.ghost is None
            return data
    return encode_single(animation, p, progress=progress, stats=stats, workers=workers,
                         t_start=t_start)


def decode(data: bytes | bytearray | memoryview, *, frames=None, progress: bool = False,
           workers: int | None = None, limits: DecodeLimits | None = None,
           max_vertices: int | None = None, max_memory: int | str | None = None,
           engine: str = "python") -> Animation:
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
    engine : {"python", "auto", "native"}
        The decoder: this package's (default: the reference, bit for bit the same on
        every machine), libsmsh (``native/``, built with ``make native``: the same faces,
        positions within 1e-6 of the bounding-box diagonal, the same errors, several
        times faster; one thread: ``workers`` does not apply), or libsmsh when it is
        found (:func:`resolve_engine`).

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
    if resolve_engine(engine) == "native":
        return native.decode(data, frames=frames, progress=progress, workers=workers, limits=lim)
    if is_ghost_stream(data):  # the multi-resolution scheme (codec/ghost/)
        return decode_ghost(data, frames=frames, progress=progress, workers=workers,
                            limits=lim)
    return single_decoder.decode(data, frames=frames, progress=progress, workers=workers,
                                 limits=lim)


def decode_frames(data: bytes | bytearray | memoryview, frames=None, *,
                  max_states: int = 1, limits: DecodeLimits | None = None,
                  max_vertices: int | None = None, max_memory: int | str | None = None,
                  engine: str = "python") -> Iterator[tuple[int, np.ndarray]]:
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
    engine : {"python", "auto", "native"}
        As for :func:`decode` (libsmsh keeps one cluster's state: ``max_states`` does
        not apply).

    Yields
    ------
    index : int
        The frame index.
    vertices : (V,3) float64
        Its decoded positions, in the caller's vertex order.
    """
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    if resolve_engine(engine) == "native":
        yield from native.decode_frames(data, frames, limits=lim)
        return
    if is_ghost_stream(data):
        yield from decode_ghost_frames(data, frames, max_states=max_states, limits=lim)
        return
    yield from single_decoder.decode_frames(data, frames, max_states=max_states, limits=lim)


def stream_faces(data: bytes | bytearray | memoryview, *, limits: DecodeLimits | None = None,
                 max_vertices: int | None = None, max_memory: int | str | None = None
                 ) -> np.ndarray:
    """Return the faces of a stream without decoding any position (a writer that streams
    frames needs them first).

    Parameters
    ----------
    data : bytes-like
        The stream (single-resolution or ghost: the full mesh's faces).
    limits, max_vertices, max_memory : optional
        As for :func:`decode`.

    Returns
    -------
    faces : (T, 3) int64
        In the caller's vertex order, as :func:`decode` gives them.
    """
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    if is_ghost_stream(data):
        return ghost_faces(data, limits=lim)
    return single_decoder.stream_faces(data, limits=lim)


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
    return single_stream.stream_info(data)
