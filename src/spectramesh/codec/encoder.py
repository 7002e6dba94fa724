"""The encoder (Chen et al. section 3): rigid alignment, pose clustering, key-frames,
piece-wise manifold-harmonic bases and closed-loop coefficient coding, with the coding tool
of each cluster (format 1.1) and the plan chosen by rate control
(:mod:`spectramesh.codec.ratecontrol`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
from threadpoolctl import threadpool_limits

from ..animation import Animation
from ..bitstream import SectionTag, write_container
from ..cluster import keyframes as choose_keyframes
from ..cluster import kmedoids
from ..coding.coefficients import encode_cluster_coefficients
from ..coding.connectivity import encode_connectivity, encode_connectivity_any_order
from ..coding.keyframes import Traversal, coding_order, encode_keyframes
from ..coding.trajectory import BlockShape, Layout, SpatialCoder, encode_block, svd_layout
from ..errors import InputError
from ..geometry.rigid import align_frames, encode_motion, rigid_alignment
from ..runtime.parallel import progress_bar, run_tasks
from ..spectral import EigenSolverError, SpectralBasis
from ..transfer import DeformationTransfer
from .components import band_steps, keyframe_bits, separate_merged_vertices
from .ghost import encode_ghost, ghost_target
from .isolated import isolated_vertices, write_isolated
from .metadata import write_metadata
from .params import (
    DEFAULT_COEF_STEP,
    DEFAULT_KEYFRAME_BITS,
    DEFAULT_PCA_STEP,
    TOOL_NAMES,
    ClusterInfo,
    ClusterTool,
    DecoderFlags,
    EncodeParams,
    KeyframeMethod,
    MassKind,
    StreamParams,
    default_bases,
    default_clusters,
    write_clusters,
    write_params,
    write_tools,
)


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
    basis = _basis_of(K, F, k_req, mass)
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


def _basis_of(K, F, k_req: int, mass: str) -> SpectralBasis:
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
        out = P
        if flags & DecoderFlags.DEFORMATION_TRANSFER:
            dt = DeformationTransfer(K, F, basis.reconstruct(C_key))
            re = (basis.U, basis.M, C_hat) if flags & DecoderFlags.REIMPOSE else None
            T = dt.transfer(P, reimpose=re)
            if flags & DecoderFlags.FRAME_CHOICE:
                transfer = ((T - Y) ** 2).sum(axis=(1, 2)) < ((P - Y) ** 2).sum(axis=(1, 2))
                out = np.where(transfer[:, None, None], T, P)
            else:
                out = T
    elif flags & DecoderFlags.FRAME_CHOICE and flags & DecoderFlags.DEFORMATION_TRANSFER:
        transfer = np.zeros(0, dtype=bool)
    if flags & DecoderFlags.FRAME_CHOICE and flags & DecoderFlags.DEFORMATION_TRANSFER \
            and transfer is None:
        transfer = np.zeros(len(Y), dtype=bool)
    return (transfer, out) if return_frames else transfer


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


def _pca_layout(layout: str, tool: ClusterTool) -> Layout:
    if layout == "trajectory":
        return Layout.TRAJECTORY
    if layout == "shape":
        return Layout.SHAPE
    # measured (cesium_man, chicken_crossing): trajectories are the better layout of the
    # vertex domain (a rigid part is rank 4), shapes slightly of the spectral domain
    return Layout.TRAJECTORY if tool == ClusterTool.VERTEX_PCA else Layout.SHAPE


def encode_cluster_spectral(K, F, Y, k_req: int, mass: str, step: float, tilt: float,
                            decoder: int, rank: int | None, layout: int,
                            want_frames: bool = False):
    """Code one cluster by a trajectory PCA of its spectral coefficients.

    Returns ``(payload, k, bands, steps, transfer)`` as :func:`encode_cluster`.
    ``step`` is relative to the bounding-box diagonal (see :func:`spectral_scale`).
    """
    basis = _basis_of(K, F, k_req, mass)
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


def surface_area(V: np.ndarray, F: np.ndarray) -> float:
    """Return the total triangle area of ``V (n,3)``, ``F (m,3)``."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())




# --------------------------------------------------------------------------- plans


