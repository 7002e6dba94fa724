"""Faults of the kind render farms meet: a killed encoder (SIGKILL, SIGTERM, Ctrl-C), a
full disk, a read-only or forbidden folder, an input that vanishes; and refusals that
never suggest unsafe loading.

Each: the right exit code and one line naming the file and the cause, no process left,
nothing left in the output folder, an existing output unchanged."""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import spectramesh
from spectramesh import io
from spectramesh.animation import Animation
from spectramesh.cli.commands import main
from spectramesh.errors import EnvironmentFault, InputError, UnreadableFileError
from spectramesh.runtime import files as _atomic
from spectramesh.samples import synthetic

LINUX_PROC = Path("/proc/self/stat").exists()
needs_proc = pytest.mark.skipif(not LINUX_PROC, reason="lists processes through /proc (Linux)")

# The CLI with two worker processes whatever the machine's core count (a one-core CI
# runner would otherwise encode in one process and start no pool at all).
# SIGINT as in a terminal's foreground job: a test run from a background shell (``make
# test &``) would pass SIGINT on ignored, and the CLI rightly keeps ignoring it.
CLI_TWO_WORKERS = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
                   "import sys; import spectramesh.runtime.parallel as p; "
                   "p.default_workers = lambda n: min(2, n); "
                   "from spectramesh.cli import main; sys.exit(main(sys.argv[1:]))")


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, session) of a process, or None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1]), int(fields[3])


def session_processes(sid: int) -> list[int]:
    """Live (not zombie) processes of session ``sid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None and st[2] == sid and st[0] != "Z":
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def wait_until(cond, seconds: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()


@pytest.fixture(scope="module")
def big_input(tmp_path_factory) -> Path:
    """10 242 vertices, 12 frames: an encode of 2 clusters x 300 bases takes seconds
    after its workers start."""
    V, F = synthetic.bumpy_sphere(5)
    path = tmp_path_factory.mktemp("big") / "big.npz"
    io.write(path, synthetic.bend_animation(V, F, frames=12))
    return path


@pytest.fixture
def small_input(tmp_path) -> Path:
    V, F = synthetic.bumpy_sphere(2)
    path = tmp_path / "in" / "small.npz"
    path.parent.mkdir()
    io.write(path, synthetic.bend_animation(V, F, frames=6))
    return path


def start_encode(src: Path, out: Path) -> subprocess.Popen:
    """The CLI encoding in a session of its own; returns once its workers run."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CLI_TWO_WORKERS, "--quiet", "encode", str(src), "-o", str(out),
         "--clusters", "2", "--bases", "300"],
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    ok = wait_until(lambda: len(session_processes(proc.pid)) >= 3 or proc.poll() is not None,
                    120)
    if not ok or proc.poll() is not None:
        proc.kill()
        pytest.fail(f"the encode's workers never started: {proc.communicate()[1]}")
    time.sleep(0.3)  # into the per-cluster work
    return proc


