"""Malformed streams, in the style of meshoptimizer's and zstd's decoder tests: every
truncated prefix, an extra byte, each header field and bit damaged, reserved bits,
unknown versions, lengths and counts that the bytes cannot hold. Each must raise the
specific FormatError subclass that docs/format.md names, with a message that says where,
quickly and without allocating what the counts claim."""

from __future__ import annotations

import struct
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest

import spectramesh
from spectramesh.bitstream import FORMAT_VERSION, SectionTag
from spectramesh.codec import stream_info
from spectramesh.codec.params import (
    MAX_FRAMES,
    MAX_VERTICES,
    DecoderFlags,
    KeyframeMethod,
    MassKind,
    StreamParams,
    check_stream_budget,
    read_params,
    write_params,
)
from spectramesh.errors import (
    BadMagicError,
    ChecksumError,
    CorruptStreamError,
    FormatError,
    TrailingBytesError,
    TruncatedStreamError,
    UnsupportedVersionError,
)
from spectramesh.fuzz.driver import Section, parse_sections, seal
from spectramesh.samples import synthetic

NEWER = FORMAT_VERSION[1] + 1  #: a minor version newer than this decoder's

DECODER_CHANGE = ("needs the decoder.py change reported in docs/robustness.md "
                  "(check_stream_budget called after read_params)")


@pytest.fixture(scope="module")
def stream() -> bytes:
    """A small valid stream: 42 vertices, 4 frames, one cluster, a METADATA section."""
    V, F = synthetic.icosphere(1)
    return spectramesh.encode(synthetic.bend_animation(V, F, frames=4), clusters=1,
                              bases=12, workers=1)


@pytest.fixture(scope="module")
def rich_stream() -> bytes:
    """Two clusters, an unreferenced vertex (ISOLATED), times and a name (METADATA)."""
    from spectramesh.animation import Animation

    V, F = synthetic.icosphere(1)
    V = np.vstack([V, [[2.0, 0.0, 0.0]]])
    a = synthetic.bend_animation(V, F, frames=6, seed=2)
    a = Animation(a.vertices, a.faces, times=np.arange(6) / 24.0, name="rich")
    return spectramesh.encode(a, clusters=2, bases=12, workers=1)


def decode_error(data: bytes) -> FormatError:
    """Decode ``data``; return the FormatError (anything else fails the test)."""
    with pytest.raises(FormatError) as info:
        spectramesh.decode(data, workers=1)
    return info.value


def expect(data: bytes, cls: type[FormatError]) -> FormatError:
    exc = decode_error(data)
    assert type(exc) is cls, f"{type(exc).__name__} instead of {cls.__name__}: {exc}"
    assert exc.section is not None and "section" in str(exc), exc
    return exc


def with_section(data: bytes, tag: int, payload: bytes, index: int = 0) -> bytes:
    """``data`` with the ``index``-th section of ``tag`` given ``payload``, re-sealed."""
    p = parse_sections(data)
    secs = [s for s in p.sections if s.tag == tag]
    secs[index].payload = payload
    return seal(p)


def payload_of(data: bytes, tag: int, index: int = 0) -> bytes:
    return [s.payload for s in parse_sections(data).sections if s.tag == tag][index]


def reheader(data: bytes, **fields) -> bytes:
    """``data`` with header fields replaced (major, minor, flags, count, length) and the
    header CRC recomputed."""
    import zlib

    major, minor, flags, count, length = struct.unpack_from("<BBHIQ", data, 6)
    vals = dict(major=major, minor=minor, flags=flags, count=count, length=length)
    vals.update(fields)
    head = data[:6] + struct.pack("<BBHIQ", vals["major"], vals["minor"], vals["flags"],
                                  vals["count"], vals["length"])
    return head + struct.pack("<I", zlib.crc32(head)) + data[26:]


# --------------------------------------------------------------------------- container


def test_the_fixture_decodes(stream, rich_stream):
    for s in (stream, rich_stream):
        assert np.isfinite(spectramesh.decode(s, workers=1).vertices).all()


def test_every_truncated_prefix_is_truncated_stream_error(stream):
    for n in range(len(stream)):
        exc = expect(stream[:n], TruncatedStreamError)
        assert exc.offset is not None and exc.offset <= n