@dataclass(frozen=True)
class Plan:
    """Everything the encoder decides: one tool for every cluster, and its settings.

    Attributes
    ----------
    tool : ClusterTool
    clusters : int
        Pose clusters J.
    bases : int or None
        Basis size K of the spectral tools.
    step : float
        PREDICTIVE: the relative coefficient step; trajectory tools: the step relative
        to the bounding-box diagonal.
    rank : int or None
        Components of the trajectory tools (None: from the step).
    layout : Layout or None
        Matrix layout of the trajectory tools.
    keyframe_bits : int
        Key-frame quantisation bits (spectral tools).
    align : bool
        Whether the rigid motion of each frame is removed first.
    """

    tool: ClusterTool
    clusters: int
    bases: int | None
    step: float
    rank: int | None = None
    layout: Layout | None = None
    keyframe_bits: int = DEFAULT_KEYFRAME_BITS
    align: bool = True

    def describe(self) -> dict:
        """JSON-ready summary."""
        d = {"tool": self.tool.name.lower(), "clusters": self.clusters, "step": self.step,
             "align": self.align}
        if self.tool.spectral:
            d.update(bases=self.bases, keyframe_bits=self.keyframe_bits)
        if self.tool != ClusterTool.PREDICTIVE:
            d.update(rank=self.rank, layout=None if self.layout is None else
                     self.layout.name.lower())
        return d


@dataclass
class Prepared:
    """The input made ready for any plan: centred, its motion found (not yet coded).

    Attributes
    ----------
    X : (F, V, 3) float64
        The input positions relative to ``origin``.
    F : (T, 3) int64
        The faces exactly as the decoder will have them (the caller's, or with
        ``any_face_order`` the connectivity coder's order).
    origin : (3,) float64
    diag : float
        Bounding-box diagonal of ``X``.
    R, t : (F,3,3), (F,3)
        Each frame's rigid motion from the reference frame (unquantised).
    """

    animation: Animation
    X: np.ndarray
    F: np.ndarray
    origin: np.ndarray
    diag: float
    R: np.ndarray
    t: np.ndarray
    _motion: dict = None  # align -> (bytes, R_hat, t_hat, Y)
    _traversal: Traversal | None = None
    _conn: bytes | None = None

    @property
    def n_frames(self) -> int:
        return int(self.X.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.X.shape[1])

    def motion(self, p: EncodeParams, align: bool):
        """Return ``(motion bytes, R_hat, t_hat, Y)``: the coded motion and the frames
        aligned by exactly what the decoder undoes (identity when ``align`` is False)."""
        if self._motion is None:
            self._motion = {}
        if align not in self._motion:
            if align:
                R, t = self.R, self.t
            else:
                R = np.broadcast_to(np.eye(3), (self.n_frames, 3, 3)).copy()
                t = np.zeros((self.n_frames, 3))
            data, R_hat, t_hat = encode_motion(R, t, rot_bits=p.rot_bits,
                                               trans_step=p.trans_step * self.diag)
            Y = align_frames(self.X, R_hat, t_hat) if align else self.X
            self._motion[align] = (data, R_hat, t_hat, Y)
        return self._motion[align]

    @property
    def traversal(self) -> Traversal:
        if self._traversal is None:
            self._traversal = coding_order(self.F, self.n_vertices)
        return self._traversal

    @property
    def connectivity(self) -> bytes:
        if self._conn is None:
            self._conn = encode_connectivity(self.F, self.n_vertices)
        return self._conn


def prepare(animation: Animation, *, any_face_order: bool = False) -> Prepared:
    """Return the input centred on the reference frame, with its rigid motion found.

    With ``any_face_order`` the faces are coded first, in the connectivity coder's own
    order, and everything after works on the faces the decoder will have.
    """
    if not isinstance(animation, Animation):
        raise TypeError("encode() takes an Animation (see spectramesh.io.read)")
    X, F = animation.vertices, animation.faces
    conn = None
    if any_face_order:
        conn, F = encode_connectivity_any_order(F, animation.n_vertices)
        F = np.asarray(F, dtype=np.int64)
    # Code positions relative to the reference frame's centroid: rigid motions then rotate
    # about the mesh, and a rotation's quantisation error stays a fraction of its size
    # however far from the coordinate origin the mesh sits.
    used = np.unique(F)
    origin = X[0, used].mean(axis=0)
    X = X - origin
    lo, hi = X.min(axis=(0, 1)), X.max(axis=(0, 1))
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    R, t = rigid_alignment(X, X[0])
    return Prepared(animation, X, F, origin, diag, R, t, _conn=conn)


