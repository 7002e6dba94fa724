"""The spectramesh codec: :func:`encode`, :func:`decode`, :func:`stream_info`."""

from __future__ import annotations

from .decoder import (
    ClusterState,
    Decoder,
    ParsedStream,
    decode,
    decode_frames,
    frame_selection,
    stream_info,
)
from .encoder import encode
from .limits import DecodeCost, DecodeLimits
from .params import DecoderFlags, EncodeParams

__all__ = ["ClusterState", "DecodeCost", "DecodeLimits", "Decoder", "DecoderFlags",
           "EncodeParams", "ParsedStream", "decode", "decode_frames", "encode", "frame_selection",
           "stream_info"]
