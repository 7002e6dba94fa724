"""The command line behaves like zstd, gzip or git: global options anywhere, -o optional,
``-`` for stdin/stdout, several inputs, --json records, progress only on a terminal."""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pty
import struct
import subprocess
import sys
import termios

import numpy as np
import pytest

import spectramesh
from spectramesh import io, metrics
from spectramesh.animation import Animation
from spectramesh.cli.base import STDIO, output_plan
from spectramesh.cli.commands import build_parser, main
from spectramesh.errors import UsageError
from spectramesh.samples import synthetic

ENCODE = ("--clusters", "2", "--bases", "20")  # small and fast


def run_cli(*args: str, cwd=None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "spectramesh", *args], cwd=cwd,
                          capture_output=True, timeout=300, **kw)


@pytest.fixture(scope="module")
def anim() -> Animation:
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=6)


@pytest.fixture
def walk(tmp_path, anim):
    path = tmp_path / "walk.npz"
    io.write(path, anim)
    return path


def _leftovers(folder):
    return sorted(p.name for p in folder.rglob(".*tmp*"))


# --------------------------------------------------------------------------- global options


def _subparsers(parser: argparse.ArgumentParser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name), sub
                yield from _subparsers(sub, (*prefix, name))


def test_every_command_takes_the_global_options():
    parser = build_parser()
    commands = list(_subparsers(parser))
    assert {c[0][0] for c in commands} >= {"info", "convert", "eval", "encode", "decode",
                                           "bench"}
    assert ("bench", "rd") in [c for c, _ in commands]
    for p in [parser] + [s for _, s in commands]:
        flags = {o for a in p._actions for o in a.option_strings}
        assert {"-q", "--quiet", "-v", "--verbose", "--debug"} <= flags, p.prog


@pytest.mark.parametrize("argv", [
    ["-q", "encode", "a.npz"], ["encode", "a.npz", "-q"], ["encode", "-q", "a.npz"],
    ["--quiet", "decode", "a.smsh"], ["decode", "a.smsh", "--quiet"],
    ["-q", "bench", "rd", "a.npz", "-o", "out"], ["bench", "rd", "a.npz", "-o", "out", "-q"],
])
def test_quiet_before_or_after_the_command(argv):
    args = build_parser().parse_args(argv)
    assert args.quiet is True and args.verbose is False and args.debug is False


def test_global_options_default_and_combine():
    p = build_parser()
    args = p.parse_args(["encode", "a.npz"])
    assert (args.quiet, args.verbose, args.debug) == (False, False, False)
    # Given before the command, a sub-parser's default must not undo it.
    args = p.parse_args(["--debug", "-v", "encode", "a.npz", "-q"])
    assert (args.quiet, args.verbose, args.debug) == (True, True, True)


def test_quiet_after_the_subcommand_as_in_the_issue(tmp_path, walk, capsys):
    out = tmp_path / "walk.smsh"
    proc = run_cli("encode", str(walk), "-o", str(out), "-q", *ENCODE)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == b"" and proc.stdout == b""
    assert spectramesh.decode(out.read_bytes()).n_frames == 6
    assert main(["encode", str(walk), "-o", str(tmp_path / "loud.smsh"), *ENCODE]) == 0
    assert "bpvf" in capsys.readouterr().err


def test_debug_after_the_subcommand_shows_the_traceback(tmp_path, capsys):
    for cmd, name in (("info", "nope.npz"), ("encode", "nope.npz"), ("decode", "nope.smsh")):
        assert main([cmd, str(tmp_path / name), "--debug"]) == 3
        assert "Traceback" in capsys.readouterr().err
        assert main([cmd, str(tmp_path / name)]) == 3
        assert "Traceback" not in capsys.readouterr().err


def test_verbose_prints_parameters_and_times(tmp_path, walk, capsys):
    assert main(["encode", str(walk), *ENCODE, "-v"]) == 0
    err = capsys.readouterr().err
    assert "params: clusters 2, bases [" in err and "times: read_s" in err
    assert main(["decode", str(tmp_path / "walk.smsh"), "-o", str(tmp_path / "d.npz"),
                 "-v"]) == 0
    err = capsys.readouterr().err
    assert "params: version 1." in err and "decode_s" in err


