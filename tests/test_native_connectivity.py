"""Conformance of the native decoder's faces (issue 21) with the Python decoder's.

``smsh-decode --faces`` must print exactly ``spectramesh.decode(stream).faces`` (same
order, same first corners) on the frozen fixtures and on every stream of ``test_native``'s
recipes (every tool, any-face-order, isolated vertices, several clusters, ghost streams'
full connectivity); ``smsh_decode_connectivity`` the faces of ``decode_connectivity`` on
other meshes; and malformed CONNECTIVITY payloads (every prefix, bit flips, in a
container whose CRCs are right) give the same error class as ``decode_connectivity``,
never a crash.

Skipped when the native build is absent, as ``test_native`` (``SMSH_DECODE`` names
another build, e.g. the sanitizer one).
"""

from __future__ import annotations

import ctypes
import os
import subprocess

import numpy as np
import pytest

from spectramesh.bitstream import SectionTag, read_container, write_container
from spectramesh.codec import decode
from spectramesh.codec.limits import check_limits
from spectramesh.codec.stream import ParsedStream
from spectramesh.coding.connectivity import decode_connectivity, encode_connectivity
from spectramesh.errors import FormatError, SpectrameshError
from spectramesh.samples import synthetic
from test_native import FIXTURES, FUZZ, NATIVE, RECIPES, pytestmark, streams  # noqa: F401


def native_faces(data: bytes) -> tuple[str, np.ndarray | None]:
    """``("ok", faces)`` or ``(error class, None)`` from ``smsh-decode --faces - -``."""
    res = subprocess.run([str(NATIVE), "--faces", "-", "-"], input=data, capture_output=True,
                         timeout=120)
    assert 0 <= res.returncode < 128, f"smsh-decode crashed: {res.returncode} {res.stderr!r}"
    if res.returncode:
        err = res.stderr.decode()
        assert err.startswith("smsh-decode: error: ") and err.count("\n") == 1, err
        return err.split(": ")[2], None
    return "ok", np.array(res.stdout.split(), dtype=np.int64).reshape(-1, 3)


def connectivity(data: bytes) -> bytes:
    """The CONNECTIVITY payload of a stream (of the full mesh in a ghost stream)."""
    _, sections = read_container(data)
    return next(bytes(mv) for tag, mv in sections if tag.name == "CONNECTIVITY")


def check_stream(data: bytes) -> None:
    got, F = native_faces(data)
    assert got == "ok"
    want = decode(data).faces
    assert F.shape == want.shape and np.array_equal(F, want)


@pytest.mark.parametrize("path", FIXTURES, ids=[p.stem for p in FIXTURES])
def test_faces_of_the_frozen_fixtures(path):
    check_stream(path.read_bytes())


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_faces_of_encoded_streams(name, streams):  # noqa: F811
    check_stream(streams[name])


# --------------------------------------------------------------------------- other meshes


def _meshes() -> dict[str, tuple[np.ndarray, int]]:
    V, F = synthetic.bumpy_sphere(3, seed=1)
    rng = np.random.default_rng(5)
    n = len(V)
    return {
        "sphere3": (F, n),
        "rotated_shuffled": (np.roll(F[rng.permutation(len(F))], 2, 1), n),
        "components": (np.concatenate([F, F + n, F[::-1] + 2 * n]), 3 * n + 4),
        "soup": (rng.integers(0, 500, size=(400, 3)), 500),
        "repeats": (np.concatenate([F[:50], F[:50], F[:50, ::-1]]), n),
    }


def _library():
    """libsmsh through ctypes: the default build only (an ASan build cannot be loaded into
    an uninstrumented Python)."""
    path = NATIVE.parent / "libsmsh.so"
    if os.environ.get("SMSH_DECODE") or not path.is_file():
        pytest.skip("the payload-level C function is tested on the default build")
    lib = ctypes.CDLL(str(path))
    lib.smsh_decode_connectivity.restype = ctypes.c_int
    lib.smsh_decode_connectivity.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint32,
                                             ctypes.c_uint32, ctypes.c_void_p]
    lib.smsh_status_name.restype = ctypes.c_char_p
    lib.smsh_status_name.argtypes = [ctypes.c_int]
    return lib


