"""Conformance of ``libsmsh``'s frame decode (``smsh_decode_frames``, issue 21) with the
Python decoder, through :mod:`spectramesh.codec.native` (ctypes) and through
``smsh-decode -o OUT.f64|.pc2|.mdd``.

The corpus: the frozen fixtures, every stream of ``test_native``'s recipes (every tool,
both connectivity methods, the decoder flags, isolated vertices with frame times and a
name, ghost streams) and a few more (several clusters of every tool, a ghost stream whose
inner stream has key-frames). On each: the same faces, times, fps and name exactly, the
positions within 1e-6 of the frame's bounding-box diagonal in every frame, and a middle
range (random access) equal to the full decode's rows. Every truncated prefix of three
small streams and every file of the fuzz corpus and crashes is refused by both decoders
with the same error class, and by ``smsh-decode`` with the exit code of ``spectramesh
decode``, never a signal.

Skipped when libsmsh is not built (a failure under ``CI``: tests/native_lib.py), and when
the library has no ``smsh_decode_frames`` yet (a build from before the frame decode).
The ``--engine`` command-line tests that need no library always run.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys

import numpy as np
import pytest

from native_lib import (
    FIXTURES,
    LIB,
    ROOT,
    flipped,
    load_library,
    requires_lib,
    section_of,
    with_section,
)
from spectramesh import errors, io
from spectramesh.bitstream import SectionTag
from spectramesh.cli.commands import main
from spectramesh.codec import decode, decode_frames, encode
from spectramesh.codec import native as nat
from spectramesh.errors import SpectrameshError
from spectramesh.samples import synthetic
from test_native import RECIPES, _frozen, _refined, _with_extras

SMSH_DECODE = LIB.parent / "smsh-decode"
FUZZ = sorted((ROOT / "tests" / "fuzz" / "crashes").glob("*.smsh")) + sorted(
    (ROOT / "tests" / "fuzz" / "corpus").glob("*.smsh"))
#: the tolerance of issue 21: of the bounding-box diagonal, in every frame
TOL = 1e-6

#: more than test_native's: several clusters of each tool, a ghost stream with inner
#: key-frames (a spectral inner stream)
MORE = {
    "spectral_3_clusters": ("frozen", {"tool": "spectral", "clusters": 3, "bases": 30}),
    "predictive_4_clusters": ("frozen", {"clusters": 4, "bases": 24}),
    "ghost_spectral": ("refined", {"ghost": 400, "clusters": 2, "bases": 30}),
    "bend_bumpy_torus": ("torus", {"clusters": 2, "bases": 30, "any_face_order": True}),
}


def _has_frames() -> bool:
    if not LIB.is_file():
        return False
    return hasattr(ctypes.CDLL(str(LIB)), "smsh_decode_frames")


#: the mark of the tests that decode frames with libsmsh (after ``requires_lib``)
requires_frames = pytest.mark.skipif(
    LIB.is_file() and not _has_frames(),
    reason=f"{LIB} has no smsh_decode_frames yet (a libsmsh from before the frame decode "
    "of issue 21: merge main and `make native`)")


@pytest.fixture(scope="module")
def native():
    """:mod:`spectramesh.codec.native` on the library of tests/native_lib.py."""
    load_library()  # skips a sanitizer build without its LD_PRELOAD
    old = os.environ.get(nat.ENV)
    os.environ[nat.ENV] = str(LIB)
    assert nat.why_unavailable() is None, nat.why_unavailable()
    yield nat
    if old is None:
        os.environ.pop(nat.ENV, None)
    else:
        os.environ[nat.ENV] = old


@pytest.fixture(scope="module")
def corpus() -> dict[str, bytes]:
    """name -> stream: the fixtures, test_native's recipes and :data:`MORE`."""
    anims = {"frozen": _frozen()}
    anims["extras"] = _with_extras(anims["frozen"])
    anims["refined"] = _refined()
    V, F = synthetic.torus(24, 12)
    anims["torus"] = synthetic.bend_animation(V, F, frames=8, seed=5)
    out = {f"fixture_{p.stem}": p.read_bytes() for p in FIXTURES}
    for name, (a, opts) in {**RECIPES, **MORE}.items():
        out[name] = encode(anims[a], workers=1, **opts)
    return out


def _python(data: bytes, **kw):
    """The Python decoder's animation, or its error class name."""
    try:
        return decode(data, workers=1, engine="python", **kw)
    except SpectrameshError as exc:
        return type(exc).__name__


