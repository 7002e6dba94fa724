"""Universal Scene Description (usd-core): one ``UsdGeomMesh`` with time-sampled points.

Reading takes the mesh's local ``points`` (its transforms are ignored unless
``world=True``), one frame per time sample, and triangulates ``faceVertexCounts`` /
``faceVertexIndices`` as fans from each polygon's first corner, as the OBJ reader does.
Writing stores float32 points, so a round trip rounds positions to float32.
"""

from __future__ import annotations

import io as _io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .. import errors
from ..animation import Animation
from ..errors import (
    EmptyAnimationError,
    FaceIndexError,
    InconsistentFramesError,
    InputError,
    SpectrameshError,
    UnreadableFileError,
    UsageError,
)
from ..runtime.parallel import child_env
from ..runtime.sizes import parse_size
from .obj import fan_triangles


def _pxr():
    # usd-core is heavy to import: only when a USD file is used.
    from pxr import Sdf, Usd, UsdGeom, Vt  # defers usd

    return Sdf, Usd, UsdGeom, Vt


# --------------------------------------------------------------------------- reading


#: Memory the isolated reader may add to its address space after its imports: this much,
#: plus USD_MEMORY_PER_BYTE a byte of the file.
USD_MEMORY_BASE = 512 << 20
USD_MEMORY_PER_BYTE = 32


def read_usd(path: str | os.PathLike, *, prim: str | None = None, world: bool = False,
             fps: float | None = None, isolate: bool = True,
             memory_limit: int | str | None = None, **_ignored) -> Animation:
    """Read an animated mesh from a USD stage (``.usd``, ``.usda``, ``.usdc``, ``.usdz``).

    Parameters
    ----------
    path : path-like
        The stage.
    prim : str, optional
        Path of the ``Mesh`` prim (``/Root/Mesh``); default the first mesh in traversal
        order.
    world : bool
        Apply the prim's local-to-world transform at each time (default: the authored
        local points, as stored).
    fps : float, optional
        Nominal frame rate; default from evenly spaced time samples (in
        ``timeCodesPerSecond``), else the stage's authored ``framesPerSecond``, else its
        ``timeCodesPerSecond``.
    isolate : bool
        Read in a separate process (default). usd-core is not safe on untrusted bytes:
        a damaged crate (``.usdc``) file can crash it (a segmentation fault of
        usd-core 26.11, found by the fuzzer), which would end the caller's process;
        isolated, that is an :class:`~spectramesh.errors.UnreadableFileError`. Costs
        about half a second (a Python start and usd-core's import).
    memory_limit : int or str, optional
        Memory the isolated reader may add to its address space after its imports,
        bytes or a size (``"4G"``); default 512 MiB plus 32 bytes a byte of the file; 0
        for no limit. A 3.7 KB damaged crate file made usd-core take 2.7 GB and 30 s
        before refusing it; under the limit it is refused in seconds.

    Returns
    -------
    Animation
        One frame per time sample of ``points`` (or the default value when there is none),
        ``times = timeCode / timeCodesPerSecond``, fan-triangulated faces; a
        ``leftHanded`` mesh has its triangles flipped so that they face the same way.

    Raises
    ------
    UnreadableFileError
        The stage cannot be opened, or has no such mesh.
    InconsistentFramesError
        Points or topology change size over time.
    """
    path = Path(path)
    if isolate:
        if memory_limit is None:
            try:
                size = path.stat().st_size
            except OSError:
                size = 0
            memory_limit = USD_MEMORY_BASE + USD_MEMORY_PER_BYTE * size
        return _read_isolated(path, prim, world, fps, parse_size(memory_limit))
    return read_here(path, prim, world, fps)


def read_here(path: Path, prim, world: bool, fps) -> Animation:
    """:func:`read_usd` in this process (what the isolated reader runs)."""
    from pxr import Tf  # defers usd

    try:
        return _read_usd(path, prim, world, fps)
    except SpectrameshError:
        raise
    except (Tf.ErrorException, TypeError, ValueError, OverflowError, IndexError) as exc:
        # USD's own refusal of damaged data (its Tf.ErrorException), or a value of the
        # wrong type that no explicit check caught: still a bad file.
        raise UnreadableFileError(f"{path}: not a readable USD stage "
                                  f"({_describe(exc)})") from None


