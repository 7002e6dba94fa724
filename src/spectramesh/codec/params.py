"""Codec parameters and the PARAMS / CLUSTERS section payloads, shared by both sides.

The encoder writes and the decoder reads these payloads with the functions below, so the
two cannot drift apart (Draco's layout: one definition per stage).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import IntEnum, IntFlag

import numpy as np

from ..bitstream import ByteReader, ByteWriter
from ..coding.entropy import read_bands, write_bands
from ..errors import CorruptStreamError, TruncatedStreamError, UsageError

#: Limits a decoder enforces before allocating anything (see docs/format.md).
MAX_FRAMES = 1 << 24
MAX_VERTICES = 1 << 26
MAX_FACES = 1 << 27
MAX_CLUSTERS = 4096
MAX_BANDS = 256
#: The whole decoded animation must stay below this many float64 values.
MAX_OUTPUT_VALUES = 1 << 32
#: Expansion limits (docs/format.md, "Decoder limits"): what a stream of ``S`` bytes may
#: declare, so that a small stream cannot make the decoder allocate or loop without end.
#: ``frames * vertices <= MAX_VERTEX_FRAMES_PER_BYTE * S`` refuses only streams below
#: 8 / 2**16 = 1.2e-4 bits per vertex per frame; ``vertices + faces <=
#: MAX_ELEMENTS_PER_BYTE * (CONNECTIVITY + KEYFRAMES + ISOLATED bytes)`` only meshes
#: whose geometry and connectivity both cost almost nothing (a real mesh costs about a
#: byte per vertex; a flat regular grid about 0.3).
MAX_VERTEX_FRAMES_PER_BYTE = 1 << 16
MAX_ELEMENTS_PER_BYTE = 1 << 10
#: Fewest payload bytes of one frame in MOTION (six varints) and of the fixed MOTION
#: fields (u8 rot_bits, f64 trans_step); of one cluster's entry in CLUSTERS.
MOTION_BYTES_PER_FRAME = 6
MOTION_FIXED_BYTES = 9
CLUSTER_ENTRY_MIN_BYTES = 13


class KeyframeMethod(IntEnum):
    """How key-frames were chosen. Values are fixed forever."""

    MEDOID = 0
    AVERAGE = 1


class DecoderFlags(IntFlag):
    """How the decoder rebuilds a non-key frame. Bits are fixed forever."""

    NONE = 0
    DEFORMATION_TRANSFER = 1  #: transfer the key-frame's details (Sumner & Popović)
    REIMPOSE = 2  #: put the transmitted low frequencies back after the transfer
    FRAME_CHOICE = 4  #: CLUSTERS says per frame whether to transfer (else low-pass only)


class ClusterTool(IntEnum):
    """How a cluster's frames are coded (format 1.1, ``TOOLS``). Values are fixed forever."""

    #: spectral coefficients, quantised per band and predicted over time (format 1.0)
    PREDICTIVE = 0
    #: spectral coefficient trajectories, a low-rank temporal transform (trajectory PCA)
    SPECTRAL_PCA = 1
    #: vertex trajectories, a low-rank temporal transform, weights predicted over the mesh;
    #: no key-frame, no basis, no transfer
    VERTEX_PCA = 2

    @property
    def spectral(self) -> bool:
        """Whether the cluster has a key-frame and a manifold-harmonic basis."""
        return self != ClusterTool.VERTEX_PCA


class MassKind(IntEnum):
    """Mass matrix of the manifold-harmonic basis. Values are fixed forever."""

    VORONOI = 0
    BARYCENTRIC = 1


_DECODER_DEFINED = int(DecoderFlags.DEFORMATION_TRANSFER | DecoderFlags.REIMPOSE
                       | DecoderFlags.FRAME_CHOICE)


#: Default key-frame bits of the PREDICTIVE tool (format 1.0 behaviour).
DEFAULT_KEYFRAME_BITS = 11
#: Default coefficient step of the PREDICTIVE tool.
DEFAULT_COEF_STEP = 5e-5
#: Default relative step of the trajectory tools (``pca_step``).
DEFAULT_PCA_STEP = 2e-3

TOOL_NAMES = {"predictive": ClusterTool.PREDICTIVE, "spectral": ClusterTool.SPECTRAL_PCA,
              "vertex": ClusterTool.VERTEX_PCA}


