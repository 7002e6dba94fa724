"""Quality metrics of a decoded animation against its original.

* :func:`kg_error`, :func:`kg_per_frame` — Karni–Gotsman error (Chen et al. eq. 9), percent.
* :func:`lr_error`, :func:`lr_rel`, :func:`lr_errors` (both, one pass), :func:`lr_energy`,
  :func:`lr_energy_and_reference`, :func:`lr_per_frame`, :func:`lr_per_vertex`,
  :func:`lr_reference` — local-rigidity (ARAP) error (eq. 10–11).
* :func:`sted`, :func:`sted_parts`, :func:`sted_per_frame`, :func:`sted_frames` — Váša &
  Skala's spatio-temporal edge difference.
* :func:`per_frame_error`, :func:`per_vertex_error`, :func:`rms_bbox`, :func:`max_bbox`,
  :func:`bbox_diagonal`, :func:`bpvf` — distances for plots, normalisation, rate.

Every function takes ``(F, V, 3)`` arrays or :class:`~spectramesh.Animation` objects.
"""

from __future__ import annotations

from .kg import kg_error, kg_per_frame
from .lr import (
    lr_energy,
    lr_energy_and_reference,
    lr_error,
    lr_errors,
    lr_per_frame,
    lr_per_vertex,
    lr_reference,
    lr_rel,
)
from .pointwise import bbox_diagonal, bpvf, max_bbox, per_frame_error, per_vertex_error, rms_bbox
from .sted import StedFrames, StedParts, sted, sted_frames, sted_parts, sted_per_frame

__all__ = [
    "StedFrames",
    "StedParts",
    "bbox_diagonal",
    "bpvf",
    "kg_error",
    "kg_per_frame",
    "lr_energy",
    "lr_energy_and_reference",
    "lr_error",
    "lr_errors",
    "lr_per_frame",
    "lr_per_vertex",
    "lr_reference",
    "lr_rel",
    "max_bbox",
    "per_frame_error",
    "per_vertex_error",
    "rms_bbox",
    "sted",
    "sted_frames",
    "sted_parts",
    "sted_per_frame",
]
