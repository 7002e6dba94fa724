"""spectramesh on Dask (issue 13): a LocalCluster of two worker processes encodes and
decodes several small clips and one long one to the serial encoder's bytes; a corrupt
input is reported without stopping the rest; --resume skips finished outputs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import spectramesh
from spectramesh import io
from spectramesh.bitstream import SectionTag
from spectramesh.cli.commands import main
from spectramesh.codec import Decoder
from spectramesh.distributed import clips as sd
from spectramesh.errors import FormatError, UsageError
from spectramesh.samples import synthetic

SMALL = {"clusters": 2, "bases": 20}  # small and fast
SMALL_ARGS = ("--clusters", "2", "--bases", "20")


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 single-threaded worker processes, for the whole module."""
    with sd.connect("local:2") as c:
        yield c


@pytest.fixture(scope="module")
def mesh():
    return synthetic.bumpy_sphere(2)  # 162 vertices


@pytest.fixture(scope="module")
def library(tmp_path_factory, mesh):
    """Three small clips, a corrupt one second, and the serial encoder's streams."""
    d = tmp_path_factory.mktemp("clips")
    V, F = mesh
    paths, streams = [], {}
    for k in range(3):
        anim = synthetic.bend_animation(V, F, frames=12 + 4 * k, seed=k)
        p = d / f"clip{k}.npz"
        io.write(p, anim)
        paths.append(p)
        streams[p.name] = spectramesh.encode(anim, workers=1, **SMALL)
    bad = d / "broken.npz"
    bad.write_bytes(paths[0].read_bytes()[:200])  # a truncated zip
    paths.insert(1, bad)
    return d, paths, streams


@pytest.fixture(scope="module")
def long_clip(tmp_path_factory, mesh):
    """A clip long enough for 4 clusters, and its serial stream."""
    V, F = mesh
    anim = synthetic.bend_animation(V, F, frames=64, seed=7)
    p = tmp_path_factory.mktemp("long") / "long.npz"
    io.write(p, anim)
    return p, anim, spectramesh.encode(anim, workers=1, clusters=4, bases=20)


# --------------------------------------------------------------------------- the API


def test_library_of_clips_matches_serial_and_survives_a_corrupt_input(client, library,
                                                                      tmp_path):
    d, paths, streams = library
    res = sd.encode_many(paths, tmp_path / "out", client=client, **SMALL)
    assert [Path(r.input).name for r in res] == [p.name for p in paths]  # in order
    bad = res[1]
    assert not bad.ok and bad.exit_code == 3 and bad.error_type == "UnreadableFileError"
    assert "broken.npz" in bad.error
    assert not (tmp_path / "out" / "broken.smsh").exists()
    for r in res[:1] + res[2:]:
        assert r.ok and not r.skipped and r.worker.startswith("tcp://")
        assert Path(r.output).read_bytes() == streams[Path(r.input).name]
        assert r.bytes == len(streams[Path(r.input).name])
        assert r.frames == io.read(r.input).n_frames and r.vertices == 162
    # both workers took clips (three clips of about the same cost, two workers)
    assert len({r.worker for r in res if r.ok}) == 2


def test_long_clip_clusters_spread_over_workers(client, long_clip, tmp_path):
    path, anim, serial = long_clip
    r, = sd.encode_many([path], tmp_path, client=client, split=True, clusters=4, bases=20)
    assert r.ok, r.error
    assert Path(r.output).read_bytes() == serial
    assert r.cluster_tasks == 4 and len(r.cluster_workers) == 2
    # the decoder's clusters too; the output written by the workers (a shared folder)
    d, = sd.decode_many([r.output], tmp_path / "dec", client=client, split=True)
    assert d.ok, d.error
    assert d.cluster_tasks == 4
    np.testing.assert_array_equal(io.read(d.output).vertices,
                                  spectramesh.decode(serial, workers=1).vertices)


