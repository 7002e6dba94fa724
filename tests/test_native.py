"""Conformance of the native decoder (``native/``, issue 21) with the Python decoder.

What ``libsmsh`` does today: the container, the sections that describe a stream (PARAMS,
CLUSTERS, TOOLS, ISOLATED, METADATA, GHOST) and the decoder limits. So the comparison is
with :func:`spectramesh.codec.stream_info` and ``spectramesh info --json``, which read
exactly those: ``smsh-decode --info`` must print the same JSON, byte for byte, on every
stream the Python encoder writes (the frozen fixtures, every tool, both connectivity
methods, isolated vertices, metadata, ghost streams), and refuse every malformed stream
with the same error class and exit code (4), never crashing.

Skipped when ``native/build/smsh-decode`` is absent (``make native``); ``SMSH_DECODE``
names another build (``make native-asan`` runs these tests on the sanitizer build).
"""

from __future__ import annotations

import json
import os
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from spectramesh import Animation
from spectramesh.bitstream import read_container, write_container
from spectramesh.cli.base import json_default
from spectramesh.cli.commands import main
from spectramesh.codec import encode, stream_info
from spectramesh.errors import FormatError
from spectramesh.samples import datasets, synthetic

ROOT = Path(__file__).resolve().parents[1]
NATIVE = Path(os.environ.get("SMSH_DECODE", ROOT / "native" / "build" / "smsh-decode"))
FIXTURES = sorted((ROOT / "tests" / "fixtures").glob("*.smsh"))
FUZZ = sorted((ROOT / "tests" / "fuzz" / "crashes").glob("*.smsh")) + sorted(
    (ROOT / "tests" / "fuzz" / "corpus").glob("*.smsh"))

_SHOWN = NATIVE.relative_to(ROOT) if NATIVE.is_relative_to(ROOT) else NATIVE
if not NATIVE.is_file() and os.environ.get("CI"):
    # .ci/run builds it before `make test`: a missing build there is a failure, not a skip
    raise RuntimeError(f"the native decoder is not built in CI ({_SHOWN} absent: .ci/run "
                       "runs `make native` first)")
pytestmark = pytest.mark.skipif(
    not NATIVE.is_file(),
    reason=f"the native decoder is not built ({_SHOWN} absent: `make native`)")


# --------------------------------------------------------------------------- streams


def _frozen() -> Animation:
    """The animation of the frozen fixtures (162 vertices, 10 frames)."""
    V, F = synthetic.bumpy_sphere(2, seed=3)
    return synthetic.bend_animation(V, F, frames=10, seed=3)


def _with_extras(anim: Animation) -> Animation:
    """Two vertices on no triangle (an ISOLATED section), frame times and a name that
    JSON has to escape."""
    X = anim.vertices
    extra = X[:, :2] + np.array([0.5, -0.25, 1.0])
    times = 0.04 * np.arange(X.shape[0]) + 0.001 * np.arange(X.shape[0]) ** 2
    return Animation(np.concatenate([X, extra], axis=1), anim.faces, times=times,
                     name='bënd "☃"\t\U0001f600 \x7f')


def _refined() -> Animation:
    """test_ghost's mesh: a 162-vertex bending sphere Loop-refined twice (2562 vertices)."""
    V, F = synthetic.bumpy_sphere(2)
    coarse = synthetic.bend_animation(V, F, frames=12, amount=0.8)
    return datasets.refine(coarse, levels=2, detail=1.0)


#: name -> (animation, encoder options): every tool, both connectivity methods, the
#: decoder flags, isolated vertices with metadata, and ghost streams.
RECIPES = {
    "predictive": ("frozen", {"clusters": 2, "bases": 40}),
    "predictive_options": ("frozen", {"clusters": 3, "bases": 30, "keyframe": "average",
                                      "mass": "barycentric", "decoder": 3, "step_tilt": 0.5}),
    "predictive_lowpass": ("frozen", {"clusters": 2, "bases": 40, "decoder": 0}),
    "spectral_pca": ("frozen", {"tool": "spectral", "clusters": 2, "bases": 40}),
    "spectral_pca_shape": ("frozen", {"tool": "spectral", "clusters": 2, "bases": 40,
                                      "rank": 4, "layout": "shape"}),
    "vertex_pca": ("frozen", {"tool": "vertex"}),
    "vertex_pca_any_face_order": ("frozen", {"tool": "vertex", "any_face_order": True}),
    "predictive_any_face_order": ("frozen", {"clusters": 2, "bases": 40,
                                             "any_face_order": True}),
    "target_kg": ("frozen", {"target_kg": 1.0}),
    "isolated_metadata": ("extras", {"clusters": 2, "bases": 30}),
    "isolated_vertex_pca": ("extras", {"tool": "vertex"}),
    "ghost_vertex": ("refined", {"ghost": 400, "tool": "vertex", "pca_step": 5e-4}),
    "ghost_any_face_order": ("refined", {"ghost": 400, "tool": "vertex", "pca_step": 5e-4,
                                         "any_face_order": True}),
}


