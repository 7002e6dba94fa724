"""glTF 2.0 (``.glb`` / ``.gltf``): skinned and morph-target animation baked to positions.

Reading
-------
:func:`read_gltf` bakes one clip to per-frame vertex positions in world space, as a
spec-conforming viewer (three.js, Blender) shows them:

- The node hierarchy is evaluated at every sample time (TRS or matrix nodes; animated
  translation / rotation / scale / weights; LINEAR, STEP and CUBICSPLINE samplers;
  rotations by shortest-path slerp, normalised).
- Morph targets are added first (``POSITION`` deltas weighted by the animated weights,
  else ``node.weights``, else ``mesh.weights``), then linear blend skinning with joint
  matrices ``global(joint) @ inverseBindMatrix``. A skinned mesh ignores its own node's
  transform (glTF 2.0, section 3.7.3.3); an unskinned one is placed by its node's global
  transform.
- The clip is sampled at ``t0 + i / fps`` over its key range ``[t0, t1]`` (all its
  samplers' inputs), the end included when it falls on the grid. Sample times are
  rounded to float32, the precision glTF stores key times in, before a key segment is
  looked up, so a sample that lands on a key takes that key's value exactly.
- All triangle primitives of the chosen mesh node are concatenated, in order, vertex
  indices offset. Strips and fans become triangle lists; points and lines are refused.
  Non-indexed primitives get faces ``0..n-1``.

Writing
-------
:func:`write_gltf` stores frame 0 as the base positions and frame ``f`` (``f >= 1``) as
morph target ``f - 1`` holding ``X_f - X_0`` in float32, with one STEP ``weights``
channel that shows target ``f - 1`` alone at time ``t_f``. Reading it back at the same
frame rate gives the frames to float32 precision.
"""

from __future__ import annotations

import base64
import binascii
import errno
import json
import math
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
import scipy.sparse
from scipy.spatial.transform import Rotation

from .._version import __version__
from ..animation import Animation
from ..errors import InputError, UnreadableFileError

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

_COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

# Geometry stored in ways this reader does not decode.
_UNSUPPORTED_EXTENSIONS = ("KHR_draco_mesh_compression", "EXT_meshopt_compression")

_MODE_TRIANGLES, _MODE_STRIP, _MODE_FAN = 4, 5, 6

# Bounds on what a file may make the reader allocate.
_MAX_FRAMES = 1_000_000
_MAX_ZERO_ACCESSOR = 1 << 28  # elements of an accessor without a bufferView

#: The vendor extension that carries a ``.smsh`` stream beside a plain mesh
#: (docs/gltf-extension.md).
SMSH_EXTENSION = "SMSH_vertex_animation"

# The writer stores morph weights densely up to this many values, sparse above.
_DENSE_WEIGHTS_MAX = 1 << 20
_MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP"}


# =========================================================================== reading


def read_gltf(
    path,
    *,
    animation: str | int | None = None,
    fps: float = 30.0,
    weld: bool = False,
    mesh=None,
    node: str | int | None = None,
    **_ignored,
) -> Animation:
    """Read a ``.glb`` / ``.gltf`` file and bake one animation clip to vertex positions.

    Parameters
    ----------
    path : path-like
        A glTF 2.0 binary (``.glb``) or JSON (``.gltf``) file; external ``.bin`` buffers
        are looked up beside it.
    animation : str or int, optional
        The clip to bake, by name or index (a string of digits that is no clip's name is
        read as an index). Default: the first clip. A file without clips gives one frame,
        the mesh at rest.
    fps : float
        Sampling rate of the bake, frames per second.
    weld : bool
        Merge vertices that have the same rest position, skin (joints and weights) and
        morph-target deltas, bit for bit, so that they coincide in every frame (UV and
        normal seams of the authored mesh). Welded vertices come in first-occurrence
        order; ``extras['authored_to_welded']`` ``(n_authored,) int64`` maps authored
        indices to welded ones.
    mesh : optional
        Ignored: the point-cache option (the file that gives the faces) that the CLI and
        :func:`spectramesh.io.read` pass to every reader.
    node : str or int, optional
        The mesh node to bake: a node index, or a node or mesh name; ``"all"`` bakes every
        mesh node of the scene into one mesh (in scene order; welding never merges
        across nodes). Default: the first mesh node (scene order) that is skinned, else
        the first whose morph weights or transform the clip animates, else the first
        mesh node.

    Returns
    -------
    Animation
        ``vertices (F, V, 3) float64`` in world space, ``faces (T, 3) int64``,
        ``times (F,)`` in seconds, ``fps``, ``name`` = the clip name (else the file stem).

    Raises
    ------
    UnreadableFileError
        The file is missing, truncated, not glTF 2.0, or refers to data it lacks.
    InputError
        The clip or node asked for does not exist; the mesh is not made of triangles.
    """
    path = Path(path)
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"fps must be a positive number, got {fps!r}") from None
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    doc = _Document(path)
    try:
        return _read(doc, animation, fps, weld, node)
    except (TypeError, AttributeError, KeyError, IndexError) as exc:
        # A field of the wrong JSON type that no explicit check caught: still a bad file.
        raise UnreadableFileError(
            f"{path}: malformed glTF ({type(exc).__name__}: {exc})"
        ) from exc


