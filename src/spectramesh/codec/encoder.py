"""The single-resolution encoder of a plan (Chen et al. section 3): pose clusters and
their key-frames (:mod:`~spectramesh.codec.plan`), every cluster coded by its tool on
worker processes (:mod:`~spectramesh.codec.coders`), the stream assembled
(:mod:`~spectramesh.codec.stream`). Rate control (:mod:`~spectramesh.codec.ratecontrol`)
chooses the plan above it; the entry (:mod:`~spectramesh.codec.single`) runs the two."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from ..cluster import kmedoids
from ..coding.trajectory import block_header
from ..runtime.parallel import progress_bar, run_tasks
from .coders import encode_cluster, encode_cluster_spectral, encode_cluster_vertex, vertex_info
from .params import ClusterInfo, ClusterTool, EncodeParams
from .plan import Plan, Prepared, cluster_key, cluster_keyframes
from .stream import assemble_stream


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
        # Small components and merged vertices must survive the grid: see components.py.
        # (the warning goes to this function's caller, as the frames below it count:
        # the lambda, code_keyframes, cluster_keyframes, this function)
        bits, key_bytes, K_hat = cluster_keyframes(
            Y, F, clustering, p.keyframe, plan.keyframe_bits,
            warn=lambda why: warnings.warn(why, UserWarning, stacklevel=5))
    else:
        key_bytes = b""

    tasks = []
    for j in range(J):
        frames = np.asarray(clustering.members[j], dtype=np.int64)
        if tool.spectral:
            key = cluster_key(clustering, j, p.keyframe)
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
    for j, res in enumerate(results):
        frames = np.asarray(clustering.members[j], dtype=np.int64)
        if tool.spectral:
            payload, k, bands, steps, transfer = res[:5]
            key = cluster_key(clustering, j, p.keyframe)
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
            k = n
            infos.append(vertex_info(frames, n, plan.step * prep.diag, p.decoder))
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
        report["ranks"] = [block_header(c)["rank"] if c else 0 for c in coef_payloads]
        plan = replace(plan, rank=max(report["ranks"]))
    if want_frames:
        report.update(Y=Y, Y_hat=Y_hat)
    return data, report
