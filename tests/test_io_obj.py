"""OBJ sequences: folders, globs, archives, one file. Round trips are exact (shortest repr)."""

from __future__ import annotations

import io
import tarfile
import time

import numpy as np
import pytest

from conftest import shared_file
from spectramesh.animation import Animation
from spectramesh.errors import (
    EmptyAnimationError,
    FaceIndexError,
    InconsistentFramesError,
    OutputExistsError,
    UnreadableFileError,
    UsageError,
)
from spectramesh.io import read, write
from spectramesh.io.obj import (
    _normalised_text,
    _parse_fast,
    _parse_reference,
    fan_triangles,
    natural_key,
    read_obj_sequence,
    write_obj_archive,
    write_obj_sequence,
)
from spectramesh.samples import synthetic


@pytest.fixture
def anim() -> Animation:
    V, F = synthetic.bumpy_sphere(1)
    a = synthetic.bend_animation(V, F, frames=5)
    # Values that need all 17 digits: the round trip must be bit-exact.
    a.vertices[0, 0] = [np.pi * 1e-7, -1 / 3, 2.0**-40]
    return a


def _write(path, text: str) -> None:
    path.write_bytes(text.encode("ascii"))


# --------------------------------------------------------------------------- round trips


def test_folder_round_trip_is_exact_float64(anim, tmp_path):
    out = tmp_path / "seq"
    write(out, anim)
    names = sorted(p.name for p in out.iterdir())
    assert names == [f"frame_{i:04d}.obj" for i in range(1, 6)]
    back = read(out)
    assert np.array_equal(back.vertices, anim.vertices)
    assert np.array_equal(back.faces, anim.faces)
    assert back.times is None and back.fps is None  # OBJ carries no timing
    assert read(out, fps=24).fps == 24.0


def test_folder_overwrite_needs_force(anim, tmp_path):
    out = tmp_path / "seq"
    write(out, anim)
    with pytest.raises(OutputExistsError):
        write(out, anim)
    shorter = Animation(anim.vertices[:2], anim.faces)
    write(out, shorter, force=True)
    assert read(out).n_frames == 2
    assert [p.name for p in tmp_path.iterdir()] == ["seq"]  # no temporary left behind


@pytest.mark.parametrize("suffix", [".tar", ".tar.gz", ".tgz", ".tar.xz", ".txz", ".tar.bz2"])
def test_archive_round_trip_is_exact_float64(anim, tmp_path, suffix):
    out = tmp_path / f"anim{suffix}"
    write(out, anim)
    with tarfile.open(out) as tar:
        members = tar.getnames()
    assert len(members) == anim.n_frames and all(m.endswith(".obj") for m in members)
    back = read(out)
    assert np.array_equal(back.vertices, anim.vertices)
    assert np.array_equal(back.faces, anim.faces)
    with pytest.raises(OutputExistsError):
        write(out, anim)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_compression_follows_suffix(anim, tmp_path):
    magic = {".tar.gz": b"\x1f\x8b", ".tar.xz": b"\xfd7zXZ", ".tar.bz2": b"BZh"}
    for suffix, head in magic.items():
        p = tmp_path / f"a{suffix}"
        write_obj_archive(p, anim)
        assert p.read_bytes()[: len(head)] == head
    p = tmp_path / "a.tar"
    write_obj_archive(p, anim)
    assert p.read_bytes()[257:262] == b"ustar"


def test_precision_option_limits_digits(anim, tmp_path):
    write_obj_sequence(tmp_path / "p6", anim, precision=6)
    back = read_obj_sequence(tmp_path / "p6")
    err = np.abs(back.vertices - anim.vertices).max()
    assert 0 < err <= 1e-5 * np.abs(anim.vertices).max()
    write_obj_sequence(tmp_path / "p17", anim, precision=17)  # %.17g: exact as well
    assert np.array_equal(read_obj_sequence(tmp_path / "p17").vertices, anim.vertices)


def test_default_text_is_shortest_exact_decimal(tmp_path):
    V, F = synthetic.grid(2, 2)
    V = V + [0.1, 1 / 3, 0]
    write_obj_sequence(tmp_path, Animation(V, F))
    text = (tmp_path / "frame_0001.obj").read_text()
    assert "v 0.1 0.3333333333333333 0.0\n" in text  # not 0.10000000000000001


def test_single_obj_one_frame_round_trip(anim, tmp_path):
    one = Animation(anim.vertices[:1], anim.faces)
    write(tmp_path / "one.obj", one)
    back = read(tmp_path / "one.obj")
    assert back.n_frames == 1 and np.array_equal(back.vertices, one.vertices)


def test_single_obj_refuses_several_frames(anim, tmp_path):
    with pytest.raises(UsageError, match="folder"):
        write(tmp_path / "many.obj", anim)
    assert list(tmp_path.iterdir()) == []  # the temporary file is removed


