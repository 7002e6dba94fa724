"""PC2 and MDD point caches: round trips round positions to float32; faces come from a mesh."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from spectramesh.animation import Animation
from spectramesh.errors import (
    InconsistentFramesError,
    InputError,
    OutputExistsError,
    UnreadableFileError,
)
from spectramesh.io import read, write
from spectramesh.io.pointcache import read_mdd, read_pc2, write_mdd, write_pc2
from spectramesh.samples import synthetic


@pytest.fixture
def anim() -> Animation:
    V, F = synthetic.bumpy_sphere(1)
    return synthetic.bend_animation(V, F, frames=6)


@pytest.fixture
def mesh(anim, tmp_path):
    path = tmp_path / "mesh.npz"
    write(path, Animation(anim.vertices[:1], anim.faces))
    return path


def _as_float32(X):
    return X.astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_round_trip_rounds_to_float32(anim, mesh, tmp_path, ext):
    out = tmp_path / f"cache.{ext}"
    write(out, anim)
    back = read(out, mesh=mesh)
    assert np.array_equal(back.vertices, _as_float32(anim.vertices))
    assert not np.array_equal(back.vertices, anim.vertices)  # float32, not exact
    assert np.array_equal(back.faces, anim.faces)
    assert back.fps == pytest.approx(30.0)
    np.testing.assert_allclose(back.times, anim.frame_times(), atol=1e-6)
    with pytest.raises(OutputExistsError):
        write(out, anim)


def test_pc2_layout_follows_the_spec(anim, tmp_path):
    out = tmp_path / "c.pc2"
    write_pc2(out, anim)
    raw = out.read_bytes()
    magic, version, n, start, rate, samples = struct.unpack("<12siiffi", raw[:32])
    assert (magic, version, n, start, rate, samples) == (b"POINTCACHE2\0", 1, anim.n_vertices,
                                                         0.0, 1.0, anim.n_frames)
    X = np.frombuffer(raw[32:], dtype="<f4").reshape(anim.vertices.shape)
    assert np.array_equal(X, anim.vertices.astype(np.float32))


def test_mdd_layout_follows_the_spec(anim, tmp_path):
    out = tmp_path / "c.mdd"
    write_mdd(out, anim)
    raw = out.read_bytes()
    frames, n = struct.unpack(">ii", raw[:8])
    assert (frames, n) == (anim.n_frames, anim.n_vertices)
    times = np.frombuffer(raw[8:8 + 4 * frames], dtype=">f4")
    np.testing.assert_allclose(times, np.arange(frames) / 30.0, rtol=1e-6)
    X = np.frombuffer(raw[8 + 4 * frames:], dtype=">f4").reshape(anim.vertices.shape)
    assert np.array_equal(X, anim.vertices.astype(np.float32))


def _pc2_bytes(X, start=0.0, rate=1.0):
    head = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, X.shape[1], start, rate, X.shape[0])
    return head + X.astype("<f4").tobytes()


def test_pc2_times_from_start_and_sample_rate(anim, tmp_path):
    p = tmp_path / "c.pc2"
    p.write_bytes(_pc2_bytes(anim.vertices, start=10.0, rate=2.0))
    a = read_pc2(p, faces=anim.faces)
    np.testing.assert_allclose(a.times, (10 + 2 * np.arange(anim.n_frames)) / 30.0)
    assert a.fps == pytest.approx(15.0)  # one sample every 2 frames of 30 fps
    b = read_pc2(p, faces=anim.faces, fps=24)
    np.testing.assert_allclose(b.times, (10 + 2 * np.arange(anim.n_frames)) / 24.0)


def test_pc2_times_round_trip_when_fps_is_given(anim, tmp_path):
    a = Animation(anim.vertices, anim.faces, times=2.0 + np.arange(anim.n_frames) / 24)
    write_pc2(tmp_path / "c.pc2", a)
    back = read_pc2(tmp_path / "c.pc2", faces=a.faces, fps=24)
    np.testing.assert_allclose(back.times, a.times, rtol=1e-6)


def test_mdd_fps_snaps_float32_times(anim, tmp_path):
    a = Animation(anim.vertices, anim.faces, fps=29.97)
    write_mdd(tmp_path / "c.mdd", a)
    assert read_mdd(tmp_path / "c.mdd", faces=a.faces).fps == 29.97


def test_mdd_with_zero_times_keeps_them_aside(anim, tmp_path):
    p = tmp_path / "c.mdd"
    X = anim.vertices
    p.write_bytes(struct.pack(">ii", X.shape[0], X.shape[1]) + bytes(4 * X.shape[0])
                  + X.astype(">f4").tobytes())
    a = read_mdd(p, faces=anim.faces)
    assert a.times is None and np.all(a.extras["mdd_times"] == 0)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_truncated_and_padded_files_are_refused(anim, tmp_path, ext):
    full = tmp_path / f"full.{ext}"
    write(full, anim)
    raw = full.read_bytes()
    cut = tmp_path / f"cut.{ext}"
    for n in (0, 5, 20, 31, 40, len(raw) // 2, len(raw) - 1):
        cut.write_bytes(raw[:n])
        with pytest.raises(UnreadableFileError):
            read(cut, faces=anim.faces)
    cut.write_bytes(raw[: len(raw) - 1])
    with pytest.raises(UnreadableFileError, match="truncated"):
        read(cut, faces=anim.faces)
    cut.write_bytes(raw + b"\0\0\0\0")
    with pytest.raises(UnreadableFileError, match="trailing"):
        read(cut, faces=anim.faces)


def test_pc2_bad_magic_and_version(anim, tmp_path):
    raw = bytearray(_pc2_bytes(anim.vertices))
    p = tmp_path / "c.pc2"
    p.write_bytes(b"POINTCACHE3\0" + raw[12:])
    with pytest.raises(UnreadableFileError, match="not a PC2"):
        read_pc2(p, faces=anim.faces)
    raw[12:16] = struct.pack("<i", 2)
    p.write_bytes(bytes(raw))
    with pytest.raises(UnreadableFileError, match="version 2"):
        read_pc2(p, faces=anim.faces)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_faces_required(anim, tmp_path, ext):
    out = tmp_path / f"c.{ext}"
    write(out, anim)
    with pytest.raises(InputError, match="mesh="):
        read(out)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_mesh_vertex_count_must_match(anim, tmp_path, ext):
    out = tmp_path / f"c.{ext}"
    write(out, anim)
    V, F = synthetic.icosphere(2)
    other = tmp_path / "other.npz"
    write(other, Animation(V, F))
    with pytest.raises(InconsistentFramesError, match="points"):
        read(out, mesh=other)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_companion_obj_is_written_and_found(anim, tmp_path, ext):
    out = tmp_path / f"walk.{ext}"
    write(out, anim, write_mesh=True)
    # Named after the final output, not the temporary file; nothing else left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["walk.obj", f"walk.{ext}"])
    back = read(out)  # finds walk.obj
    assert np.array_equal(back.faces, anim.faces)
    assert np.array_equal(back.vertices, _as_float32(anim.vertices))