@pytest.mark.parametrize("extra", [b"\0", b"\xff", b"SMSH\r\n"])
def test_bytes_after_the_end_are_trailing_bytes_error(stream, extra):
    exc = expect(stream + extra, TrailingBytesError)
    assert exc.offset == len(stream)


def test_every_header_bit_flipped(stream):
    """Bytes 0-5: the magic; 6: the major version; 7 and 8-25: covered by the CRC."""
    for pos in range(26):
        for bit in range(8):
            bad = bytearray(stream)
            bad[pos] ^= 1 << bit
            cls = (BadMagicError if pos < 6 else UnsupportedVersionError if pos == 6
                   else ChecksumError)
            expect(bytes(bad), cls)


def test_text_mode_line_ends_show_as_bad_magic(stream):
    expect(stream.replace(b"\r\n", b"\n", 1), BadMagicError)
    expect(stream[:4] + b"\r\r\n" + stream[6:], BadMagicError)


@pytest.mark.parametrize("major", [0, 2, 255])
def test_unknown_major_version(stream, major):
    exc = expect(reheader(stream, major=major), UnsupportedVersionError)
    assert f"{major}." in str(exc)


def test_newer_minor_version_still_decodes(stream):
    out = spectramesh.decode(reheader(stream, minor=NEWER), workers=1)
    assert np.isfinite(out.vertices).all()


@pytest.mark.parametrize("bit", range(16))
def test_reserved_header_flags(stream, bit):
    expect(reheader(stream, flags=1 << bit), CorruptStreamError)
    # A newer minor version may define the bit: unsupported, not corrupt.
    expect(reheader(stream, flags=1 << bit, minor=NEWER), UnsupportedVersionError)


@pytest.mark.parametrize("bit", range(1, 16))
def test_reserved_section_flags(stream, bit):
    p = parse_sections(stream)
    p.sections[2].flags |= 1 << bit
    expect(seal(p), CorruptStreamError)
    p.minor = NEWER
    expect(seal(p), UnsupportedVersionError)


def test_section_count_and_stream_length_disagree(stream):
    n = len(parse_sections(stream).sections)
    expect(reheader(stream, count=65537), CorruptStreamError)
    expect(reheader(stream, count=2**32 - 1), CorruptStreamError)
    expect(reheader(stream, count=n + 1), TruncatedStreamError)  # a 12-byte head missing
    expect(reheader(stream, count=n - 1), TrailingBytesError)
    expect(reheader(stream, length=len(stream) + 1), TruncatedStreamError)
    expect(reheader(stream, length=len(stream) - 1), TrailingBytesError)
    expect(reheader(stream, length=2**64 - 1), TruncatedStreamError)
    expect(reheader(stream, length=25), CorruptStreamError)


def test_section_length_past_the_end(stream):
    """The length is checked against the bytes left before the CRC is computed."""
    bad = bytearray(stream)
    for value in (len(stream), 2**31, 2**32 - 1):
        struct.pack_into("<I", bad, 26 + 4, value)  # the first section's length
        exc = expect(bytes(bad), TruncatedStreamError)
        assert exc.offset == 26 + 12


def test_section_crc_mismatch_names_the_section(stream):
    bad = bytearray(stream)
    bad[26 + 12] ^= 0x10  # first byte of the PARAMS payload
    exc = expect(bytes(bad), ChecksumError)
    assert exc.section.startswith("PARAMS") and exc.offset == 26


def test_tag_zero_and_unknown_tags(stream):
    p = parse_sections(stream)
    p.sections.insert(1, Section(0, 0, b""))
    expect(seal(p), CorruptStreamError)
    for tag in (max(t for t in SectionTag if t != SectionTag.EXTENSION) + 1, 0x7FFF, 0x8000,
                0xFFFE):
        p = parse_sections(stream)
        p.sections.insert(1, Section(tag, 1, b"x"))  # REQUIRED: must be refused
        expect(seal(p), UnsupportedVersionError)
        p.sections[1].flags = 0  # optional: skipped
        assert np.isfinite(spectramesh.decode(seal(p), workers=1).vertices).all()


@pytest.mark.parametrize("tag", [SectionTag.PARAMS, SectionTag.CONNECTIVITY,
                                 SectionTag.KEYFRAMES, SectionTag.MOTION,
                                 SectionTag.CLUSTERS, SectionTag.COEFFICIENTS])
