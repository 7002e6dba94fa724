"""The Blender add-on's parts that run without Blender: the zip that `spectramesh
blender-addon` writes, the files it exchanges with the command (read and written without
numpy), and how it runs the command and reads its progress and errors. The add-on in a
real Blender is tested in test_blender.py."""

from __future__ import annotations

import ast
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from array import array
from pathlib import Path

import numpy as np
import pytest

import spectramesh
from spectramesh import io
from spectramesh.animation import Animation
from spectramesh.blender import ADDON_MODULE, MIN_BLENDER, addon_sources, bl_info
from spectramesh.blender.addon import files, runner
from spectramesh.blender.addon.runner import CommandError
from spectramesh.cli.commands import main
from spectramesh.samples import synthetic

COMMAND = shutil.which("spectramesh", path=str(Path(sys.executable).parent))


@pytest.fixture
def command() -> str:
    if COMMAND is None:
        pytest.skip("the spectramesh command is not installed beside this Python")
    return COMMAND


@pytest.fixture
def anim():
    V, F = synthetic.bumpy_sphere(1)
    a = synthetic.bend_animation(V, F, frames=5)
    a.name, a.fps = "Bend ü", 25.0
    return a


# --------------------------------------------------------------------------- the zip


def test_blender_addon_writes_installable_zip(tmp_path, capsys):
    out = tmp_path / "spectramesh_blender.zip"
    assert main(["blender-addon", "-o", str(out)]) == 0
    assert "Blender >= 3.4" in capsys.readouterr().err
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        assert z.testzip() is None
        init = z.read(f"{ADDON_MODULE}/__init__.py")
    # One top folder, the module Blender enables, with every source file of the add-on.
    assert sorted(names) == sorted(f"{ADDON_MODULE}/{n}" for n in addon_sources())
    assert {"__init__.py", "operators.py", "runner.py", "files.py"} <= set(addon_sources())
    # Blender reads bl_info without running the module: it must be a literal.
    info = next(ast.literal_eval(n.value) for n in ast.parse(init).body
                if isinstance(n, ast.Assign) and n.targets[0].id == "bl_info")
    assert info == bl_info()
    assert tuple(info["blender"]) == MIN_BLENDER == (3, 4, 0)
    assert ".".join(map(str, info["version"])) == spectramesh.__version__
    assert info["category"] == "Import-Export"
    # Every module parses as Python 3.10 (Blender 3.4's own Python): no newer syntax.
    for name, src in addon_sources().items():
        ast.parse(src, name, feature_version=(3, 10))


