"""spectramesh on Dask's distributed scheduler: libraries of clips, and long clips, over
the workers of one machine or of many (see :mod:`spectramesh.distributed.clips` and
docs/distributed.md).
"""

from __future__ import annotations

from .clips import (
    LONG_CLIP,
    ClipResult,
    DaskRunner,
    Source,
    connect,
    decode_many,
    encode_many,
    fingerprint,
    on_dask,
    parse_scheduler,
    pin_blas,
    run_clips,
    summary_table,
    verify_animation,
    verify_stream,
)

__all__ = ["LONG_CLIP", "ClipResult", "DaskRunner", "Source", "connect", "decode_many",
           "encode_many", "fingerprint", "on_dask", "parse_scheduler", "pin_blas",
           "run_clips", "summary_table", "verify_animation", "verify_stream"]
