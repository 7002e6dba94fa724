"""Wavefront OBJ sequences: one ``.obj`` per frame, in a folder, a glob or a tar archive.

Reading keeps every ``v`` line as a vertex, in file order (never merged, dropped or
reordered), takes the faces of the first file and requires every other file to have the
same face list and vertex count. Polygons are triangulated as a fan from their first
corner, ``(c0, c1, c2), (c0, c2, c3), ...``, so every frame gets the same triangles.
Texture coordinates, normals, groups, materials and the other statements that do not
change the geometry are ignored.

Writing uses the shortest decimal that reads back as the same float64 (Python's ``repr``,
as exact as ``%.17g`` and about 30 % shorter), so a float64 animation reads back exactly.
"""

from __future__ import annotations

import glob
import io
import lzma
import os
import re
import tarfile
import time
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..animation import Animation
from ..errors import (
    EmptyAnimationError,
    FaceIndexError,
    InconsistentFramesError,
    UnreadableFileError,
    UsageError,
)
from .sources import FrameSource, InMemoryFrames

_ARCHIVE_SUFFIXES = (".tar", ".tar.gz", ".tgz", ".tar.xz", ".txz", ".tar.bz2", ".tbz2")

# Statements that carry no vertex position or face: accepted and ignored.
_IGNORED = frozenset(
    "vt vn vp g o s usemtl mtllib l p cstype deg bmat step curv curv2 surf parm trim hole "
    "scrv sp end con mg bevel c_interp d_interp lod maplib usemap shadow_obj trace_obj "
    "ctech stech call csh".split()
)

_RE_HEAD = re.compile(r"^[ \t]*(\S+)", re.M)
# The payload of every v / f line; a bare "v" or "f" gives "" (and fails the token count).
_RE_V = re.compile(r"^[ \t]*v(?:[ \t]([^\n]*))?$", re.M)
_RE_F = re.compile(r"^[ \t]*f(?:[ \t]([^\n]*))?$", re.M)
_RE_VF = re.compile(r"^[ \t]*([vf])(?:[ \t]|$)", re.M)
_RE_SLASH = re.compile(r"/[^ \t\n]*")  # the /vt/vn part of a face corner
_RE_NOT_INT = re.compile(r"[^0-9 \t\n-]")
_RE_BAD_MINUS = re.compile(r"-(?![0-9])|[0-9]-")
_RE_DIGITS = re.compile(r"(\d+)")
_RE_INT = re.compile(r"[+-]?[0-9]+")
_RE_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf)",
                       re.I)