@dataclass
class EncodeParams:
    """What the encoder may be asked for; every field has a default that works.

    Without a target and without fixed parameters, the encoder aims at
    :data:`DEFAULT_TARGET_KG`. With a target (``target_kg``, ``target_bpvf``,
    ``target_lr_rel`` or the deprecated ``target_lr``), rate control chooses the tool,
    clusters, bases, rank, steps and the key-frame precision itself; the fixed
    parameters given alongside constrain it. Fixed parameters alone (``clusters``,
    ``bases``, ``coef_step``, ...) without a ``tool`` give the format 1.0 coder
    (PREDICTIVE) with exactly those settings.

    Parameters
    ----------
    clusters : int or None
        Number of pose clusters J (None: ``round(frames / 30)`` clamped to 1..10).
    bases : int or None
        Basis size K per cluster (None: ``min(1000, vertices // 3)``, at least 8).
    keyframe : {"medoid", "average"}
        Key-frame of a cluster: its medoid (default) or the edge-space average.
    keyframe_bits : int or None
        Quantisation bits of the key-frame positions (4..24; None: 11, or rate control's
        choice).
    coef_step : float or None
        PREDICTIVE coefficient step, relative to ``diagonal * sqrt(area)`` of each
        key-frame (coefficients scale as length times the square root of area).
    step_tilt : float
        Growth of the step with frequency band (0: one step for all bands).
    rot_bits : int
        Bits per quantised quaternion component of the rigid motion.
    trans_step : float
        Translation step relative to the bounding-box diagonal.
    decoder : DecoderFlags
        Reconstruction used by the decoder.
    mass : {"voronoi", "barycentric"}
        Mass matrix of the basis.
    tool : {"auto", "predictive", "spectral", "vertex"}
        Coding tool of the clusters: format 1.0's predictive spectral coder, a trajectory
        PCA of the spectral coefficients (with deformation transfer), or a trajectory
        PCA of the vertex positions (no basis, no key-frame).
    rank : int or None
        Temporal components of the trajectory tools (None: chosen).
    pca_step : float or None
        Step of the trajectory tools relative to the bounding-box diagonal (the spectral
        tool scales it to the same error per vertex).
    layout : {"auto", "trajectory", "shape"}
        Matrix layout of the trajectory PCA (see :mod:`spectramesh.coding.trajectory`).
    align : bool or None
        Remove each frame's rigid motion first (None: yes, unless rate control finds it
        does not pay).
    target_kg, target_bpvf, target_lr_rel : float or None
        Rate-control targets: the largest KG error (%), the largest size (bits per vertex
        per frame, whole file) or the largest relative local-rigidity error LR_rel (%:
        the 1-ring LR divided by the original's own edge energy,
        :func:`spectramesh.metrics.lr_rel`; unchanged when the mesh is scaled).
    target_lr : float or None
        Deprecated: the largest LR in absolute units (length squared, so it depends on
        the mesh's scale); ``target_lr_rel`` is the scale-free form.
    max_kg : float or None
        With an LR target only: the largest KG error (%) the stream may have, whatever
        the LR (None: :data:`~spectramesh.codec.defaults.DEFAULT_MAX_KG`). Where the
        bound binds, the stream is the smallest within it (its LR below the target).
    ghost : int, bool or None
        The multi-resolution scheme (:mod:`spectramesh.codec.ghost`): code a decimated
        "ghost" of about this many vertices and restore the full mesh's detail from
        full-resolution key-frames. None: automatic (above
        :data:`~spectramesh.codec.ghost.AUTO_GHOST_VERTICES` vertices); True: the default
        size; False or 0: never.
    any_face_order : bool
        Code the faces in the connectivity coder's own order (each face may come back
        cyclically rotated, never flipped; the vertex order stays exact): 2-4x smaller
        connectivity. Off by default: the decoded faces are then the caller's exactly.
    """

    clusters: int | None = None
    bases: int | None = None
    keyframe: str = "medoid"
    keyframe_bits: int | None = None
    coef_step: float | None = None
    step_tilt: float = 0.0
    rot_bits: int = 16
    trans_step: float = 1e-5
    decoder: DecoderFlags = field(
        default=DecoderFlags.DEFORMATION_TRANSFER | DecoderFlags.REIMPOSE
        | DecoderFlags.FRAME_CHOICE)
    mass: str = "voronoi"
    tool: str = "auto"
    rank: int | None = None
    pca_step: float | None = None
    layout: str = "auto"
    align: bool | None = None
    target_kg: float | None = None
    target_bpvf: float | None = None
    target_lr: float | None = None
    target_lr_rel: float | None = None
    max_kg: float | None = None
    ghost: int | bool | None = None
    any_face_order: bool = False

    @property
    def targets(self) -> dict:
        """The rate-control targets that are set, ``{"kg": X, ...}``."""
        return {k: float(v) for k, v in (("kg", self.target_kg), ("bpvf", self.target_bpvf),
                                          ("lr", self.target_lr),
                                          ("lr_rel", self.target_lr_rel)) if v is not None}

    @property
    def fixed(self) -> bool:
        """Whether fixed parameters were given that select format 1.0's coder."""
        return self.tool == "auto" and not self.targets and any(
            v is not None for v in (self.clusters, self.bases, self.coef_step))

    def check(self) -> None:
        """Raise :class:`UsageError` for a value no encoder can honour."""
        if self.clusters is not None and int(self.clusters) < 1:
            raise UsageError(f"clusters must be >= 1, got {self.clusters}")
        if self.bases is not None and int(self.bases) < 1:
            raise UsageError(f"bases must be >= 1, got {self.bases}")
        if self.keyframe not in ("medoid", "average"):
            raise UsageError(f"keyframe must be 'medoid' or 'average', got {self.keyframe!r}")
        if self.keyframe_bits is not None and not 4 <= int(self.keyframe_bits) <= 24:
            raise UsageError(f"keyframe_bits must be in 4..24, got {self.keyframe_bits}")
        for name in ("coef_step", "trans_step", "pca_step"):
            v = getattr(self, name)
            if v is None:
                continue
            v = float(v)
            if not (np.isfinite(v) and v > 0):
                raise UsageError(f"{name} must be a positive number, got {v}")
        if not (np.isfinite(self.step_tilt) and self.step_tilt >= 0):
            raise UsageError(f"step_tilt must be >= 0, got {self.step_tilt}")
        if not 4 <= int(self.rot_bits) <= 24:
            raise UsageError(f"rot_bits must be in 4..24, got {self.rot_bits}")
        if self.mass not in ("voronoi", "barycentric"):
            raise UsageError(f"mass must be 'voronoi' or 'barycentric', got {self.mass!r}")
        if int(self.decoder) & ~_DECODER_DEFINED:
            raise UsageError(f"unknown decoder flags {int(self.decoder):#x}")
        if self.tool != "auto" and self.tool not in TOOL_NAMES:
            raise UsageError(f"tool must be 'auto' or one of {sorted(TOOL_NAMES)}, "
                             f"got {self.tool!r}")
        if self.layout not in ("auto", "trajectory", "shape"):
            raise UsageError(f"layout must be 'auto', 'trajectory' or 'shape', "
                             f"got {self.layout!r}")
        if self.rank is not None and int(self.rank) < 1:
            raise UsageError(f"rank must be >= 1, got {self.rank}")
        for name, v in self.targets.items():
            if not (np.isfinite(v) and v > 0):
                raise UsageError(f"target_{name} must be a positive number, got {v}")
        if self.ghost is not None and not isinstance(self.ghost, (bool, int, np.integer)):
            raise UsageError(f"ghost must be a vertex count or True/False, got {self.ghost!r}")
        if self.ghost is not None and not isinstance(self.ghost, bool) and int(self.ghost) < 0:
            raise UsageError(f"ghost must be >= 0, got {self.ghost}")
        if self.max_kg is not None:
            v = float(self.max_kg)
            if not (np.isfinite(v) and v > 0):
                raise UsageError(f"max_kg must be a positive number, got {self.max_kg}")
            if not {"lr", "lr_rel"} & set(self.targets):
                raise UsageError("max_kg bounds the KG error of an LR target "
                                 "(target_lr_rel or target_lr); give one")
        if len(self.targets) > 1:
            raise UsageError(f"give one target, not {len(self.targets)} "
                             f"({', '.join('target_' + k for k in self.targets)})")


