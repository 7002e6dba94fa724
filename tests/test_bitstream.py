"""Primitive fields and the section container: round trips, and every defect is refused."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from spectramesh.bitstream import (
    FORMAT_VERSION,
    MAGIC,
    ByteReader,
    ByteWriter,
    SectionTag,
    read_container,
    write_container,
    zigzag_decode,
    zigzag_encode,
)
from spectramesh.errors import (
    BadMagicError,
    ChecksumError,
    CorruptStreamError,
    FormatError,
    TrailingBytesError,
    TruncatedStreamError,
    UnsupportedVersionError,
    UsageError,
)

I64_MIN, I64_MAX, U64_MAX = -(1 << 63), (1 << 63) - 1, (1 << 64) - 1


# --------------------------------------------------------------------------- primitives


def test_fixed_fields_round_trip_little_endian():
    w = ByteWriter().u8(0xAB).u16(0xBEEF).u32(0xDEADBEEF).u64(U64_MAX).i32(-5).i64(I64_MIN)
    w.f32(1.5).f64(-2.25)
    data = w.getvalue()
    assert data[1:3] == b"\xef\xbe"  # little-endian
    r = ByteReader(data)
    assert [r.u8(), r.u16(), r.u32(), r.u64(), r.i32(), r.i64()] == [
        0xAB, 0xBEEF, 0xDEADBEEF, U64_MAX, -5, I64_MIN]
    assert (r.f32(), r.f64()) == (1.5, -2.25)
    r.expect_end()


@pytest.mark.parametrize("value", [0, 1, 127, 128, 300, 2**32, 2**63, U64_MAX])
def test_varint_round_trip_and_length(value):
    data = ByteWriter().varint(value).getvalue()
    assert len(data) == max(1, (value.bit_length() + 6) // 7) <= 10
    r = ByteReader(data)
    assert r.varint() == value
    r.expect_end()


@pytest.mark.parametrize("value", [0, 1, -1, 2, -2, 12345, -98765, I64_MIN, I64_MAX])
def test_svarint_round_trip(value):
    assert zigzag_decode(zigzag_encode(value)) == value
    assert ByteReader(ByteWriter().svarint(value).getvalue()).svarint() == value


def test_zigzag_order_is_small_magnitudes_first():
    assert [zigzag_encode(v) for v in (0, -1, 1, -2, 2)] == [0, 1, 2, 3, 4]


def test_writer_refuses_values_that_do_not_fit():
    with pytest.raises(UsageError):
        ByteWriter().u8(256)
    with pytest.raises(UsageError):
        ByteWriter().u16(-1)
    with pytest.raises(UsageError):
        ByteWriter().varint(1 << 64)
    with pytest.raises(UsageError):
        ByteWriter().svarint(1 << 63)
    with pytest.raises(UsageError):
        ByteWriter().array(np.array([-1, 5]), np.uint32)
    with pytest.raises(UsageError):
        ByteWriter().array(np.array([0.5]), np.int32)


@pytest.mark.parametrize(
    "data, error",
    [
        (b"\x80", TruncatedStreamError),  # continues past the end
        (b"\xff" * 10 + b"\x01", CorruptStreamError),  # 11 bytes
        (b"\xff" * 9 + b"\x02", CorruptStreamError),  # 2**64 does not fit
        (b"\x80\x00", CorruptStreamError),  # non-canonical zero
        (b"\x81\x80\x00", CorruptStreamError),  # non-canonical 1
    ],
)
def test_bad_varints(data, error):
    with pytest.raises(error):
        ByteReader(data).varint("n")


def test_varint_limit_and_error_names_field_section_offset():
    data = b"\x00" + ByteWriter().varint(1000).getvalue()
    r = ByteReader(data, section="PARAMS", base_offset=100)
    r.u8()
    with pytest.raises(CorruptStreamError) as exc:
        r.varint("frame count", max_value=999)
    msg = str(exc.value)
    assert "frame count" in msg and "PARAMS" in msg and "101" in msg
    assert exc.value.section == "PARAMS" and exc.value.offset == 101


def test_every_fixed_read_is_bounds_checked():
    for name, size in [("u8", 1), ("u16", 2), ("u32", 4), ("u64", 8), ("f32", 4), ("f64", 8)]:
        with pytest.raises(TruncatedStreamError, match="myfield"):
            getattr(ByteReader(b"\x00" * (size - 1)), name)("myfield")


def test_non_finite_floats_are_corrupt_unless_allowed():
    data = struct.pack("<d", float("nan"))
    with pytest.raises(CorruptStreamError):
        ByteReader(data).f64("x")
    assert np.isnan(ByteReader(data).f64("x", finite=False))


def test_read_array_checks_size_before_allocating():
    w = ByteWriter().array(np.arange(5), np.int32)
    r = ByteReader(w.getvalue())
    with pytest.raises(TruncatedStreamError):
        r.read_array(np.float64, 10**15)  # would be petabytes: refused, not allocated
    got = r.read_array(np.int32, 5)
    assert got.dtype == np.int32 and got.tolist() == [0, 1, 2, 3, 4]
    r.expect_end()


def test_blob_and_expect_end():
    data = ByteWriter().blob(b"hello").u8(1).getvalue()
    r = ByteReader(data, section="X")
    assert bytes(r.blob()) == b"hello"
    with pytest.raises(TrailingBytesError):
        r.expect_end()
    with pytest.raises(TruncatedStreamError):
        ByteReader(b"\x05abc").blob()


# --------------------------------------------------------------------------- container


SECTIONS = [
    (SectionTag.PARAMS, b"\x01\x02\x03"),
    (SectionTag.KEYFRAMES, bytes(range(40))),
    (SectionTag.COEFFICIENTS, b""),
    (SectionTag.INDEX, b"seek"),
]


@pytest.fixture
def stream() -> bytes:
    return write_container(None, SECTIONS)


def test_container_round_trip(stream):
    header, sections = read_container(stream)
    assert header.version == FORMAT_VERSION == (1, 1)
    assert header.flags == 0 and header.section_count == 4
    assert header.stream_length == len(stream)
    assert [(t, bytes(p)) for t, p in sections] == SECTIONS
    assert all(isinstance(t, SectionTag) for t, _ in sections)


def test_container_layout_is_as_documented(stream):
    assert stream[:6] == MAGIC == b"SMSH\r\n"
    assert stream[6:8] == bytes(FORMAT_VERSION)
    flags, count, length, crc = struct.unpack_from("<HIQI", stream, 8)
    assert (flags, count, length) == (0, 4, len(stream))
    assert crc == zlib.crc32(stream[:22])
    tag, sflags, size, scrc = struct.unpack_from("<HHII", stream, 26)
    assert (tag, sflags, size) == (SectionTag.PARAMS, 1, 3)
    assert scrc == zlib.crc32(stream[26:34] + stream[38:41])
    # INDEX is optional by default
    assert struct.unpack_from("<HH", stream, len(stream) - 4 - 12)[1] == 0


def test_encoding_is_deterministic():
    assert write_container(None, SECTIONS) == write_container({"flags": 0}, SECTIONS)


def test_empty_container():
    header, sections = read_container(write_container(None, []))
    assert sections == [] and header.section_count == 0


def test_every_truncated_prefix_raises_truncated(stream):
    for n in range(len(stream)):
        with pytest.raises(TruncatedStreamError):
            read_container(stream[:n])


def test_every_flipped_bit_is_detected(stream):
    for i in range(len(stream)):
        for bit in range(8):
            bad = bytearray(stream)
            bad[i] ^= 1 << bit
            with pytest.raises(FormatError):
                read_container(bytes(bad))


def test_flipped_payload_or_header_bytes_raise_checksum_error(stream):
    payload_starts = [26 + 12, 26 + 12 + 3 + 12]
    for i in [*range(8, 22), *payload_starts, len(stream) - 1]:
        bad = bytearray(stream)
        bad[i] ^= 0x10
        with pytest.raises(ChecksumError):
            read_container(bytes(bad))


def _rehash_header(b: bytearray) -> bytes:
    b[22:26] = struct.pack("<I", zlib.crc32(bytes(b[:22])))
    return bytes(b)


def test_bad_magic(stream):
    with pytest.raises(BadMagicError):
        read_container(b"PK\x03\x04" + stream[4:])
    with pytest.raises(BadMagicError):
        read_container(stream.replace(b"\r\n", b"\n", 1))  # text-mode damage
    with pytest.raises(BadMagicError):
        read_container(b"x")


def test_unknown_major_version(stream):
    for major in (0, 2, 255):
        b = bytearray(stream)
        b[6] = major
        with pytest.raises(UnsupportedVersionError):
            read_container(_rehash_header(b))


def test_newer_minor_version_still_reads(stream):
    b = bytearray(stream)
    b[7] = 7
    header, sections = read_container(_rehash_header(b))
    assert header.version == (1, 7) and len(sections) == 4


def test_reserved_header_flags(stream):
    b = bytearray(stream)
    b[8:10] = struct.pack("<H", 0x0004)
    with pytest.raises(CorruptStreamError):
        read_container(_rehash_header(b))
    b[7] = FORMAT_VERSION[1] + 1  # a newer minor version may have defined the bit: unsupported
    with pytest.raises(UnsupportedVersionError):
        read_container(_rehash_header(b))


def test_writer_refuses_reserved_flags_and_unknown_fields():
    with pytest.raises(UsageError):
        write_container({"flags": 1}, [])
    with pytest.raises(UsageError):
        write_container({"colour": 1}, [])
    with pytest.raises(UsageError):
        write_container(None, [(0, b"")])


def _section(tag: int, flags: int, payload: bytes) -> bytes:
    head = struct.pack("<HHI", tag, flags, len(payload))
    return head + struct.pack("<I", zlib.crc32(head + payload)) + payload


def _container(sections: list[bytes]) -> bytes:
    body = b"".join(sections)
    head = MAGIC + bytes(FORMAT_VERSION) + struct.pack("<HIQ", 0, len(sections), 26 + len(body))
    return head + struct.pack("<I", zlib.crc32(head)) + body


def test_hand_built_stream_matches_writer():
    built = _container([_section(1, 1, b"abc"), _section(10, 0, b"")])
    assert built == write_container(None, [(SectionTag.PARAMS, b"abc"), (SectionTag.INDEX, b"")])


def test_unknown_sections_optional_skipped_required_refused():
    data = _container([_section(1, 1, b"p"), _section(0x7000, 0, b"new"), _section(7, 1, b"")])
    header, sections = read_container(data)
    assert [t for t, _ in sections] == [SectionTag.PARAMS, SectionTag.COEFFICIENTS]
    assert header.skipped_tags == (0x7000,)
    with pytest.raises(UnsupportedVersionError):
        read_container(_container([_section(0x7000, 1, b"new")]))
    with pytest.raises(CorruptStreamError):
        read_container(_container([_section(0, 0, b"")]))
    with pytest.raises(CorruptStreamError):
        read_container(_container([_section(1, 0x8001, b"")]))  # reserved section flag


def test_section_length_past_the_end_is_truncated():
    sec = bytearray(_section(1, 1, b"abcd"))
    sec[4:8] = struct.pack("<I", 1000)
    data = _container([bytes(sec)])
    with pytest.raises(TruncatedStreamError) as exc:
        read_container(data)
    assert exc.value.offset == 26 + 12


def test_trailing_bytes(stream):
    with pytest.raises(TrailingBytesError):
        read_container(stream + b"\x00")
    # a header that declares the right length but sections that stop short
    data = bytearray(_container([_section(1, 1, b"ab")]) + b"zz")
    data[14:22] = struct.pack("<Q", len(data))
    with pytest.raises(TrailingBytesError):
        read_container(_rehash_header(data))


def test_implausible_section_count_is_refused_without_work():
    data = bytearray(_container([]))
    data[10:14] = struct.pack("<I", 10**9)
    with pytest.raises(CorruptStreamError):
        read_container(_rehash_header(data))


def test_random_garbage_after_magic_raises_only_format_errors():
    rng = np.random.default_rng(0)
    for n in (8, 26, 40, 200):
        for _ in range(50):
            data = MAGIC + b"\x01\x00" + rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            with pytest.raises(FormatError):
                read_container(data)


def test_reader_offsets_in_sub_readers():
    data = b"\x00\x00" + ByteWriter().u32(7).getvalue()
    r = ByteReader(data, section="A", base_offset=10)
    r.raw(2)
    sub = r.sub(4, section="B")
    assert sub.offset == 12 and sub.u32() == 7
    with pytest.raises(TruncatedStreamError) as exc:
        sub.u8("tail")
    assert exc.value.offset == 16 and exc.value.section == "B"