def _read_isolated(path: Path, prim, world: bool, fps, memory: int) -> Animation:
    """Run :func:`read_here` in a child process under an address-space limit of
    ``memory`` bytes (0: none); a crash of usd-core there is a bad file."""
    args = json.dumps({"path": str(path), "prim": prim, "world": bool(world), "fps": fps,
                       "memory": int(memory)})
    # One USD worker thread and two malloc arenas: the address space then does not grow
    # with the machine's core count, and the limit means the same everywhere.
    env = child_env(dict(os.environ, PXR_WORK_THREAD_LIMIT="1", MALLOC_ARENA_MAX="2"))
    proc = subprocess.run([sys.executable, "-m", "spectramesh.io._usd_child", args],
                          capture_output=True, env=env)
    if proc.returncode < 0:
        try:
            name = signal.Signals(-proc.returncode).name
        except ValueError:
            name = f"signal {-proc.returncode}"
        raise UnreadableFileError(f"{path}: not a readable USD stage (usd-core crashed "
                                  f"reading it: {name}; with at most {memory >> 20} MiB, "
                                  "which memory_limit= raises)")
    if proc.returncode != 0:
        lines = proc.stderr.decode("utf-8", "replace").strip().splitlines()
        try:
            err = json.loads(lines[-1])
        except (ValueError, IndexError):
            raise RuntimeError(f"the USD reader process failed ({proc.returncode}): "
                               f"{lines[-1] if lines else 'no message'}") from None
        if err.get("errno") is not None:
            raise errors.EnvironmentFault(err.get("filename") or path,
                                          OSError(err["errno"], err["message"]), "read")
        cls = getattr(errors, err.get("class", ""), None)
        if not (isinstance(cls, type) and issubclass(cls, errors.InputError)):
            cls = UnreadableFileError
        raise cls(err["message"])
    with np.load(_io.BytesIO(proc.stdout), allow_pickle=False) as d:
        times = d["times"] if d["times"].size else None
        fps_out = float(d["fps"]) if np.isfinite(d["fps"]) else None
        return Animation(d["vertices"], d["faces"], times=times, fps=fps_out,
                         name=str(d["name"]))


def _describe(exc: BaseException) -> str:
    """A one-line summary of a pxr error (whose text may quote undecodable bytes)."""
    try:
        text = str(exc)
    except Exception:  # noqa: BLE001 - Tf.ErrorException.__str__ decodes file bytes
        text = ""
    long = len(text) > 200
    text = " ".join(text[:4096].split())  # (a damaged stage's message can be gigabytes)
    long = long or len(text) > 200
    return (text[:200] + "...") if long else (text or "USD could not parse it")


def _read_usd(path: Path, prim, world: bool, fps) -> Animation:
    Sdf, Usd, UsdGeom, _ = _pxr()
    # A layer still open in this process (a stage read before an overwrite) is stale.
    layer = Sdf.Layer.Find(str(path))
    if layer is not None:
        layer.Reload()
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise UnreadableFileError(f"{path}: not a readable USD stage")
    mesh_prim = _find_mesh(stage, prim, path)
    mesh = UsdGeom.Mesh(mesh_prim)
    where = f"{path}:{mesh_prim.GetPath()}"

    points_attr = mesh.GetPointsAttr()
    samples = [float(t) for t in points_attr.GetTimeSamples()]
    codes = [Usd.TimeCode(t) for t in samples] or [Usd.TimeCode.Default()]
    frames = []
    for code in codes:
        value = points_attr.Get(code)
        with np.errstate(invalid="ignore"):  # a signalling NaN: refused by Animation
            P = np.asarray(value, dtype=np.float64).reshape(-1, 3) if value is not None \
                else None
        if P is None or P.shape[0] == 0:
            raise EmptyAnimationError(f"{where}: no points")
        if frames and P.shape[0] != frames[0].shape[0]:
            raise InconsistentFramesError(
                f"{where}: {P.shape[0]} points at time {code.GetValue()}, "
                f"{frames[0].shape[0]} at the first sample")
        if world:
            M = np.array(UsdGeom.Xformable(mesh_prim).ComputeLocalToWorldTransform(code))
            P = P @ M[:3, :3] + M[3, :3]  # USD matrices act on row vectors
        frames.append(P)

    F = _triangles(mesh, codes, where, frames[0].shape[0])
    tcps = float(stage.GetTimeCodesPerSecond())
    if not (np.isfinite(tcps) and tcps > 0):
        raise UnreadableFileError(f"{path}: timeCodesPerSecond is {tcps}, not a positive "
                                  "number")
    with np.errstate(over="ignore"):  # times beyond float64: refused by Animation
        times = np.asarray(samples) / tcps if samples else None
    default = stage.GetDefaultPrim()
    name = default.GetCustomDataByKey("spectramesh:name") if default else None
    anim = Animation(np.stack(frames), F, times=times, fps=fps, name=name or path.stem)
    if anim.fps is None:  # one frame or uneven samples: the stage's nominal rate
        authored = stage.HasAuthoredMetadata("framesPerSecond")
        anim.fps = float(stage.GetFramesPerSecond()) if authored else tcps
    return anim


def _find_mesh(stage, prim: str | None, path: Path):
    Sdf, Usd, UsdGeom, _ = _pxr()
    if prim is not None:
        p = stage.GetPrimAtPath(Sdf.Path(str(prim)))
        if not p or not p.IsValid():
            raise UnreadableFileError(f"{path}: no prim {prim}")
        if not p.IsA(UsdGeom.Mesh):
            raise UnreadableFileError(f"{path}: {prim} is a {p.GetTypeName() or 'typeless prim'}, "
                                      "not a Mesh")
        return p
    for p in stage.Traverse(Usd.TraverseInstanceProxies()):
        if p.IsA(UsdGeom.Mesh):
            return p
    raise UnreadableFileError(f"{path}: no Mesh prim in the stage")