@needs_proc
def test_sigkill_mid_encode_leaves_no_process_and_no_file(tmp_path, big_input):
    """kill -9 (the OOM killer, a job scheduler): the parent runs no clean-up, so the
    workers must end by themselves (parent-death signal) and no file may exist yet."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    proc = start_encode(big_input, out_dir / "x.smsh")
    workers = [p for p in session_processes(proc.pid) if p != proc.pid]
    assert len(workers) >= 2
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert wait_until(lambda: not session_processes(proc.pid), 10), \
        f"left running 10 s after kill -9: {session_processes(proc.pid)}"
    assert list(out_dir.iterdir()) == []


@needs_proc
def test_sigterm_mid_encode_exits_cleanly(tmp_path, big_input):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    proc = start_encode(big_input, out_dir / "x.smsh")
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip() == "spectramesh: terminated", err
    assert wait_until(lambda: not session_processes(proc.pid), 10)
    assert list(out_dir.iterdir()) == []


@needs_proc
@pytest.mark.parametrize("group", [False, True], ids=["process", "process-group"])
def test_sigint_during_encode_leaves_nothing(tmp_path, big_input, group):
    """SIGINT to the CLI (``kill -INT``), or to its whole process group (Ctrl-C in a
    terminal, which also reaches the worker processes)."""
    before = hashlib.sha256(big_input.read_bytes()).hexdigest()
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    proc = start_encode(big_input, out_dir / "x.smsh")
    if group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert wait_until(lambda: not session_processes(proc.pid), 10)
    assert list(out_dir.iterdir()) == []
    assert hashlib.sha256(big_input.read_bytes()).hexdigest() == before


_ORPHAN = """
import subprocess, sys, time
from spectramesh.runtime.parallel import child_env
child = subprocess.Popen([sys.executable, "-c", {child!r}], env=child_env())
open({pidfile!r}, "w").write(str(child.pid))
time.sleep(120)
"""
_CHILD = """
import time
from spectramesh.runtime.parallel import die_with_parent
how = die_with_parent(use_prctl={prctl})
open({howfile!r}, "w").write(how)
time.sleep(120)
"""


@needs_proc
@pytest.mark.parametrize("prctl", [True, False], ids=["prctl", "portable-watch"])
def test_die_with_parent(tmp_path, prctl):
    """A worker started with child_env ends within 10 s of its parent's kill -9: by the
    Linux parent-death signal, and by the portable watch (parent pid polled) alone."""
    pidfile, howfile = tmp_path / "pid", tmp_path / "how"
    child = _CHILD.format(prctl=prctl, howfile=str(howfile))
    parent = subprocess.Popen([sys.executable, "-c", _ORPHAN.format(
        child=child, pidfile=str(pidfile))], start_new_session=True)
    try:
        assert wait_until(lambda: howfile.exists() and howfile.read_text(), 60)
        assert howfile.read_text() == ("prctl" if prctl else "watch")
        pid = int(pidfile.read_text())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        assert wait_until(lambda: not alive(pid), 10), "the worker outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()


@needs_proc
def test_benchmark_worker_dies_with_the_benchmark(tmp_path):
    """The benchmark's per-run worker (``python -m spectramesh.bench._worker``), stuck
    opening its input (a FIFO no one writes), ends when the benchmark is killed."""
    fifo = tmp_path / "stuck.npz"
    os.mkfifo(fifo)
    bench = textwrap.dedent(f"""
        import json, sys
        from spectramesh.bench.rd import Job, run_job
        run_job(Job(sequence="s", path={str(fifo)!r}, read_options={{}}, codec="spectramesh",
                    params={{}}, keep=None), timeout_s=600)
    """)
    parent = subprocess.Popen([sys.executable, "-c", bench], start_new_session=True)
    try:
        def worker():
            return [p for p in session_processes(parent.pid) if p != parent.pid]

        assert wait_until(lambda: worker(), 60)
        time.sleep(1.0)
        (pid,) = worker()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        assert wait_until(lambda: not alive(pid), 10), "the benchmark worker outlived it"
    finally:
        if parent.poll() is None:
            parent.kill()


# --------------------------------------------------------------------------- outputs


def test_output_has_no_name_until_it_is_complete(tmp_path):
    """Where O_TMPFILE works, nothing appears in the folder while the output is written;
    elsewhere one hidden temporary name does, and goes."""
    target = tmp_path / "out.bin"
    with _atomic.atomic_path(target, unnamed=True) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(b"x" * 1000)
        during = sorted(p.name for p in tmp_path.iterdir())
    assert target.read_bytes() == b"x" * 1000
    if str(tmp).startswith("/proc/self/fd/"):
        assert during == []
    else:
        assert len(during) == 1 and during[0].startswith(".out.")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_atomic._umask())


def test_named_fallback_leaves_nothing_on_failure(tmp_path, monkeypatch):
    monkeypatch.setattr(_atomic, "_open_unnamed", lambda parent: None)
    target = tmp_path / "out.npz"
    with pytest.raises(RuntimeError):
        with _atomic.atomic_path(target, unnamed=True) as tmp:
            tmp.write_bytes(b"partial")
            assert len(list(tmp_path.iterdir())) == 1
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    _atomic.write_bytes(target, b"ok")
    assert target.read_bytes() == b"ok" and len(list(tmp_path.iterdir())) == 1


def test_link_failure_falls_back_to_a_copy(tmp_path, monkeypatch):
    """A system where /proc cannot link an unnamed file: copied to a temporary name."""
    def no_link(fd, name):
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(_atomic, "_link_fd", no_link)
    target = tmp_path / "out.bin"
    _atomic.write_bytes(target, b"payload" * 100)
    assert target.read_bytes() == b"payload" * 100
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


@needs_proc
def test_kill_during_the_write_itself_leaves_nothing(tmp_path):
    target = tmp_path / "out" / "x.npz"
    target.parent.mkdir()
    code = textwrap.dedent(f"""
        import os, signal
        from spectramesh.runtime.files import atomic_path
        with atomic_path({str(target)!r}, unnamed=True) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"x" * 100000)
                fh.flush()
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert proc.returncode == -signal.SIGKILL
    if hasattr(os, "O_TMPFILE"):
        assert list(target.parent.iterdir()) == []


