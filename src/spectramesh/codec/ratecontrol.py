"""Rate control: the plan that gives the smallest stream at the quality asked for.

A target is one of: the largest Karni-Gotsman error (``kg``, %), the largest size
(``bpvf``, whole file) or the largest local-rigidity error (``lr_rel``, %: LR over the
original's own edge energy, scale-free; ``lr``: the deprecated absolute form). An LR
target is a joint KG + LR objective: the stream must also keep KG within ``max_kg``
(:data:`~spectramesh.codec.defaults.DEFAULT_MAX_KG`), and of two streams of about the
same size the one of lower LR wins. The encoder has two
families of tools (:class:`~spectramesh.codec.params.ClusterTool`):

- the vertex-domain trajectory PCA: no basis and no key-frame; a closed-loop evaluation
  of one step is one truncated factorisation reused, a quantisation and an entropy
  estimate (tens of milliseconds to a second);
- the spectral tools (trajectory PCA of the manifold-harmonic coefficients, with
  deformation transfer): a basis per cluster (seconds, computed once per candidate
  structure), then per step a quantisation, a reconstruction and a transfer of every frame.

The search is a few closed-loop evaluations per candidate, not a grid. For a candidate
structure (tool, clusters, bases, key-frame precision, alignment) the step is found by a
secant search in log-log space from a model start: the error of the quantised factors is
about ``sqrt(rows * rank / 12) * step`` (each weight's error moves one unit-norm
temporal column), which gives the first step, and each evaluation corrects the slope.
The rank follows the step (:func:`~spectramesh.codec.coders.rank_for_step`: components
below the quantisation noise do not pay), scaled by a factor the search also tries.
Candidates that cannot reach the target (a spectral basis whose transfer error floor is
above it) are dropped as soon as that shows. Of the candidates that reach the target
the smallest stream wins. For a size target the smallest KG wins, measured on every
frame: the spectral evaluations estimate KG on a subset of frames, so the few best
points are evaluated in full before the choice, and no point the search evaluated is
both smaller and of lower KG than the one returned (see :func:`_size_choice`).

The measured qualities are computed exactly as the decoder will produce the frames
(aligned space; a rigid motion changes neither KG nor LR).
"""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..cluster import kmedoids
from ..coding.coefficients import encode_cluster_coefficients
from ..coding.trajectory import BlockShape, Layout, SpatialCoder, encode_block, svd_layout
from ..errors import InputError
from ..metrics import lr_error, lr_per_frame, lr_reference
from ..runtime.parallel import run_tasks
from ..transfer import DeformationTransfer
from .coders import (
    basis_of,
    rank_for_step,
    spectral_scale,
    surface_area,
    transfer_choice,
    vertex_info,
)
from .components import band_steps
from .defaults import DEFAULT_MAX_KG, DEFAULT_TARGET_KG
from .params import (
    TOOL_NAMES,
    ClusterInfo,
    ClusterTool,
    DecoderFlags,
    EncodeParams,
    default_bases,
    default_clusters,
)
from .plan import Plan, Prepared, cluster_key, cluster_keyframes, pca_layout
from .stream import assemble_stream

#: Acceptance window of a target, as fractions of it (issue 9: KG in [0.85 X, X], size
#: in [0.9 Y, Y]); the search aims at the middle.
WINDOW = {"kg": (0.86, 1.0), "lr": (0.86, 1.0), "bpvf": (0.91, 1.0)}
#: Closed-loop evaluations of one step search.
MAX_EVALS = 7


@dataclass
class Point:
    """One closed-loop evaluation."""

    step: float
    factor: float
    bytes: int
    kg: float
    lr: float | None = None
    build: object = None  # () -> (stream bytes, plan, kg, lr) from a full evaluation
    ranks: tuple = ()  # the rank of each cluster
    cand: object = None  # the candidate that evaluated it
    #: an LR target's KG bound as LR per KG (target LR / max KG; 0: no bound)
    kg_weight: float = 0.0
    #: whether kg (and lr) were measured on every frame (else a subset estimate)
    exact: bool = True

    def metric(self, kind: str, fv: int) -> float:
        if kind == "kg":
            return self.kg
        if kind == "lr":
            # the joint objective: LR, or the KG bound scaled to the LR target where it
            # binds (the point meets both exactly when this meets the LR target)
            return max(float(self.lr), self.kg * self.kg_weight)
        return 8.0 * self.bytes / fv


@dataclass
class Outcome:
    """The best point of a candidate, and what it cost to find."""

    name: str
    point: Point | None
    evals: int
    seconds: float
    tried: list = field(default_factory=list)
    #: error at a third of the landed step over the error at it (near 1: a floor)
    floor_ratio: float | None = None
    #: share of the landed point's error energy that the key-frames explain (spectral)
    keyframe_share: float | None = None


def _kg_denominator(X: np.ndarray) -> float:
    """``||X - E(X)||_F`` with E(X) each frame's centroid (the KG denominator)."""
    return float(np.linalg.norm(X - X.mean(axis=1, keepdims=True))) or 1.0