def _native(native, data: bytes, **kw):
    try:
        return native.decode(data, **kw)
    except SpectrameshError as exc:
        return type(exc).__name__


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Positions within TOL of each frame's bounding-box diagonal (of ``a``)."""
    assert a.shape == b.shape, f"{what}: shapes {a.shape} {b.shape}"
    diag = np.linalg.norm(a.max(axis=1) - a.min(axis=1), axis=1)  # per frame
    err = np.abs(a - b).max(axis=(1, 2))
    bad = np.flatnonzero(~(err <= TOL * np.maximum(diag, 1e-300)))
    assert bad.size == 0, (f"{what}: frame {bad[0]} off by {err[bad[0]]:.3g}, diagonal "
                           f"{diag[bad[0]]:.3g}")


def smsh_decode(*args: str, data: bytes | None = None) -> subprocess.CompletedProcess:
    res = subprocess.run([str(SMSH_DECODE), *args], input=data, capture_output=True,
                         timeout=120)
    assert 0 <= res.returncode < 128, f"smsh-decode died: {res.returncode} {res.stderr!r}"
    if res.returncode:
        err = res.stderr.decode()
        assert err.startswith("smsh-decode: error: ") and err.count("\n") == 1, err
    return res


def _f64(path, n_vertices: int) -> np.ndarray:
    return np.fromfile(path, dtype="<f8").reshape(-1, n_vertices, 3)


# --------------------------------------------------------------------------- valid streams


@requires_lib
@requires_frames
@pytest.mark.parametrize("name", [f"fixture_{p.stem}" for p in FIXTURES] + list(RECIPES)
                         + list(MORE))