def test_rate_control_bases_on_workers(client, mesh, tmp_path):
    """A target: the search runs in the clip's task, the bases of its candidates' clusters
    go to the workers; the stream is the serial one."""
    V, F = mesh
    anim = synthetic.bend_animation(V, F, frames=60, seed=5)
    path = tmp_path / "rc.npz"
    io.write(path, anim)
    settings = {"tool": "spectral", "target_kg": 2.0, "clusters": 3}
    r, = sd.encode_many([path], tmp_path / "out", client=client, split=True, **settings)
    assert r.ok, r.error
    assert Path(r.output).read_bytes() == spectramesh.encode(anim, workers=1, **settings)
    assert r.cluster_tasks == 3 and r.detail["stats"]["target_met"]


def test_trajectory_tool_and_sent_inputs_match_serial(client, library, tmp_path):
    d, paths, _ = library
    good = [p for p in paths if p.name != "broken.npz"]
    res = sd.encode_many(good, tmp_path, client=client, send=True, tool="vertex")
    for p, r in zip(good, res, strict=True):
        assert r.ok and r.sent
        assert Path(r.output).read_bytes() == spectramesh.encode(io.read(p), workers=1,
                                                                 tool="vertex")


def test_worker_that_sees_another_file_gets_the_bytes(client, library, tmp_path,
                                                     monkeypatch):
    """The workers are told (falsely) that they see the inputs as this process does; at
    the task they find another file there, and the input is sent again as bytes."""
    d, paths, streams = library
    good = [p for p in paths if p.name != "broken.npz"]
    fake = [("file", 1, 1)] * len(good)
    monkeypatch.setattr(sd, "_fingerprints", lambda ps: fake[:len(ps)])
    monkeypatch.setattr(client, "run", lambda fn, *a, **k: {"w": fake[:len(a[0])]})
    res = sd.encode_many(good, tmp_path, client=client, **SMALL)
    for r in res:
        assert r.ok and r.sent, r.error
        assert Path(r.output).read_bytes() == streams[Path(r.input).name]


def test_obj_folder_sent_as_animation(client, mesh, tmp_path):
    V, F = mesh
    anim = synthetic.bend_animation(V, F, frames=5, seed=3)
    folder = tmp_path / "walk_obj"
    io.write(folder, anim)
    r, = sd.encode_many([folder], tmp_path / "out", client=client, send=True, **SMALL)
    assert r.ok and r.sent, r.error
    assert Path(r.output).name == "walk_obj.smsh"
    assert Path(r.output).read_bytes() == spectramesh.encode(io.read(folder), workers=1,
                                                             **SMALL)


def test_resume_skips_finished_and_redoes_damaged(client, library, tmp_path):
    d, paths, streams = library
    out = tmp_path / "out"
    first = sd.encode_many(paths, out, client=client, **SMALL)
    assert [r.ok for r in first] == [True, False, True, True]
    damaged = out / "clip2.smsh"
    damaged.write_bytes(damaged.read_bytes()[:-3])  # truncated: fails its CRC check
    stamp = (out / "clip0.smsh").stat().st_mtime_ns
    again = sd.encode_many(paths, out, client=client, resume=True, **SMALL)
    assert [r.skipped for r in again] == [True, False, True, False]
    assert again[3].ok and "did not verify" in again[3].note
    assert damaged.read_bytes() == streams["clip2.npz"]
    assert (out / "clip0.smsh").stat().st_mtime_ns == stamp  # not touched
    # without --resume or --force an existing output is this clip's error, not the run's
    third = sd.encode_many(paths[:1] + paths[2:], out, client=client, **SMALL)
    assert all(not r.ok and r.exit_code == 2 for r in third)


def test_on_dask_and_worker_errors(client, long_clip):
    path, anim, serial = long_clip
    with sd.on_dask(client) as runner:
        assert spectramesh.encode(anim, workers=1, clusters=4, bases=20) == serial
        bad = bytearray(serial)
        _, off = Decoder(serial).stream.section(SectionTag.COEFFICIENTS, 2)
        bad[off + 8] ^= 0xFF  # a payload byte: the section's CRC fails at once
        with pytest.raises(FormatError):
            spectramesh.decode(bytes(bad), workers=1)
    assert runner.tasks == 4 and len(runner.workers) == 2