@pytest.fixture(scope="module")
def streams() -> dict[str, bytes]:
    """The streams of :data:`RECIPES`, encoded once."""
    anims = {"frozen": _frozen()}
    anims["extras"] = _with_extras(anims["frozen"])
    anims["refined"] = _refined()
    return {name: encode(anims[a], workers=1, **opts) for name, (a, opts) in RECIPES.items()}


# --------------------------------------------------------------------------- the two sides


def native(args: list[str], data: bytes | None = None) -> subprocess.CompletedProcess:
    """Run smsh-decode (bytes on stdin when ``data`` is given)."""
    return subprocess.run([str(NATIVE), *args], input=data, capture_output=True, timeout=120)


def native_outcome(data: bytes) -> tuple[str, dict | None]:
    """``("ok", info)`` or ``(error class, None)`` from ``smsh-decode --info -``; checks
    the exit code and the one-line message on the way."""
    res = native(["--info", "-"], data)
    assert 0 <= res.returncode < 128, f"smsh-decode crashed: {res.returncode} {res.stderr!r}"
    if res.returncode == 0:
        info = json.loads(res.stdout)
        assert info.pop("path") == "-" and info.pop("format") == "smsh"
        return "ok", info
    err = res.stderr.decode()
    assert res.returncode == 4, err
    assert err.startswith("smsh-decode: error: ") and err.count("\n") == 1, err
    return err.split(": ")[2], None


def python_outcome(data: bytes) -> tuple[str, dict | None]:
    """``("ok", info)`` or ``(error class, None)`` from :func:`stream_info`."""
    try:
        info = stream_info(data)
    except FormatError as exc:
        return type(exc).__name__, None
    return "ok", json.loads(json.dumps(info, default=json_default))


def python_info_text(path: Path, capsys, option: str = "--json") -> str:
    """What ``spectramesh info PATH --json`` (or ``--pretty``) prints."""
    capsys.readouterr()
    assert main(["info", str(path), option]) == 0
    return capsys.readouterr().out


def check_same(data: bytes, what: str) -> str:
    """The two decoders agree on ``data``; returns the outcome."""
    py, nat = python_outcome(data), native_outcome(data)
    assert nat[0] == py[0], f"{what}: python {py[0]}, native {nat[0]}"
    assert nat[1] == py[1], what
    return py[0]


# --------------------------------------------------------------------------- valid streams


@pytest.mark.parametrize("path", FIXTURES, ids=[p.stem for p in FIXTURES])
def test_info_of_the_frozen_fixtures_is_spectramesh_info(path, capsys):
    res = native(["--info", str(path)])
    assert res.returncode == 0, res.stderr
    assert res.stdout.decode() == python_info_text(path, capsys)
    res = native(["--info", "--pretty", str(path)])
    assert res.returncode == 0, res.stderr
    assert res.stdout.decode() == python_info_text(path, capsys, "--pretty")


@pytest.mark.parametrize("name", list(RECIPES))
def test_info_of_encoded_streams_is_spectramesh_info(name, streams, tmp_path, capsys):
    path = tmp_path / f"{name}.smsh"
    path.write_bytes(streams[name])
    res = native(["--info", str(path)])
    assert res.returncode == 0, res.stderr
    assert res.stdout.decode() == python_info_text(path, capsys)


def test_the_recipes_cover_what_they_claim(streams):
    """Every tool, a ghost stream, isolated vertices, frame times, both connectivity
    methods (so that the comparisons above mean what they say)."""
    infos = {n: stream_info(d) for n, d in streams.items()}
    tools = {c["tool"] for i in infos.values() for c in i["clusters"]}
    assert tools == {"predictive", "spectral_pca", "vertex_pca"}
    assert "ghost" in infos["ghost_vertex"]
    assert "ISOLATED" in infos["isolated_metadata"]["sections"]
    assert infos["isolated_metadata"]["name"].startswith("bënd")
    layouts = {c.get("layout") for i in infos.values() for c in i["clusters"]}
    assert {"trajectory", "shape"} <= layouts
    conn = [bytes(read_container(d)[1][1][1][:1]) for d in streams.values()]
    assert {b"\x01", b"\x02"} <= set(conn)