def _read(doc: _Document, animation, fps: float, weld: bool, node) -> Animation:
    path, g = doc.path, doc.gltf
    clip_index = _clip_index(g, animation, path)
    clip = doc.item(g.animations, clip_index, "animation") if clip_index is not None else None
    channels = doc.channels(clip) if clip is not None else []

    if channels:
        t0 = min(float(c.keys[0]) for c in channels)
        t1 = max(float(c.keys[-1]) for c in channels)
        # Tolerance: key times are float32, so (t1 - t0) * fps lands a hair below an integer.
        n = int(math.floor((t1 - t0) * fps + 1e-3)) + 1
        if n > _MAX_FRAMES:
            raise InputError(
                f"{path}: the clip spans {t1 - t0:g} s, {n} frames at {fps:g} fps; "
                "ask for a lower fps"
            )
        times = t0 + np.arange(n, dtype=np.float64) / fps
    else:
        times = np.zeros(1)

    nodes = _pick_nodes(doc, node, channels)
    poses = _Poses(doc, channels, times)
    # Huge (finite) numbers in a file can overflow; Animation then reports NonFiniteError.
    with np.errstate(over="ignore", invalid="ignore"):
        parts = [_bake_node(doc, node, poses, weld) for node in nodes]

    X = np.concatenate([p.X for p in parts], axis=1)
    offsets = np.cumsum([0] + [p.X.shape[1] for p in parts[:-1]])
    faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)])
    extras = {}
    if weld:
        keys = [
            np.c_[np.full(p.X.shape[1], i, dtype=np.float64), p.weld_key]
            if len(parts) > 1
            else p.weld_key
            for i, p in enumerate(parts)
        ]
        width = max(k.shape[1] for k in keys)
        key = np.concatenate([np.pad(k, ((0, 0), (0, width - k.shape[1]))) for k in keys])
        a2w, first = _first_occurrence_groups(key)
        X = X[:, first]
        faces = a2w[faces]
        extras["authored_to_welded"] = a2w

    if clip is not None and clip.name and isinstance(clip.name, str):
        name = clip.name
    else:
        name = path.stem
    return Animation(
        X, faces, times=times, fps=fps if channels else None, name=name, extras=extras
    )


def _clip_index(g: pygltflib.GLTF2, animation, path: Path) -> int | None:
    clips = g.animations or []
    names = [c.name if c is not None and c.name else f"#{i}" for i, c in enumerate(clips)]
    if animation is None:
        return 0 if clips else None
    if not clips:
        raise InputError(f"{path}: has no animations (asked for {animation!r})")
    if isinstance(animation, str):
        if animation in names:
            return names.index(animation)
        if animation.strip().isdigit():
            animation = int(animation)
        else:
            raise InputError(
                f"{path}: no animation named {animation!r}; available: {', '.join(names)}"
            )
    if isinstance(animation, int | np.integer) and not isinstance(animation, bool):
        if 0 <= animation < len(clips):
            return int(animation)
        raise InputError(
            f"{path}: animation index {animation} out of range; "
            f"{len(clips)} animations: {', '.join(names)}"
        )
    raise InputError(f"animation must be a clip name or index, got {animation!r}")


# --------------------------------------------------------------------------- document


