"""Read and write animated meshes; the format is chosen from the path.

=====================================  =========  =========  ==========================
path                                   read       write      precision of a round trip
=====================================  =========  =========  ==========================
``*.npz``                              yes        yes        exact (float64)
folder / glob / ``*.tar[.gz|.xz]``     yes        yes        exact (shortest repr)
  of per-frame ``*.obj``
``*.obj`` (one file)                   yes        yes        one frame
``*.pc2`` (Blender point cache)        yes        yes        float32; faces from ``mesh=``
``*.mdd`` (LightWave point cache)      yes        yes        float32; faces from ``mesh=``
``*.glb`` / ``*.gltf``                 yes        yes        float32; morph targets written
``*.usd`` / ``*.usda`` / ``*.usdc``    yes        yes        float32 points
=====================================  =========  =========  ==========================

Readers never merge, drop or reorder vertices (the glTF reader's opt-in ``weld=True`` is
the one exception, and it returns the index map in ``extras['authored_to_welded']``).
"""

from __future__ import annotations

import glob
import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError, UnreadableFileError, UnsupportedFormatError, fault_from_oserror
from ..runtime.files import atomic_path

if TYPE_CHECKING:
    from ..animation import Animation


# format name -> (module, reader, writer, output is a folder, writer takes any path: it
# opens it and writes bytes, choosing the encoding by ``file_name=`` rather than the path, so
# that the output can be an unnamed file while it is written; see _atomic)
_FORMATS = {
    "npz": ("npz", "read_npz", "write_npz", False, True),
    "objseq": ("obj", "read_obj_sequence", "write_obj_sequence", True, False),
    "objtar": ("obj", "read_obj_sequence", "write_obj_archive", False, True),
    "obj": ("obj", "read_obj_sequence", "write_obj_sequence", False, False),
    "pc2": ("pointcache", "read_pc2", "write_pc2", False, True),
    "mdd": ("pointcache", "read_mdd", "write_mdd", False, True),
    "gltf": ("gltf", "read_gltf", "write_gltf", False, True),
    "usd": ("usd", "read_usd", "write_usd", False, False),
}

# format name -> (module, function) of the formats read range by range (open_frames);
# the others are read whole and sliced
_FRAME_SOURCES = {
    "npz": ("npz", "open_npz_frames"),
    "objseq": ("obj", "open_obj_frames"),
    "obj": ("obj", "open_obj_frames"),
    "pc2": ("pointcache", "open_pc2_frames"),
    "mdd": ("pointcache", "open_mdd_frames"),
}


@dataclass(frozen=True)
class FileSuffix:
    """A suffix of the animation files spectramesh reads and writes (a row of
    :data:`FILE_SUFFIXES`).

    Attributes
    ----------
    suffix : str
        ``".npz"``, ``".tar.gz"``, ...
    format : str
        The format that handles it (a name :func:`format_of` returns).
    one_file : bool
        Written whole into one file (not a folder, not a single OBJ frame).
    self_contained : bool
        That file holds the whole animation: no companion mesh (point caches need
        one), so it can travel through a pipe.
    listed : bool
        One of the spellings the command line lists (``.tgz``, ``.txz``, ``.tar.bz2``,
        ``.usdz`` are read and written but not listed).
    """

    suffix: str
    format: str
    one_file: bool
    self_contained: bool
    listed: bool

    @property
    def name(self) -> str:
        """The suffix without its dot, as ``--format`` takes it: ``"tar.gz"``."""
        return self.suffix[1:]


#: Every suffix of an animation file, in the order the command line lists them.
FILE_SUFFIXES = (
    FileSuffix(".npz", "npz", True, True, True),
    FileSuffix(".glb", "gltf", True, True, True),
    FileSuffix(".gltf", "gltf", True, True, True),
    FileSuffix(".usd", "usd", True, True, True),
    FileSuffix(".usda", "usd", True, True, True),
    FileSuffix(".usdc", "usd", True, True, True),
    FileSuffix(".usdz", "usd", True, True, False),
    FileSuffix(".pc2", "pc2", True, False, True),
    FileSuffix(".mdd", "mdd", True, False, True),
    FileSuffix(".obj", "obj", False, False, False),
    FileSuffix(".tar", "objtar", True, True, True),
    FileSuffix(".tar.gz", "objtar", True, True, True),
    FileSuffix(".tar.xz", "objtar", True, True, True),
    FileSuffix(".tgz", "objtar", True, True, False),
    FileSuffix(".txz", "objtar", True, True, False),
    FileSuffix(".tar.bz2", "objtar", True, True, False),
)

