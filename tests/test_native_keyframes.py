"""Conformance of ``libsmsh``'s key-frames (``smsh_keyframes``, docs/format.md "KEYFRAMES
(tag 4)") with the Python decoder: the same key-frame positions, bit for bit, as
``Decoder(data).keys`` on the frozen fixtures, on every stream of ``test_native``'s
recipes (every tool, both connectivity methods, isolated vertices, ghost streams) and on a
ghost stream with inner key-frames, and the same error
class on damaged KEYFRAMES payloads (bytes flipped behind a valid CRC, lengths cut, a
payload where no cluster has a key-frame).

Through ctypes on ``native/build/libsmsh.so`` (beside ``SMSH_DECODE`` when set: ``make
native-asan`` runs these on the sanitizer build); skipped when it is not built.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from native_lib import (
    FIXTURES,
    flipped,
    load_library,
    requires_lib,
    same_bits,
    section_of,
    with_section,
)
from spectramesh.bitstream import SectionTag, read_container
from spectramesh.codec import encode
from spectramesh.codec.decoder import Decoder
from spectramesh.codec.ghost.decoder import GhostDecoder
from spectramesh.errors import FormatError
from spectramesh.samples import datasets, synthetic
from test_native import RECIPES, streams  # noqa: F401

pytestmark = requires_lib


class GhostInfo(ctypes.Structure):
    _fields_ = [("vertices", ctypes.c_uint32), ("faces", ctypes.c_uint32),
                ("detail_keyframes", ctypes.c_uint32), ("reimpose", ctypes.c_uint32),
                ("inner_bytes", ctypes.c_uint64)]


@pytest.fixture(scope="module")
def lib():
    so = load_library()
    for name in ("smsh_vertices", "smsh_keyframe_count"):
        getattr(so, name).argtypes = [ctypes.c_void_p]
        getattr(so, name).restype = ctypes.c_uint32
    so.smsh_is_ghost.argtypes = [ctypes.c_void_p]
    so.smsh_is_ghost.restype = ctypes.c_int
    so.smsh_ghost.argtypes = [ctypes.c_void_p, ctypes.POINTER(GhostInfo)]
    so.smsh_ghost.restype = ctypes.c_int
    so.smsh_keyframes.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t]
    so.smsh_keyframes.restype = ctypes.c_int
    return so


def native_keys(lib, data: bytes):
    """The key-frames ``(J, V, 3)`` from libsmsh, or the error class name."""
    h = ctypes.c_void_p()
    st = lib.smsh_open(data, len(data), None, ctypes.byref(h))
    if st:
        return lib.smsh_status_name(st).decode()
    try:
        J = lib.smsh_keyframe_count(h)
        V = lib.smsh_vertices(h)
        if lib.smsh_is_ghost(h):  # the inner stream's key-frames: of the ghost mesh
            g = GhostInfo()
            assert lib.smsh_ghost(h, ctypes.byref(g)) == 0
            V = g.vertices
        K = np.full((J, V, 3), np.nan)
        # a wrong size is a caller error
        assert lib.smsh_keyframes(h, K.ctypes.data, K.size + 1) == 8
        st = lib.smsh_keyframes(h, K.ctypes.data if K.size else None, K.size)
        if st:
            msg = lib.smsh_last_error_message().decode()
            assert "\n" not in msg, msg
            return lib.smsh_status_name(st).decode()
        return K
    finally:
        lib.smsh_close(h)


def python_keys(data: bytes):
    """``Decoder(...).keys`` of the stream (of a ghost stream's inner one), stacked."""
    try:
        tags = {tag for tag, _ in read_container(data)[1]}
        d = Decoder(GhostDecoder(data).inner) if SectionTag.GHOST in tags else Decoder(data)
        keys = [k for k in d.keys if k is not None]
        V = d.params.n_vertices
        return np.stack(keys) if keys else np.zeros((0, V, 3))
    except FormatError as exc:
        return type(exc).__name__



@pytest.fixture(scope="module")
def ghost_keyed() -> bytes:
    """A ghost stream whose inner stream has key-frames (test_native's are VERTEX_PCA)."""
    coarse = synthetic.bend_animation(*synthetic.bumpy_sphere(2), frames=12, amount=0.8)
    refined = datasets.refine(coarse, levels=2, detail=1.0)
    return encode(refined, workers=1, ghost=400, clusters=2, bases=30)


@pytest.mark.parametrize("path", FIXTURES, ids=lambda p: p.name)
def test_the_fixtures_keyframes_are_the_pythons(lib, path):
    data = path.read_bytes()
    got, want = native_keys(lib, data), python_keys(data)
    assert not isinstance(want, str), want
    assert same_bits(got, want)


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_encoded_streams_keyframes_are_the_pythons(lib, streams, name):  # noqa: F811
    data = streams[name]
    got, want = native_keys(lib, data), python_keys(data)
    assert not isinstance(got, str), got
    assert same_bits(got, want)


def test_the_recipes_have_keyframes_and_none(lib, streams):  # noqa: F811
    counts = {n: native_keys(lib, d).shape[0] for n, d in streams.items()}
    assert counts["vertex_pca"] == 0 and counts["predictive_options"] == 3, counts


def test_a_ghost_streams_keyframes_are_its_inner_streams(lib, ghost_keyed):
    got, want = native_keys(lib, ghost_keyed), python_keys(ghost_keyed)
    assert not isinstance(got, str), got
    assert got.shape[0] == 2 and got.shape[1] < 2562
    assert same_bits(got, want)




@pytest.mark.parametrize("name", ["predictive", "isolated_metadata", "spectral_pca_shape"])
def test_damaged_keyframes_get_the_pythons_error_class(lib, streams, name):  # noqa: F811
    """Bytes of KEYFRAMES flipped (two bits each) behind a valid CRC."""
    data = streams[name]
    payload, off = section_of(data, SectionTag.KEYFRAMES)
    outcomes = set()
    for i in sorted({*range(min(len(payload), 64)), *range(64, len(payload), 7)}):
        for bit in (i % 8, (i + 5) % 8):
            bad = flipped(data, off, len(payload), i, bit)
            got, want = native_keys(lib, bad), python_keys(bad)
            assert same_bits(got, want), (i, bit, got if isinstance(got, str) else "ok", want)
            outcomes.add(want if isinstance(want, str) else "ok")
    assert {"ok", "CorruptStreamError"} <= outcomes


def test_keyframes_cut_short_get_the_pythons_error_class(lib, streams):  # noqa: F811
    """The KEYFRAMES payload cut at many lengths, or one byte longer."""
    data = streams["predictive"]
    payload = section_of(data, SectionTag.KEYFRAMES)[0]
    outcomes = set()
    for n in [*range(min(len(payload), 48)), *range(48, len(payload), 13), len(payload) + 1]:
        cut = payload[:n] if n <= len(payload) else payload + b"\0"
        bad = with_section(data, SectionTag.KEYFRAMES, cut)
        got, want = native_keys(lib, bad), python_keys(bad)
        assert isinstance(want, str) and got == want, (n, got, want)
        outcomes.add(want)
    assert {"TruncatedStreamError", "TrailingBytesError"} <= outcomes


def test_keyframes_where_no_cluster_has_one(lib, streams):  # noqa: F811
    """A VERTEX_PCA stream: an empty payload is right, any byte is CORRUPT; and another
    stream's key-frames, of the wrong count, are CORRUPT too."""
    data = streams["vertex_pca_any_face_order"]
    for extra in (b"\0", section_of(streams["predictive"], SectionTag.KEYFRAMES)[0]):
        bad = with_section(data, SectionTag.KEYFRAMES, extra)
        got, want = native_keys(lib, bad), python_keys(bad)
        assert want == "CorruptStreamError" and got == want, (got, want)
    V, F = synthetic.bumpy_sphere(2, seed=3)
    one = encode(synthetic.bend_animation(V, F, frames=10, seed=3), workers=1, clusters=1,
                 bases=40)
    assert sum(k is not None for k in Decoder(streams["predictive"]).keys) == 2
    bad = with_section(streams["predictive"], SectionTag.KEYFRAMES,
                       section_of(one, SectionTag.KEYFRAMES)[0])
    got, want = native_keys(lib, bad), python_keys(bad)
    assert isinstance(want, str) and got == want, (got, want)

