"""The ghost scheme's encoder (Chen et al. 3.3, Fig. 8), for big meshes.

1. The reference frame (frame 0) is decimated by quadric-error edge collapses
   (:mod:`spectramesh.geometry.simplify`) to about ``N`` vertices; the same collapses,
   replayed as half-edge collapses, give every frame's ghost ``X[f, kept]``: one
   connectivity for the whole sequence.
2. The ghost sequence is coded by the single-resolution codec, any tool, rate control
   included (:func:`~spectramesh.codec.single.encode_single`): the *inner stream*, a
   complete stream of the ghost animation (decodable alone: a preview).
3. A few full-resolution *detail key-frames* (the medoids of a pose clustering of the
   ghost frames) are coded with the static key-frame coder
   (:func:`~spectramesh.codec.components.code_keyframes`) and decoded again, so that
   everything after works from what the decoder will have.
4. The decoder's reconstruction is run (:func:`~spectramesh.codec.ghost.decoder.detail_state`
   per detail key-frame). Rate control targets are translated to the ghost (the
   transfer's own error floor taken off, the full mesh's overhead taken out of a size
   budget) and checked on the full-resolution result; a missed target is corrected once.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

from ...animation import Animation
from ...bitstream import SectionTag, write_container
from ...cluster import kmedoids
from ...coding.connectivity import encode_connectivity, encode_connectivity_any_order
from ...coding.keyframes import dequantize, quantization_grid
from ...errors import UsageError
from ...geometry.rigid import align_frames, rigid_alignment
from ...geometry.simplify import qem_decimation
from ...metrics import lr_error, lr_reference
from ...runtime.parallel import Background, run_in_background
from ..components import code_keyframes
from ..decoder import decode
from ..defaults import DEFAULT_MAX_KG, DEFAULT_TARGET_KG
from ..limits import DecodeLimits
from ..params import (
    MAX_CLUSTERS,
    EncodeParams,
    StreamParams,
    read_params,
    write_params,
)
from ..single import encode_single
from .decoder import detail_state
from .format import MAX_DETAILS, GhostFlags, ghost_payload, section, write_ghost

#: Ghost size of ``ghost=True`` / ``--ghost`` without a count (the paper's ~10k).
DEFAULT_GHOST_VERTICES = 10000
#: Meshes above this many vertices take the ghost scheme unless told otherwise (measured:
#: docs/big-meshes.md; below it the full-resolution codec is affordable and better).
#: The command line's help repeats it.
AUTO_GHOST_VERTICES = 60000
#: A ghost has at most this fraction of the mesh's vertices (else it saves nothing).
MAX_GHOST_FRACTION = 0.5
#: A full-resolution result between this fraction of the target and the target is taken
#: (measured on horse_gallop refined twice: a second search from 0.78 % to 0.91 % KG saved
#: 1.2 % of the bytes and doubled the encoder's time).
ACCEPT = 0.6
#: Share of the KG target that the detail key-frames' quantisation may take (their
#: errors add in quadrature: 0.35 is 12 % of the squared budget).
DETAIL_SHARE = 0.35
#: Fewest bits of a full-resolution key-frame.
MIN_DETAIL_BITS = 6
#: Most frames per detail key-frame before another one is added by default.
FRAMES_PER_DETAIL = 64


# --------------------------------------------------------------------------- choice


def ghost_target(ghost, n_vertices: int) -> int:
    """Return the ghost vertex count that ``ghost`` asks for on a mesh of ``n_vertices``
    (0: no ghost).

    ``None``: automatic (:data:`DEFAULT_GHOST_VERTICES` above
    :data:`AUTO_GHOST_VERTICES` vertices); ``True``: the default count (a quarter of the
    vertices on meshes below four times it); ``False`` or 0: never; an int: that count
    (at most :data:`MAX_GHOST_FRACTION` of the vertices).
    """
    if ghost is None:
        return DEFAULT_GHOST_VERTICES if n_vertices > AUTO_GHOST_VERTICES else 0
    if ghost is True:
        # asked for: the default size, or a quarter of a mesh smaller than four times it
        g = min(DEFAULT_GHOST_VERTICES, n_vertices // 4)
        if g < 16:
            raise UsageError(f"a mesh of {n_vertices} vertices is too small for a ghost")
        return g
    elif ghost is False:
        return 0
    else:
        g = int(ghost)
        if g != ghost or g < 0:
            raise UsageError(f"ghost must be a vertex count >= 0 (or True/False), got {ghost!r}")
        if g == 0:
            return 0
        if g < 16:
            raise UsageError(f"a ghost of {g} vertices is too small (at least 16)")
    if g > MAX_GHOST_FRACTION * n_vertices:
        raise UsageError(f"a ghost of {g} vertices saves nothing on {n_vertices} vertices "
                         f"(at most {int(MAX_GHOST_FRACTION * 100)} %)")
    return g


# --------------------------------------------------------------------------- encoder


def _kg(X: np.ndarray, Y: np.ndarray, denom: float) -> float:
    return 100.0 * float(np.sqrt(sum(float(((X[f] - Y[f]) ** 2).sum())
                                     for f in range(X.shape[0])))) / denom


def _kg_denominator(X: np.ndarray) -> float:
    return float(np.sqrt(sum(float(((x - x.mean(axis=0)) ** 2).sum()) for x in X))) or 1.0


def detail_bits(K: np.ndarray, F: np.ndarray, target_kg: float, denom: float, n_frames: int,
                lowest: int = 6) -> int:
    """Bits of the full-resolution key-frames for a KG target: the fewest (at least
    ``lowest``) whose quantisation error, carried into every frame by the transfer, is at
    most :data:`DETAIL_SHARE` of the target (``denom``: the animation's KG denominator).

    The transfer carries the key-frame's own error into the frames it makes (horse_gallop
    refined once, exact ghost of 3000 vertices, KG: 8 bits 0.874 %, 9 bits 0.532 %,
    10 bits 0.403 %, 11 bits 0.374 %, 12 bits 0.372 %; the key-frames' own 0.567, 0.283,
    0.141, 0.071, 0.035 %), so their errors add in quadrature with the rest.
    """
    K = np.asarray(K, dtype=np.float64)
    if K.ndim == 2:
        K = K[None]
    for bits in range(int(lowest), 25):
        origin, step = quantization_grid(K, bits)
        Kq = dequantize(np.rint((K - origin) / step), origin, step)
        err2 = float(((Kq - K) ** 2).sum()) / K.shape[0]  # per key-frame
        if 100.0 * np.sqrt(err2 * n_frames) / denom <= DETAIL_SHARE * target_kg:
            return bits
    return 24


def _detail_clusters(G: np.ndarray, count: int):
    """Detail key-frames: the medoids of ``count`` pose clusters of the ghost frames
    (aligned, L1), and each frame's cluster."""
    X = G - G[0].mean(axis=0)
    R, t = rigid_alignment(X, X[0])
    Y = align_frames(X, R, t)
    cl = kmedoids(Y, max(1, min(int(count), G.shape[0])))
    return np.asarray(cl.medoids, dtype=np.int64), np.asarray(cl.labels, dtype=np.int64)


