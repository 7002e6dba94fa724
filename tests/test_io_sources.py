"""Frame sources (issue 24): frames read on demand agree with the whole-file readers."""

from __future__ import annotations

import os

import numpy as np
import pytest

from spectramesh import io
from spectramesh.animation import Animation
from spectramesh.errors import InconsistentFramesError, NonFiniteError, UnreadableFileError
from spectramesh.samples import synthetic


@pytest.fixture(scope="module")
def clip() -> Animation:
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=17, amount=0.6)


@pytest.mark.parametrize("ext", ["npz", "pc2", "mdd", "obj-folder", "glb"])
def test_frames_equal_the_whole_file_reader(tmp_path, clip, ext):
    path = tmp_path / ("seq" if ext == "obj-folder" else f"clip.{ext}")
    io.write(path, clip, **({"write_mesh": True} if ext in ("pc2", "mdd") else {}))
    full = io.read(path)
    with io.open_frames(path) as src:
        assert (src.n_frames, src.n_vertices) == (full.n_frames, full.n_vertices)
        assert np.array_equal(src.faces, full.faces)
        assert src.fps == full.fps and src.name == full.name
        if full.times is None:
            assert src.times is None
        else:
            assert np.array_equal(src.times, full.times)
        for a, b in [(0, 1), (3, 9), (16, 17), (0, 17), (-4, None)]:
            assert np.array_equal(src.frames(a, b), full.vertices[a:b])
        got = np.concatenate([w for _, w in src.windows(5)])
        assert np.array_equal(got, full.vertices)
        whole = src.animation()
        assert np.array_equal(whole.vertices, full.vertices)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_point_cache_float32_frames_are_the_stored_values(tmp_path, clip, ext):
    path = tmp_path / f"clip.{ext}"
    io.write(path, clip, write_mesh=True)
    with io.open_frames(path) as src:
        assert src.stored_dtype == np.float32
        X32 = src.frames(2, 7, dtype=np.float32)
        assert X32.dtype == np.float32
        assert np.array_equal(X32, clip.vertices[2:7].astype(np.float32))


@pytest.mark.parametrize("compressed", [True, False])
def test_npz_member_is_read_in_ranges(tmp_path, clip, compressed):
    path = tmp_path / "clip.npz"
    save = np.savez_compressed if compressed else np.savez
    save(path, vertices=clip.vertices, faces=clip.faces, fps=np.float64(24.0))
    with io.open_frames(path) as src:
        assert type(src).__name__ == "NpzFrames"
        assert src.fps == 24.0
        assert np.array_equal(src.frames(5, 11), clip.vertices[5:11])
        assert np.array_equal(src.frames(1, 3), clip.vertices[1:3])  # seeking back


def test_npz_float32_member_widens_exactly(tmp_path, clip):
    path = tmp_path / "clip.npz"
    X32 = clip.vertices.astype(np.float32)
    np.savez(path, vertices=X32, faces=clip.faces)
    with io.open_frames(path) as src:
        assert src.stored_dtype == np.float32
        assert np.array_equal(src.frames(0, 4), X32[:4].astype(np.float64))


def test_truncated_while_reading_is_the_readers_error(tmp_path, clip):
    path = tmp_path / "clip.pc2"
    io.write(path, clip, write_mesh=True)
    src = io.open_frames(path)
    os.truncate(path, path.stat().st_size - 7)
    assert np.array_equal(src.frames(0, 2), clip.vertices[:2].astype(np.float32))
    with pytest.raises(UnreadableFileError, match="truncated while it was read"):
        src.frames(10, 17)
    src.close()


def test_truncated_on_open_is_refused_like_read(tmp_path, clip):
    path = tmp_path / "clip.pc2"
    io.write(path, clip, write_mesh=True)
    os.truncate(path, path.stat().st_size - 12)
    with pytest.raises(UnreadableFileError, match="truncated") as a:
        io.read(path)
    with pytest.raises(UnreadableFileError, match="truncated") as b:
        io.open_frames(path)
    assert str(a.value) == str(b.value)


def test_non_finite_position_names_its_frame(tmp_path, clip):
    X = clip.vertices.copy()
    X[9, 4, 1] = np.nan
    path = tmp_path / "clip.npz"
    np.savez(path, vertices=X, faces=clip.faces)
    with io.open_frames(path) as src:
        assert src.frames(0, 9).shape[0] == 9  # the frames before are fine
        with pytest.raises(NonFiniteError, match="frame 9, vertex 4"):
            src.frames(5, 12)


def test_obj_frame_with_other_vertex_count_is_refused_when_read(tmp_path, clip):
    folder = tmp_path / "seq"
    io.write(folder, clip)
    files = sorted(folder.glob("*.obj"))
    files[6].write_text(files[6].read_text() + "v 0 0 0\n")  # one vertex more
    with io.open_frames(folder) as src:
        assert src.frames(0, 5).shape[0] == 5
        with pytest.raises(InconsistentFramesError):
            src.frames(0, 17)


def test_an_animation_is_a_source(clip):
    src = io.open_frames(clip)
    assert np.array_equal(src.frames(4, 8), clip.vertices[4:8])
    assert len(src) == clip.n_frames


def test_missing_file(tmp_path):
    with pytest.raises(UnreadableFileError, match="no such file"):
        io.open_frames(tmp_path / "nothing.pc2")


# ----------------------------------------------------------------------- long clips


def test_long_clip_is_continuous_and_never_repeats(clip):
    from spectramesh.samples.datasets import long_clip, long_clip_frames

    L = long_clip(clip, 600, seed=3)
    assert L.vertices.shape == (600, clip.n_vertices, 3)
    assert np.array_equal(L.faces, clip.faces)
    step = np.linalg.norm(np.diff(L.vertices, axis=0), axis=2).max()
    src_step = np.linalg.norm(np.diff(clip.vertices, axis=0), axis=2).max()
    assert step <= 2.0 * src_step  # no jump: ping-pong play, at most 1.5x speed
    n = clip.n_frames
    gaps = [np.abs(L.vertices[i:i + n] - L.vertices[j:j + n]).max()
            for i in range(0, 500, 61) for j in range(i + 7, 500, 53)]
    assert min(gaps) > 1e-3  # no window of the source's length repeats
    again = np.concatenate([Y for _, Y in long_clip_frames(clip, 600, seed=3, chunk=77)])
    assert np.array_equal(again, L.vertices)  # deterministic, chunking-independent


def test_long_clip_checks_its_arguments(clip):
    from spectramesh.errors import UsageError
    from spectramesh.samples.datasets import long_clip_frames

    for kw in ({"n_frames": 0}, {"n_frames": 10, "blend": 0.7},
               {"n_frames": 10, "speed": (0, 1)}):
        with pytest.raises(UsageError):
            long_clip_frames(clip, **kw)