def test_required_section_missing_or_repeated(stream, tag):
    p = parse_sections(stream)
    p.sections = [s for s in p.sections if s.tag != tag]
    expect(seal(p), CorruptStreamError)
    p = parse_sections(stream)
    i = next(i for i, s in enumerate(p.sections) if s.tag == tag)
    p.sections.insert(i, Section(tag, p.sections[i].flags, p.sections[i].payload))
    expect(seal(p), CorruptStreamError)


def test_isolated_section_repeated(rich_stream):
    p = parse_sections(rich_stream)
    i = next(i for i, s in enumerate(p.sections) if s.tag == SectionTag.ISOLATED)
    p.sections.insert(i, p.sections[i])
    expect(seal(p), CorruptStreamError)


# --------------------------------------------------------------------------- payloads


def _payload_cuts(n: int, most: int = 24) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, min(n, most)).astype(int).tolist()))


def test_every_payload_truncated_and_resealed(rich_stream):
    """With the CRCs recomputed the damage reaches the payload decoders: a cut payload
    is refused by the decoder of that section, never silently accepted."""
    p = parse_sections(rich_stream)
    for i, sec in enumerate(p.sections):
        for cut in _payload_cuts(len(sec.payload)):
            q = parse_sections(rich_stream)
            q.sections[i].payload = sec.payload[:cut]
            exc = decode_error(seal(q))
            assert isinstance(exc, TruncatedStreamError | CorruptStreamError), (
                SectionTag(sec.tag).name, cut, exc)


def test_every_payload_with_one_extra_byte(rich_stream):
    p = parse_sections(rich_stream)
    for i, sec in enumerate(p.sections):
        q = parse_sections(rich_stream)
        q.sections[i].payload = sec.payload + b"\0"
        exc = decode_error(seal(q))
        # An extra byte is trailing, or, where the last field is a self-delimiting
        # sequence that a zero byte cannot extend silently, corrupt.
        assert isinstance(exc, TrailingBytesError | CorruptStreamError), (
            SectionTag(sec.tag).name, exc)
    for tag in (SectionTag.PARAMS, SectionTag.MOTION, SectionTag.CLUSTERS,
                SectionTag.METADATA, SectionTag.ISOLATED, SectionTag.COEFFICIENTS):
        expect(with_section(rich_stream, tag, payload_of(rich_stream, tag) + b"\0"),
               TrailingBytesError)


def test_every_error_message_says_where(rich_stream):
    rng = np.random.default_rng(5)
    p = parse_sections(rich_stream)
    for _ in range(120):
        q = parse_sections(rich_stream)
        sec = q.sections[int(rng.integers(len(p.sections)))]
        b = bytearray(sec.payload)
        b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
        sec.payload = bytes(b)
        try:
            spectramesh.decode(seal(q), workers=1)
        except FormatError as exc:
            assert exc.section is not None, exc


# --------------------------------------------------------------------------- PARAMS


def _params(stream: bytes | None = None, **kw) -> bytes:
    """A PARAMS payload: the one of ``stream`` (or a default) with fields replaced."""
    if stream is not None:
        base = dict(read_params(payload_of(stream, SectionTag.PARAMS)).__dict__)
    else:
        base = dict(n_frames=4, n_vertices=42, n_faces=80, fps=30.0,
                    keyframe=KeyframeMethod.MEDOID,
                    decoder=DecoderFlags.DEFORMATION_TRANSFER | DecoderFlags.REIMPOSE,
                    mass=MassKind.VORONOI)
    base.update(kw)
    return write_params(StreamParams(**base))


@pytest.mark.parametrize("field", ["n_vertices", "n_frames", "n_faces"])
def test_count_of_a_billion_fails_fast_at_params(stream, field):
    t0 = time.perf_counter()
    tracemalloc.start()
    try:
        exc = expect(with_section(stream, SectionTag.PARAMS, _params(stream, **{field: 10**9})),
                     CorruptStreamError)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert exc.section == "PARAMS" and "exceeds the limit" in str(exc)
    assert time.perf_counter() - t0 < 1.0 and peak < 16 << 20


