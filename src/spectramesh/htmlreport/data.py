"""What the report shows: the stream's figures, per-frame series, per-vertex error maps.

Everything here is computed once, at full precision, from the original animation and the
stream (decoded here unless the caller has the decoded animation already); the page only
draws it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import metrics
from ..animation import Animation
from ..bitstream import SectionTag
from ..codec import ParsedStream, decode, stream_info
from ..codec.ghost import GhostDecoder, is_ghost_stream
from ..errors import InconsistentFramesError

#: Parts of the stream that bits per frame are attributed to, in drawing order.
BIT_PARTS = ("coefficients", "key-frames", "motion", "shared")


@dataclass
class ReportData:
    """The numbers and arrays of one report.

    Attributes
    ----------
    original, decoded : Animation
        The encoded animation and the stream decoded, ``vertices (F,V,3)``.
    info : dict
        :func:`spectramesh.codec.stream_info` of the stream.
    figures : dict
        Whole-sequence figures: ``kg`` (%), ``lr``, ``lr_rel`` (%), ``sted``,
        ``rms_bbox``, ``max_bbox`` (% of the diagonal), ``encode_s`` / ``decode_s``
        (seconds, None when unknown), ``diagonal``.
    series : dict of (F,) float64
        Per frame: ``kg`` (%), ``lr`` (ARAP energy), ``sted``, ``rms_bbox`` (%).
    bits : dict of (F,) float64
        Bits of the stream attributed to each frame, by part (:data:`BIT_PARTS`); they
        sum to ``8 * stream bytes``. See :func:`frame_bits`.
    labels : (F,) int64
        Cluster of each frame.
    key_frames : list of int
        Per cluster, the frame its key-frame reproduces (-1: an average key-frame).
    maps : dict of name -> (F, V) float64
        Per-vertex error maps: ``distance`` (% of the diagonal) and ``lr`` (each vertex's
        ARAP energy in % of the frame's mean per-vertex edge energy of the original).
    """

    original: Animation
    decoded: Animation
    info: dict
    figures: dict
    series: dict
    bits: dict
    labels: np.ndarray
    key_frames: list
    maps: dict = field(default_factory=dict)


def frame_bits(stream, total_bytes: int) -> dict[str, np.ndarray]:
    """Return the stream's bits attributed to each frame, by part.

    The stream codes several frames together (a cluster's coefficient tracks are one
    entropy-coded payload), so this is an attribution, not a measurement: each cluster's
    COEFFICIENTS bytes are shared evenly by its coded frames; the KEYFRAMES bytes evenly by
    the clusters, each share going to the frame its key-frame reproduces (spread over the
    cluster's frames for an average key-frame); MOTION and everything else (parameters,
    connectivity, clusters, metadata, container) evenly by all frames.

    Parameters
    ----------
    stream : spectramesh.codec.ParsedStream
    total_bytes : int
        The whole stream's length (the container's own bytes are in no section).

    Returns
    -------
    dict of (F,) float64
        Keys :data:`BIT_PARTS`; all of them together sum to 8 times the stream's bytes.
    """
    p = stream.params
    n = p.n_frames
    sizes = stream.section_sizes()
    coef = np.zeros(n)
    key = np.zeros(n)
    J = len(stream.clusters)
    key_bits = 8.0 * sizes.get("KEYFRAMES", 0) / J
    for j, c in enumerate(stream.clusters):
        nbytes = len(stream.section(SectionTag.COEFFICIENTS, j)[0])
        coded = c.coded_frames
        target = coded if coded.size else c.frames
        coef[target] += 8.0 * nbytes / target.size
        if c.key_frame >= 0:
            key[c.key_frame] += key_bits
        else:
            key[c.frames] += key_bits / c.frames.size
    motion = np.full(n, 8.0 * sizes.get("MOTION", 0) / n)
    total_bits = 8.0 * total_bytes
    shared = np.full(n, (total_bits - coef.sum() - key.sum() - motion.sum()) / n)
    return dict(zip(BIT_PARTS, (coef, key, motion, shared), strict=True))


def lr_vertex_map(energy: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Return ``(F, V)``: ARAP energies in % of each frame's mean per-vertex edge energy.

    ``100 * E[f, i] / (reference[f] / V)``: the mean over the vertices of a frame is that
    frame's ``lr_rel``. Frames whose original has no edge energy give 0.
    """
    mean = reference / energy.shape[1]
    return np.divide(100.0 * energy, mean[:, None], out=np.zeros_like(energy),
                     where=mean[:, None] > 0)


