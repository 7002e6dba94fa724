"""The add-on in a real Blender (Debian's 3.4 here), run headless: the zip that
`spectramesh blender-addon` writes is installed, a stream is imported and compared with
`spectramesh decode`, an armature-deformed cylinder made in Blender is exported and
decoded, and failures arrive as reports, not tracebacks; a PYTHONPATH Blender was started
with does not reach the command. The modal path of the File menu runs in a window under
Xvfb.

Skipped with a message where Blender (or xvfb-run) is absent; in CI (``CI`` set) a
missing Blender fails instead: `.ci/run` installs it.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from spectramesh import io, metrics
from spectramesh.cli.commands import main
from spectramesh.samples import synthetic

pytestmark = pytest.mark.blender

DRIVER = Path(__file__).with_name("blender_driver.py")
COMMAND = shutil.which("spectramesh", path=str(Path(sys.executable).parent))
IN_CI = bool(os.environ.get("CI"))


def _unavailable(message: str):
    if IN_CI:
        pytest.fail(f"{message} (CI is set: .ci/run should have installed it)")
    pytest.skip(message)


@pytest.fixture(scope="session")
def blender() -> str:
    exe = os.environ.get("SPECTRAMESH_BLENDER") or shutil.which("blender")
    if exe is None:
        _unavailable("Blender not found: install it (apt-get install blender) or set "
                     "SPECTRAMESH_BLENDER to test the Blender add-on")
    out = subprocess.run([exe, "-b", "--factory-startup", "--version"], capture_output=True,
                         text=True, timeout=120).stdout
    m = re.search(r"Blender (\d+)\.(\d+)", out)
    if m is None or (int(m[1]), int(m[2])) < (3, 4):
        pytest.skip(f"{exe} is not Blender >= 3.4 ({out.strip()[:60]!r})")
    if COMMAND is None:
        pytest.skip("the spectramesh command is not installed beside this Python")
    return exe


@pytest.fixture(scope="session")
def command(blender, tmp_path_factory) -> str:
    """The command the add-on runs: the one beside this Python. The add-on runs it without
    Blender's PYTHONPATH, so when these tests run with one (a checkout's ``src`` ahead of
    the installed spectramesh) a wrapper puts it back, as docs/blender.md shows, and
    Blender runs the code under test. The wrapper keeps a PYTHONPATH it is given after
    that one: what the add-on lets through still reaches the command."""
    path = os.environ.get("PYTHONPATH")
    if not path:
        return COMMAND
    wrapper = tmp_path_factory.mktemp("command") / "spectramesh"
    wrapper.write_text(f"#!/bin/sh\nPYTHONPATH={shlex.quote(path)}${{PYTHONPATH:+:$PYTHONPATH}}"
                       f' exec {shlex.quote(COMMAND)} "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


@pytest.fixture(scope="session")
def xvfb_run(blender) -> str:
    exe = shutil.which("xvfb-run")
    if exe is None:
        _unavailable("xvfb-run not found: install xvfb to test the add-on in a Blender "
                     "window (apt-get install xvfb xauth)")
    return exe


@pytest.fixture(scope="session")
def addon_zip(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("addon") / "spectramesh_blender.zip"
    assert main(["-q", "blender-addon", "-o", str(path)]) == 0
    return path


@pytest.fixture(scope="session")
def encoded(tmp_path_factory):
    """A small stream (162 vertices, 8 frames at 25 fps) and what `decode` makes of it."""
    d = tmp_path_factory.mktemp("stream")
    V, F = synthetic.bumpy_sphere(2)
    anim = synthetic.bend_animation(V, F, frames=8)
    anim.name, anim.fps = "Bendy ünï", 25.0
    io.write(d / "bend.npz", anim)
    cli("encode", d / "bend.npz", "-o", d / "bend.smsh", "--bases", "20", "--clusters", "2")
    cli("decode", d / "bend.smsh", "-o", d / "decoded.npz")
    return d / "bend.smsh", io.read(d / "decoded.npz")


def cli(*args) -> subprocess.CompletedProcess:
    proc = subprocess.run([COMMAND, *map(str, args)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc


def run_blender(blender, action: str, tmp_path: Path, zip_path: Path, *, command: str,
                window=None, flags=(), env=None, **args) -> tuple[dict, str]:
    """Run the driver in Blender (headless, or in a window under ``window`` = xvfb-run),
    with ``command`` set in the add-on's preferences and ``env`` added to the environment;
    return its result and Blender's console output."""
    out = tmp_path / f"{action}.json"
    user = tmp_path / "blender-user"  # the add-on is installed here, not in ~/.config
    env = {**os.environ, **(env or {}), "BLENDER_USER_SCRIPTS": str(user),
           "BLENDER_USER_CONFIG": str(user)}
    spec = json.dumps({"zip": str(zip_path), "command": command,
                       "out": str(out), **{k: str(v) if isinstance(v, Path) else v
                                           for k, v in args.items()}})
    if window is None:
        argv = [blender, "-b", "--factory-startup"]
    else:
        argv = [window, "-a", "-s", "-screen 0 1280x800x24", blender, "--factory-startup",
                *flags]
    argv += ["--python", str(DRIVER), "--", action, spec]
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    console = proc.stdout + proc.stderr
    assert proc.returncode == 0 and out.exists(), console[-4000:]
    return json.loads(out.read_text()), console


