"""The codecs spectramesh is compared against, behind one interface (:class:`Codec`).

================  ========================================================================
name              codec
================  ========================================================================
draco             Draco per frame (dracopy, mesh mode), the vertex order restored by a map
meshopt           meshoptimizer's vertex codec on quantised per-frame deltas, deflated
shape_pca         shape-space PCA (Alexa & Müller 2000), rigid motion removed first
coddyac           trajectory-space PCA with parallelogram-predicted coefficients (CoDDyaC)
dynapack          uniform quantisation + ELP space-time prediction (Dynapack)
spectramesh       this project's codec, fixed parameters swept (clusters, bases, step):
                  shown as "spectramesh, paper settings"
spectramesh_auto  this project's codec with rate control, KG targets swept (what a
                  user gets by default): shown as "spectramesh"
================  ========================================================================

Each ``encode(animation, **params) -> bytes`` writes a complete stream (faces in order and
the vertex order included), ``decode(bytes) -> Animation`` reads it, and
``sweep(quick)`` gives the parameter sets of the rate-distortion benchmark. Each class's
``leaves_out`` says what of the published method it does not reproduce.
"""

from __future__ import annotations

from ..errors import UsageError
from .base import CODEC_IDS, Codec
from .draco import DracoPerFrame
from .dynapack import Dynapack
from .meshopt_codec import MeshoptDeltas
from .pca import ShapePCA, TrajectoryPCA
from .spectramesh_codec import Spectramesh, SpectrameshAuto

#: every benchmarked codec by name, in the order tables and plots list them
CODECS: dict[str, type[Codec]] = {
    c.name: c for c in (Spectramesh, SpectrameshAuto, DracoPerFrame, MeshoptDeltas, ShapePCA,
                        TrajectoryPCA, Dynapack)
}


def get_codec(name: str) -> Codec:
    """Return an instance of the codec called ``name`` (a key of :data:`CODECS`)."""
    try:
        return CODECS[name]()
    except KeyError:
        raise UsageError(f"unknown codec {name!r}; known: {', '.join(CODECS)}") from None


def codec_label(name: str) -> str:
    """The name tables and plots show for the codec ``name`` (its class's ``label``; an
    unknown name as it is)."""
    cls = CODECS.get(name)
    return cls.label if cls is not None else name


__all__ = ["CODECS", "CODEC_IDS", "Codec", "DracoPerFrame", "Dynapack", "MeshoptDeltas",
           "ShapePCA", "Spectramesh", "SpectrameshAuto", "TrajectoryPCA", "codec_label",
           "get_codec"]