class _Document:
    """A parsed glTF file: the pygltflib object, its buffers, decoded accessors."""

    def __init__(self, path: Path):
        self.path = path
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise UnreadableFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
        blob = None
        if data[:4] == _GLB_MAGIC:
            text, blob = _split_glb(data, path)
        else:
            if str(path).lower().endswith(".glb"):
                raise UnreadableFileError(f"{path}: not a GLB file (no 'glTF' magic)")
            try:
                text = data.decode("utf-8-sig")
            except UnicodeDecodeError:
                raise UnreadableFileError(f"{path}: not a glTF file (not UTF-8 JSON)") from None
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise UnreadableFileError(f"{path}: bad glTF JSON ({exc})") from None
        if not isinstance(raw, dict) or not isinstance(raw.get("asset"), dict):
            raise UnreadableFileError(f"{path}: not glTF (the JSON has no 'asset' object)")
        version = str(raw["asset"].get("version", ""))
        if not version.startswith("2."):
            raise UnreadableFileError(f"{path}: glTF version {version!r}; only 2.x is read")
        try:
            self.gltf = pygltflib.GLTF2.from_json(text, infer_missing=True)
        except Exception as exc:  # pygltflib's dataclass decoding raises many kinds
            raise UnreadableFileError(f"{path}: malformed glTF JSON ({exc})") from None
        required = set(self.gltf.extensionsRequired or []) | set(self.gltf.extensionsUsed or [])
        for ext in _UNSUPPORTED_EXTENSIONS:
            if ext in required:
                raise UnreadableFileError(
                    f"{path}: uses {ext}, which this reader does not decode; "
                    "re-export the file without compression"
                )
        self.raw = raw  # pygltflib drops a few fields (node.weights): read those here
        self._glb_blob = blob
        self._buffers: dict[int, bytes] = {}
        self._accessors: dict[int, np.ndarray] = {}

    def fail(self, message: str) -> UnreadableFileError:
        return UnreadableFileError(f"{self.path}: {message}")

    def item(self, items, index, what: str):
        """Return ``items[index]``, or raise a clear error for a dangling index."""
        if not isinstance(index, int) or isinstance(index, bool) or not items or not (
            0 <= index < len(items)
        ):
            n = len(items) if items else 0
            raise self.fail(f"{what} index {index!r} out of range (the file has {n})")
        if items[index] is None:
            raise self.fail(f"{what} {index} is null")
        return items[index]

    def size(self, value, what: str, default: int | None = 0) -> int | None:
        """Return ``value`` checked to be a non-negative integer (``default`` when absent)."""
        if value is None:
            return default
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise self.fail(f"{what} must be a non-negative integer, got {value!r}")
        return value

    def buffer(self, index: int) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        buf = self.item(self.gltf.buffers, index, "buffer")
        uri = buf.uri
        if uri is None:
            if index != 0 or self._glb_blob is None:
                raise self.fail(f"buffer {index} has no uri and there is no GLB binary chunk")
            data = self._glb_blob
        elif uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            if not head.endswith(";base64"):
                raise self.fail(f"buffer {index}: only base64 data URIs are supported")
            try:
                data = base64.b64decode(payload, validate=False)
            except (binascii.Error, ValueError) as exc:
                raise self.fail(f"buffer {index}: bad base64 data ({exc})") from None
        else:
            data = self.external(index, uri)
        length = self.size(buf.byteLength, f"buffer {index} byteLength")
        if len(data) < length:
            raise self.fail(
                f"buffer {index} is truncated: {len(data)} bytes, byteLength says {length}"
            )
        self._buffers[index] = data
        return data

    def external(self, index: int, uri: str) -> bytes:
        """The bytes of a buffer in a file beside the glTF.

        An untrusted glTF must not make the reader open anything else: a URI with a
        scheme (``http:``, ``file:``), an absolute path, a path out of the glTF's folder
        and anything but a regular file (``/dev/zero``, a FIFO) are refused.
        """
        rel = urllib.parse.unquote(uri)
        parsed = urllib.parse.urlsplit(uri)
        folder = self.path.parent.resolve()
        try:
            file = (folder / rel).resolve()
        except (OSError, ValueError):  # a name no file can have (NUL, too long, a loop)
            raise self.fail(f"buffer {index} refers to {_short(uri)}, which is not a file "
                            "name") from None
        if parsed.scheme or Path(rel).is_absolute() or folder not in (file, *file.parents):
            raise self.fail(f"buffer {index} refers to {_short(uri)}: buffers are read only "
                            "from files in the glTF's folder")
        try:
            if not file.is_file():
                raise FileNotFoundError(uri)
            return file.read_bytes()
        except FileNotFoundError:
            raise self.fail(f"buffer {index} refers to {_short(uri)}, which is missing") \
                from None
        except OSError as exc:
            # the file's own content named something no file can be (a name too long, a
            # path through a non-folder): a bad glTF, not a fault of this machine
            if exc.errno in (errno.ENAMETOOLONG, errno.ENOTDIR, errno.EINVAL, errno.ELOOP):
                raise self.fail(f"buffer {index} refers to {_short(uri)}, which is not a "
                                f"file name ({errno.errorcode.get(exc.errno, exc.errno)})") \
                    from None
            raise

    def view(self, index: int) -> tuple[memoryview, int | None]:
        """Return the bytes of bufferView ``index`` and its byteStride."""
        bv = self.item(self.gltf.bufferViews, index, "bufferView")
        data = self.buffer(bv.buffer)
        start = self.size(bv.byteOffset, f"bufferView {index} byteOffset")
        length = self.size(bv.byteLength, f"bufferView {index} byteLength")
        stride = self.size(bv.byteStride, f"bufferView {index} byteStride", None)
        if start + length > len(data):
            raise self.fail(
                f"bufferView {index} (bytes {start}..{start + length}) lies outside buffer "
                f"{bv.buffer} ({len(data)} bytes)"
            )
        return memoryview(data)[start : start + length], stride

    def accessor(self, index: int) -> np.ndarray:
        """Return accessor ``index`` as ``(count, components)``: float64 where the data
        are float or normalized, else the integer type as stored. Cached."""
        acc = self.item(self.gltf.accessors, index, "accessor")
        if index in self._accessors:
            return self._accessors[index]
        dtype = _COMPONENT_DTYPES.get(acc.componentType)
        ncomp = _TYPE_SIZES.get(acc.type)
        if dtype is None or ncomp is None:
            raise self.fail(
                f"accessor {index}: unknown componentType {acc.componentType} or type {acc.type}"
            )
        if acc.type in ("MAT2", "MAT3") and dtype.itemsize < 4:
            raise self.fail(f"accessor {index}: padded {acc.type} of 1- or 2-byte components")
        count = self.size(acc.count, f"accessor {index} count", None)
        if count is None:
            raise self.fail(f"accessor {index} has no count")
        if acc.bufferView is None:
            if count * ncomp > _MAX_ZERO_ACCESSOR:
                raise self.fail(f"accessor {index}: implausibly large ({count} x {acc.type})")
            out = np.zeros((count, ncomp), dtype=dtype)
        else:
            data, stride = self.view(acc.bufferView)
            elem = dtype.itemsize * ncomp
            stride = stride or elem
            offset = self.size(acc.byteOffset, f"accessor {index} byteOffset")
            if stride < elem:
                raise self.fail(f"accessor {index}: byteStride {stride} < element size {elem}")
            end = offset + (count - 1) * stride + elem if count else offset
            if end > len(data):
                raise self.fail(
                    f"accessor {index} ({count} x {acc.type}) needs {end} bytes of bufferView "
                    f"{acc.bufferView}, which has {len(data)}"
                )
            out = np.ndarray(
                (count, ncomp), dtype=dtype, buffer=data, offset=offset,
                strides=(stride, dtype.itemsize),
            ).copy()
        if acc.sparse is not None:
            out = self._apply_sparse(index, acc, out, ncomp)
        if out.dtype.kind == "f":
            if not np.all(np.isfinite(out)):  # before widening: a signalling NaN warns
                raise self.fail(f"accessor {index} holds NaN or Inf")
            out = out.astype(np.float64)
        elif acc.normalized:
            info = np.iinfo(out.dtype)
            if info.min < 0:
                out = np.maximum(out / float(info.max), -1.0)
            else:
                out = out / float(info.max)
        self._accessors[index] = out
        return out

    def _apply_sparse(self, index, acc, out, ncomp) -> np.ndarray:
        sp = acc.sparse
        k = self.size(sp.count, f"accessor {index} sparse count")
        if k == 0:
            return out
        if sp.indices is None or sp.values is None:
            raise self.fail(f"accessor {index}: sparse without indices or values")
        idx_dtype = _COMPONENT_DTYPES.get(sp.indices.componentType)
        if idx_dtype is None or idx_dtype.kind != "u":
            raise self.fail(f"accessor {index}: bad sparse index type")
        parts = []
        for what, dtype, n, offset, view in (
            ("indices", idx_dtype, 1, sp.indices.byteOffset, sp.indices.bufferView),
            ("values", out.dtype, ncomp, sp.values.byteOffset, sp.values.bufferView),
        ):
            offset = self.size(offset, f"accessor {index} sparse {what} byteOffset")
            data, _ = self.view(view)
            if offset + k * n * dtype.itemsize > len(data):
                raise self.fail(f"accessor {index}: sparse {what} run past their bufferView")
            parts.append(np.frombuffer(data, dtype=dtype, count=k * n, offset=offset))
        where, values = parts
        if where.size and int(where.max()) >= out.shape[0]:
            raise self.fail(f"accessor {index}: sparse index {int(where.max())} out of range")
        out = out.copy()
        out[where.astype(np.int64)] = values.reshape(k, ncomp)
        return out

    def channels(self, clip) -> list[_Channel]:
        """The usable channels of ``clip`` (node targets, known paths), with key data."""
        out = []
        for ch in clip.channels or []:
            target = ch.target if ch is not None else None
            if target is None or target.node is None or target.path not in (
                "translation", "rotation", "scale", "weights",
            ):
                continue  # e.g. KHR_animation_pointer targets: nothing geometric we bake
            self.item(self.gltf.nodes, target.node, "node")
            smp = self.item(clip.samplers, ch.sampler, "animation sampler")
            interp = smp.interpolation or "LINEAR"
            if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise self.fail(f"unknown animation interpolation {interp!r}")
            keys = self.accessor(smp.input)
            if keys.shape[1] != 1 or keys.shape[0] == 0 or keys.dtype.kind != "f":
                raise self.fail(f"animation sampler input accessor {smp.input} is not float times")
            keys = keys[:, 0]
            if not np.all(np.isfinite(keys)) or np.any(np.diff(keys) < 0):
                raise self.fail(f"animation key times (accessor {smp.input}) are not increasing")
            values = self.accessor(smp.output).astype(np.float64)
            per_key = 3 if interp == "CUBICSPLINE" else 1
            if values.shape[0] % (per_key * keys.shape[0]):
                raise self.fail(
                    f"animation sampler output accessor {smp.output} has {values.shape[0]} "
                    f"values for {keys.shape[0]} keys"
                )
            width = values.shape[0] * values.shape[1] // (per_key * keys.shape[0])
            values = values.reshape(keys.shape[0], per_key, width)
            out.append(_Channel(target.node, target.path, interp, keys, values))
        return out


