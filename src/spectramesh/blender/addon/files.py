"""The files the add-on exchanges with the spectramesh command: ``.npz`` animations (what
``spectramesh decode -o x.npz`` writes and ``spectramesh encode x.npz`` reads) and the
``.pc2`` point cache that Blender's Mesh Cache modifier plays.

Written with the standard library only: some Linux distributions' Blender builds (Debian's
3.4) have no numpy. numpy is used, when Blender has it, only to narrow float64 to float32
faster. Nothing here imports ``bpy``.

The ``.npz`` subset: arrays stored as ``.npy`` version 1-3 members (stored or deflated),
C order, little- or big-endian ``f4 f8 i4 i8`` numbers and ``U`` strings.
"""

from __future__ import annotations

import ast
import filecmp
import os
import struct
import sys
import zipfile
from array import array
from math import prod

from .runner import CommandError

NPY_MAGIC = b"\x93NUMPY"
PC2_MAGIC = b"POINTCACHE2\0"
_TYPECODES = {"f8": "d", "f4": "f", "i8": "q", "i4": "i"}
_NATIVE = "<" if sys.byteorder == "little" else ">"


class Array:
    """One array of an ``.npz`` file: flat ``values`` (an :class:`array.array`, or a
    ``str`` for a string) and its ``shape``."""

    __slots__ = ("values", "shape")

    def __init__(self, values, shape: tuple[int, ...]):
        self.values, self.shape = values, tuple(shape)

    def scalar(self):
        """Return the value of a 0-d (or one-element) array."""
        if isinstance(self.values, str):
            return self.values
        if len(self.values) != 1:
            raise CommandError(f"expected one value, got an array of shape {self.shape}")
        return self.values[0]


# --------------------------------------------------------------------------- .npz


def read_npz(path: str, names: tuple[str, ...]) -> dict[str, Array]:
    """Return the arrays ``names`` that the ``.npz`` file holds (absent ones are left out).

    Raises
    ------
    CommandError
        When the file is not such an ``.npz``.
    """
    out = {}
    try:
        with zipfile.ZipFile(path) as z:
            members = set(z.namelist())
            for name in names:
                if name + ".npy" in members:
                    out[name] = _parse_npy(z.read(name + ".npy"), f"{path}:{name}")
    except (OSError, zipfile.BadZipFile) as exc:
        raise CommandError(f"{path}: not a readable .npz file ({exc})") from None
    return out


def _parse_npy(raw: bytes, where: str) -> Array:
    if raw[:6] != NPY_MAGIC or len(raw) < 10:
        raise CommandError(f"{where}: not a .npy array")
    major = raw[6]
    if major == 1:
        (hlen,), start = struct.unpack("<H", raw[8:10]), 10
    elif major in (2, 3):
        (hlen,), start = struct.unpack("<I", raw[8:12]), 12
    else:
        raise CommandError(f"{where}: .npy version {major} is not known")
    try:
        header = ast.literal_eval(raw[start:start + hlen].decode("latin1"))
        descr, shape = header["descr"], tuple(int(n) for n in header["shape"])
        fortran = bool(header["fortran_order"])
    except (ValueError, SyntaxError, KeyError, TypeError):
        raise CommandError(f"{where}: unreadable .npy header") from None
    data = raw[start + hlen:]
    count = prod(shape)
    if fortran and sum(n > 1 for n in shape) > 1:
        raise CommandError(f"{where}: Fortran-ordered arrays are not read")
    if not isinstance(descr, str) or len(descr) < 3 or descr[0] not in "<>|=":
        raise CommandError(f"{where}: array type {descr!r} is not read")
    order = _NATIVE if descr[0] in "|=" else descr[0]
    kind = descr[1:]
    if kind[0] == "U":
        width = int(kind[1:])
        if len(data) != 4 * width * count or count != 1:
            raise CommandError(f"{where}: a string array of shape {shape} is not read")
        codec = "utf-32-le" if order == "<" else "utf-32-be"
        return Array(data.decode(codec).rstrip("\0"), shape)
    if kind not in _TYPECODES:
        raise CommandError(f"{where}: array type {descr!r} is not read")
    values = array(_TYPECODES[kind])
    if len(data) != values.itemsize * count:
        raise CommandError(f"{where}: {len(data)} bytes of data for shape {shape}")
    values.frombytes(data)
    if order != _NATIVE:
        values.byteswap()
    return Array(values, shape)


