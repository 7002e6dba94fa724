"""The spectramesh codec: :func:`encode`, :func:`decode`, :func:`stream_info`.

The entry (:mod:`~spectramesh.codec.api`) chooses the ghost scheme
(:mod:`~spectramesh.codec.ghost`) or the single-resolution codec; docs/architecture.md
gives the layers inside the codec.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .defaults import DEFAULT_TARGET_KG

if TYPE_CHECKING:
    from .api import decode, decode_frames, encode, stream_faces, stream_info
    from .coders import ClusterState
    from .decoder import Decoder, frame_selection
    from .limits import DecodeCost, DecodeLimits
    from .params import DecoderFlags, EncodeParams
    from .stream import ParsedStream

# name -> the module that defines it
_HOMES = {"decode": "api", "decode_frames": "api", "encode": "api", "stream_info": "api",
          "stream_faces": "api",
          "ClusterState": "coders", "Decoder": "decoder", "frame_selection": "decoder",
          "DecodeCost": "limits", "DecodeLimits": "limits", "DecoderFlags": "params",
          "EncodeParams": "params", "ParsedStream": "stream"}


def __getattr__(name: str):
    """The public names on first use, so that importing a light module of the codec (the
    command line's :mod:`~spectramesh.codec.defaults`) does not load numpy and scipy."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'spectramesh.codec' has no attribute {name!r}")
    # defers numpy and scipy (the whole codec) until one of its names is used
    from . import api, coders, decoder, limits, params, stream

    modules = {"api": api, "coders": coders, "decoder": decoder, "limits": limits,
               "params": params, "stream": stream}
    for n, h in _HOMES.items():
        globals()[n] = getattr(modules[h], n)
    return globals()[name]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))

__all__ = ["DEFAULT_TARGET_KG", "ClusterState", "DecodeCost", "DecodeLimits", "Decoder",
           "DecoderFlags",
           "EncodeParams", "ParsedStream", "decode", "decode_frames", "encode", "frame_selection",
           "stream_faces", "stream_info"]
