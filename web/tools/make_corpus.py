"""Write the conformance corpus of the web package (``web/build/corpus/``, gitignored):
the streams, what the Python decoder makes of each, and a ``manifest.json`` that
``web/test/*.test.js`` (``node --test``) reads.

Valid streams (``kind: "valid"``): the golden recipes of ``tests/golden/cases.py`` encoded
with today's encoder, the frozen fixtures ``tests/fixtures/*.smsh``, and two streams with
an ISOLATED section, frame times and a name JSON has to escape (``test_native``'s
"extras"). For each: ``<case>.smsh``, the Python decoder's positions ``<case>.f64``
(little-endian float64, frames x vertices x 3) and faces ``<case>.faces`` (little-endian
int32, 3 per triangle), with fps, name, times, the cluster of every frame and a
random-access selection in the manifest.

Malformed streams (``kind: "malformed"``): the damage of ``tests/test_malformed.py``
(every truncated prefix, trailing bytes, every header bit, reserved flags, versions,
counts and lengths, sections missing, repeated, cut and extended behind valid CRCs,
PARAMS, CLUSTERS, MOTION, ISOLATED and KEYFRAMES fields, extreme floats), of
``tests/test_native_frames.py`` (what the frame decode reads, damaged behind valid CRCs)
and the files of ``tests/fuzz/{crashes,corpus}``: each with the class name of the
Python decoder's error (``spectramesh.decode``) and its message. A damaged stream the
Python decoder accepts is a valid case (``damaged: true``, named ``ok_<group>_<n>``;
counted in the manifest's ``accepted``): the package must decode it to the same positions.

Limit cases (``kind: "limit"``): a valid stream with decoder limits the JavaScript
``limits`` option expresses, refused by Python with DecodeLimitError.

Run with the venv's python and ``PYTHONPATH=src`` (``make web-test`` does).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import sys
import time
import warnings
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tests" / "golden")]

import cases as golden  # noqa: E402  tests/golden/cases.py

import test_malformed as tm  # noqa: E402  its helpers (reheader, with_section, ...)
from spectramesh import Animation, codec  # noqa: E402
from spectramesh.bitstream import SectionTag, read_container, write_container  # noqa: E402
from spectramesh.errors import SpectrameshError  # noqa: E402
from spectramesh.fuzz.driver import Section, parse_sections, seal  # noqa: E402
from spectramesh.samples import synthetic  # noqa: E402

OUT = ROOT / "web" / "build" / "corpus"


# --------------------------------------------------------------------------- python side


def python_decode(data: bytes, **kw):
    """The Python decoder's animation, or its error (class name, message)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return codec.decode(data, workers=1, engine="python", **kw)
        except SpectrameshError as exc:
            return type(exc).__name__, str(exc)


def cluster_labels(data: bytes) -> list[int]:
    """The cluster of every frame (of the inner stream for a ghost stream)."""
    from spectramesh.codec.decoder import ParsedStream
    from spectramesh.codec.ghost.decoder import GhostDecoder
    from spectramesh.codec.ghost.format import is_ghost_stream

    s = GhostDecoder(data).inner if is_ghost_stream(data) else ParsedStream(data)
    return [int(x) for x in np.asarray(s.labels)]


# --------------------------------------------------------------------------- valid streams


def _extras() -> Animation:
    """test_native's ``_with_extras(_frozen())``: two vertices on no triangle (ISOLATED),
    frame times and a name JSON has to escape."""
    V, F = synthetic.bumpy_sphere(2, seed=3)
    anim = synthetic.bend_animation(V, F, frames=10, seed=3)
    X = anim.vertices
    extra = X[:, :2] + np.array([0.5, -0.25, 1.0])
    times = 0.04 * np.arange(X.shape[0]) + 0.001 * np.arange(X.shape[0]) ** 2
    return Animation(np.concatenate([X, extra], axis=1), anim.faces, times=times,
                     name='bënd "☃"\t\U0001f600 \x7f')