def y_up_to_z_up(X):
    """Blender's import convention for Forward -Z, Up Y (its OBJ and glTF importers')."""
    return np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1)


def diagonal(X) -> float:
    return float(np.linalg.norm(X.max(axis=(0, 1)) - X.min(axis=(0, 1))))


def check_import(r: dict, decoded, convert, start: int = 1) -> None:
    """The imported object against `spectramesh decode`: name, frames, rate, faces in
    order, and evaluated positions at the sampled frames within 1e-6 of the diagonal."""
    X = decoded.vertices
    assert r["name"] == "Bendy ünï"
    assert (r["frame_start"], r["frame_end"]) == (start, start + decoded.n_frames - 1)
    assert r["fps"] == pytest.approx(25.0)
    np.testing.assert_array_equal(np.array(r["faces"]), decoded.faces)
    assert np.allclose(r["matrix_world"], np.eye(4))
    assert len(r["positions"]) >= 4
    tol = 1e-6 * diagonal(X)
    for frame, flat in r["positions"].items():
        P = np.array(flat).reshape(-1, 3)
        assert P.shape == (decoded.n_vertices, 3)
        want = convert(X[int(frame) - start])
        assert np.abs(P - want).max() <= tol, frame
    moved = [np.abs(np.array(p).reshape(-1, 3) - convert(X[0])).max()
             for p in r["positions"].values()]
    assert max(moved) > 1e-2 * diagonal(X)  # the frames differ: the cache really plays


# --------------------------------------------------------------------------- import


def test_import_matches_decode(blender, command, addon_zip, encoded, tmp_path):
    stream = tmp_path / "bend.smsh"
    shutil.copy(encoded[0], stream)
    r, console = run_blender(blender, "import", tmp_path, addon_zip, command=command,
                             stream=stream)
    check_import(r, encoded[1], y_up_to_z_up)
    (mod,) = r["modifiers"]
    cache = tmp_path / "bend.smsh.pc2"
    assert mod["type"] == "MESH_CACHE" and Path(mod["filepath"]) == cache
    assert r["second_cache"] == mod["filepath"]  # the same stream shares its cache
    assert r["selected"] == [r["name"]]
    # The cache is a plain PC2 of the decoded frames, in the stream's own axes.
    back = io.read(cache, faces=encoded[1].faces)
    np.testing.assert_array_equal(back.vertices, encoded[1].vertices.astype(np.float32))
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".json") == [
        "bend.smsh", "bend.smsh.pc2", "blender-user"]
    assert "Traceback" not in console