def fixed_plan(prep: Prepared, p: EncodeParams) -> Plan:
    """Return the plan of explicit parameters (no rate control)."""
    nf, n = prep.n_frames, prep.n_vertices
    tool = ClusterTool.PREDICTIVE if p.tool == "auto" else TOOL_NAMES[p.tool]
    if tool == ClusterTool.PREDICTIVE:
        J = default_clusters(nf) if p.clusters is None else int(p.clusters)
        step = DEFAULT_COEF_STEP if p.coef_step is None else float(p.coef_step)
    else:
        J = 1 if p.clusters is None else int(p.clusters)
        step = DEFAULT_PCA_STEP if p.pca_step is None else float(p.pca_step)
    K = (default_bases(n) if p.bases is None else int(p.bases)) if tool.spectral else None
    layout = None if tool == ClusterTool.PREDICTIVE else _pca_layout(p.layout, tool)
    bits = DEFAULT_KEYFRAME_BITS if p.keyframe_bits is None else int(p.keyframe_bits)
    return Plan(tool, J, K, step, None if p.rank is None else int(p.rank), layout, bits,
                True if p.align is None else bool(p.align))




def encode(animation: Animation, *, progress: bool = False, stats: dict | None = None,
           workers: int | None = None, **params) -> bytes:
    """Compress an animation into a ``.smsh`` stream.

    Parameters
    ----------
    animation : Animation
        ``vertices (F,V,3)``, ``faces (T,3)``; any connectivity (boundaries, several
        components, non-manifold edges, unreferenced vertices) is accepted.
    progress : bool or callable
        Show a progress bar over the clusters (see
        :func:`~spectramesh.runtime.parallel.progress_bar`).
    stats : dict, optional
        Filled with what the encoder chose (the plan, clusters, bases, bytes, times and,
        with rate control, the target and the quality reached).
    workers : int, optional
        Processes for the per-cluster work (default: the usable cores); the bytes are
        the same whatever the count.
    **params
        Fields of :class:`~spectramesh.codec.params.EncodeParams`: a target
        (``target_kg``, ``target_bpvf``, ``target_lr``), or fixed settings (``clusters``,
        ``bases``, ``coef_step``, ``tool``, ``rank``, ``pca_step``, ...), and ``ghost``
        (the multi-resolution scheme; automatic on big meshes).

    Returns
    -------
    bytes
        The stream; :func:`spectramesh.decode` gives the animation back with the same
        faces and vertex order.
    """
    import time

    t_start = time.perf_counter()
    p = EncodeParams(**params)
    p.check()
    if isinstance(animation, Animation):
        n_ghost = ghost_target(p.ghost, animation.n_vertices)
        if n_ghost:  # big meshes: the multi-resolution scheme (codec/ghost.py)
            rest = {k: v for k, v in params.items() if k != "ghost"}
            with threadpool_limits(limits=1):  # (as below: bytes independent of BLAS)
                data = encode_ghost(animation, n_ghost, stats=stats, workers=workers,
                                    progress=progress, **rest)
            if stats is not None:
                stats["ghost"]["auto"] = p.ghost is None
            return data
    # BLAS on one thread for the whole encode, as in every per-cluster task: rate
    # control's factorisations round differently on two threads, and the bytes must not
    # depend on the machine's thread settings (a Dask worker has one BLAS thread).
    with threadpool_limits(limits=1):
        prep = prepare(animation, any_face_order=bool(p.any_face_order))
        report: dict = {}
        if p.targets or not (p.fixed or p.tool != "auto"):
            from .ratecontrol import choose_plan

            data, plan, report = choose_plan(prep, p, workers=workers, progress=progress)
        else:
            plan = fixed_plan(prep, p)
            data, report = encode_plan(prep, plan, p, workers=workers, progress=progress)
    if stats is not None:
        stats.update(report)
        if report.get("ranks") and plan.rank is None:
            plan = replace(plan, rank=max(report["ranks"]))
        stats.update(plan=plan.describe(), encode_s=time.perf_counter() - t_start,
                     bytes=len(data), tool=plan.tool.name.lower())
        # the settings actually used, under the names of EncodeParams
        if plan.tool == ClusterTool.PREDICTIVE:
            stats.update(coef_step=plan.step)
        else:
            stats.update(pca_step=plan.step, rank=plan.rank)
        if plan.tool.spectral:
            stats.update(keyframe_bits=report.get("keyframe_bits", plan.keyframe_bits))
    return data


