"""``libsmsh``, the C++ decoder of ``native/`` (issue 21), through :mod:`ctypes`.

The library is found (:func:`library_path`) from the environment variable
``SPECTRAMESH_LIBSMSH`` (a path), else ``native/build/libsmsh.so`` of the source tree this
package runs from (an editable install; ``make native`` builds it), else
``ctypes.util.find_library("smsh")`` (an installed ``libsmsh.so``). Nothing is loaded
until asked for, and a missing library is not an error until it is used
(:func:`available`, :func:`why_unavailable`).

:func:`decode` and :func:`decode_frames` have the contract of
:func:`spectramesh.codec.decode` and :func:`~spectramesh.codec.decode_frames`: the same
arrays (``V (n,3)`` float64, faces ``(m,3)`` int64, frames ``(frames,n,3)`` float64; the
positions to 1e-6 of the bounding-box diagonal, the faces exactly), the same decoder
limits checked in the same order with the same messages (:mod:`~spectramesh.codec.limits`
on the counts the library reads), and every status of the library raised as the
:mod:`spectramesh.errors` class of the same name (``smsh_status_name``) with the
library's one-line message. :class:`NativeStream` is the handle below them.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from collections.abc import Iterator
from functools import cache, cached_property
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .. import errors
from ..animation import Animation
from ..runtime.parallel import progress_bar
from .decoder import frame_selection
from .limits import DecodeLimits, check_ghost_limits, check_limits, resolve_limits

__all__ = ["ENV", "NativeStream", "available", "decode", "decode_frames", "has_frames",
           "library", "library_path", "why_unavailable"]

#: The environment variable that names the library file.
ENV = "SPECTRAMESH_LIBSMSH"
#: ``native/build/libsmsh.so`` of the source tree (src/spectramesh/codec/native.py).
SOURCE_BUILD = Path(__file__).resolve().parents[3] / "native" / "build" / "libsmsh.so"
#: How to get the library, for the messages.
BUILD_HINT = ("build it with `make native` in spectramesh's source tree (CMake, a C++17 "
              f"compiler, Eigen), or set {ENV} to the path of libsmsh.so")

_SMSH_VERTEX_PCA = 2
_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_float_p = ctypes.POINTER(ctypes.c_float)


class _Limits(ctypes.Structure):
    _fields_ = [("max_vertices", ctypes.c_uint64), ("max_vertices_x_bases", ctypes.c_uint64),
                ("max_frames_x_vertices", ctypes.c_uint64), ("max_memory", ctypes.c_uint64)]


class _ClusterInfo(ctypes.Structure):
    _fields_ = [("tool", ctypes.c_uint32), ("frames", ctypes.c_uint32),
                ("key_frame", ctypes.c_int64), ("k_requested", ctypes.c_uint32),
                ("k", ctypes.c_uint32), ("bands", ctypes.c_uint32),
                ("reserved", ctypes.c_uint32), ("step_min", ctypes.c_double),
                ("step_max", ctypes.c_double), ("block", ctypes.c_int32),
                ("block_layout", ctypes.c_int32), ("block_rank", ctypes.c_uint64),
                ("block_step", ctypes.c_double)]


class _GhostInfo(ctypes.Structure):
    _fields_ = [("vertices", ctypes.c_uint32), ("faces", ctypes.c_uint32),
                ("detail_keyframes", ctypes.c_uint32), ("reimpose", ctypes.c_uint32),
                ("inner_bytes", ctypes.c_uint64)]


# --------------------------------------------------------------------------- the library


def library_path() -> Path | None:
    """The library file that :func:`library` loads, or None when there is none.

    ``SPECTRAMESH_LIBSMSH`` when set (even to a missing file: then None, and
    :func:`why_unavailable` says so), else the source tree's ``native/build/libsmsh.so``,
    else what ``ctypes.util.find_library("smsh")`` finds.
    """
    env = os.environ.get(ENV)
    if env:
        p = Path(env)
        return p if p.is_file() else None
    if SOURCE_BUILD.is_file():
        return SOURCE_BUILD
    found = ctypes.util.find_library("smsh")
    return Path(found) if found else None


@cache
def _load(path: str) -> ctypes.CDLL | str:
    """The library at ``path`` with its signatures, or why it cannot be used."""
    try:
        so = ctypes.CDLL(path)
    except OSError as exc:
        return f"{path} cannot be loaded ({exc})"
    try:
        _declare(so)
    except AttributeError as exc:
        return f"{path} is not a libsmsh this spectramesh can use ({exc})"
    return so


def _declare(so: ctypes.CDLL) -> None:
    vp, sz, u32, i32, cint = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint32,
                              ctypes.c_int32, ctypes.c_int)
    sig = {
        "smsh_status_name": ([cint], ctypes.c_char_p),
        "smsh_last_error_message": ([], ctypes.c_char_p),
        "smsh_limits_unlimited": ([ctypes.POINTER(_Limits)], None),
        "smsh_open": ([ctypes.c_char_p, sz, ctypes.POINTER(_Limits), ctypes.POINTER(vp)], cint),
        "smsh_close": ([vp], None),
        "smsh_is_ghost": ([vp], cint),
        "smsh_format_version": ([vp, ctypes.POINTER(cint), ctypes.POINTER(cint)], None),
        "smsh_frames": ([vp], u32),
        "smsh_vertices": ([vp], u32),
        "smsh_faces": ([vp], u32),
        "smsh_clusters": ([vp], u32),
        "smsh_fps": ([vp], ctypes.c_double),
        "smsh_name": ([vp, ctypes.POINTER(sz)], ctypes.c_void_p),
        "smsh_has_frame_times": ([vp], cint),
        "smsh_frame_times": ([vp, _c_double_p, sz], cint),
        "smsh_frame_cluster": ([vp, u32], i32),
        "smsh_cluster": ([vp, u32, ctypes.POINTER(_ClusterInfo)], cint),
        "smsh_ghost": ([vp, ctypes.POINTER(_GhostInfo)], cint),
        "smsh_ghost_detail_frame": ([vp, u32], ctypes.c_int64),
        "smsh_read_faces": ([vp, ctypes.POINTER(ctypes.c_int32), sz], cint),
    }
    for name, (args, res) in sig.items():
        f = getattr(so, name)
        f.argtypes, f.restype = args, res
    for name, ptr in (("smsh_decode_frames", _c_double_p),
                      ("smsh_decode_frames_f32", _c_float_p)):
        f = getattr(so, name, None)  # the frame decode: absent from builds before it
        if f is not None:
            f.argtypes, f.restype = [vp, u32, u32, ptr, sz], cint


def library() -> ctypes.CDLL:
    """The loaded library.

    Raises
    ------
    UsageError
        When there is none (or it cannot be loaded), saying how to build it.
    """
    so = _library_or_reason()
    if isinstance(so, str):
        raise errors.UsageError(f"the native decoder is not available: {so}")
    return so


def _library_or_reason() -> ctypes.CDLL | str:
    path = library_path()
    if path is None:
        env = os.environ.get(ENV)
        if env:
            return f"{ENV}={env} is not a file; {BUILD_HINT}"
        return f"libsmsh is not built ({SOURCE_BUILD} absent); {BUILD_HINT}"
    return _load(str(path))


def available() -> bool:
    """Whether libsmsh is found, loads, and has the frame decode (what :func:`decode`
    needs)."""
    return why_unavailable() is None


def has_frames() -> bool:
    """Whether the library found has ``smsh_decode_frames`` (builds before issue 21's
    frame decode read streams but do not decode positions)."""
    so = _library_or_reason()
    return not isinstance(so, str) and hasattr(so, "smsh_decode_frames")


def why_unavailable() -> str | None:
    """None when :func:`decode` can run, else why not (one line, with how to fix it)."""
    so = _library_or_reason()
    if isinstance(so, str):
        return so
    if not hasattr(so, "smsh_decode_frames"):
        return (f"{so._name} has no frame decode (smsh_decode_frames): rebuild it from a "
                "newer source (`make native`)")
    return None


def _raise(so: ctypes.CDLL, status: int) -> None:
    """Raise the spectramesh error of a libsmsh status."""
    name = so.smsh_status_name(status).decode("ascii", "replace")
    message = (so.smsh_last_error_message() or b"").decode("utf-8", "replace")
    cls = getattr(errors, name, None)
    if isinstance(cls, type) and issubclass(cls, errors.SpectrameshError):
        raise cls(message)
    if name == "MemoryError":
        raise MemoryError(message)
    raise RuntimeError(f"libsmsh {name}: {message}")


def _as_c_limits(limits: DecodeLimits) -> _Limits:
    top = (1 << 64) - 1
    return _Limits(*(top if v is None else min(int(v), top) for v in (
        limits.max_vertices, limits.max_vertices_x_bases, limits.max_frames_x_vertices,
        limits.max_memory)))


# --------------------------------------------------------------------------- the handle


class NativeStream:
    """A stream opened by libsmsh: its header, faces and frames.

    Parameters
    ----------
    data : bytes-like
        The stream, whole (copied by the library).
    limits : DecodeLimits, optional
        What ``smsh_open`` checks (one frame at a time, one cluster); default none: the
        callers below check the Python decoder's limits themselves, after the stream is
        read, as the Python decoder does.

    Raises
    ------
    FormatError
        (its subclasses) as the Python decoder would for the same bytes.
    """

    def __init__(self, data, limits: DecodeLimits | None = None):
        self._so = so = library()
        if not hasattr(so, "smsh_decode_frames"):
            raise errors.UsageError(f"the native decoder is not available: {why_unavailable()}")
        raw = bytes(data)
        lim = _Limits()
        if limits is None:
            so.smsh_limits_unlimited(ctypes.byref(lim))
        else:
            lim = _as_c_limits(limits)
        h = ctypes.c_void_p()
        st = so.smsh_open(raw, len(raw), ctypes.byref(lim), ctypes.byref(h))
        if st:
            _raise(so, st)
        self._h = h
        self.n_frames = int(so.smsh_frames(h))
        self.n_vertices = int(so.smsh_vertices(h))
        self.n_faces = int(so.smsh_faces(h))
        self.is_ghost = bool(so.smsh_is_ghost(h))
        fps = float(so.smsh_fps(h))
        self.fps = fps if fps > 0 else None
        n = ctypes.c_size_t()
        p = so.smsh_name(h, ctypes.byref(n))
        self.name = ctypes.string_at(p, n.value).decode("utf-8") if p else None

    # the handle ------------------------------------------------------------------------

    def close(self) -> None:
        """Release the library's handle (also on garbage collection)."""
        h, self._h = getattr(self, "_h", None), None
        if h:
            self._so.smsh_close(h)

    __del__ = close

    def __enter__(self) -> NativeStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check(self, status: int) -> None:
        if status:
            _raise(self._so, status)

    # what the stream says --------------------------------------------------------------

    @property
    def version(self) -> tuple[int, int]:
        """Format version (of the inner stream for a ghost stream)."""
        a, b = ctypes.c_int(), ctypes.c_int()
        self._so.smsh_format_version(self._h, ctypes.byref(a), ctypes.byref(b))
        return a.value, b.value

    @property
    def times(self) -> np.ndarray | None:
        """The frame times of METADATA ``(frames,)`` float64, or None."""
        if not self._so.smsh_has_frame_times(self._h):
            return None
        t = np.empty(self.n_frames)
        self._check(self._so.smsh_frame_times(self._h, t.ctypes.data_as(_c_double_p), t.size))
        return t

    @cached_property
    def labels(self) -> np.ndarray:
        """The cluster of each frame ``(frames,)`` int64 (of the inner stream)."""
        f = self._so.smsh_frame_cluster
        return np.array([f(self._h, i) for i in range(self.n_frames)], dtype=np.int64)

    def clusters(self) -> list[SimpleNamespace]:
        """Each cluster: ``tool`` (0 predictive, 1 spectral PCA, 2 vertex PCA), ``frames``
        (its frame indices), ``k`` (its basis size)."""
        labels = self.labels
        out = []
        for j in range(int(self._so.smsh_clusters(self._h))):
            c = _ClusterInfo()
            self._check(self._so.smsh_cluster(self._h, j, ctypes.byref(c)))
            out.append(SimpleNamespace(
                tool=SimpleNamespace(value=int(c.tool), spectral=c.tool != _SMSH_VERTEX_PCA),
                frames=np.flatnonzero(labels == j), k=int(c.k)))
        return out

    def ghost(self) -> SimpleNamespace | None:
        """A ghost stream's ``vertices``, ``faces`` (the ghost's) and ``details`` (the
        frame of each detail key-frame), or None."""
        if not self.is_ghost:
            return None
        g = _GhostInfo()
        self._check(self._so.smsh_ghost(self._h, ctypes.byref(g)))
        details = [int(self._so.smsh_ghost_detail_frame(self._h, d))
                   for d in range(g.detail_keyframes)]
        return SimpleNamespace(vertices=int(g.vertices), faces=int(g.faces),
                               details=np.array(details, dtype=np.int64))

    def faces(self) -> np.ndarray:
        """The faces ``(m,3)`` int64, exactly as the Python decoder returns them."""
        F = np.empty((self.n_faces, 3), dtype=np.int32)
        self._check(self._so.smsh_read_faces(
            self._h, F.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)), self.n_faces))
        return F.astype(np.int64)

    # frames ----------------------------------------------------------------------------

    def frames(self, first: int, count: int, dtype=np.float64) -> np.ndarray:
        """Frames ``first .. first + count - 1`` as ``(count, V, 3)`` (float64, or float32
        computed in double): one ``smsh_decode_frames`` call (the handle keeps the last
        cluster's state, so consecutive calls in one cluster build its basis once)."""
        first, count = int(first), int(count)
        if first < 0 or count < 0 or first + count > self.n_frames:
            raise errors.UsageError(f"frames {first}..{first + count - 1} outside "
                                    f"0..{self.n_frames - 1}")
        X = np.empty((count, self.n_vertices, 3), dtype=dtype)
        if X.dtype == np.float32:
            st = self._so.smsh_decode_frames_f32(self._h, first, count,
                                                 X.ctypes.data_as(_c_float_p), X.size)
        elif X.dtype == np.float64:
            st = self._so.smsh_decode_frames(self._h, first, count,
                                             X.ctypes.data_as(_c_double_p), X.size)
        else:
            raise errors.UsageError(f"dtype must be float64 or float32, got {X.dtype}")
        self._check(st)
        return X

    def runs(self, frames: np.ndarray, chunk: int | None = None) -> Iterator[tuple[int, int]]:
        """``(first, count)`` runs of consecutive frames of one cluster covering the sorted
        unique ``frames``, at most ``chunk`` frames each (default ~8 MiB of positions)."""
        if chunk is None:
            chunk = max(1, (8 << 20) // max(1, 24 * self.n_vertices))
        labels = self.labels
        frames = np.asarray(frames, dtype=np.int64)
        i = 0
        while i < frames.size:
            j = i + 1
            while (j < frames.size and j - i < chunk and frames[j] == frames[j - 1] + 1
                   and labels[frames[j]] == labels[frames[i]]):
                j += 1
            yield int(frames[i]), j - i
            i = j


# --------------------------------------------------------------------------- the entry


def _check_decode_limits(s: NativeStream, lim: DecodeLimits, sel: np.ndarray, *,
                         streaming: bool) -> None:
    """The Python decoder's limit checks, on the counts libsmsh read, in its order."""
    want = np.unique(sel)
    clusters = s.clusters()
    labels = s.labels
    g = s.ghost()
    if g is not None:
        # the full mesh (one detail transfer at a time: what libsmsh holds), then the
        # inner stream for the frames it decodes (the detail key-frames' rest poses too)
        check_ghost_limits(s.n_vertices, min(want.size, 1) if streaming else want.size, lim)
        inner_sel = want if streaming else np.union1d(want, g.details)
        params = SimpleNamespace(n_vertices=g.vertices, n_frames=s.n_frames, n_faces=g.faces)
    else:
        inner_sel = want
        params = SimpleNamespace(n_vertices=s.n_vertices, n_frames=s.n_frames,
                                 n_faces=s.n_faces)
    check_limits(SimpleNamespace(params=params, labels=labels, clusters=clusters), lim,
                 inner_sel, 1, streaming=streaming)


def decode(data, *, frames=None, progress=False, limits: DecodeLimits | None = None,
           max_vertices: int | None = None, max_memory: int | str | None = None
           ) -> Animation:
    """Decode a stream with libsmsh: :func:`spectramesh.codec.decode`'s parameters (but
    ``workers``: one thread), result and errors; ``progress`` counts the clusters as they
    are done.

    Raises
    ------
    UsageError
        Also when libsmsh is not available (saying how to build it).
    """
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    with NativeStream(data) as s:
        sel = frame_selection(frames, s.n_frames)
        if sel.size == 0:
            raise errors.UsageError("no frame selected")
        _check_decode_limits(s, lim, sel, streaming=False)
        faces = s.faces()  # first, as the Python Decoder: a damaged CONNECTIVITY says so
        want = np.unique(sel)
        out = np.empty((want.size, s.n_vertices, 3))
        runs = list(s.runs(want))
        labels = s.labels
        last = {int(labels[f]): i for i, (f, _) in enumerate(runs)}  # a cluster's last run
        bar = progress_bar(progress, "decode", len(last))
        at = 0
        for i, (first, count) in enumerate(runs):
            out[at:at + count] = s.frames(first, count)
            at += count
            if bar and last[int(labels[first])] == i:
                bar.update()
        if bar:
            bar.close()
        times = s.times
        X = out if np.array_equal(want, sel) else out[np.searchsorted(want, sel)]
        _check_finite(X, s.is_ghost)
        return Animation(X, faces, times=None if times is None else times[sel], fps=s.fps,
                         name=s.name)


def decode_frames(data, frames=None, *, limits: DecodeLimits | None = None,
                  max_vertices: int | None = None, max_memory: int | str | None = None
                  ) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(index, (V,3) float64)`` frame by frame with libsmsh, as
    :func:`spectramesh.codec.decode_frames` does with one cluster state (libsmsh keeps
    the last cluster's): memory one cluster's state and one frame."""
    lim = resolve_limits(limits, max_vertices=max_vertices, max_memory=max_memory)
    with NativeStream(data) as s:
        sel = frame_selection(frames, s.n_frames)
        _check_decode_limits(s, lim, sel, streaming=True)
        if sel.size:
            s.faces()  # first, as the Python Decoder
        for f in sel.tolist():  # one frame per call: the handle keeps the cluster's state
            X = s.frames(f, 1)[0]
            _check_finite(X, s.is_ghost)
            yield f, X


def _check_finite(X: np.ndarray, ghost: bool) -> None:
    if not np.isfinite(X).all():
        raise errors.CorruptStreamError("the stream decodes to non-finite positions",
                                        section="GHOST" if ghost else "MOTION")
