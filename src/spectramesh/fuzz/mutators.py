"""Structure-aware mutations of ``.smsh`` streams, and the container parser they work on.

Most random damage stops at the container's CRC-32 checks, so most mutations here work
on the parsed container (:func:`parse_sections`) and *re-seal* it (:func:`seal`): the
payload of a section is damaged (bit flips, bytes inserted or deleted, varints and floats
overwritten with boundary values, a payload taken from another stream), sections are
dropped, repeated, reordered or retagged, header fields are changed, and every CRC and
the stream length are recomputed, so the damage reaches the payload decoders. Raw
mutations (a bit flip, a truncation) and random bytes cover the container itself.
:func:`mutate_payload` is also the byte-level mutation of the readers' files
(:mod:`spectramesh.fuzz.readers`).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

MAGIC = b"SMSH\r\n"
HEADER_SIZE = 26
SECTION_HEAD = 12

# Values at the edges of what fields hold: limits, powers of two and their neighbours.
_INTERESTING_INTS = (0, 1, 2, 3, 4, 7, 8, 15, 16, 31, 32, 63, 64, 127, 128, 255, 256, 2047,
                     2048, 4095, 4096, 65535, 65536, (1 << 24) - 1, 1 << 24, 1 << 26,
                     (1 << 27) + 1, (1 << 31) - 1, 1 << 31, (1 << 32) - 1, 1 << 32, 10**9,
                     1 << 42, 1 << 46, (1 << 63) - 1, 1 << 63, (1 << 64) - 1)
_INTERESTING_FLOATS = (0.0, -0.0, 1.0, -1.0, 1e-300, 5e-324, 1e300, 1.7976931348623157e308,
                       float("inf"), float("-inf"), float("nan"), 1e-8, 1e8)
_INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0xFE, 0x40, 0x3F)


# --------------------------------------------------------------------------- container


@dataclass
class Section:
    """One section as the mutators see it (nothing checked)."""

    tag: int
    flags: int
    payload: bytes


@dataclass
class Parsed:
    """A container taken apart: header fields and sections, re-sealed by :func:`seal`."""

    major: int = 1
    minor: int = 0
    flags: int = 0
    sections: list[Section] = field(default_factory=list)


def parse_sections(data: bytes) -> Parsed | None:
    """Return the header fields and sections of a well-formed container, else None.

    Only the layout is followed (CRCs are not checked): this is for mutating streams,
    not for reading them.
    """
    if len(data) < HEADER_SIZE or data[:6] != MAGIC:
        return None
    major, minor = data[6], data[7]
    flags, count = struct.unpack_from("<HI", data, 8)
    pos, out = HEADER_SIZE, []
    for _ in range(min(count, 4096)):
        if pos + SECTION_HEAD > len(data):
            return None
        tag, sflags, size = struct.unpack_from("<HHI", data, pos)
        if pos + SECTION_HEAD + size > len(data):
            return None
        out.append(Section(tag, sflags, bytes(data[pos + SECTION_HEAD:pos + SECTION_HEAD + size])))
        pos += SECTION_HEAD + size
    return Parsed(major, minor, flags, out)


def seal(p: Parsed, *, count: int | None = None, length_delta: int = 0) -> bytes:
    """Return the bytes of ``p`` with every CRC-32 and the stream length recomputed.

    ``count`` overrides the section count written in the header and ``length_delta``
    is added to the stream length, to produce headers that disagree with the body.
    """
    body = bytearray()
    for s in p.sections:
        head = struct.pack("<HHI", s.tag & 0xFFFF, s.flags & 0xFFFF, len(s.payload))
        body += head + struct.pack("<I", zlib.crc32(s.payload, zlib.crc32(head))) + s.payload
    n = len(p.sections) if count is None else count
    length = max(0, HEADER_SIZE + len(body) + length_delta)
    head = MAGIC + struct.pack("<BBHIQ", p.major & 0xFF, p.minor & 0xFF, p.flags & 0xFFFF,
                               n & 0xFFFFFFFF, length & 0xFFFFFFFFFFFFFFFF)
    return head + struct.pack("<I", zlib.crc32(head)) + bytes(body)


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b, v = v & 0x7F, v >> 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _varint_span(buf: bytes | bytearray, pos: int) -> int:
    """Length of the LEB128 varint at ``pos`` (up to the end of ``buf``)."""
    n = 0
    while pos + n < len(buf) and n < 10:
        n += 1
        if not buf[pos + n - 1] & 0x80:
            break
    return max(n, 1)


# --------------------------------------------------------------------------- mutations


def _float_offsets(buf: bytes | bytearray) -> np.ndarray:
    """Offsets where 8 bytes read as a plausible f64 (a step, an origin, a frame rate)."""
    found = []
    for o in range(min(8, max(0, len(buf) - 7))):
        n = (len(buf) - o) // 8
        x = np.abs(np.frombuffer(bytes(buf[o:o + 8 * n]), dtype="<f8"))
        ok = np.flatnonzero((x > 1e-9) & (x < 1e9))
        found.append(o + 8 * ok)
    return np.concatenate(found) if found else np.zeros(0, dtype=np.int64)


def mutate_payload(buf: bytes, rng: np.random.Generator, donors: list[bytes]) -> bytes:
    """One random change of a section payload (or of any bytes: ``donors`` are other
    payloads, spliced in)."""
    b = bytearray(buf)
    op = int(rng.integers(11))
    pos = int(rng.integers(len(b))) if b else 0
    if op == 0 and b:  # flip 1..4 bits
        for _ in range(int(rng.integers(1, 5))):
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
    elif op == 1 and b:  # an interesting byte
        b[pos] = _INTERESTING_BYTES[int(rng.integers(len(_INTERESTING_BYTES)))]
    elif op == 2:  # insert bytes
        n = int(rng.integers(1, 9))
        b[pos:pos] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    elif op == 3 and b:  # delete bytes
        del b[pos:pos + int(rng.integers(1, 9))]
    elif op == 4:  # truncate
        del b[int(rng.integers(len(b) + 1)):]
    elif op == 5:  # extend
        b += rng.integers(0, 256, int(rng.integers(1, 17)), dtype=np.uint8).tobytes()
    elif op == 6 and b:  # overwrite the varint at pos with a boundary value
        v = _INTERESTING_INTS[int(rng.integers(len(_INTERESTING_INTS)))]
        v = max(0, v + int(rng.integers(-1, 2)))
        b[pos:pos + _varint_span(b, pos)] = _varint(v)
    elif op == 7 and len(b) >= 8:  # overwrite a float field with a boundary value
        cand = _float_offsets(b)
        pos = int(rng.choice(cand)) if cand.size and rng.random() < 0.8 else min(pos, len(b) - 8)
        f = _INTERESTING_FLOATS[int(rng.integers(len(_INTERESTING_FLOATS)))]
        b[pos:pos + 8] = struct.pack("<d", f)
    elif op == 8 and b:  # duplicate a chunk in place
        n = int(rng.integers(1, min(64, len(b)) + 1))
        b[pos:pos] = b[pos:pos + n]
    elif op == 9 and donors:  # another stream's payload, whole or spliced
        d = donors[int(rng.integers(len(donors)))]
        if rng.random() < 0.5:
            return bytes(d)
        cut_a, cut_b = int(rng.integers(len(b) + 1)), int(rng.integers(len(d) + 1))
        return bytes(b[:cut_a]) + bytes(d[cut_b:])
    elif op == 10 and len(b) >= 4:  # a u32 field at the extremes
        pos = min(pos, len(b) - 4)
        b[pos:pos + 4] = struct.pack("<I", int(rng.choice([0, 1, 0xFFFFFFFF, 1 << 31])))
    return bytes(b)


def _mutate_structure(p: Parsed, rng: np.random.Generator,
                      donors: dict[int, list[bytes]]) -> tuple[Parsed, dict]:
    """One change of a parsed container; returns it and any header overrides."""
    secs = p.sections
    op = int(rng.integers(16))
    extra: dict = {}
    if op <= 6 and secs:  # payloads are where the decoders are: mutate them most
        s = secs[int(rng.integers(len(secs)))]
        s.payload = mutate_payload(s.payload, rng, donors.get(s.tag, []))
    elif op == 7 and secs:  # drop a section
        del secs[int(rng.integers(len(secs)))]
    elif op == 8 and secs:  # repeat a section
        i = int(rng.integers(len(secs)))
        secs.insert(int(rng.integers(len(secs) + 1)), Section(secs[i].tag, secs[i].flags,
                                                            secs[i].payload))
    elif op == 9 and len(secs) >= 2:  # swap two sections
        i, j = rng.choice(len(secs), 2, replace=False)
        secs[i], secs[j] = secs[j], secs[i]
    elif op == 10 and secs:  # retag
        s = secs[int(rng.integers(len(secs)))]
        s.tag = int(rng.choice([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 0x7FFF,
                                0x8000, 0xFFFE, 0xFFFF, int(rng.integers(65536))]))
    elif op == 11 and secs:  # section flags
        s = secs[int(rng.integers(len(secs)))]
        s.flags = int(rng.choice([0, 1, 2, 3, 0x8000, 0xFFFF]))
    elif op == 12:  # an unknown section, optional or required
        tag = int(rng.choice([13, 100, 0x7FFF, 0x8001, 0xFFFE]))
        payload = rng.integers(0, 256, int(rng.integers(0, 32)), dtype=np.uint8).tobytes()
        secs.insert(int(rng.integers(len(secs) + 1)), Section(tag, int(rng.integers(2)),
                                                            payload))
    elif op == 13:  # version and header flags
        which = int(rng.integers(3))
        if which == 0:
            p.major = int(rng.choice([0, 1, 2, 255]))
        elif which == 1:
            p.minor = int(rng.choice([0, 1, 2, 255]))
        else:
            p.flags = int(rng.choice([1, 2, 0x8000, 0xFFFF]))
    elif op == 14:  # a header that disagrees with the body
        if rng.random() < 0.5:
            extra["count"] = len(secs) + int(rng.choice([-2, -1, 1, 2, 65537, 1 << 31]))
        else:
            extra["length_delta"] = int(rng.choice([-13, -12, -1, 1, 12, 1 << 40]))
    elif op == 15 and donors:  # a section from another stream, inserted anywhere
        tag = int(rng.choice(list(donors)))
        payload = donors[tag][int(rng.integers(len(donors[tag])))]
        secs.insert(int(rng.integers(len(secs) + 1)), Section(tag, 1, payload))
    return p, extra


def _mutate_raw(data: bytes, rng: np.random.Generator) -> bytes:
    """One change of the bytes as they are (CRCs not re-sealed)."""
    b = bytearray(data)
    op = int(rng.integers(5))
    pos = int(rng.integers(len(b))) if b else 0
    if op == 0 and b:
        b[pos] ^= 1 << int(rng.integers(8))
    elif op == 1:
        del b[int(rng.integers(len(b) + 1)):]
    elif op == 2:
        b[pos:pos] = bytes([int(rng.integers(256))])
    elif op == 3 and b:
        del b[pos]
    else:
        b += bytes([int(rng.integers(256))])
    return bytes(b)


def _random_bytes(rng: np.random.Generator) -> bytes:
    n = int(rng.choice([0, 1, 5, 6, 7, 8, 25, 26, 27, 38, 64, 300]))
    body = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    mode = int(rng.integers(3))
    if mode == 0:
        return body
    if mode == 1:
        return (MAGIC + body)[: max(n, 6)]
    # a sealed container of random sections
    secs = [Section(int(rng.integers(0, 14)), int(rng.integers(2)),
                    rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8).tobytes())
            for _ in range(int(rng.integers(0, 8)))]
    return seal(Parsed(1, 0, 0, secs))


def mutate(data: bytes, rng: np.random.Generator, donors: dict[int, list[bytes]] | None = None
           ) -> tuple[bytes, str]:
    """Return a damaged copy of ``data`` and the name of the strategy that made it.

    Parameters
    ----------
    data : bytes
        A stream (usually valid).
    rng : numpy Generator
    donors : dict tag -> list of payloads, optional
        Payloads of other streams, for splices.

    Returns
    -------
    case : bytes
    strategy : str
        ``"sealed"`` (structure or payload changed, CRCs recomputed), ``"raw"`` (bytes
        changed as they are) or ``"random"``.
    """
    donors = donors or {}
    r = rng.random()
    if r < 0.04:
        return _random_bytes(rng), "random"
    p = parse_sections(data)
    if r < 0.16 or p is None:
        out = data
        for _ in range(int(rng.integers(1, 3))):
            out = _mutate_raw(out, rng)
        return out, "raw"
    extra: dict = {}
    for _ in range(int(rng.choice([1, 1, 1, 2, 3]))):
        p, e = _mutate_structure(p, rng, donors)
        extra.update(e)
    return seal(p, **extra), "sealed"


__all__ = ["HEADER_SIZE", "MAGIC", "SECTION_HEAD", "Parsed", "Section", "mutate",
           "mutate_payload", "parse_sections", "seal"]
