"""What the ctypes conformance tests of ``libsmsh`` share (``test_native_*.py``): where the
library is, when it is missing (skip; a failure in CI), loading it with the signatures
every test uses, bit-for-bit comparison, and streams with one section replaced."""

from __future__ import annotations

import ctypes
import os
import zlib
from pathlib import Path

import numpy as np
import pytest

from spectramesh.bitstream import SectionTag, read_container, write_container

ROOT = Path(__file__).resolve().parents[1]
_DECODE = Path(os.environ.get("SMSH_DECODE", ROOT / "native" / "build" / "smsh-decode"))
#: the library beside ``SMSH_DECODE`` (``make native-asan`` points that at its build)
LIB = _DECODE.parent / "libsmsh.so"
FIXTURES = sorted((ROOT / "tests" / "fixtures").glob("*.smsh"))

if not LIB.is_file() and os.environ.get("CI"):
    raise RuntimeError(f"the native decoder is not built in CI ({LIB} absent)")
#: the ``pytestmark`` of a module that needs the library
requires_lib = pytest.mark.skipif(not LIB.is_file(),
                                  reason=f"libsmsh is not built ({LIB} absent: `make native`)")


def load_library() -> ctypes.CDLL:
    """``libsmsh.so`` with ``smsh_open/close``, the status names and the last error set up
    (each test adds the functions it tests). A sanitizer build loads into Python only
    behind its runtime: skipped without ``LD_PRELOAD`` of libasan and libstdc++."""
    if b"__asan_init" in LIB.read_bytes() and "asan" not in os.environ.get("LD_PRELOAD", ""):
        pytest.skip("a sanitizer build of libsmsh: run with LD_PRELOAD=\"$(gcc "
                    "-print-file-name=libasan.so) $(gcc -print-file-name=libstdc++.so)\" "
                    "(libasan alone aborts at the library's first C++ exception)")
    so = ctypes.CDLL(str(LIB))
    so.smsh_open.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_void_p,
                             ctypes.POINTER(ctypes.c_void_p)]
    so.smsh_open.restype = ctypes.c_int
    so.smsh_close.argtypes = [ctypes.c_void_p]
    so.smsh_status_name.argtypes = [ctypes.c_int]
    so.smsh_status_name.restype = ctypes.c_char_p
    so.smsh_last_error_message.restype = ctypes.c_char_p
    return so


def same_bits(a, b) -> bool:
    """Equal error names, or float64 arrays (or tuples of them) equal bit for bit."""
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    if isinstance(a, np.ndarray):
        a, b = (a,), (b,)
    return all(x.shape == y.shape and x.dtype == y.dtype == np.float64
               and np.array_equal(x.view(np.uint64), y.view(np.uint64))
               for x, y in zip(a, b, strict=True))


def section_of(data: bytes, tag: SectionTag) -> tuple[bytes, int]:
    """The payload of the section ``tag`` and its offset in the stream."""
    header, sections = read_container(data)
    for (t, mv), off in zip(sections, header.offsets, strict=True):
        if t == tag:
            return bytes(mv), off
    raise AssertionError(f"no {tag.name} section")


def with_section(data: bytes, tag: SectionTag, payload: bytes) -> bytes:
    """``data`` with the payload of ``tag`` replaced (the container rebuilt: CRCs right)."""
    _, sections = read_container(data)
    return write_container(None, [(t, payload if t == tag else bytes(mv))
                                  for t, mv in sections])


def flipped(data: bytes, off: int, size: int, i: int, bit: int) -> bytes:
    """``data`` with bit ``bit`` of byte ``i`` of the section payload at ``off`` (of
    ``size`` bytes) flipped and that section's CRC re-sealed, so the damage reaches the
    payload decoder."""
    bad = bytearray(data)
    bad[off + i] ^= 1 << bit
    head = bytes(bad[off - 12:off - 4])
    bad[off - 4:off] = zlib.crc32(bytes(bad[off:off + size]), zlib.crc32(head)).to_bytes(
        4, "little")
    return bytes(bad)
