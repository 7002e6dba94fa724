"""The ``.smsh`` container: a versioned header and a list of tagged, checksummed sections.

Layout (all integers little-endian; ``docs/format.md`` is the reference)::

    offset  size  field
    0       6     magic  b"SMSH\\r\\n"
    6       1     version major
    7       1     version minor
    --- everything below is specific to major version 1 ---
    8       2     flags (u16; no bit is defined in 1.x: reserved, must be zero)
    10      4     section count (u32, at most MAX_SECTIONS)
    14      8     stream length in bytes, header included (u64)
    22      4     CRC-32 of bytes 0..21
    26      ...   sections, back to back

    section: u16 tag, u16 section flags (bit 0 = REQUIRED, others reserved),
             u32 payload length, u32 CRC-32 of (tag, flags, length, payload), payload

Checks happen in a fixed order, so a given defect always raises the same error: magic
(:class:`BadMagicError`), major version (:class:`UnsupportedVersionError`), header
length, header CRC (:class:`ChecksumError`), reserved flags (:class:`CorruptStreamError`,
or :class:`UnsupportedVersionError` when the stream's minor version is newer than this
decoder's), stream length (:class:`TruncatedStreamError` / :class:`TrailingBytesError`),
then per section: its 12-byte head, its length against the remaining bytes, its CRC, its
flags and tag. Unknown tags: an optional section is skipped, a required one raises
:class:`UnsupportedVersionError`.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag

from ..errors import (
    BadMagicError,
    ChecksumError,
    CorruptStreamError,
    TrailingBytesError,
    TruncatedStreamError,
    UnsupportedVersionError,
    UsageError,
)
from .primitives import ByteReader, ByteWriter

__all__ = [
    "FORMAT_VERSION",
    "MAGIC",
    "MAX_SECTIONS",
    "SUPPORTED_VERSIONS",
    "ContainerHeader",
    "HeaderFlags",
    "SectionFlags",
    "SectionTag",
    "read_container",
    "write_container",
]

#: "SMSH" then CR LF: a text-mode transfer that rewrites line ends (CRLF -> LF or
#: LF -> CRLF) changes these bytes, so such damage shows as BadMagicError at once.
MAGIC = b"SMSH\r\n"
FORMAT_VERSION = (1, 1)  #: the version this library writes
MAX_SECTIONS = 65536
HEADER_SIZE_V1 = 26
SECTION_HEAD_SIZE = 12


class SectionTag(IntEnum):
    """Section types. Values are fixed forever; retired ones stay, marked deprecated.

    0 is never a valid tag (zero-filled damage). 0x8000-0xFFFE are for private or
    experimental extensions and are never assigned here.
    """

    PARAMS = 1  #: codec parameters: frame count, vertex count, fps, quantisation, ...
    CONNECTIVITY = 2  #: the triangle list
    PERMUTATION = 3  #: map back to the caller's vertex order
    KEYFRAMES = 4  #: the coded key-frames
    MOTION = 5  #: per-frame rigid motion
    CLUSTERS = 6  #: frame-to-cluster assignment and cluster order
    COEFFICIENTS = 7  #: spectral coefficient tracks
    BAND_STEPS = 8  #: per-band quantisation steps / rate control
    GHOST = 9  #: multi-resolution: the decimation ("ghost") correspondence
    INDEX = 10  #: random access / seek table (an accelerator: optional)
    METADATA = 11  #: names, times, free-form extras (optional)
    ISOLATED = 12  #: trajectories of vertices on no triangle (unreferenced vertices)
    TOOLS = 13  #: (1.1) the coding tool of each cluster; absent: all PREDICTIVE (1.0)
    EXTENSION = 0xFFFF  #: a generic extension envelope (optional)


#: Tags whose sections are written as optional unless the writer says otherwise.
OPTIONAL_BY_DEFAULT = frozenset({SectionTag.INDEX, SectionTag.METADATA, SectionTag.EXTENSION})


class HeaderFlags(IntFlag):
    """Container header flags. No bit is defined in format 1.x: all are reserved."""

    NONE = 0


class SectionFlags(IntFlag):
    """Per-section flags."""

    REQUIRED = 1  #: a decoder that does not know the tag must refuse the stream


_HEADER_DEFINED = {0: 0, 1: 0}  # minor version -> header flag bits defined in it (major 1)
_SECTION_DEFINED = {0: int(SectionFlags.REQUIRED), 1: int(SectionFlags.REQUIRED)}


@dataclass(frozen=True)
class ContainerHeader:
    """What the container header says, plus what the reader skipped."""

    version: tuple[int, int]
    flags: int
    section_count: int
    stream_length: int
    skipped_tags: tuple[int, ...] = field(default=())
    #: Byte offset of each returned section's payload in the stream (for error messages).
    offsets: tuple[int, ...] = field(default=())


def _crc(*parts: bytes | memoryview) -> int:
    c = 0
    for p in parts:
        c = zlib.crc32(p, c)
    return c & 0xFFFFFFFF


def _section_name(tag: int) -> str:
    try:
        return SectionTag(tag).name
    except ValueError:
        return f"tag {tag}"


# --------------------------------------------------------------------------- writing


def write_container(
    header_fields: Mapping[str, int] | None,
    sections: Sequence[tuple[int, bytes | memoryview] | tuple[int, bytes | memoryview, bool]],
) -> bytes:
    """Return a complete stream: header, then the sections in the order given.

    Parameters
    ----------
    header_fields : mapping or None
        Header fields to set. The only one in format 1.0 is ``"flags"`` (no bit defined
        yet, so it must be 0); pass None for the defaults.
    sections : sequence of (tag, payload) or (tag, payload, required)
        ``tag`` is a :class:`SectionTag` (or any int in 1..65535 for extensions);
        ``required`` defaults to False for the tags of :data:`OPTIONAL_BY_DEFAULT` and
        True otherwise. A tag may appear several times; the order is kept.

    Returns
    -------
    bytes
    """
    fields = dict(header_fields or {})
    flags = int(fields.pop("flags", 0))
    if fields:
        raise UsageError(f"unknown container header field(s): {sorted(fields)}")
    if flags & ~_HEADER_DEFINED[FORMAT_VERSION[1]]:
        raise UsageError(f"header flags {flags:#x} use reserved bits")
    if len(sections) > MAX_SECTIONS:
        raise UsageError(f"at most {MAX_SECTIONS} sections")
    body = ByteWriter()
    for entry in sections:
        tag, payload = int(entry[0]), entry[1]
        if not 1 <= tag <= 0xFFFF:
            raise UsageError(f"section tag {tag} outside 1..65535")
        required = entry[2] if len(entry) > 2 else tag not in OPTIONAL_BY_DEFAULT
        if len(payload) > 0xFFFFFFFF:
            raise UsageError(f"section {_section_name(tag)} is larger than 4 GiB")
        head = ByteWriter().u16(tag).u16(int(SectionFlags.REQUIRED) if required else 0)
        head.u32(len(payload))
        h = head.getvalue()
        body.raw(h).u32(_crc(h, payload)).raw(payload)
    w = ByteWriter().raw(MAGIC).u8(FORMAT_VERSION[0]).u8(FORMAT_VERSION[1])
    w.u16(flags).u32(len(sections)).u64(HEADER_SIZE_V1 + len(body))
    w.u32(_crc(w.getvalue()))
    return w.getvalue() + body.getvalue()


# --------------------------------------------------------------------------- reading


def _read_v1(data: memoryview, minor: int) -> tuple[ContainerHeader, list]:
    """Reader of major version 1 (any minor)."""
    r = ByteReader(data, section="header")
    r.raw(8, "magic and version")
    if r.remaining < HEADER_SIZE_V1 - 8:
        raise r.truncated("container header", HEADER_SIZE_V1 - 8)
    flags = r.u16("flags")
    count = r.u32("section count")
    length = r.u64("stream length")
    crc = r.u32("header CRC-32")
    if crc != _crc(data[: HEADER_SIZE_V1 - 4]):
        raise ChecksumError("container header CRC-32 mismatch", section="header", offset=22)
    newer = minor > FORMAT_VERSION[1]
    known_header = _HEADER_DEFINED[min(minor, FORMAT_VERSION[1])]
    known_section = _SECTION_DEFINED[min(minor, FORMAT_VERSION[1])]
    if flags & ~known_header:
        cls = UnsupportedVersionError if newer else CorruptStreamError
        raise cls(f"header flags {flags:#06x} set reserved bits", section="header", offset=8)
    if count > MAX_SECTIONS:
        raise CorruptStreamError(f"{count} sections (limit {MAX_SECTIONS})",
                                 section="header", offset=10)
    if length < HEADER_SIZE_V1 + SECTION_HEAD_SIZE * count:
        raise CorruptStreamError(f"stream length {length} too small for {count} sections",
                                 section="header", offset=14)
    if length > len(data):
        raise TruncatedStreamError(f"stream is {len(data)} bytes, header says {length}",
                                   section="header", offset=len(data))
    if length < len(data):
        raise TrailingBytesError(f"{len(data) - length} byte(s) after the declared end",
                                 section="header", offset=length)
    out, skipped, offsets = [], [], []
    for i in range(count):
        start = r.offset
        name = f"section #{i}"
        if r.remaining < SECTION_HEAD_SIZE:
            raise TruncatedStreamError(f"{name}: head needs {SECTION_HEAD_SIZE} bytes, "
                                       f"{r.remaining} left", section=name, offset=start)
        head = r.raw(8, f"{name} head")
        hr = ByteReader(head, section=name, base_offset=start)
        tag, sflags, size = hr.u16("tag"), hr.u16("flags"), hr.u32("length")
        crc = r.u32(f"{name} CRC-32")
        name = f"{_section_name(tag)} (#{i})"
        if size > r.remaining:
            raise TruncatedStreamError(f"payload of {size} bytes, {r.remaining} left",
                                       section=name, offset=r.offset)
        payload_at = r.offset
        payload = r.raw(size, f"{name} payload")
        if crc != _crc(head, payload):
            raise ChecksumError("section CRC-32 mismatch", section=name, offset=start)
        if sflags & ~known_section:
            cls = UnsupportedVersionError if newer else CorruptStreamError
            raise cls(f"section flags {sflags:#06x} set reserved bits", section=name,
                      offset=start + 2)
        if tag == 0:
            raise CorruptStreamError("section tag 0", section=name, offset=start)
        try:
            tag = SectionTag(tag)
        except ValueError:
            if sflags & SectionFlags.REQUIRED:
                raise UnsupportedVersionError(
                    f"required section with unknown tag {tag}", section=name, offset=start
                ) from None
            skipped.append(tag)
            continue
        out.append((tag, payload))
        offsets.append(payload_at)
    r.expect_end("the last section")
    header = ContainerHeader((1, minor), flags, count, length, tuple(skipped), tuple(offsets))
    return header, out


#: Version dispatch: major version -> reader. The only place that looks at the version.
_READERS: dict[int, Callable[[memoryview, int], tuple[ContainerHeader, list]]] = {1: _read_v1}
SUPPORTED_VERSIONS = tuple(sorted(_READERS))


def read_container(
    data: bytes | bytearray | memoryview,
) -> tuple[ContainerHeader, list[tuple[SectionTag, memoryview]]]:
    """Parse and verify a stream; return its header and its known sections.

    Every section's CRC is verified before its payload is handed out. Unknown optional
    sections are skipped (their tags are listed in ``header.skipped_tags``).

    Returns
    -------
    header : ContainerHeader
    sections : list of (SectionTag, memoryview)
        In stream order; the views point into ``data`` (no copy).

    Raises
    ------
    BadMagicError, UnsupportedVersionError, TruncatedStreamError, ChecksumError,
    CorruptStreamError, TrailingBytesError
        See the module docstring for which check raises which, in what order.
    """
    mv = memoryview(data).cast("B")
    n = min(len(mv), len(MAGIC))
    if bytes(mv[:n]) != MAGIC[:n]:
        raise BadMagicError("not a spectramesh stream (bad magic bytes)", section="header",
                            offset=0)
    if len(mv) < len(MAGIC) + 2:
        raise TruncatedStreamError(f"stream of {len(mv)} bytes ends inside the header",
                                   section="header", offset=len(mv))
    major, minor = mv[6], mv[7]
    reader = _READERS.get(major)
    if reader is None:
        raise UnsupportedVersionError(
            f"format version {major}.{minor}; this decoder reads major version(s) "
            f"{', '.join(map(str, SUPPORTED_VERSIONS))}", section="header", offset=6)
    return reader(mv, minor)
