"""The README's command block runs as shown, on the bundled sample, and agrees with --help."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from spectramesh.cli.commands import build_parser, main
from spectramesh.samples import sample_path

ROOT = Path(__file__).resolve().parents[1]
_SHELL = re.compile(r"[|<>;&$`]")


def readme_commands() -> list[str]:
    """The command lines of the first ``sh`` block under "## Command line" in README.md."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Command line\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "README.md: no ```sh block under '## Command line'"
    lines = [ln.strip() for ln in block.group(1).splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("#")]


def invocations(line: str) -> list[list[str]]:
    """The ``spectramesh`` argument lists of a command line: one per stage of a pipeline,
    redirections left out."""
    out = []
    for stage in line.split(" #", 1)[0].split("|"):
        words = shlex.split(stage)
        argv = []
        skip = False
        for w in words:
            if skip:
                skip = False
            elif w in ("<", ">"):
                skip = True
            else:
                argv.append(w)
        out.append(argv)
    return out


def test_readme_block_names_every_command():
    """Every command of ``spectramesh --help`` appears in the block, and nothing else."""
    lines = readme_commands()
    calls = [argv for ln in lines for argv in invocations(ln)]
    assert all(argv[0] == "spectramesh" for argv in calls), lines
    shown = {argv[1] for argv in calls}
    parser = build_parser()
    commands = set(parser._subparsers._group_actions[0].choices)
    assert shown == commands, f"README shows {sorted(shown)}, --help lists {sorted(commands)}"


def test_readme_command_block_runs(tmp_path, monkeypatch, capsys):
    """Each line, in order, from a folder laid out like a clone (the sample at the path
    the README gives). Plain lines run in this process (same parser and code as the
    ``spectramesh`` script, without the start-up of one interpreter per line); lines
    with pipes or redirections run in bash with ``spectramesh`` on the PATH."""
    sample = tmp_path / "src" / "spectramesh" / "samples" / "data" / "Fox.glb"
    sample.parent.mkdir(parents=True)
    sample.symlink_to(sample_path())
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    wrapper = bin_dir / "spectramesh"
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m spectramesh "$@"\n')
    wrapper.chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    monkeypatch.chdir(tmp_path)
    ran = 0
    for line in readme_commands():
        command = line.split(" #", 1)[0].strip()
        if _SHELL.search(command):
            proc = subprocess.run(["bash", "-o", "pipefail", "-c", command], cwd=tmp_path,
                                  env=env, capture_output=True, text=True, timeout=600,
                                  stdin=subprocess.DEVNULL)
            assert proc.returncode == 0, f"{line}\n{proc.stderr}"
        else:
            argv = shlex.split(command)[1:]
            code = main(argv)
            err = capsys.readouterr().err
            assert code == 0, f"{line}\n{err}"
        ran += 1
    assert ran == len(readme_commands()) >= 8
    # What the block says it writes is there.
    for name in ("walk.npz", "walk.smsh", "walk-small.smsh", "walk.glb", "part.npz",
                 "out/walk.smsh", "out/part.smsh", "out/walk.npz", "out/walk-small.npz",
                 "piped.glb", "rd-out/rd.csv"):
        assert (tmp_path / name).exists(), name


def test_readme_options_are_in_help(capsys):
    """Every option a README line gives a command is one that its --help lists."""
    for line in readme_commands():
        for argv in invocations(line):
            command = argv[1:3] if argv[1] == "bench" else argv[1:2]
            with pytest.raises(SystemExit):
                main([*command, "--help"])
            help_text = capsys.readouterr().out
            for w in argv[1 + len(command):]:
                if w.startswith("-") and w != "-":
                    assert re.search(rf"(^|[\s\[,]){re.escape(w)}(\s|,|\]|$)", help_text,
                                     re.M), (line, w)
