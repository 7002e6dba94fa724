"""Stream assembly: the sections of a single-resolution stream in docs/format.md's order,
written (:func:`assemble_stream`), read and checked (:class:`ParsedStream`), and
accounted for without decoding a payload (:func:`stream_info`)."""

from __future__ import annotations

import numpy as np

from ..bitstream import SectionTag, read_container, write_container
from ..coding.trajectory import block_header
from ..errors import CorruptStreamError, DecodeLimitError, FormatError
from .isolated import isolated_vertices, read_isolated, write_isolated
from .limits import check_limits, decode_cost
from .metadata import read_metadata, write_metadata
from .params import (
    ClusterInfo,
    ClusterTool,
    DecoderFlags,
    EncodeParams,
    KeyframeMethod,
    MassKind,
    StreamParams,
    check_stream_budget,
    read_clusters,
    read_params,
    read_tools,
    with_tools,
    write_clusters,
    write_params,
    write_tools,
)
from .plan import Plan, Prepared


def assemble_stream(prep: Prepared, p: EncodeParams, plan: Plan, motion_bytes: bytes,
                    Y: np.ndarray, labels: np.ndarray, key_bytes: bytes,
                    infos: list[ClusterInfo], payloads: list[bytes]) -> bytes:
    """Return the stream of coded parts: every section in the order of docs/format.md."""
    n_frames, n = prep.n_frames, prep.n_vertices
    sp = StreamParams(
        n_frames=n_frames, n_vertices=n, n_faces=int(prep.F.shape[0]),
        fps=float(prep.animation.fps or 0.0),
        keyframe=KeyframeMethod.MEDOID if p.keyframe == "medoid" else KeyframeMethod.AVERAGE,
        decoder=p.decoder,
        mass=MassKind.VORONOI if p.mass == "voronoi" else MassKind.BARYCENTRIC,
        origin=tuple(float(x) for x in prep.origin),
    )
    sections = [
        (SectionTag.PARAMS, write_params(sp)),
        (SectionTag.CONNECTIVITY, prep.connectivity),
        (SectionTag.KEYFRAMES, key_bytes),
        (SectionTag.MOTION, motion_bytes),
        (SectionTag.CLUSTERS, write_clusters(labels, infos)),
    ]
    if any(c.tool != ClusterTool.PREDICTIVE for c in infos):
        sections.append((SectionTag.TOOLS, write_tools(infos)))
    sections += [(SectionTag.COEFFICIENTS, c) for c in payloads]
    iso = isolated_vertices(prep.F, n)
    if iso.size:
        step = prep.diag / float(1 << plan.keyframe_bits)
        sections.append((SectionTag.ISOLATED, write_isolated(Y, iso, step)))
    animation = prep.animation
    if animation.name or animation.times is not None:
        sections.append((SectionTag.METADATA, write_metadata(animation.name, animation.times)))
    return write_container(None, sections)


_REQUIRED = (SectionTag.PARAMS, SectionTag.CONNECTIVITY, SectionTag.KEYFRAMES,
             SectionTag.MOTION, SectionTag.CLUSTERS)


def _at_most_one(by_tag: dict, tag: SectionTag) -> bool:
    """Whether the optional-once section ``tag`` is there; twice is corrupt."""
    n = len(by_tag.get(tag, []))
    if n > 1:
        raise CorruptStreamError(f"{n} {tag.name} sections (at most one)", section=tag.name)
    return n == 1


