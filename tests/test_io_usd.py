"""USD stages: one mesh with time-sampled points; round trips round positions to float32."""

from __future__ import annotations

import numpy as np
import pytest

from spectramesh.animation import Animation
from spectramesh.errors import InconsistentFramesError, OutputExistsError, UnreadableFileError
from spectramesh.io import read, write
from spectramesh.samples import synthetic

pytest.importorskip("pxr")
from pxr import Gf, Usd, UsdGeom, Vt  # noqa: E402


@pytest.fixture
def anim() -> Animation:
    V, F = synthetic.bumpy_sphere(1)
    return synthetic.bend_animation(V, F, frames=5)


@pytest.mark.parametrize("ext", ["usda", "usdc", "usd", "usdz"])
def test_round_trip_rounds_to_float32(anim, tmp_path, ext):
    out = tmp_path / f"anim.{ext}"
    write(out, anim)
    back = read(out)
    assert np.array_equal(back.vertices, anim.vertices.astype(np.float32).astype(np.float64))
    assert np.array_equal(back.faces, anim.faces)
    assert back.fps == 30.0 and back.name == "bend"
    np.testing.assert_allclose(back.times, np.arange(5) / 30.0)
    with pytest.raises(OutputExistsError):
        write(out, anim)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_stage_layout(anim, tmp_path):
    out = tmp_path / "anim.usda"
    write(out, Animation(anim.vertices, anim.faces, fps=24))
    text = out.read_text()
    assert text.startswith("#usda")
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 4.0)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Mesh"))
    assert mesh
    assert set(mesh.GetFaceVertexCountsAttr().Get()) == {3}
    assert mesh.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    back = read(out)
    assert back.fps == 24.0


def test_usdc_is_binary(anim, tmp_path):
    for ext in ("usdc", "usd"):
        write(tmp_path / f"a.{ext}", anim)
        assert (tmp_path / f"a.{ext}").read_bytes()[:8] == b"PXR-USDC"


def test_overwrite_with_force_replaces_the_stage(anim, tmp_path):
    out = tmp_path / "a.usda"
    write(out, anim)
    assert read(out).n_frames == 5
    write(out, Animation(anim.vertices[:2], anim.faces), force=True)
    assert read(out).n_frames == 2  # not a stale layer from the first read


def _authored_stage(path, *, samples=True, left=False):
    """Two meshes under /World: a static triangle first, then a quad strip."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(12)
    UsdGeom.Xform.Define(stage, "/World")
    tri = UsdGeom.Mesh.Define(stage, "/World/A")
    tri.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 1, 0)]))
    tri.CreateFaceVertexCountsAttr(Vt.IntArray([3]))
    tri.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2]))
    quad = UsdGeom.Mesh.Define(stage, "/World/B")
    P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], np.float32)
    pts = quad.CreatePointsAttr()
    if samples:
        for t in (0, 2, 4):
            pts.Set(Vt.Vec3fArray.FromNumpy(P + t), Usd.TimeCode(t))
    else:
        pts.Set(Vt.Vec3fArray.FromNumpy(P))
    quad.CreateFaceVertexCountsAttr(Vt.IntArray([4, 4]))
    quad.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3, 1, 4, 5, 2]))
    if left:
        quad.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    stage.GetRootLayer().Save()


def test_prim_selection_fan_triangulation_and_times(tmp_path):
    p = tmp_path / "scene.usda"
    _authored_stage(p)
    first = read(p)  # the first mesh in traversal: the static triangle
    assert first.n_frames == 1 and first.faces.tolist() == [[0, 1, 2]]
    b = read(p, prim="/World/B")
    assert b.faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]]
    assert b.n_frames == 3 and np.array_equal(b.vertices[:, 0, 0], [0, 2, 4])
    np.testing.assert_allclose(b.times, [0, 2 / 12, 4 / 12])
    assert b.fps == pytest.approx(6.0)  # a sample every 2 time codes of 12 per second


def test_default_value_is_one_frame(tmp_path):
    p = tmp_path / "static.usda"
    _authored_stage(p, samples=False)
    b = read(p, prim="/World/B")
    assert b.n_frames == 1 and b.times is None and b.fps == 12.0


def test_left_handed_mesh_is_flipped(tmp_path):
    p = tmp_path / "left.usda"
    _authored_stage(p, left=True)
    assert read(p, prim="/World/B").faces.tolist() == [[0, 2, 1], [0, 3, 2], [1, 5, 4],
                                                       [1, 2, 5]]


def test_world_transform_is_applied_on_request(tmp_path):
    p = tmp_path / "moved.usda"
    _authored_stage(p)
    stage = Usd.Stage.Open(str(p))
    UsdGeom.Xformable(stage.GetPrimAtPath("/World")).AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    stage.GetRootLayer().Save()
    local = read(p, prim="/World/B")
    world = read(p, prim="/World/B", world=True)
    assert np.array_equal(world.vertices, local.vertices + [10, 0, 0])


def test_missing_or_wrong_prim(tmp_path):
    p = tmp_path / "scene.usda"
    _authored_stage(p)
    with pytest.raises(UnreadableFileError, match="no prim"):
        read(p, prim="/World/C")
    with pytest.raises(UnreadableFileError, match="not a Mesh"):
        read(p, prim="/World")
    empty = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(empty))
    stage.GetRootLayer().Save()
    with pytest.raises(UnreadableFileError, match="no Mesh"):
        read(empty)


def test_changing_point_count_is_refused(tmp_path):
    p = tmp_path / "grow.usda"
    stage = Usd.Stage.CreateNew(str(p))
    m = UsdGeom.Mesh.Define(stage, "/M")
    m.CreateFaceVertexCountsAttr(Vt.IntArray([3]))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2]))
    pts = m.CreatePointsAttr()
    pts.Set(Vt.Vec3fArray.FromNumpy(np.eye(3, dtype=np.float32)), Usd.TimeCode(0))
    pts.Set(Vt.Vec3fArray.FromNumpy(np.eye(4, 3, dtype=np.float32)), Usd.TimeCode(1))
    stage.GetRootLayer().Save()
    with pytest.raises(InconsistentFramesError, match="points"):
        read(p)


def test_not_a_stage(tmp_path):
    p = tmp_path / "junk.usda"
    p.write_text("this is not usd")
    with pytest.raises(UnreadableFileError):
        read(p)


def test_describe_cuts_a_huge_message_before_splitting_it():
    # a damaged stage once made usd-core's message so long that splitting it ran a
    # fuzz case out of memory (tests/fuzz/crashes/usdc-message-memoryerror-*.usdc)
    from spectramesh.io.usd import _describe

    text = _describe(RuntimeError("x " * 5_000_000))
    assert len(text) <= 203 and text.endswith("...")
    assert _describe(RuntimeError("short")) == "short"