class _Candidate:
    """A structure whose step rate control searches; subclasses evaluate one step."""

    name = ""
    #: an LR target's KG bound, as :attr:`Point.kg_weight` (set by :func:`choose_plan`)
    kg_weight = 0.0

    def __init__(self, prep: Prepared, p: EncodeParams, need_lr: bool):
        self.prep, self.p, self.need_lr = prep, p, need_lr
        self.denom = _kg_denominator(prep.X)

    def quality(self, Y: np.ndarray, Y_hat: np.ndarray) -> tuple[float, float | None]:
        kg = 100.0 * float(np.linalg.norm(Y - Y_hat)) / self.denom
        lr = None
        if self.need_lr:
            lr = float(lr_error(Y, Y_hat, self.prep.F))
        return kg, lr

    def start_step(self, kind: str, target: float) -> float:
        """A model guess of the relative step that meets the target."""
        n, nf = self.prep.n_vertices, self.prep.n_frames
        if kind == "kg":
            err = target / 100.0 * self.denom
            # each weight's error moves one unit-norm column: rows * rank * q^2 / 12,
            # with a rank of about a tenth of the frames
            rank = max(4, min(64, nf // 4))
            return float(err * np.sqrt(12.0 / (n * rank)) / self.prep.diag)
        return 2e-3


class VertexCandidate(_Candidate):
    """Trajectory PCA of the vertex positions, one cluster."""

    def __init__(self, prep: Prepared, p: EncodeParams, need_lr: bool, align: bool,
                 layout: Layout):
        super().__init__(prep, p, need_lr)
        self.align, self.layout = align, layout
        self.name = f"vertex {'aligned' if align else 'unaligned'} {layout.name.lower()}"
        self.motion_bytes, _, _, self.Y = prep.motion(p, align)
        Y = self.Y
        self.Z = np.ascontiguousarray(Y.transpose(1, 2, 0))
        n, nf = prep.n_vertices, prep.n_frames
        self.shape = BlockShape(n, nf, SpatialCoder.MESH, traversal=prep.traversal, mean=True)
        self.svd = svd_layout(self.Z - self.Z.mean(axis=0, keepdims=True), layout)
        plan = self.plan(1e-3, None)
        self.overhead = len(self._stream(plan, b""))

    def max_ranks(self) -> tuple:
        return (self.shape.max_rank(self.layout),)

    def plan(self, step: float, rank: int | None) -> Plan:
        return Plan(ClusterTool.VERTEX_PCA, 1, None, float(step), rank, self.layout,
                    align=self.align)

    def _infos(self, plan: Plan) -> list[ClusterInfo]:
        n, nf = self.prep.n_vertices, self.prep.n_frames
        return [vertex_info(np.arange(nf, dtype=np.int64), n, plan.step * self.prep.diag,
                            self.p.decoder)]

    def _stream(self, plan: Plan, payload: bytes) -> bytes:
        return assemble_stream(self.prep, self.p, plan, self.motion_bytes, self.Y,
                               np.zeros(self.prep.n_frames, dtype=np.int64), b"",
                               self._infos(plan), [payload])

    def evaluate(self, step: float, factor: float = 1.0, ranks=None) -> Point:
        q = step * self.prep.diag
        s = self.svd[0]
        r = rank_for_step(s, q * factor, self.Z.size) if ranks is None else int(ranks[0])
        blk = encode_block(self.Z, self.shape, rank=r, step=q, weight_steps=[q],
                           layout=self.layout, svd=self.svd)
        Y_hat = blk.Z_hat.transpose(2, 0, 1)
        kg, lr = self.quality(self.Y, Y_hat)
        plan = self.plan(step, r)
        return Point(step, factor, self.overhead + len(blk.data), kg, lr,
                     build=lambda: (self._stream(plan, blk.data), plan, kg, lr), ranks=(r,),
                     kg_weight=self.kg_weight)


#: Basis size of the spectral tool under rate control (at most a third of the vertices):
#: measured on horse_gallop at KG 1 %, 700 bases code as small as 1000 (0.561 against
#: 0.562 bpvf) and 400 only 8 % larger, while the basis costs the decoder about K^1.5;
#: the finest qualities go to more clusters or to the vertex tool, not to more bases.
SPECTRAL_BASES = 600

#: Frames per cluster on which a spectral evaluation runs the transfer during the search.
SUBSET_FRAMES = 24


class SpectralCandidate(_Candidate):
    """J clusters with their key-frames and bases, coded by the trajectory PCA of their
    spectral coefficients or (``tool=PREDICTIVE``) by format 1.0's predictive coder."""

    def __init__(self, prep: Prepared, p: EncodeParams, need_lr: bool, align: bool,
                 clusters: int, bases: int, keyframe_bits: int, layout: Layout, *,
                 workers: int | None = None):
        super().__init__(prep, p, need_lr)
        self.tool = ClusterTool.SPECTRAL_PCA
        self.align, self.layout, self.bits = align, layout, int(keyframe_bits)
        self.motion_bytes, _, _, self.Y = prep.motion(p, align)
        Y, F = self.Y, prep.F
        self.clusters_asked = max(1, int(clusters))
        self.clustering = kmedoids(Y, self.clusters_asked)
        J = len(self.clustering.medoids)
        self.bases = int(bases)
        self.name = f"spectral J={J} K={bases} bits={self.bits} {layout.name.lower()}"
        # Small components and merged vertices must survive the grid: see components.py.
        self.bits, self.key_bytes, K_hat = cluster_keyframes(Y, F, self.clustering,
                                                             p.keyframe, self.bits)
        self.states = []
        flags = DecoderFlags(p.decoder)
        # the bases, the costly part, on worker processes (one per core)
        bases_ = run_tasks(basis_of, [(K_hat[j], F, self.bases, p.mass) for j in range(J)],
                           workers)
        for j in range(J):
            frames = np.asarray(self.clustering.members[j], dtype=np.int64)
            key = cluster_key(self.clustering, j, p.keyframe)
            coded = frames[frames != key]
            K = K_hat[j]
            basis = bases_[j]
            C_key = basis.project(K)
            st = {"frames": frames, "key": key, "coded": coded, "K": K, "basis": basis,
                  "C_key": C_key, "bands": band_steps(basis, 1.0, p.step_tilt)[0],
                  "scale": spectral_scale(K, F), "key_err2": 0.0, "key_lr": 0.0}
            if key >= 0:  # the key frame decodes to the decoded key-frame
                st["key_err2"] = float(((Y[key] - K) ** 2).sum())
                if need_lr:
                    st["key_lr"] = float(lr_error(Y[key][None], K[None], F))
            if coded.size:
                C = basis.project(Y[coded])
                Z = np.ascontiguousarray((C - C_key).transpose(1, 2, 0))
                st.update(Z=Z, C=C, svd=svd_layout(Z, layout),
                          shape=BlockShape(basis.k, coded.size, SpatialCoder.BANDS,
                                           bands=st["bands"]))
                if flags & DecoderFlags.DEFORMATION_TRANSFER:
                    st["dt"] = DeformationTransfer(K, F, basis.reconstruct(C_key))
            self.states.append(st)
        plan = self.plan(1e-3)
        empty = [self._info(st, plan.step, np.zeros(st["coded"].size, bool))
                 for st in self.states]
        self.overhead = len(self._stream(plan, empty, [b""] * J))

    def keyframe_share(self, pt: Point) -> float:
        """The share of ``pt``'s error energy that the key-frames' quantisation explains:
        each frame of a cluster inherits about its key-frame's error through the
        transfer (the low frequencies are re-imposed, the detail is the key-frame's), an
        error no step of the coefficients lowers."""
        total = (pt.kg / 100.0 * self.denom) ** 2
        key = sum(st["key_err2"] * st["frames"].size for st in self.states)
        return float(key / total) if total > 0 else 0.0

    def max_ranks(self) -> tuple:
        return tuple(st["shape"].max_rank(self.layout) if "shape" in st else 0
                     for st in self.states)

    def predictive(self) -> SpectralCandidate:
        """The same clusters, key-frames and bases coded by format 1.0's predictive coder
        (shares every array with this candidate)."""
        other = copy.copy(self)
        other.tool = ClusterTool.PREDICTIVE
        other.name = self.name.replace("spectral", "predictive").rsplit(" ", 1)[0]
        plan = other.plan(1e-3)
        empty = [other._info(st, plan.step, np.zeros(st["coded"].size, bool))
                 for st in other.states]
        other.overhead = len(other._stream(plan, empty, [b""] * len(other.states)))
        return other

    def plan(self, step: float) -> Plan:
        return Plan(self.tool, len(self.states), self.bases, float(step),
                    None, self.layout, self.bits, self.align)

    def _info(self, st, step: float, transfer) -> ClusterInfo:
        basis = st["basis"]
        steps = band_steps(basis, step * st["scale"], self.p.step_tilt)[1]
        flags = DecoderFlags(self.p.decoder)
        if not (flags & DecoderFlags.FRAME_CHOICE and flags & DecoderFlags.DEFORMATION_TRANSFER):
            transfer = None
        return ClusterInfo(st["frames"], st["key"], min(self.bases, basis.k), basis.k,
                           st["bands"], steps, transfer, self.tool)

    def _stream(self, plan: Plan, infos, payloads) -> bytes:
        return assemble_stream(self.prep, self.p, plan, self.motion_bytes, self.Y,
                               self.clustering.labels, self.key_bytes, infos, payloads)

    def evaluate(self, step: float, factor: float = 1.0, ranks=None, *,
                 full: bool = False) -> Point:
        """One closed-loop evaluation. The transfer, the costly part, runs on up to
        :data:`SUBSET_FRAMES` evenly spaced frames of each cluster unless ``full`` (the
        error is then an unbiased estimate; the stream's bytes are exact either way, and
        the stream itself is built from a full evaluation)."""
        flags = DecoderFlags(self.p.decoder)
        infos, payloads, ranks_out, size = [], [], [], self.overhead
        err2, lr_parts = 0.0, []
        for j, st in enumerate(self.states):
            basis = st["basis"]
            err2 += st["key_err2"]
            lr_parts.append((np.array([st["key_lr"]]), 1 if st["key"] >= 0 else 0))
            transfer = np.zeros(st["coded"].size, dtype=bool)
            if not st["coded"].size:
                infos.append(self._info(st, step, transfer))
                payloads.append(b"")
                ranks_out.append(0)
                continue
            q = step * st["scale"]
            steps = band_steps(basis, q, self.p.step_tilt)[1]
            n = st["coded"].size
            sub = np.arange(n) if full or n <= SUBSET_FRAMES else np.unique(
                np.linspace(0, n - 1, SUBSET_FRAMES).round().astype(np.int64))
            if self.tool == ClusterTool.PREDICTIVE:
                data, C_all = encode_cluster_coefficients(st["C"], st["C_key"], steps,
                                                          st["bands"])
                r = 0
                C_hat = C_all[sub]
            else:
                r = rank_for_step(st["svd"][0], q * factor, st["Z"].size) if ranks is None \
                    else int(ranks[j])
                blk = encode_block(st["Z"], st["shape"], rank=r, step=q, weight_steps=steps,
                                   layout=self.layout, svd=st["svd"])
                data = blk.data
                C_hat = st["C_key"] + blk.Z_hat[:, :, sub].transpose(2, 0, 1)
            P = basis.reconstruct(C_hat)
            Yc = self.Y[st["coded"][sub]]
            use, out = transfer_choice(basis, st.get("dt"), P, C_hat, Yc, flags)
            if use is not None:
                transfer[sub] = use
            err2 += float(((out - Yc) ** 2).sum()) * (n / sub.size)
            if self.need_lr:
                lr_parts.append((lr_per_frame(Yc, out, self.prep.F), n))
            infos.append(self._info(st, step, transfer))
            payloads.append(data)
            ranks_out.append(r)
            size += len(data)
        kg = 100.0 * np.sqrt(err2) / self.denom
        lr = None
        if self.need_lr:
            # LR averages over every frame (each part: per-frame values, frames it stands for)
            total = sum(float(np.mean(v)) * n for v, n in lr_parts)
            lr = total / self.prep.n_frames
        if self.tool == ClusterTool.PREDICTIVE:
            # the stream's step is format 1.0's, relative to diagonal * sqrt(area)
            st0 = self.states[0]
            used = np.unique(self.prep.F)
            diag0 = float(np.linalg.norm(np.ptp(st0["K"][used], axis=0))) or 1.0
            rel = step * st0["scale"] / (diag0 * np.sqrt(max(surface_area(st0["K"],
                                                                      self.prep.F), 1e-300)))
            plan = Plan(self.tool, len(self.states), self.bases, float(rel), None, None,
                        self.bits, self.align)
        else:
            plan = Plan(self.tool, len(self.states), self.bases, float(step),
                        max(ranks_out) if ranks_out else None, self.layout, self.bits,
                        self.align)
        ranks_t = tuple(ranks_out)
        if full:
            build = (lambda: (self._stream(plan, infos, payloads), plan, kg, lr))
        else:
            def build():
                return self.evaluate(step, factor, ranks_t, full=True).build()
        exact = full or all(st["coded"].size <= SUBSET_FRAMES for st in self.states)
        return Point(step, factor, size, kg, lr, build=build, ranks=ranks_t, cand=self,
                     kg_weight=self.kg_weight, exact=exact)


def _aim(kind: str, target: float) -> float:
    lo, hi = WINDOW[kind]
    return target * 0.5 * (lo + hi)


def _ok(kind: str, m: float, target: float) -> bool:
    return m <= target * WINDOW[kind][1]


def _in_window(kind: str, m: float, target: float) -> bool:
    lo, hi = WINDOW[kind]
    return target * lo <= m <= target * hi


#: An LR target's streams whose sizes differ by at most this fraction count as of equal
#: size: of two such, the lower LR wins (the joint objective's second criterion).
EQUAL_SIZE = 0.01


def _better(kind: str, a: Point, b: Point | None, fv: int) -> bool:
    """Whether feasible point ``a`` beats ``b``: fewer bytes (quality targets; for an LR
    target, at about equal size, a lower LR) or a smaller error (size target)."""
    if b is None:
        return True
    if kind == "bpvf":
        return a.kg < b.kg
    if kind == "lr" and abs(a.bytes - b.bytes) <= EQUAL_SIZE * min(a.bytes, b.bytes):
        return float(a.lr) < float(b.lr)
    return a.bytes < b.bytes


#: Typical d log(metric) / d log(step): the start of the secant search.
_SLOPE = {"kg": 0.9, "lr": 1.8, "bpvf": -0.4}


def search_step(cand: _Candidate, kind: str, target: float, fv: int, *,
                factor: float = 1.0, start: float | None = None, ranks=None,
                max_evals: int = MAX_EVALS, near: float = 0.0) -> tuple[Point | None, list[Point]]:
    """Find the step of ``cand`` that meets ``target``: secant search in log-log space.

    With ``ranks`` None the rank follows the step (the rank rule, scaled by ``factor``);
    the metric then jumps where a component drops out, so the search stops once within
    ``near`` (relative, in log) of the aim and the caller fixes the ranks to land. With
    ``ranks`` given the metric is smooth in the step.

    Returns the best feasible point (or None) and every point evaluated.
    """
    sign = -1.0 if kind == "bpvf" else 1.0
    slope = _SLOPE[kind]
    q = cand.start_step(kind, target) if start is None else float(start)
    pts: list[Point] = []
    best = None
    aim = np.log(_aim(kind, target))
    for _ in range(max_evals):
        pt = cand.evaluate(q, factor, ranks)
        pts.append(pt)
        m = pt.metric(kind, fv)
        if _ok(kind, m, target) and _better(kind, pt, best, fv):
            best = pt
        gap = aim - np.log(max(m, 1e-300))
        if _in_window(kind, m, target) or abs(gap) <= near:
            break
        if len(pts) >= 2:
            a, b = pts[-2], pts[-1]
            if a.bytes == b.bytes and a.kg == b.kg:
                break  # saturated: the step no longer changes anything
            da = np.log(b.metric(kind, fv)) - np.log(a.metric(kind, fv))
            dq = np.log(b.step) - np.log(a.step)
            if abs(dq) > 1e-9 and da * sign > 0.05 * abs(dq):
                slope = float(np.clip(da / dq, -4.0, 4.0))
            elif kind != "bpvf" and m > target * 1.02 and b.step < a.step:
                break  # the error no longer falls with the step: a floor above the target
        q = float(q * np.exp(np.clip(gap / slope, -np.log(8.0), np.log(8.0))))
    return best, pts


#: The rank rule's step factor in the first phase: the rule keeps the components above
#: the quantisation noise, but the best trade-off keeps more (measured on cesium_man and
#: chicken_crossing: 1.3-2x the rule's rank at the same size halves the error).
RANK_RULE_FACTOR = 0.3
#: Rank scales tried in the second phase, each way from the first, while they improve.
RANK_GROWTH = 1.4


def land(cand: _Candidate, kind: str, target: float, fv: int, *,
         start: float | None = None) -> tuple[Point | None, list[Point]]:
    """Search the step with the rank rule, then, with the ranks fixed (the metric is then
    smooth in the step), search the rank scale while it improves; return the best
    feasible point and every point evaluated."""
    pt, tried = search_step(cand, kind, target, fv, start=start, max_evals=5, near=0.2,
                            factor=RANK_RULE_FACTOR)
    if not tried:
        return None, tried
    aim = np.log(_aim(kind, target))
    seed = min(tried, key=lambda x: abs(np.log(max(x.metric(kind, fv), 1e-300)) - aim))
    if kind != "bpvf" and seed.metric(kind, fv) > 2.0 * target and seed.step <= min(
            x.step for x in tried):
        return pt, tried  # a floor far above the target: give up on this candidate
    best = pt
    top = cand.max_ranks()

    def at(scale, q0):
        ranks = tuple(min(t, max(1, int(round(r * scale)))) if r else 0
                      for r, t in zip(seed.ranks, top, strict=True))
        q, pts = search_step(cand, kind, target, fv, start=q0, ranks=ranks, max_evals=4)
        tried.extend(pts)
        return q, ranks

    base, base_ranks = at(1.0, seed.step)
    scale = 1.0
    if base is None:
        # infeasible at these ranks: fewer components for a size target, more for a
        # quality target, until it is feasible or the rank cannot move
        toward = 1.0 / RANK_GROWTH if kind == "bpvf" else RANK_GROWTH
        prev_ranks, q0 = base_ranks, seed.step
        for _ in range(6):
            scale *= toward
            cur, ranks = at(scale, q0)
            if ranks == prev_ranks:
                break
            prev_ranks = ranks
            if cur is not None:
                base, base_ranks = cur, ranks
                break
            q0 = tried[-1].step
    if base is None:
        return best, tried
    if _better(kind, base, best, fv):
        best = base
    start_scale = scale
    for direction in (RANK_GROWTH, 1.0 / RANK_GROWTH):
        scale, prev, prev_ranks = start_scale, base, base_ranks
        while True:
            scale *= direction
            cur, ranks = at(scale, prev.step)
            if ranks == prev_ranks or cur is None or not _better(kind, cur, prev, fv):
                if cur is not None and _better(kind, cur, best, fv):
                    best = cur
                break
            if _better(kind, cur, best, fv):
                best = cur
            prev, prev_ranks = cur, ranks
        if best is not base and direction > 1:
            break  # more components paid: no need to try fewer
    return best, tried


#: Share of a KG target's error (in energy) that the key-frames' quantisation may take:
#: their error reaches every frame through the transfer, and it is a floor no step of the
#: coefficients can lower (samba at KG 0.4 %: 9-bit key-frames alone cost 0.17 % KG).
KEYFRAME_ERROR_SHARE = 0.1


def _spectral_bits(step: float, prep: Prepared, kind: str, target: float) -> int:
    """Key-frame bits for the spectral tools.

    For a KG target, the coarsest grid whose uniform quantisation error (step / sqrt 12
    per coordinate, in every frame) stays within :data:`KEYFRAME_ERROR_SHARE` of the
    target's error energy; otherwise a grid step about the trajectory step.
    """
    extent = float(np.ptp(prep.X[0], axis=0).max()) or 1.0
    if kind == "kg":
        err = np.sqrt(KEYFRAME_ERROR_SHARE) * target / 100.0 * _kg_denominator(prep.X)
        q = err * np.sqrt(12.0 / prep.X.size)
    else:
        q = max(step, 1e-9) * prep.diag
    return int(np.clip(np.ceil(np.log2(extent / max(q, 1e-300) + 1.0)), 6, 16))


def _at_target(pt: Point, kind: str, target: float, fv: int) -> float:
    """A probe's bytes moved along the typical slope to the target: to compare two
    candidates from one evaluation each."""
    m = pt.metric(kind, fv)
    if kind == "bpvf":
        return pt.kg * (m / target) ** (_SLOPE["kg"] / -_SLOPE["bpvf"])
    return pt.bytes * (m / target) ** (-_SLOPE["bpvf"] / _SLOPE[kind])


#: A candidate is near its floor when a three times finer step leaves at least this share
#: of its error: more clusters may then pay, and for a size target finer key-frames.
FLOOR_RATIO = 0.65
#: Finer key-frame grids a size target tries when its spectral plan sits on its floor.
KEYFRAME_RETRIES = 2
#: ... and only while its key-frames explain at least this share of its error energy
#: (:meth:`SpectralCandidate.keyframe_share`, an underestimate: the transfer amplifies
#: the key-frame's error). Measured where a finer grid won: 0.74 and 0.41 (the walker of
#: the tests at 1.84 and 2.0 bpvf), 0.12 (horse_gallop, 1.2 bpvf); where it lost: 0.12
#: (cesium_man_welded, 0.9 bpvf), and 0.036 / 0.037 for a second grid once the first
#: had won (walker at 2.0, horse at 1.2 bpvf): the bound stops those.
KEYFRAME_FLOOR_SHARE = 0.08
#: Most full evaluations (the transfer on every frame) of a size target's final choice.
SIZE_CHOICE_EVALS = 16


def _size_choice(points: list[Point], target: float, fv: int) -> tuple[Point | None, int]:
    """The lowest-KG point of ``points`` that fits in ``target`` bpvf, KG measured on
    every frame; and the full evaluations that took.

    A spectral evaluation estimates KG on a subset of frames (bytes are exact), so the
    estimates of two points on a floor can rank them wrongly: a stream bigger *and*
    worse than one the search saw could win (issue 23). Every point whose KG (exact, or
    estimated where not yet measured) is below the best exact one so far is evaluated
    in full, lowest first, until none is left (at most :data:`SIZE_CHOICE_EVALS`);
    of equal KG the smaller stream wins. The returned point is thus never beaten on
    both axes (fewer bytes and a lower KG) by a point the search evaluated. Each point
    measured in full is replaced in ``points`` by its full evaluation.
    """
    def fits():
        return [i for i, x in enumerate(points) if 8.0 * x.bytes / fv <= target]

    def key(i):
        return (points[i].kg, points[i].bytes)

    if not fits():
        return None, 0
    evals = 0
    best = None
    while True:
        pending = [i for i in fits() if best is None or key(i) < key(best)]
        exact = [i for i in pending if points[i].exact]
        if exact:
            best = min(exact, key=key)
            continue
        if not pending or evals >= SIZE_CHOICE_EVALS:
            break
        i = min(pending, key=key)
        x = points[i]
        points[i] = x.cand.evaluate(x.step, x.factor, x.ranks, full=True)
        evals += 1
    if best is None:  # (only if every fitting point was an estimate past the budget)
        best = min(fits(), key=key)
    return points[best], evals


def choose_plan(prep: Prepared, p: EncodeParams, *, workers: int | None = None,
                progress: bool = False):
    """Return ``(stream bytes, plan, report)`` for ``p``'s target (or the default one).

    The stages: the vertex-domain tool (aligned or not: one probe each decides), then the
    spectral tool with one cluster and, when that one fights its transfer floor (its
    error falls little with a finer step) or misses, with more clusters.
    """
    t0 = time.perf_counter()
    targets = p.targets or {"kg": DEFAULT_TARGET_KG}
    (kind, target), = targets.items()
    if p.tool == "predictive":
        raise InputError("rate control chooses among the trajectory tools; the predictive "
                         "tool takes fixed parameters (clusters, bases, coef_step)")
    fv = prep.n_frames * prep.n_vertices
    asked_kind, asked = kind, target
    kg_weight, lr_ref, max_kg = 0.0, 1.0, None
    if kind in ("lr", "lr_rel"):
        # LR_rel = 100 LR / (the original's mean edge energy): the search runs in LR
        # units, the joint objective's KG bound scaled to them (Point.metric)
        lr_ref = float(lr_reference(prep.X, prep.F).mean())
        if not lr_ref > 0.0:
            raise InputError("an LR target needs edges of non-zero length")
        if kind == "lr_rel":
            kind, target = "lr", target / 100.0 * lr_ref
        max_kg = float(p.max_kg) if p.max_kg is not None else DEFAULT_MAX_KG
        kg_weight = target / max_kg
    need_lr = kind == "lr"
    outcomes: list[Outcome] = []
    #: every point evaluated, with the candidate's name (a size target chooses among them)
    points: list[tuple[str, Point]] = []
    state = {"best": None, "closest": None}
    bar = None
    if progress:
        from tqdm import tqdm  # defers tqdm (150 ms at import; only a bar needs it)

        bar = tqdm(desc="rate control", leave=False, unit="candidate")

    def run(cand, start=None) -> Point | None:
        t = time.perf_counter()
        pt, tried = land(cand, kind, target, fv, start=start)
        points.extend((cand.name, x) for x in tried)
        for x in tried:
            c = state["closest"]
            gap = abs(np.log(x.metric(kind, fv) / target))
            if c is None or gap < abs(np.log(c.metric(kind, fv) / target)):
                state["closest"] = x
        outcomes.append(Outcome(cand.name, pt, len(tried), time.perf_counter() - t,
                                [(x.step, x.factor, x.bytes, x.kg, x.lr) for x in tried]))
        if pt is not None and isinstance(cand, SpectralCandidate):
            outcomes[-1].keyframe_share = round(cand.keyframe_share(pt), 3)
        if pt is not None and _better(kind, pt, state["best"], fv):
            state["best"] = pt
        if bar is not None:  # not `if bar`: a tqdm without a total refuses bool()
            bar.update()
        err = "kg" if kind == "bpvf" else kind
        state["floor"] = min(x.metric(err, fv) for x in tried) if tried else float("inf")
        return pt

    tools = [TOOL_NAMES[p.tool]] if p.tool != "auto" else [ClusterTool.VERTEX_PCA,
                                                            ClusterTool.SPECTRAL_PCA]
    nf, n = prep.n_frames, prep.n_vertices
    vertex_step = None
    if ClusterTool.VERTEX_PCA in tools:
        lay = pca_layout(p.layout, ClusterTool.VERTEX_PCA)
        aligns = [bool(p.align)] if p.align is not None else [True, False]
        cands = [VertexCandidate(prep, p, need_lr, al, lay) for al in aligns]
        for c in cands:
            c.kg_weight = kg_weight
        if len(cands) > 1:
            q0 = cands[0].start_step(kind, target)
            probes = [c.evaluate(q0, RANK_RULE_FACTOR) for c in cands]
            points.extend((c.name, x) for c, x in zip(cands, probes, strict=True))
            score = [_at_target(x, kind, target, fv) for x in probes]
            cands = [cands[int(np.argmin(score))]]
        pt = run(cands[0])
        vertex_step = pt.step if pt is not None else None
    if ClusterTool.SPECTRAL_PCA in tools:
        K = min(SPECTRAL_BASES, default_bases(n)) if p.bases is None else int(p.bases)
        lay = pca_layout(p.layout, ClusterTool.SPECTRAL_PCA)
        start = vertex_step
        ref = state["best"] or state["closest"]
        if p.keyframe_bits is not None:
            bits = int(p.keyframe_bits)
        elif kind == "bpvf" and ref is not None:
            # a size target: the key-frame grid for the KG the vertex tool reached at that
            # size (a grid from the trajectory step alone was far too coarse: 6 bits on
            # horse at 0.6 bpvf, a key-frame floor of KG 2.8 %)
            bits = _spectral_bits(ref.step, prep, "kg", float(ref.kg))
        else:
            guess = start if start is not None else _Candidate(prep, p, False).start_step(
                kind, target)
            bits = _spectral_bits(guess, prep, kind, target)
        Jd = default_clusters(nf)
        Js = [int(p.clusters)] if p.clusters is not None else list(dict.fromkeys(
            [1, min(nf, max(2, Jd // 2)), min(nf, max(2, Jd))]))
        skip: set[int] = set()
        for i, J in enumerate(Js):
            if i in skip:
                continue
            try:
                cand = SpectralCandidate(prep, p, need_lr, p.align is not False, J, K, bits,
                                         lay, workers=workers)
            except InputError:
                continue
            cand.kg_weight = kg_weight
            pt = run(cand, start)
            last = i + 1 == len(Js)
            floor_near = pt is None
            if pt is not None and (not last or J > 1):
                # does a finer step still pay? if the error hardly falls, the transfer's
                # floor is near: more clusters may pay (else they cannot), and at the
                # last rung format 1.0's predictive coder on the same bases may
                finer = cand.evaluate(pt.step / 3.0, 1.0, pt.ranks)
                points.append((cand.name, finer))
                err = "kg" if kind == "bpvf" else kind
                ratio = finer.metric(err, fv) / pt.metric(err, fv)
                outcomes[-1].floor_ratio = round(float(ratio), 3)
                floor_near = ratio >= FLOOR_RATIO
            if J > 1 and (last or p.clusters is not None) and floor_near:
                # it wins at the finest qualities of long, high-rank captures
                pp = run(cand.predictive(), pt.step if pt is not None else start)
                if pt is None or (pp is not None and _better(kind, pp, pt, fv)):
                    pt = pp
            if not floor_near:
                break
            if pt is not None:
                start = pt.step
            elif i + 2 < len(Js) and kind != "bpvf" and state["floor"] > 2.5 * target:
                skip.add(i + 1)  # far from the target: skip the middle rung
        # A size target on the spectral floor: the key-frame grid chosen for the KG the
        # vertex tool reached at that size is then what binds (horse_gallop at 1.2
        # bpvf: 10 bits, KG 0.446 % where 11 bits give 0.400 % in 1.17 bpvf), and more
        # bytes buy nothing. Finer grids on the same clusters, while they win.
        top = state["best"]
        for _ in range(KEYFRAME_RETRIES if kind == "bpvf" and p.keyframe_bits is None else 0):
            c0 = top.cand if top is not None else None
            if not isinstance(c0, SpectralCandidate) or c0.tool != ClusterTool.SPECTRAL_PCA:
                break
            if c0.keyframe_share(top) < KEYFRAME_FLOOR_SHARE:
                break  # the key-frames explain little of the error: a finer grid cannot pay
            finer = c0.evaluate(top.step / 3.0, 1.0, top.ranks)
            points.append((c0.name, finer))
            if finer.kg < FLOOR_RATIO * top.kg:
                break  # not on a floor: a finer step still pays, the grid does not bind
            nb = max(c0.bits + 1, _spectral_bits(top.step, prep, "kg", float(top.kg)))
            if nb > 16:
                break
            try:
                c2 = SpectralCandidate(prep, p, need_lr, c0.align, c0.clusters_asked, K, nb,
                                       lay, workers=workers)
            except InputError:
                break
            c2.kg_weight = kg_weight
            run(c2, top.step)
            if state["best"] is top:
                break  # the finer grid did not win
            top = state["best"]
    if bar is not None:
        bar.close()
    best, closest = state["best"], state["closest"]
    full_evals = 0
    if kind == "bpvf" and best is not None:
        # the lowest KG that fits, measured on every frame, beaten by no point seen
        pts = [x for _, x in points]
        best, full_evals = _size_choice(pts, target, fv)
        points = [(name, x) for (name, _), x in zip(points, pts, strict=True)]
    missed = best is None
    if missed:
        if closest is None:
            raise InputError(f"no plan can be coded for this animation (tried: "
                             f"{', '.join(o.name for o in outcomes) or 'none'})")
        hint = ""
        if kind == "bpvf":
            hint = f" at KG {float(closest.kg):.3g} %"
            if not p.any_face_order:
                # the faces in the caller's order are often most of a small budget
                hint += ("; --any-face-order (any_face_order=True) codes the faces in "
                         "fewer bits, the vertex order still exact")
        # (stack: this function, encode_single, codec.encode, then the caller of encode)
        if kind == "lr":
            lr_c = float(closest.lr) * (100.0 / lr_ref if asked_kind == "lr_rel" else 1.0)
            warnings.warn(f"no plan reaches {asked_kind} <= {asked:g} with KG <= "
                          f"{max_kg:g} %; the closest reached {asked_kind} {lr_c:.4g} at "
                          f"KG {float(closest.kg):.3g} %", stacklevel=4)
        else:
            warnings.warn(f"no plan reaches {kind} <= {target:g}; the closest reached "
                          f"{closest.metric(kind, fv):.4g}{hint}", stacklevel=4)
        best = closest
    data, plan, kg, lr = best.build()
    if not missed and kind != "bpvf" and isinstance(best.cand, SpectralCandidate):
        # the search estimated the error on a subset of frames: if the full stream is
        # over the target, step down along the local slope (at most twice)
        for _ in range(2):
            m = kg if kind == "kg" else max(lr, kg * kg_weight)
            if m <= target:
                break
            f = (_aim(kind, target) / m) ** (1.0 / _SLOPE[kind])
            pt2 = best.cand.evaluate(best.step * f, best.factor, best.ranks, full=True)
            data, plan, kg, lr = pt2.build()
            best = pt2
    reached = {"kg": kg, "bpvf": 8.0 * len(data) / fv}
    if lr is not None:
        reached.update(lr=lr, lr_rel=100.0 * lr / lr_ref)
    report = {
        "target": {asked_kind: asked},
        "target_met": not missed,
        "reached": reached,
        **({"max_kg": max_kg} if max_kg is not None else {}),
        "rate_control": {"candidates": [
            {"name": o.name, "evals": o.evals, "seconds": round(o.seconds, 3),
             "bytes": None if o.point is None else o.point.bytes,
             "kg": None if o.point is None else o.point.kg,
             "floor_ratio": o.floor_ratio, "keyframe_share": o.keyframe_share}
            for o in outcomes],
            # every point evaluated: KG on every frame where "full", else the estimate
            "points": [{"candidate": name, "bytes": x.bytes, "kg": x.kg, "full": x.exact,
                        **({"lr": x.lr} if x.lr is not None else {})} for name, x in points],
            "full_evaluations": full_evals,
            "seconds": time.perf_counter() - t0},
        "clusters": plan.clusters,
        "bases": plan.bases,
    }
    return data, plan, report
