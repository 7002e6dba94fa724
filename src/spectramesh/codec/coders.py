"""The per-cluster coders, encoder and decoder side by side (Draco's layout: one
definition per stage, so the two cannot drift apart).

A cluster is coded by one tool (:class:`~spectramesh.codec.params.ClusterTool`):

- ``PREDICTIVE`` (format 1.0): the closed-loop predictive coder of a cluster's
  manifold-harmonic coefficients (:func:`encode_cluster`);
- ``SPECTRAL_PCA``: a trajectory PCA of those coefficients (:func:`encode_cluster_spectral`);
- ``VERTEX_PCA``: a trajectory PCA of the vertex positions, no basis, no key-frame
  (:func:`encode_cluster_vertex`).

The spectral tools rebuild the basis of the decoded key-frame on both sides
(:func:`basis_of`, :class:`ClusterState`) and reconstruct the frames the same way, with
the per-frame transfer choice of :func:`transfer_choice`. :func:`decode_cluster` decodes
any of them.
"""

from __future__ import annotations

import numpy as np

from ..coding.coefficients import decode_cluster_coefficients, encode_cluster_coefficients
from ..coding.keyframes import Traversal
from ..coding.trajectory import (
    BlockShape,
    Layout,
    SpatialCoder,
    decode_block,
    encode_block,
    svd_layout,
)
from ..errors import CorruptStreamError, InputError
from ..geometry.gradients import doublearea
from ..spectral import EigenSolverError, SpectralBasis
from ..transfer import DeformationTransfer
from .components import band_steps
from .params import ClusterInfo, ClusterTool, DecoderFlags, MassKind


def encode_cluster(K, F, Y, k_req: int, mass: str, coef_step: float, tilt: float,
                   decoder: int, want_frames: bool = False):
    """Code one cluster's coefficients; return ``(payload, k, bands, steps, transfer)``.

    With ``FRAME_CHOICE`` the encoder runs the decoder's reconstruction of every coded
    frame both ways (deformation transfer, or the low-frequency pose alone) from exactly
    what the decoder will have, and keeps per frame the one closer to the input:
    transfer brings back the key-frame's details, but it hurts poses far from the
    key-frame's. ``transfer`` is that ``(n,) bool`` mask, or None.

    Parameters
    ----------
    K : (V,3) float64
        The decoded key-frame (bit-identical to the decoder's).
    F : (T,3) int64
    Y : (n,V,3) float64
        The cluster's coded frames, aligned, in time order.
    k_req : int
        Requested basis size.
    mass : str
        Mass matrix kind.
    coef_step : float
        Relative step: the step is ``coef_step * diagonal(K) * sqrt(area(K))``, the
        key-frame's own size (not the animation's extent, which global motion inflates),
        so the same setting means the same precision on every mesh.
    tilt : float
        Step growth with frequency band.
    decoder : int
        The stream's decoder flags.
    want_frames : bool
        Also return the decoded frames ``(n, V, 3)`` (a sixth item).
    """
    basis = basis_of(K, F, k_req, mass)
    C = basis.project(Y) if len(Y) else np.zeros((0, basis.k, 3))
    C_key = basis.project(K)
    used = np.unique(F)
    diag = float(np.linalg.norm(np.ptp(K[used], axis=0))) or 1.0
    scale = coef_step * diag * np.sqrt(max(surface_area(K, F), 1e-300))
    bands, steps = band_steps(basis, scale, tilt)  # small components: components.py
    payload, C_hat = encode_cluster_coefficients(C, C_key, steps, bands)
    if want_frames:
        transfer, out = frame_choice(basis, K, F, Y, C_hat, C_key, decoder, return_frames=True)
        return payload, basis.k, bands, steps, transfer, out
    transfer = frame_choice(basis, K, F, Y, C_hat, C_key, decoder)
    return payload, basis.k, bands, steps, transfer


def basis_of(K, F, k_req: int, mass: str) -> SpectralBasis:
    """Return the canonical basis of ``k_req`` vectors of decoded key-frame ``K`` (the
    decoder's :class:`ClusterState` builds the same); a mesh that has none is an
    :class:`~spectramesh.errors.InputError` that says what to raise."""
    try:
        return SpectralBasis(K, F, k_req, mass=mass)
    except (EigenSolverError, np.linalg.LinAlgError) as exc:
        raise InputError(
            f"no manifold-harmonic basis for a key-frame ({exc}); a part of the mesh may be "
            "too small for the key-frame quantisation: raise keyframe_bits") from exc