@pytest.mark.parametrize("name", ["a.gltf", "a.glb", "a.tar.gz", "a.tar.xz", "a.tar",
                                  "a.pc2", "a.mdd", "a.npz"])
def test_writers_that_choose_by_name_still_do(tmp_path, name):
    """Unnamed temporary files have no suffix: the writers are told the target's name."""
    V, F = synthetic.icosphere(1)
    anim = synthetic.bend_animation(V, F, frames=2)
    path = tmp_path / name
    io.write(path, anim)
    head = path.read_bytes()[:6]
    expect = {".gltf": b"{", ".glb": b"glTF", ".gz": b"\x1f\x8b", ".xz": b"\xfd7zXZ",
              ".npz": b"PK"}.get(path.suffix, b"")
    assert head.startswith(expect)
    opts = {}
    if path.suffix in (".pc2", ".mdd"):
        io.write(tmp_path / "mesh.obj", Animation(anim.vertices[:1], anim.faces))
        opts["mesh"] = tmp_path / "mesh.obj"
    assert io.read(path, **opts).n_frames == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({name, *(
        ["mesh.obj"] if opts else [])})


# --------------------------------------------------------------------------- environment


def test_environment_errors_are_one_line_with_their_own_exit_code(tmp_path, small_input,
                                                                  monkeypatch, capsys):
    """Injected system refusals, as a full disk, a forbidden or read-only folder give them,
    at each place a write can fail: exit 5, the file and the cause, nothing left."""
    out = tmp_path / "out.smsh"
    real_open = os.open
    for code, cause in ((errno.ENOSPC, "no space left on device (ENOSPC)"),
                        (errno.EACCES, "permission denied (EACCES)"),
                        (errno.EROFS, "read-only file system (EROFS)"),
                        (errno.EDQUOT, "(EDQUOT)"), (errno.EIO, "(EIO)")):
        def failing(path, flags, *a, _code=code, **k):
            if str(path) == str(out.parent) and flags & getattr(os, "O_TMPFILE", 0):
                raise OSError(_code, os.strerror(_code))
            return real_open(path, flags, *a, **k)

        monkeypatch.setattr(os, "open", failing)
        rc = main(["--quiet", "encode", str(small_input), "-o", str(out), "--bases", "20"])
        monkeypatch.setattr(os, "open", real_open)
        err = capsys.readouterr().err
        if not hasattr(os, "O_TMPFILE"):
            pytest.skip("no O_TMPFILE here: the injection point is absent")
        assert rc == 5, err
        assert err.count("\n") == 1 and str(out) in err and cause in err, err
        assert "nothing was written" in err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_permission_denied_is_refused_before_encoding(tmp_path, small_input, capsys):
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        pytest.skip("root writes into any folder: the injected EACCES test covers this")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        rc = main(["--quiet", "encode", str(small_input), "-o", str(locked / "x.smsh")])
        err = capsys.readouterr().err
        assert rc == 5 and "permission denied (EACCES)" in err and str(locked) in err
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


