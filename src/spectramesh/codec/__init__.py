"""The spectramesh codec: :func:`encode`, :func:`decode`, :func:`stream_info`.

The entry (:mod:`~spectramesh.codec.api`) chooses the ghost scheme
(:mod:`~spectramesh.codec.ghost`) or the single-resolution codec; docs/architecture.md
gives the layers inside the codec.
"""

from __future__ import annotations

from .api import decode, decode_frames, encode, stream_info
from .coders import ClusterState
from .decoder import Decoder, frame_selection
from .limits import DecodeCost, DecodeLimits
from .params import DecoderFlags, EncodeParams
from .stream import ParsedStream

__all__ = ["ClusterState", "DecodeCost", "DecodeLimits", "Decoder", "DecoderFlags",
           "EncodeParams", "ParsedStream", "decode", "decode_frames", "encode", "frame_selection",
           "stream_info"]