def frame_choice(basis, K, F, Y, C_hat, C_key, decoder: int, *, return_frames: bool = False):
    """Return the per-frame transfer mask ``(n,) bool`` the encoder sends, or None.

    With ``FRAME_CHOICE`` the encoder runs the decoder's reconstruction of every coded
    frame both ways (deformation transfer, or the low-frequency pose alone) from exactly
    what the decoder will have, and keeps per frame the one closer to the input.
    ``return_frames``: also return the decoded frames ``(n, V, 3)`` (rate control).
    """
    flags = DecoderFlags(decoder)
    transfer, out = None, None
    need = return_frames or (flags & DecoderFlags.FRAME_CHOICE)
    if len(Y) and need:
        P = basis.reconstruct(C_hat)
        dt = (DeformationTransfer(K, F, basis.reconstruct(C_key))
              if flags & DecoderFlags.DEFORMATION_TRANSFER else None)
        transfer, out = transfer_choice(basis, dt, P, C_hat, Y, flags)
    elif flags & DecoderFlags.FRAME_CHOICE and flags & DecoderFlags.DEFORMATION_TRANSFER:
        transfer = np.zeros(0, dtype=bool)
    if flags & DecoderFlags.FRAME_CHOICE and flags & DecoderFlags.DEFORMATION_TRANSFER \
            and transfer is None:
        transfer = np.zeros(len(Y), dtype=bool)
    return (transfer, out) if return_frames else transfer


def transfer_choice(basis, dt, P: np.ndarray, C_hat: np.ndarray, Y: np.ndarray,
                    flags: DecoderFlags):
    """Return ``(transfer mask (n,) bool or None, decoded frames (n, V, 3))``: the frames
    as the decoder makes them from the low-frequency poses ``P`` (``basis`` applied to
    ``C_hat``), and with ``FRAME_CHOICE`` the per-frame choice the encoder sends.

    ``dt`` is the cluster's :class:`~spectramesh.transfer.DeformationTransfer` (None
    without ``DEFORMATION_TRANSFER``: the poses are the frames). With ``FRAME_CHOICE``
    each frame keeps the transfer when it is closer to the input ``Y`` than the pose
    alone: transfer brings back the key-frame's details, but it hurts poses far from the
    key-frame's. The one definition of the choice, for the encoder and rate control.
    """
    if dt is None:
        # no transfer to choose; the mask the reader expects with FRAME_CHOICE says so
        return (np.zeros(len(P), dtype=bool) if flags & DecoderFlags.FRAME_CHOICE else None), P
    re = (basis.U, basis.M, C_hat) if flags & DecoderFlags.REIMPOSE else None
    T = dt.transfer(P, reimpose=re)
    if flags & DecoderFlags.FRAME_CHOICE:
        use = ((T - Y) ** 2).sum(axis=(1, 2)) < ((P - Y) ** 2).sum(axis=(1, 2))
        return use, np.where(use[:, None, None], T, P)
    return None, T


def spectral_scale(K: np.ndarray, F: np.ndarray) -> float:
    """Return the factor from a relative trajectory step to a coefficient step.

    ``diagonal * sqrt(area / vertices)`` of the key-frame: with an M-orthonormal basis a
    coefficient error ``d`` moves the vertices by about ``d * sqrt(vertices / area)`` in
    RMS, so this step gives the same error per vertex as ``diagonal`` times the relative
    step does in the vertex domain.
    """
    used = np.unique(F)
    diag = float(np.linalg.norm(np.ptp(K[used], axis=0))) or 1.0
    return diag * np.sqrt(max(surface_area(K, F), 1e-300) / max(used.size, 1))


def rank_for_step(s: np.ndarray, q: float, entries: int) -> int:
    """Return the fewest components whose truncation error is below the quantisation
    error of step ``q`` over ``entries`` values (components below the noise do not pay)."""
    s = np.asarray(s, dtype=np.float64)
    tail = np.sqrt(np.concatenate([np.cumsum((s ** 2)[::-1])[::-1], [0.0]]))
    noise = q * np.sqrt(max(entries, 1) / 12.0)
    return int(max(1, np.argmax(tail <= noise))) if s.size else 0


