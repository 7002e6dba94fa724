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

from typing import TYPE_CHECKING

from ..errors import UsageError

if TYPE_CHECKING:
    from .base import CODEC_IDS, Codec
    from .draco import DracoPerFrame
    from .dynapack import Dynapack
    from .meshopt_codec import MeshoptDeltas
    from .pca import ShapePCA, TrajectoryPCA
    from .spectramesh_codec import Spectramesh, SpectrameshAuto

#: every benchmarked codec's name, in the order tables and plots list them (the keys of
#: :data:`CODECS`, known without loading a codec: ``spectramesh bench rd --help`` lists them)
CODEC_NAMES = ("spectramesh", "spectramesh_auto", "draco", "meshopt", "shape_pca", "coddyac",
               "dynapack")

_LAZY = ("CODECS", "CODEC_IDS", "Codec", "DracoPerFrame", "Dynapack", "MeshoptDeltas",
         "ShapePCA", "Spectramesh", "SpectrameshAuto", "TrajectoryPCA")


def __getattr__(name: str):
    """The codec classes and :data:`CODECS` (every benchmarked codec by name) on first use."""
    if name not in _LAZY:
        raise AttributeError(f"module 'spectramesh.baselines' has no attribute {name!r}")
    # defers the codecs (numpy, scipy, DracoPy, meshopt, the codec) until one is used
    from . import base, draco, dynapack, meshopt_codec, pca, spectramesh_codec

    classes = (spectramesh_codec.Spectramesh, spectramesh_codec.SpectrameshAuto,
               draco.DracoPerFrame, meshopt_codec.MeshoptDeltas, pca.ShapePCA,
               pca.TrajectoryPCA, dynapack.Dynapack)
    codecs = {c.name: c for c in classes}
    if tuple(codecs) != CODEC_NAMES:
        raise RuntimeError(f"CODEC_NAMES {CODEC_NAMES} differ from the codecs {tuple(codecs)}")
    globals().update({c.__name__: c for c in classes}, CODECS=codecs, Codec=base.Codec,
                     CODEC_IDS=base.CODEC_IDS)
    return globals()[name]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def get_codec(name: str) -> Codec:
    """Return an instance of the codec called ``name`` (a key of :data:`CODECS`)."""
    if name not in CODEC_NAMES:
        raise UsageError(f"unknown codec {name!r}; known: {', '.join(CODEC_NAMES)}")
    return __getattr__("CODECS")[name]()


def codec_label(name: str) -> str:
    """The name tables and plots show for the codec ``name`` (its class's ``label``; an
    unknown name as it is)."""
    cls = __getattr__("CODECS").get(name)
    return cls.label if cls is not None else name


__all__ = ["CODECS", "CODEC_IDS", "CODEC_NAMES", "Codec", "DracoPerFrame", "Dynapack",
           "MeshoptDeltas", "ShapePCA", "Spectramesh", "SpectrameshAuto", "TrajectoryPCA",
           "codec_label", "get_codec"]
