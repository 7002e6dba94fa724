"""The HTML report: one self-contained page to judge a stream by eye and by numbers.

:func:`report` writes it (``spectramesh report ORIGINAL STREAM -o report.html``): the
stream's sizes, bit budget and parameters; KG, LR, LR_rel and STED; per-frame charts (errors,
bits, clusters and key-frames, and the rate-distortion point against a ``bench rd`` CSV);
and a WebGL player with the original and the decoded animation side by side under one
camera, with per-vertex error colour maps. The file needs no network and no server.
The decoded side is the stream itself, decoded in the page by libsmsh in WebAssembly
(:mod:`.wasm`; ``make web``), every frame; without that decoder the report embeds the
Python-decoded positions and says so. The first view's up axis is guessed from the data
(:mod:`.view`).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

from .. import io
from ..animation import Animation
from ..bench.rd import read_rows
from ..errors import InputError, UnreadableFileError, UsageError
from ..runtime.files import atomic_path
from .data import BIT_PARTS, ReportData, frame_bits, lr_vertex_map, report_data
from .page import MB, RenderedReport, render
from .player import BudgetError, FramePlan, plan_frames, player_payload
from .view import UpGuess, guess_up
from .wasm import PageDecoder, find_decoder

__all__ = ["BIT_PARTS", "MB", "BudgetError", "DecoderMissingWarning", "FramePlan", "PageDecoder",
           "RenderedReport", "ReportData", "ReportResult", "UpGuess", "find_decoder",
           "frame_bits", "guess_up", "lr_vertex_map", "plan_frames", "player_payload",
           "render", "report", "report_data"]

#: Largest decoded animation (float32 bytes) the page decodes and holds itself; above it
#: the report embeds the (subsampled) decoded positions, as without a decoder.
MAX_IN_PAGE_BYTES = 1 << 30


class DecoderMissingWarning(UserWarning):
    """The report could not decode in the page: it embeds Python-decoded positions."""


@dataclass(frozen=True)
class ReportResult:
    """What :func:`report` wrote."""

    path: Path
    bytes: int
    frames: int  # frames of the animation
    frames_shown: int  # frames in the player
    stride: int  # every stride-th frame is in the player
    figures: dict  # kg, lr, lr_rel, sted, rms_bbox, max_bbox, encode_s, decode_s, ...
    decoded_in_page: bool = False  # the page decodes the stream (else positions embedded)
    up: str = "y"  # the player's initial up axis


def _stream_bytes(stream) -> tuple[bytes, str | None]:
    if isinstance(stream, bytes | bytearray | memoryview):
        return bytes(stream), None
    try:
        return Path(stream).read_bytes(), str(stream)
    except OSError as exc:
        raise UnreadableFileError(f"{stream}: {exc.strerror or exc}") from None


def report(original, stream, output, *, decoded: Animation | None = None,
           encode_seconds: float | None = None, decode_seconds: float | None = None,
           rd=None, rd_sequence: str | None = None,
           budget_mb: float = 30.0, position_bits: int = 16, up: str | None = None,
           title: str | None = None, read_options: dict | None = None,
           force: bool = False, decode_in_page: bool | None = None) -> ReportResult:
    """Write the HTML report of a stream against the animation it was encoded from.

    Parameters
    ----------
    original : Animation or path
        The encoded animation; a path is read by :func:`spectramesh.io.read` with
        ``read_options`` (those used when encoding, e.g. ``{"weld": True}``).
    stream : bytes or path
        The ``.smsh`` stream.
    output : path
        The ``.html`` file to write (atomically; an existing one only with ``force``).
    decoded : Animation, optional
        The stream decoded already (else it is decoded, and timed, here).
    encode_seconds, decode_seconds : float, optional
        The times to show (a stream does not record its encode time; the decode is timed
        here unless ``decoded`` is given).
    rd : path, optional
        An ``rd.csv`` of ``spectramesh bench rd``: this stream's point is drawn against
        its curves; ``rd_sequence`` names the sequence (default: the one whose frame and
        vertex counts match).
    budget_mb : float
        Largest file size in MB (10**6 bytes); above it the player's frames are subsampled.
    position_bits : int
        Quantisation of the player's positions, 8 to 16 bits per coordinate.
    up : "y", "z" or None
        The player's initial up axis (None: guessed from the data, see :func:`guess_up`).
    title : str, optional
    decode_in_page : bool or None
        Whether the page holds the stream and libsmsh in WebAssembly and decodes the
        decoded side itself, every frame (:func:`find_decoder` finds it: ``make web``).
        None: when the decoder is found and the decoded animation is at most 1 GiB of
        float32, else the Python-decoded positions are embedded, with a
        :class:`DecoderMissingWarning` and a note on the page; True: the decoder is
        required; False: embed the positions.

    Returns
    -------
    ReportResult

    Raises
    ------
    InconsistentFramesError
        When the stream was not made from ``original`` (other counts or faces).
    FormatError
        When the stream is not valid.
    UsageError
        For bad options, an existing output without ``force``, or a budget too small, or
        ``decode_in_page=True`` without the decoder.
    """
    sources = {}
    if not isinstance(original, Animation):
        sources["original"] = str(original)
        original = io.read(original, **(read_options or {}))
    data, where = _stream_bytes(stream)
    if where:
        sources["stream"] = where
    if not budget_mb > 0:
        raise UsageError(f"the size budget must be positive, got {budget_mb} MB")
    rows = None
    if rd is not None:
        try:
            rows = read_rows(rd)
        except OSError as exc:
            raise UnreadableFileError(f"{rd}: {exc.strerror or exc}") from None
        except (KeyError, ValueError) as exc:
            raise InputError(f"{rd}: not an rd.csv of spectramesh bench rd ({exc})") from None
        sources["rd"] = str(rd)
    decoder, why = (None, "it was not asked for (decode_in_page=False)")
    if decode_in_page is not False:
        decoder, why = find_decoder()
        if decoder is None:
            why = f"the WebAssembly decoder was not found ({why}; `make web` builds it)"
        size = 12 * original.n_frames * original.n_vertices
        if decoder is not None and size > MAX_IN_PAGE_BYTES:
            decoder, why = None, (f"the decoded animation ({size / 2**30:.1f} GiB of float32) "
                                  f"is over the {MAX_IN_PAGE_BYTES / 2**30:g} GiB the page "
                                  "decodes itself")
        if decoder is None:
            if decode_in_page:
                raise UsageError(f"the report cannot decode in the page: {why}")
            warnings.warn(f"the report embeds the Python-decoded positions: {why}",
                          DecoderMissingWarning, stacklevel=2)
    output = Path(os.fspath(output))
    with atomic_path(output, force=force) as tmp:  # refuses an existing output up front
        d = report_data(original, data, decoded=decoded, encode_seconds=encode_seconds,
                        decode_seconds=decode_seconds)
        opts = dict(budget_bytes=int(budget_mb * MB), bits=position_bits, title=title,
                    sources=sources, rd_rows=rows, rd_sequence=rd_sequence, up=up)
        try:
            page = render(d, **opts, stream=data, decoder=decoder, why_embedded=why)
        except BudgetError:
            if decoder is None or decode_in_page:
                raise
            # the decoder and the stream alone overshoot a small budget: embed positions
            need = 4 * (len(data) + decoder.nbytes) / 3 / MB  # base64 in the page
            why = (f"the stream and the decoder ({need:.2f} MB in the page) do not fit the "
                   f"size budget of {budget_mb:g} MB with a frame")
            page = render(d, **opts, why_embedded=why)  # no warning when this fails too
            warnings.warn(f"the report embeds the Python-decoded positions: {why}",
                          DecoderMissingWarning, stacklevel=2)
        raw = page.html.encode("utf-8")
        tmp.write_bytes(raw)
    return ReportResult(output, len(raw), original.n_frames, int(page.plan.frames.size),
                        page.plan.stride, dict(d.figures), page.decoded_in_page, page.up)