def _split_glb(data: bytes, path: Path) -> tuple[str, bytes | None]:
    """Return the JSON text and the BIN chunk of a GLB container, checking its framing."""
    if len(data) < 20:
        raise UnreadableFileError(f"{path}: truncated GLB ({len(data)} bytes)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise UnreadableFileError(f"{path}: GLB container version {version}; only 2 is read")
    if length > len(data):
        raise UnreadableFileError(
            f"{path}: truncated GLB: the header says {length} bytes, the file has {len(data)}"
        )
    pos, text, blob = 12, None, None
    while pos < length:
        if pos + 8 > length:
            raise UnreadableFileError(f"{path}: truncated GLB chunk header at byte {pos}")
        size, kind = struct.unpack_from("<II", data, pos)
        pos += 8
        if pos + size > length:
            raise UnreadableFileError(
                f"{path}: truncated GLB: a chunk of {size} bytes at byte {pos} runs past the end"
            )
        chunk = data[pos : pos + size]
        if text is None:
            if kind != _CHUNK_JSON:
                raise UnreadableFileError(f"{path}: the first GLB chunk is not JSON")
            try:
                text = chunk.decode("utf-8")
            except UnicodeDecodeError:
                raise UnreadableFileError(f"{path}: the GLB JSON chunk is not UTF-8") from None
        elif kind == _CHUNK_BIN and blob is None:
            blob = chunk
        pos += size  # chunks of unknown type are skipped, as the spec says
    if text is None:
        raise UnreadableFileError(f"{path}: GLB without a JSON chunk")
    return text, blob


# --------------------------------------------------------------------------- sampling


@dataclass
class _Channel:
    node: int
    path: str
    interpolation: str
    keys: np.ndarray  # (K,) float64 (float32 values)
    values: np.ndarray  # (K, 1 or 3, width): [in-tangent, value, out-tangent] for cubic

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Return ``(F, width)`` values at times ``t (F,)``, clamped to the key range."""
        keys, K = self.keys, self.keys.shape[0]
        # Look keys up with times rounded to float32, the precision the keys are stored in.
        t = t.astype(np.float32).astype(np.float64)
        k0 = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, K - 1)
        k1 = np.minimum(k0 + 1, K - 1)
        cubic = self.interpolation == "CUBICSPLINE"
        v = self.values[:, 1] if cubic else self.values[:, 0]
        if self.interpolation == "STEP" or K == 1:
            return v[k0]
        dt = keys[k1] - keys[k0]
        s = np.clip(np.divide(t - keys[k0], dt, out=np.zeros_like(t), where=dt > 0), 0.0, 1.0)
        if cubic:
            s2, s3 = s * s, s * s * s
            h00, h10 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s
            h01, h11 = -2 * s3 + 3 * s2, s3 - s2
            out = (
                h00[:, None] * v[k0]
                + (h10 * dt)[:, None] * self.values[k0, 2]
                + h01[:, None] * v[k1]
                + (h11 * dt)[:, None] * self.values[k1, 0]
            )
            if self.path == "rotation":
                out /= np.linalg.norm(out, axis=1, keepdims=True)
            return out
        if self.path == "rotation":
            return _slerp(v[k0], v[k1], s)
        return v[k0] + s[:, None] * (v[k1] - v[k0])


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of unit quaternions ``(F, 4)``, normalised.

    Written out (not scipy's ``Slerp``) because it runs per sample on arbitrary key pairs,
    with the same near-parallel fallback to a normalised lerp that three.js uses.
    """
    cos = np.sum(q0 * q1, axis=1)
    sign = np.where(cos < 0, -1.0, 1.0)
    cos = np.abs(cos)
    sin = np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    near = sin <= np.finfo(np.float64).eps ** 0.5
    angle = np.arctan2(sin, cos)
    safe = np.where(near, 1.0, sin)
    w0 = np.where(near, 1.0 - s, np.sin((1.0 - s) * angle) / safe)
    w1 = np.where(near, s, np.sin(s * angle) / safe) * sign
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


class _Poses:
    """Global node matrices ``(F, 4, 4)`` at the sample times, computed on request."""

    def __init__(self, doc: _Document, channels: list[_Channel], times: np.ndarray):
        self.doc, self.times = doc, times
        nodes = doc.gltf.nodes or []
        self.parent = np.full(len(nodes), -1, dtype=np.int64)
        for i, node in enumerate(nodes):
            for c in node.children or []:
                doc.item(nodes, c, "node")
                if self.parent[c] != -1 or c == i:
                    raise doc.fail(f"node {c} has several parents (the node tree has a cycle)")
                self.parent[c] = i
        self.by_node: dict[int, dict[str, _Channel]] = {}
        for ch in channels:
            self.by_node.setdefault(ch.node, {})[ch.path] = ch
        self._global: dict[int, np.ndarray] = {}

    def animated(self, node: int) -> bool:
        """Whether the clip moves ``node`` or one of its ancestors."""
        seen = 0
        while node >= 0:
            if set(self.by_node.get(node, {})) - {"weights"}:
                return True
            node = int(self.parent[node])
            seen += 1
            if seen > self.parent.shape[0]:
                raise self.doc.fail("the node tree has a cycle")
        return False

    def local(self, i: int) -> np.ndarray:
        node = self.doc.gltf.nodes[i]
        F = self.times.shape[0]
        chans = {k: v for k, v in self.by_node.get(i, {}).items() if k != "weights"}
        if node.matrix is not None and not chans:
            M = np.asarray(node.matrix, dtype=np.float64)
            if M.shape != (16,):
                raise self.doc.fail(f"node {i}: matrix must have 16 numbers")
            return np.broadcast_to(M.reshape(4, 4).T, (F, 4, 4))  # column-major in glTF
        if node.matrix is not None:
            # The spec forbids animating a matrix node; viewers decompose it, so do we.
            M = np.asarray(node.matrix, dtype=np.float64)
            if M.shape != (16,) or np.any(np.linalg.norm(M.reshape(4, 4)[:3, :3], axis=1) == 0):
                raise self.doc.fail(f"node {i}: animated, with a bad or singular matrix")
            T0, R0, S0 = _decompose(M.reshape(4, 4).T)
        else:
            T0 = np.asarray(node.translation if node.translation is not None else [0, 0, 0], float)
            R0 = np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], float)
            S0 = np.asarray(node.scale if node.scale is not None else [1, 1, 1], float)
        trs = []
        for key, default, width in (("translation", T0, 3), ("rotation", R0, 4),
                                    ("scale", S0, 3)):
            if default.shape != (width,):
                raise self.doc.fail(f"node {i}: {key} must have {width} numbers")
            if key in chans:
                value = chans[key].sample(self.times)
                if value.shape[1] != width:
                    raise self.doc.fail(f"node {i}: animated {key} has width {value.shape[1]}")
            else:
                value = np.broadcast_to(default, (F, width))
            trs.append(value)
        T, R, S = trs
        try:
            rot = Rotation.from_quat(R).as_matrix()
        except ValueError:
            raise self.doc.fail(f"node {i}: a rotation quaternion has zero length") from None
        M = np.zeros((F, 4, 4))
        M[:, :3, :3] = rot * S[:, None, :]
        M[:, :3, 3] = T
        M[:, 3, 3] = 1.0
        return M

    def global_matrix(self, i: int) -> np.ndarray:
        if i not in self._global:
            chain = []
            node = i
            while node >= 0 and node not in self._global:
                chain.append(node)
                node = int(self.parent[node])
            G = self._global[node] if node >= 0 else None
            for n in reversed(chain):
                L = self.local(n)
                G = L if G is None else G @ L
                self._global[n] = G
        return self._global[i]

    def weights(self, i: int, n_targets: int) -> np.ndarray:
        """Morph weights ``(F, n_targets)`` of the mesh on node ``i``."""
        node = self.doc.gltf.nodes[i]
        F = self.times.shape[0]
        ch = self.by_node.get(i, {}).get("weights")
        if ch is not None:
            w = ch.sample(self.times)
        else:
            mesh = self.doc.gltf.meshes[node.mesh]
            raw_nodes = self.doc.raw.get("nodes") or []
            node_weights = raw_nodes[i].get("weights") if isinstance(raw_nodes[i], dict) else None
            default = node_weights or mesh.weights or [0.0] * n_targets
            w = np.asarray(default, dtype=np.float64).reshape(1, -1).repeat(F, axis=0)
        if w.shape[1] != n_targets:
            raise self.doc.fail(
                f"node {i}: {w.shape[1]} morph weights for {n_targets} morph targets"
            )
        return w