# --------------------------------------------------------------------------- the CLI


def _records(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def test_cli_scheduler_json_table_and_resume(client, library, tmp_path, capsys):
    d, paths, streams = library
    address = client.scheduler.address
    out = tmp_path / "out"
    args = ["encode", *map(str, paths), "-o", f"{out}/", "--scheduler", address,
            *SMALL_ARGS, "--json", "--no-quality"]
    assert main(args) == 3  # the corrupt input's code; the others done
    cap = capsys.readouterr()
    recs = _records(cap.out)
    assert [Path(r["input"]).name for r in recs] == [p.name for p in paths]
    assert [r["ok"] for r in recs] == [True, False, True, True]
    assert recs[1]["exit_code"] == 3 and recs[1]["error_type"] == "UnreadableFileError"
    assert recs[0]["worker"].startswith("tcp://") and recs[0]["bytes"] == len(
        streams["clip0.npz"])
    assert recs[0]["params"]["clusters"] == 2 and "encode_s" in recs[0]["times"]
    table = cap.err[cap.err.index("clip "):]
    assert "bpvf" in table and "FAILED (UnreadableFileError)" in table
    assert "3 coded, 0 skipped, 1 failed" in table
    for name, data in streams.items():
        assert (out / name.replace(".npz", ".smsh")).read_bytes() == data

    assert main(args + ["--resume"]) == 3
    recs = _records(capsys.readouterr().out)
    assert [r.get("skipped", False) for r in recs] == [True, False, True, True]

    # decode the streams on the cluster into a folder the workers see, the scheduler
    # named by its scheduler file this time
    smsh = sorted(out.glob("*.smsh"))
    # (as `dask scheduler --scheduler-file` writes it; Client.write_scheduler_file of
    # distributed 2026.11 fails to serialise its own metrics)
    (tmp_path / "scheduler.json").write_text(json.dumps({"type": "Scheduler",
                                                          "address": address}))
    assert main(["decode", *map(str, smsh), "-o", f"{tmp_path / 'dec'}/", "--scheduler",
                 str(tmp_path / "scheduler.json"), "--json"]) == 0
    recs = _records(capsys.readouterr().out)
    assert all(r["ok"] and r["frames"] == r["stream_frames"] for r in recs)
    for s in smsh:
        np.testing.assert_array_equal(
            io.read(tmp_path / "dec" / s.name.replace(".smsh", ".npz")).vertices,
            spectramesh.decode(s.read_bytes(), workers=1).vertices)


def test_cli_local_cluster_started_and_stopped(long_clip, tmp_path, capsys):
    path, anim, serial = long_clip
    out = tmp_path / "long.smsh"
    assert main(["encode", str(path), "-o", str(out), "--scheduler", "local:2",
                 "--clusters", "4", "--bases", "20"]) == 0
    err = capsys.readouterr().err
    assert out.read_bytes() == serial
    # one clip on two worker threads: its clusters became tasks, on both workers
    assert "(+1 for its clusters)" in err and "2 workers, 2 threads" in err


def test_cli_refusals(library, tmp_path):
    d, paths, _ = library
    with pytest.raises(UsageError, match="stdin"):
        from spectramesh.cli.commands import build_parser
        from spectramesh.cli.distributed import run_distributed

        args = build_parser().parse_args(["encode", "-", "--scheduler", "local"])
        from spectramesh.cli.base import output_plan

        run_distributed(args, "encode", output_plan(["-"], None, lambda p: p))
    assert main(["decode", str(paths[0]), "--scheduler", "local", "--original",
                 str(paths[0])]) == 2


def test_local_resume_without_scheduler(library, tmp_path, capsys):
    d, paths, streams = library
    out = tmp_path / "clip0.smsh"
    assert main(["encode", str(paths[0]), "-o", str(out), *SMALL_ARGS]) == 0
    stamp = out.stat().st_mtime_ns
    assert main(["encode", str(paths[0]), "-o", str(out), *SMALL_ARGS, "--resume"]) == 0
    assert "skipped (--resume)" in capsys.readouterr().err
    assert out.stat().st_mtime_ns == stamp
    out.write_bytes(b"SMSH\r\n")  # damaged
    assert main(["encode", str(paths[0]), "-o", str(out), *SMALL_ARGS, "--resume"]) == 0
    assert "does not verify" in capsys.readouterr().err
    assert out.read_bytes() == streams["clip0.npz"]
    # decode outputs: verified by their CRCs and counts
    npz = tmp_path / "clip0.npz"
    assert main(["decode", str(out), "-o", str(npz)]) == 0
    assert main(["decode", str(out), "-o", str(npz), "--resume"]) == 0
    assert "skipped (--resume)" in capsys.readouterr().err


# --------------------------------------------------------------------------- pieces


def test_parse_scheduler():
    assert sd.parse_scheduler("local:3") == ("local", 3)
    assert sd.parse_scheduler("local")[0] == "local"
    assert sd.parse_scheduler("tcp://10.0.0.1:8786") == ("remote", "tcp://10.0.0.1:8786")
    for bad in ("local:0", "local:x", " "):
        with pytest.raises(UsageError):
            sd.parse_scheduler(bad)


def test_unreachable_scheduler_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="cannot reach"):
        with sd.connect("tcp://127.0.0.1:9", timeout_s=1):  # the discard port: nothing
            pass


