"""The encoder (Chen et al. section 3): rigid alignment, pose clustering, key-frames,
piece-wise manifold-harmonic bases and closed-loop coefficient coding."""

from __future__ import annotations

import warnings

import numpy as np

from ..animation import Animation
from ..bitstream import SectionTag, write_container
from ..cluster import keyframes as choose_keyframes
from ..cluster import kmedoids
from ..coding.coefficients import default_bands, default_steps, encode_cluster_coefficients
from ..coding.connectivity import encode_connectivity
from ..coding.keyframes import encode_keyframes
from ..errors import InputError
from ..geometry.rigid import align_frames, encode_motion, rigid_alignment
from ..spectral import EigenSolverError, SpectralBasis
from ..transfer import DeformationTransfer
from .components import keyframe_bits, null_band, separate_merged_vertices
from .isolated import isolated_vertices, write_isolated
from .metadata import write_metadata
from .parallel import run_tasks
from .params import (
    ClusterInfo,
    DecoderFlags,
    EncodeParams,
    KeyframeMethod,
    MassKind,
    StreamParams,
    default_bases,
    default_clusters,
    write_clusters,
    write_params,
)


def _bar(enabled: bool, desc: str, total: int):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(desc=desc, total=total, leave=False, unit="cluster")


def encode_cluster(K, F, Y, k_req: int, mass: str, coef_step: float, tilt: float,
                   decoder: int):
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
    """
    try:
        basis = SpectralBasis(K, F, k_req, mass=mass)
    except (EigenSolverError, np.linalg.LinAlgError) as exc:
        raise InputError(
            f"no manifold-harmonic basis for a key-frame ({exc}); a part of the mesh may be "
            "too small for the key-frame quantisation: raise keyframe_bits") from exc
    C = basis.project(Y) if len(Y) else np.zeros((0, basis.k, 3))
    C_key = basis.project(K)
    bands = default_bands(basis.k)
    used = np.unique(F)
    diag = float(np.linalg.norm(np.ptp(K[used], axis=0))) or 1.0
    scale = coef_step * diag * np.sqrt(max(surface_area(K, F), 1e-300))
    steps = default_steps(scale, bands, tilt=tilt)
    bands, steps = null_band(basis, bands, steps)  # small components: components.py
    payload, C_hat = encode_cluster_coefficients(C, C_key, steps, bands)
    flags = DecoderFlags(decoder)
    transfer = None
    if flags & DecoderFlags.FRAME_CHOICE and flags & DecoderFlags.DEFORMATION_TRANSFER:
        transfer = np.zeros(len(Y), dtype=bool)
        if len(Y):
            P = basis.reconstruct(C_hat)
            dt = DeformationTransfer(K, F, basis.reconstruct(C_key))
            re = (basis.U, basis.M, C_hat) if flags & DecoderFlags.REIMPOSE else None
            T = dt.transfer(P, reimpose=re)
            transfer = ((T - Y) ** 2).sum(axis=(1, 2)) < ((P - Y) ** 2).sum(axis=(1, 2))
    return payload, basis.k, bands, steps, transfer


def surface_area(V: np.ndarray, F: np.ndarray) -> float:
    """Return the total triangle area of ``V (n,3)``, ``F (m,3)``."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())