def test_both_decoders_agree(name, corpus, native, tmp_path):
    data = corpus[name]
    py, nt = decode(data, workers=1, engine="python"), native.decode(data)
    np.testing.assert_array_equal(nt.faces, py.faces)
    assert nt.faces.dtype == np.int64 and nt.vertices.dtype == np.float64
    assert (nt.name, nt.fps) == (py.name, py.fps)
    if py.times is None:
        assert nt.times is None
    else:
        np.testing.assert_array_equal(nt.times, py.times)
    _close(py.vertices, nt.vertices, name)
    # the command line: the whole clip as raw float64
    path = tmp_path / "all.f64"
    (tmp_path / "in.smsh").write_bytes(data)
    smsh_decode(str(tmp_path / "in.smsh"), "-o", str(path))
    _close(py.vertices, _f64(path, py.n_vertices), f"{name} (smsh-decode .f64)")
    # random access: a middle range is the full decode's rows
    n = py.n_frames
    a, b = n // 3, max(n // 3 + 1, 2 * n // 3)
    part = native.decode(data, frames=slice(a, b))
    np.testing.assert_allclose(part.vertices, nt.vertices[a:b], rtol=0,
                               atol=1e-9 * float(np.ptp(py.vertices)))
    smsh_decode(str(tmp_path / "in.smsh"), "-o", str(tmp_path / "mid.f64"), "--frames",
                f"{a}:{b}")
    np.testing.assert_allclose(_f64(tmp_path / "mid.f64", py.n_vertices), nt.vertices[a:b],
                               rtol=0, atol=1e-9 * float(np.ptp(py.vertices)))
    # frames out of order and repeated, one at a time (the streaming entry)
    order = [n - 1, 0, n // 2, n // 2]
    got = dict(native.decode_frames(data, order))
    for f in order:
        _close(py.vertices[f:f + 1], got[f][None], f"{name} frame {f} streamed")


@requires_lib
@requires_frames
@pytest.mark.parametrize("name", ["isolated_metadata", "ghost_vertex", "spectral_pca"])
@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_point_caches_are_those_of_spectramesh_decode(name, ext, corpus, native, tmp_path,
                                                      ):
    """The header byte for byte (times, fps, counts), the positions float32 of the same
    decode as `spectramesh decode --engine native` (and close to the Python's)."""
    src = tmp_path / "in.smsh"
    src.write_bytes(corpus[name])
    ours, py_out, py_nat = (tmp_path / f"{k}.{ext}" for k in ("c", "python", "native"))
    for frames in ([], ["--frames", "2:-3"]):
        for p in (ours, py_out, py_nat):
            p.unlink(missing_ok=True)
        smsh_decode(str(src), "-o", str(ours), *frames)
        assert main(["-q", "decode", str(src), "-o", str(py_out), "--engine", "python",
                     *frames]) == 0
        assert main(["-q", "decode", str(src), "-o", str(py_nat), "--engine", "native",
                     *frames]) == 0
        a, b, c = ours.read_bytes(), py_out.read_bytes(), py_nat.read_bytes()
        assert len(a) == len(b) == len(c)
        head = 32 if ext == "pc2" else 8 + 4 * int.from_bytes(b[:4], "big")
        assert a[:head] == b[:head] == c[:head]
        assert a == c  # the same library's decode, rounded to float32 once
        dt = "<f4" if ext == "pc2" else ">f4"
        A = np.frombuffer(a[head:], dtype=dt).astype(np.float64)
        B = np.frombuffer(b[head:], dtype=dt).astype(np.float64)
        assert np.abs(A - B).max() <= 1e-5 * max(1.0, np.abs(B).max())


@requires_lib
@requires_frames
def test_the_engine_reaches_the_python_api(corpus, native):
    data = corpus["predictive"]
    a = decode(data, engine="native")
    b = decode(data, engine="auto")
    np.testing.assert_array_equal(a.vertices, b.vertices)
    c = dict(decode_frames(data, [3], engine="native"))
    np.testing.assert_array_equal(c[3], a.vertices[3])


# --------------------------------------------------------------------------- malformed


def _same_refusal(native, data: bytes, what: str) -> str:
    """Both decoders give the same outcome on ``data`` (an error class, or positions that
    agree); smsh-decode exits with `spectramesh decode`'s code. Returns the outcome."""
    py = _python(data)
    nt = _native(native, data)
    if isinstance(py, str) or isinstance(nt, str):
        said = [x if isinstance(x, str) else "decoded" for x in (py, nt)]
        assert nt == py, f"{what}: python {said[0]}, native {said[1]}"
        outcome = py
    else:
        np.testing.assert_array_equal(nt.faces, py.faces)
        _close(py.vertices, nt.vertices, what)
        outcome = "ok"
    return outcome


def _exit_code(name: str) -> int:
    return 0 if name == "ok" else getattr(errors, name).exit_code


@requires_lib
@requires_frames
@pytest.mark.parametrize("name", ["vertex_pca_any_face_order", "predictive",
                                  "isolated_metadata"])
def test_every_truncated_prefix_is_refused_alike(name, corpus, native, tmp_path):
    data = corpus[name]
    src = tmp_path / "cut.smsh"
    for n in range(len(data)):
        cut = data[:n]
        got = _same_refusal(native, cut, f"{name} prefix {n}")
        assert got != "ok"
        # the command line on every other prefix of the first stream, every tenth of the
        # others, and on each of the last 40
        if n % (2 if name == "vertex_pca_any_face_order" else 10) == 0 or n > len(data) - 40:
            src.write_bytes(cut)
            res = smsh_decode(str(src), "-o", str(tmp_path / "x.f64"), "-f")
            assert res.returncode == _exit_code(got), (n, res.stderr)
            assert res.stderr.decode().split(": ")[2] == got
            assert not (tmp_path / "x.f64").exists()


@requires_lib
@requires_frames
@pytest.mark.parametrize("name", ["predictive", "spectral_pca", "isolated_vertex_pca"])
def test_damaged_payloads_behind_valid_crcs_are_judged_alike(name, corpus, native):
    """What the frame decode itself reads (connectivity, key-frames, motion,
    coefficients) cut short and bit-flipped with the CRC re-sealed: the same error class,
    or positions that agree."""
    data = corpus[name]
    rng = np.random.default_rng(7)
    outcomes = set()
    for tag in (SectionTag.CONNECTIVITY, SectionTag.KEYFRAMES, SectionTag.MOTION,
                SectionTag.COEFFICIENTS):
        payload, off = section_of(data, tag)
        for n in sorted({0, len(payload) // 2, max(0, len(payload) - 1)}):
            outcomes.add(_same_refusal(native, with_section(data, tag, payload[:n]),
                                       f"{tag.name} cut at {n}"))
        for i in rng.choice(len(payload), size=min(len(payload), 4), replace=False):
            bit = int(rng.integers(8))
            outcomes.add(_same_refusal(native, flipped(data, off, len(payload), int(i), bit),
                                       f"{tag.name} byte {i} bit {bit}"))
    assert outcomes - {"ok"}, outcomes


@requires_lib
@requires_frames
@pytest.mark.parametrize("path", FUZZ, ids=[p.name for p in FUZZ])
def test_fuzz_files_are_judged_alike(path, native, tmp_path):
    data = path.read_bytes()
    got = _same_refusal(native, data, path.name)
    res = smsh_decode(str(path), "-o", str(tmp_path / "x.f64"))
    assert res.returncode == _exit_code(got), res.stderr
    assert (tmp_path / "x.f64").exists() == (got == "ok")
    assert [p.name for p in tmp_path.iterdir()] == (["x.f64"] if got == "ok" else [])


# --------------------------------------------------------------------------- the command


@requires_lib
@requires_frames
def test_smsh_decode_options_are_spectramesh_decodes(corpus, native, tmp_path, capsys,
                                                     ):
    """--frames syntax, limits, existing outputs, unknown formats: the exit codes of
    `spectramesh decode`."""
    src = tmp_path / "in.smsh"
    src.write_bytes(corpus["predictive"])
    out = tmp_path / "o.pc2"

    def both(*args: str) -> int:
        out.unlink(missing_ok=True)
        (tmp_path / "p.pc2").unlink(missing_ok=True)
        ours = smsh_decode(str(src), "-o", str(out), *args).returncode
        theirs = main(["-q", "decode", str(src), "-o", str(tmp_path / "p.pc2"),
                       "--engine", "python", *args])
        capsys.readouterr()
        assert ours == theirs, args
        return ours

    assert both("--frames", "1:2:3") == 2
    assert both("--frames", "x") == 2
    assert both("--frames", "8:2") == 2  # no frame selected
    assert both("--frames", "-3:") == 2  # argparse: -3: is an option, not a value
    assert both("--frames=-3:") == 0
    assert both("--frames", "-3") == 0
    assert both("--frames", "4") == 0
    assert both("--frames", ":100") == 0
    assert both("--max-vertices", "10") == 6
    assert both("--max-vertices", "x") == 2
    assert both("--max-memory", "1K") == 6
    assert both("--max-memory", "lots") == 2
    assert both("--max-memory", "1K", "--max-vertices", "1000000") == 6
    assert both("--no-limits", "--max-vertices", "10") == 6
    assert both("--no-limits") == 0
    out.write_bytes(b"keep")
    assert smsh_decode(str(src), "-o", str(out)).returncode == 2
    assert out.read_bytes() == b"keep"
    assert smsh_decode(str(src), "-o", str(out), "-f").returncode == 0
    assert out.read_bytes()[:11] == b"POINTCACHE2"
    assert smsh_decode(str(src), "-o", str(tmp_path / "o.obj")).returncode == 2
    assert smsh_decode(str(src), "-o", str(tmp_path / "nowhere" / "o.f64")).returncode == 2
    assert smsh_decode(str(tmp_path / "absent.smsh"), "-o", str(out), "-f").returncode == 3
    res = smsh_decode("-", "-o", str(tmp_path / "stdin.f64"), data=corpus["predictive"])
    assert res.returncode == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.smsh", "o.pc2", "p.pc2",
                                                          "stdin.f64"]


def test_engine_native_without_the_library_is_a_usage_error(tmp_path, monkeypatch, capsys):
    """Runs without libsmsh too: the message says how to build it."""
    monkeypatch.setenv(nat.ENV, str(tmp_path / "no-libsmsh.so"))
    V, F = synthetic.bumpy_sphere(1)
    data = encode(synthetic.bend_animation(V, F, frames=3), clusters=1, bases=10, workers=1)
    (tmp_path / "w.smsh").write_bytes(data)
    assert main(["decode", str(tmp_path / "w.smsh"), "--engine", "native"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "make native" in err and nat.ENV in err
    assert not (tmp_path / "w.npz").exists()
    assert main(["-q", "decode", str(tmp_path / "w.smsh"), "--json"]) == 0  # auto: python
    assert '"engine": "python"' in capsys.readouterr().out
    with pytest.raises(Exception, match="make native"):
        decode(data, engine="native")
    with pytest.raises(Exception, match="engine must be one of"):
        decode(data, engine="fast")
    # the CLI writes the .npz frame by frame (decode_frames): decode()'s frames to rounding
    np.testing.assert_allclose(io.read(tmp_path / "w.npz").vertices,
                               decode(data, engine="auto").vertices, rtol=0, atol=1e-13)


def test_engine_auto_finds_the_source_build_and_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(nat.ENV, raising=False)
    expect = ROOT / "native" / "build" / "libsmsh.so"
    assert nat.SOURCE_BUILD == expect
    if expect.is_file():
        assert nat.library_path() == expect
    monkeypatch.setenv(nat.ENV, str(tmp_path / "nope.so"))
    assert nat.library_path() is None and not nat.available()
    assert "is not a file" in nat.why_unavailable()
    bogus = tmp_path / "libbogus.so"
    bogus.write_bytes(b"not a library")
    monkeypatch.setenv(nat.ENV, str(bogus))
    assert "cannot be loaded" in nat.why_unavailable()


def test_decode_help_stays_light_with_the_engine_option():
    """``--version`` and ``decode --help`` load neither numpy nor ctypes' library."""
    code = ("import sys; from spectramesh.cli.commands import main\n"
            "try: main(['decode', '--help'])\nexcept SystemExit: pass\n"
            "print('numpy' in sys.modules, 'spectramesh.codec.native' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert "--engine" in res.stdout
    assert res.stdout.strip().splitlines()[-1] == "False False"


def test_python_ghost_decode_of_some_frames_keeps_their_times():
    a = _refined()
    a = type(a)(a.vertices, a.faces, times=0.05 * np.arange(a.n_frames))
    data = encode(a, workers=1, ghost=400, tool="vertex", pca_step=5e-4)
    np.testing.assert_array_equal(decode(data, frames=slice(5, 7), engine="python").times,
                                  a.times[5:7])