@pytest.mark.parametrize("field,value", [("n_vertices", MAX_VERTICES), ("n_faces", 1 << 27),
                                         ("n_vertices", 100_000)])
def test_count_within_the_static_limits_fails_before_allocating(stream, field, value):
    """A vertex or face count the limits allow but the stream's bytes do not justify."""
    bad = with_section(stream, SectionTag.PARAMS, _params(stream, **{field: value}))
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        decode_error(bad)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 2.0 and peak < 64 << 20, peak


def test_frame_count_the_motion_cannot_hold_fails_before_allocating(stream):
    """PARAMS claims 2**24 - 1 frames of 3 vertices (within every static limit): the
    labels of CLUSTERS would be 2**24 values (128 MiB) from a constant band of a few
    bytes, but MOTION, six bytes a frame at least, holds 4."""
    bad = with_section(stream, SectionTag.PARAMS, _params(stream, n_frames=MAX_FRAMES - 1,
                                                          n_vertices=3))
    tracemalloc.start()
    try:
        exc = decode_error(bad)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, peak
    assert exc.section == "MOTION"


def test_params_field_values(stream):
    expect(with_section(stream, SectionTag.PARAMS, _params(stream, fps=-1.0)),
           CorruptStreamError)
    for fps in (float("nan"), float("inf")):
        expect(with_section(stream, SectionTag.PARAMS, _params(stream, fps=fps)),
               CorruptStreamError)
    good = bytearray(_params(stream))
    # the three u8 fields (key-frame method, decoder flags, mass) precede the f64[3] origin
    for pos, value in ((-27, 2), (-27, 255), (-26, 8), (-26, 0x80), (-25, 3)):
        b = bytearray(good)
        b[pos] = value
        exc = expect(with_section(stream, SectionTag.PARAMS, bytes(b)), CorruptStreamError)
        assert exc.section == "PARAMS"
    for n_vertices, n_frames in ((2, 4), (42, 0)):
        expect(with_section(stream, SectionTag.PARAMS,
                            _params(stream, n_vertices=n_vertices, n_frames=n_frames)),
               CorruptStreamError)
    # a non-canonical varint (42 written in two bytes)
    b = bytes([4, 42 | 0x80, 0]) + good[2:]
    expect(with_section(stream, SectionTag.PARAMS, b), CorruptStreamError)


def test_check_stream_budget_rules():
    p = read_params(_params(n_frames=100, n_vertices=1000, n_faces=2000))
    sizes = {"MOTION": 9 + 6 * 100, "CONNECTIVITY": 100, "KEYFRAMES": 1000}
    check_stream_budget(p, sizes, 5000)
    with pytest.raises(TruncatedStreamError, match="bytes of motion"):
        check_stream_budget(p, dict(sizes, MOTION=9 + 6 * 99), 5000)
    with pytest.raises(CorruptStreamError, match="vertex-frames per byte"):
        check_stream_budget(p, sizes, 1)
    with pytest.raises(CorruptStreamError, match="per byte"):
        check_stream_budget(p, dict(sizes, CONNECTIVITY=1, KEYFRAMES=1), 5000)


def test_valid_streams_satisfy_the_budget(stream, rich_stream):
    from spectramesh.codec.decoder import ParsedStream

    for s in (stream, rich_stream):
        ps = ParsedStream(s)
        check_stream_budget(ps.params, ps.section_sizes(), len(s))


# --------------------------------------------------------------------------- CLUSTERS


def test_cluster_count_the_bytes_cannot_hold(stream):
    """4096 clusters declared over 4 frames: refused by the count limit (J <= frames)."""
    from spectramesh.coding.entropy import encode_bands

    body = bytes([0x80, 0x20]) + encode_bands([np.zeros(4, np.int64)])
    exc = expect(with_section(stream, SectionTag.CLUSTERS, body), CorruptStreamError)
    assert exc.section == "CLUSTERS"


def test_many_clusters_over_many_frames_fail_fast():
    """4096 clusters over 2**18 frames from a CLUSTERS payload of a few bytes: refused by
    the 13-bytes-per-cluster rule before the per-cluster loop runs."""
    from spectramesh.codec.params import read_clusters
    from spectramesh.coding.entropy import encode_bands

    F = 1 << 18
    labels = np.arange(F, dtype=np.int64) % 4096
    body = bytes([0x80, 0x20]) + encode_bands([labels]) + bytes(64)
    t0 = time.perf_counter()
    with pytest.raises(TruncatedStreamError, match="4096 clusters"):
        read_clusters(body, F, 100)
    assert time.perf_counter() - t0 < 2.0


