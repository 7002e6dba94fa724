"""The player's data: the original quantised on a grid, error maps as 8-bit levels, frames
subsampled to fit a byte budget; the decoded side decoded in the page from the stream.

Layout (all little-endian, base64 in the page's JSON): ``faces`` uint32 ``(T, 3)``;
``original`` uint16 ``(S, V, 3)`` for the ``S`` frames shown, position
``origin + q * step`` on a cube grid of ``2**bits - 1`` steps over its box; each map uint8
``(S, V)``, level ``l`` meaning ``l / 255 * vmax`` (values above ``vmax`` are drawn at the
top colour). ``decoder`` says where the decoded side comes from: ``"page"``, the stream
itself decoded in the page by libsmsh in WebAssembly (every frame, float32; the page
holds the stream and the decoder beside the JSON), or ``"embedded"`` (no WebAssembly
decoder when the report was written): ``decoded`` uint16 ``(S, V, 3)`` on the grid of both
animations.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from .data import ReportData

#: Percentile of a map's values over the frames shown that sets the top of its scale: the
#: largest errors are often a few vertices, and a scale set by them would show nothing else.
SCALE_PERCENTILE = 99.5
MAPS = {
    "distance": ("distance to the original", "% of the diagonal"),
    "lr": ("local-rigidity (ARAP) energy", "% of the frame's mean vertex edge energy"),
}
COLORMAP = "YlOrRd"  # light where the error is low, so the shape stays readable


class BudgetError(UsageError):
    """The size budget is too small for the page (not even one frame of the player)."""


@dataclass(frozen=True)
class FramePlan:
    """Which frames the player shows: every ``stride``-th, ``frames`` of them."""

    stride: int
    frames: np.ndarray  # (S,) int64, original frame indices
    bytes_per_frame: int  # in the page (base64): the meshes embedded and every map


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def b64_len(n_bytes: int) -> int:
    """Characters of ``n_bytes`` in base64."""
    return 4 * math.ceil(n_bytes / 3)


def plan_frames(n_frames: int, n_vertices: int, n_faces: int, budget: int,
                n_maps: int = len(MAPS), meshes: int = 2) -> FramePlan:
    """Return the frames to show so that the player's data fits ``budget`` characters.

    Every frame when they fit, else every ``stride``-th from frame 0 with the smallest
    stride that fits. ``meshes``: the quantised animations embedded, 2 (the original
    and the decoded) or 1 (the decoded side decoded in the page).

    Raises
    ------
    BudgetError
        When not even one frame (and the faces) fits.
    """
    per_frame = b64_len(n_vertices * (meshes * 3 * 2 + n_maps))
    fixed = b64_len(4 * 3 * n_faces)
    room = budget - fixed
    if room < per_frame:
        need = (fixed + per_frame) / 1e6
        raise BudgetError(f"the size budget leaves no room for one frame of the player: "
                         f"it needs {need:.2f} MB more than the rest of the page")
    fit = room // per_frame
    stride = max(1, math.ceil(n_frames / fit))
    frames = np.arange(0, n_frames, stride, dtype=np.int64)
    return FramePlan(stride, frames, per_frame)


def colormap_lut(name: str = COLORMAP) -> np.ndarray:
    """Return ``(256, 3) uint8``: the colour of each level of a map."""
    import matplotlib  # defers matplotlib

    cmap = matplotlib.colormaps[name]
    return np.round(255 * cmap(np.linspace(0.0, 1.0, 256))[:, :3]).astype(np.uint8)


def map_levels(values: np.ndarray) -> tuple[np.ndarray, float]:
    """Return ``(levels uint8, vmax)``: ``values`` scaled to 0..255 over ``0..vmax``."""
    finite = values[np.isfinite(values)]
    vmax = float(np.percentile(finite, SCALE_PERCENTILE)) if finite.size else 0.0
    if not vmax > 0:
        vmax = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    levels = np.round(255.0 * np.clip(np.nan_to_num(values) / vmax, 0.0, 1.0))
    return levels.astype(np.uint8), vmax


def quantisation_grid(arrays, bits: int) -> tuple[np.ndarray, float]:
    """Return ``(origin (3,), step)``: a cube grid of ``2**bits - 1`` steps over the box
    of every array ``(S, V, 3)`` (one step for all axes, so shapes keep their proportions)."""
    lo = np.min([a.min(axis=(0, 1)) for a in arrays], axis=0)
    hi = np.max([a.max(axis=(0, 1)) for a in arrays], axis=0)
    extent = float((hi - lo).max())
    step = extent / float(2**bits - 1) if extent > 0 else 1.0
    return lo, step


def player_payload(d: ReportData, plan: FramePlan, *, bits: int = 16,
                   in_page: bool = False) -> dict:
    """Return the JSON-ready data of the player for the frames of ``plan``.

    Parameters
    ----------
    d : ReportData
    plan : FramePlan
        From :func:`plan_frames`.
    bits : int
        Position quantisation, 8 to 16 bits per coordinate.
    in_page : bool
        The decoded side is decoded in the page (no ``decoded`` positions; ``labels_all``,
        the cluster of every frame, for its timeline of all frames).
    """
    if not 8 <= int(bits) <= 16:
        raise UsageError(f"position bits must be 8 to 16, got {bits}")
    bits = int(bits)
    sel = plan.frames
    A = d.original.vertices[sel]
    B = None if in_page else d.decoded.vertices[sel]
    origin, step = quantisation_grid([A] if in_page else [A, B], bits)
    top = 2**bits - 1

    def q(X):
        return np.clip(np.rint((X - origin) / step), 0, top).astype("<u2")

    lo = d.original.vertices.min(axis=(0, 1))
    hi = d.original.vertices.max(axis=(0, 1))
    maps = []
    for key, (label, unit) in MAPS.items():
        levels, vmax = map_levels(d.maps[key][sel])
        maps.append({"key": key, "label": label, "unit": unit, "vmax": vmax,
                     "max": float(np.nanmax(d.maps[key])),
                     "percentile": SCALE_PERCENTILE, "data": _b64(levels, "u1")})
    payload = {
        "name": d.original.name or d.info.get("name") or "",
        "n_frames": d.original.n_frames,
        "n_vertices": d.original.n_vertices,
        "n_faces": d.original.n_faces,
        "fps": float(d.original.fps or d.info.get("fps") or 30.0),
        "stride": plan.stride,
        "frames": sel.tolist(),
        "labels": d.labels[sel].tolist(),
        "bits": bits,
        "origin": origin.tolist(),
        "step": step,
        "centre": ((lo + hi) / 2).tolist(),
        "radius": float(np.linalg.norm(hi - lo) / 2) or 1.0,  # bounds everything: clipping
        "fit": float((hi - lo).max() / 2) or 1.0,
        "bbox": [lo.tolist(), hi.tolist()],  # of every frame: what the initial view frames
        "decoder": "page" if in_page else "embedded",
        "faces": _b64(d.original.faces, "<u4"),
        "original": _b64(q(A), "<u2"),
        "maps": maps,
        "lut": _b64(colormap_lut(), "u1"),
    }
    if in_page:
        payload["labels_all"] = d.labels.tolist()
    else:
        payload["decoded"] = _b64(q(B), "<u2")
    return payload