# the suffix of one file (``Path.suffix``) -> its format; the archives of OBJ files, whose
# suffix may have two dots
_SUFFIXES = {s.suffix: s.format for s in FILE_SUFFIXES if s.format != "objtar"}
_ARCHIVES = tuple(s.suffix for s in FILE_SUFFIXES if s.format == "objtar")
# every suffix, longest first (for names without it)
_BY_LENGTH = tuple(sorted((s.suffix for s in FILE_SUFFIXES), key=len, reverse=True))


def format_of(path: str | os.PathLike, *, for_writing: bool = False) -> str:
    """Return the format name that handles ``path`` (a key of the table above).

    Raises
    ------
    UnsupportedFormatError
        When no reader (or writer) handles this name.
    """
    s = str(path)
    low = s.lower()
    if low.endswith(_ARCHIVES):
        return "objtar"
    if any(c in s for c in "*?[") and not for_writing:
        return "objseq"
    p = Path(s)
    if not for_writing and p.is_dir():
        return "objseq"
    suffix = p.suffix.lower()
    if suffix in _SUFFIXES:
        return _SUFFIXES[suffix]
    if for_writing and (suffix == "" or s.endswith(("/", os.sep))):
        return "objseq"
    raise UnsupportedFormatError(
        f"{s}: unknown animation format {suffix or '(no extension)'!r}; "
        "known: .npz, .obj, folder/glob/.tar of .obj, .pc2, .mdd, .glb, .gltf, .usd[a|c]"
    )


def animation_stem(path: str) -> str:
    """The name of an animation input without its format suffix (``walk_obj.tar.xz`` ->
    ``walk_obj``); a folder's own name."""
    p = Path(path.rstrip("/" + os.sep) or path)
    name = p.name
    low = name.lower()
    for suffix in _BY_LENGTH:
        if low.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return name


def input_size(path: str) -> int:
    """Bytes of a file, of a folder's files, or of the files a glob matches."""
    p = Path(path)
    if p.is_file():
        return p.stat().st_size
    if p.is_dir():
        return sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
    return sum(os.path.getsize(f) for f in glob.glob(path) if os.path.isfile(f))


def read_file_bytes(path: str | os.PathLike) -> bytes:
    """Return the bytes of the file ``path`` (a stream, say).

    Raises
    ------
    UnreadableFileError
        No such file, or a folder.
    EnvironmentFault
        The system refused the read (permission denied, an I/O error, a file that
        vanished).
    """
    if not Path(path).exists():
        raise UnreadableFileError(f"{path}: no such file")
    try:
        return Path(path).read_bytes()
    except IsADirectoryError:
        raise UnreadableFileError(f"{path}: is a folder") from None
    except OSError as exc:  # permission denied, an I/O error, a file that vanished
        raise fault_from_oserror(path, exc, "read") from None


def _handler(fmt: str, which: int):
    module, reader, writer = _FORMATS[fmt][:3]
    mod = importlib.import_module(f"{__name__}.{module}")
    return getattr(mod, reader if which == 0 else writer)