def test_import_options(blender, command, addon_zip, encoded, tmp_path):
    stream = tmp_path / "bend.smsh"
    shutil.copy(encoded[0], stream)
    (tmp_path / "bend.smsh.pc2").write_bytes(b"someone else's file")
    caches = tmp_path / "caches"
    r, _ = run_blender(blender, "import", tmp_path, addon_zip, command=command, stream=stream,
                       options={
                           "axis_forward": "Y", "axis_up": "Z", "frame_start": 10,
                           "cache_dir": str(caches)})
    check_import(r, encoded[1], lambda X: X, start=10)  # Y forward, Z up: no conversion
    assert Path(r["modifiers"][0]["filepath"]) == caches / "bend.smsh.pc2"
    assert (tmp_path / "bend.smsh.pc2").read_bytes() == b"someone else's file"


# --------------------------------------------------------------------------- export


def test_export_armature_cylinder(blender, command, addon_zip, tmp_path):
    stream = tmp_path / "cyl.smsh"
    r, console = run_blender(blender, "export", tmp_path, addon_zip, command=command,
                             stream=stream, options={"bases": 24, "clusters": 2})
    assert r["frame_after"] == 3  # the scene's frame is given back
    info = json.loads(cli("info", stream, "--json").stdout)
    assert info["name"] == "Cylinder" and info["fps"] == 24.0
    assert len(info["clusters"]) == 2 and {c["bases"] for c in info["clusters"]} == {24}
    cli("decode", stream, "-o", tmp_path / "cyl.npz")
    decoded = io.read(tmp_path / "cyl.npz")
    # Blender's world positions (armature, then the object's animated location), in the
    # stream's Y-up axes: Blender's (x, y, z) is (x, z, -y) there.
    W = np.array(r["world"]).reshape(10, -1, 3)
    truth = np.stack([W[..., 0], W[..., 2], -W[..., 1]], axis=-1)
    assert decoded.vertices.shape == truth.shape == (10, 108, 3)
    np.testing.assert_array_equal(decoded.faces, np.array(r["faces"]))  # Blender's triangles
    assert np.abs(truth - truth[0]).max() > 0.2 * diagonal(truth)  # it really bends
    # Within the codec's error: encoding the same frames with the command directly.
    ref = truth.astype(np.float32).astype(np.float64)
    io.write(tmp_path / "truth.npz", io.Animation(ref, decoded.faces, fps=24.0))
    cli("encode", tmp_path / "truth.npz", "-o", tmp_path / "ref.smsh", "--bases", "24",
        "--clusters", "2")
    cli("decode", tmp_path / "ref.smsh", "-o", tmp_path / "ref.npz")
    expected = metrics.max_bbox(ref, io.read(tmp_path / "ref.npz").vertices)
    got = metrics.max_bbox(ref, decoded.vertices)
    assert got <= 1.1 * expected + 1e-3, (got, expected)
    assert metrics.kg_error(ref, decoded.vertices) < 10
    assert "Traceback" not in console