def encode_cluster_spectral(K, F, Y, k_req: int, mass: str, step: float, tilt: float,
                            decoder: int, rank: int | None, layout: int,
                            want_frames: bool = False):
    """Code one cluster by a trajectory PCA of its spectral coefficients.

    Returns ``(payload, k, bands, steps, transfer)`` as :func:`encode_cluster`.
    ``step`` is relative to the bounding-box diagonal (see :func:`spectral_scale`).
    """
    basis = basis_of(K, F, k_req, mass)
    C_key = basis.project(K)
    q = step * spectral_scale(K, F)
    bands, steps = band_steps(basis, q, tilt)  # small components: components.py
    n = len(Y)
    if n == 0:
        out = (b"", basis.k, bands, steps, frame_choice(basis, K, F, Y, None, C_key, decoder))
        return out + (np.zeros((0,) + K.shape),) if want_frames else out
    C = basis.project(Y)
    Z = (C - C_key).transpose(1, 2, 0)
    lay = Layout(layout)
    shape = BlockShape(basis.k, n, SpatialCoder.BANDS, bands=bands)
    s, Vt = svd_layout(Z, lay)
    r = rank_for_step(s, q, Z.size) if rank is None else int(rank)
    blk = encode_block(Z, shape, rank=r, step=q, weight_steps=steps, layout=lay, svd=(s, Vt))
    C_hat = C_key + blk.Z_hat.transpose(2, 0, 1)
    if want_frames:
        transfer, out = frame_choice(basis, K, F, Y, C_hat, C_key, decoder, return_frames=True)
        return blk.data, basis.k, bands, steps, transfer, out
    transfer = frame_choice(basis, K, F, Y, C_hat, C_key, decoder)
    return blk.data, basis.k, bands, steps, transfer


def encode_cluster_vertex(Y, traversal: Traversal, q: float, rank: int | None, layout: int):
    """Code one cluster by a trajectory PCA of its vertex positions.

    Parameters
    ----------
    Y : (n, V, 3) float64
        The cluster's frames (aligned), in time order.
    traversal : Traversal
        The mesh's prediction order (:func:`~spectramesh.coding.keyframes.coding_order`).
    q : float
        The step (length units).
    rank : int or None
        Components (None: :func:`rank_for_step`).
    layout : Layout

    Returns
    -------
    payload : bytes
    Y_hat : (n, V, 3) float64
        What the decoder reconstructs.
    """
    Z = np.ascontiguousarray(np.asarray(Y, dtype=np.float64).transpose(1, 2, 0))
    lay = Layout(layout)
    shape = BlockShape(Z.shape[0], Z.shape[2], SpatialCoder.MESH, traversal=traversal,
                       mean=True)
    mean = np.rint(Z.mean(axis=0) / (q / np.sqrt(Z.shape[0]))) * (q / np.sqrt(Z.shape[0]))
    s, Vt = svd_layout(Z - mean[None], lay)
    r = rank_for_step(s, q, Z.size) if rank is None else int(rank)
    blk = encode_block(Z, shape, rank=r, step=q, weight_steps=[q], layout=lay, svd=(s, Vt))
    return blk.data, blk.Z_hat.transpose(2, 0, 1)


def vertex_info(frames: np.ndarray, n_vertices: int, q: float, decoder: int) -> ClusterInfo:
    """The CLUSTERS entry of a vertex-domain cluster of ``frames``: no key frame, ``k = V``
    in one band of step ``q``, and (with ``FRAME_CHOICE``) an all-false transfer mask."""
    mask = (np.zeros(frames.size, dtype=bool)
            if DecoderFlags(decoder) & DecoderFlags.FRAME_CHOICE else None)
    return ClusterInfo(frames, -1, n_vertices, n_vertices,
                       np.array([0, n_vertices], dtype=np.int64), np.array([q]), mask,
                       ClusterTool.VERTEX_PCA)


def surface_area(V: np.ndarray, F: np.ndarray) -> float:
    """Return the total triangle area of ``V (n,3)``, ``F (m,3)``."""
    return float(0.5 * doublearea(V, F).sum())


# --------------------------------------------------------------------------- decoder side