def test_blender_addon_zip_reproducible_and_never_clobbers(tmp_path):
    a, b = tmp_path / "a.zip", tmp_path / "b.zip"
    assert main(["-q", "blender-addon", "-o", str(a)]) == 0
    assert main(["-q", "blender-addon", "-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    b.write_bytes(b"keep me")
    assert main(["-q", "blender-addon", "-o", str(b)]) != 0
    assert b.read_bytes() == b"keep me"
    assert main(["-q", "blender-addon", "-o", str(b), "--force"]) == 0
    assert b.read_bytes() == a.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zip", "b.zip"]


def test_addon_imports_without_bpy():
    # The pure modules must not pull in bpy (tests and the zip writer import them).
    code = ("import sys; import spectramesh.blender.addon.runner, "
            "spectramesh.blender.addon.files; assert 'bpy' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- files


def test_write_npz_is_read_by_spectramesh(tmp_path, anim):
    X32 = anim.vertices.astype(np.float32)
    path = tmp_path / "x.npz"
    files.write_npz(str(path), {
        "vertices": files.Array(array("f", X32.tobytes()), X32.shape),
        "faces": files.Array(array("i", anim.faces.astype(np.int32).tobytes()),
                             anim.faces.shape),
        "fps": files.Array(array("d", [anim.fps]), ()),
        "name": files.Array(anim.name, ()),
    })
    back = io.read(path)
    assert back.name == "Bend ü" and back.fps == 25.0
    np.testing.assert_array_equal(back.vertices, X32.astype(np.float64))
    np.testing.assert_array_equal(back.faces, anim.faces)
    with np.load(path) as d:  # numpy's own reader agrees on every array
        assert d["vertices"].dtype == np.float32 and d["faces"].shape == anim.faces.shape
        assert str(d["name"]) == "Bend ü"


def test_read_npz_reads_what_spectramesh_writes(tmp_path, anim):
    path = tmp_path / "d.npz"
    anim = Animation(anim.vertices, anim.faces, times=np.arange(5) / 25, name=anim.name)
    io.write(path, anim)  # compressed, float64, int64, with times
    got = files.read_npz(str(path), ("vertices", "faces", "fps", "name", "times", "absent"))
    assert set(got) == {"vertices", "faces", "fps", "name", "times"}
    X = got["vertices"]
    assert X.shape == anim.vertices.shape and X.values.typecode == "d"
    assert np.frombuffer(X.values, np.float64).tobytes() == anim.vertices.tobytes()
    assert list(got["faces"].values) == anim.faces.ravel().tolist()
    assert got["fps"].scalar() == 25.0 and got["name"].scalar() == "Bend ü"


def test_read_npz_byte_order_and_refusals(tmp_path):
    path = tmp_path / "be.npz"
    big = np.arange(12, dtype=">f8").reshape(4, 3) / 7
    np.savez(path, vertices=big, faces=np.array([[0, 1, 2]], dtype=">i4"),
             odd=np.zeros(3, dtype=np.complex64), fortran=np.asfortranarray(np.ones((2, 3))))
    got = files.read_npz(str(path), ("vertices", "faces"))
    assert list(got["vertices"].values) == (np.arange(12) / 7).tolist()
    assert list(got["faces"].values) == [0, 1, 2]
    with pytest.raises(CommandError, match="complex64|c8"):
        files.read_npz(str(path), ("odd",))
    with pytest.raises(CommandError, match="Fortran"):
        files.read_npz(str(path), ("fortran",))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(CommandError, match="not a readable .npz"):
        files.read_npz(str(tmp_path / "junk.npz"), ("vertices",))


def test_float32_bytes_same_with_and_without_numpy(monkeypatch):
    values = array("d", np.random.default_rng(0).normal(size=300).tolist())
    fast = files.float32_bytes(values, 30, 270)
    monkeypatch.setitem(sys.modules, "numpy", None)  # `import numpy` now fails
    slow = files.float32_bytes(values, 30, 270)
    assert fast == slow == np.asarray(values[30:270], np.float32).tobytes()


def test_write_pc2_is_read_by_spectramesh(tmp_path, anim):
    path = tmp_path / "c.pc2"
    values = array("d", anim.vertices.tobytes())
    files.write_pc2(str(path), values, anim.n_frames, anim.n_vertices)
    back = io.read(path, faces=anim.faces, fps=25)
    np.testing.assert_array_equal(back.vertices, anim.vertices.astype(np.float32))
    assert back.times[0] == 0.0  # sample 0 is start frame 0: the modifier's offset maps it


def test_place_beside_never_replaces(tmp_path):
    def tmp(content: bytes) -> str:
        p = tmp_path / f".t{time.monotonic_ns()}"
        p.write_bytes(content)
        return str(p)

    wanted = str(tmp_path / "w.smsh.pc2")
    assert files.place_beside(tmp(b"one"), wanted) == wanted
    assert files.place_beside(tmp(b"one"), wanted) == wanted  # same bytes: shared
    other = files.place_beside(tmp(b"two"), wanted)
    assert other == str(tmp_path / "w.smsh.001.pc2")
    assert files.place_beside(tmp(b"two"), wanted) == other
    assert Path(wanted).read_bytes() == b"one" and Path(other).read_bytes() == b"two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.smsh.001.pc2", "w.smsh.pc2"]


# --------------------------------------------------------------------------- the command


def test_find_command(tmp_path, monkeypatch, command):
    assert runner.find_command(command) == command
    assert Path(runner.find_command(str(Path(command).parent))).name == "spectramesh"
    with pytest.raises(CommandError, match="preferences"):
        runner.find_command(str(tmp_path / "nope"))
    with pytest.raises(CommandError, match="no spectramesh command in"):
        runner.find_command(str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(CommandError, match="not on PATH.*Preferences"):
        runner.find_command("")
    monkeypatch.setenv("PATH", str(Path(command).parent))
    assert runner.find_command("") == command


def test_run_follows_progress_and_returns_summary(tmp_path, anim, command):
    src, out = tmp_path / "a.npz", tmp_path / "a.smsh"
    io.write(src, anim)
    run = runner.Run(command, ["--progress", "encode", str(src), "-o", str(out),
                               "--clusters", "2", "--bases", "12"])
    steps = {"read": (0.0, 0.1), "encode": (0.1, 0.9), "write": (0.9, 1.0)}
    seen, fractions = set(), []
    while run.poll():
        if run.status is not None:
            seen.add(run.status)
        fractions.append(run.fraction(steps))
        time.sleep(0.005)
    fractions.append(run.fraction(steps))
    summary = run.finish()
    assert summary.startswith(f"{src} -> {out}: ") and "2 clusters" in summary
    assert out.exists()
    assert {s.step for s in seen} <= {"read", "encode", "write"}
    bar = run.bars["encode"]  # the bar over the 2 clusters (tqdm may skip the last draw)
    assert bar.total == 2 and bar.done in (1, 2)
    assert fractions == sorted(fractions)  # never goes back
    assert fractions[-1] == 0.9  # at the last step, write, which has no bar
    assert not any("%|" in line or "\x1b" in line for line in run.lines())


def test_run_failure_is_the_commands_message(tmp_path, command):
    bad = tmp_path / "bad.smsh"
    bad.write_bytes(b"SMSH" + bytes(40))
    run = runner.Run(command, ["decode", str(bad), "-o", str(tmp_path / "x.npz")])
    with pytest.raises(CommandError) as exc:
        run.finish()
    proc = subprocess.run([command, "decode", str(bad), "-o", str(tmp_path / "y.npz")],
                          capture_output=True, text=True)
    assert proc.returncode == 4
    assert str(exc.value) == proc.stderr.strip().removeprefix("spectramesh: error: ")
    with pytest.raises(CommandError, match="cannot run"):
        runner.Run(str(tmp_path / "missing"), ["--version"])


def test_command_environment_leaves_out_blenders_python(tmp_path, monkeypatch):
    """Blender passes on the PYTHONPATH and PYTHONHOME of whatever started it (studio
    launchers set them for Blender's Python): the command runs without them, and without
    the other variables that redirect its interpreter, in both ways of running it. The
    rest of the environment, the user's own site (PYTHONUSERBASE) included, stays."""
    monkeypatch.setenv("PYTHONPATH", str(tmp_path / "blender-site"))
    monkeypatch.setenv("PYTHONHOME", str(tmp_path / "blender-home"))  # no Python there
    monkeypatch.setenv("PYTHONPLATLIBDIR", "blender-lib")
    monkeypatch.setenv("PYTHONEXECUTABLE", str(tmp_path / "blender-python"))
    monkeypatch.setenv("PYTHONUSERBASE", str(tmp_path / "user"))
    monkeypatch.setenv("SPECTRAMESH_PROBE", "kept")
    env = runner.command_environment()
    assert not set(runner.FOREIGN_PYTHON) & set(env)
    assert set(runner.FOREIGN_PYTHON) == {"PYTHONPATH", "PYTHONHOME", "PYTHONPLATLIBDIR",
                                          "PYTHONEXECUTABLE"}
    assert env == {k: v for k, v in os.environ.items() if k not in runner.FOREIGN_PYTHON}
    assert env["PYTHONUSERBASE"] == str(tmp_path / "user") and "PATH" in env
    assert runner.command_environment({"PYTHONPATH": "x", "HOME": "h"}) == {"HOME": "h"}
    # The children see that environment (with the bogus PYTHONHOME they would not start).
    names = ("PYTHONPATH", "PYTHONHOME", "PYTHONPLATLIBDIR", "PYTHONEXECUTABLE",
             "PYTHONUSERBASE", "SPECTRAMESH_PROBE")
    probe = f"import json, os; print(json.dumps({{k: os.environ.get(k) for k in {names}}}))"
    want = {**dict.fromkeys(names), "PYTHONUSERBASE": str(tmp_path / "user"),
            "SPECTRAMESH_PROBE": "kept"}
    assert json.loads(runner.run_text(sys.executable, ["-c", probe])) == want
    run = runner.Run(sys.executable, ["-c", probe])
    run.finish()
    assert json.loads(run.stdout) == want
    assert os.environ["PYTHONPATH"] == str(tmp_path / "blender-site")  # Blender's own: kept


def test_command_runs_with_a_broken_scipy_on_blenders_pythonpath(tmp_path, monkeypatch,
                                                                 anim, command):
    """The command itself, with a PYTHONPATH holding a scipy that raises on import
    (which the command needs to encode and decode): it runs as without it."""
    broken = tmp_path / "site" / "scipy"
    broken.mkdir(parents=True)
    (broken / "__init__.py").write_text("raise ImportError('the scipy on PYTHONPATH')\n")
    src, out = tmp_path / "a.npz", tmp_path / "a.smsh"
    io.write(src, anim)
    monkeypatch.setenv("PYTHONPATH", str(broken.parent))
    failed = subprocess.run([command, "encode", str(src), "-o", str(out)],
                            capture_output=True, text=True)  # what the add-on used to do
    assert failed.returncode != 0 and "the scipy on PYTHONPATH" in failed.stderr
    assert not out.exists()
    run = runner.Run(command, ["encode", str(src), "-o", str(out), "--bases", "12"])
    assert run.finish().startswith(f"{src} -> {out}: ")
    run = runner.Run(command, ["decode", str(out), "-o", str(tmp_path / "d.npz")])
    run.finish()
    assert io.read(tmp_path / "d.npz").vertices.shape == anim.vertices.shape
    assert "--clusters" in runner.help_options(runner.run_text(command, ["encode", "--help"]))


def test_run_cancel_stops_the_command(tmp_path):
    run = runner.Run(sys.executable, ["-c", "import time; time.sleep(60)"])
    t0 = time.monotonic()
    run.cancel()
    assert not run.poll() and time.monotonic() - t0 < 10
    # Started with Ctrl-C ignored (Blender from a background shell), it still stops; one
    # that ignores SIGTERM too is killed after the grace period.
    stubborn = ("import signal, sys, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                "signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                "print('ready', flush=True); time.sleep(60)")
    run = runner.Run(sys.executable, ["-c", stubborn])
    while "ready" not in run.stdout:
        time.sleep(0.01)
    t0 = time.monotonic()
    run.cancel(grace=0.5)
    assert not run.poll() and time.monotonic() - t0 < 5


def test_cancelled_encode_leaves_nothing(tmp_path, command):
    """Cancelling spectramesh mid-encode (SIGTERM, unwound like Ctrl-C) leaves nothing
    in the folder (its output is created only once the stream is ready), also when it
    was started with SIGINT ignored (as from a background shell)."""
    V, F = synthetic.bumpy_sphere(4)
    io.write(tmp_path / "big.npz", synthetic.bend_animation(V, F, frames=30))
    out = tmp_path / "big.smsh"
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited by the command
    try:
        run = runner.Run(command, ["--progress", "encode", str(tmp_path / "big.npz"), "-o",
                                   str(out)])
    finally:
        signal.signal(signal.SIGINT, previous)
    deadline = time.monotonic() + 60
    while run.status is None or run.status.step == "read":  # into the encode
        assert run.poll() and time.monotonic() < deadline, "the encode never started"
        time.sleep(0.01)
    run.cancel()
    assert not run.poll()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.npz"]


@pytest.mark.parametrize("line, status", [
    ("walk.npz: encode:  50%|█████     | 1/2 [00:00<00:00,  3.48cluster/s]",
     ("encode", 1, 2, "")),
    ("encode:  50%|█████     | 1/2 [00:00<00:00,  3.48cluster/s]", ("encode", 1, 2, "")),
    ("decode: 100%|##########| 12/12 [00:01<00:00]", ("decode", 12, 12, "")),
    ("  0%|          | 0/7 [00:00<?, ?it/s]", ("", 0, 7, "")),
    ("rate control: 3candidate [00:01,  2.61candidate/s]\x1b[A",
     ("rate control", 3, None, "candidate")),
    ("walk.npz: read [00:00]", ("read", None, None, "")),
    ("my clip: v2.npz: write [01:02:03]", ("write", None, None, "")),
    ("a.smsh: 2428 bytes, 9.992 bpvf, 2 clusters x 40 bases", None),
    ("a.npz -> a.smsh: 1586 bytes, 6.527 bpvf, target kg 0.5 %: reached 0.478 %", None),
    ("spectramesh: error: x: 50%|bad", None),
])
def test_parse_status(line, status):
    assert runner.parse_status(line) == (runner.Status(*status) if status else None)


def test_status_words_and_fraction():
    assert runner.Status("encode", 1, 2).describe() == "encode 1/2"
    assert runner.Status("rate control", 1, None, "candidate").describe() \
        == "rate control 1 candidate"
    assert runner.Status("rate control", 4, None, "candidate").describe() \
        == "rate control 4 candidates"
    assert runner.Status("read").describe() == "read"


def test_error_message():
    assert runner.error_message(["x", "spectramesh: error: a.smsh: truncated"], 4) \
        == "a.smsh: truncated"
    assert runner.error_message(["spectramesh: internal error: ValueError: v (run with "
                                 "--debug)"], 1).startswith("internal error: ValueError")
    assert runner.error_message(["Segmentation fault"], -11) \
        == "spectramesh was stopped by signal 11: Segmentation fault"
    assert runner.error_message([], 3) == "spectramesh failed (exit status 3)"


def test_help_options_of_the_real_encode(command):
    opts = runner.help_options(runner.run_text(command, ["encode", "--help"]))
    for option in ("-o", "--output", "--force", "--clusters", "--bases", "--keyframe",
                   "--keyframe-bits", "--coef-step"):
        assert option in opts, option
    assert opts["--clusters"].startswith("pose clusters") and opts["--clusters"].endswith(
        "at most 10)")  # wrapped help joined
    assert all(not k.startswith("--target-") or v for k, v in opts.items())


def test_quality_targets_detected_from_help():
    text = """usage: spectramesh encode [-h] -o OUTPUT [--target-kg KG]

options:
  -o OUTPUT, --output OUTPUT
                        the .smsh file to write
  --target-kg KG        stop at this Karni-Gotsman error (%)
  --target-bpvf BPVF    aim at this many bits per vertex
                        and frame
  --clusters J          pose clusters
"""
    opts = runner.help_options(text)
    assert runner.quality_targets(opts) == [
        ("--target-bpvf", "aim at this many bits per vertex and frame"),
        ("--target-kg", "stop at this Karni-Gotsman error (%)")]
    assert opts["-o"] == opts["--output"] == "the .smsh file to write"
    assert runner.quality_targets(runner.help_options("usage: x\n  --clusters J  c\n")) == []