def test_glob_pattern(anim, tmp_path):
    write_obj_sequence(tmp_path, anim)
    (tmp_path / "notes.txt").write_text("not a frame")
    back = read(str(tmp_path / "frame_*.obj"))
    assert np.array_equal(back.vertices, anim.vertices)
    literal = tmp_path / "take[1].obj"  # a file name with glob characters is the file
    write(literal, Animation(anim.vertices[:1], anim.faces))
    assert np.array_equal(read(literal).vertices, anim.vertices[:1])


# --------------------------------------------------------------------------- parsing


QUAD_OBJ = (
    "# a comment line\r\n"
    "mtllib scene.mtl\r\n"
    "o thing\r\n"
    "v 0 0 0 1.0\r\n"           # w is ignored
    "v 1 0 0 0.5 0.5 0.5\r\n"   # x y z r g b: the colour is ignored
    "v 1 1 0   # trailing comment\r\n"
    "v 0 1 \\\r\n"              # line continuation
    "  0\r\n"
    "v 2 0 0\r\n"
    "vt 0 0\r\nvt 1 0\r\nvt 1 1\r\nvt 0 1\r\n"
    "vn 0 0 1\r\n"
    "g group\r\ns off\r\nusemtl red\r\n"
    "\r\n"
    "f 1/1/1 2/2/1 3/3/1 4/4/1\r\n"  # quad, v/vt/vn
    "f 2//1 5//1 3//1\r\n"           # v//vn
    "f -4/1 -1/2 -3/3\r\n"           # relative v/vt: vertices 2, 5, 3
)


def test_quads_comments_texcoords_normals_negative_crlf(tmp_path):
    p = tmp_path / "quad.obj"
    _write(p, QUAD_OBJ)
    a = read(p)
    assert np.array_equal(a.vertices[0], [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]])
    # The quad is a fan from its first corner; then the two triangles as given.
    assert a.faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2], [1, 4, 2]]


def test_fast_and_reference_parsers_agree():
    data = QUAD_OBJ.encode()
    fast = _parse_fast(_normalised_text(data), {})
    ref = _parse_reference(data, "quad.obj")
    assert fast is not None
    assert np.array_equal(fast.vertices, ref.vertices)
    assert np.array_equal(fast.faces, ref.faces)


def test_written_files_take_the_fast_parser(anim, tmp_path):
    write_obj_sequence(tmp_path, anim)
    data = (tmp_path / "frame_0001.obj").read_bytes()
    fast = _parse_fast(_normalised_text(data), {})
    assert fast is not None and np.array_equal(fast.vertices, anim.vertices[0])


def test_fan_triangulation_of_polygons():
    counts = np.array([5, 3, 4])
    corners = np.array([10, 11, 12, 13, 14, 20, 21, 22, 30, 31, 32, 33])
    F = fan_triangles(counts, corners)
    assert F.tolist() == [[10, 11, 12], [10, 12, 13], [10, 13, 14], [20, 21, 22],
                          [30, 31, 32], [30, 32, 33]]


def test_negative_indices_count_back_from_vertices_so_far(tmp_path):
    p = tmp_path / "rel.obj"
    _write(p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n"
              "v 5 0 0\nv 6 0 0\nv 5 1 0\nf -3 -2 -1\nf 1 -1 -2\n")
    assert read(p).faces.tolist() == [[0, 1, 2], [3, 4, 5], [0, 5, 4]]


def test_vertices_never_merged_or_dropped(tmp_path):
    # Duplicate and unreferenced vertices stay, in file order.
    p = tmp_path / "dup.obj"
    _write(p, "v 0 0 0\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 9 9 9\nf 1 3 4\nf 2 3 4\n")
    a = read(p)
    assert a.n_vertices == 5 and a.faces.tolist() == [[0, 2, 3], [1, 2, 3]]


def test_natural_frame_order(tmp_path):
    V, F = synthetic.grid(3, 3)
    for k in (10, 2, 1, 33):
        write_obj_sequence(tmp_path / f"frame{k}.obj", Animation(V + k, F))
    a = read(tmp_path)
    assert a.vertices[:, 0, 0].tolist() == [1, 2, 10, 33]


def test_natural_key_orders_digit_runs_and_breaks_ties():
    names = ["f10.obj", "f2.obj", "f02.obj", "F1.obj", "f1.obj"]
    order = sorted(names, key=natural_key)
    assert order == sorted(reversed(names), key=natural_key)  # independent of input order
    assert order.index("f2.obj") < order.index("f10.obj")
    assert order.index("f1.obj") < order.index("f02.obj")


