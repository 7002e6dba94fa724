"""The record (``--json``) and the summary line of one encoded or decoded input: the
same for a local run (:mod:`spectramesh.cli.codec`) and a Dask run
(:mod:`spectramesh.cli.distributed`)."""

from __future__ import annotations

from dataclasses import asdict

from .base import Job, Result, display_name


def quality_text(q: dict | None) -> str:
    """The summary line's account of a record's ``quality`` (none: empty)."""
    if not q:
        return ""
    return (f"; KG {q['kg']:.4f} %, LR {q['lr']:.4g} (rel {q['lr_rel']:.3f} %), "
            f"STED {q['sted']:.4g}")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def plan_text(stats: dict) -> str:
    """The summary line's account of what the encoder chose and reached."""
    plan = stats.get("plan") or {}
    tool = plan.get("tool", "predictive")
    J = stats.get("clusters", plan.get("clusters", 1))
    if tool == "vertex_pca":
        what = f"vertex PCA rank {plan.get('rank')}"
    elif tool == "spectral_pca":
        what = (f"{_plural(J, 'cluster')} x {plan.get('bases')} bases, spectral PCA "
                f"rank {plan.get('rank')}")
    else:
        bases = stats.get("bases") or [plan.get("bases")]
        what = f"{_plural(J, 'cluster')} x {max(bases)} bases"
    gh = stats.get("ghost")
    if gh:  # the multi-resolution scheme: the inner stream's plan, on the ghost
        auto = " (auto)" if gh.get("auto") else ""
        what = (f"ghost {gh['vertices']} of {gh['of']} vertices{auto} + "
                f"{_plural(len(gh['detail_keyframes']), 'detail key-frame')}; {what}")
    target = stats.get("target")
    if target:
        (kind, value), = target.items()
        reached = stats.get("reached", {}).get(kind)
        unit = " %" if kind in ("kg", "lr_rel") else ""
        verdict = "" if stats.get("target_met", True) else " (missed)"
        what += f", target {kind} {value:g}{unit}: reached {reached:.3g}{unit}"
        kg = stats.get("reached", {}).get("kg")
        if kind in ("lr", "lr_rel") and kg is not None:  # the joint objective's bound
            bound = stats.get("max_kg")
            what += f" at KG {kg:.3g} %" + (f" (max {bound:g} %)" if bound is not None else "")
        what += verdict
    return what


def chosen_params(params: dict, stats: dict) -> dict:
    """What the encoder used: the settings with their defaults, then what it chose."""
    from ..codec import EncodeParams  # defers the codec (numpy/scipy): start-up

    settings = asdict(EncodeParams(**params))
    chosen = {k: settings[k] for k in ("clusters", "bases", "keyframe", "keyframe_bits",
                                       "coef_step", "step_tilt", "tool", "rank", "pca_step",
                                       "target_kg", "target_bpvf", "target_lr",
                                       "target_lr_rel", "max_kg", "ghost")}
    chosen.update({k: v for k, v in stats.items() if k not in ("encode_s", "bytes")})
    return chosen


def encode_result(job: Job, counts: dict, n_bytes: int, params: dict, stats: dict,
                  times: dict, q: dict | None) -> Result:
    """The record and the summary line of one encoded input (here or on a Dask worker).

    ``counts``: the animation's ``frames``, ``vertices``, ``faces``, and ``input_bytes``,
    ``raw_bytes``; ``stats``: what :func:`spectramesh.encode` reported.
    """
    from .. import metrics  # defers scipy (the metrics import it): start-up

    raw = counts["raw_bytes"]
    bpvf = metrics.bpvf(n_bytes, counts["frames"], counts["vertices"])
    record = {**counts, "bytes": n_bytes, "bpvf": bpvf, "ratio": raw / n_bytes,
              "params": chosen_params(params, stats), "times": times}
    if q is not None:
        record["quality"] = q
    line = (f"{display_name(job.input)} -> {display_name(job.output, output=True)}: "
            f"{n_bytes} bytes, {bpvf:.3f} bpvf, {plan_text(stats)}, "
            f"{counts['frames']} frames x {counts['vertices']} vertices; encoded in "
            f"{times['encode_s']:.2f} s (read {times['read_s']:.2f} s)" + quality_text(q))
    return Result(record, line)


def decode_result(job: Job, counts: dict, info: dict, times: dict, q: dict | None) -> Result:
    """The record and the summary line of one decoded input (here or on a Dask worker).

    ``counts``: ``frames`` (decoded), ``stream_frames``, ``vertices``, ``faces``,
    ``bytes`` (of the stream), ``output_bytes``; ``info``: the stream's
    :func:`~spectramesh.codec.stream_info` (``version``, ``clusters``, ``keyframe``,
    ``decoder``).
    """
    from .. import metrics  # defers scipy (the metrics import it): start-up

    bpvf = metrics.bpvf(counts["bytes"], counts["stream_frames"], counts["vertices"])
    record = {
        **counts, "bpvf": bpvf,
        "params": {"version": info["version"], "clusters": len(info["clusters"]),
                   "bases": [c["bases"] for c in info["clusters"]],
                   "keyframe": info["keyframe"], "decoder": info["decoder"]},
        "times": times,
    }
    if q is not None:
        record["quality"] = q
    line = (f"{display_name(job.input)} -> {display_name(job.output, output=True)}: "
            f"{counts['frames']} frames x {counts['vertices']} vertices from "
            f"{counts['bytes']} bytes ({bpvf:.3f} bpvf); decoded in "
            f"{times['decode_s']:.2f} s ({times['ms_per_frame']:.1f} ms/frame)"
            + quality_text(q))
    return Result(record, line)
