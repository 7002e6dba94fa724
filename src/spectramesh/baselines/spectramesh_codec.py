"""spectramesh itself behind the benchmark interface, with its sweep."""

from __future__ import annotations

from ..animation import Animation
from ..codec import decode, encode, stream_info
from ..codec.params import default_bases, default_clusters
from .base import Codec, check_animation
from .paper import paper_points

#: the codec's default coefficient step (EncodeParams.coef_step)
DEFAULT_STEP = 3.5e-5
#: estimated seconds of encode + decode that a full sweep may spend per sequence
FULL_BUDGET_S = 200.0


def estimated_seconds(clusters: int, bases: int, n_vertices: int) -> float:
    """Return a rough encode + decode time of one point on this kind of 2-core machine.

    A per-cluster eigen-solve and factorisation dominate: measured ~1.7 s per 1000
    vertices per cluster at 600 bases (horse, samba, chicken, cesium_man), growing about
    as ``bases ** 1.5``.
    """
    return 1.7e-3 * clusters * n_vertices * (bases / 600.0) ** 1.5


class Spectramesh(Codec):
    """Chen et al.'s scheme as spectramesh implements it (``spectramesh.encode``)."""

    name = "spectramesh"
    label = "spectramesh, paper settings"
    reference = "Chen et al., local spectral analysis and deformation transfer"
    leaves_out = "This project's codec; see docs/format.md for what it does beyond the paper."

    def encode(self, animation, **params) -> bytes:
        """Return ``spectramesh.encode(animation, **params)`` (clusters, bases, coef_step...)."""
        return encode(check_animation(animation), **params)

    def decode(self, data) -> Animation:
        """Return ``spectramesh.decode(data)``."""
        return decode(data)

    def connectivity_bytes(self, data: bytes) -> int:
        """Return the size of the CONNECTIVITY section."""
        return int(stream_info(data)["sections"].get("CONNECTIVITY", {}).get("bytes", 0))

    def sweep(self, quick: bool = False, animation=None, budget_s: float | None = None,
              ) -> list[dict]:
        """Clusters, bases and coefficient step around the defaults (or the paper's settings).

        Candidates, in priority order: on a sequence of the paper's Tables 2-3 (by name:
        horse_gallop, samba) its (clusters, bases) settings at the default step, then its
        middle setting at twice and half the step; elsewhere the defaults (J clusters, K
        bases), the step doubled, J/2 clusters, 2K/3 bases, the step halved, 2J clusters,
        4K/3 bases. Full: candidates are taken in order while the sum of their
        :func:`estimated_seconds` stays within ``budget_s`` (default
        :data:`FULL_BUDGET_S`), then the cheapest others until there are two. Quick:
        1 cluster with 200 bases, J with 400, J with min(K, 600) at twice the step.
        """
        nf = animation.n_frames if animation is not None else 48
        nv = animation.n_vertices if animation is not None else 8431
        J = default_clusters(nf)
        K = default_bases(nv)
        kmax = max(8, nv // 3)
        q = DEFAULT_STEP
        if quick:
            cands = [(1, 200, q), (J, 400, q), (J, min(K, 600), 2 * q)]
        else:
            paper = paper_points(animation.name or "") if animation is not None else []
            if paper:
                cands = [(p["clusters"], p["bases"], q) for p in paper]
                c0, b0 = paper[1]["clusters"], paper[1]["bases"]
                cands += [(c0, b0, 2 * q), (c0, b0, q / 2)]
            else:
                cands = [(J, K, q), (J, K, 2 * q), (max(1, J // 2), K, q), (J, 2 * K // 3, q),
                         (J, K, q / 2), (2 * J, K, q), (J, 4 * K // 3, q)]
        pts, seen = [], set()
        for c, b, s in cands:
            key = (max(1, min(c, nf)), max(8, min(b, kmax)), s)
            if key not in seen:
                seen.add(key)
                pts.append(key)
        if not quick:
            budget = FULL_BUDGET_S if budget_s is None else float(budget_s)
            cost = [estimated_seconds(c, b, nv) for c, b, _ in pts]
            chosen, spent = [], 0.0
            for i, t in enumerate(cost):
                if spent + t <= budget:
                    chosen.append(i)
                    spent += t
            for i in sorted(range(len(pts)), key=cost.__getitem__):
                if len(chosen) >= min(2, len(pts)):
                    break
                if i not in chosen:
                    chosen.append(i)
            pts = [pts[i] for i in sorted(chosen)]
        return [{"clusters": c, "bases": b, "coef_step": s} for c, b, s in pts]


#: KG targets (%) of the ``spectramesh_auto`` sweep (shown as "spectramesh"): from the
#: streaming end (a few %) to near-lossless, so that every baseline's curve has a common
#: range with it.
AUTO_TARGETS = (6.0, 3.0, 1.5, 0.8, 0.5, 0.3, 0.15, 0.07, 0.05)
AUTO_TARGETS_QUICK = (2.0, 0.5)


class SpectrameshAuto(Spectramesh):
    """spectramesh with rate control: the encoder picks tool, clusters, bases, rank and
    steps for each requested KG (``spectramesh.encode(animation, target_kg=X)``)."""

    name = "spectramesh_auto"
    label = "spectramesh"
    reference = "Chen et al., with this project's trajectory tools and rate control"
    leaves_out = ("This project's codec with rate control: the tool (trajectory PCA of "
                  "the spectral coefficients with deformation transfer, or of the vertex "
                  "positions), clusters, bases, rank and steps are chosen per target.")

    def sweep(self, quick: bool = False, animation=None, budget_s: float | None = None,
              ) -> list[dict]:
        """KG targets from 6 % to 0.05 % (quick: 2 % and 0.5 %)."""
        targets = AUTO_TARGETS_QUICK if quick else AUTO_TARGETS
        return [{"target_kg": t} for t in targets]