def test_export_quality_target_and_options_the_command_lists(blender, command, addon_zip,
                                                            tmp_path):
    """The Quality Target menu offers the --target-* options that `encode --help` lists;
    a target reaches the encoder, which meets it; a setting whose option the command
    lacks is refused with a message. The command here is the real one behind a wrapper
    that records its arguments and hides --target-bpvf and --rank from its help, as an
    older spectramesh would."""
    log = tmp_path / "argv.jsonl"
    fake = tmp_path / "spectramesh"
    fake.write_text(f"""#!{sys.executable}
import json, subprocess, sys
real, args = {command!r}, sys.argv[1:]
with open({str(log)!r}, "a") as fh:
    fh.write(json.dumps(args) + "\\n")
if "--help" in args:
    out = subprocess.run([real, *args], capture_output=True, text=True).stdout
    print("\\n".join(line for line in out.splitlines()
                    if "--target-bpvf" not in line and "--rank" not in line))
    sys.exit(0)
sys.exit(subprocess.call([real, *args]))
""")
    fake.chmod(0o755)
    ok, refused = tmp_path / "kg.smsh", tmp_path / "rank.smsh"
    r, console = run_blender(blender, "exports", tmp_path, addon_zip, command=str(fake),
                             exports=[
                                 {"stream": str(ok), "options": {
                                     "target": "kg", "target_value": 1.0,
                                     "extra_args": "--keyframe-bits 12"}},
                                 {"stream": str(refused), "options": {"rank": 2}}])
    assert r["targets"] == ["NONE", "kg", "lr", "lr-rel"]
    assert r["errors"][0] is None
    assert "encode has no --rank" in r["errors"][1] and not refused.exists()
    (encode,) = [a for a in map(json.loads, log.read_text().splitlines())
                 if "encode" in a and "--help" not in a]
    text = " ".join(encode)
    assert encode[0] == "--progress" and "--target-kg 1.0" in text
    assert text.endswith("--keyframe-bits 12") and "--clusters" not in text
    # The encoder met the target on what Blender evaluated.
    W = np.array(r["world"]).reshape(10, -1, 3)
    truth = np.stack([W[..., 0], W[..., 2], -W[..., 1]], axis=-1)
    cli("decode", ok, "-o", tmp_path / "kg.npz")
    assert metrics.kg_error(truth, io.read(tmp_path / "kg.npz").vertices) <= 1.0 * 1.01
    assert "Traceback" not in console


def test_topology_change_is_a_clear_message(blender, command, addon_zip, tmp_path):
    stream = tmp_path / "grow.smsh"
    r, console = run_blender(blender, "topology", tmp_path, addon_zip, command=command,
                             stream=stream)
    msg = r["error"]
    assert msg is not None
    assert "'Growing' changes topology over time" in msg
    assert "frame 1 has 108 vertices and 98 faces, frame 2 has" in msg
    assert "one connectivity" in msg and "(Build)" in msg
    assert not stream.exists()
    assert "Traceback" not in console


# --------------------------------------------------------------------------- errors


def test_command_errors_are_reports(blender, command, addon_zip, encoded, tmp_path):
    bad = tmp_path / "bad.smsh"
    bad.write_bytes(encoded[0].read_bytes()[:100])
    proc = subprocess.run([COMMAND, "decode", str(bad), "-o", str(tmp_path / "x.npz")],
                          capture_output=True, text=True)
    expected = proc.stderr.strip().removeprefix("spectramesh: error: ")
    r, console = run_blender(blender, "error", tmp_path, addon_zip, command=command,
                             stream=bad)
    assert r["error"].strip() == f"Error: spectramesh: {expected}"
    assert r["objects"] == []
    assert "Traceback" not in console

    r, console = run_blender(blender, "error", tmp_path, addon_zip, stream=encoded[0],
                             command=str(tmp_path / "no" / "spectramesh"))
    assert "does not exist or is not executable" in r["error"]
    assert "add-on preferences" in r["error"]
    assert "Traceback" not in console


# --------------------------------------------------------------------------- environment