def test_stale_shared_path_asks_for_the_bytes(tmp_path):
    p = tmp_path / "a.npz"
    p.write_bytes(b"x" * 10)
    stamp = sd.fingerprint(str(p))
    assert sd._local_path(sd.Source(str(p), stamp), None, tmp_path) == str(p)
    p.write_bytes(b"x" * 11)  # another file at that path now
    with pytest.raises(sd.NotShared):
        sd._local_path(sd.Source(str(p), stamp), None, tmp_path)
    assert sd.fingerprint(str(tmp_path / "missing.npz")) is None
    os.mkdir(tmp_path / "seq")
    assert sd.fingerprint(str(tmp_path / "seq")) == ("dir",)


def test_verify_stream_and_animation(long_clip, tmp_path):
    path, anim, serial = long_clip
    s = tmp_path / "s.smsh"
    s.write_bytes(serial)
    sd.verify_stream(str(s))
    s.write_bytes(serial[:-1])
    with pytest.raises(FormatError):
        sd.verify_stream(str(s))
    s.write_bytes(serial)
    sd.verify_animation(str(path), str(s))
    other = tmp_path / "other.npz"
    V, F = synthetic.icosphere(1)
    io.write(other, synthetic.bend_animation(V, F, frames=3))
    with pytest.raises(spectramesh.SpectrameshError, match="vertices"):
        sd.verify_animation(str(other), str(s))


def test_decoder_limits_on_dask(client, long_clip, tmp_path):
    path, anim, serial = long_clip
    src = tmp_path / "long.smsh"
    src.write_bytes(serial)
    d, = sd.decode_many([src], tmp_path / "dec", client=client,
                        limits={"max_vertices": anim.n_vertices - 1})
    assert not d.ok and d.exit_code == 6 and "--max-vertices" in d.error
    d, = sd.decode_many([src], tmp_path / "dec", client=client,
                        limits={"max_vertices": anim.n_vertices})
    assert d.ok, d.error


def test_read_only_output_folder_fails_before_the_work_on_dask(client, long_clip, tmp_path):
    path, _, _ = long_clip
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("root writes into any folder")
        r, = sd.run_clips(client, "encode", [(str(path), str(ro / "x.smsh"))])
        assert not r.ok and r.exit_code == 5 and "x.smsh" in r.error
    finally:
        ro.chmod(0o755)