def valid_streams(quick: bool) -> list[tuple[str, str, bytes, list[int] | None]]:
    """(name, source, stream, random-access selection) of every valid case."""
    out = []
    for p in golden.fixture_paths():
        out.append((f"fixture_{p.stem}", f"tests/fixtures/{p.name}", p.read_bytes(),
                    list(golden.FIXTURE_FRAMES)))
    for case in golden.CASES:
        if quick and case.anim == "refined" and case.name != "ghost_vertex":
            continue
        data = golden._encode(golden.animation(case.anim), case, 1)
        out.append((f"golden_{case.name}", f"tests/golden/cases.py {case.name}", data,
                    list(case.frames) if case.frames else None))
    extras = _extras()
    for name, opts in (("extras_predictive", {"clusters": 2, "bases": 30}),
                       ("extras_vertex_pca", {"tool": "vertex"})):
        out.append((name, f"test_native extras {opts}", codec.encode(extras, workers=1, **opts),
                    None))
    return out


def write_valid(name: str, source: str, data: bytes, sel: list[int] | None) -> dict:
    anim = python_decode(data)
    if isinstance(anim, tuple):
        raise SystemExit(f"{name}: the Python decoder refuses a valid stream: {anim}")
    X = np.ascontiguousarray(anim.vertices, dtype="<f8")
    (OUT / f"{name}.smsh").write_bytes(data)
    (OUT / f"{name}.f64").write_bytes(X.tobytes())
    (OUT / f"{name}.faces").write_bytes(np.ascontiguousarray(anim.faces, dtype="<i4").tobytes())
    F = X.shape[0]
    if sel is None:
        sel = sorted({F - 1, 0, F // 2, F // 3}, reverse=True) + [F // 2]
    info = codec.stream_info(data)
    return {
        "kind": "valid", "name": name, "source": source, "smsh": f"{name}.smsh",
        "f64": f"{name}.f64", "faces": f"{name}.faces", "bytes": len(data),
        "frames": int(F), "vertices": int(X.shape[1]), "face_count": int(anim.faces.shape[0]),
        "fps": None if anim.fps is None else float(anim.fps), "clip_name": anim.name,
        "times": None if anim.times is None else [float(t) for t in anim.times],
        "labels": cluster_labels(data), "clusters": len(info["clusters"]),
        "ghost": "ghost" in info, "random_access": [int(f) for f in sel],
    }


# --------------------------------------------------------------------------- malformed


def _small() -> bytes:
    """test_malformed's ``stream``: 42 vertices, 4 frames, one cluster."""
    V, F = synthetic.icosphere(1)
    return codec.encode(synthetic.bend_animation(V, F, frames=4), clusters=1, bases=12,
                        workers=1)


def _rich() -> bytes:
    """test_malformed's ``rich_stream``: two clusters, ISOLATED, times and a name."""
    V, F = synthetic.icosphere(1)
    V = np.vstack([V, [[2.0, 0.0, 0.0]]])
    a = synthetic.bend_animation(V, F, frames=6, seed=2)
    a = Animation(a.vertices, a.faces, times=np.arange(6) / 24.0, name="rich")
    return codec.encode(a, clusters=2, bases=12, workers=1)


def _resealed(data: bytes, tag: SectionTag, payload: bytes) -> bytes:
    """``data`` with the payload of ``tag`` replaced, the container rebuilt (CRCs right)."""
    _, sections = read_container(data)
    return write_container(None, [(t, payload if t == tag else bytes(mv)) for t, mv in sections])


def _flipped(data: bytes, tag: SectionTag, i: int, bit: int) -> bytes:
    """Bit ``bit`` of byte ``i`` of the payload of ``tag`` flipped, its CRC re-sealed."""
    header, sections = read_container(data)
    for (t, mv), off in zip(sections, header.offsets, strict=True):
        if t == tag:
            bad = bytearray(data)
            bad[off + i] ^= 1 << bit
            head = bytes(bad[off - 12:off - 4])
            crc = zlib.crc32(bytes(bad[off:off + len(mv)]), zlib.crc32(head))
            bad[off - 4:off] = crc.to_bytes(4, "little")
            return bytes(bad)
    raise KeyError(tag)


def malformed_streams(small: bytes, rich: bytes, frame_streams: dict[str, bytes]):
    """(group, stream) of every damaged stream."""
    s, r = small, rich
    for n in range(len(s)):
        yield "prefix", s[:n]
    for n in range(0, len(r), 7):
        yield "prefix_rich", r[:n]
    for extra in (b"\0", b"\xff", b"SMSH\r\n"):
        yield "trailing", s + extra
    for pos in range(26):
        for bit in range(8):
            bad = bytearray(s)
            bad[pos] ^= 1 << bit
            yield "header_bit", bytes(bad)
    yield "line_ends", s.replace(b"\r\n", b"\n", 1)
    yield "line_ends", s[:4] + b"\r\r\n" + s[6:]
    for major in (0, 2, 255):
        yield "major", tm.reheader(s, major=major)
    for bit in range(16):
        yield "header_flags", tm.reheader(s, flags=1 << bit)
        yield "header_flags_newer", tm.reheader(s, flags=1 << bit, minor=tm.NEWER)
    for bit in range(1, 16):
        p = parse_sections(s)
        p.sections[2].flags |= 1 << bit
        yield "section_flags", seal(p)
        p.minor = tm.NEWER
        yield "section_flags_newer", seal(p)
    n = len(parse_sections(s).sections)
    for fields in ({"count": 65537}, {"count": 2**32 - 1}, {"count": n + 1}, {"count": n - 1},
                   {"length": len(s) + 1}, {"length": len(s) - 1}, {"length": 2**64 - 1},
                   {"length": 25}):
        yield "count_length", tm.reheader(s, **fields)
    for value in (len(s), 2**31, 2**32 - 1):
        bad = bytearray(s)
        struct.pack_into("<I", bad, 26 + 4, value)
        yield "section_length", bytes(bad)
    bad = bytearray(s)
    bad[26 + 12] ^= 0x10
    yield "section_crc", bytes(bad)
    p = parse_sections(s)
    p.sections.insert(1, Section(0, 0, b""))
    yield "tag_zero", seal(p)
    for tag in (max(t for t in SectionTag if t != SectionTag.EXTENSION) + 1, 0x7FFF, 0x8000,
                0xFFFE):
        p = parse_sections(s)
        p.sections.insert(1, Section(tag, 1, b"x"))
        yield "unknown_required_tag", seal(p)
    for tag in (SectionTag.PARAMS, SectionTag.CONNECTIVITY, SectionTag.KEYFRAMES,
                SectionTag.MOTION, SectionTag.CLUSTERS, SectionTag.COEFFICIENTS):
        p = parse_sections(s)
        p.sections = [x for x in p.sections if x.tag != tag]
        yield "section_missing", seal(p)
        p = parse_sections(s)
        i = next(i for i, x in enumerate(p.sections) if x.tag == tag)
        p.sections.insert(i, Section(tag, p.sections[i].flags, p.sections[i].payload))
        yield "section_repeated", seal(p)
    p = parse_sections(r)
    i = next(i for i, x in enumerate(p.sections) if x.tag == SectionTag.ISOLATED)
    p.sections.insert(i, p.sections[i])
    yield "isolated_repeated", seal(p)
    p = parse_sections(r)
    for i, sec in enumerate(p.sections):
        for cut in tm._payload_cuts(len(sec.payload)):
            q = parse_sections(r)
            q.sections[i].payload = sec.payload[:cut]
            yield "payload_cut", seal(q)
        q = parse_sections(r)
        q.sections[i].payload = sec.payload + b"\0"
        yield "payload_extra_byte", seal(q)
    rng = np.random.default_rng(5)
    for _ in range(120):
        q = parse_sections(r)
        sec = q.sections[int(rng.integers(len(p.sections)))]
        b = bytearray(sec.payload)
        b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
        sec.payload = bytes(b)
        yield "payload_bit", seal(q)
    # PARAMS
    for field in ("n_vertices", "n_frames", "n_faces"):
        yield "params_count", tm.with_section(s, SectionTag.PARAMS, tm._params(s, **{field: 10**9}))
    for field, value in (("n_vertices", tm.MAX_VERTICES), ("n_faces", 1 << 27),
                         ("n_vertices", 100_000)):
        yield "params_count", tm.with_section(s, SectionTag.PARAMS, tm._params(s, **{field: value}))
    yield "params_frames", tm.with_section(s, SectionTag.PARAMS,
                                           tm._params(s, n_frames=tm.MAX_FRAMES - 1, n_vertices=3))
    for fps in (-1.0, float("nan"), float("inf")):
        yield "params_fps", tm.with_section(s, SectionTag.PARAMS, tm._params(s, fps=fps))
    good = bytearray(tm._params(s))
    for pos, value in ((-27, 2), (-27, 255), (-26, 8), (-26, 0x80), (-25, 3)):
        b = bytearray(good)
        b[pos] = value
        yield "params_field", tm.with_section(s, SectionTag.PARAMS, bytes(b))
    for n_vertices, n_frames in ((2, 4), (42, 0)):
        yield "params_field", tm.with_section(
            s, SectionTag.PARAMS, tm._params(s, n_vertices=n_vertices, n_frames=n_frames))
    yield "params_varint", tm.with_section(s, SectionTag.PARAMS,
                                           bytes([4, 42 | 0x80, 0]) + good[2:])
    # CLUSTERS
    from spectramesh.coding.entropy import encode_bands

    body = bytes([0x80, 0x20]) + encode_bands([np.zeros(4, np.int64)])
    yield "clusters_count", tm.with_section(s, SectionTag.CLUSTERS, body)
    payload = tm.payload_of(r, SectionTag.CLUSTERS)
    for pos in range(min(len(payload), 40)):
        for value in (0x00, 0x7F, 0xFF):
            b = bytearray(payload)
            if b[pos] != value:
                b[pos] = value
                yield "clusters_field", tm.with_section(r, SectionTag.CLUSTERS, bytes(b))
    # MOTION
    motion = tm.payload_of(s, SectionTag.MOTION)
    for rot_bits in (0, 3, 25, 255):
        yield "motion_field", tm.with_section(s, SectionTag.MOTION, bytes([rot_bits]) + motion[1:])
    for step in (0.0, -1.0, float("nan"), float("inf"), 1e305):
        b = bytearray(motion)
        struct.pack_into("<d", b, 1, step)
        yield "motion_step", tm.with_section(s, SectionTag.MOTION, bytes(b))
    yield "motion_cut", tm.with_section(s, SectionTag.MOTION, motion[:20])
    # ISOLATED
    iso = tm.payload_of(r, SectionTag.ISOLATED)
    for count in (bytes([2]), bytes([0x80, 0x80, 0x80, 0x80, 0x01])):
        yield "isolated_count", tm.with_section(r, SectionTag.ISOLATED, count + iso[1:])
    for step in (0.0, -1.0, float("nan"), 1e308):
        b = bytearray(iso)
        struct.pack_into("<d", b, 1, step)
        yield "isolated_step", tm.with_section(r, SectionTag.ISOLATED, bytes(b))
    p = parse_sections(r)
    p.sections = [x for x in p.sections if x.tag != SectionTag.ISOLATED]
    yield "isolated_missing", seal(p)
    # KEYFRAMES
    kf = tm.payload_of(s, SectionTag.KEYFRAMES)
    at = tm._keyframe_count_at(kf)
    yield "keyframes_count", tm.with_section(s, SectionTag.KEYFRAMES,
                                             kf[:at] + bytes([0xFF, 0xFF, 0x03]) + kf[at + 1:])
    # extreme floats (every section, KEYFRAMES included)
    for keyframes in (False, True):
        for _, _, _, data in tm._float_field_cases(r, keyframes):
            yield "extreme_float", data
    # what the frame decode reads, cut and flipped behind valid CRCs (test_native_frames)
    rng = np.random.default_rng(7)
    for name, data in frame_streams.items():
        for tag in (SectionTag.CONNECTIVITY, SectionTag.KEYFRAMES, SectionTag.MOTION,
                    SectionTag.COEFFICIENTS):
            payload = tm.payload_of(data, tag)
            for n in sorted({0, len(payload) // 2, max(0, len(payload) - 1)}):
                yield f"frames_{name}_cut", _resealed(data, tag, payload[:n])
            for i in rng.choice(len(payload), size=min(len(payload), 12), replace=False):
                yield f"frames_{name}_bit", _flipped(data, tag, int(i), int(rng.integers(8)))
    for d in ("crashes", "corpus"):
        for path in sorted((ROOT / "tests" / "fuzz" / d).glob("*.smsh")):
            yield f"fuzz_{d}", path.read_bytes()


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    global OUT
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--out", type=Path, default=OUT)
    ap.add_argument("--quick", action="store_true",
                    help="fewer ghost streams (the 2562-vertex golden recipes)")
    args = ap.parse_args(argv)
    OUT = args.out
    t0 = time.perf_counter()
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.iterdir():
        old.unlink()
    entries, skipped = [], {}  # skipped: damaged streams accepted
    valid = valid_streams(args.quick)
    for name, source, data, sel in valid:
        entries.append(write_valid(name, source, data, sel))
    frame_streams = {n.removeprefix("golden_"): d for n, _, d, _ in valid
                     if n in ("golden_predictive_fixed", "golden_spectral_pca_fixed",
                              "golden_vertex_pca", "extras_vertex_pca")}
    seen = {hashlib.sha256(d).digest() for _, _, d, _ in valid}
    counts: dict[str, int] = {}
    for group, data in malformed_streams(_small(), _rich(), frame_streams):
        digest = hashlib.sha256(data).digest()
        if digest in seen:
            continue
        seen.add(digest)
        got = python_decode(data)
        if not isinstance(got, tuple):  # damaged, still decodable: the same positions
            i = skipped[group] = skipped.get(group, 0) + 1
            entry = write_valid(f"ok_{group}_{i:03d}", f"{group} (accepted)", data, None)
            entries.append({**entry, "damaged": True})
            continue
        i = counts[group] = counts.get(group, 0) + 1
        name = f"bad_{group}_{i:03d}"
        (OUT / f"{name}.smsh").write_bytes(data)
        entries.append({"kind": "malformed", "name": name, "source": group,
                        "smsh": f"{name}.smsh", "error": got[0], "message": got[1]})
    # limits the JavaScript option expresses
    small = next(e for e in entries if e["name"] == "golden_predictive_fixed")
    data = (OUT / small["smsh"]).read_bytes()
    for i, (py, js) in enumerate((({"max_vertices": 10}, {"maxVertices": 10}),
                                  ({"max_memory": 1024}, {"maxMemory": 1024}),
                                  ({"max_vertices": 641}, {"maxVertices": 641}))):
        got = python_decode(data, **py)
        if not isinstance(got, tuple):
            raise SystemExit(f"limits {py}: the Python decoder did not refuse the stream")
        entries.append({"kind": "limit", "name": f"limit_{i}", "source": f"decode(**{py})",
                        "smsh": small["smsh"], "limits": js, "error": got[0], "message": got[1]})
    manifest = {
        "about": "Conformance corpus of spectramesh-web, written by web/tools/make_corpus.py "
                 "from the Python decoder's output.",
        "tolerance": 1e-6,
        "accepted": skipped,
        "cases": entries,
    }
    (OUT / "manifest.json").write_text(json.dumps(manifest, indent=1, ensure_ascii=False) + "\n")
    kinds = {k: sum(e["kind"] == k for e in entries) for k in ("valid", "malformed", "limit")}
    print(f"make_corpus: {kinds['valid']} valid, {kinds['malformed']} malformed, "
          f"{kinds['limit']} limit cases in {OUT} ({time.perf_counter() - t0:.0f} s; "
          f"{sum(skipped.values())} of the valid are damaged streams the Python decoder accepts)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