def test_vanished_input(tmp_path, small_input, monkeypatch, capsys):
    """The input disappears between the check that it exists and its reading (a
    network share that drops, a clean-up job): an environment error, not bad input."""
    from spectramesh.io import npz

    real = open

    def vanishing(path, *a, **k):
        if Path(path) == small_input:
            small_input.unlink()
        return real(path, *a, **k)

    monkeypatch.setattr(npz, "open", vanishing, raising=False)
    rc = main(["--quiet", "convert", str(small_input), str(tmp_path / "out.obj")])
    err = capsys.readouterr().err
    assert rc == 5 and "it vanished while it was being read (ENOENT)" in err, err
    assert str(small_input) in err and not (tmp_path / "out.obj").exists()


def test_missing_input_stays_bad_input(tmp_path, capsys):
    rc = main(["--quiet", "decode", str(tmp_path / "nope.smsh"), "-o", str(tmp_path / "x.npz")])
    assert rc == 3 and "no such file" in capsys.readouterr().err


def test_unwrapped_oserror_is_not_an_internal_error(monkeypatch, capsys, small_input, tmp_path):
    """The CLI's last resort: an OSError that no reader or writer turned into our error."""
    from spectramesh.cli import commands as cli

    def boom(args):
        raise OSError(errno.ENOSPC, "No space left on device", "/somewhere/file")

    monkeypatch.setattr(cli, "_cmd_convert", boom)
    rc = main(["convert", str(small_input), str(tmp_path / "x.npz")])
    err = capsys.readouterr().err
    assert rc == 5 and "internal" not in err
    assert "/somewhere/file: cannot access: no space left on device (ENOSPC)" in err


def test_environment_fault_is_an_oserror():
    exc = EnvironmentFault("x.npz", OSError(errno.ENOSPC, "No space left on device"))
    assert isinstance(exc, OSError) and exc.errno == errno.ENOSPC and exc.filename == "x.npz"
    assert exc.exit_code == 5
    import pickle

    assert str(pickle.loads(pickle.dumps(exc))) == str(exc)


# A shell script run in a private mount namespace: a small tmpfs at $MNT. It prints
# the exit code and stderr of each command and what is left in the file system.
_SMALL_FS = r"""
set -u
mount -t tmpfs -o size={size}k,mode=0777 tmpfs "$MNT" || exit 97
run() {{ name=$1; shift; "$@" 2>"$OUTDIR/$name.err"; echo "$name rc=$?"; }}
{body}
echo "left: $(ls -A "$MNT" | tr '\n' ' ')"
"""


def run_in_small_fs(tmp_path: Path, size_kb: int, body: str) -> dict:
    """Run ``body`` with a ``size_kb`` tmpfs at ``$MNT``; return rc per command name,
    ``err`` per name and ``left`` (files left in the tmpfs). Skips where no file system
    can be mounted (neither root nor unprivileged user namespaces)."""
    if not sys.platform.startswith("linux") or shutil.which("unshare") is None:
        pytest.skip("mounting a small file system needs Linux and unshare(1)")
    mnt, outdir = tmp_path / "mnt", tmp_path / "results"
    mnt.mkdir()
    outdir.mkdir()
    script = _SMALL_FS.format(size=size_kb, body=textwrap.dedent(body))
    env = dict(os.environ, MNT=str(mnt), OUTDIR=str(outdir), PY=sys.executable)
    tries = [["unshare", "--user", "--map-root-user", "--mount"]]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        tries.insert(0, ["unshare", "--mount"])
    reasons = []
    for prefix in tries:
        proc = subprocess.run([*prefix, "sh", "-c", script], capture_output=True, text=True,
                              env=env, timeout=300)
        if proc.returncode in (0, 1) and "rc=" in proc.stdout:
            out = {"rc": {}, "err": {}, "left": ""}
            for line in proc.stdout.splitlines():
                if " rc=" in line:
                    name, rc = line.split(" rc=")
                    out["rc"][name] = int(rc)
                    out["err"][name] = (outdir / f"{name}.err").read_text()
                elif line.startswith("left:"):
                    out["left"] = line[5:].split()
                elif line.startswith("old:"):
                    out["old"] = line[4:].strip()
            return out
        reasons.append(f"{' '.join(prefix)}: {proc.stderr.strip()[-200:] or proc.returncode}")
    pytest.skip("cannot mount a small file system here (needs root or user namespaces): "
                + "; ".join(reasons))


