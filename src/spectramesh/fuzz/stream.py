"""The ``.smsh`` decoder as a fuzz target: the seed streams made in code, a corpus on
disk, and the check of one case.

The contract being tested: whatever the bytes, :func:`spectramesh.decode` (and
:func:`spectramesh.codec.stream_info`) either returns an animation of finite values or
raises a subclass of :class:`~spectramesh.errors.FormatError`; never another exception,
never a hang, never an allocation the bytes do not justify.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..animation import Animation
from ..codec import decode, encode, stream_info
from ..codec.params import DecoderFlags
from ..errors import FormatError
from ..samples import synthetic
from ..samples.datasets import refine


def check_stream(data: bytes, max_memory: int) -> tuple[str, str, bool]:
    """Decode ``data`` (within ``max_memory`` bytes) as the contract demands; return
    ``(outcome, signature, deep)`` of a decode that returned. ``stream_info`` must agree
    (return or raise a FormatError); the decoder's refusals are raised, for the caller
    to record; a decode that returns must give finite vertices and faces within the
    vertex count (else an AssertionError)."""
    try:
        stream_info(data)
    except FormatError:
        pass
    anim = decode(data, workers=1, max_memory=max_memory)
    X = anim.vertices
    if not np.isfinite(X).all() or anim.faces.min() < 0 \
            or anim.faces.max() >= X.shape[1]:
        raise AssertionError("decode returned non-finite vertices or bad faces")
    return "ok", "ok", True


def seed_streams() -> list[bytes]:
    """Return small valid streams made in code that exercise most of the format.

    One icosphere of 4 frames; a bumpy sphere in 3 clusters (temporal predictors); an
    open sheet with average key-frames and no deformation transfer; a mesh with an
    unreferenced vertex (ISOLATED), a name and frame times (METADATA); format 1.1's
    spectral and vertex PCA tools (TOOLS, trajectory blocks) in both layouts; a ghost
    stream (GHOST, its inner stream and detail key-frame). About 4 s.
    """
    out = []
    V, F = synthetic.icosphere(1)
    out.append(encode(synthetic.bend_animation(V, F, frames=4), clusters=1,
                      bases=12, workers=1))
    V, F = synthetic.bumpy_sphere(1, seed=1)
    out.append(encode(synthetic.bend_animation(V, F, frames=12, seed=1),
                      clusters=3, bases=16, workers=1))
    V, F = synthetic.grid(6, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out.append(encode(synthetic.bend_animation(V, F, frames=6), clusters=2,
                          bases=10, keyframe="average", workers=1,
                          decoder=DecoderFlags.NONE, mass="barycentric"))
    V, F = synthetic.icosphere(1)
    V = np.vstack([V, [[2.0, 0.0, 0.0]]])
    a = synthetic.bend_animation(V, F, frames=5, seed=2)
    a = Animation(a.vertices, a.faces, times=np.arange(5) / 24.0, name="seed ∂")
    out.append(encode(a, clusters=2, bases=12, workers=1))
    # Format 1.1 tools (a TOOLS section, trajectory blocks): spectral and vertex PCA.
    V, F = synthetic.bumpy_sphere(1, seed=3)
    b = synthetic.bend_animation(V, F, frames=8, seed=3)
    for tool, extra in (("spectral", {"bases": 12}), ("vertex", {})):
        for layout in ("trajectory", "shape"):
            out.append(encode(b, clusters=2, tool=tool, rank=3, layout=layout,
                              workers=1, **extra))
    # Format 1.1 ghost stream (codec/ghost/): a refined mesh coded through its ghost.
    V, F = synthetic.icosphere(2)
    fine = refine(synthetic.bend_animation(V, F, frames=4, seed=4), levels=1, detail=1.0)
    out.append(encode(fine, ghost=160, tool="vertex", rank=2, workers=1))
    return out


def load_corpus(path: str | os.PathLike | None) -> list[bytes]:
    """Return the ``*.smsh`` files of a folder (sorted by name); none when it is absent."""
    if path is None or not Path(path).is_dir():
        return []
    return [p.read_bytes() for p in sorted(Path(path).glob("*.smsh"))]


__all__ = ["check_stream", "load_corpus", "seed_streams"]
