"""Fuzzing of the ``.smsh`` decoder: structure-aware mutations of valid streams and random
bytes, each case run in a worker process under a time and a memory limit.

The contract being tested: whatever the bytes, :func:`spectramesh.decode` (and
:func:`spectramesh.codec.stream_info`) either returns an animation of finite values or
raises a subclass of :class:`~spectramesh.errors.FormatError`; never another exception,
never a hang, never an allocation the bytes do not justify.

Most random damage stops at the container's CRC-32 checks, so most mutations here work
on the parsed container and *re-seal* it: the payload of a section is damaged (bit flips,
bytes inserted or deleted, varints and floats overwritten with boundary values, a
payload taken from another stream), sections are dropped, repeated, reordered or
retagged, header fields are changed, and every CRC and the stream length are recomputed,
so the damage reaches the payload decoders. Raw mutations (a bit flip, a truncation)
and random bytes cover the container itself.

Running it::

    python -m spectramesh.fuzz --seconds 600 --corpus tests/fuzz/corpus

prints the cases executed, the time, the outcome counts and the failures; each failure
is saved, with its traceback, as a reproducer under ``--crashes`` (default
``tests/fuzz/crashes``). Cases run in a worker process with ``RLIMIT_AS`` set (the
memory bound, ``--memory-mb``) and a CPU-time interval timer (the time bound,
``--case-seconds``); the driver also kills a worker that does not answer within six times
that plus 30 s. Exit status: 0 when no case failed, 1 otherwise.

Feedback: a case whose outcome has not been seen before (the exception class, the section
and the message with its numbers removed; or a successful decode) joins the pool of
inputs that later cases mutate. That is a coarse stand-in for coverage which costs
nothing and drives mutations towards the checks deep in the payloads.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import select
import signal
import struct
import subprocess
import sys
import time
import traceback
import warnings
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "CaseResult",
    "FuzzStats",
    "check_case",
    "fuzz",
    "load_corpus",
    "main",
    "mutate",
    "parse_sections",
    "seal",
    "seed_streams",
    "target_of",
]

MAGIC = b"SMSH\r\n"
HEADER_SIZE = 26
SECTION_HEAD = 12
DEFAULT_CASE_SECONDS = 10.0
#: How long a fresh worker may take to import everything and say it is ready.
STARTUP_SECONDS = 300.0
_READY = '{"ready": true}'
DEFAULT_MEMORY_MB = 2048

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


def _mutate_payload(buf: bytes, rng: np.random.Generator, donors: list[bytes]) -> bytes:
    """One random change of a section payload."""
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
        s.payload = _mutate_payload(s.payload, rng, donors.get(s.tag, []))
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


# --------------------------------------------------------------------------- one case


class CaseTimeout(BaseException):
    """Raised by the (CPU-time) interval timer when a case runs past its time bound."""


@dataclass
class CaseResult:
    """What one case did: ``outcome`` is ``"ok"``, a FormatError subclass's name, or
    ``"FAIL"`` (with the traceback in ``detail``); ``deep`` when it got past the
    container into the payload decoders."""

    outcome: str
    signature: str
    seconds: float
    detail: str = ""
    warned: tuple[str, ...] = ()
    deep: bool = False


_NUMBERS = re.compile(r"-?\d+(\.\d+)?(e[-+]?\d+)?")


def _is_deep(exc: BaseException) -> bool:
    """Whether a FormatError comes from a payload decoder (not from the container)."""
    sec = getattr(exc, "section", None)
    return bool(sec) and sec != "header" and "(#" not in sec and not sec.startswith(
        "section #")


def _signature(exc: BaseException) -> str:
    msg = _NUMBERS.sub("#", str(exc))[:120]
    return f"{type(exc).__name__}|{getattr(exc, 'section', None)}|{msg}"


#: Decoder memory limit of a case: half the worker's address-space bound, so that a
#: stream within the decoder's limits never reaches the bound (that would be a
#: MemoryError, a failure: the memory estimate was wrong).
_DECODE_MEMORY = (DEFAULT_MEMORY_MB << 20) // 2
_WORKSPACE = None


def _reader_workspace():
    global _WORKSPACE
    if _WORKSPACE is None:
        from .readers import ReaderWorkspace

        _WORKSPACE = ReaderWorkspace()
    return _WORKSPACE


def check_case(data: bytes, target: str = "smsh") -> CaseResult:
    """Run one case as the contract demands; return how it ended.

    ``target`` ``"smsh"``: decode ``data``; a decode that returns must give finite
    vertices and faces within the vertex count, ``stream_info`` must agree (return or
    raise a FormatError), and only FormatErrors may escape (the decoder's limits are
    half the worker's memory bound). Another target (a key of
    :data:`spectramesh.fuzz.readers.READER_TARGETS`): read ``data`` as such a file (see
    :func:`spectramesh.fuzz.readers.check_reader`). Anything else, including a
    :class:`MemoryError`, is a failure. Runs in this process: bound its time and memory
    from outside (:func:`fuzz` does).
    """
    import spectramesh

    from ..codec import stream_info
    from ..errors import DecodeLimitError, FormatError

    t0 = time.perf_counter()
    if data.startswith(_SELFTEST) and os.environ.get("SPECTRAMESH_FUZZ_SELFTEST") == "1":
        return _selftest(data[len(_SELFTEST):].decode(), t0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if target != "smsh":
                from .readers import check_reader

                outcome, sig, deep = check_reader(data, target, _reader_workspace())
            else:
                try:
                    stream_info(data)
                except FormatError:
                    pass
                anim = spectramesh.decode(data, workers=1, max_memory=_DECODE_MEMORY)
                X = anim.vertices
                if not np.isfinite(X).all() or anim.faces.min() < 0 \
                        or anim.faces.max() >= X.shape[1]:
                    raise AssertionError("decode returned non-finite vertices or bad faces")
                outcome, sig, deep = "ok", "ok", True
        except DecodeLimitError as exc:  # says which limit; no damage to locate
            outcome, sig, deep = type(exc).__name__, _signature(exc), True
        except FormatError as exc:
            outcome, sig, deep = type(exc).__name__, _signature(exc), _is_deep(exc)
            if exc.section is None and exc.offset is None:  # the message must say where
                sig = "NOWHERE|" + sig
        except CaseTimeout:
            return CaseResult("FAIL", "timeout", time.perf_counter() - t0,
                              "case ran past its time bound:\n" + traceback.format_exc())
        except BaseException as exc:  # noqa: BLE001 - the point: nothing else may escape
            if isinstance(exc, KeyboardInterrupt):
                raise
            return CaseResult("FAIL", f"{type(exc).__name__}", time.perf_counter() - t0,
                              traceback.format_exc())
    warned = tuple(sorted({f"{w.category.__name__}: {w.message} "
                           f"({Path(w.filename).name}:{w.lineno})"[:200] for w in caught}))
    return CaseResult(outcome, sig, time.perf_counter() - t0, "", warned, deep)


_SELFTEST = b"SPECTRAMESH-FUZZ-SELFTEST:"


def _selftest(what: str, t0: float) -> CaseResult:
    """Misbehave on purpose, to test the driver's bounds (only with the environment
    variable SPECTRAMESH_FUZZ_SELFTEST=1: stream bytes alone never get here)."""
    try:
        if what == "loop":  # a Python loop: the interval timer stops it
            while True:
                pass
        elif what == "stuck":  # deaf to the timer: the driver's watchdog kills it
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM, signal.SIGPROF})
            time.sleep(3600)
        elif what == "alloc":  # above the address-space limit
            np.empty(1 << 34, dtype=np.uint8)  # address space only: never touched
        elif what == "die":
            os._exit(3)
    except CaseTimeout:
        return CaseResult("FAIL", "timeout", time.perf_counter() - t0, "self-test loop")
    except MemoryError:
        return CaseResult("FAIL", "MemoryError", time.perf_counter() - t0, "self-test alloc")
    return CaseResult("ok", "ok", time.perf_counter() - t0)


# --------------------------------------------------------------------------- seeds


def seed_streams() -> list[bytes]:
    """Return small valid streams made in code that exercise most of the format.

    One icosphere of 4 frames; a bumpy sphere in 3 clusters (temporal predictors); an
    open sheet with average key-frames and no deformation transfer; a mesh with an
    unreferenced vertex (ISOLATED), a name and frame times (METADATA); format 1.1's
    spectral and vertex PCA tools (TOOLS, trajectory blocks) in both layouts; a ghost
    stream (GHOST, its inner stream and detail key-frame). About 4 s.
    """
    import spectramesh

    from ..animation import Animation
    from ..codec.params import DecoderFlags
    from ..samples import synthetic

    out = []
    V, F = synthetic.icosphere(1)
    out.append(spectramesh.encode(synthetic.bend_animation(V, F, frames=4), clusters=1,
                                  bases=12, workers=1))
    V, F = synthetic.bumpy_sphere(1, seed=1)
    out.append(spectramesh.encode(synthetic.bend_animation(V, F, frames=12, seed=1),
                                  clusters=3, bases=16, workers=1))
    V, F = synthetic.grid(6, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out.append(spectramesh.encode(synthetic.bend_animation(V, F, frames=6), clusters=2,
                                      bases=10, keyframe="average", workers=1,
                                      decoder=DecoderFlags.NONE, mass="barycentric"))
    V, F = synthetic.icosphere(1)
    V = np.vstack([V, [[2.0, 0.0, 0.0]]])
    a = synthetic.bend_animation(V, F, frames=5, seed=2)
    a = Animation(a.vertices, a.faces, times=np.arange(5) / 24.0, name="seed ∂")
    out.append(spectramesh.encode(a, clusters=2, bases=12, workers=1))
    # Format 1.1 tools (a TOOLS section, trajectory blocks): spectral and vertex PCA.
    V, F = synthetic.bumpy_sphere(1, seed=3)
    b = synthetic.bend_animation(V, F, frames=8, seed=3)
    for tool, extra in (("spectral", {"bases": 12}), ("vertex", {})):
        for layout in ("trajectory", "shape"):
            out.append(spectramesh.encode(b, clusters=2, tool=tool, rank=3, layout=layout,
                                          workers=1, **extra))
    # Format 1.1 ghost stream (codec/ghost.py): a refined mesh coded through its ghost.
    from ..samples.datasets import refine

    V, F = synthetic.icosphere(2)
    fine = refine(synthetic.bend_animation(V, F, frames=4, seed=4), levels=1, detail=1.0)
    out.append(spectramesh.encode(fine, ghost=160, tool="vertex", rank=2, workers=1))
    return out


def load_corpus(path: str | os.PathLike | None) -> list[bytes]:
    """Return the ``*.smsh`` files of a folder (sorted by name); none when it is absent."""
    if path is None or not Path(path).is_dir():
        return []
    return [p.read_bytes() for p in sorted(Path(path).glob("*.smsh"))]


# --------------------------------------------------------------------------- worker


def _limit_memory(mb: int) -> None:
    try:
        import resource
    except ImportError:  # not on POSIX: the parent's watchdog is the only bound
        return
    limit = int(mb) << 20
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


#: Targets read by usd-core, and the outcome of a case that crashes it (see _Runner.run).
USD_TARGETS = ("usda", "usdc")
USD_CRASH = "UsdCoreCrash"
#: Case targets in the order of their protocol byte.
TARGETS = ("smsh", "npz", "obj", "objtar", "pc2", "mdd", "glb", "gltf", "usda", "usdc")


def _worker(case_seconds: float, memory_mb: int) -> int:
    """Read cases (target byte, u32 length, bytes) on stdin, answer one JSON line per
    case on stdout."""
    global _DECODE_MEMORY
    import spectramesh.codec  # noqa: F401 - import (and its memory) before the limit
    import spectramesh.io  # noqa: F401

    from ..runtime.parallel import die_with_parent

    for mod in ("pygltflib", "pxr.Usd", "pxr.UsdGeom", "pxr.Sdf"):
        try:
            __import__(mod)
        except ImportError:
            pass
    die_with_parent()  # a killed driver leaves no worker behind
    _DECODE_MEMORY = (int(memory_mb) << 20) // 2
    ws = _reader_workspace()
    _limit_memory(memory_mb)
    try:
        return _serve(case_seconds)
    finally:
        ws.close()


def _serve(case_seconds: float) -> int:
    """The worker's loop: each case under the interval timer."""

    def on_alarm(signum, frame):
        raise CaseTimeout()

    # CPU time, not wall time: on a shared, loaded machine a case's bound means the same.
    signal.signal(signal.SIGPROF, on_alarm)
    inp, out = sys.stdin.buffer, sys.stdout
    out.write(_READY + "\n")  # imports done: the driver's bounds start with the cases
    out.flush()
    while True:
        head = inp.read(5)
        if len(head) < 5:
            return 0
        kind, n = struct.unpack("<BI", head)
        data = inp.read(n)
        signal.setitimer(signal.ITIMER_PROF, case_seconds)
        try:
            res = check_case(data, TARGETS[kind])
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
        out.write(json.dumps(res.__dict__) + "\n")
        out.flush()


