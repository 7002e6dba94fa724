"""Conformance of ``libsmsh``'s rigid motion (``smsh_motion``, docs/format.md "MOTION
(tag 5)") with the Python decoder: the same rotations and translations, bit for bit, on
the frozen fixtures and on streams encoded here (every tool, any-face-order, isolated
vertices, a ghost stream's inner motion), and the same error class on every damaged
MOTION payload (each byte flipped behind a valid CRC, each length cut).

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
from spectramesh.codec.stream import ParsedStream
from spectramesh.coding.motion import decode_motion
from spectramesh.errors import FormatError
from spectramesh.samples import datasets, synthetic

pytestmark = requires_lib


@pytest.fixture(scope="module")
def lib():
    so = load_library()
    so.smsh_frames.argtypes = [ctypes.c_void_p]
    so.smsh_frames.restype = ctypes.c_uint32
    so.smsh_motion.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t]
    so.smsh_motion.restype = ctypes.c_int
    return so


def native_motion(lib, data: bytes):
    """``(R (F,3,3), t (F,3))`` from libsmsh, or the error class name."""
    h = ctypes.c_void_p()
    st = lib.smsh_open(data, len(data), None, ctypes.byref(h))
    if st:
        return lib.smsh_status_name(st).decode()
    try:
        F = lib.smsh_frames(h)
        R = np.full((F, 3, 3), np.nan)
        t = np.full((F, 3), np.nan)
        st = lib.smsh_motion(h, R.ctypes.data, t.ctypes.data, F)
        if st:
            msg = lib.smsh_last_error_message().decode()
            assert "\n" not in msg and "MOTION" in msg, msg
            return lib.smsh_status_name(st).decode()
        # a wrong frame count is a caller error, the buffers untouched
        assert lib.smsh_motion(h, R.ctypes.data, t.ctypes.data, F + 1) == 8
        assert lib.smsh_motion(h, None, None, F) == 0
        return R, t
    finally:
        lib.smsh_close(h)


def python_motion(data: bytes):
    """The Python decoder's motion: of the stream, or of a ghost stream's inner one."""
    try:
        tags = {tag for tag, _ in read_container(data)[1]}
        s = GhostDecoder(data).inner if SectionTag.GHOST in tags else ParsedStream(data)
        mv, off = s.section(SectionTag.MOTION)
        return decode_motion(mv, s.params.n_frames, base_offset=off)
    except FormatError as exc:
        return type(exc).__name__



@pytest.fixture(scope="module")
def streams() -> dict[str, bytes]:
    V, F = synthetic.bumpy_sphere(2, seed=3)
    anim = synthetic.bend_animation(V, F, frames=10, seed=3)
    X = anim.vertices
    rng = np.random.default_rng(5)
    # a clip that moves and turns: the motion is not the identity
    ang = np.linspace(0, 2.5, X.shape[0])
    Rz = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
                   for a in ang])
    moving = anim.__class__(np.einsum("fij,fvj->fvi", Rz, X) + rng.normal(size=(len(ang), 1, 3)),
                            anim.faces)
    extra = X[:, :2] + np.array([0.5, -0.25, 1.0])
    iso = anim.__class__(np.concatenate([X, extra], axis=1), anim.faces)
    coarse = synthetic.bend_animation(*synthetic.bumpy_sphere(2), frames=12, amount=0.8)
    refined = datasets.refine(coarse, levels=2, detail=1.0)
    recipes = {
        "predictive": (moving, {"clusters": 2, "bases": 40}),
        "spectral": (moving, {"tool": "spectral", "clusters": 2, "bases": 40}),
        "vertex_any_face_order": (moving, {"tool": "vertex", "any_face_order": True}),
        "isolated": (iso, {"clusters": 2, "bases": 30}),
        "ghost": (refined, {"ghost": 400, "tool": "vertex", "pca_step": 5e-4}),
    }
    return {k: encode(a, workers=1, **o) for k, (a, o) in recipes.items()}


@pytest.mark.parametrize("path", FIXTURES, ids=lambda p: p.name)
def test_the_fixtures_motion_is_the_pythons(lib, path):
    data = path.read_bytes()
    got, want = native_motion(lib, data), python_motion(data)
    assert not isinstance(want, str)
    assert same_bits(got, want)
    assert np.array_equal(want[0], Decoder(data).R) or SectionTag.GHOST in {
        t for t, _ in read_container(data)[1]}


@pytest.mark.parametrize("name", ["predictive", "spectral", "vertex_any_face_order",
                                  "isolated", "ghost"])
def test_encoded_streams_motion_is_the_pythons(lib, streams, name):
    data = streams[name]
    got, want = native_motion(lib, data), python_motion(data)
    assert not isinstance(got, str), got
    assert same_bits(got, want)
    if name != "ghost":
        d = Decoder(data)
        assert same_bits(got, (d.R, d.t))
    if name == "predictive":  # a real motion: the rotations are not all the identity
        assert np.abs(got[0] - np.eye(3)).max() > 0.5



@pytest.mark.parametrize("name", ["predictive", "isolated"])
def test_damaged_motion_gets_the_pythons_error_class(lib, streams, name):
    """Every byte of MOTION flipped (two bits each) behind a valid CRC."""
    data = streams[name]
    payload, off = section_of(data, SectionTag.MOTION)
    outcomes = set()
    for i in range(len(payload)):
        for bit in (i % 8, (i + 5) % 8):
            bad = flipped(data, off, len(payload), i, bit)
            got, want = native_motion(lib, bad), python_motion(bad)
            assert same_bits(got, want), (i, bit, got if isinstance(got, str) else "ok", want)
            outcomes.add(want if isinstance(want, str) else "ok")
    assert {"ok", "CorruptStreamError"} <= outcomes


def test_motion_cut_short_gets_the_pythons_error_class(lib, streams):
    """The MOTION payload cut at every length, or one byte longer."""
    data = streams["predictive"]
    payload, _ = section_of(data, SectionTag.MOTION)
    for n in [*range(len(payload)), len(payload) + 1]:
        cut = payload[:n] if n <= len(payload) else payload + b"\0"
        bad = with_section(data, SectionTag.MOTION, cut)
        got, want = native_motion(lib, bad), python_motion(bad)
        assert isinstance(want, str) and got == want, (n, got, want)