def default_details(n_frames: int) -> int:
    """Detail key-frames by default: one per :data:`FRAMES_PER_DETAIL` frames."""
    return int(max(1, min(MAX_DETAILS, -(-n_frames // FRAMES_PER_DETAIL))))


class _Reconstruction:
    """The decoder's full-resolution frames from ghost frames, on the encoder's side: one
    detail transfer per detail key-frame, factored once for every use."""

    def __init__(self, keys, F, kept, Fg, reimpose: bool, details, labels, G):
        self.keys, self.details, self.labels = keys, details, labels
        self.states = [detail_state(keys[d], F, kept, Fg, reimpose, G[details[d]])
                       for d in range(details.size)]

    def set_ghost(self, G: np.ndarray) -> None:
        """Take the rest poses from ghost frames ``G`` (the decoded ones, as the decoder)."""
        for d, st in enumerate(self.states):
            st.set_rest(G[self.details[d]])

    def coded(self, d: int, limit: int | None = None) -> np.ndarray:
        """Frames of detail key-frame ``d`` that the transfer makes (``limit``: at most
        that many, evenly spaced)."""
        mine = np.flatnonzero(self.labels == d)
        mine = mine[mine != self.details[d]]
        if limit is not None and mine.size > limit:
            mine = mine[np.unique(np.linspace(0, mine.size - 1, limit).round().astype(int))]
        return mine

    def error2(self, X: np.ndarray, G: np.ndarray, limit: int | None = None) -> float:
        """Squared error of the reconstruction of ``X`` from ghost frames ``G`` (frames of
        a subset stand for their cluster's others when ``limit`` is given)."""
        total = 0.0
        with threadpool_limits(limits=1):  # as the decoder's tasks: the same bits
            for d in range(self.details.size):
                total += float(((X[self.details[d]] - self.keys[d]) ** 2).sum())
                everyone = self.coded(d)
                mine = self.coded(d, limit)
                if not mine.size:
                    continue
                e = sum(float(((X[f] - Y) ** 2).sum())
                        for f, Y in zip(mine, self.states[d].transfer(G[mine]), strict=True))
                total += e * everyone.size / mine.size
        return total

    def frames(self, G: np.ndarray) -> np.ndarray:
        """All full frames ``(F, n, 3)``."""
        out = np.empty((G.shape[0], self.keys.shape[1], 3))
        with threadpool_limits(limits=1):
            for d in range(self.details.size):
                out[self.details[d]] = self.keys[d]
                mine = self.coded(d)
                if mine.size:
                    out[mine] = self.states[d].transfer(G[mine])
        return out


#: Frames per detail key-frame on which the transfer's floor is measured.
FLOOR_FRAMES = 12


def encode_ghost(animation: Animation, n_ghost: int, *, stats: dict | None = None,
                 workers: int | None = None, progress=False, details: int | None = None,
                 reimpose: bool = True, **params) -> bytes:
    """Encode ``animation`` through a ghost of about ``n_ghost`` vertices (see
    :func:`_encode_ghost`); an error or Ctrl-C stops its background process at once."""
    jobs: list[Background] = []
    try:
        return _encode_ghost(animation, n_ghost, jobs, stats=stats, workers=workers,
                             progress=progress, details=details, reimpose=reimpose, **params)
    except BaseException:
        for job in jobs:
            job.abort()
        raise


def _encode_ghost(animation: Animation, n_ghost: int, jobs: list, *,
                  stats: dict | None = None, workers: int | None = None, progress=False,
                  details: int | None = None, reimpose: bool = True, **params) -> bytes:
    """Encode ``animation`` through a ghost of about ``n_ghost`` vertices.

    Parameters
    ----------
    animation : Animation
    n_ghost : int
        Ghost vertices wanted (see :func:`ghost_target`).
    jobs : list
        Receives the background jobs started (for the caller to stop).
    stats : dict, optional
        Filled as :func:`spectramesh.codec.encode` does, plus ``"ghost"``: the ghost's
        size, the detail key-frames and their bits, the transfer's error floor and the
        inner stream's own account.
    details : int, optional
        Detail key-frames (default :func:`default_details`).
    reimpose : bool
        Put the ghost's decoded positions back after the transfer (measured: KG 0.29 %
        against 0.96 % without, horse_gallop refined once, exact ghost).
    **params
        :class:`~spectramesh.codec.params.EncodeParams` fields; the inner stream gets
        them, with a target translated to the ghost.
    """
    t0 = time.perf_counter()
    p = EncodeParams(**params)
    p.check()
    X, F = animation.vertices, animation.faces
    n_frames, n = X.shape[:2]
    conn_job = None
    if p.any_face_order:
        # the faces in the coder's order: everything after works on the decoder's faces
        conn, F = encode_connectivity_any_order(F, n)
        F = np.asarray(F, dtype=np.int64)
    else:
        # The full connectivity in the caller's exact face order (the slowest coder on
        # big meshes) is coded by another process meanwhile.
        conn = None
        conn_job = run_in_background(encode_connectivity, F, n, workers=workers)
        jobs.append(conn_job)
    dec = qem_decimation(X[0], F, int(n_ghost))
    kept = dec.kept
    # The ghost's faces are ours to order: the coder's own order (smaller), as the inner
    # stream's decoder will return them (the coder keeps an order it made).
    _, Fg = encode_connectivity_any_order(dec.faces, kept.size)
    Fg = np.asarray(Fg, dtype=np.int64)
    G = dec.ghost_frames(X)
    ghost_anim = Animation(G, Fg, times=animation.times, fps=animation.fps,
                           name=animation.name)

    D = default_details(n_frames) if details is None else int(details)
    if not 1 <= D <= min(MAX_DETAILS, MAX_CLUSTERS):
        raise UsageError(f"details must be in 1..{MAX_DETAILS}, got {details}")
    detail_frames, labels = _detail_clusters(G, D)
    D = detail_frames.size
    targets = p.targets
    inner_params = dict(params)
    kind = target = None
    if targets or not (p.fixed or p.tool != "auto"):
        (kind, target), = (targets or {"kg": DEFAULT_TARGET_KG}).items()
    asked_kind, asked, lr_ref, max_kg = kind, target, None, None
    if kind in ("lr", "lr_rel"):
        # the joint objective's KG bound holds for the full mesh's KG
        max_kg = float(p.max_kg) if p.max_kg is not None else DEFAULT_MAX_KG
        # an LR_rel target in the full mesh's LR units (its mean edge energy); the inner
        # stream gets an absolute LR target on the ghost
        lr_ref = float(lr_reference(X, F).mean())
        if kind == "lr_rel":
            kind, target = "lr", target / 100.0 * lr_ref
    denom = _kg_denominator(X)
    if p.keyframe_bits is not None:
        bits = int(p.keyframe_bits)
    else:  # for the KG asked for (else the default one)
        bits = detail_bits(X[detail_frames], F, target if kind == "kg" else DEFAULT_TARGET_KG,
                           denom, n_frames, MIN_DETAIL_BITS)
    # Small components and merged vertices must survive the grid (components.py), as in
    # the codec's own key-frames.
    # (the warning goes to encode_ghost's caller: the lambda, code_keyframes, this
    # function and encode_ghost count first)
    bits, key_bytes, keys = code_keyframes(
        X[detail_frames], F, bits, warn=lambda why: warnings.warn(why, UserWarning,
                                                                  stacklevel=5))
    rec = _Reconstruction(keys, F, kept, Fg, reimpose, detail_frames, labels, G)
    t_setup = time.perf_counter() - t0

    # The transfer's own floor: exact ghost frames, the decoded detail key-frames.
    t = time.perf_counter()
    floor = 100.0 * np.sqrt(rec.error2(X, G, FLOOR_FRAMES)) / denom
    t_floor = time.perf_counter() - t
    # the full mesh's part of the stream (the connectivity: about 14 bits a vertex)
    overhead = 14 * n // 8 + len(key_bytes) + 64 + 4 * kept.size // 8
    fv_full = n_frames * n
    fv_ghost = n_frames * kept.size

    def inner_target(scale: float) -> dict:
        """The inner stream's target for ``kind`` (``scale``: the measured ratio of the
        full result's ghost-caused error to the inner stream's own)."""
        aim = 0.93 * target
        if kind == "bpvf":
            budget = target * fv_full / 8.0 - overhead
            if budget <= 0:
                raise UsageError(f"{target:g} bpvf does not hold the full-resolution "
                                 f"key-frames and connectivity ({8 * overhead / fv_full:.3g} "
                                 "bpvf) of the ghost scheme")
            return {"target_bpvf": 8.0 * budget / fv_ghost}
        if kind == "kg":
            room = aim ** 2 - floor ** 2
            if room <= (0.2 * aim) ** 2:
                warnings.warn(f"the ghost's detail transfer alone has KG {floor:.3g} %, near "
                              f"the target {target:g} %: a larger ghost or more detail "
                              "key-frames would reach it", stacklevel=4)
                room = (0.2 * aim) ** 2
            return {"target_kg": float(np.sqrt(room)) / scale}
        # the KG bound as a KG target is translated (the transfer's floor taken out)
        bound = 0.93 * max_kg
        room = max(bound ** 2 - floor ** 2, (0.2 * bound) ** 2)
        return {"target_lr": max(aim - lr_floor, 0.2 * aim) / scale,
                "max_kg": float(np.sqrt(room))}

    lr_floor = 0.0
    if kind == "lr":
        lr_floor = float(lr_error(X, rec.frames(G), F))
    for k in ("target_kg", "target_bpvf", "target_lr", "target_lr_rel"):
        inner_params.pop(k, None)
    if kind is not None:
        inner_params.update(inner_target(1.0))
    inner_params["any_face_order"] = True
    attempts = []
    for _attempt in range(2):
        inner_stats: dict = {}
        inner_p = EncodeParams(ghost=False, **inner_params)
        inner_p.check()
        inner = encode_single(ghost_anim, inner_p, stats=inner_stats, workers=workers,
                              progress=progress)
        back = decode(inner, workers=workers, limits=DecodeLimits.unlimited())  # our own
        if not np.array_equal(back.faces, Fg):  # (the coder keeps its own order: a guard)
            raise RuntimeError("the inner stream's faces came back in another order")
        G_hat = back.vertices
        rec.set_ghost(G_hat)
        lr = None
        if kind == "lr":
            X_hat = rec.frames(G_hat)
            kg = _kg(X, X_hat, denom)
            lr = float(lr_error(X, X_hat, F))
            del X_hat
        else:
            kg = 100.0 * np.sqrt(rec.error2(X, G_hat)) / denom
        if conn is None:
            conn = conn_job.result()
        flags = GhostFlags.REIMPOSE if reimpose else GhostFlags.NONE
        payload = write_ghost(flags, kept, detail_frames, labels, key_bytes, inner)
        sp = read_params(section(inner, SectionTag.PARAMS), 0)
        outer_params = StreamParams(n_frames, n, int(F.shape[0]), sp.fps, sp.keyframe,
                                    sp.decoder, sp.mass, sp.origin)
        data = write_container(None, [(SectionTag.PARAMS, write_params(outer_params)),
                                      (SectionTag.CONNECTIVITY, conn),
                                      (SectionTag.GHOST, payload)])
        reached = {"kg": kg, "bpvf": 8.0 * len(data) / fv_full}
        if lr is not None:
            reached["lr"] = lr
            if lr_ref:
                reached["lr_rel"] = 100.0 * lr / lr_ref
        attempts.append((data, inner_stats, reached,
                         {"inner_target": {k: v for k, v in inner_params.items()
                                           if k.startswith("target_")},
                          "inner_reached": inner_stats.get("reached"), "reached": reached,
                          "bytes": len(data)}))
        if kind is None or kind == "bpvf":
            break
        value = reached[kind]
        over = max_kg is not None and reached["kg"] > max_kg  # the LR target's KG bound
        if ACCEPT * target <= value <= target and not over:
            break  # (a second inner search for a few % of size would double the time)
        # One correction: the ghost-caused part of the error against the inner stream's.
        inner_reached = inner_stats.get("reached", {}).get(kind)
        if not inner_reached:
            break
        caused = (np.sqrt(max(value ** 2 - floor ** 2, 1e-12)) if kind == "kg"
                  else max(value - lr_floor, 1e-12))
        # (bounded: one bad estimate must not send the inner stream to either extreme)
        inner_params.update(inner_target(float(np.clip(caused / inner_reached, 0.5, 4.0))))
        if over:  # the inner bound, tightened by what the full mesh's KG overshot
            inner_params["max_kg"] *= 0.95 * max_kg / reached["kg"]
    # of the attempts, the smallest that meets the target, else the closest
    def met(reached: dict) -> bool:
        return kind is None or (reached[kind] <= target
                                and (max_kg is None or reached["kg"] <= max_kg))

    ok = [a for a in attempts if met(a[2])]
    data, inner_stats, reached, _ = (min(ok, key=lambda a: len(a[0])) if ok else
                                     min(attempts, key=lambda a: a[2][kind]))
    if stats is not None:
        stats.update({k: v for k, v in inner_stats.items()
                      if k not in ("encode_s", "bytes", "reached", "target_met")})
        if kind is not None:
            stats.update(target={asked_kind: asked}, target_met=met(reached))
        if max_kg is not None:
            stats.update(max_kg=max_kg)
        stats.update(reached=reached, bytes=len(data), encode_s=time.perf_counter() - t0)
        stats["ghost"] = {
            "vertices": int(kept.size), "of": int(n), "faces": int(Fg.shape[0]),
            "detail_keyframes": detail_frames.tolist(), "detail_bits": int(bits),
            "reimpose": bool(reimpose), "floor_kg": floor,
            "inner_bytes": len(ghost_payload(data).inner),
            "inner_reached": inner_stats.get("reached"),
            "detail_keyframe_bytes": len(key_bytes), "connectivity_bytes": len(conn),
            "attempts": [a[3] for a in attempts], "setup_s": t_setup, "floor_s": t_floor,
            "auto": False,
        }
    return data