def test_help_shows_global_options_and_optional_output(capsys):
    for cmd in ("encode", "decode"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        out = capsys.readouterr().out
        assert "[-q] [-v] [--debug]" in out and "[-o PATH]" in out and "INPUT [INPUT ...]" in out


# --------------------------------------------------------------------------- output names


def _name(suffix):
    def name(path):
        if path.endswith(".bad"):
            raise UsageError(f"{path}: no name")
        return os.path.basename(path).rsplit(".", 1)[0] + suffix
    return name


def test_output_plan(tmp_path):
    d = str(tmp_path)
    one = output_plan([f"{d}/a.npz"], None, _name(".smsh"))
    assert [j.output for j in one] == [f"{d}/a.smsh"]  # beside the input
    assert output_plan(["a.npz"], "x.smsh", _name(".smsh"))[0].output == "x.smsh"
    assert output_plan(["a.npz"], STDIO, _name(".smsh"))[0].output == STDIO
    assert output_plan([STDIO], None, _name(".smsh"))[0].output == STDIO
    assert isinstance(output_plan([STDIO], f"{d}/", _name(".smsh"))[0].error, UsageError)
    # A folder: several inputs, a trailing slash, or an existing folder; created if missing.
    jobs = output_plan(["p/a.npz", "q/b.npz"], f"{d}/new", _name(".smsh"))
    assert [j.output for j in jobs] == [f"{d}/new/a.smsh", f"{d}/new/b.smsh"]
    assert (tmp_path / "new").is_dir()
    assert output_plan(["a.npz"], f"{d}/new/", _name(".smsh"))[0].output == f"{d}/new/a.smsh"
    assert output_plan(["a.npz"], d, _name(".smsh"))[0].output == f"{d}/a.smsh"
    # Naming failures belong to their input; the others are planned.
    jobs = output_plan(["a.npz", "b.bad"], d, _name(".smsh"))
    assert jobs[0].output == f"{d}/a.smsh" and jobs[1].output is None
    assert isinstance(jobs[1].error, UsageError)
    (tmp_path / "file").write_bytes(b"")
    for inputs, output in [(["a.npz", STDIO], d), (["a.npz", "b.npz"], STDIO),
                           (["a.npz", "b.npz"], f"{d}/file"), (["p/a.npz", "q/a.npz"], d)]:
        with pytest.raises(UsageError):
            output_plan(inputs, output, _name(".smsh"))


def test_default_output_names_and_no_overwrite(tmp_path, walk, anim, capsys):
    assert main(["-q", "encode", str(walk), *ENCODE]) == 0  # walk.npz -> walk.smsh
    stream = tmp_path / "walk.smsh"
    data = stream.read_bytes()
    assert data == spectramesh.encode(anim, clusters=2, bases=20)
    # Never overwritten without -f: exit 2, bytes untouched; with -f, replaced.
    stream.write_bytes(b"keep me")
    assert main(["encode", str(walk), *ENCODE]) == 2
    assert "--force" in capsys.readouterr().err
    assert stream.read_bytes() == b"keep me"
    assert main(["-q", "encode", str(walk), *ENCODE, "-f"]) == 0
    assert stream.read_bytes() == data
    walk.unlink()
    assert main(["-q", "decode", str(stream), "--engine", "python"]) == 0  # -> walk.npz
    # written frame by frame (decode_frames): decode()'s frames to rounding (the basis
    # product of one frame and of a cluster's frames sum in other orders)
    np.testing.assert_allclose(io.read(walk).vertices, spectramesh.decode(data).vertices,
                               rtol=0, atol=1e-13)
    assert main(["-q", "decode", str(stream), "--format", "glb"]) == 0
    assert io.read(tmp_path / "walk.glb").n_frames == 6
    before = walk.read_bytes()
    assert main(["-q", "decode", str(stream)]) == 2
    assert walk.read_bytes() == before
    assert main(["-q", "decode", str(stream), "--force"]) == 0
    assert _leftovers(tmp_path) == []


def test_names_that_give_no_default_output(tmp_path, walk, capsys):
    odd = tmp_path / "walk.bin"
    odd.write_bytes(b"")
    assert main(["decode", str(odd)]) == 2
    assert "not a .smsh name" in capsys.readouterr().err
    assert main(["encode", str(tmp_path / "*.npz")]) == 2
    assert "glob" in capsys.readouterr().err
    assert main(["decode", str(odd), "-o", str(tmp_path / "x.glb"), "--format", "npz"]) == 2
    assert "contradicts" in capsys.readouterr().err


# --------------------------------------------------------------------------- stdin / stdout


def test_stdin_stdout_round_trip_through_a_pipe(tmp_path, walk, anim):
    """``spectramesh encode - < walk.npz | spectramesh decode - > back.npz``."""
    cmd = [sys.executable, "-m", "spectramesh"]
    with open(walk, "rb") as src, open(tmp_path / "back.npz", "wb") as dst:
        enc = subprocess.Popen([*cmd, "encode", "-", *ENCODE], stdin=src,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        dec = subprocess.Popen([*cmd, "decode", "-", "--engine", "python"], stdin=enc.stdout,
                               stdout=dst, stderr=subprocess.PIPE)
        enc.stdout.close()  # the decoder holds the read end alone
        _, dec_err = dec.communicate(timeout=300)
        _, enc_err = enc.communicate(timeout=300)
    assert enc.returncode == 0, enc_err
    assert dec.returncode == 0, dec_err
    assert b"stdin -> stdout" in enc_err and b"stdin -> stdout" in dec_err
    data = spectramesh.encode(anim, clusters=2, bases=20)
    back = io.read(tmp_path / "back.npz")
    np.testing.assert_array_equal(back.faces, anim.faces)
    np.testing.assert_array_equal(back.vertices, spectramesh.decode(data).vertices)
    assert _leftovers(tmp_path) == []


def test_stdout_in_another_format(tmp_path, anim, capsysbinary):
    data = spectramesh.encode(anim, clusters=2, bases=20)
    (tmp_path / "w.smsh").write_bytes(data)
    assert main(["-q", "decode", str(tmp_path / "w.smsh"), "-o", "-", "--format", "glb"]) == 0
    (tmp_path / "w.glb").write_bytes(capsysbinary.readouterr().out)
    back = io.read(tmp_path / "w.glb")
    np.testing.assert_array_equal(back.faces, anim.faces)
    np.testing.assert_allclose(back.vertices, spectramesh.decode(data).vertices, rtol=0,
                               atol=1e-5)  # glTF stores float32


def test_stdin_in_another_format_and_stdout_checks(tmp_path, walk, anim, capsys):
    glb = tmp_path / "walk.glb"
    io.write(glb, anim)
    with open(glb, "rb") as src:
        proc = run_cli("encode", "-", "--format", "glb", "-o", str(tmp_path / "g.smsh"),
                       *ENCODE, stdin=src)
    assert proc.returncode == 0, proc.stderr
    assert spectramesh.decode((tmp_path / "g.smsh").read_bytes()).n_vertices == anim.n_vertices
    # --format names stdin's format; a file's format is its extension.
    assert main(["encode", str(walk), "--format", "glb"]) == 2
    assert "stdin" in capsys.readouterr().err
    # Formats that need a companion file do not go through a pipe.
    assert main(["decode", "-", "--format", "pc2"]) == 2
    assert "pipe" in capsys.readouterr().err
    # --json shares stdout with nothing.
    assert main(["encode", str(walk), "-o", "-", "--json"]) == 2
    assert "--json" in capsys.readouterr().err


def _on_terminal(args, *, stream: str, **kw):
    """Run the CLI with stdout or stderr on a pseudo-terminal (80 columns); return its
    exit code and what reached the terminal."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    kw[stream] = slave
    proc = subprocess.Popen([sys.executable, "-m", "spectramesh", *args], **kw)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the terminal closed: the process is done with it
            break
        if not chunk:
            break
        seen += chunk
    proc.communicate(timeout=300)
    os.close(master)
    return proc.returncode, seen


def test_binary_output_refused_on_a_terminal(walk):
    code, seen = _on_terminal(["encode", str(walk), "-o", "-"], stream="stdout")
    assert code == 2


# --------------------------------------------------------------------------- several inputs


def test_several_inputs_one_bad(tmp_path, anim, capsys):
    a, bad, c = tmp_path / "a.npz", tmp_path / "bad.npz", tmp_path / "c.npz"
    io.write(a, anim)
    np.savez(bad, vertices=np.full((2, 4, 3), np.nan), faces=np.array([[0, 1, 2]]))
    io.write(c, Animation(anim.vertices[:4], anim.faces))
    out = tmp_path / "out"
    code = main(["encode", str(a), str(bad), str(c), "-o", f"{out}/", *ENCODE, "--json"])
    assert code == 3
    captured = capsys.readouterr()
    records = [json.loads(line) for line in captured.out.splitlines()]
    assert [r["input"] for r in records] == [str(a), str(bad), str(c)]
    assert [r["ok"] for r in records] == [True, False, True]
    assert records[1]["exit_code"] == 3 and records[1]["error_type"] == "NonFiniteError"
    errors = [x for x in captured.err.splitlines() if x.startswith("spectramesh: error")]
    assert len(errors) == 1 and "bad.npz" in errors[0]
    assert "1 of 3 inputs failed" in captured.err
    assert sorted(p.name for p in out.iterdir()) == ["a.smsh", "c.smsh"]
    assert spectramesh.decode((out / "c.smsh").read_bytes()).n_frames == 4
    assert _leftovers(tmp_path) == []


def test_several_inputs_through_a_subprocess(tmp_path, anim):
    """The acceptance case as a user types it: exit code 3, the good outputs written."""
    names = []
    for i in range(2):
        io.write(tmp_path / f"w{i}.npz", anim)
        names.append(f"w{i}.npz")
    np.savez(tmp_path / "broken.npz", vertices=np.zeros((2, 3, 3)), faces=np.array([[0, 1, 5]]))
    proc = run_cli("encode", "w0.npz", "broken.npz", "w1.npz", "-o", "out/", *ENCODE,
                   cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["w0.smsh", "w1.smsh"]
    assert b"broken.npz" in proc.stderr and b"Traceback" not in proc.stderr
    # decode too: a corrupt stream among good ones is exit code 4, the others decoded.
    out = tmp_path / "out"
    (out / "junk.smsh").write_bytes(b"not a stream")
    assert main(["-q", "decode", str(out / "w0.smsh"), str(out / "junk.smsh"),
                 str(out / "w1.smsh"), "-o", str(tmp_path / "dec")]) == 4
    assert sorted(p.name for p in (tmp_path / "dec").iterdir()) == ["w0.npz", "w1.npz"]
    # Without -o, each output beside its input.
    assert main(["-q", "decode", str(out / "w0.smsh"), str(out / "w1.smsh")]) == 0
    assert (out / "w0.npz").exists() and (out / "w1.npz").exists()


def test_several_inputs_existing_output_is_skipped_not_clobbered(tmp_path, anim, capsys):
    for n in ("a", "b"):
        io.write(tmp_path / f"{n}.npz", anim)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "a.smsh").write_bytes(b"keep")
    code = main(["-q", "encode", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "-o",
                 str(tmp_path / "out"), *ENCODE])
    assert code == 2
    assert (tmp_path / "out" / "a.smsh").read_bytes() == b"keep"
    assert (tmp_path / "out" / "b.smsh").stat().st_size > 100


# --------------------------------------------------------------------------- --json


def _kg(A, B):
    """Karni–Gotsman error written out (per-frame centroid), in %."""
    E = A - A.mean(axis=1, keepdims=True)
    return 100.0 * np.linalg.norm(A - B) / np.linalg.norm(E)


def test_encode_json_record(tmp_path, walk, anim, capsys):
    assert main(["encode", str(walk), *ENCODE, "--keyframe-bits", "12", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    stream = tmp_path / "walk.smsh"
    data = stream.read_bytes()
    assert rec["ok"] is True and rec["command"] == "encode"
    assert rec["input"] == str(walk) and rec["output"] == str(stream)
    assert rec["bytes"] == len(data) and rec["input_bytes"] == walk.stat().st_size
    n_f, n_v = anim.n_frames, anim.n_vertices
    assert (rec["frames"], rec["vertices"], rec["faces"]) == (n_f, n_v, anim.n_faces)
    assert rec["bpvf"] == pytest.approx(8 * len(data) / (n_f * n_v))
    assert rec["raw_bytes"] == n_f * n_v * 3 * 4 + anim.n_faces * 3 * 4
    p = rec["params"]
    assert p["clusters"] == 2 and len(p["bases"]) == 2 and max(p["bases"]) <= 20
    assert p["keyframe_bits"] == 12 and p["coef_step"] == 5e-5 and p["keyframe"] == "medoid"
    info = spectramesh.codec.stream_info(data)
    assert p["bases"] == [c["bases"] for c in info["clusters"]]
    assert set(rec["times"]) >= {"read_s", "encode_s", "quality_s", "write_s", "total_s"}
    assert all(v >= 0 for v in rec["times"].values())
    back = spectramesh.decode(data)
    assert rec["quality"]["kg"] == pytest.approx(_kg(anim.vertices, back.vertices), rel=1e-9)
    assert rec["quality"]["lr"] == pytest.approx(
        metrics.lr_error(anim.vertices, back.vertices, anim.faces), rel=1e-9)
    # --no-quality skips the check decode; --quality reports it without --json.
    assert main(["encode", str(walk), *ENCODE, "--json", "--no-quality", "-f"]) == 0
    assert "quality" not in json.loads(capsys.readouterr().out)
    assert main(["encode", str(walk), *ENCODE, "--quality", "-f"]) == 0
    assert "KG " in capsys.readouterr().err


def test_decode_json_record_with_original(tmp_path, walk, anim, capsys):
    assert main(["-q", "encode", str(walk), *ENCODE]) == 0
    stream = tmp_path / "walk.smsh"
    out = tmp_path / "part.npz"
    assert main(["decode", str(stream), "-o", str(out), "--frames", "1:5", "--original",
                 str(walk), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["ok"] and rec["frames"] == 4 and rec["stream_frames"] == 6
    assert rec["bytes"] == stream.stat().st_size and rec["output_bytes"] == out.stat().st_size
    assert rec["bpvf"] == pytest.approx(8 * rec["bytes"] / (6 * anim.n_vertices))
    assert rec["params"]["clusters"] == 2 and rec["params"]["keyframe"] == "medoid"
    assert {"read_s", "decode_s", "quality_s", "write_s", "ms_per_frame"} <= set(rec["times"])
    # The same figures as `eval` on what was written, against the same frames.
    io.write(tmp_path / "orig_part.npz", Animation(anim.vertices[1:5], anim.faces))
    assert main(["eval", str(tmp_path / "orig_part.npz"), str(out), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    for key in ("kg", "lr", "lr_rel", "sted", "rms_bbox", "max_bbox"):
        assert rec["quality"][key] == pytest.approx(ev[key], rel=1e-12), key
    # No original, no quality.
    assert main(["decode", str(stream), "-o", str(tmp_path / "q.npz"), "--json"]) == 0
    assert "quality" not in json.loads(capsys.readouterr().out)


# --------------------------------------------------------------------------- progress


def test_progress_bars_on_a_terminal_only(tmp_path, walk, capsys):
    stream = str(tmp_path / "walk.smsh")
    code, seen = _on_terminal(["encode", str(walk), "-o", stream, *ENCODE, "--quality"],
                              stream="stderr")
    # (the status line names the input by its file name, the summary by its path)
    assert code == 0
    text = seen.decode(errors="replace")
    for step in ("read", "encode", "quality", "write"):
        assert f"walk.npz: {step}" in text, text
    assert "/2 [" in text and "cluster/s" in text  # a bar over the two clusters
    # (an .npz is written frame by frame as the frames are decoded: a bar over frames)
    code, seen = _on_terminal(["decode", stream, "-o", str(tmp_path / "d.npz")],
                              stream="stderr")
    assert code == 0 and b"walk.smsh: decode" in seen and b"/6 [" in seen
    assert b"frame/s" in seen
    # -q: nothing at all on the terminal.
    code, seen = _on_terminal(["decode", stream, "-o", str(tmp_path / "e.npz"), "-q"],
                              stream="stderr")
    assert code == 0 and seen == b""
    # stderr not a terminal: the summary line only, no bar.
    assert main(["decode", stream, "-o", str(tmp_path / "f.npz")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "frame/s" not in err
    assert len(err.strip().splitlines()) == 1
    # --progress (before or after the command): the bars all the same; -q still wins.
    for argv in (["--progress", "decode", stream], ["decode", stream, "--progress"]):
        assert main([*argv, "-o", str(tmp_path / "g.npz"), "-f"]) == 0
        err = capsys.readouterr().err
        assert "walk.smsh: decode" in err and "frame/s" in err and "\r" in err
    assert main(["decode", stream, "-o", str(tmp_path / "h.npz"), "--progress", "-q"]) == 0
    assert capsys.readouterr().err == ""
    # Rate control (the default encode) with its bar over the candidates it tries.
    assert main(["encode", str(walk), "-o", str(tmp_path / "rc.smsh"), "--progress"]) == 0
    assert "rate control" in capsys.readouterr().err
