"""Rate-distortion charts: KG, LR and STED against bpvf, every codec on one chart.

Log-log axes (the sweeps span two decades of rate and four of error). Each codec's points
are hollow markers; its Pareto front (the points no other of its points beats in both rate
and error) is the line with filled markers. On the sequences the paper reports, its
published points (Tables 2-3) are black stars, and spectramesh's front is drawn a second
time, dashed, with the connectivity bytes left out (as the paper counts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..baselines import codec_label
from ..baselines.paper import NOTE, paper_points
from .bdrate import pareto_front

#: (column, axis label) of each chart
CHARTS = {
    "kg": "KG error (%)",
    "lr": "LR error (1-ring ARAP energy)",
    "sted": "STED",
}
#: (colour, marker) of each codec in every rate-distortion chart (the HTML report's too)
CODEC_STYLE = {
    "spectramesh": ("tab:red", "o"),
    "spectramesh_auto": ("black", "*"),
    "draco": ("tab:blue", "s"),
    "meshopt": ("tab:cyan", "D"),
    "shape_pca": ("tab:green", "^"),
    "coddyac": ("tab:purple", "v"),
    "dynapack": ("tab:orange", "P"),
}


def codec_style(codec: str) -> tuple[str, str]:
    """The (colour, marker) of ``codec`` in a chart: :data:`CODEC_STYLE`'s, grey crosses
    for a codec it does not know."""
    return CODEC_STYLE.get(codec, ("tab:gray", "x"))


def _pyplot():
    import matplotlib  # defers matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # defers matplotlib

    return plt


def plot_sequence(rows: list[dict], sequence: str, out_dir) -> list[Path]:
    """Draw the three charts of one sequence; return the files written (PNG and SVG each).

    Parameters
    ----------
    rows : list of dict
        ``rd.csv`` rows (as :func:`spectramesh.bench.rd.read_rows` gives, or as measured).
    sequence : str
    out_dir : path
        Files are ``<sequence>_<metric>.png`` and ``.svg``.
    """
    plt = _pyplot()
    from matplotlib.ticker import FormatStrFormatter  # defers matplotlib

    out = Path(out_dir)
    mine = [r for r in rows if r["sequence"] == sequence and not r.get("error")]
    paper = paper_points(sequence)
    written = []
    for metric, ylabel in CHARTS.items():
        fig, ax = plt.subplots(figsize=(7.0, 4.8))
        for codec in dict.fromkeys(r["codec"] for r in mine):
            pts = [r for r in mine if r["codec"] == codec]
            rate = np.array([r["bpvf"] for r in pts], dtype=float)
            dist = np.array([r[metric] for r in pts], dtype=float)
            colour, marker = codec_style(codec)
            # every point hollow, the Pareto front filled and joined
            ax.scatter(rate, dist, marker=marker, s=24, facecolors="none", edgecolors=colour,
                       linewidths=0.9, zorder=3)
            fr, fd = pareto_front(rate, dist)
            ax.plot(fr, fd, color=colour, lw=1.4, marker=marker, ms=4.5, label=codec_label(codec),
                    zorder=2)
            if paper and codec == "spectramesh":
                conn = np.array([r.get("connectivity_bytes") or 0 for r in pts], dtype=float)
                vf = np.array([r["frames"] * r["vertices"] for r in pts], dtype=float)
                r2, d2 = pareto_front(rate - 8.0 * conn / vf, dist)
                ax.plot(r2, d2, color=colour, lw=1.0, ls="--", zorder=2,
                        label="spectramesh, connectivity not counted")
        if paper and metric in ("kg", "lr"):
            ax.scatter([p["bpvf"] for p in paper], [p[metric] for p in paper], marker="*",
                       s=90, color="black", zorder=4,
                       label="Chen et al. (paper)" + (", LR not comparable" if metric == "lr"
                                                       else ""))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(FormatStrFormatter("%g"))
        ax.tick_params(axis="x", which="minor", labelsize=6)
        ax.set_xlabel("bits per vertex per frame (whole stream)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{sequence}: {metric.upper()} against rate")
        ax.grid(True, which="both", lw=0.3, alpha=0.6)
        ax.legend(fontsize=7, loc="best")
        if paper and metric in ("kg", "lr"):
            fig.text(0.01, 0.005, NOTE, fontsize=5.5, color="0.3")
        fig.tight_layout(rect=(0, 0.02, 1, 1))
        for ext in ("png", "svg"):
            p = out / f"{sequence}_{metric}.{ext}"
            fig.savefig(p, dpi=130 if ext == "png" else None)
            written.append(p)
        plt.close(fig)
    return written


def plot_all(rows: list[dict], out_dir) -> list[Path]:
    """Draw the charts of every sequence in ``rows``; return the files written."""
    files = []
    for seq in dict.fromkeys(r["sequence"] for r in rows):
        files.extend(plot_sequence(rows, seq, out_dir))
    return files