def report_data(original: Animation, data: bytes, *, decoded: Animation | None = None,
                encode_seconds: float | None = None,
                decode_seconds: float | None = None) -> ReportData:
    """Decode ``data`` (unless ``decoded`` is given) and compute what the report shows.

    Parameters
    ----------
    original : Animation
        The animation that was encoded, ``vertices (F,V,3)``.
    data : bytes
        The ``.smsh`` stream.
    decoded : Animation, optional
        Its decoded animation, when the caller has it (then ``decode_seconds`` is the
        caller's to give).
    encode_seconds, decode_seconds : float, optional
        Wall times to show; the decode is timed here when it happens here.

    Raises
    ------
    InconsistentFramesError
        When the stream does not decode to the original's frames, vertices and faces.
    FormatError
        When ``data`` is not a valid stream.
    """
    info = stream_info(data)
    if (info["frames"], info["vertices"], info["faces"]) != (
            original.n_frames, original.n_vertices, original.n_faces):
        raise InconsistentFramesError(
            f"the stream holds {info['frames']} frames of {info['vertices']} vertices and "
            f"{info['faces']} faces, the original {original.n_frames} of "
            f"{original.n_vertices} and {original.n_faces}: give the animation that was "
            "encoded, read with the same options (e.g. --weld, --fps, --animation)")
    if decoded is None:
        t0 = time.perf_counter()
        decoded = decode(data)
        decode_seconds = time.perf_counter() - t0
    if decoded.vertices.shape != original.vertices.shape:
        raise InconsistentFramesError(
            f"decoded shape {decoded.vertices.shape} differs from the original's "
            f"{original.vertices.shape}")
    if not np.array_equal(decoded.faces, original.faces):
        raise InconsistentFramesError(
            "the stream's faces differ from the original's: give the animation that was "
            "encoded, read with the same options")
    A, B, F = original.vertices, decoded.vertices, original.faces
    energy, reference = metrics.lr_energy_and_reference(A, B, F)  # one ARAP pass
    st = metrics.sted_frames(A, B, F)  # one STED pass: whole and per frame
    parts = st.parts()
    diag = metrics.bbox_diagonal(A)
    dist = np.linalg.norm(A - B, axis=2)
    scale = 100.0 / diag if diag > 0 else 0.0
    total_ref = reference.sum()
    figures = {
        "kg": metrics.kg_error(A, B),
        "lr": float(energy.sum(axis=1).mean()),
        "lr_rel": float(100.0 * energy.sum() / total_ref) if total_ref > 0 else float("nan"),
        "sted": parts.sted,
        "sted_spatial": parts.spatial,
        "sted_temporal": parts.temporal,
        "rms_bbox": float(np.sqrt(np.mean(dist * dist)) * scale),
        "max_bbox": float(dist.max() * scale),
        "diagonal": diag,
        "encode_s": encode_seconds,
        "decode_s": decode_seconds,
    }
    series = {
        "kg": metrics.kg_per_frame(A, B),
        "lr": energy.sum(axis=1),
        "sted": st.per_frame,
        "rms_bbox": np.sqrt(np.mean(dist * dist, axis=1)) * scale,
    }
    # a ghost stream's frames are coded in its inner stream; its full-resolution part
    # (connectivity, detail key-frames) is spread over all frames with the other overhead
    stream = GhostDecoder(data).inner if is_ghost_stream(data) else ParsedStream(data)
    return ReportData(
        original=original,
        decoded=decoded,
        info=info,
        figures=figures,
        series=series,
        bits=frame_bits(stream, len(data)),
        labels=np.asarray(stream.labels, dtype=np.int64),
        key_frames=[int(c.key_frame) for c in stream.clusters],
        maps={"distance": dist * scale, "lr": lr_vertex_map(energy, reference)},
    )