@pytest.mark.parametrize("path", FUZZ, ids=[p.name for p in FUZZ])
def test_fuzz_files_give_the_same_outcome(path):
    check_same(path.read_bytes(), path.name)


# --------------------------------------------------------------------------- malformed


def test_every_truncated_prefix_is_refused_alike(streams):
    data = streams["vertex_pca_any_face_order"]
    for n in range(len(data)):
        assert check_same(data[:n], f"prefix {n}") != "ok"


@pytest.mark.parametrize("name", ["predictive", "isolated_metadata", "ghost_vertex"])
def test_bit_flips_are_refused_alike(name, streams):
    """Flips anywhere (mostly checksum errors), in the header and section heads."""
    data = streams[name]
    rng = np.random.default_rng(21)
    positions = sorted(set(range(26 + 12)) | set(rng.integers(0, len(data), 40).tolist()))
    for i in positions:
        for bit in (0, 7):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            assert check_same(bytes(bad), f"byte {i} bit {bit}") != "ok"


def _payloads(data: bytes):
    header, sections = read_container(data)
    return header, [(tag, bytes(mv), off) for (tag, mv), off in zip(sections, header.offsets,
                                                                     strict=True)]


def _refresh_crc(buf: bytearray, payload_at: int, size: int) -> None:
    """Rewrite the CRC of the section whose payload starts at ``payload_at``."""
    head = bytes(buf[payload_at - 12:payload_at - 4])
    crc = zlib.crc32(bytes(buf[payload_at:payload_at + size]), zlib.crc32(head))
    buf[payload_at - 4:payload_at] = crc.to_bytes(4, "little")


#: the sections libsmsh parses (GHOST: its fields before the blobs)
_PARSED = {"PARAMS", "CLUSTERS", "TOOLS", "ISOLATED", "METADATA", "GHOST"}


@pytest.mark.parametrize("name", ["predictive", "spectral_pca", "vertex_pca",
                                  "isolated_metadata", "ghost_vertex"])
def test_payload_damage_behind_valid_crcs_is_judged_alike(name, streams):
    """Every byte of the parsed sections flipped (two bits each), the CRC made right: the
    payload readers themselves must agree, error class or accepted value by value."""
    data = streams[name]
    _, sections = _payloads(data)
    outcomes = set()
    for tag, payload, off in sections:
        if tag.name not in _PARSED:
            continue
        span = range(min(len(payload), 80))
        for i in span:
            for bit in (i % 8, (i + 3) % 8):
                bad = bytearray(data)
                bad[off + i] ^= 1 << bit
                _refresh_crc(bad, off, len(payload))
                outcomes.add(check_same(bytes(bad), f"{tag.name} byte {i} bit {bit}"))
    assert {"ok", "CorruptStreamError"} <= outcomes


@pytest.mark.parametrize("name", ["predictive", "spectral_pca", "isolated_metadata",
                                  "ghost_vertex"])
def test_payloads_cut_short_are_judged_alike(name, streams):
    """Each parsed section's payload cut at every length (the container rebuilt around it,
    so the cut shows in the payload reader, not in the container)."""
    data = streams[name]
    _, sections = _payloads(data)
    for j, (tag, payload, _) in enumerate(sections):
        if tag.name not in _PARSED:
            continue
        for n in range(min(len(payload), 120)):
            parts = [(t, p if k != j else p[:n]) for k, (t, p, _) in enumerate(sections)]
            bad = write_container(None, parts)
            assert check_same(bad, f"{tag.name} cut at {n}") != "ok"


def test_the_command_line(tmp_path):
    """Usage errors exit 2, a missing file 3, a help text 0; the exit codes of
    ``spectramesh decode``."""
    assert native(["--help"]).returncode == 0
    assert native([]).returncode == 2
    assert native(["--info", "--bogus", "x.smsh"]).returncode == 2
    res = native(["--info", str(tmp_path / "absent.smsh")])
    assert res.returncode == 3 and b"no such file" in res.stderr
    assert native(["--info", str(tmp_path)]).returncode == 3
    res = native([str(FIXTURES[0])])  # no -o: said which outputs it writes
    assert res.returncode == 2 and b"-o OUT.pc2|OUT.mdd|OUT.f64" in res.stderr