def test_archive_skips_non_obj_and_macos_members(anim, tmp_path):
    p = tmp_path / "frames.tar.gz"
    with tarfile.open(p, "w:gz") as tar:
        def add(name, data):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))

        add("seq/readme.txt", b"hello")
        add("seq/._2.obj", b"\x00\x05\x16\x07 binary junk")
        add("__MACOSX/seq/._1.obj", b"junk")
        one = Animation(anim.vertices[:1], anim.faces)
        for k in (2, 1):
            buf = tmp_path / f"{k}.obj"
            write_obj_sequence(buf, Animation(one.vertices + k, one.faces))
            add(f"seq/{k}.obj", buf.read_bytes())
    a = read(p)
    assert a.n_frames == 2
    assert np.array_equal(a.vertices, anim.vertices[[0, 0]] + np.array([1, 2])[:, None, None])


# --------------------------------------------------------------------------- errors


def test_inconsistent_face_list_names_the_file(tmp_path):
    _write(tmp_path / "f1.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    _write(tmp_path / "f2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 3 4\n")
    with pytest.raises(InconsistentFramesError, match="f2.obj"):
        read(tmp_path)


def test_same_faces_written_differently_are_consistent(tmp_path):
    _write(tmp_path / "f1.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _write(tmp_path / "f2.obj", "v 0 0 1\nv 1 0 1\nv 0 1 1\nf 1/1/1 2/2/2 -1/3/3\n")
    assert read(tmp_path).n_frames == 2


def test_different_vertex_count_names_the_file(tmp_path):
    _write(tmp_path / "f1.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _write(tmp_path / "f2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nf 1 2 3\n")
    with pytest.raises(InconsistentFramesError, match="f2.obj.*4 vertices"):
        read(tmp_path)


@pytest.mark.parametrize("face", ["f 1 2 4", "f 0 1 2", "f 1 2 -4"])
def test_face_index_out_of_range_gives_file_and_line(tmp_path, face):
    p = tmp_path / "bad.obj"
    _write(p, f"v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 3\n{face}\n")
    with pytest.raises(FaceIndexError, match="bad.obj:6"):
        read(p)


@pytest.mark.parametrize("line", ["v 1.0 abc 2.0", "v 1 2", "f 1 2", "f 1 x 3", "bogus 1 2",
                                  "v 1e 2 3", "f 1.5 2 3"])
def test_unparsable_line_gives_file_and_line(tmp_path, line):
    p = tmp_path / "bad.obj"
    # Line 4 follows a continuation (lines 2-3), so physical line numbers are checked.
    _write(p, f"v 0 0 0\nv 1 0 \\\n 0\n{line}\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(UnreadableFileError, match="bad.obj:4"):
        read(p)


def test_empty_file_and_no_faces(tmp_path):
    _write(tmp_path / "empty.obj", "")
    with pytest.raises(EmptyAnimationError, match="no vertices"):
        read(tmp_path / "empty.obj")
    _write(tmp_path / "points.obj", "v 0 0 0\nv 1 0 0\n")
    with pytest.raises(EmptyAnimationError, match="no faces"):
        read(tmp_path / "points.obj")


def test_no_obj_files_found(tmp_path):
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(UnreadableFileError, match="no .obj files"):
        read(tmp_path)
    with pytest.raises(UnreadableFileError, match="no .obj files"):
        read(str(tmp_path / "*.obj"))
    empty = tmp_path / "empty.tar"
    with tarfile.open(empty, "w"):
        pass
    with pytest.raises(UnreadableFileError, match="no .obj files"):
        read(empty)


@pytest.mark.parametrize("suffix", [".tar.xz", ".tar.gz", ".tar.bz2", ".tar"])
def test_corrupt_or_truncated_archive(anim, tmp_path, suffix):
    p = tmp_path / f"bad{suffix}"
    p.write_bytes(b"not an archive at all")
    with pytest.raises(UnreadableFileError):
        read(p)
    good = tmp_path / f"good{suffix}"
    write_obj_archive(good, anim)
    p.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(UnreadableFileError):
        read(p)


# --------------------------------------------------------------------------- real data


@pytest.mark.data
def test_horse_archive_matches_npz():
    """Acceptance: the 48 horse OBJ files read as the npz (float32 there) and fast."""
    archive = shared_file("horse_gallop/horse-gallop_obj.tar.xz")
    ref = np.load(shared_file("horse_gallop/horse_gallop.npz"))
    t = time.perf_counter()
    a = read(archive)
    elapsed = time.perf_counter() - t
    assert a.vertices.shape == (48, 8431, 3)
    assert np.abs(a.vertices - ref["vertices"]).max() <= 1e-6
    assert np.array_equal(a.faces, ref["faces"])
    assert elapsed < 20.0, f"reading the horse archive took {elapsed:.1f} s"
