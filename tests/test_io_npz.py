"""NumPy ``.npz`` animations: the round trip is exact (float64 stored as given)."""

from __future__ import annotations

import numpy as np
import pytest

from spectramesh.animation import Animation
from spectramesh.errors import OutputExistsError, UnreadableFileError
from spectramesh.io import read, write
from spectramesh.samples import synthetic


@pytest.fixture
def anim() -> Animation:
    V, F = synthetic.bumpy_sphere(1)
    a = synthetic.bend_animation(V, F, frames=4)
    a.vertices[0, 0] = [np.pi * 1e-7, -1 / 3, 2.0**-40]
    return a


def test_round_trip_is_exact_float64(anim, tmp_path):
    out = tmp_path / "a.npz"
    write(out, anim)
    back = read(out)
    assert np.array_equal(back.vertices, anim.vertices) and back.vertices.dtype == np.float64
    assert np.array_equal(back.faces, anim.faces) and back.faces.dtype == np.int64
    assert back.fps == anim.fps and back.name == anim.name and back.times is None


def test_times_name_and_extras_survive(anim, tmp_path):
    times = np.array([0.0, 0.1, 0.25, 0.3])  # uneven: no fps derived
    a = Animation(anim.vertices, anim.faces, times=times, name="walk",
                  extras={"authored_to_welded": np.arange(anim.n_vertices)})
    write(tmp_path / "a.npz", a)
    back = read(tmp_path / "a.npz")
    assert np.array_equal(back.times, times) and back.fps is None and back.name == "walk"
    assert np.array_equal(back.extras["authored_to_welded"], np.arange(anim.n_vertices))


def test_float32_input_widens_losslessly(anim, tmp_path):
    p = tmp_path / "f32.npz"
    X32 = anim.vertices.astype(np.float32)
    np.savez(p, vertices=X32, faces=anim.faces.astype(np.int32))
    back = read(p)
    assert back.vertices.dtype == np.float64 and np.array_equal(back.vertices, X32)
    assert back.name == "f32"  # the file stem when no name is stored


def test_overwrite_needs_force(anim, tmp_path):
    out = tmp_path / "a.npz"
    write(out, anim)
    with pytest.raises(OutputExistsError):
        write(out, anim)
    write(out, Animation(anim.vertices[:1], anim.faces), force=True)
    assert read(out).n_frames == 1
    assert [p.name for p in tmp_path.iterdir()] == ["a.npz"]


def test_missing_arrays_and_junk(tmp_path):
    p = tmp_path / "partial.npz"
    np.savez(p, vertices=np.zeros((1, 3, 3)))
    with pytest.raises(UnreadableFileError, match="faces"):
        read(p)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(UnreadableFileError):
        read(junk)
    with pytest.raises(UnreadableFileError, match="no such file"):
        read(tmp_path / "absent.npz")
