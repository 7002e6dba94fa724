"""NumPy ``.npz`` animations: ``vertices (F,V,3)``, ``faces (T,3)``, optional ``times (F,)``.

Round trip is exact (float64 is stored as given; float32 inputs are widened losslessly).
"""

from __future__ import annotations

import lzma
import struct
import tokenize
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

from ..animation import Animation
from ..errors import ENVIRONMENT_ERRNOS, InconsistentFramesError, UnreadableFileError
from .sources import FrameSource, InMemoryFrames

#: What damaged archives raise in zipfile, zlib, bz2, lzma and numpy's .npy parser.
_DAMAGE = (ValueError, zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error,
           NotImplementedError, RuntimeError, KeyError, struct.error, OverflowError,
           lzma.LZMAError, SyntaxError, tokenize.TokenError, TypeError, IndexError,
           MemoryError)

#: How a zip archive (and so an .npz) starts: a local file header, or an empty archive.
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


def _refusal(path: Path, exc: Exception, key: str | None = None) -> UnreadableFileError:
    """Our message for numpy's refusal; never numpy's advice to load pickles."""
    text = str(exc)
    where = f"array {key!r}" if key is not None else "it"
    if "pickle" in text.lower() or "object" in text.lower():
        return UnreadableFileError(
            f"{path}: {where} holds Python objects (pickled data); spectramesh reads only "
            "numeric arrays and never unpickles a file")
    if isinstance(exc, OSError):  # a seek to a damaged offset, a bz2 data error
        text = f"damaged zip structure: {exc.strerror or text}"
    return UnreadableFileError(f"{path}: not a readable .npz file ({text})")


#: The most a member may expand: deflate's own limit is about 1032 to 1.
MAX_RATIO = 1100


def _check_members(zf: zipfile.ZipFile, path: Path) -> None:
    """Refuse, before numpy allocates or unpickles anything, a member that holds Python
    objects or declares more data than the archive can hold."""
    for info in zf.infolist():
        key = info.filename.removesuffix(".npy")
        if info.file_size > MAX_RATIO * max(info.compress_size, 1) + 4096:
            raise UnreadableFileError(
                f"{path}: array {key!r} would expand from {info.compress_size} to "
                f"{info.file_size} bytes, more than {MAX_RATIO} times (a zip bomb?)")
        with zf.open(info) as fh:
            if fh.read(6) != b"\x93NUMPY":
                continue  # not an array: numpy gives it as bytes
            version = (fh.read(1)[0], fh.read(1)[0])
            read = npy.read_array_header_1_0 if version == (1, 0) else \
                npy.read_array_header_2_0
            shape, _, dtype = read(fh)
        if dtype.hasobject:
            raise _refusal(path, ValueError("object"), key)
        nbytes = dtype.itemsize
        for n in shape:
            nbytes *= int(n)
        if nbytes > info.file_size:
            raise UnreadableFileError(
                f"{path}: array {key!r} declares shape {tuple(shape)} of {dtype} "
                f"({nbytes} bytes), but its member holds {info.file_size} bytes")


def read_npz(path: str | Path, **_options) -> Animation:
    """Read an animation from an ``.npz`` file.

    Only numeric arrays are read: an array of Python objects (pickled data, which could
    run code when loaded) is refused, whatever the file's origin.

    Parameters
    ----------
    path : path-like
        File with arrays ``vertices (F,V,3)`` and ``faces (T,3)``; optional ``times (F,)``,
        ``fps`` (scalar), ``name`` (string) and any other arrays, kept in ``extras``.

    Returns
    -------
    Animation
    """
    path = Path(path)
    arrays = _members(path)
    V = arrays.pop("vertices")
    return Animation(V, **_meta(arrays, path))


def read_npz_meta(path: str | Path) -> dict:
    """Return what :func:`read_npz` gives but the positions: ``faces``, ``times``, ``fps``,
    ``name``, ``extras`` (keyword arguments of :class:`Animation`); the ``vertices``
    member is checked, not read (the frame source of :mod:`.sources` reads it)."""
    path = Path(path)
    return _meta(_members(path, skip="vertices"), path)