def test_cluster_fields(rich_stream):
    payload = payload_of(rich_stream, SectionTag.CLUSTERS)
    from spectramesh.bitstream import ByteReader
    from spectramesh.codec.params import read_clusters
    from spectramesh.coding.entropy import read_bands

    r = ByteReader(payload)
    J = r.varint()
    read_bands(r, [6])
    entry = r.pos  # the first cluster's entry: key + 1, k_req, k, nb, widths, steps
    fc = bool(read_params(payload_of(rich_stream, SectionTag.PARAMS)).decoder
              & DecoderFlags.FRAME_CHOICE)
    labels, clusters = read_clusters(payload, 6, 43, frame_choice=fc)
    assert J == 2 and len(clusters) == 2
    for pos, value in ((entry, 0x7F), (entry + 1, 0), (entry + 2, 0), (entry + 3, 0)):
        b = bytearray(payload)
        b[pos] = value
        expect(with_section(rich_stream, SectionTag.CLUSTERS, bytes(b)),
               CorruptStreamError)
    nb = clusters[0].steps.size
    steps_at = entry + 4 + nb  # one-byte widths here
    for step in (0.0, -1.0, float("nan"), float("inf")):
        b = bytearray(payload)
        struct.pack_into("<d", b, steps_at, step)
        exc = expect(with_section(rich_stream, SectionTag.CLUSTERS, bytes(b)),
                     CorruptStreamError)
        assert "steps" in str(exc)


# --------------------------------------------------------------------------- MOTION, ISOLATED


def test_motion_fields(stream):
    motion = payload_of(stream, SectionTag.MOTION)
    for rot_bits in (0, 3, 25, 255):
        expect(with_section(stream, SectionTag.MOTION, bytes([rot_bits]) + motion[1:]),
               CorruptStreamError)
    for step in (0.0, -1.0, float("nan"), float("inf"), 1e305):
        b = bytearray(motion)
        struct.pack_into("<d", b, 1, step)
        exc = expect(with_section(stream, SectionTag.MOTION, bytes(b)), CorruptStreamError)
        assert "trans_step" in str(exc)
    expect(with_section(stream, SectionTag.MOTION, motion[:20]), TruncatedStreamError)


def test_isolated_fields(rich_stream):
    iso = payload_of(rich_stream, SectionTag.ISOLATED)
    assert iso[0] == 1  # one unreferenced vertex
    for count in (bytes([2]), bytes([0x80, 0x80, 0x80, 0x80, 0x01])):
        expect(with_section(rich_stream, SectionTag.ISOLATED, count + iso[1:]),
               CorruptStreamError)
    for step in (0.0, -1.0, float("nan"), 1e308):
        b = bytearray(iso)
        struct.pack_into("<d", b, 1, step)
        exc = expect(with_section(rich_stream, SectionTag.ISOLATED, bytes(b)),
                     CorruptStreamError)
        assert exc.section == "ISOLATED"


def test_isolated_section_must_list_exactly_the_unused_vertices(rich_stream):
    p = parse_sections(rich_stream)
    p.sections = [s for s in p.sections if s.tag != SectionTag.ISOLATED]
    expect(seal(p), CorruptStreamError)


def test_isolated_count_over_the_value_limit_is_corrupt_not_usage_error():
    """stream_info parses ISOLATED outside the decoder's guard: the entropy coder's
    limit on the values of one call must come out as a FormatError."""
    from spectramesh.codec.isolated import read_isolated

    body = bytes([0x80, 0x80, 0x80, 0x20]) + struct.pack("<d", 1.0) + bytes(16)
    with pytest.raises(CorruptStreamError, match="limit"):
        read_isolated(body, 1 << 20, 1 << 26)


# --------------------------------------------------------------------------- other entry points


