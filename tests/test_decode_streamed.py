"""`spectramesh decode -o` writes .npz files and OBJ folders frame by frame (issue 24):
the same files as a whole decode, nothing left behind on failure."""

from __future__ import annotations

import numpy as np
import pytest

from spectramesh import codec, io
from spectramesh.cli.commands import main
from spectramesh.codec import encode
from spectramesh.samples import datasets, synthetic


def _close(A: np.ndarray, B: np.ndarray) -> bool:
    diag = np.linalg.norm(np.ptp(B.reshape(-1, 3), axis=0))
    return A.shape == B.shape and float(np.abs(A - B).max()) <= 1e-12 * diag


@pytest.fixture(scope="module")
def stream() -> bytes:
    V, F = synthetic.bumpy_sphere(2)
    anim = synthetic.bend_animation(V, F, frames=14, amount=0.7)
    return encode(anim, clusters=2, bases=30)


@pytest.fixture(scope="module")
def ghost_stream() -> bytes:
    V, F = synthetic.bumpy_sphere(1)
    coarse = synthetic.bend_animation(V, F, frames=6, amount=0.8)
    anim = datasets.refine(coarse, levels=2, detail=1.0)
    return encode(anim, ghost=200, tool="vertex", pca_step=5e-4)


@pytest.mark.parametrize("out", ["clip.npz", "frames"])
def test_streamed_outputs_equal_a_whole_decode(tmp_path, stream, out):
    src = tmp_path / "clip.smsh"
    src.write_bytes(stream)
    target = tmp_path / out
    assert main(["decode", str(src), "-o", str(target), "--engine", "python", "-q"]) == 0
    ref = codec.decode(stream)
    got = io.read(target)
    # frame by frame (decode_frames) and whole (decode) agree to rounding, not bit for bit
    # (the rigid motion is applied per frame there, per cluster here)
    assert _close(got.vertices, ref.vertices)
    assert np.array_equal(got.faces, ref.faces)
    if out.endswith(".npz"):
        assert got.fps == ref.fps and got.name == ref.name


def test_streamed_npz_of_a_frame_selection(tmp_path, stream):
    src = tmp_path / "clip.smsh"
    src.write_bytes(stream)
    target = tmp_path / "part.npz"
    assert main(["decode", str(src), "-o", str(target), "--frames", "3:9", "--engine",
                 "python", "-q"]) == 0
    ref = codec.decode(stream, frames=slice(3, 9))
    got = io.read(target)
    assert _close(got.vertices, ref.vertices)
    assert got.n_frames == 6


def test_stream_faces_equal_the_decoded_faces(stream, ghost_stream):
    for data in (stream, ghost_stream):
        assert np.array_equal(codec.stream_faces(data), codec.decode(data, frames=[0]).faces)


def test_a_failing_decode_leaves_nothing(tmp_path, stream):
    bad = bytearray(stream)
    bad[len(bad) // 2] ^= 0xFF  # a CRC mismatch
    src = tmp_path / "bad.smsh"
    src.write_bytes(bytes(bad))
    for out in ("x.npz", "seq"):
        assert main(["decode", str(src), "-o", str(tmp_path / out), "--engine", "python",
                     "-q"]) != 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.smsh"]