class _Runner:
    """A worker process and the watchdog around it."""

    def __init__(self, case_seconds: float, memory_mb: int, hard_seconds: float | None = None):
        self.case_seconds, self.memory_mb = case_seconds, memory_mb
        #: the watchdog: a worker silent for this long is killed (the timer is the soft bound)
        self.hard_seconds = 6 * case_seconds + 30 if hard_seconds is None else hard_seconds
        self.proc: subprocess.Popen | None = None

    def _start(self) -> None:
        from ..runtime.parallel import child_env

        env = child_env(dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                             MKL_NUM_THREADS="1", PYTHONWARNINGS="ignore"))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "spectramesh.fuzz", "--worker",
             "--case-seconds", str(self.case_seconds), "--memory-mb", str(self.memory_mb)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        # Its start-up (imports of numpy, scipy, usd-core: seconds, more on a loaded
        # machine) is not part of any case's time bound.
        ready, _, _ = select.select([self.proc.stdout], [], [], STARTUP_SECONDS)
        line = self.proc.stdout.readline() if ready else b""
        if line.strip() != _READY.encode():
            self.stop()
            raise RuntimeError(f"the fuzz worker did not start within {STARTUP_SECONDS} s")

    def stop(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            self.proc = None

    def run(self, data: bytes, target: str = "smsh") -> CaseResult:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        t0 = time.perf_counter()
        try:
            self.proc.stdin.write(struct.pack("<BI", TARGETS.index(target), len(data)) + data)
            self.proc.stdin.flush()
        except BrokenPipeError:
            self.stop()
            return CaseResult("FAIL", "worker died", 0.0, "the worker closed its input")
        # Hard bound: the interval timer cannot interrupt a long call inside C code.
        ready, _, _ = select.select([self.proc.stdout], [], [], self.hard_seconds)
        if not ready:
            self.stop()
            return CaseResult("FAIL", "hang", time.perf_counter() - t0,
                              f"no answer within {self.hard_seconds:.0f} s: killed")
        line = self.proc.stdout.readline()
        if not line:
            code = self.proc.wait()
            self.proc = None
            if target in USD_TARGETS and code < 0:
                # usd-core crashed in the worker, which reads USD in-process on purpose:
                # spectramesh.io.read isolates USD, so users get an UnreadableFileError
                # (tests/test_faults.py). Counted apart, not a failure of spectramesh.
                return CaseResult(USD_CRASH, f"{USD_CRASH}|{target}|signal {-code}",
                                  time.perf_counter() - t0, deep=True)
            return CaseResult("FAIL", f"worker died ({code})", time.perf_counter() - t0,
                              f"the worker exited with status {code} (a signal if < 0)")
        res = CaseResult(**{k: (tuple(v) if k == "warned" else v)
                            for k, v in json.loads(line).items()})
        if res.outcome == "FAIL":
            self.stop()  # a failed worker may hold damaged state: start afresh
        return res


# --------------------------------------------------------------------------- driver


@dataclass
class FuzzStats:
    """Figures of a fuzz run."""

    cases: int = 0
    deep: int = 0  #: cases that reached a payload decoder
    seconds: float = 0.0
    seeds: int = 0
    valid_seeds: int = 0
    outcomes: Counter = field(default_factory=Counter)
    strategies: Counter = field(default_factory=Counter)
    signatures: set = field(default_factory=set)
    warnings: Counter = field(default_factory=Counter)
    failures: list = field(default_factory=list)  # (sha1, signature, path or None)
    slowest: float = 0.0
    targets: Counter = field(default_factory=Counter)  #: cases per target
    target_outcomes: dict = field(default_factory=dict)  #: target -> Counter of outcomes
    sections: Counter = field(default_factory=Counter)  #: smsh: deep cases per section
    mutator_errors: Counter = field(default_factory=Counter)  #: the fuzzer's own bugs
    interrupted: bool = False  #: stopped by Ctrl-C or SIGTERM before its budget

    def summary(self) -> str:
        rate = self.cases / self.seconds if self.seconds else 0.0
        lines = [f"fuzz: {self.cases} cases in {self.seconds:.1f} s ({rate:.1f}/s), "
                 f"{len(self.failures)} failure(s); {self.deep} reached a payload decoder; "
                 f"{self.valid_seeds}/{self.seeds} seeds "
                 f"decode; {len(self.signatures)} distinct outcomes; slowest case "
                 f"{self.slowest:.2f} s"]
        lines.append("outcomes: " + ", ".join(f"{k} {v}" for k, v in
                                              self.outcomes.most_common()))
        lines.append("strategies: " + ", ".join(f"{k} {v}" for k, v in
                                                self.strategies.most_common()))
        for t, n in self.targets.most_common():
            oc = self.target_outcomes.get(t, Counter())
            lines.append(f"target {t}: {n} cases; " + ", ".join(
                f"{k} {v}" for k, v in oc.most_common(6)))
        if self.sections:
            lines.append("smsh sections reached: " + ", ".join(
                f"{k} {v}" for k, v in self.sections.most_common()))
        for w, n in self.warnings.most_common(5):
            lines.append(f"warning x{n}: {w}")
        for err, n in self.mutator_errors.most_common(5):
            lines.append(f"mutator error x{n}: {err}")
        for sha, sig, path in self.failures:
            lines.append(f"FAILURE {sig}: {path or sha}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"cases": self.cases, "deep_cases": self.deep,
                "seconds": round(self.seconds, 2), "seeds": self.seeds,
                "valid_seeds": self.valid_seeds, "outcomes": dict(self.outcomes),
                "strategies": dict(self.strategies),
                "distinct_outcomes": len(self.signatures),
                "signatures": sorted(self.signatures), "warnings": dict(self.warnings),
                "failures": [list(f) for f in self.failures],
                "slowest_case_s": round(self.slowest, 3), "targets": dict(self.targets),
                "target_outcomes": {t: dict(c) for t, c in self.target_outcomes.items()},
                "sections": dict(self.sections), "mutator_errors": dict(self.mutator_errors),
                "interrupted": self.interrupted}


def _donors(pool: list[bytes]) -> dict[int, list[bytes]]:
    d: dict[int, list[bytes]] = {}
    for s in pool:
        p = parse_sections(s)
        for sec in (p.sections if p else []):
            d.setdefault(sec.tag, []).append(sec.payload)
    return d


def fuzz(seeds: list[bytes], *, seconds: float = 10.0, max_cases: int | None = None,
         seed: int = 0, case_seconds: float = DEFAULT_CASE_SECONDS,
         memory_mb: int = DEFAULT_MEMORY_MB, crashes: str | os.PathLike | None = None,
         save_new: str | os.PathLike | None = None, log=None,
         targets: tuple[str, ...] = ("smsh",), file_seeds: dict | None = None,
         smsh_share: float = 0.5) -> FuzzStats:
    """Run mutated ``seeds`` (and random bytes) through the decoder, and mutated files
    through the readers of ``targets``, for ``seconds``.

    Parameters
    ----------
    seeds : list of bytes
        Starting streams (valid ones reach deepest).
    seconds : float
        Wall-clock budget of the run.
    max_cases : int, optional
        Stop after this many cases.
    seed : int
        Seed of the mutation generator (a run is reproducible given its seeds).
    case_seconds, memory_mb :
        Time bound of one case (soft: a CPU-time interval timer; hard: six times that
        plus 30 s of wall time, then the worker is killed) and the worker's
        address-space limit.
    crashes : path, optional
        Folder for reproducers: ``crash-<sha1>.<suffix>`` and ``.txt`` (the traceback).
    save_new : path, optional
        Folder that receives every case with a new outcome (grows a corpus).
    log : callable, optional
        Called with a progress line about every 30 s.
    targets : tuple of str
        ``"smsh"`` and any of :data:`spectramesh.fuzz.readers.READER_TARGETS`.
    file_seeds : dict target -> list of bytes, optional
        Seeds of the readers (default :func:`spectramesh.fuzz.readers.seed_files`).
    smsh_share : float
        Share of the cases that go to the decoder when readers are fuzzed too.

    Returns
    -------
    FuzzStats
    """
    rng = np.random.default_rng(seed)
    stats = FuzzStats(seeds=len(seeds))
    runner = _Runner(case_seconds, memory_mb)
    readers = [t for t in targets if t != "smsh"]
    if readers and file_seeds is None:
        from .readers import seed_files

        file_seeds = seed_files()
    pools: dict[str, list[bytes]] = {}
    firsts: dict[str, int] = {}
    t0 = time.perf_counter()
    next_log = t0 + 30.0
    try:
        for target in targets:  # the seeds themselves are cases too
            pools[target] = []
            for s in (seeds if target == "smsh" else file_seeds.get(target, [])):
                res = runner.run(s, target)
                stats.seeds += target != "smsh"
                stats.valid_seeds += res.outcome == "ok"
                _record(stats, res, s, "seed", crashes, target)
                pools[target].append(s)
            firsts[target] = len(pools[target])
        donors = _donors(pools.get("smsh", []))
        file_donors = {t: list(pools[t]) for t in readers}
        smsh = "smsh" in targets
        while time.perf_counter() - t0 < seconds and (max_cases is None
                                                       or stats.cases < max_cases):
            if smsh and (not readers or rng.random() < smsh_share):
                target = "smsh"
            else:
                target = readers[int(rng.integers(len(readers)))]
            pool, n_seeds = pools[target], firsts[target]
            # half the cases start from a seed, half from a case that reached a new check
            if not pool:
                base = b""
            elif rng.random() < 0.5 or len(pool) == n_seeds:
                base = pool[int(rng.integers(n_seeds))]
            else:
                base = pool[int(rng.integers(n_seeds, len(pool)))]
            try:
                if target == "smsh":
                    case, strategy = mutate(base, rng, donors)
                else:
                    from .readers import mutate_file

                    case, strategy = mutate_file(base, target, rng, file_donors[target])
            except Exception as exc:  # noqa: BLE001 - a mutator's bug must not end the run
                stats.mutator_errors[f"{target}: {type(exc).__name__}: {exc}"[:160]] += 1
                continue
            res = runner.run(case, target)
            new = _record(stats, res, case, strategy, crashes, target)
            stats.deep += res.deep
            if new and res.deep and len(pool) < 5000:
                pool.append(case)
                if save_new is not None:
                    Path(save_new).mkdir(parents=True, exist_ok=True)
                    sha = hashlib.sha1(case).hexdigest()[:16]
                    (Path(save_new) / f"new-{sha}{_suffix(target)}").write_bytes(case)
            if log is not None and time.perf_counter() > next_log:
                next_log += 30.0
                log(f"... {stats.cases} cases, {time.perf_counter() - t0:.0f} s, "
                    f"{len(stats.failures)} failure(s), {len(stats.signatures)} outcomes")
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop, and keep the figures so far
        stats.interrupted = True
    finally:
        runner.stop()
        stats.seconds = time.perf_counter() - t0
    return stats


def _suffix(target: str) -> str:
    if target == "smsh":
        return ".smsh"
    from .readers import READER_TARGETS

    return READER_TARGETS[target]


def target_of(path: str | os.PathLike) -> str:
    """The fuzz target a reproducer file belongs to, by its suffix."""
    from .readers import READER_TARGETS

    suffix = Path(path).suffix.lower()
    for t, s in READER_TARGETS.items():
        if s == suffix:
            return t
    return "smsh"


def _record(stats: FuzzStats, res: CaseResult, case: bytes, strategy: str,
            crashes, target: str = "smsh") -> bool:
    """Count one result; save a failure; return whether its outcome is new."""
    stats.cases += 1
    stats.outcomes[res.outcome] += 1
    stats.strategies[strategy] += 1
    stats.targets[target] += 1
    stats.target_outcomes.setdefault(target, Counter())[res.outcome] += 1
    if target == "smsh" and res.deep:
        sec = res.signature.split("|")[1] if res.outcome not in ("ok", "FAIL") else (
            "decoded" if res.outcome == "ok" else "FAIL")
        stats.sections[re.sub(r" \(cluster \d+\)", "", sec)] += 1
    stats.slowest = max(stats.slowest, res.seconds)
    for w in res.warned:
        stats.warnings[w] += 1
    new = res.signature not in stats.signatures
    stats.signatures.add(res.signature)
    if res.outcome == USD_CRASH and crashes is not None:  # kept, to replay isolated
        d = Path(crashes)
        d.mkdir(parents=True, exist_ok=True)
        (d / f"usdcrash-{hashlib.sha1(case).hexdigest()[:16]}{_suffix(target)}").write_bytes(
            case)
    if res.outcome == "FAIL":
        sha = hashlib.sha1(case).hexdigest()[:16]
        path = None
        if crashes is not None:
            d = Path(crashes)
            d.mkdir(parents=True, exist_ok=True)
            path = d / f"crash-{sha}{_suffix(target)}"
            path.write_bytes(case)
            (d / f"crash-{sha}.txt").write_text(f"{res.signature}\n\n{res.detail}")
        stats.failures.append((sha, res.signature, str(path) if path else None))
    return new


# --------------------------------------------------------------------------- command line


def main(argv: list[str] | None = None) -> int:
    """``python -m spectramesh.fuzz``: run the fuzzer; exit 0 when no case failed."""
    ap = argparse.ArgumentParser(prog="python -m spectramesh.fuzz", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="wall-clock budget")
    ap.add_argument("--max-cases", type=int, help="stop after this many cases")
    ap.add_argument("--corpus", help="folder of seed streams (*.smsh)")
    ap.add_argument("--no-fresh", action="store_true",
                    help="do not add the seed streams made in code (seed_streams)")
    ap.add_argument("--seed", type=int, default=None, help="mutation seed (default: time)")
    ap.add_argument("--case-seconds", type=float, default=DEFAULT_CASE_SECONDS)
    ap.add_argument("--memory-mb", type=int, default=DEFAULT_MEMORY_MB)
    ap.add_argument("--crashes", default="tests/fuzz/crashes",
                    help="folder for reproducers of failures")
    ap.add_argument("--save-new", help="folder that receives cases with new outcomes")
    ap.add_argument("--replay", nargs="+", metavar="FILE", help="run these cases only")
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--targets", default="all",
                    help="comma-separated: smsh and readers (npz, obj, objtar, pc2, mdd, "
                    "glb, gltf, usda, usdc), or 'all' (default) or 'readers'")
    ap.add_argument("--smsh-share", type=float, default=0.5,
                    help="share of the cases that go to the .smsh decoder (default 0.5)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args.case_seconds, args.memory_mb)
    if args.replay:
        runner, bad = _Runner(args.case_seconds, args.memory_mb), 0
        try:
            for f in args.replay:
                res = runner.run(Path(f).read_bytes(), target_of(f))
                bad += res.outcome == "FAIL"
                print(f"{f}: {res.outcome} ({res.seconds:.3f} s) {res.signature}")
                if res.detail:
                    print(res.detail)
        finally:
            runner.stop()
        return 1 if bad else 0
    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)  # a bounded campaign's kill keeps its figures
    targets = _parse_targets(args.targets)
    seeds = load_corpus(args.corpus)
    if not args.no_fresh:
        seeds += seed_streams()
    seed = int(time.time()) if args.seed is None else args.seed
    print(f"fuzz: {len(seeds)} stream seeds, targets {','.join(targets)}, "
          f"{args.seconds:.0f} s, mutation seed {seed}, "
          f"case bound {args.case_seconds:.0f} s / {args.memory_mb} MiB", flush=True)
    stats = fuzz(seeds, seconds=args.seconds, max_cases=args.max_cases, seed=seed,
                 case_seconds=args.case_seconds, memory_mb=args.memory_mb,
                 crashes=args.crashes, save_new=args.save_new,
                 log=lambda s: print(s, flush=True), targets=targets,
                 smsh_share=args.smsh_share)
    print(stats.summary(), flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(dict(stats.as_dict(), seed=seed), indent=1))
    return 1 if stats.failures else 0


def _parse_targets(text: str) -> tuple[str, ...]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    out: list[str] = []
    for t in names:
        group = TARGETS if t == "all" else TARGETS[1:] if t == "readers" else (t,)
        for g in group:
            if g not in TARGETS:
                raise SystemExit(f"unknown fuzz target {g!r}; known: {', '.join(TARGETS)}")
            if g not in out:
                out.append(g)
    return tuple(out)