def encode(animation: Animation, *, progress: bool = False, stats: dict | None = None,
           workers: int | None = None, **params) -> bytes:
    """Compress an animation into a ``.smsh`` stream.

    Parameters
    ----------
    animation : Animation
        ``vertices (F,V,3)``, ``faces (T,3)``; any connectivity (boundaries, several
        components, non-manifold edges, unreferenced vertices) is accepted.
    progress : bool
        Show a progress bar over the clusters.
    stats : dict, optional
        Filled with what the encoder chose (clusters, bases, bytes per section, times).
    workers : int, optional
        Processes for the per-cluster work (default: the usable cores); the bytes are
        the same whatever the count.
    **params
        Fields of :class:`~spectramesh.codec.params.EncodeParams` (``clusters``,
        ``bases``, ``keyframe``, ``keyframe_bits``, ``coef_step``, ...).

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
    if not isinstance(animation, Animation):
        raise TypeError("encode() takes an Animation (see spectramesh.io.read)")
    X, F = animation.vertices, animation.faces
    n_frames, n = X.shape[:2]
    # Code positions relative to the reference frame's centroid: rigid motions then rotate
    # about the mesh, and a rotation's quantisation error stays a fraction of its size
    # however far from the coordinate origin the mesh sits.
    used = np.unique(F)
    origin = X[0, used].mean(axis=0)
    X = X - origin
    lo, hi = X.min(axis=(0, 1)), X.max(axis=(0, 1))
    diag = float(np.linalg.norm(hi - lo)) or 1.0

    # 1. Global motion, quantised first so the rest works on what the decoder undoes.
    R, t = rigid_alignment(X, X[0])
    motion_bytes, R_hat, t_hat = encode_motion(R, t, rot_bits=p.rot_bits,
                                               trans_step=p.trans_step * diag)
    Y = align_frames(X, R_hat, t_hat)

    # 2. Pose clusters (L1 K-medoids) and their key-frames.
    J = default_clusters(n_frames) if p.clusters is None else int(p.clusters)
    clustering = kmedoids(Y, J)
    J = len(clustering.medoids)
    keys = choose_keyframes(Y, F, clustering, method=p.keyframe)

    # 3. Static coding of the connectivity and the key-frames; decoded again (closed loop).
    conn_bytes = encode_connectivity(F, n)
    # Small components and merged vertices must survive the grid: see components.py.
    bits, why = keyframe_bits(keys, F, p.keyframe_bits)
    if why:
        warnings.warn(why, UserWarning, stacklevel=2)
    keys = separate_merged_vertices(keys, F, bits)
    key_bytes, K_hat = encode_keyframes(keys, F, bits=bits)

    # 4. Per cluster: the canonical basis of the decoded key-frame, coefficients coded.
    k_req = default_bases(n) if p.bases is None else int(p.bases)
    tasks = []
    for j in range(J):
        frames = np.asarray(clustering.members[j], dtype=np.int64)
        key = int(clustering.medoids[j]) if p.keyframe == "medoid" else -1
        coded = frames[frames != key]
        tasks.append((K_hat[j], F, Y[coded], k_req, p.mass, p.coef_step, p.step_tilt,
                      int(p.decoder)))
    bar = _bar(progress, "encode", J)
    results = run_tasks(encode_cluster, tasks, workers, progress=bar.update if bar else None)
    if bar:
        bar.close()
    infos, coef_payloads, ks = [], [], []
    for j, (payload, k, bands, steps, transfer) in enumerate(results):
        frames = np.asarray(clustering.members[j], dtype=np.int64)
        key = int(clustering.medoids[j]) if p.keyframe == "medoid" else -1
        # A request the mesh cannot honour was clamped (with a warning): the stream asks
        # the decoder for what was actually used.
        infos.append(ClusterInfo(frames, key, min(k_req, k), k, bands, steps, transfer))
        coef_payloads.append(payload)
        ks.append(k)

    sp = StreamParams(
        n_frames=n_frames, n_vertices=n, n_faces=int(F.shape[0]),
        fps=float(animation.fps or 0.0),
        keyframe=KeyframeMethod.MEDOID if p.keyframe == "medoid" else KeyframeMethod.AVERAGE,
        decoder=p.decoder,
        mass=MassKind.VORONOI if p.mass == "voronoi" else MassKind.BARYCENTRIC,
        origin=tuple(float(x) for x in origin),
    )
    sections = [
        (SectionTag.PARAMS, write_params(sp)),
        (SectionTag.CONNECTIVITY, conn_bytes),
        (SectionTag.KEYFRAMES, key_bytes),
        (SectionTag.MOTION, motion_bytes),
        (SectionTag.CLUSTERS, write_clusters(clustering.labels, infos)),
        *[(SectionTag.COEFFICIENTS, c) for c in coef_payloads],
    ]
    iso = isolated_vertices(F, n)
    if iso.size:
        step = diag / float(1 << p.keyframe_bits)
        sections.append((SectionTag.ISOLATED, write_isolated(Y, iso, step)))
    if animation.name or animation.times is not None:
        sections.append((SectionTag.METADATA, write_metadata(animation.name, animation.times)))
    data = write_container(None, sections)
    if stats is not None:
        stats.update(
            clusters=J, bases=ks, bases_requested=k_req, medoids=clustering.medoids.tolist(),
            keyframe_bits=bits,
            encode_s=time.perf_counter() - t_start, bytes=len(data),
        )
    return data
