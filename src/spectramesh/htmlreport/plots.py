"""The report's charts, drawn by matplotlib as SVG text to inline in the page.

The charts over frames share one horizontal layout (the same margins), and each says
where its frame axis lies in the figure (:class:`Chart` ``x0``, ``x1``, ``top``,
``bottom``, fractions of the figure), so that the page can draw the player's current
frame on them and seek where they are clicked.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass

import numpy as np

from ..baselines import codec_label
from ..bench.bdrate import pareto_front
from ..bench.plots import codec_order, codec_style, log_ticks
from .data import BIT_PARTS, ReportData

_LEFT, _RIGHT = 0.075, 0.985  # figure fractions of every frame axis: the charts align
_WIDTH = 9.0  # inches; the page scales the SVG to its column
_PART_COLOURS = {"coefficients": "#d62728", "key-frames": "#1f77b4", "motion": "#2ca02c",
                 "shared": "#9c9c9c"}


@dataclass
class Chart:
    """One chart: its SVG markup and, for charts over frames, where the frame axis is.

    ``x0`` / ``x1`` are the figure-width fractions of frames ``f0`` and ``f1``; ``top`` /
    ``bottom`` the figure-height fractions (from the top) that the axes span. None for a
    chart that is not over frames.
    """

    name: str
    title: str
    svg: str
    f0: int | None = None
    f1: int | None = None
    x0: float | None = None
    x1: float | None = None
    top: float | None = None
    bottom: float | None = None


def _pyplot():
    import matplotlib  # defers matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # defers matplotlib

    return plt


def _svg_text(fig, salt: str) -> str:
    """The figure as inline SVG: text kept as text (small, selectable), no date, no size
    attributes (the page's CSS sizes it), ids salted per chart (several share a page)."""
    import matplotlib  # defers matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": salt}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    head_end = text.index(">")
    head = re.sub(r'\s(width|height)="[^"]*"', "", text[:head_end])
    return head + ' class="sm-svg" role="img"' + text[head_end:]


def _frame_chart(name: str, title: str, fig, axes, n_frames: int) -> Chart:
    fig.canvas.draw()
    w = fig.bbox.width
    f1 = max(n_frames - 1, 1)
    x0 = axes[0].transData.transform((0.0, 0.0))[0] / w
    x1 = axes[0].transData.transform((float(f1), 0.0))[0] / w
    boxes = [ax.get_position() for ax in axes]
    top = 1.0 - max(b.y1 for b in boxes)
    bottom = 1.0 - min(b.y0 for b in boxes)
    plt = _pyplot()
    svg = _svg_text(fig, name)
    plt.close(fig)
    return Chart(name, title, svg, 0, f1, float(x0), float(x1), float(top), float(bottom))


def _frame_axes(ax, n_frames: int) -> None:
    ax.set_xlim(-0.5, n_frames - 0.5)
    ax.grid(True, lw=0.3, alpha=0.6)
    ax.tick_params(labelsize=8)


def _mark_keys(ax, key_frames) -> None:
    for k in key_frames:
        if k >= 0:
            ax.axvline(k, color="0.35", lw=0.7, ls=":", zorder=1)


def error_chart(d: ReportData) -> Chart:
    """KG, LR and STED of every frame, key-frames dotted."""
    plt = _pyplot()
    n = d.original.n_frames
    rows = [("kg", "KG (%)"), ("lr", "LR (ARAP energy)"), ("sted", "STED")]
    fig, axes = plt.subplots(len(rows), 1, figsize=(_WIDTH, 5.2), sharex=True)
    fig.subplots_adjust(left=_LEFT, right=_RIGHT, top=0.97, bottom=0.09, hspace=0.12)
    x = np.arange(n)
    for ax, (key, label) in zip(axes, rows, strict=True):
        y = d.series[key]
        ax.plot(x, y, color="tab:red", lw=1.2, marker="." if n <= 60 else None, ms=3)
        ax.set_ylabel(label, fontsize=8)
        _frame_axes(ax, n)
        _mark_keys(ax, d.key_frames)
        finite = y[np.isfinite(y)]
        if finite.size:
            ax.axhline(float(finite.mean()), color="tab:red", lw=0.6, ls="--", alpha=0.6)
        ax.set_ylim(bottom=0)
    axes[-1].set_xlabel("frame", fontsize=8)
    return _frame_chart("errors", "Error per frame", fig, list(axes), n)


def bits_chart(d: ReportData) -> Chart:
    """Bits attributed to each frame, stacked by part of the stream."""
    plt = _pyplot()
    n = d.original.n_frames
    fig, ax = plt.subplots(figsize=(_WIDTH, 2.6))
    fig.subplots_adjust(left=_LEFT, right=_RIGHT, top=0.9, bottom=0.2)
    x = np.arange(n)
    base = np.zeros(n)
    # Stacked steps rather than bars: one path per part whatever the frame count.
    for part in BIT_PARTS:
        top = base + d.bits[part]
        ax.fill_between(x, base / 1000.0, top / 1000.0, step="mid", lw=0,
                        color=_PART_COLOURS[part], label=part)
        base = top
    ax.axhline(base.mean() / 1000.0, color="black", lw=0.7, ls="--",
               label=f"mean {base.mean() / 1000.0:.3g} kbit")
    _frame_axes(ax, n)
    _mark_keys(ax, d.key_frames)
    ax.set_ylim(bottom=0)
    ax.set_ylabel("kbit per frame", fontsize=8)
    ax.set_xlabel("frame", fontsize=8)
    ax.legend(fontsize=7, ncol=5, loc="lower center", bbox_to_anchor=(0.5, 1.0),
              frameon=False)
    return _frame_chart("bits", "Bits per frame", fig, [ax], n)


def cluster_chart(d: ReportData) -> Chart:
    """The cluster of each frame over time (one row per cluster), key-frames starred."""
    plt = _pyplot()
    n = d.original.n_frames
    J = len(d.key_frames)
    fig, ax = plt.subplots(figsize=(_WIDTH, 0.9 + 0.28 * J))
    fig.subplots_adjust(left=_LEFT, right=_RIGHT, top=1.0 - 0.25 / (0.9 + 0.28 * J),
                        bottom=0.55 / (0.9 + 0.28 * J))
    cmap = plt.get_cmap("tab10")
    labels = d.labels
    for j in range(J):
        # Runs of consecutive frames of cluster j: one bar each.
        on = np.r_[False, labels == j, False]
        starts = np.flatnonzero(~on[:-1] & on[1:])
        ends = np.flatnonzero(on[:-1] & ~on[1:])
        ax.broken_barh([(s - 0.5, e - s) for s, e in zip(starts, ends, strict=True)],
                       (j - 0.35, 0.7), color=cmap(j % 10), lw=0)
        k = d.key_frames[j]
        if k >= 0:
            ax.plot([k], [j], marker="*", ms=10, color="white", mec="black", mew=0.9,
                    zorder=3, label="key-frame" if j == 0 else None)
    _frame_axes(ax, n)
    ax.set_ylim(J - 0.5, -0.5)
    ax.set_yticks(range(J))
    ax.set_yticklabels([str(j) for j in range(J)], fontsize=7)
    ax.set_ylabel("cluster", fontsize=8)
    ax.set_xlabel("frame", fontsize=8)
    ax.grid(False)
    return _frame_chart("clusters", "Cluster of each frame (key-frames starred)", fig, [ax],
                        n)


def rd_chart(rows: list[dict], sequence: str, point: dict) -> Chart:
    """This stream's rate and errors against the Pareto fronts of a ``bench rd`` sweep.

    Parameters
    ----------
    rows : list of dict
        ``rd.csv`` rows of ``sequence`` (errors left out).
    point : dict
        ``bpvf``, ``kg``, ``lr``, ``sted`` of this stream.
    """
    plt = _pyplot()
    charts = [("kg", "KG (%)"), ("lr", "LR (ARAP energy)"), ("sted", "STED")]
    fig, axes = plt.subplots(1, 3, figsize=(_WIDTH, 3.3))
    fig.subplots_adjust(left=0.07, right=0.99, top=0.8, bottom=0.16, wspace=0.32)
    handles = {}
    for ax, (metric, label) in zip(axes, charts, strict=True):
        for codec in codec_order(r["codec"] for r in rows):
            pts = [r for r in rows if r["codec"] == codec]
            rate = np.array([r["bpvf"] for r in pts], dtype=float)
            dist = np.array([r[metric] for r in pts], dtype=float)
            colour, marker = codec_style(codec)
            ax.scatter(rate, dist, marker=marker, s=16, facecolors="none", edgecolors=colour,
                       linewidths=0.8, zorder=3)
            fr, fd = pareto_front(rate, dist)
            (h,) = ax.plot(fr, fd, color=colour, lw=1.2, marker=marker, ms=3.5, zorder=2)
            handles.setdefault(codec_label(codec), h)
        if point.get(metric, 0) > 0 and point.get("bpvf", 0) > 0:
            (h,) = ax.plot([point["bpvf"]], [point[metric]], marker="*", ms=15, color="gold",
                           mec="black", mew=1.0, ls="none", zorder=5)
            handles.setdefault("this stream", h)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("bpvf (whole stream)", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, which="both", lw=0.3, alpha=0.6)
        log_ticks(ax.xaxis)
        log_ticks(ax.yaxis)
    # four columns: eight entries in two rows that fit the figure's width
    fig.legend(list(handles.values()), list(handles), fontsize=7, ncol=min(len(handles), 4),
               loc="upper center", frameon=False)
    svg = _svg_text(fig, "rd")
    plt.close(fig)
    return Chart("rd", f"Rate-distortion on {sequence}: this stream against bench rd", svg)