class ParsedStream:
    """A verified stream: sections checked and small ones parsed; payloads not decoded.

    Attributes
    ----------
    params : StreamParams
    labels : (F,) int64
        Cluster of each frame.
    clusters : list of ClusterInfo
    sections : list of (SectionTag, memoryview, offset)
    """

    def __init__(self, data: bytes | bytearray | memoryview):
        header, sections = read_container(data)
        self.header = header
        offsets = header.offsets or (None,) * len(sections)
        self.sections = [(tag, mv, off) for (tag, mv), off in zip(sections, offsets,
                                                                 strict=True)]
        by_tag: dict[SectionTag, list] = {}
        for tag, mv, off in self.sections:
            by_tag.setdefault(tag, []).append((mv, off))
        for tag in _REQUIRED:
            if len(by_tag.get(tag, [])) != 1:
                raise CorruptStreamError(
                    f"a codec stream has exactly one {tag.name} section, this one has "
                    f"{len(by_tag.get(tag, []))}", section=tag.name)
        self._by_tag = by_tag
        mv, off = by_tag[SectionTag.PARAMS][0]
        self.params: StreamParams = read_params(mv, off)
        # Counts the bytes cannot justify are refused before anything is allocated.
        check_stream_budget(self.params, self.section_sizes(), len(memoryview(data).cast("B")),
                            by_tag[SectionTag.MOTION][0][1])
        mv, off = by_tag[SectionTag.CLUSTERS][0]
        self.labels, self.clusters = read_clusters(
            mv, self.params.n_frames, self.params.n_vertices, off,
            frame_choice=bool(self.params.decoder & DecoderFlags.FRAME_CHOICE))
        if _at_most_one(by_tag, SectionTag.TOOLS):
            mv, off = by_tag[SectionTag.TOOLS][0]
            tools = read_tools(mv, len(self.clusters), off)
            self.clusters = with_tools(self.clusters, tools, self.params.n_vertices,
                                       by_tag[SectionTag.CLUSTERS][0][1])
        coefs = by_tag.get(SectionTag.COEFFICIENTS, [])
        if len(coefs) != len(self.clusters):
            raise CorruptStreamError(
                f"{len(self.clusters)} clusters but {len(coefs)} COEFFICIENTS sections",
                section="COEFFICIENTS")
        self.isolated = None
        if _at_most_one(by_tag, SectionTag.ISOLATED):
            mv, off = by_tag[SectionTag.ISOLATED][0]
            self.isolated = read_isolated(mv, self.params.n_frames, self.params.n_vertices,
                                          off)
        self.name, self.times = None, None
        if SectionTag.METADATA in by_tag:
            mv, off = by_tag[SectionTag.METADATA][0]
            self.name, self.times = read_metadata(mv, self.params.n_frames, off)

    def section(self, tag: SectionTag, index: int = 0) -> tuple[memoryview, int]:
        """Return ``(payload, offset)`` of the ``index``-th section with ``tag``."""
        return self._by_tag[tag][index]

    def section_sizes(self) -> dict[str, int]:
        """Return the payload bytes per section name (repeated tags summed)."""
        sizes: dict[str, int] = {}
        for tag, mv, _ in self.sections:
            sizes[tag.name] = sizes.get(tag.name, 0) + len(mv)
        return sizes


def stream_info(data: bytes | bytearray | memoryview) -> dict:
    """Return the header, parameters and bit budget by section of a single-resolution
    stream, without decoding payloads: the dict :func:`spectramesh.codec.stream_info`
    describes (it takes ghost streams too and calls this for the others)."""
    s = ParsedStream(data)
    p = s.params
    total = len(memoryview(data).cast("B"))
    cost = decode_cost(s)
    fv = p.n_frames * p.n_vertices
    sizes = s.section_sizes()
    overhead = total - sum(sizes.values())
    budget = {name: {"bytes": b, "bpvf": 8.0 * b / fv} for name, b in sizes.items()}
    budget["container"] = {"bytes": overhead, "bpvf": 8.0 * overhead / fv}
    return {
        "version": f"{s.header.version[0]}.{s.header.version[1]}",
        "bytes": total,
        "bpvf": 8.0 * total / fv,
        "bpvf_without_connectivity": 8.0 * (total - sizes.get("CONNECTIVITY", 0)) / fv,
        "frames": p.n_frames,
        "vertices": p.n_vertices,
        "faces": p.n_faces,
        "fps": p.fps or None,
        "name": s.name,
        "keyframe": p.keyframe.name.lower(),
        "decoder": [f.name.lower() for f in DecoderFlags if f and p.decoder & f],
        "clusters": [_cluster_info(s, j, c) for j, c in enumerate(s.clusters)],
        "sections": budget,
        "decode_cost": dict(cost.as_dict(), within_default_limits=_within_defaults(s)),
    }


def _within_defaults(stream: ParsedStream) -> bool:
    try:
        check_limits(stream, None)
    except DecodeLimitError:
        return False
    return True


def _cluster_info(s: ParsedStream, j: int, c: ClusterInfo) -> dict:
    """One cluster of :func:`stream_info`: its tool and what it codes with."""
    d = {"frames": int(c.frames.size), "key_frame": c.key_frame, "tool": c.tool.name.lower(),
         "bases": c.k if c.tool.spectral else None, "bands": int(c.steps.size),
         "step_min": float(c.steps.min()), "step_max": float(c.steps.max())}
    if c.tool != ClusterTool.PREDICTIVE:
        mv, _ = s.section(SectionTag.COEFFICIENTS, j)
        if len(mv):
            try:
                d.update(block_header(mv))
            except FormatError:
                d.update(rank=None)
    return d
