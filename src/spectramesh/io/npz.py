"""NumPy ``.npz`` animations: ``vertices (F,V,3)``, ``faces (T,3)``, optional ``times (F,)``.

Round trip is exact (float64 is stored as given; float32 inputs are widened losslessly).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..animation import Animation
from ..errors import UnreadableFileError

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
    return UnreadableFileError(f"{path}: not a readable .npz file ({text})")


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
    try:
        with open(path, "rb") as fh:
            if fh.read(4) not in _ZIP_MAGIC:
                raise UnreadableFileError(f"{path}: not an .npz file (not a zip archive)")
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
                    try:
                        arrays[k] = d[k]
                    except (ValueError, zipfile.BadZipFile, EOFError) as exc:
                        raise _refusal(path, exc, k) from None
    except UnreadableFileError:
        raise
    except (ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise _refusal(path, exc) from None
    fps = float(arrays.pop("fps")) if "fps" in arrays else None
    name = str(arrays.pop("name")) if "name" in arrays else path.stem
    times = arrays.pop("times", None)
    V = arrays.pop("vertices")
    F = arrays.pop("faces")
    return Animation(V, F, times=times, fps=fps, name=name, extras=arrays)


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
