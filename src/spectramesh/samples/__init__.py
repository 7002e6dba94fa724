"""Animations made in code and the bundled sample: what tests, benchmarks and the demo run on.

* :mod:`~spectramesh.samples.synthetic` — small deforming meshes (a bending bar, a torus);
* :mod:`~spectramesh.samples.datasets` — big meshes by refining a real sequence
  (:func:`~spectramesh.samples.datasets.refine`);
* :func:`sample_path` — the bundled Khronos *Fox* (``data/Fox.glb``).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from ..errors import UnreadableFileError

__all__ = ["sample_path"]


def sample_path() -> Path:
    """Return the path of the bundled sample, the Khronos *Fox* (``Fox.glb``).

    Three clips (``Survey``, ``Walk``, ``Run``), 24 joints, 1728 authored vertices
    (576 triangles, a triangle soup; 290 vertices with ``weld=True``). Attribution and
    licences: ``spectramesh/samples/data/ATTRIBUTION.md``.
    """
    ref = importlib.resources.files(__name__).joinpath("data", "Fox.glb")
    path = Path(str(ref))
    if not path.is_file():
        raise UnreadableFileError(f"the bundled sample is missing ({path})")
    return path