def write_npz(path: str, arrays: dict[str, Array]) -> None:
    """Write ``arrays`` (numbers as :class:`array.array` of typecode ``f d i q``, or a
    ``str``) as an uncompressed ``.npz`` that ``numpy.load`` reads."""
    codes = {v: k for k, v in _TYPECODES.items()}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
        for name, arr in arrays.items():
            if isinstance(arr.values, str):
                data = arr.values.encode("utf-32-le")
                descr = f"<U{max(1, len(arr.values))}"
                data = data or b"\0\0\0\0"
            else:
                data = arr.values.tobytes()
                descr = _NATIVE + codes[arr.values.typecode]
                if prod(arr.shape) != len(arr.values):
                    raise ValueError(f"{name}: {len(arr.values)} values for shape {arr.shape}")
            shape = repr(tuple(int(n) for n in arr.shape))  # "(2, 3)", "(5,)", "()"
            header = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}"
            # numpy pads the header with spaces so that the data starts 64-byte aligned.
            pad = -(10 + len(header) + 1) % 64
            header = (header + " " * pad + "\n").encode("latin1")
            with z.open(name + ".npy", "w", force_zip64=True) as fh:
                fh.write(NPY_MAGIC + b"\x01\x00" + struct.pack("<H", len(header)))
                fh.write(header)
                fh.write(data)


# --------------------------------------------------------------------------- numbers


def float32_bytes(values: array, start: int = 0, stop: int | None = None) -> bytes:
    """Return ``values[start:stop]`` (typecode ``d`` or ``f``) as native float32 bytes."""
    part = values[start:stop]
    if part.typecode == "f":
        return part.tobytes()
    try:
        import numpy as np
    except ImportError:
        return array("f", part.tolist()).tobytes()
    return np.frombuffer(part, dtype=np.float64).astype(np.float32).tobytes()


def int32_array(values: array) -> array:
    """Return integer ``values`` as an ``array('i')`` (what Blender's index properties take)."""
    return values if values.typecode == "i" else array("i", values.tolist())


# --------------------------------------------------------------------------- .pc2


def write_pc2(path: str, vertices: array, n_frames: int, n_points: int) -> None:
    """Write a PC2 point cache: start frame 0, one sample per frame, float32 positions.

    Parameters
    ----------
    path : str
    vertices : array.array
        ``n_frames * n_points * 3`` positions, frame after frame.
    """
    if len(vertices) != 3 * n_frames * n_points:
        raise ValueError(f"{len(vertices)} values for {n_frames} frames of {n_points} points")
    per_frame = 3 * n_points
    with open(path, "wb") as fh:
        # version 1, points, start frame 0, sample rate 1, samples
        fh.write(PC2_MAGIC + struct.pack("<iiffi", 1, n_points, 0.0, 1.0, n_frames))
        for f in range(n_frames):
            raw = float32_bytes(vertices, f * per_frame, (f + 1) * per_frame)
            if _NATIVE == ">":
                swapped = array("f")
                swapped.frombytes(raw)
                swapped.byteswap()
                raw = swapped.tobytes()
            fh.write(raw)


def place_beside(tmp: str, wanted: str) -> str:
    """Give the finished file ``tmp`` the name ``wanted``, never replacing another file.

    When ``wanted`` exists with the same bytes, it is kept and ``tmp`` removed (importing
    the same stream twice shares one cache); when it exists with other bytes, the first
    free or identical ``<stem>.001<ext>``, ``.002``, ... is used. Returns the name used.
    """
    stem, ext = os.path.splitext(wanted)
    for i in range(1000):
        name = wanted if i == 0 else f"{stem}.{i:03d}{ext}"
        if os.path.exists(name):
            if filecmp.cmp(name, tmp, shallow=False):
                os.remove(tmp)
                return name
            continue
        try:
            os.link(tmp, name)  # fails if the name was taken meanwhile
        except FileExistsError:
            continue
        except OSError:  # no hard links on this file system
            os.replace(tmp, name)
            return name
        os.remove(tmp)
        return name
    raise CommandError(f"{wanted} and 999 numbered variants exist already")