def _meta(arrays: dict, path: Path) -> dict:
    fps = _scalar(arrays.pop("fps"), "fps", "fc", path) if "fps" in arrays else None
    name = str(_scalar(arrays.pop("name"), "name", "US", path)) if "name" in arrays \
        else path.stem
    times = arrays.pop("times", None)
    F = arrays.pop("faces")
    return {"faces": F, "times": times, "fps": fps, "name": name, "extras": arrays}


def _members(path: Path, skip: str | None = None) -> dict:
    """Every array of the archive (after :func:`_check_members`), but ``skip``."""
    try:
        with open(path, "rb") as fh:
            if fh.read(4) not in _ZIP_MAGIC:
                raise UnreadableFileError(f"{path}: not a readable .npz file (not a zip archive)")
            fh.seek(0)
            with zipfile.ZipFile(fh) as zf:
                _check_members(zf, path)
            fh.seek(0)
            with np.load(fh, allow_pickle=False) as d:
                files = set(d.files)
                missing = {"vertices", "faces"} - files
                if missing:
                    raise UnreadableFileError(
                        f"{path}: an animation .npz needs arrays 'vertices' and 'faces'; "
                        f"missing {sorted(missing)}"
                    )
                arrays = {}
                for k in d.files:
                    if k == skip:
                        continue
                    try:
                        arrays[k] = d[k]
                    except _DAMAGE as exc:
                        raise _refusal(path, exc, k) from None
                    except OSError as exc:
                        if exc.errno in ENVIRONMENT_ERRNOS:
                            raise
                        raise _refusal(path, exc, k) from None
    except UnreadableFileError:
        raise
    except _DAMAGE as exc:
        raise _refusal(path, exc) from None
    except OSError as exc:
        if exc.errno in ENVIRONMENT_ERRNOS:
            raise  # the system's refusal: spectramesh.io.read makes it an EnvironmentFault
        # A seek to a damaged offset (EINVAL), a bz2 data error: the content's fault.
        raise _refusal(path, exc) from None
    for k, v in arrays.items():
        if not isinstance(v, np.ndarray):  # a member that is no .npy file
            raise UnreadableFileError(f"{path}: member {k!r} is not a NumPy array")
    return arrays


def _scalar(a: np.ndarray, key: str, kinds: str, path: Path):
    """The one value of array ``key``, of a dtype kind in ``kinds``."""
    if a.size != 1 or a.dtype.kind not in kinds + ("iu" if "f" in kinds else ""):
        raise UnreadableFileError(f"{path}: {key!r} must be one value, got an array of "
                                  f"shape {a.shape} and type {a.dtype}")
    v = a.reshape(()).item()
    if isinstance(v, complex):
        raise UnreadableFileError(f"{path}: {key!r} is complex ({v})")
    return float(v) if "f" in kinds else v


def write_npz(path: str | Path, animation: Animation, **_options) -> None:
    """Write ``animation`` to ``path`` (already a temporary path: see :mod:`._atomic`)."""
    arrays = {"vertices": animation.vertices, "faces": animation.faces}
    if animation.times is not None:
        arrays["times"] = animation.times
    if animation.fps is not None:
        arrays["fps"] = np.float64(animation.fps)
    if animation.name:
        arrays["name"] = np.str_(animation.name)
    for k, v in animation.extras.items():
        if isinstance(v, np.ndarray) and k not in arrays:
            arrays[k] = v
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


# --------------------------------------------------------------------------- frame writer


