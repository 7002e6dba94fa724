"""What a new user meets first on the command line: a start-up that loads nothing heavy for
``--version`` and ``--help``, one JSON convention (JSON Lines, ``--pretty`` for people), a
closed pipe reported as an error, and a broken installation named as such."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from spectramesh import io
from spectramesh.cli.base import error_line
from spectramesh.cli.commands import BROKEN_PIPE_EXIT, main
from spectramesh.errors import EnvironmentFault
from spectramesh.samples import synthetic

# What the command line must not import to print its version or a help text: the numeric
# stack and every optional format or codec library (each is tens to hundreds of ms).
HEAVY = ("numpy", "scipy", "matplotlib", "dask", "distributed", "constriction", "pxr",
         "pygltflib", "tqdm", "DracoPy", "meshopt", "cholespy", "fast_simplification",
         "threadpoolctl", "PIL")

COMMANDS = (["--version"], ["--help"], ["info", "--help"], ["convert", "--help"],
            ["eval", "--help"], ["encode", "--help"], ["decode", "--help"],
            ["report", "--help"], ["blender-addon", "--help"], ["bench", "--help"],
            ["bench", "rd", "--help"])

_PROBE = textwrap.dedent("""
    import contextlib, io, json, sys
    heavy = set(json.loads(sys.argv[1]))
    out = {}
    for argv in json.loads(sys.argv[2]):
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
                from spectramesh.cli import main
                main(argv)
            except SystemExit:
                pass
        out[" ".join(argv)] = sorted({m.split(".")[0] for m in sys.modules} & heavy)
    print(json.dumps(out))
""")


def test_version_and_help_import_nothing_heavy():
    """The modules loaded, not the clock: ``spectramesh --version`` and every command's
    ``--help`` import none of numpy, scipy, the codecs or the format libraries (0.1 s here
    against 0.8 s when they did)."""
    proc = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(HEAVY),
                           json.dumps(COMMANDS)], capture_output=True, text=True, timeout=120,
                          check=True)
    loaded = json.loads(proc.stdout)
    assert set(loaded) == {" ".join(c) for c in COMMANDS}
    assert {cmd: mods for cmd, mods in loaded.items() if mods} == {}


# --------------------------------------------------------------------------- --json


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    V, F = synthetic.bumpy_sphere(2)
    path = tmp_path_factory.mktemp("walk") / "walk.npz"
    io.write(path, synthetic.bend_animation(V, F, frames=6))
    return path


def test_the_probe_sees_a_heavy_import(walk):
    """The start-up test can fail: a command that reads a file does load numpy."""
    proc = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(HEAVY),
                           json.dumps([["info", str(walk)]])], capture_output=True, text=True,
                          timeout=120, check=True)
    assert "numpy" in json.loads(proc.stdout)[f"info {walk}"]


def _one_json_line(out: str) -> dict:
    lines = out.splitlines()
    assert len(lines) == 1, out
    return json.loads(lines[0])


def test_info_and_eval_json_are_json_lines(walk, capsys):
    assert main(["info", str(walk), "--json"]) == 0
    info = _one_json_line(capsys.readouterr().out)
    assert info["vertices"] > 0
    assert main(["eval", str(walk), str(walk), "--json"]) == 0
    ev = _one_json_line(capsys.readouterr().out)
    assert ev["kg"] == 0.0


def test_pretty_indents_and_implies_json(walk, capsys):
    assert main(["info", str(walk), "--pretty"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") > 5 and out.startswith("{\n  ")
    assert json.loads(out)["vertices"] > 0
    stream = walk.with_suffix(".smsh")
    assert main(["-q", "encode", str(walk), "-o", str(stream), "--bases", "20", "--clusters",
                 "1", "--pretty", "-f"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["ok"] and rec["command"] == "encode"


# --------------------------------------------------------------------------- broken pipe


def test_a_pipe_closed_early_is_an_error_and_leaves_nothing(tmp_path):
    """``decode -o - | head -c 10``: exit 141 (as a process SIGPIPE ends), no traceback,
    no temporary file left."""
    V, F = synthetic.grid(40, 40)
    src = tmp_path / "big.npz"
    io.write(src, synthetic.bend_animation(V, F, frames=12))  # ~0.5 MB decoded: > a pipe
    stream = tmp_path / "big.smsh"
    enc = subprocess.run([sys.executable, "-m", "spectramesh", "-q", "encode", str(src),
                          "-o", str(stream), "--tool", "vertex"], capture_output=True,
                         timeout=300)
    assert enc.returncode == 0, enc.stderr
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "TMPDIR": str(work)}
    script = (f'"{sys.executable}" -m spectramesh decode "{stream}" -o - --format npz '
              '2>err.txt | head -c 10 > /dev/null; echo "${PIPESTATUS[0]}"')
    proc = subprocess.run(["bash", "-c", script], cwd=work, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.stdout.strip() == str(BROKEN_PIPE_EXIT) == "141"
    assert (work / "err.txt").read_text() == ""  # quiet, as other tools
    assert sorted(p.name for p in work.iterdir()) == ["err.txt"]


# --------------------------------------------------------------------------- installation


def test_an_import_that_fails_is_a_broken_installation(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", "/opt/other/site-packages")
    exc = ModuleNotFoundError("No module named 'numpy.exceptions'", name="numpy.exceptions")
    code, line = error_line(exc)
    assert code == EnvironmentFault.exit_code == 5
    assert line.startswith("spectramesh: error: broken installation: cannot import "
                           "numpy.exceptions")
    assert "PYTHONPATH is set (/opt/other/site-packages)" in line and "internal" not in line


def test_a_shadowed_dependency_is_reported_not_a_traceback(tmp_path, walk):
    """A PYTHONPATH that puts a broken ``scipy`` before the real one (a studio launcher's):
    the command says so in one line, exit code 5."""
    shadow = tmp_path / "shadow" / "scipy"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('this scipy is broken')\n")
    path = os.pathsep.join(p for p in (str(shadow.parent), os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "PYTHONPATH": path}
    proc = subprocess.run([sys.executable, "-m", "spectramesh", "encode", str(walk), "-o",
                           str(tmp_path / "x.smsh")], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 5, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "broken installation" in lines[0]
    assert "PYTHONPATH is set" in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.smsh").exists()