def test_full_disk(tmp_path, small_input):
    """A 16 KiB file system: decode to it (the output does not fit), then fill it and
    encode to it, and --force over an existing output: exit 5, one line naming the file
    and the cause, nothing left but what was there, the existing output unchanged."""
    stream = tmp_path / "in" / "s.smsh"
    assert main(["--quiet", "encode", str(small_input), "-o", str(stream), "--bases", "20"]) == 0
    decoded = tmp_path / "in" / "check.npz"
    assert main(["--quiet", "decode", str(stream), "-o", str(decoded)]) == 0
    assert decoded.stat().st_size > 20 << 10  # does not fit in 16 KiB
    res = run_in_small_fs(tmp_path, 16, f"""
        run decode "$PY" -m spectramesh.cli --quiet decode {stream} -o "$MNT/out.npz"
        run decode_named "$PY" -c "import sys, spectramesh.runtime.files as a; \\
a._open_unnamed = lambda p: None; from spectramesh.cli import main; \\
sys.exit(main(sys.argv[1:]))" --quiet decode {stream} -o "$MNT/out2.npz"
        printf keep > "$MNT/old.smsh"
        head -c 1000000 /dev/zero > "$MNT/filler" 2>/dev/null
        run encode "$PY" -m spectramesh.cli --quiet encode {small_input} -o "$MNT/x.smsh" \\
            --bases 20
        run force "$PY" -m spectramesh.cli --quiet encode {small_input} -o "$MNT/old.smsh" \\
            --bases 20 --force
        echo "old: $(cat "$MNT/old.smsh")"
    """)
    for name, target in (("decode", "out.npz"), ("decode_named", "out2.npz"),
                         ("encode", "x.smsh"), ("force", "old.smsh")):
        err = res["err"][name]
        assert res["rc"][name] == 5, (name, err)
        assert err.count("\n") == 1 and "Traceback" not in err, (name, err)
        assert f"{target}: cannot write: no space left on device (ENOSPC)" in err, (name, err)
    assert sorted(res["left"]) == ["filler", "old.smsh"]
    assert res["old"] == "keep"


def test_read_only_file_system(tmp_path, small_input):
    res = run_in_small_fs(tmp_path, 256, f"""
        mount -o remount,ro "$MNT"
        run encode "$PY" -m spectramesh.cli --quiet encode {small_input} -o "$MNT/x.smsh"
        run decode "$PY" -m spectramesh.cli --quiet convert {small_input} "$MNT/x.usda"
    """)
    for name in ("encode", "decode"):
        assert res["rc"][name] == 5, res["err"][name]
        assert "cannot write: read-only file system (EROFS)" in res["err"][name]
    assert res["left"] == []


# --------------------------------------------------------------------------- refusals