@dataclass
class _Frame:
    """One parsed OBJ file."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (T, 3) int64, 0-based; shared between frames of equal face text


# --------------------------------------------------------------------------- reading


def read_obj_sequence(path: str | os.PathLike, *, fps: float | None = None,
                      **_ignored) -> Animation:
    """Read an animation from per-frame OBJ files.

    Parameters
    ----------
    path : path-like
        A folder of ``*.obj`` files, a glob pattern (``frames/*.obj``), a single ``.obj``
        (one frame), or a ``.tar`` / ``.tar.gz`` / ``.tgz`` / ``.tar.xz`` / ``.txz`` /
        ``.tar.bz2`` archive of ``.obj`` files. Frames are taken in natural order of the
        file names (``frame2.obj`` before ``frame10.obj``; equal keys by plain string
        order). macOS ``._`` files are skipped.
    fps : float, optional
        Frame rate. OBJ files carry no timing, so without it ``times`` and ``fps`` are None.

    Returns
    -------
    Animation
        ``vertices (F,V,3) float64`` in file order, ``faces (T,3) int64`` from the first
        file, polygons fan-triangulated from their first corner.

    Raises
    ------
    UnreadableFileError
        No OBJ file found, an unreadable archive, or a line that does not parse
        (the message names ``file:line``).
    EmptyAnimationError
        The first file has no vertices or no faces.
    FaceIndexError
        A face refers to a vertex that does not exist (``file:line``).
    InconsistentFramesError
        A file has another vertex count or face list than the first (names the file).
    """
    s = str(path)
    if s.lower().endswith(_ARCHIVE_SUFFIXES):
        named = _archive_frames(Path(s))
        name = _archive_stem(Path(s).name)
    else:
        files = _listed_files(s)
        files.sort(key=lambda f: natural_key(str(f)))
        named = ((str(f), _read_bytes(f)) for f in files)
        p = Path(s)
        name = p.name if p.is_dir() else (p.stem if len(files) == 1 else p.parent.name)
    # Parse as the files arrive (an archive streams in its own order), sort afterwards.
    # Frames whose face text is identical share one parsed face array.
    cache: dict[str, np.ndarray] = {}
    frames = [(label, _parse_obj(data, label, cache)) for label, data in named]
    if not frames:
        raise UnreadableFileError(f"{s}: no .obj files found")
    frames.sort(key=lambda it: natural_key(it[0]))
    first_label, first = frames[0]
    if first.faces.shape[0] == 0:
        raise EmptyAnimationError(f"{first_label}: no faces")
    for label, frame in frames[1:]:
        _check_same(first, frame, first_label, label)
    X = np.stack([f.vertices for _, f in frames])
    return Animation(X, first.faces, fps=fps, name=name or None)


def _listed_files(s: str) -> list[Path]:
    """Return the OBJ files a folder, glob or single-file path names (unsorted)."""
    p = Path(s)
    if p.is_dir():
        files = [q for q in p.iterdir() if q.suffix.lower() == ".obj" and q.is_file()]
    elif p.is_file():  # before the glob test: a file name may hold "[" literally
        return [p]
    elif any(c in s for c in "*?["):
        files = [Path(q) for q in glob.glob(s) if Path(q).is_file()]
    else:
        raise UnreadableFileError(f"{s}: no such file or folder")
    files = [q for q in files if not q.name.startswith("._")]
    if not files:
        raise UnreadableFileError(f"{s}: no .obj files found")
    return files


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise UnreadableFileError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _archive_frames(path: Path):
    """Yield ``(member label, bytes)`` of the ``.obj`` members of a tar archive, streaming."""
    try:
        with tarfile.open(path, mode="r|*") as tar:
            for m in tar:
                base = m.name.rsplit("/", 1)[-1]
                if (not m.isfile() or not base.lower().endswith(".obj")
                        or base.startswith("._") or "__MACOSX/" in m.name):
                    continue
                fh = tar.extractfile(m)
                if fh is None:
                    continue
                yield f"{path}:{m.name}", fh.read()
    except (tarfile.TarError, OSError, EOFError, lzma.LZMAError, zlib.error) as exc:
        raise UnreadableFileError(f"{path}: not a readable tar archive ({exc})") from None


def _archive_stem(name: str) -> str:
    low = name.lower()
    for suf in sorted(_ARCHIVE_SUFFIXES, key=len, reverse=True):
        if low.endswith(suf):
            return name[: -len(suf)]
    return name


def natural_key(name: str) -> tuple:
    """Return a sort key that orders digit runs by value: ``a2`` < ``a10``.

    Names with equal natural keys (``f2`` and ``f02``) fall back to plain string order,
    so the order is always the same.
    """
    parts = _RE_DIGITS.split(name)
    key = tuple(int(p) if i % 2 else p.lower() for i, p in enumerate(parts))
    return (key, name)


def _check_same(first: _Frame, frame: _Frame, first_label: str, label: str) -> None:
    if frame.vertices.shape[0] != first.vertices.shape[0]:
        raise InconsistentFramesError(
            f"{label}: {frame.vertices.shape[0]} vertices, but {first_label} has "
            f"{first.vertices.shape[0]}"
        )
    if frame.faces is first.faces:
        return
    if frame.faces.shape != first.faces.shape or not np.array_equal(frame.faces, first.faces):
        raise InconsistentFramesError(
            f"{label}: the face list differs from that of {first_label} "
            f"({frame.faces.shape[0]} vs {first.faces.shape[0]} triangles)"
        )


def _normalised_text(data: bytes) -> str:
    """Return the file text with LF line ends, comments removed and continuations joined."""
    text = data.decode("latin-1")  # numbers are ASCII; latin-1 never fails
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    if "#" in text:
        text = re.sub(r"#[^\n]*", "", text)
    if "\\" in text:
        text = re.sub(r"\\[ \t]*\n", " ", text)
    return text


def _parse_obj(data: bytes, label: str, cache: dict[str, np.ndarray]) -> _Frame:
    """Parse one OBJ file, fast; on any doubt, re-parse line by line for a precise error.

    ``cache`` maps face text already parsed (without relative indices) to its triangles.
    """
    text = _normalised_text(data)
    try:
        frame = _parse_fast(text, cache)
    except (ValueError, IndexError):
        frame = None
    if frame is None:
        frame = _parse_reference(data, label)
    if frame.vertices.shape[0] == 0:
        raise EmptyAnimationError(f"{label}: no vertices (empty or not an OBJ file)")
    return frame


def _token_counts(joined: str, n_lines: int) -> np.ndarray:
    """Return ``(n_lines,)`` the number of whitespace-separated tokens on each line."""
    b = np.frombuffer(joined.encode("latin-1"), dtype=np.uint8)
    space = (b == 32) | (b == 9) | (b == 10)
    start = ~space
    start[1:] &= space[:-1]
    line = np.cumsum(b == 10)[start]
    return np.bincount(line, minlength=n_lines)


def _numbers(joined: str, dtype) -> np.ndarray:
    """Parse whitespace-separated numbers in C; raise ValueError on anything else."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            return np.fromstring(joined, dtype=dtype, sep=" ")
        except DeprecationWarning as exc:  # older numpy warns instead of raising
            raise ValueError(str(exc)) from None


def _parse_fast(text: str, cache: dict[str, np.ndarray]) -> _Frame | None:
    """Vectorised parse; return None when the file needs the line-by-line parser."""
    heads = set(_RE_HEAD.findall(text))
    if not heads <= (_IGNORED | {"v", "f"}):
        return None
    vlines = _RE_V.findall(text)
    vjoined = "\n".join(vlines)
    counts = _token_counts(vjoined, len(vlines))
    if counts.size and counts.min() < 3:
        return None
    values = _numbers(vjoined, np.float64)
    if values.size != counts.sum():
        return None
    if np.all(counts == 3):
        V = values.reshape(-1, 3)
    else:  # x y z followed by w or a colour: keep the first three
        first = np.cumsum(counts) - counts
        V = values[first[:, None] + np.arange(3)]
    n = V.shape[0]
    flines = _RE_F.findall(text)
    fjoined = _RE_SLASH.sub("", "\n".join(flines))
    if "/" in fjoined or _RE_NOT_INT.search(fjoined):
        return None
    relative = "-" in fjoined
    if relative and _RE_BAD_MINUS.search(fjoined):
        return None
    if not relative and fjoined in cache:
        F = cache[fjoined]
        if F.size and F.max() >= n:
            return None
        return _Frame(V, F)
    fcounts = _token_counts(fjoined, len(flines))
    if fcounts.size and fcounts.min() < 3:
        return None
    idx = _numbers(fjoined, np.int64)
    if idx.size != fcounts.sum():
        return None
    if relative:
        # A relative index counts back from the vertices defined before its f line.
        kinds = np.array(_RE_VF.findall(text)) == "v"
        v_before = np.cumsum(kinds)[~kinds]
        base = np.repeat(v_before, fcounts)
        idx = np.where(idx < 0, base + idx, idx - 1)
    else:
        idx = idx - 1
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        return None
    F = fan_triangles(fcounts, idx)
    if not relative:
        cache[fjoined] = F
    return _Frame(V, F)


def fan_triangles(counts: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Triangulate polygons as fans from their first corner.

    Parameters
    ----------
    counts : (P,) int
        Number of corners of each polygon (each at least 3).
    corners : (sum(counts),) int
        Vertex indices of the corners, polygon after polygon.

    Returns
    -------
    (sum(counts) - 2P, 3) int64
        ``(c0, c1, c2), (c0, c2, c3), ...`` for each polygon, polygons in order.
    """
    counts = np.asarray(counts, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    if counts.size == 0:
        return np.zeros((0, 3), np.int64)
    if np.all(counts == 3):
        return corners.reshape(-1, 3).copy()
    start = np.cumsum(counts) - counts
    n_tri = counts - 2
    poly = np.repeat(np.arange(counts.size), n_tri)
    local = np.arange(n_tri.sum()) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
    s = start[poly]
    return np.c_[corners[s], corners[s + local], corners[s + local + 1]]


def _parse_reference(data: bytes, label: str) -> _Frame:
    """Parse line by line, tracking physical line numbers; raise at the first bad line."""
    text = data.decode("latin-1").replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n")
    verts: list[list[float]] = []
    counts: list[int] = []
    corners: list[int] = []
    where: list[int] = []  # line number of each polygon, for index errors
    i = 0
    while i < len(lines):
        lineno = i + 1
        line = lines[i].split("#", 1)[0]
        while line.rstrip(" \t").endswith("\\") and i + 1 < len(lines):
            i += 1
            line = line.rstrip(" \t")[:-1] + " " + lines[i].split("#", 1)[0]
        i += 1
        tok = line.split()
        if not tok:
            continue
        head = tok[0]
        if head == "v":
            if len(tok) < 4 or not all(_RE_FLOAT.fullmatch(t) for t in tok[1:4]):
                raise UnreadableFileError(f"{label}:{lineno}: cannot parse vertex line "
                                          f"{line.strip()!r}")
            verts.append([float(t) for t in tok[1:4]])
        elif head == "f":
            if len(tok) < 4:
                raise UnreadableFileError(f"{label}:{lineno}: a face needs at least 3 "
                                          f"corners: {line.strip()!r}")
            poly = []
            for t in tok[1:]:
                v = t.split("/", 1)[0]
                if not _RE_INT.fullmatch(v):
                    raise UnreadableFileError(f"{label}:{lineno}: cannot parse face corner "
                                              f"{t!r}")
                k = int(v)
                if k == 0:
                    raise FaceIndexError(f"{label}:{lineno}: face index 0 (OBJ indices "
                                         "start at 1)")
                if k < 0:
                    k += len(verts)
                    if k < 0:
                        raise FaceIndexError(f"{label}:{lineno}: relative face index {v} "
                                             f"reaches before the first vertex")
                else:
                    k -= 1
                poly.append(k)
            counts.append(len(poly))
            corners.extend(poly)
            where.append(lineno)
        elif head not in _IGNORED:
            raise UnreadableFileError(f"{label}:{lineno}: cannot parse line {line.strip()!r} "
                                      f"(unknown statement {head!r})")
    V = np.array(verts, dtype=np.float64).reshape(-1, 3)
    c = np.array(corners, dtype=np.int64)
    if c.size and c.max() >= V.shape[0]:
        at = int(np.argmax(c >= V.shape[0]))
        poly = int(np.searchsorted(np.cumsum(counts), at, side="right"))
        raise FaceIndexError(f"{label}:{where[poly]}: face refers to vertex {int(c[at]) + 1}, "
                             f"but the file has {V.shape[0]} vertices")
    return _Frame(V, fan_triangles(np.array(counts, dtype=np.int64), c))


# --------------------------------------------------------------------------- writing


def _frame_texts(animation: Animation, precision: int | None):
    """Yield the OBJ text of each frame (bytes); the face block is formatted once."""
    # %r of a Python float: the shortest text that parses back to the same float64.
    fmt = "%r" if precision is None else f"%.{int(precision)}g"
    V = animation.n_vertices
    vfmt = f"v {fmt} {fmt} {fmt}\n" * V
    faces = ("f %d %d %d\n" * animation.n_faces) % tuple((animation.faces + 1).ravel().tolist())
    faces_b = faces.encode("ascii")
    for i in range(animation.n_frames):
        head = f"# spectramesh: frame {i + 1} of {animation.n_frames}, {V} vertices\n"
        body = vfmt % tuple(animation.vertices[i].ravel().tolist())
        yield head.encode("ascii") + body.encode("ascii") + faces_b


def _frame_names(n: int) -> list[str]:
    width = max(4, len(str(n)))
    return [f"frame_{i + 1:0{width}d}.obj" for i in range(n)]


def write_obj_sequence(path: str | os.PathLike, animation: Animation, *,
                       precision: int | None = None, **_ignored) -> None:
    """Write one OBJ per frame, ``frame_0001.obj`` ..., into the folder ``path``.

    Parameters
    ----------
    path : path-like
        The output folder (created if missing). A path ending in ``.obj`` that is not a
        folder is a single-file target: allowed only for a one-frame animation.
    animation : Animation
    precision : int, optional
        Significant digits of the positions (``%.{precision}g``). Default: the shortest
        decimal that reads back as the same float64, so the round trip is exact
        (``precision=17`` is exact too, but longer).

    Raises
    ------
    UsageError
        A single ``.obj`` file was asked for an animation of several frames.
    """
    p = Path(path)
    if not p.is_dir() and p.suffix.lower() == ".obj":
        if animation.n_frames != 1:
            raise UsageError(
                f"{p.name}: a single .obj holds one frame, but the animation has "
                f"{animation.n_frames}; give a folder (out/) or an archive (out.tar.xz)"
            )
        p.write_bytes(next(_frame_texts(animation, precision)))
        return
    p.mkdir(parents=True, exist_ok=True)
    for name, data in zip(_frame_names(animation.n_frames), _frame_texts(animation, precision),
                          strict=True):
        (p / name).write_bytes(data)


class ObjSequenceWriter:
    """Write one OBJ per frame into a folder as the frames come (what
    :func:`write_obj_sequence` writes; memory holds one frame).

    Parameters
    ----------
    path : path-like
        The output folder (created if missing).
    n_frames : int
        Exactly this many frames must follow (it sets the names' width and headers).
    faces : (T, 3) int64
    precision : int, optional
        As for :func:`write_obj_sequence`.
    """

    def __init__(self, path: str | os.PathLike, n_frames: int, faces, *,
                 precision: int | None = None):
        self._dir = Path(path)
        self._dir.mkdir(parents=True, exist_ok=True)
        self._names = _frame_names(int(n_frames))
        self._faces = np.asarray(faces, dtype=np.int64)
        self._precision, self._done = precision, 0

    def write(self, X: np.ndarray) -> None:
        """Write the next frame ``(V, 3)``."""
        if self._done >= len(self._names):
            raise InconsistentFramesError("more frames than declared")
        one = Animation(np.asarray(X, dtype=np.float64)[None], self._faces)
        text = next(_frame_texts(one, self._precision))
        # the header names the frame's place in the whole sequence
        head, _, rest = text.partition(b"\n")
        head = (f"# spectramesh: frame {self._done + 1} of {len(self._names)}, "
                f"{one.n_vertices} vertices").encode("ascii")
        (self._dir / self._names[self._done]).write_bytes(head + b"\n" + rest)
        self._done += 1

    def abort(self) -> None:
        """Give up after a failure: nothing to release (the caller removes the output)."""

    def close(self) -> None:
        """Check that every declared frame was written."""
        if self._done != len(self._names):
            raise InconsistentFramesError(
                f"{len(self._names) - self._done} declared frames were not written")


def write_obj_archive(path: str | os.PathLike, animation: Animation, *,
                      precision: int | None = None, folder: str | None = None,
                      compresslevel: int | None = None, file_name: str | None = None,
                      **_ignored) -> None:
    """Write the OBJ frames into a tar archive; compression is chosen by the suffix of
    ``file_name`` (default: ``path``).

    Parameters
    ----------
    path : path-like
        ``.tar`` (none), ``.tar.gz`` / ``.tgz`` (gzip), ``.tar.xz`` / ``.txz`` (xz),
        ``.tar.bz2`` (bzip2).
    animation : Animation
    precision : int, optional
        As for :func:`write_obj_sequence`.
    folder : str, optional
        Folder of the members inside the archive; default the animation's name
        (``frames`` when it has none), so that extracting makes one folder.
    compresslevel : int, optional
        gzip / bzip2 level or xz preset; default 6 for gzip and xz (their command-line
        defaults; gzip 9 is 6x slower for 2 % less), 9 for bzip2.
    file_name : str, optional
        The file name that chooses the compression, when ``path`` is a temporary one
        (:func:`spectramesh.io.write` writes to an unnamed file).
    """
    low = str(file_name if file_name is not None else path).lower()
    if low.endswith((".tar.gz", ".tgz")):
        mode = "w:gz"
    elif low.endswith((".tar.xz", ".txz")):
        mode = "w:xz"
    elif low.endswith((".tar.bz2", ".tbz2")):
        mode = "w:bz2"
    elif low.endswith(".tar"):
        mode = "w"
    else:
        raise UsageError(f"{file_name if file_name is not None else path}: not a tar archive name "
                         f"({', '.join(_ARCHIVE_SUFFIXES)})")
    top = folder if folder is not None else _safe_name(animation.name or "frames")
    now = int(time.time())
    kw = {}
    if mode == "w:xz":
        kw["preset"] = 6 if compresslevel is None else int(compresslevel)
    elif mode != "w":
        kw["compresslevel"] = int(compresslevel or (6 if mode == "w:gz" else 9))
    with tarfile.open(path, mode=mode, format=tarfile.PAX_FORMAT, **kw) as tar:
        for name, data in zip(_frame_names(animation.n_frames),
                              _frame_texts(animation, precision), strict=True):
            info = tarfile.TarInfo(f"{top}/{name}" if top else name)
            info.size = len(data)
            info.mtime = now
            info.mode = 0o644
            tar.addfile(info, io.BytesIO(data))


def _safe_name(name: str) -> str:
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return clean or "frames"


__all__ = ["read_obj_sequence", "write_obj_sequence", "write_obj_archive", "fan_triangles",
           "natural_key"]


# --------------------------------------------------------------------------- frame source


class ObjFrames(FrameSource):
    """One ``.obj`` file per frame, parsed when its frame is asked for."""

    def __init__(self, path: str, fps=None):
        files = _listed_files(path)
        if not files:
            raise UnreadableFileError(f"{path}: no .obj files found")
        files.sort(key=lambda f: natural_key(str(f)))
        self._files, self._cache = files, {}
        first = _parse_obj(_read_bytes(files[0]), str(files[0]), self._cache)
        self._first = first
        p = Path(path)
        name = p.name if p.is_dir() else (p.stem if len(files) == 1 else p.parent.name)
        super().__init__(n_frames=len(files), faces=first.faces, fps=fps, name=name or None,
                         first=first.vertices[None], label=str(path))

    def _read(self, start, stop):
        out = np.empty((stop - start, self.n_vertices, 3))
        for i in range(start, stop):
            f = self._files[i]
            frame = self._first if i == 0 else _parse_obj(_read_bytes(f), str(f), self._cache)
            _check_same(self._first, frame, str(self._files[0]), str(f))
            out[i - start] = frame.vertices
        return out


def open_obj_frames(path: str | os.PathLike, *, fps: float | None = None,
                    **_ignored) -> FrameSource:
    """Return a frame source over per-frame OBJ files: each file parsed when its frame is
    read (an archive is read whole: a compressed tar has no random access)."""
    s = str(path)
    if s.lower().endswith(_ARCHIVE_SUFFIXES):
        return InMemoryFrames(read_obj_sequence(path, fps=fps), s)
    return ObjFrames(s, fps=fps)
