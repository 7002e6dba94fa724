"""The GHOST section of the multi-resolution scheme (layout in docs/format.md): the ghost
vertices, the detail key-frames and the inner stream, written by the ghost encoder and
read and checked for the ghost decoder."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag

import numpy as np

from ...bitstream import ByteReader, ByteWriter, SectionTag, read_container
from ...coding import entropy
from ...errors import CorruptStreamError, FormatError
from ..params import read_params

#: Layout byte of the GHOST payload.
GHOST_LAYOUT = 0
#: Detail key-frames at most (each is a full-resolution key-frame).
MAX_DETAILS = 256


class GhostFlags(IntFlag):
    """Flags of the GHOST payload. Bits are fixed forever."""

    NONE = 0
    REIMPOSE = 1  #: put the decoded ghost positions back after the transfer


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


def section(data: bytes, tag: SectionTag) -> memoryview:
    """The payload of the first section ``tag`` of stream ``data``."""
    _, sections = read_container(data)
    return next(mv for t, mv in sections if t == tag)


def ghost_payload(data: bytes) -> GhostStream:
    """The parsed GHOST payload of ghost stream ``data`` (one the encoder just wrote)."""
    header, sections = read_container(data)
    p = read_params(next(mv for t, mv in sections if t == SectionTag.PARAMS))
    return read_ghost(next(mv for t, mv in sections if t == SectionTag.GHOST), p.n_frames,
                      p.n_vertices)