class NpzWriter:
    """Write an ``.npz`` animation one frame at a time (what :func:`write_npz` writes,
    deflated, with the ``vertices`` member streamed: memory holds one frame).

    Parameters
    ----------
    fh : binary file
        Open for writing, at its start (seekable).
    n_frames, n_vertices : int
        The shape of ``vertices``; exactly ``n_frames`` frames must follow.
    faces : (T, 3) int64
    times : (n_frames,) float64, optional
    fps : float, optional
    name : str, optional
    """

    def __init__(self, fh, n_frames: int, n_vertices: int, faces, *, times=None, fps=None,
                 name=None):
        self._zf = zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED)
        self.n_vertices, self.left = int(n_vertices), int(n_frames)
        small = {"faces": np.asarray(faces, dtype=np.int64)}
        if times is not None:
            small["times"] = np.asarray(times, dtype=np.float64)
        if fps is not None:
            small["fps"] = np.float64(fps)
        if name:
            small["name"] = np.str_(name)
        self._small = small
        self._member = self._zf.open("vertices.npy", "w", force_zip64=True)
        npy.write_array_header_2_0(self._member, {
            "descr": npy.dtype_to_descr(np.dtype("<f8")), "fortran_order": False,
            "shape": (int(n_frames), self.n_vertices, 3)})

    def write(self, X: np.ndarray) -> None:
        """Append one frame ``(n_vertices, 3)``."""
        X = np.asarray(X)
        if X.shape != (self.n_vertices, 3):
            raise InconsistentFramesError(f"a frame of shape {X.shape}, the animation has "
                                          f"{self.n_vertices} vertices")
        if self.left <= 0:
            raise InconsistentFramesError("more frames than the header declares")
        self._member.write(np.ascontiguousarray(X, dtype="<f8").tobytes())
        self.left -= 1

    def abort(self) -> None:
        """Give up after a failure (a full disk): release the archive, write nothing more
        (the caller removes the file)."""
        for release in (self._member.close, self._zf.close):
            try:
                release()
            except (OSError, ValueError):
                pass  # the failure already reported is the one that matters
        self._zf.fp = None  # nothing left for the archive's finaliser to write

    def close(self) -> None:
        """Check that every declared frame was written; write the other arrays."""
        if self.left:
            raise InconsistentFramesError(f"{self.left} declared frames were not written")
        self._member.close()
        for k, v in self._small.items():
            with self._zf.open(k + ".npy", "w") as m:
                npy.write_array(m, np.asanyarray(v), allow_pickle=False)
        self._zf.close()


# --------------------------------------------------------------------------- frame source


class _NotStreamable(Exception):
    """A ``vertices`` member the range reader does not handle (read whole instead)."""


class NpzFrames(FrameSource):
    """The ``vertices`` array of an ``.npz``, read from its member on demand."""

    def __init__(self, path: Path, meta: dict):
        self._path = path
        try:
            self._zf = zipfile.ZipFile(path)
            self._fh = self._zf.open("vertices.npy")
            version = npy.read_magic(self._fh)
            read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
            shape, fortran, dtype = read(self._fh)
            self._data = self._fh.tell()
        except _DAMAGE as exc:
            raise _refusal(path, exc, "vertices") from None
        if len(shape) != 3 or shape[2] != 3 or dtype.kind not in "fiu" or fortran:
            self.close()
            raise _NotStreamable
        self._shape, self._dt = tuple(int(s) for s in shape), dtype
        self.stored_dtype = np.dtype(dtype.newbyteorder("="))
        self._frame_bytes = 3 * self._shape[1] * dtype.itemsize
        super().__init__(n_frames=self._shape[0], label=str(path), **meta)

    def _read(self, start, stop):
        want = (stop - start) * self._frame_bytes
        try:
            self._fh.seek(self._data + start * self._frame_bytes)
            data = self._fh.read(want)
        except _DAMAGE as exc:
            raise _refusal(self._path, exc, "vertices") from None
        if len(data) < want:
            raise UnreadableFileError(f"{self._path}: array 'vertices' is truncated (frames "
                                      f"{start} to {stop - 1})")
        return np.frombuffer(data, dtype=self._dt).reshape(stop - start, self._shape[1], 3)

    def close(self):
        self._fh.close()
        self._zf.close()


def open_npz_frames(path: str | Path, **_options) -> FrameSource:
    """Return a frame source over an ``.npz``: the ``vertices`` member read range by range
    (seeked in a stored member, streamed through the decompressor of a deflated one);
    other arrays read at once. A member in another layout (Fortran order, not
    ``(F, V, 3)``) is read whole."""
    path = Path(path)
    meta = read_npz_meta(path)  # every check of read_npz, on every member
    try:
        return NpzFrames(path, meta)
    except _NotStreamable:
        return InMemoryFrames(read_npz(path), str(path))