def test_stream_info_raises_only_format_errors(rich_stream):
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = parse_sections(rich_stream)
        sec = q.sections[int(rng.integers(len(q.sections)))]
        b = bytearray(sec.payload)
        if b:
            b[int(rng.integers(len(b)))] = int(rng.integers(256))
        sec.payload = bytes(b)
        try:
            stream_info(seal(q))
        except FormatError:
            pass


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "spectramesh.cli", *args],
                          capture_output=True, text=True, timeout=120)


def test_cli_corrupt_and_truncated_streams_exit_4(tmp_path, stream):
    cases = {"truncated": stream[: len(stream) // 2], "flipped": bytearray(stream),
             "resealed": with_section(stream, SectionTag.MOTION, b"\x10" + bytes(8))}
    cases["flipped"][len(stream) // 2] ^= 4
    for name, data in cases.items():
        src = tmp_path / f"{name}.smsh"
        src.write_bytes(bytes(data))
        out = tmp_path / f"{name}.npz"
        proc = run_cli("decode", str(src), "-o", str(out))
        assert proc.returncode == 4, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert "section" in lines[0] and "offset" in lines[0]
        assert not out.exists()


# --------------------------------------------------------------------------- float fields


KEYFRAME_GRID = ("KEYFRAMES: an extreme grid origin or step decodes to NaN (overflow "
                 "warnings, then a CorruptStreamError): needs the keyframes.py change "
                 "reported in docs/robustness.md")
UNLOCATED = ("decoder.py guard: errors of the decoding steps say no section or offset; "
             "needs the decoder.py change reported in docs/robustness.md")


def _float_field_cases(data: bytes, keyframes: bool = False):
    """Every section with every 8 bytes that read as a plausible float (a step, an origin,
    a frame rate, a time) replaced by an extreme value, CRCs re-sealed. KEYFRAMES only
    when ``keyframes``, else every other section."""
    from spectramesh.fuzz.mutators import _float_offsets

    p = parse_sections(data)
    for i, sec in enumerate(p.sections):
        if (sec.tag == SectionTag.KEYFRAMES) != keyframes:
            continue
        for off in _float_offsets(sec.payload).tolist():
            for value in (1e308, -1e308, 5e-324, 1e-300):
                q = parse_sections(data)
                b = bytearray(sec.payload)
                struct.pack_into("<d", b, off, value)
                q.sections[i].payload = bytes(b)
                yield SectionTag(sec.tag).name, off, value, seal(q)


@pytest.mark.parametrize("keyframes", [
    False, True])
def test_extreme_float_fields_never_escape_as_other_errors(rich_stream, keyframes):
    """Huge or tiny steps and origins: refused with a FormatError or decoded to finite
    values, never NaN, never an InputError from the Animation constructor."""
    import warnings

    for name, off, value, data in _float_field_cases(rich_stream, keyframes):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow warning may reach the user
            try:
                out = spectramesh.decode(data, workers=1)
            except FormatError:
                continue
            except Exception as exc:  # noqa: BLE001 - reported with the field
                pytest.fail(f"{name} offset {off} = {value}: {type(exc).__name__}: {exc}")
        assert np.isfinite(out.vertices).all(), (name, off, value)


@pytest.mark.parametrize("keyframes", [False, True])
def test_extreme_float_fields_errors_say_where(rich_stream, keyframes):
    for name, off, value, data in _float_field_cases(rich_stream, keyframes):
        try:
            spectramesh.decode(data, workers=1)
        except FormatError as exc:
            assert exc.section is not None, (name, off, value, str(exc))
        except Exception:  # noqa: BLE001 - the test above reports these
            pass


# --------------------------------------------------------------------------- KEYFRAMES


def _keyframe_count_at(payload: bytes) -> int:
    """Offset of the key-frame count: after the quantisation bits (and the method byte
    that comes first in the current layout, a value above the 4..24 of the bits)."""
    return 1 if 4 <= payload[0] <= 24 else 2


def test_keyframe_count_the_bytes_cannot_hold_fails_before_allocating(stream):
    payload = payload_of(stream, SectionTag.KEYFRAMES)
    at = _keyframe_count_at(payload)
    assert payload[at] == 1  # one key-frame
    bad = payload[:at] + bytes([0xFF, 0xFF, 0x03]) + payload[at + 1:]  # 65535
    tracemalloc.start()
    try:
        decode_error(with_section(stream, SectionTag.KEYFRAMES, bad))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, peak