def test_blenders_pythonpath_does_not_reach_the_command(blender, command, addon_zip,
                                                        encoded, tmp_path):
    """Blender started with the PYTHONPATH and PYTHONHOME of a studio launcher, set for
    Blender's own Python: the PYTHONPATH holds a scipy and a constriction that raise on
    import, which Blender never imports and the command needs to decode and encode, and
    PYTHONHOME is Blender's Python's home (not the command's, unless it is the same
    Python). The add-on runs the command without them: a stream imports and an armature
    exports as without them."""
    site = tmp_path / "launcher-site"
    for name in ("scipy", "constriction"):
        (site / name).mkdir(parents=True)
        (site / name / "__init__.py").write_text(
            f"raise ImportError('the {name} on the PYTHONPATH of Blender')\n")
    out = subprocess.run([blender, "-b", "--factory-startup", "--python-expr",
                          "import sys; print('PREFIX=' + sys.prefix)"],
                         capture_output=True, text=True, timeout=120).stdout
    home = re.search(r"^PREFIX=(.*)$", out, re.M)[1]
    env = {"PYTHONPATH": str(site), "PYTHONHOME": home}
    stream = tmp_path / "bend.smsh"
    shutil.copy(encoded[0], stream)
    r, console = run_blender(blender, "import", tmp_path, addon_zip, command=command,
                             env=env, stream=stream)
    assert r["python"] == {**env, "modules": []}  # Blender had them, did not use them
    check_import(r, encoded[1], y_up_to_z_up)
    assert "Traceback" not in console

    cyl = tmp_path / "cyl.smsh"
    r, console = run_blender(blender, "export", tmp_path, addon_zip, command=command,
                             env=env, stream=cyl, options={"bases": 24, "clusters": 2})
    assert r["python"] == {**env, "modules": []}
    cli("decode", cyl, "-o", tmp_path / "cyl.npz")
    decoded = io.read(tmp_path / "cyl.npz")
    W = np.array(r["world"]).reshape(10, -1, 3)
    truth = np.stack([W[..., 0], W[..., 2], -W[..., 1]], axis=-1)
    assert decoded.vertices.shape == truth.shape == (10, 108, 3)
    np.testing.assert_array_equal(decoded.faces, np.array(r["faces"]))
    assert metrics.kg_error(truth, decoded.vertices) < 10
    assert "Traceback" not in console


# --------------------------------------------------------------------------- a window


def test_modal_jobs_in_a_window(blender, command, xvfb_run, addon_zip, encoded, tmp_path):
    """From the File menu the operators run modal (status-bar progress, Blender stays
    responsive) with the results of the headless runs, and Esc cancels an export: the
    command is stopped, no file is written, the frame is given back."""
    stream = tmp_path / "bend.smsh"
    shutil.copy(encoded[0], stream)
    out, cancelled = tmp_path / "cyl.smsh", tmp_path / "cancelled.smsh"
    r, console = run_blender(
        blender, "gui", tmp_path, addon_zip, command=command, window=xvfb_run,
        flags=["--enable-event-simulate"], tasks=["import", "redo", "export", "cancel"],
        **{"import": {"stream": str(stream)}, "redo": {"stream": str(stream), "frame_start": 5},
           "export": {"stream": str(out), "options": {"bases": 24}},
           "cancel": {"stream": str(cancelled), "esc_after": 0.3}})
    imp, redo, exp, can = r["import"], r["redo"], r["export"], r["cancel"]
    assert imp["returned"] == ["RUNNING_MODAL"] and imp["finished"]
    check_import(imp, encoded[1], y_up_to_z_up)
    # Adjust Last Operation (redo with another start frame) runs to its end at once: the
    # registered operator must not be handed to a modal handler.
    assert redo["returned"] == ["FINISHED"]
    assert [o for o in redo["objects"] if o.startswith("Bendy")] == [imp["name"]]  # replaced
    check_import(redo, encoded[1], y_up_to_z_up, start=5)

    assert exp["returned"] == ["RUNNING_MODAL"] and exp["finished"]
    assert exp["frame_after"] == 3
    assert json.loads(cli("info", out, "--json").stdout)["vertices"] == 108

    assert can["returned"] == ["RUNNING_MODAL"] and can["esc"] is not None
    assert not can["registered"]  # cancelled, not finished
    assert can["frame_after"] == 3
    time.sleep(1)  # the add-on waits for the command to exit; nothing may appear later
    assert not cancelled.exists()
    assert [p.name for p in tmp_path.iterdir() if "cancelled" in p.name] == []
    assert "Traceback" not in console
