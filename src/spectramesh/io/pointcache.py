"""Point caches: Blender ``.pc2`` and LightWave ``.mdd``. Positions only, float32.

Neither format stores faces: a reader takes them from a companion mesh (``mesh=`` any
file :func:`spectramesh.io.read` reads, ``faces=`` an array, or else ``<stem>.obj`` beside
the cache), and the user keeps that mesh beside the cache. Positions are float32 in the
file, so a round trip rounds them to float32.

PC2 (little endian)::

    char[12] "POINTCACHE2\\0"   int32 version (1)   int32 numPoints
    float32 startFrame         float32 sampleRate (frames between samples)
    int32 numSamples           float32 xyz[numSamples][numPoints][3]

MDD (big endian)::

    int32 numFrames   int32 numPoints   float32 times[numFrames] (seconds)
    float32 xyz[numFrames][numPoints][3]
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..animation import Animation
from ..errors import InconsistentFramesError, InputError, UnreadableFileError, UsageError
from . import read as read_animation
from . import write as write_animation
from .sources import FrameSource, PositionalFrames

PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = np.dtype([("magic", "S12"), ("version", "<i4"), ("points", "<i4"),
                        ("start", "<f4"), ("rate", "<f4"), ("samples", "<i4")])
_MDD_HEADER = np.dtype([("frames", ">i4"), ("points", ">i4")])

#: Frame rate assumed for PC2 frame numbers when ``fps=`` is not given.
PC2_DEFAULT_FPS = 30.0


# --------------------------------------------------------------------------- reading


def read_pc2(path: str | os.PathLike, *, mesh=None, faces=None, fps: float | None = None,
             **_ignored) -> Animation:
    """Read a Blender point cache.

    Parameters
    ----------
    path : path-like
        The ``.pc2`` file.
    mesh : path-like, optional
        A mesh file with the same vertices in the same order (``.obj``, ``.npz``, ...);
        its faces are used. Default: ``<stem>.obj`` beside the cache, when it exists.
    faces : (T, 3) array_like, optional
        The faces, instead of ``mesh``.
    fps : float, optional
        Frame rate of the frame numbers in the file (PC2 stores none); default 30.

    Returns
    -------
    Animation
        ``times[i] = (startFrame + i * sampleRate) / fps``; ``fps`` of the animation is
        ``fps / sampleRate``, the rate of the samples.

    Raises
    ------
    UnreadableFileError
        Not a PC2 file, or its size does not match its header (truncated).
    InputError
        No faces: pass ``mesh=`` or ``faces=``; or the mesh has another vertex count.
    """
    path = Path(path)
    lay = cache_layout(path, "pc2", mesh=mesh, faces=faces, fps=fps)
    X = _positions(path, lay["offset"], lay["n_frames"], lay["n_points"], lay["dtype"], "PC2")
    return Animation(X, lay["faces"], times=lay["times"], fps=lay["fps"], name=lay["name"],
                     extras=lay["extras"])


def cache_layout(path: Path, fmt: str, *, mesh=None, faces=None, fps: float | None = None,
                 **_ignored) -> dict:
    """Return where a point cache's positions are and what else it says, without reading
    the positions (the frame source of :mod:`.sources` reads them in ranges).

    Returns
    -------
    dict
        ``offset`` (bytes), ``n_frames``, ``n_points``, ``dtype`` (``"<f4"`` / ``">f4"``),
        ``faces``, ``times``, ``fps``, ``name``, ``extras``: as :func:`read_pc2` /
        :func:`read_mdd` give them. The file size is checked against the header.
    """
    if fmt == "mdd":
        return _mdd_layout(path, mesh, faces, fps)
    head = _header(path, _PC2_HEADER, "PC2")
    if head["magic"] != PC2_MAGIC.rstrip(b"\0"):
        raise UnreadableFileError(f"{path}: not a PC2 file (no POINTCACHE2 header)")
    if int(head["version"]) != 1:
        raise UnreadableFileError(f"{path}: PC2 version {int(head['version'])}; only 1 is known")
    n_points, n_samples = int(head["points"]), int(head["samples"])
    _check_size(path, _PC2_HEADER.itemsize, n_samples, n_points, "PC2")
    base = PC2_DEFAULT_FPS if fps is None else float(fps)
    start, rate = float(head["start"]), float(head["rate"])
    if not (np.isfinite(start) and np.isfinite(rate)) or rate <= 0:
        raise UnreadableFileError(f"{path}: bad PC2 timing (start {start}, sample rate {rate})")
    times = (start + rate * np.arange(n_samples)) / base
    F = _faces_for(path, n_points, mesh, faces)
    return {"offset": _PC2_HEADER.itemsize, "n_frames": n_samples, "n_points": n_points,
            "dtype": "<f4", "faces": F, "times": times, "fps": base / rate,
            "name": path.stem, "extras": {"pc2_start_frame": np.float64(start),
                                          "pc2_sample_rate": np.float64(rate)}}


def read_mdd(path: str | os.PathLike, *, mesh=None, faces=None, fps: float | None = None,
             **_ignored) -> Animation:
    """Read a LightWave MDD point cache.

    Parameters
    ----------
    path : path-like
        The ``.mdd`` file.
    mesh, faces
        As for :func:`read_pc2`.
    fps : float, optional
        Nominal frame rate; default derived from the stored (float32) times, snapped to
        a multiple of 1/1000 when that is within float32 rounding.

    Returns
    -------
    Animation
        ``times`` from the file when they strictly increase; otherwise (some exporters
        write zeros) ``times`` is None and the stored values are kept in
        ``extras['mdd_times']``.

    Raises
    ------
    UnreadableFileError, InputError
        As for :func:`read_pc2`.
    """
    path = Path(path)
    lay = cache_layout(path, "mdd", mesh=mesh, faces=faces, fps=fps)
    X = _positions(path, lay["offset"], lay["n_frames"], lay["n_points"], lay["dtype"], "MDD")
    return Animation(X, lay["faces"], times=lay["times"], fps=lay["fps"], name=lay["name"],
                     extras=lay["extras"])


def _mdd_layout(path: Path, mesh, faces, fps) -> dict:
    head = _header(path, _MDD_HEADER, "MDD")
    n_frames, n_points = int(head["frames"]), int(head["points"])
    if n_frames <= 0 or n_points <= 0:
        raise UnreadableFileError(
            f"{path}: not an MDD file (header says {n_frames} frames of {n_points} points)")
    offset = _MDD_HEADER.itemsize + 4 * n_frames
    _check_size(path, offset, n_frames, n_points, "MDD")
    with np.errstate(invalid="ignore"):  # a signalling NaN: handled as bad times below
        times = np.fromfile(path, dtype=">f4", count=n_frames,
                            offset=_MDD_HEADER.itemsize).astype(np.float64)
    extras = {}
    if n_frames > 1 and not (np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)):
        extras["mdd_times"] = times
        times = None
    if fps is None and times is not None and n_frames > 1:
        fps = _nominal_fps(times)
    F = _faces_for(path, n_points, mesh, faces)
    return {"offset": offset, "n_frames": n_frames, "n_points": n_points, "dtype": ">f4",
            "faces": F, "times": times, "fps": fps, "name": path.stem, "extras": extras}


def open_pc2_frames(path: str | os.PathLike, *, mesh=None, faces=None,
                    fps: float | None = None, **_ignored) -> FrameSource:
    """Return a frame source over a ``.pc2`` (options and checks as :func:`read_pc2`):
    frame ranges read from the file on demand, float32 as stored."""
    path = Path(path)
    return PositionalFrames(path, **cache_layout(path, "pc2", mesh=mesh, faces=faces, fps=fps))


def open_mdd_frames(path: str | os.PathLike, *, mesh=None, faces=None,
                    fps: float | None = None, **_ignored) -> FrameSource:
    """Return a frame source over an ``.mdd`` (options and checks as :func:`read_mdd`)."""
    path = Path(path)
    return PositionalFrames(path, **cache_layout(path, "mdd", mesh=mesh, faces=faces, fps=fps))


def _nominal_fps(times: np.ndarray) -> float | None:
    """Return the rate of evenly spaced float32 times, snapped to 1/1000 (29.97, not
    29.9999988), or None when they are uneven."""
    dt = np.diff(times)
    if np.ptp(dt) > 1e-3 * dt.mean():
        return None
    est = (times.size - 1) / (times[-1] - times[0])
    snapped = round(est, 3)
    return snapped if abs(est - snapped) <= 1e-5 * est else est


def _header(path: Path, dtype: np.dtype, kind: str) -> np.void:
    try:
        with open(path, "rb") as fh:
            raw = fh.read(dtype.itemsize)
    except OSError as exc:
        raise UnreadableFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(raw) < dtype.itemsize:
        raise UnreadableFileError(f"{path}: too short for a {kind} header "
                                  f"({len(raw)} of {dtype.itemsize} bytes)")
    return np.frombuffer(raw, dtype=dtype)[0]


def _check_size(path: Path, offset: int, n_frames: int, n_points: int, kind: str) -> None:
    """Refuse a header whose counts the file size does not match (truncated, trailing)."""
    if n_frames <= 0 or n_points <= 0:
        raise UnreadableFileError(
            f"{path}: {kind} header declares {n_frames} frames of {n_points} points")
    need = offset + 12 * n_frames * n_points
    have = path.stat().st_size
    if have != need:
        what = "truncated" if have < need else "has trailing bytes"
        raise UnreadableFileError(
            f"{path}: {kind} file {what}: its header declares {n_frames} frames of "
            f"{n_points} points ({need} bytes), the file has {have} bytes")


def _positions(path: Path, offset: int, n_frames: int, n_points: int, dtype: str,
               kind: str) -> np.ndarray:
    """Read ``(n_frames, n_points, 3)`` float32 after checking the file size; as float64."""
    _check_size(path, offset, n_frames, n_points, kind)
    X = np.fromfile(path, dtype=dtype, count=3 * n_frames * n_points, offset=offset)
    with np.errstate(invalid="ignore"):  # a signalling NaN: refused by Animation below
        return X.astype(np.float64).reshape(n_frames, n_points, 3)


def _faces_for(path: Path, n_points: int, mesh, faces) -> np.ndarray:
    """Return the faces of a point cache from ``faces=``, ``mesh=`` or ``<stem>.obj``."""
    if faces is not None and mesh is not None:
        raise UsageError("give mesh= or faces=, not both")
    source = "faces="
    if faces is None:
        if mesh is None:
            companion = path.with_suffix(".obj")
            if not companion.is_file():
                raise InputError(
                    f"{path}: a point cache stores no faces; pass mesh= (a mesh file with the "
                    f"same vertices, e.g. .obj or .npz) or faces= (no {companion.name} beside "
                    "it)")
            mesh = companion
        base = read_animation(mesh)
        faces, source, n_mesh = base.faces, str(mesh), base.n_vertices
        if n_mesh != n_points:
            raise InconsistentFramesError(
                f"{path}: the cache has {n_points} points but the mesh {mesh} has "
                f"{n_mesh} vertices")
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"{source}: faces must have shape (T, 3), got {F.shape}")
    return F


# --------------------------------------------------------------------------- writing


def write_pc2(path: str | os.PathLike, animation: Animation, *, write_mesh: bool = False,
              mesh_path: str | os.PathLike | None = None, force: bool = False,
              **_ignored) -> None:
    """Write ``animation`` as a PC2 point cache (float32 positions; no faces).

    The start frame is ``times[0] * fps`` (0 without times), the sample rate 1, so a
    reader gets the times back when it is told the same ``fps``. Uneven times are not
    representable. Keep the mesh beside the cache: PC2 has no faces.

    Parameters
    ----------
    path : path-like
        Output file (already a temporary path when called by :func:`spectramesh.io.write`).
    animation : Animation
    write_mesh : bool
        Also write frame 0 with the faces as ``<stem>.obj`` beside the cache (or at
        ``mesh_path``), so that :func:`read_pc2` finds it.
    mesh_path : path-like, optional
        Where to write that mesh.
    force : bool
        Overwrite an existing companion mesh.
    """
    X = animation.vertices.astype("<f4")
    fps = animation.fps or PC2_DEFAULT_FPS
    start = 0.0 if animation.times is None else float(animation.times[0]) * fps
    head = np.zeros((), dtype=_PC2_HEADER)
    head["magic"], head["version"], head["points"] = PC2_MAGIC, 1, animation.n_vertices
    head["start"], head["rate"], head["samples"] = start, 1.0, animation.n_frames
    _write_cache(path, head.tobytes(), X, animation, write_mesh, mesh_path, force)


def write_mdd(path: str | os.PathLike, animation: Animation, *, write_mesh: bool = False,
              mesh_path: str | os.PathLike | None = None, force: bool = False,
              **_ignored) -> None:
    """Write ``animation`` as an MDD point cache (float32 positions and times; no faces).

    Times are :meth:`Animation.frame_times` (``i / fps``, fps 30 when unknown).
    Parameters as for :func:`write_pc2`.
    """
    head = np.zeros((), dtype=_MDD_HEADER)
    head["frames"], head["points"] = animation.n_frames, animation.n_vertices
    times = animation.frame_times().astype(">f4")
    X = animation.vertices.astype(">f4")
    _write_cache(path, head.tobytes() + times.tobytes(), X, animation, write_mesh, mesh_path,
                 force)


class CacheWriter:
    """Write a PC2 or MDD point cache one frame at a time (the decoder's frames as they
    come: memory holds one frame, not the animation).

    Parameters
    ----------
    fh : binary file
        Open for writing, at its start.
    kind : {"pc2", "mdd"}
    n_frames, n_points : int
        What the header declares; exactly ``n_frames`` frames must follow.
    times : (n_frames,) float64
        Frame times in seconds (MDD stores them; PC2 its first one as a frame number).
    fps : float
        Frame rate (PC2's frame numbers).
    """

    def __init__(self, fh, kind: str, n_frames: int, n_points: int, times: np.ndarray,
                 fps: float):
        if kind not in ("pc2", "mdd"):
            raise UsageError(f"not a point cache format: {kind!r}")
        self.fh, self.kind, self.n_points = fh, kind, int(n_points)
        self.left = int(n_frames)
        times = np.asarray(times, dtype=np.float64)
        if kind == "pc2":
            head = np.zeros((), dtype=_PC2_HEADER)
            head["magic"], head["version"], head["points"] = PC2_MAGIC, 1, n_points
            head["start"], head["rate"], head["samples"] = (
                float(times[0]) * fps if times.size else 0.0, 1.0, n_frames)
            fh.write(head.tobytes())
        else:
            head = np.zeros((), dtype=_MDD_HEADER)
            head["frames"], head["points"] = n_frames, n_points
            fh.write(head.tobytes() + times.astype(">f4").tobytes())
        self._dtype = "<f4" if kind == "pc2" else ">f4"

    def write(self, X: np.ndarray) -> None:
        """Append one frame ``(n_points, 3)``."""
        X = np.asarray(X)
        if X.shape != (self.n_points, 3):
            raise InconsistentFramesError(f"a frame of shape {X.shape}, the cache has "
                                          f"{self.n_points} points")
        if self.left <= 0:
            raise InconsistentFramesError("more frames than the header declares")
        self.fh.write(np.ascontiguousarray(X, dtype=self._dtype).tobytes())
        self.left -= 1

    def abort(self) -> None:
        """Give up after a failure: nothing to release (the caller removes the output)."""

    def close(self) -> None:
        """Check that every declared frame was written."""
        if self.left:
            raise InconsistentFramesError(f"{self.left} declared frames were not written")


# The temporary name spectramesh.runtime.files gives a file: ".<stem>.<random>.tmp<suffixes>".
_ATOMIC_TMP = re.compile(r"^\.(?P<stem>.+)\.[A-Za-z0-9_]+\.tmp(?:\.[^.]+){1,2}$")


def _write_cache(path, header: bytes, X: np.ndarray, animation: Animation, write_mesh: bool,
                 mesh_path, force: bool) -> None:
    path = Path(path)
    if write_mesh:
        if mesh_path is None:
            # Name the mesh after the final output, not the temporary file being written.
            m = _ATOMIC_TMP.match(path.name)
            mesh_path = path.with_name((m["stem"] if m else path.stem) + ".obj")
        existed = Path(mesh_path).exists()
        write_animation(mesh_path, Animation(animation.vertices[:1], animation.faces), force=force)
    try:
        with open(path, "wb") as fh:
            fh.write(header)
            fh.write(np.ascontiguousarray(X).tobytes())
    except BaseException:
        if write_mesh and not existed:  # leave nothing behind: the cache was not written
            Path(mesh_path).unlink(missing_ok=True)
        raise


__all__ = ["CacheWriter", "read_pc2", "read_mdd", "write_pc2", "write_mdd", "PC2_DEFAULT_FPS"]
