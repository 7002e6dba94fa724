"""The single-resolution codec's encode, end to end: the input prepared once
(:mod:`~spectramesh.codec.plan`), rate control (:mod:`~spectramesh.codec.ratecontrol`)
when a target is set or nothing is fixed, else the plan of the explicit settings, then
the plain encoder (:mod:`~spectramesh.codec.encoder`); ``stats`` filled with what was
chosen. The entry (:mod:`~spectramesh.codec.api`) and the ghost scheme's inner stream
both encode through it."""

from __future__ import annotations

import time
from dataclasses import replace

from threadpoolctl import threadpool_limits

from ..animation import Animation
from .encoder import encode_plan
from .params import ClusterTool, EncodeParams
from .plan import fixed_plan, prepare
from .ratecontrol import choose_plan


def encode_single(animation: Animation, p: EncodeParams, *, progress=False,
                  stats: dict | None = None, workers: int | None = None,
                  t_start: float | None = None) -> bytes:
    """Encode ``animation`` as a single-resolution stream with the checked parameters
    ``p`` (see :func:`spectramesh.codec.encode` for ``progress``, ``stats`` and
    ``workers``; ``t_start``: the ``perf_counter`` time the encode began, for
    ``stats["encode_s"]``)."""
    if t_start is None:
        t_start = time.perf_counter()
    # BLAS on one thread for the whole encode, as in every per-cluster task: rate
    # control's factorisations round differently on two threads, and the bytes must not
    # depend on the machine's thread settings (a Dask worker has one BLAS thread).
    with threadpool_limits(limits=1):
        prep = prepare(animation, any_face_order=bool(p.any_face_order))
        report: dict = {}
        if p.targets or not (p.fixed or p.tool != "auto"):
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