def _decompose(M: np.ndarray):
    """Return translation, rotation (xyzw) and scale of an affine matrix ``(4, 4)``."""
    A = M[:3, :3]
    S = np.linalg.norm(A, axis=0)
    if np.linalg.det(A) < 0:
        S[0] = -S[0]
    R = A / np.where(S == 0, 1.0, S)
    return M[:3, 3].copy(), Rotation.from_matrix(R).as_quat(), S


# --------------------------------------------------------------------------- baking


def _scene_mesh_nodes(doc: _Document) -> list[int]:
    """Mesh nodes of the default scene in depth-first order (all nodes without a scene)."""
    g = doc.gltf
    nodes = g.nodes or []
    if g.scenes:
        scene = doc.item(g.scenes, g.scene if g.scene is not None else 0, "scene")
        roots = list(scene.nodes or [])
    else:
        children = {c for n in nodes for c in (n.children or [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    order, stack, seen = [], list(reversed(roots)), set()
    while stack:
        i = stack.pop()
        node = doc.item(nodes, i, "node")
        if i in seen:
            raise doc.fail(f"node {i} is reached twice from the scene (a cycle)")
        seen.add(i)
        if node.mesh is not None:
            order.append(i)
        stack.extend(reversed(node.children or []))
    return order


def _pick_nodes(doc: _Document, pick, channels: list[_Channel]) -> list[int]:
    g = doc.gltf
    candidates = _scene_mesh_nodes(doc)
    if not candidates:
        raise InputError(f"{doc.path}: no mesh in the scene")
    if pick is None:
        for i in candidates:
            if g.nodes[i].skin is not None:
                return [i]
        weighted = {c.node for c in channels if c.path == "weights"}
        poses = _Poses(doc, channels, np.zeros(1))
        for i in candidates:
            if i in weighted or poses.animated(i):
                return [i]
        return [candidates[0]]
    if isinstance(pick, str) and pick == "all":
        return candidates
    if isinstance(pick, int | np.integer) and not isinstance(pick, bool):
        if int(pick) in candidates:
            return [int(pick)]
    elif isinstance(pick, str):
        for i in candidates:
            node = g.nodes[i]
            if pick in (node.name, doc.item(g.meshes, node.mesh, "mesh").name):
                return [i]
    labels = [
        f"{i} ({g.nodes[i].name or g.meshes[g.nodes[i].mesh].name or 'unnamed'})"
        for i in candidates
    ]
    raise InputError(
        f"{doc.path}: no mesh node {pick!r}; mesh nodes: {', '.join(labels)} (or 'all')"
    )


@dataclass
class _Part:
    X: np.ndarray  # (F, V, 3)
    faces: np.ndarray  # (T, 3) int64
    weld_key: np.ndarray | None  # (V, k) float64


def _bake_node(doc: _Document, i: int, poses: _Poses, weld: bool) -> _Part:
    g = doc.gltf
    node = g.nodes[i]
    mesh = doc.item(g.meshes, node.mesh, "mesh")
    prims = mesh.primitives or []
    if not prims:
        raise doc.fail(f"mesh {node.mesh} has no primitives")
    skin = doc.item(g.skins, node.skin, "skin") if node.skin is not None else None

    positions, faces, deltas, joints, wts = [], [], [], [], []
    offset = 0
    n_targets = len(prims[0].targets or [])
    for p, prim in enumerate(prims):
        if prim.extensions and any(e in prim.extensions for e in _UNSUPPORTED_EXTENSIONS):
            raise doc.fail(f"mesh {node.mesh} primitive {p} is compressed (unsupported)")
        attrs = prim.attributes
        if _attr(attrs, "POSITION") is None:
            raise doc.fail(f"mesh {node.mesh} primitive {p} has no POSITION")
        P = doc.accessor(_attr(attrs, "POSITION"))
        if P.shape[1] != 3 or P.dtype.kind != "f":
            raise doc.fail(f"POSITION accessor {_attr(attrs, 'POSITION')} is not VEC3 float")
        n = P.shape[0]
        positions.append(P)
        faces.append(_triangles(doc, prim, n, node.mesh, p) + offset)
        offset += n
        targets = prim.targets or []
        if len(targets) != n_targets:
            raise doc.fail(f"mesh {node.mesh}: primitives have different morph target counts")
        D = np.zeros((n_targets, n, 3))
        for k, target in enumerate(targets):
            a = _attr(target, "POSITION")
            if a is not None:
                d = doc.accessor(a)
                if d.shape != (n, 3):
                    raise doc.fail(f"morph target accessor {a} has shape {d.shape}, not ({n}, 3)")
                D[k] = d
        deltas.append(D)
        if skin is not None:
            j, w = _skin_attributes(doc, attrs, n, len(skin.joints or []))
            joints.append(j)
            wts.append(w)

    P = np.concatenate(positions)
    F_ = np.concatenate(faces)
    D = np.concatenate(deltas, axis=1)
    F = poses.times.shape[0]
    if n_targets:
        # Sparse product: written animations switch one target on per frame.
        W = scipy.sparse.csr_array(poses.weights(i, n_targets))
        X = P[None] + (W @ D.reshape(n_targets, -1)).reshape(F, *P.shape)
    else:
        X = np.broadcast_to(P, (F, *P.shape))

    key_parts = [P, D.transpose(1, 0, 2).reshape(P.shape[0], -1)]
    if skin is not None:
        width = max(j.shape[1] for j in joints)
        J = np.concatenate([np.pad(j, ((0, 0), (0, width - j.shape[1]))) for j in joints])
        Wt = np.concatenate([np.pad(w, ((0, 0), (0, width - w.shape[1]))) for w in wts])
        X = _skinned(doc, skin, poses, X, J, Wt)
        key_parts += [J.astype(np.float64), Wt]
    else:
        G = poses.global_matrix(i)
        X = np.einsum("fij,fvj->fvi", G[:, :3, :3], X) + G[:, None, :3, 3]
    key = np.concatenate(key_parts, axis=1) if weld else None
    return _Part(np.ascontiguousarray(X), F_, key)


def _triangles(doc: _Document, prim, n: int, mesh: int, p: int) -> np.ndarray:
    mode = _MODE_TRIANGLES if prim.mode is None else prim.mode
    if mode not in (_MODE_TRIANGLES, _MODE_STRIP, _MODE_FAN):
        raise InputError(
            f"{doc.path}: mesh {mesh} primitive {p} is {_MODE_NAMES.get(mode, mode)}, "
            "not triangles"
        )
    if prim.indices is not None:
        idx = doc.accessor(prim.indices)
        if idx.shape[1] != 1 or idx.dtype.kind != "u":
            raise doc.fail(f"index accessor {prim.indices} is not unsigned integer SCALAR")
        idx = idx[:, 0].astype(np.int64)
        if idx.size and int(idx.max()) >= n:
            raise doc.fail(
                f"index accessor {prim.indices} refers to vertex {int(idx.max())} of {n}"
            )
    else:
        idx = np.arange(n, dtype=np.int64)
    if mode == _MODE_TRIANGLES:
        if idx.size % 3:
            raise doc.fail(f"mesh {mesh} primitive {p}: {idx.size} indices, not a multiple of 3")
        return idx.reshape(-1, 3)
    m = max(idx.size - 2, 0)
    i = np.arange(m)
    if mode == _MODE_STRIP:
        # glTF 2.0, 3.7.2.1: triangle i is (v_i, v_{i+1+i%2}, v_{i+2-i%2}), keeping winding.
        return np.c_[idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]]
    return np.c_[idx[i + 1], idx[i + 2], np.full(m, idx[0] if idx.size else 0)]


def _skin_attributes(doc: _Document, attrs, n: int, n_joints: int):
    """Return ``joints (n, 4k) int64`` and ``weights (n, 4k) float64`` of a primitive."""
    joints, weights = [], []
    s, quantised = 0, False
    while True:
        ja, wa = _attr(attrs, f"JOINTS_{s}"), _attr(attrs, f"WEIGHTS_{s}")
        if ja is None and wa is None:
            break
        if ja is None or wa is None:
            raise doc.fail(f"JOINTS_{s} and WEIGHTS_{s} must come together")
        j, w = doc.accessor(ja), doc.accessor(wa)
        if j.shape != (n, 4) or w.shape != (n, 4) or j.dtype.kind != "u" or w.dtype.kind != "f":
            raise doc.fail(
                f"JOINTS_{s} / WEIGHTS_{s} must be ({n}, 4) unsigned integers / float or "
                "normalized weights"
            )
        joints.append(j.astype(np.int64))
        weights.append(w)
        quantised = quantised or doc.gltf.accessors[wa].componentType != 5126
        s += 1
    if not joints:
        raise doc.fail("a skinned mesh primitive has no JOINTS_0 / WEIGHTS_0")
    J, W = np.concatenate(joints, axis=1), np.concatenate(weights, axis=1)
    used = W != 0
    if np.any(J[used] >= n_joints):
        raise doc.fail(f"a vertex refers to joint {int(J[used].max())} of a {n_joints}-joint skin")
    J = np.where(used, J, 0)  # unused slots may hold any index; keep them harmless
    if quantised:
        # Normalized-integer weights only sum to 1 up to rounding; three.js renormalises.
        total = W.sum(axis=1, keepdims=True)
        W = np.divide(W, total, out=W.copy(), where=total > 0)
    return J, W


def _attr(attributes, name: str):
    """A primitive attribute's accessor index (pygltflib gives objects, or dicts for targets)."""
    if isinstance(attributes, dict):
        return attributes.get(name)
    return getattr(attributes, name, None)


def _skinned(doc, skin, poses: _Poses, X, J, W) -> np.ndarray:
    """Linear blend skinning of ``X (F, V, 3)``: ``sum_i w_i global(j_i) IBM(j_i) x``."""
    joints = list(skin.joints or [])
    if not joints:
        raise doc.fail("a skin has no joints")
    F = poses.times.shape[0]
    if skin.inverseBindMatrices is not None:
        ibm = doc.accessor(skin.inverseBindMatrices)
        if ibm.shape != (len(joints), 16):
            raise doc.fail(f"inverseBindMatrices accessor has shape {ibm.shape}")
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    else:
        ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
    for j in joints:
        doc.item(doc.gltf.nodes, j, "joint node")
    G = np.stack([poses.global_matrix(j) for j in joints], axis=1)  # (F, nj, 4, 4)
    A = (G @ ibm)[:, :, :3, :]  # (F, nj, 3, 4)
    V = X.shape[1]
    out = np.zeros((F, V, 3))
    # Chunk frames: the gathered per-vertex matrices are F * V * 12 floats per slot.
    step = max(1, (4 << 20) // max(V * 12, 1))
    for f0 in range(0, F, step):
        Xc = X[f0 : f0 + step]
        for s in range(J.shape[1]):
            w = W[:, s]
            if not np.any(w):
                continue
            M = A[f0 : f0 + step, J[:, s]]  # (f, V, 3, 4)
            y = np.einsum("fvij,fvj->fvi", M[..., :3], Xc) + M[..., 3]
            out[f0 : f0 + step] += w[None, :, None] * y
    return out


def _first_occurrence_groups(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group equal rows of ``key (n, k)``; return ``(n,) int64`` group ids numbered in order
    of first occurrence, and ``(groups,) int64`` the first row of each group."""
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return rank[inverse.reshape(-1)].astype(np.int64), first[order].astype(np.int64)


# =========================================================================== writing


def write_gltf(path, animation: Animation, *, file_name: str | None = None,
               embed_stream: bytes | None = None, **_ignored) -> None:
    """Write ``animation`` as glTF 2.0: binary (``.glb``) or JSON with an embedded buffer
    (``.gltf``), chosen by how ``file_name`` (default: ``path``) ends.

    One mesh whose base positions are frame 0 and one morph target per later frame
    (``X_f - X_0``, float32), driven by a STEP ``weights`` channel that shows frame ``f``
    at time ``t_f`` (``animation.frame_times()``). :func:`read_gltf` at the same fps gives
    the frames back to float32 precision.

    Parameters
    ----------
    path : path-like
        Output file.
    animation : Animation
        ``vertices (F, V, 3)``, ``faces (T, 3)``; frame times must increase.
    file_name : str, optional
        The file name that chooses the encoding, when ``path`` is a temporary one
        (:func:`spectramesh.io.write` writes to an unnamed file).
    embed_stream : bytes, optional
        A ``.smsh`` stream of the same mesh (same vertex order) to carry in a buffer view
        through the ``SMSH_vertex_animation`` extension (docs/gltf-extension.md): the mesh
        is then ``animation``'s one frame, the rest pose (the stream's decoded first
        frame), with no morph targets and no glTF animation; a viewer without the
        extension shows that pose.

    Raises
    ------
    InputError
        The frame times do not increase, or a coordinate does not fit float32;
        ``embed_stream`` with an animation of more than one frame.
    """
    if embed_stream is not None and animation.n_frames != 1:
        raise InputError(f"an embedded stream goes with the rest pose alone (one frame), "
                         f"not {animation.n_frames} frames")
    X = animation.vertices
    F, V = X.shape[0], X.shape[1]
    times = np.asarray(animation.frame_times(), dtype=np.float64).astype(np.float32)
    if F > 1 and np.any(np.diff(times) <= 0):
        raise InputError("glTF key times must increase strictly (as float32)")
    base = X[0].astype(np.float32)
    deltas = (X[1:] - base.astype(np.float64)).astype(np.float32)  # (F-1, V, 3)
    if not (np.all(np.isfinite(base)) and np.all(np.isfinite(deltas))):
        raise InputError("vertex coordinates overflow float32")
    indices = animation.faces.astype(np.uint32)

    blob = bytearray()
    views: list[pygltflib.BufferView] = []
    accessors: list[pygltflib.Accessor] = []

    def add_view(data: np.ndarray, target: int | None, stride: int | None = None) -> int:
        views.append(pygltflib.BufferView(
            buffer=0, byteOffset=len(blob), byteLength=data.nbytes, byteStride=stride,
            target=target))
        blob.extend(data.tobytes())
        blob.extend(b"\0" * (-len(blob) % 4))
        return len(views) - 1

    def add_accessor(view, ctype, count, kind, *, offset=0, lo=None, hi=None) -> int:
        accessors.append(pygltflib.Accessor(
            bufferView=view, byteOffset=offset, componentType=ctype, count=count, type=kind,
            min=lo, max=hi))
        return len(accessors) - 1

    idx_acc = add_accessor(add_view(indices, pygltflib.ELEMENT_ARRAY_BUFFER),
                           pygltflib.UNSIGNED_INT, indices.size, pygltflib.SCALAR,
                           lo=[int(indices.min())], hi=[int(indices.max())])
    pos_acc = add_accessor(add_view(base, pygltflib.ARRAY_BUFFER), pygltflib.FLOAT, V,
                           pygltflib.VEC3, lo=base.min(axis=0).tolist(),
                           hi=base.max(axis=0).tolist())
    targets, channels, samplers = [], [], []
    if F > 1:
        # Accessors sharing a vertex bufferView need an explicit byteStride (glTF 3.6.2.4).
        dview = add_view(deltas, pygltflib.ARRAY_BUFFER, stride=12)
        lo, hi = deltas.min(axis=1), deltas.max(axis=1)
        for f in range(F - 1):
            a = add_accessor(dview, pygltflib.FLOAT, V, pygltflib.VEC3, offset=f * V * 12,
                             lo=[float(x) for x in lo[f]], hi=[float(x) for x in hi[f]])
            targets.append({"POSITION": a})
        t_acc = add_accessor(add_view(times, None), pygltflib.FLOAT, F, pygltflib.SCALAR,
                             lo=[float(times[0])], hi=[float(times[-1])])
        n_weights = F * (F - 1)
        if n_weights <= _DENSE_WEIGHTS_MAX:
            weights = np.zeros((F, F - 1), dtype=np.float32)
            weights[np.arange(1, F), np.arange(F - 1)] = 1.0
            w_acc = add_accessor(add_view(weights, None), pygltflib.FLOAT, n_weights,
                                 pygltflib.SCALAR)
        else:
            # Long clips: the F x (F-1) one-hot weights grow as F^2; store them sparse.
            if n_weights >= 2**32:
                raise InputError(f"{F} frames are too many for a morph-target glTF")
            ones = (np.arange(1, F, dtype=np.uint64) * F - 1).astype(np.uint32)  # f(F-1)+f-1
            w_acc = add_accessor(None, pygltflib.FLOAT, n_weights, pygltflib.SCALAR,
                                 offset=None)
            accessors[w_acc].sparse = pygltflib.Sparse(
                count=F - 1,
                indices=pygltflib.AccessorSparseIndices(
                    bufferView=add_view(ones, None), componentType=pygltflib.UNSIGNED_INT),
                values=pygltflib.AccessorSparseValues(
                    bufferView=add_view(np.ones(F - 1, dtype=np.float32), None)),
            )
        samplers.append(pygltflib.AnimationSampler(input=t_acc, output=w_acc,
                                                   interpolation="STEP"))
        channels.append(pygltflib.AnimationChannel(
            sampler=0, target=pygltflib.AnimationChannelTarget(node=0, path="weights")))

    prim_ext = None
    if embed_stream is not None:
        # the stream's own view: no target (not vertex data), 4-byte aligned like the rest
        stream_view = add_view(np.frombuffer(bytes(embed_stream), dtype=np.uint8), None)
        prim_ext = {SMSH_EXTENSION: {"bufferView": stream_view, "restFrame": 0}}

    name = animation.name or "animation"
    g = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator=f"spectramesh {__version__}"),
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0, name=name)],
        meshes=[pygltflib.Mesh(
            name=name,
            primitives=[pygltflib.Primitive(
                attributes=pygltflib.Attributes(POSITION=pos_acc), indices=idx_acc,
                mode=pygltflib.TRIANGLES, targets=targets,
                extensions=prim_ext or {})],
            weights=[0.0] * (F - 1) if F > 1 else None,
            # three.js and Blender name morph targets / shape keys from this.
            extras={"targetNames": [f"frame_{f:05d}" for f in range(1, F)]} if F > 1 else {},
        )],
        accessors=accessors,
        bufferViews=views,
        buffers=[pygltflib.Buffer(byteLength=len(blob))],
        animations=[pygltflib.Animation(name=name, channels=channels, samplers=samplers)]
        if F > 1 else [],
        # used, not required: a viewer without it shows the rest pose
        extensionsUsed=[SMSH_EXTENSION] if embed_stream is not None else [],
    )
    if str(file_name if file_name is not None else path).lower().endswith(".gltf"):
        g.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(
            bytes(blob)).decode("ascii")
        Path(path).write_text(g.gltf_to_json(), encoding="utf-8")
    else:
        g.set_binary_blob(bytes(blob))
        Path(path).write_bytes(b"".join(g.save_to_bytes()))


__all__ = ["SMSH_EXTENSION", "embedded_stream", "read_gltf", "write_gltf"]


def _short(uri: str) -> str:
    """A URI for a message: quoted, and cut when long (a mutated data URI can be
    megabytes)."""
    return repr(uri) if len(uri) <= 120 else repr(uri[:100]) + f"... ({len(uri)} characters)"


def embedded_stream(path, mesh: int = 0, primitive: int = 0) -> bytes | None:
    """The ``.smsh`` stream that primitive ``primitive`` of mesh ``mesh`` of a glTF file
    carries through ``SMSH_vertex_animation`` (docs/gltf-extension.md), or None."""
    doc = _Document(Path(path))
    raw = doc.raw
    try:
        prim = raw["meshes"][mesh]["primitives"][primitive]
    except (KeyError, IndexError, TypeError):
        raise doc.fail(f"has no primitive {primitive} of mesh {mesh}") from None
    ext = (prim.get("extensions") or {}).get(SMSH_EXTENSION)
    if ext is None:
        return None
    view = doc.item(doc.gltf.bufferViews, ext.get("bufferView"), "bufferView")
    data = doc.buffer(doc.size(view.buffer, "bufferView buffer"))
    start = doc.size(view.byteOffset, "bufferView byteOffset")
    length = doc.size(view.byteLength, "bufferView byteLength")
    if start + length > len(data):
        raise doc.fail(f"the {SMSH_EXTENSION} bufferView runs past its buffer")
    return bytes(data[start:start + length])