def default_clusters(n_frames: int) -> int:
    """Return the default cluster count for ``n_frames`` frames (about one per 30)."""
    return int(min(10, max(1, round(n_frames / 30))))


def default_bases(n_vertices: int) -> int:
    """Return the default basis size for a mesh of ``n_vertices`` vertices."""
    # A third of the spectrum on small meshes (their details are coarse), at most 1000
    # (measured: chicken, 3030 v, KG 1.18 % at K=600 vs 0.73 % at K=1000 for ~1.3 bpvf).
    return int(min(1000, max(8, n_vertices // 3)))


# --------------------------------------------------------------------------- PARAMS


@dataclass(frozen=True)
class StreamParams:
    """The PARAMS section: global counts and choices."""

    n_frames: int
    n_vertices: int
    n_faces: int
    fps: float  # 0.0: unknown
    keyframe: KeyframeMethod
    decoder: DecoderFlags
    mass: MassKind
    #: (3,) float64: positions are coded relative to this point (the reference frame's
    #: centroid), so that rigid motions rotate about the mesh, not about a far origin.
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)


def write_params(p: StreamParams) -> bytes:
    """Return the PARAMS payload (layout in docs/format.md)."""
    w = ByteWriter()
    w.varint(p.n_frames).varint(p.n_vertices).varint(p.n_faces).f64(p.fps)
    w.u8(int(p.keyframe)).u8(int(p.decoder)).u8(int(p.mass))
    for x in p.origin:
        w.f64(float(x))
    return w.getvalue()


def _read_enum(r: ByteReader, cls, field: str):
    """Read a u8 enumeration value; an unknown one is corrupt."""
    at = r.pos
    v = r.u8(field)
    try:
        return cls(v)
    except ValueError:
        raise r.corrupt(f"unknown {field} {v}", at=at) from None


def read_params(data, offset: int = 0) -> StreamParams:
    """Parse and check a PARAMS payload."""
    r = ByteReader(data, section="PARAMS", base_offset=offset)
    n_frames = r.varint("frame count", max_value=MAX_FRAMES)
    n_vertices = r.varint("vertex count", max_value=MAX_VERTICES)
    n_faces = r.varint("face count", max_value=MAX_FACES)
    if n_frames < 1 or n_vertices < 3 or n_faces < 1:
        raise r.corrupt(f"empty animation ({n_frames} frames, {n_vertices} vertices, "
                        f"{n_faces} faces)", at=0)
    if n_frames * n_vertices * 3 > MAX_OUTPUT_VALUES:
        raise r.corrupt(f"{n_frames} frames of {n_vertices} vertices exceed the decoder's "
                        f"output limit", at=0)
    at = r.pos
    fps = r.f64("fps")
    if fps < 0:
        raise r.corrupt(f"negative fps {fps}", at=at)
    keyframe = _read_enum(r, KeyframeMethod, "key-frame method")
    at = r.pos
    dec = r.u8("decoder flags")
    if dec & ~_DECODER_DEFINED:
        raise r.corrupt(f"decoder flags {dec:#x} set reserved bits", at=at)
    mass = _read_enum(r, MassKind, "mass kind")
    at = r.pos
    origin = tuple(r.f64("origin") for _ in range(3))
    if max(abs(x) for x in origin) > 1e300:
        raise r.corrupt("origin beyond 1e300", at=at)
    r.expect_end("PARAMS")
    return StreamParams(n_frames, n_vertices, n_faces, fps, keyframe, DecoderFlags(dec), mass,
                        origin)


def check_stream_budget(p: StreamParams, section_sizes: dict[str, int], stream_bytes: int,
                        motion_offset: int | None = None) -> None:
    """Refuse counts that the bytes of the stream cannot justify, before any allocation.

    Parameters
    ----------
    p : StreamParams
        The parsed PARAMS section.
    section_sizes : dict
        Payload bytes per section name (``"MOTION"``, ``"CONNECTIVITY"``, ...; repeated
        tags summed; absent sections may be left out).
    stream_bytes : int
        Length of the whole stream.
    motion_offset : int, optional
        Stream offset of the MOTION payload, for the message.

    Raises
    ------
    TruncatedStreamError
        MOTION is shorter than ``9 + 6 * frames`` bytes (every frame takes six varints).
    CorruptStreamError
        ``frames * vertices > 2**16 * stream_bytes``, or ``vertices + faces > 2**10 *``
        the bytes of CONNECTIVITY, KEYFRAMES and ISOLATED together.
    """
    motion = int(section_sizes.get("MOTION", 0))
    need = MOTION_FIXED_BYTES + MOTION_BYTES_PER_FRAME * p.n_frames
    if motion < need:
        raise TruncatedStreamError(
            f"{p.n_frames} frames need at least {need} bytes of motion, the section has "
            f"{motion}", section="MOTION", offset=motion_offset)
    if p.n_frames * p.n_vertices > MAX_VERTEX_FRAMES_PER_BYTE * int(stream_bytes):
        raise CorruptStreamError(
            f"{p.n_frames} frames of {p.n_vertices} vertices from {stream_bytes} bytes "
            f"exceed the expansion limit of {MAX_VERTEX_FRAMES_PER_BYTE} vertex-frames "
            f"per byte", section="PARAMS")
    mesh = sum(int(section_sizes.get(k, 0)) for k in ("CONNECTIVITY", "KEYFRAMES",
                                                       "ISOLATED"))
    if p.n_vertices + p.n_faces > MAX_ELEMENTS_PER_BYTE * mesh:
        raise CorruptStreamError(
            f"{p.n_vertices} vertices and {p.n_faces} faces from {mesh} bytes of "
            f"connectivity and geometry exceed the expansion limit of "
            f"{MAX_ELEMENTS_PER_BYTE} per byte", section="PARAMS")


# --------------------------------------------------------------------------- CLUSTERS


@dataclass(frozen=True)
class ClusterInfo:
    """One cluster as the CLUSTERS section describes it."""

    frames: np.ndarray  # (n,) int64, time order
    key_frame: int  # frame index reproduced by the key-frame itself, or -1
    k_requested: int
    k: int  # basis size actually used (whole eigenvalue clusters)
    bands: np.ndarray  # (n_bands+1,) int64
    steps: np.ndarray  # (n_bands,) float64
    #: (n_coded,) bool: transfer the key-frame's details onto this coded frame (else its
    #: low-frequency pose is the output); None when the stream has no per-frame choice.
    transfer: np.ndarray | None = None
    #: the coding tool (``TOOLS``; PREDICTIVE in format 1.0 streams)
    tool: ClusterTool = ClusterTool.PREDICTIVE

    @property
    def coded_frames(self) -> np.ndarray:
        """Frames whose coefficients are coded (all but the key frame)."""
        return self.frames[self.frames != self.key_frame]


def write_clusters(labels: np.ndarray, clusters: list[ClusterInfo]) -> bytes:
    """Return the CLUSTERS payload: frame labels, then per cluster its basis and steps
    (and its per-frame transfer mask, when the clusters carry one)."""
    w = ByteWriter().varint(len(clusters))
    write_bands(w, [np.asarray(labels, dtype=np.int64)])
    for c in clusters:
        w.varint(c.key_frame + 1).varint(c.k_requested).varint(c.k)
        w.varint(len(c.steps))
        for b in np.diff(c.bands):
            w.varint(int(b))
        w.array(np.asarray(c.steps, dtype=np.float64), np.float64)
        if c.transfer is not None:
            w.raw(np.packbits(np.asarray(c.transfer, dtype=bool)).tobytes())
    return w.getvalue()


def write_tools(clusters: list[ClusterInfo]) -> bytes:
    """Return the TOOLS payload (format 1.1): the cluster count, then a u8 tool each."""
    w = ByteWriter().varint(len(clusters))
    w.raw(bytes(int(c.tool) for c in clusters))
    return w.getvalue()


def read_tools(data, n_clusters: int, offset: int = 0) -> list[ClusterTool]:
    """Parse a TOOLS payload written for ``n_clusters`` clusters."""
    r = ByteReader(data, section="TOOLS", base_offset=offset)
    at = r.pos
    J = r.varint("cluster count", max_value=MAX_CLUSTERS)
    if J != n_clusters:
        raise r.corrupt(f"{J} tools for {n_clusters} clusters", at=at)
    at = r.pos
    raw = np.frombuffer(r.raw(J, "cluster tools"), dtype=np.uint8)
    out = []
    for j, v in enumerate(raw.tolist()):
        try:
            out.append(ClusterTool(v))
        except ValueError:
            raise r.corrupt(f"cluster {j}: unknown tool {v}", at=at + j) from None
    r.expect_end("TOOLS")
    return out


def with_tools(clusters: list[ClusterInfo], tools: list[ClusterTool], n_vertices: int,
               offset: int | None = None) -> list[ClusterInfo]:
    """Return the clusters with their tools, checking what each tool requires.

    A ``VERTEX_PCA`` cluster has no key frame and codes in the vertex domain: its entry
    must say ``k = V`` with one band.
    """
    out = []
    for j, (c, tool) in enumerate(zip(clusters, tools, strict=True)):
        if tool == ClusterTool.VERTEX_PCA and (c.key_frame >= 0 or c.k != n_vertices
                                               or c.steps.size != 1):
            raise CorruptStreamError(
                f"cluster {j}: a vertex-domain cluster needs no key frame, k = {n_vertices} "
                f"and one band", section="CLUSTERS", offset=offset)
        if tool == ClusterTool.VERTEX_PCA and c.transfer is not None and c.transfer.any():
            raise CorruptStreamError(f"cluster {j}: a vertex-domain cluster has no transfer",
                                     section="CLUSTERS", offset=offset)
        out.append(replace(c, tool=tool))
    return out


def read_clusters(data, n_frames: int, n_vertices: int, offset: int = 0, *,
                  frame_choice: bool = False) -> tuple[np.ndarray, list[ClusterInfo]]:
    """Parse and check a CLUSTERS payload; return the labels and the clusters.

    ``frame_choice``: the stream's PARAMS set ``FRAME_CHOICE``, so each cluster ends with
    its transfer mask.
    """
    r = ByteReader(data, section="CLUSTERS", base_offset=offset)
    J = r.varint("cluster count", max_value=min(MAX_CLUSTERS, n_frames))
    if J < 1:
        raise r.corrupt("no cluster", at=0)
    at = r.pos
    (labels,) = read_bands(r, [n_frames])
    if labels.size and (labels.min() < 0 or labels.max() >= J):
        raise r.corrupt(f"frame labels outside 0..{J - 1}", at=at)
    # Each cluster's entry takes at least 13 bytes: refuse a count the bytes cannot hold
    # before looping over it.
    if J * CLUSTER_ENTRY_MIN_BYTES > r.remaining:
        raise r.truncated(f"entries of {J} clusters", J * CLUSTER_ENTRY_MIN_BYTES)
    order = np.argsort(labels, kind="stable")  # the frames of each cluster, in time order
    ends = np.searchsorted(labels[order], np.arange(J + 1))
    out = []
    for j in range(J):
        frames = order[ends[j]:ends[j + 1]].astype(np.int64)
        at = r.pos
        key = r.varint(f"cluster {j} key frame", max_value=n_frames) - 1
        if key >= 0 and labels[key] != j:
            raise r.corrupt(f"cluster {j}: key frame {key} is not one of its frames", at=at)
        at = r.pos
        k_req = r.varint(f"cluster {j} requested basis size", max_value=n_vertices)
        k = r.varint(f"cluster {j} basis size", max_value=n_vertices)
        if k_req < 1 or k < 1:
            raise r.corrupt(f"cluster {j}: empty basis", at=at)
        nb = r.varint(f"cluster {j} band count", max_value=MAX_BANDS)
        if nb < 1:
            raise r.corrupt(f"cluster {j}: no band", at=r.pos)
        if nb * 9 > r.remaining:  # a width (>= 1 byte) and a step (8 bytes) per band
            raise r.truncated(f"cluster {j}: {nb} bands", nb * 9)
        at = r.pos
        widths = [r.varint(f"cluster {j} band width", max_value=k) for _ in range(nb)]
        if min(widths) < 1 or sum(widths) != k:
            raise r.corrupt(f"cluster {j}: band widths do not cover the {k} bases", at=at)
        at = r.pos
        steps = r.read_array(np.float64, nb, f"cluster {j} steps").astype(np.float64)
        if not np.all(np.isfinite(steps) & (steps > 0)):
            raise r.corrupt(f"cluster {j}: steps must be positive and finite", at=at)
        bands = np.concatenate([[0], np.cumsum(widths)]).astype(np.int64)
        transfer = None
        if frame_choice:
            n_coded = int(frames.size - (1 if key >= 0 else 0))
            at = r.pos
            raw = np.frombuffer(r.raw((n_coded + 7) // 8, f"cluster {j} transfer mask"),
                                dtype=np.uint8)
            bits = np.unpackbits(raw)
            if bits[n_coded:].any():
                raise r.corrupt(f"cluster {j}: transfer mask padding bits set", at=at)
            transfer = bits[:n_coded].astype(bool)
        out.append(ClusterInfo(frames, key, k_req, k, bands, steps, transfer))
    r.expect_end("CLUSTERS")
    return labels, out
