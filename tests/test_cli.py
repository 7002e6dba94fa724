"""The command line: exit codes, one-line errors, info/convert/eval, and an independent
check of the metrics that ``eval --json`` reports."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import shared_file
from spectramesh import io
from spectramesh.animation import Animation
from spectramesh.cli.commands import main
from spectramesh.samples import synthetic


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "spectramesh.cli", *args],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture
def sphere_anim() -> Animation:
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=6)


def _one_line_error(proc, code):
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert lines[0].startswith("spectramesh: error:")


def test_usage_error_exit_2():
    _one_line_error(run_cli("convert"), 2)
    _one_line_error(run_cli("nonsense"), 2)


def test_missing_file_exit_3(tmp_path):
    _one_line_error(run_cli("info", str(tmp_path / "nope.npz")), 3)


def test_bad_input_exit_3(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, vertices=np.full((2, 4, 3), np.nan), faces=np.array([[0, 1, 2]]))
    _one_line_error(run_cli("info", str(bad)), 3)
    out_of_range = tmp_path / "oor.npz"
    np.savez(out_of_range, vertices=np.zeros((2, 3, 3)), faces=np.array([[0, 1, 5]]))
    proc = run_cli("convert", str(out_of_range), str(tmp_path / "x.npz"))
    _one_line_error(proc, 3)
    assert "outside" in proc.stderr
    assert not (tmp_path / "x.npz").exists()


def test_debug_shows_traceback(tmp_path):
    proc = run_cli("--debug", "info", str(tmp_path / "nope.npz"))
    assert proc.returncode == 3
    assert "Traceback" in proc.stderr


def test_convert_refuses_overwrite_without_force(tmp_path, sphere_anim):
    src = tmp_path / "a.npz"
    io.write(src, sphere_anim)
    dst = tmp_path / "b.npz"
    dst.write_bytes(b"keep me")
    proc = run_cli("convert", str(src), str(dst))
    _one_line_error(proc, 2)
    assert dst.read_bytes() == b"keep me"
    assert main(["-q", "convert", str(src), str(dst), "--force"]) == 0
    back = io.read(dst)
    np.testing.assert_array_equal(back.vertices, sphere_anim.vertices)


def test_info_json(tmp_path, sphere_anim, capsys):
    src = tmp_path / "a.npz"
    io.write(src, sphere_anim)
    assert main(["info", str(src), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 6 and info["vertices"] == sphere_anim.n_vertices
    assert info["mesh"]["connected_components"] == 1
    assert info["mesh"]["boundary_edges"] == 0


def test_info_describes_non_animation_files(tmp_path, capsys):
    p = tmp_path / "notes.md"
    p.write_text("hello")
    assert main(["info", str(p), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] is None


def _kg_reference(A, B):
    """Karni–Gotsman error written out frame by frame (per-frame centroid)."""
    num = 0.0
    den = 0.0
    for a, b in zip(A, B, strict=True):
        num += float(((a - b) ** 2).sum())
        den += float(((a - a.mean(axis=0)) ** 2).sum())
    return 100.0 * np.sqrt(num / den)


def _lr_reference(A, B, F):
    """Ring-1 ARAP energy of eq. (10)-(11), one vertex at a time (slow, obvious)."""
    n = A.shape[1]
    nbrs = [set() for _ in range(n)]
    for a, b, c in F:
        for i, j in ((a, b), (b, c), (c, a)):
            nbrs[i].add(j)
            nbrs[j].add(i)
    total = 0.0
    for X, Y in zip(A, B, strict=True):
        e_frame = 0.0
        for i in range(n):
            js = sorted(nbrs[i])
            if not js:
                continue
            w = np.array([1.0 / (len(nbrs[i]) + len(nbrs[j])) for j in js])
            P = X[i] - X[js]  # original edges
            Q = Y[i] - Y[js]  # decoded edges
            S = (P * w[:, None]).T @ Q
            U, _, Vt = np.linalg.svd(S)
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
            R = Vt.T @ D @ U.T
            e_frame += float((w * ((P @ R.T - Q) ** 2).sum(axis=1)).sum())
        total += e_frame
    return total / len(A)


def _noisy_moved(A, seed=0):
    rng = np.random.default_rng(seed)
    diag = np.linalg.norm(np.ptp(A.reshape(-1, 3), axis=0))
    B = A + rng.normal(scale=1e-3 * diag, size=A.shape)
    for f in range(len(B)):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        B[f] = B[f] @ R.T + rng.normal(size=3) * 0.01 * diag
    return B


def _eval_json(tmp_path, A, B, F, capsys):
    io.write(tmp_path / "a.npz", Animation(A, F))
    io.write(tmp_path / "b.npz", Animation(B, F))
    assert main(["eval", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_eval_agrees_with_independent_metrics(tmp_path, capsys):
    V, F = synthetic.bumpy_sphere(2)
    A = synthetic.bend_animation(V, F, frames=4).vertices
    B = _noisy_moved(A)
    res = _eval_json(tmp_path, A, B, F, capsys)
    for key in ("kg", "lr", "lr_rel", "sted", "rms_bbox", "max_bbox"):
        assert key in res and np.isfinite(res[key])
    assert res["kg"] == pytest.approx(_kg_reference(A, B), rel=1e-6)
    assert res["lr"] == pytest.approx(_lr_reference(A, B, F), rel=1e-6)


@pytest.mark.data
def test_eval_real_sequence_independent(tmp_path, capsys):
    d = np.load(shared_file("horse_gallop/horse_gallop.npz"))
    A = d["vertices"][:3].astype(np.float64)
    F = d["faces"].astype(np.int64)
    B = _noisy_moved(A, seed=1)
    res = _eval_json(tmp_path, A, B, F, capsys)
    assert res["kg"] == pytest.approx(_kg_reference(A, B), rel=1e-6)
    assert res["lr"] == pytest.approx(_lr_reference(A, B, F), rel=1e-6)


def test_eval_with_stream_reports_bpvf(tmp_path, sphere_anim, capsys):
    io.write(tmp_path / "a.npz", sphere_anim)
    (tmp_path / "s.bin").write_bytes(b"\0" * 1000)
    assert main(["eval", str(tmp_path / "a.npz"), str(tmp_path / "a.npz"), "--json",
                 "--stream", str(tmp_path / "s.bin")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["bpvf"] == pytest.approx(8000 / (6 * sphere_anim.n_vertices))
    assert res["kg"] == 0.0


def test_eval_shape_mismatch_is_input_error(tmp_path, sphere_anim):
    io.write(tmp_path / "a.npz", sphere_anim)
    io.write(tmp_path / "b.npz", Animation(sphere_anim.vertices[:3], sphere_anim.faces))
    _one_line_error(run_cli("eval", str(tmp_path / "a.npz"), str(tmp_path / "b.npz")), 3)