def test_pickled_npz_is_refused_without_advice_to_unpickle(tmp_path):
    """numpy's own refusal says to load the file with allow_pickle; ours says no."""
    path = tmp_path / "evil.npz"
    np.savez(path, vertices=np.array([{"payload": 1}], dtype=object), faces=np.zeros((1, 3)))
    with pytest.raises(UnreadableFileError) as info:
        io.read(path)
    msg = str(info.value)
    assert "Python objects" in msg and "never unpickles" in msg
    from spectramesh.fuzz.readers import UNSAFE_HINTS

    assert not any(h in msg.lower() for h in UNSAFE_HINTS)
    # A pickle in a .npy file named .npz, and a plain pickle: not a zip archive at all.
    np.save(tmp_path / "x.npy", np.array([None], dtype=object), allow_pickle=True)
    shutil.copy(tmp_path / "x.npy", tmp_path / "x.npz")
    import pickle

    (tmp_path / "p.npz").write_bytes(pickle.dumps({"vertices": 1}))
    for name in ("x.npz", "p.npz"):
        with pytest.raises(UnreadableFileError, match="not a zip archive"):
            io.read(tmp_path / name)


def test_npz_zip_bomb_and_oversized_arrays_are_refused(tmp_path):
    import io as _io
    import zipfile

    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        buf = _io.BytesIO()
        np.save(buf, np.zeros((20_000_000,)))
        z.writestr("vertices.npy", buf.getvalue())
        z.writestr("faces.npy", buf.getvalue()[:200])
    with pytest.raises(UnreadableFileError, match="expand|declares"):
        io.read(path)


@pytest.mark.parametrize("uri", ["/dev/zero", "../outside.bin", "http://example.com/b.bin",
                                 "file:///etc/passwd", "sub/../../outside.bin"])
def test_gltf_buffers_only_from_the_gltf_folder(tmp_path, uri):
    """An untrusted .gltf must not make the reader open other files (or /dev/zero)."""
    import json

    V, F = synthetic.icosphere(1)
    src = tmp_path / "ok.gltf"
    io.write(src, synthetic.bend_animation(V, F, frames=2))
    doc = json.loads(src.read_text())
    doc["buffers"][0]["uri"] = uri
    (tmp_path / "outside.bin").write_bytes(b"\0" * 10)
    bad = tmp_path / "sub" / "bad.gltf"
    bad.parent.mkdir()
    bad.write_text(json.dumps(doc))
    t0 = time.perf_counter()
    with pytest.raises(UnreadableFileError, match="only from files in the glTF's folder"):
        io.read(bad)
    assert time.perf_counter() - t0 < 5


def test_usd_crash_is_a_clean_refusal():
    """A .usdc the fuzzer found that crashes usd-core (SIGSEGV) is read in a child
    process: an UnreadableFileError, and this process lives on. The child's address space
    may grow by 512 MiB + 32 bytes a file byte."""
    crashes = Path(__file__).parent / "fuzz" / "crashes"
    with pytest.raises(UnreadableFileError, match="not a readable USD stage"):
        io.read(crashes / "usdc-usd-core-segfault-32dee5f5.usdc")
    # 3.7 KB that made usd-core take 2.7 GB and 30 s before it refused them: refused
    # under the isolated reader's memory limit.
    with pytest.raises(UnreadableFileError, match="not a readable USD stage"):
        io.read(crashes / "usdc-usd-core-2.7GB-30s-59baa700.usdc")


def test_decode_of_a_stream_to_a_folder_that_vanished(tmp_path, small_input, capsys):
    stream = tmp_path / "s.smsh"
    stream.write_bytes(spectramesh.encode(io.read(small_input), bases=20, workers=1))
    rc = main(["--quiet", "decode", str(stream), "-o", str(tmp_path / "gone" / "x.npz")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_complex_or_text_arrays_are_not_numbers(tmp_path):
    """Found by the campaign: an .npz of complex vertices was read with its imaginary
    part dropped (a ComplexWarning); text arrays were parsed as numbers."""
    V, F = synthetic.icosphere(1)
    for bad in (V.astype(complex)[None] * (1 + 1j), V.astype(str)[None]):
        path = tmp_path / f"bad_{bad.dtype.kind}.npz"
        np.savez(path, vertices=bad, faces=F)
        with pytest.raises(InputError, match="real numbers"):
            io.read(path)