def _triangles(mesh, codes, where: str, n_points: int) -> np.ndarray:
    """Return the fan triangles of the mesh; its topology must be the same at every time."""
    _, _, UsdGeom, _ = _pxr()
    c_attr, i_attr = mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()
    times = [codes[0]]
    if c_attr.GetNumTimeSamples() > 1 or i_attr.GetNumTimeSamples() > 1:
        times = codes
    first = None
    for code in times:
        counts = np.asarray(c_attr.Get(code) or [], dtype=np.int64)
        idx = np.asarray(i_attr.Get(code) or [], dtype=np.int64)
        if first is None:
            first = (counts, idx)
        elif not (np.array_equal(counts, first[0]) and np.array_equal(idx, first[1])):
            raise InconsistentFramesError(f"{where}: the face list changes at time "
                                          f"{code.GetValue()}")
    counts, idx = first
    if counts.size == 0:
        raise EmptyAnimationError(f"{where}: no faces")
    if counts.min() < 3 or counts.sum() != idx.size:
        raise InputError(f"{where}: faceVertexCounts (sum {counts.sum()}, min {counts.min()}) "
                         f"do not match {idx.size} faceVertexIndices")
    if idx.min() < 0 or idx.max() >= n_points:
        raise FaceIndexError(f"{where}: face vertex index {int(idx.max())} outside "
                             f"0..{n_points - 1}")
    F = fan_triangles(counts, idx)
    if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
        F = F[:, [0, 2, 1]]
    return F


# --------------------------------------------------------------------------- writing


def write_usd(path: str | os.PathLike, animation: Animation, **_ignored) -> None:
    """Write ``animation`` as one ``/Root/Mesh`` with time-sampled float32 points.

    Parameters
    ----------
    path : path-like
        ``.usda`` (text), ``.usdc`` / ``.usd`` (binary crate) or ``.usdz`` (package);
        already a temporary path when called by :func:`spectramesh.io.write`.
    animation : Animation

    Notes
    -----
    ``upAxis`` is Y, ``metersPerUnit`` the default, ``subdivisionScheme`` none (the mesh
    is a triangle mesh, not a subdivision cage). ``timeCodesPerSecond`` and
    ``framesPerSecond`` are the fps (30 when unknown); frame ``i`` is at time code ``i``,
    or at ``times[i] * fps`` when the animation has times, so that times read back.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".usd", ".usda", ".usdc", ".usdz"):
        raise UsageError(f"{path}: not a USD file name (.usd, .usda, .usdc, .usdz)")
    if suffix == ".usdz":
        _write_usdz(path, animation)
        return
    Sdf, _, _, _ = _pxr()
    # Author in memory, then export: the target name (a temporary one) may already exist.
    layer = Sdf.Layer.CreateAnonymous("spectramesh" + (".usda" if suffix == ".usda" else ".usdc"))
    _author(layer, animation)
    fmt = "usda" if suffix == ".usda" else "usdc"
    if not layer.Export(str(path), args={"format": fmt}):
        raise UsageError(f"{path}: USD export failed")


def _write_usdz(path: Path, animation: Animation) -> None:
    Sdf, _, _, _ = _pxr()
    from pxr import UsdUtils  # defers usd

    tmpdir = Path(tempfile.mkdtemp(prefix=".spectramesh-usdz-", dir=path.parent))
    try:
        inner = tmpdir / "animation.usdc"
        write_usd(inner, animation)
        path.unlink(missing_ok=True)
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(path)):
            raise UsageError(f"{path}: USDZ packaging failed")
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _author(layer, animation: Animation) -> None:
    _, Usd, UsdGeom, Vt = _pxr()
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    fps = float(animation.fps or 30.0)
    if animation.times is None:
        codes = np.arange(animation.n_frames, dtype=np.float64)
    else:
        codes = animation.times * fps
        near = np.abs(codes - np.round(codes)) < 1e-6
        codes[near] = np.round(codes[near])
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(float(codes[0]))
    stage.SetEndTimeCode(float(codes[-1]))
    root = UsdGeom.Xform.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Mesh")
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
        np.full(animation.n_faces, 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
        animation.faces.astype(np.int32).ravel()))
    points = mesh.CreatePointsAttr()
    extent = mesh.CreateExtentAttr()
    X = animation.vertices.astype(np.float32)
    lo, hi = X.min(axis=1), X.max(axis=1)
    for i, code in enumerate(codes):
        t = Usd.TimeCode(float(code))
        points.Set(Vt.Vec3fArray.FromNumpy(X[i]), t)
        extent.Set(Vt.Vec3fArray.FromNumpy(np.stack([lo[i], hi[i]])), t)
    if animation.name:
        root.GetPrim().SetCustomDataByKey("spectramesh:name", str(animation.name))


__all__ = ["read_usd", "write_usd"]