def encode_plan(prep: Prepared, plan: Plan, p: EncodeParams, *, workers: int | None = None,
                progress: bool = False, want_frames: bool = False):
    """Encode ``prep`` with ``plan``; return ``(stream bytes, report)``.

    ``report`` holds the clusters, bases and ranks used, and with ``want_frames`` the
    aligned frames the decoder will produce (``"Y_hat"``, ``(F, V, 3)``) and the aligned
    input (``"Y"``), for rate control.
    """
    X, F = prep.X, prep.F
    n_frames, n = X.shape[:2]
    motion_bytes, R_hat, t_hat, Y = prep.motion(p, plan.align)
    tool = plan.tool

    # Pose clusters (L1 K-medoids) and, for the spectral tools, their key-frames.
    clustering = kmedoids(Y, max(1, int(plan.clusters)))  # clamps to the frames, warning
    J = len(clustering.medoids)
    K_hat = None
    bits = plan.keyframe_bits
    if tool.spectral:
        keys = choose_keyframes(Y, F, clustering, method=p.keyframe)
        # Small components and merged vertices must survive the grid: see components.py.
        bits, why = keyframe_bits(keys, F, plan.keyframe_bits)
        if why:
            warnings.warn(why, UserWarning, stacklevel=2)
        keys = separate_merged_vertices(keys, F, bits)
        key_bytes, K_hat = encode_keyframes(keys, F, bits=bits)
    else:
        key_bytes = b""

    tasks = []
    for j in range(J):
        frames = np.asarray(clustering.members[j], dtype=np.int64)
        if tool.spectral:
            key = int(clustering.medoids[j]) if p.keyframe == "medoid" else -1
            coded = frames[frames != key]
        else:
            coded = frames
        if tool == ClusterTool.PREDICTIVE:
            tasks.append((K_hat[j], F, Y[coded], int(plan.bases), p.mass, plan.step,
                          p.step_tilt, int(p.decoder), want_frames))
        elif tool == ClusterTool.SPECTRAL_PCA:
            tasks.append((K_hat[j], F, Y[coded], int(plan.bases), p.mass, plan.step,
                          p.step_tilt, int(p.decoder), plan.rank, int(plan.layout),
                          want_frames))
        else:
            tasks.append((Y[coded], prep.traversal, plan.step * prep.diag, plan.rank,
                          int(plan.layout)))
    fn = {ClusterTool.PREDICTIVE: encode_cluster,
          ClusterTool.SPECTRAL_PCA: encode_cluster_spectral,
          ClusterTool.VERTEX_PCA: encode_cluster_vertex}[tool]
    bar = progress_bar(progress, "encode", J)
    results = run_tasks(fn, tasks, workers, progress=bar.update if bar else None)
    if bar:
        bar.close()
    infos, coef_payloads, ks = [], [], []
    Y_hat = np.empty_like(Y) if want_frames else None
    flags = DecoderFlags(p.decoder)
    for j, res in enumerate(results):
        frames = np.asarray(clustering.members[j], dtype=np.int64)
        if tool.spectral:
            payload, k, bands, steps, transfer = res[:5]
            key = int(clustering.medoids[j]) if p.keyframe == "medoid" else -1
            if want_frames:
                coded = frames[frames != key]
                Y_hat[coded] = res[5]
                if key >= 0:
                    Y_hat[key] = K_hat[j]
            # A request the mesh cannot honour was clamped (with a warning): the stream
            # asks the decoder for what was actually used.
            infos.append(ClusterInfo(frames, key, min(int(plan.bases), k), k, bands, steps,
                                     transfer, tool))
        else:
            payload, Yc = res
            mask = (np.zeros(frames.size, dtype=bool)
                    if flags & DecoderFlags.FRAME_CHOICE else None)
            k = n
            infos.append(ClusterInfo(frames, -1, n, n, np.array([0, n], dtype=np.int64),
                                     np.array([plan.step * prep.diag]), mask, tool))
            if want_frames:
                Y_hat[frames] = Yc
        coef_payloads.append(payload)
        ks.append(k)
    data = assemble_stream(prep, p, plan, motion_bytes, Y, clustering.labels, key_bytes,
                           infos, coef_payloads)
    report = dict(clusters=J, bases=ks if tool.spectral else None,
                  bases_requested=plan.bases, medoids=clustering.medoids.tolist())
    if tool.spectral:
        report["keyframe_bits"] = bits  # raised for small components: components.py
    if tool != ClusterTool.PREDICTIVE:
        from ..coding.trajectory import block_header

        report["ranks"] = [block_header(c)["rank"] if c else 0 for c in coef_payloads]
        plan = replace(plan, rank=max(report["ranks"]))
    if want_frames:
        report.update(Y=Y, Y_hat=Y_hat)
    return data, report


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
