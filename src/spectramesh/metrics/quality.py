"""The quality of a decode: every figure of a decoded animation against its original.

The one definition of the figures that ``spectramesh eval``, ``encode --quality``,
``decode --original``, the Dask workers (:mod:`spectramesh.distributed`) and the demo
report; :func:`spectramesh.cli.evaluate` is :func:`evaluate`.
"""

from __future__ import annotations

import numpy as np

from ..errors import InconsistentFramesError
from .kg import kg_error
from .lr import lr_errors
from .pointwise import bpvf, max_bbox, rms_bbox
from .sted import sted

#: The keys of :func:`clip_quality`: the figures of :func:`evaluate` without the counts.
QUALITY_KEYS = ("kg", "lr", "lr_rel", "sted", "rms_bbox", "max_bbox", "neighbours")


def evaluate(original, decoded, *, stream_bytes: int | None = None, neighbours="ring1") -> dict:
    """Return the quality figures of ``decoded`` against ``original`` (two Animations).

    Keys: ``kg`` (%), ``lr``, ``lr_rel`` (%), ``sted``, ``rms_bbox`` and ``max_bbox``
    (% of the bounding-box diagonal), and ``bpvf`` when ``stream_bytes`` is given.
    """
    if original.vertices.shape != decoded.vertices.shape:
        raise InconsistentFramesError(
            f"original has shape {original.vertices.shape}, decoded {decoded.vertices.shape}"
        )
    if not np.array_equal(original.faces, decoded.faces):
        raise InconsistentFramesError("original and decoded have different face lists")
    A, B, F = original.vertices, decoded.vertices, original.faces
    lr, lr_rel = lr_errors(A, B, F, neighbours=neighbours)  # one ARAP pass for both
    out = {
        "frames": original.n_frames,
        "vertices": original.n_vertices,
        "kg": kg_error(A, B),
        "lr": lr,
        "lr_rel": lr_rel,
        "sted": sted(A, B, F),
        "rms_bbox": rms_bbox(A, B),
        "max_bbox": max_bbox(A, B),
        "neighbours": neighbours,
    }
    if stream_bytes is not None:
        out["bytes"] = int(stream_bytes)
        out["bpvf"] = bpvf(stream_bytes, original.n_frames, original.n_vertices)
    return out


def clip_quality(original, decoded, n_bytes: int) -> dict:
    """KG, LR, LR_rel, STED, RMS and max of ``decoded`` against ``original``: the
    ``quality`` entry of an encode's or a decode's record (:data:`QUALITY_KEYS`)."""
    res = evaluate(original, decoded, stream_bytes=n_bytes)
    return {k: res[k] for k in QUALITY_KEYS}


__all__ = ["QUALITY_KEYS", "clip_quality", "evaluate"]