def _python(payload: bytes, n: int, m: int) -> tuple[str, np.ndarray | None]:
    try:
        return "ok", decode_connectivity(payload, n, m)
    except FormatError as exc:
        return type(exc).__name__, None


@pytest.mark.parametrize("any_order", [False, True], ids=["method1", "method2"])
def test_faces_of_other_meshes_through_the_c_function(any_order):
    """Several components, soups, repeated and flipped faces, unreferenced vertices."""
    lib = _library()
    for name, (F, nv) in _meshes().items():
        payload = encode_connectivity(F, nv, any_order=any_order)
        want = decode_connectivity(payload, nv, len(F))
        out = np.zeros((len(F), 3), np.int32)
        st = lib.smsh_decode_connectivity(payload, len(payload), nv, len(F), out.ctypes.data)
        assert st == 0, (name, lib.smsh_status_name(st))
        assert np.array_equal(out, want), name
        for k in range(0, len(payload), 1 if name == "soup" else 7):
            st = lib.smsh_decode_connectivity(payload[:k], k, nv, len(F), out.ctypes.data)
            assert lib.smsh_status_name(st).decode() == _python(payload[:k], nv, len(F))[0]


# --------------------------------------------------------------------------- malformed


def _in_stream(data: bytes, payload: bytes) -> bytes:
    """``data`` with its CONNECTIVITY payload replaced (the container rebuilt: CRCs right)."""
    _, sections = read_container(data)
    return write_container(None, [(t, payload if t.name == "CONNECTIVITY" else bytes(mv))
                                  for t, mv in sections])


@pytest.fixture(scope="module", params=["vertex_pca", "vertex_pca_any_face_order"])
def host(request, streams):  # noqa: F811
    """A stream (method 1, method 2) and its CONNECTIVITY payload."""
    data = streams[request.param]
    return data, connectivity(data)


def python_faces(data: bytes) -> tuple[str, np.ndarray | None]:
    """What the Python decoder does before it has the faces: parse the stream, check the
    limits of opening it (the defaults), decode CONNECTIVITY."""
    try:
        stream = ParsedStream(data)
        check_limits(stream, None, None, 1, streaming=True)
        mv, _ = stream.section(SectionTag.CONNECTIVITY)
        p = stream.params
        return "ok", decode_connectivity(mv, n_vertices=p.n_vertices, n_faces=p.n_faces)
    except SpectrameshError as exc:
        return type(exc).__name__, None


def _judge(host, payload: bytes, what: str) -> str:
    data = _in_stream(host[0], payload)
    want, F = python_faces(data)
    got, G = native_faces(data)
    assert got == want, f"{what}: native {got}, python {want}"
    if want == "ok":
        assert np.array_equal(F, G), what
    return want


def test_every_prefix_of_the_payload_is_refused_alike(host):
    payload = host[1]
    for k in range(len(payload)):
        assert _judge(host, payload[:k], f"prefix {k}") != "ok"


def test_bit_flips_of_the_payload_are_judged_alike(host):
    payload = host[1]
    rng = np.random.default_rng(2)
    outcomes = set()
    for i in sorted(set(range(48)) | set(rng.integers(0, len(payload), 80).tolist())):
        for bit in (i % 8, (i + 5) % 8):
            bad = bytearray(payload)
            bad[i] ^= 1 << bit
            outcomes.add(_judge(host, bytes(bad), f"byte {i} bit {bit}"))
    assert "CorruptStreamError" in outcomes


@pytest.mark.parametrize("path", FUZZ, ids=[p.name for p in FUZZ])
def test_fuzz_files_give_the_same_faces_or_error(path):
    data = path.read_bytes()
    want, F = python_faces(data)
    got, G = native_faces(data)
    assert got == want
    if want == "ok":
        assert np.array_equal(F, G)