class ClusterState:
    """What it takes to decode any frame of one cluster: its basis, its decoded
    coefficients and its factored deformation transfer (built once, used per frame).

    Parameters
    ----------
    j : int
        Cluster index (for messages).
    K : (V,3) float64
        The cluster's decoded key-frame.
    faces : (T,3) int64
    info : ClusterInfo
        The cluster's entry of the CLUSTERS section.
    payload : bytes
        Its COEFFICIENTS section; ``offset`` is where that sits in the stream.
    decoder, mass : int
        ``PARAMS.decoder`` flags and ``PARAMS.mass``.
    """

    def __init__(self, j: int, K, faces: np.ndarray, info: ClusterInfo,
                 payload: bytes, offset: int, decoder: int, mass: int):
        self.flags = DecoderFlags(decoder)
        self.info, self.j, self.offset = info, j, offset
        self.coded = info.coded_frames
        self.dt = None
        if info.tool == ClusterTool.VERTEX_PCA:
            # ``K`` is the mesh's traversal here: no key-frame, no basis
            self.K = None
            n = int(info.k)
            shape = BlockShape(n, max(1, self.coded.size), SpatialCoder.MESH, traversal=K,
                               mean=True)
            Z = decode_block(payload, shape, info.steps, section="COEFFICIENTS",
                             base_offset=offset)
            self.Y = np.ascontiguousarray(Z.transpose(2, 0, 1))
            self.n_vertices = n
            return
        kind = "voronoi" if MassKind(mass) == MassKind.VORONOI else "barycentric"
        self.basis = SpectralBasis(K, faces, info.k_requested, mass=kind)
        if self.basis.k != info.k:
            raise CorruptStreamError(
                f"cluster {j}: the key-frame's basis has {self.basis.k} vectors, the "
                f"stream {info.k} (a key-frame that does not match its coefficients)",
                section="CLUSTERS")
        self.K = K
        self.n_vertices = K.shape[0]
        C_key = self.basis.project(K)
        if info.tool == ClusterTool.SPECTRAL_PCA:
            if self.coded.size:
                shape = BlockShape(info.k, self.coded.size, SpatialCoder.BANDS,
                                   bands=info.bands)
                Z = decode_block(payload, shape, info.steps, section="COEFFICIENTS",
                                 base_offset=offset)
                self.C = C_key + Z.transpose(2, 0, 1)
            elif len(payload):
                raise CorruptStreamError(f"cluster {j}: coefficients for no coded frame",
                                         section="COEFFICIENTS", offset=offset)
            else:
                self.C = np.zeros((0, info.k, 3))
        else:
            self.C = decode_cluster_coefficients(payload, C_key, info.steps, info.bands,
                                                 self.coded.size, info.k, base_offset=offset)
        if self.coded.size and self.flags & DecoderFlags.DEFORMATION_TRANSFER:
            self.dt = DeformationTransfer(K, faces, self.basis.reconstruct(C_key))

    def frames(self, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(frames (n,), aligned positions (n, V, 3))`` for frames of this
        cluster (default: all of them, in time order)."""
        info = self.info
        frames = info.frames if frames is None else np.asarray(frames, dtype=np.int64)
        if info.tool == ClusterTool.VERTEX_PCA:
            return frames, self.Y[np.searchsorted(self.coded, frames)]
        out = np.empty((frames.size, self.n_vertices, 3))
        pos = np.searchsorted(self.coded, frames)
        is_coded = (pos < self.coded.size) & (self.coded[np.minimum(pos, self.coded.size - 1)]
                                              == frames) if self.coded.size else \
            np.zeros(frames.size, dtype=bool)
        if is_coded.any():
            idx = pos[is_coded]
            C = self.C[idx]
            with np.errstate(all="ignore"):  # damage shows as inf/NaN, refused below
                P = self.basis.reconstruct(C)
                if self.dt is not None and np.isfinite(P).all():
                    use = np.ones(idx.size, dtype=bool) if info.transfer is None else \
                        info.transfer[idx]
                    if use.any():
                        re = (self.basis.U, self.basis.M, C[use]) \
                            if self.flags & DecoderFlags.REIMPOSE else None
                        P[use] = self.dt.transfer(P[use], reimpose=re)
            if not np.isfinite(P).all():
                raise CorruptStreamError(
                    f"cluster {self.j}: the coefficients decode to non-finite positions",
                    section="COEFFICIENTS", offset=self.offset)
            out[is_coded] = P
        out[~is_coded] = self.K  # the key frame (callers ask only for the cluster's frames)
        return frames, out


def decode_cluster(j: int, K: np.ndarray, faces: np.ndarray, info: ClusterInfo,
                   payload: bytes, offset: int, decoder: int, mass: int,
                   frames: np.ndarray | None = None):
    """Decode one cluster; return ``(frames (n,), aligned positions (n, V, 3))``.

    Parameters are those of :class:`ClusterState`, plus ``frames``: which of the
    cluster's frames to produce (default all).
    """
    return ClusterState(j, K, faces, info, payload, offset, decoder, mass).frames(frames)