def read(path: str | os.PathLike, **options) -> Animation:
    """Read an animation; the format is chosen by the path (see the module docstring).

    Parameters
    ----------
    path : path-like
        File, folder, glob pattern or archive.
    **options
        Format options, for example ``mesh=`` (faces of a point cache),
        ``animation=`` / ``fps=`` / ``weld=`` (glTF), ``prim=`` (USD).

    Returns
    -------
    Animation
        ``vertices (F,V,3) float64``, ``faces (T,3) int64``.

    Raises
    ------
    InputError
        (subclasses) a missing file, or one that is not a valid animation.
    EnvironmentFault
        The system refused the read: permission denied, an I/O error, a file that
        vanished while it was read.
    """
    fmt = format_of(path)
    if fmt not in ("objseq",) and not Path(path).exists():
        raise UnreadableFileError(f"{path}: no such file")
    try:
        return _handler(fmt, 0)(path, **options)
    except InputError as exc:
        if str(path) in str(exc) or type(exc).__init__ is not InputError.__init__:
            raise
        # The Animation's own checks do not know the file: say which one it was.
        raise type(exc)(f"{path}: {exc}") from None
    except OSError as exc:  # what a reader did not turn into an InputError itself
        raise fault_from_oserror(getattr(exc, "filename", None) or path, exc, "read") from exc


def open_frames(path: str | os.PathLike, **options):
    """Open an animation for reading its frames on demand (long caches, out of core).

    Parameters
    ----------
    path : path-like or Animation
        As for :func:`read` (an Animation is wrapped).
    **options
        As for :func:`read`.

    Returns
    -------
    spectramesh.io.sources.FrameSource
        ``n_frames``, ``n_vertices``, ``faces``, ``times``, ``fps``, ``name`` at once;
        ``frames(a, b, dtype=...)`` reads ``(b - a, V, 3)`` positions. Point caches,
        ``.npz`` and OBJ folders are read range by range; other formats whole on open.

    Raises
    ------
    InputError, EnvironmentFault
        As for :func:`read`.
    """
    if not isinstance(path, (str, os.PathLike)):  # an Animation already in memory
        from .sources import InMemoryFrames  # defers numpy (the CLI reads this package first)

        return InMemoryFrames(path)
    fmt = format_of(path)
    if fmt not in ("objseq",) and not Path(path).exists():
        raise UnreadableFileError(f"{path}: no such file")
    try:
        if fmt in _FRAME_SOURCES:
            module, opener = _FRAME_SOURCES[fmt]
            return getattr(importlib.import_module(f"{__name__}.{module}"), opener)(path, **options)
        from .sources import InMemoryFrames  # defers numpy (the CLI reads this package first)

        return InMemoryFrames(read(path, **options), str(path))
    except InputError as exc:
        if str(path) in str(exc) or type(exc).__init__ is not InputError.__init__:
            raise
        raise type(exc)(f"{path}: {exc}") from None
    except OSError as exc:
        raise fault_from_oserror(getattr(exc, "filename", None) or path, exc, "read") from exc


def write(path: str | os.PathLike, animation: Animation, *, force: bool = False, **options) -> None:
    """Write ``animation`` to ``path``, atomically; the format is chosen by the path.

    Parameters
    ----------
    path : path-like
        Output file, or folder for an OBJ sequence.
    animation : Animation
    force : bool
        Overwrite an existing output (else :class:`~spectramesh.errors.OutputExistsError`).

    Raises
    ------
    OutputExistsError, UsageError
    EnvironmentFault
        Out of space, permission denied, read-only file system: nothing is left behind
        and an existing output is unchanged.
    """
    fmt = format_of(path, for_writing=True)
    directory, unnamed = _FORMATS[fmt][3:5]
    if fmt in ("pc2", "mdd"):
        # Point caches may write a companion mesh beside the real target name.
        options.setdefault("mesh_path", Path(path).with_suffix(".obj"))
        options.setdefault("force", force)
    if unnamed:
        options.setdefault("file_name", Path(path).name)
    with atomic_path(path, force=force, directory=directory, unnamed=unnamed) as tmp:
        _handler(fmt, 1)(tmp, animation, **options)



def __getattr__(name: str):
    """``spectramesh.io.Animation`` (as before) without loading numpy with the package: the
    command line reads this package's format table before it reads any file."""
    if name == "Animation":
        from ..animation import Animation  # defers numpy until an animation is made

        return Animation
    raise AttributeError(f"module 'spectramesh.io' has no attribute {name!r}")


__all__ = ["FILE_SUFFIXES", "Animation", "FileSuffix", "animation_stem", "format_of",
           "input_size", "open_frames", "read", "read_file_bytes", "write"]
