"""Rate-distortion charts: KG, LR and STED against bpvf, every codec on one chart.

Log-log axes (the sweeps span two decades of rate and up to seven of error), ticked at
every 1-9 x 10^k and labelled at the decades and at 2 and 5 x 10^k where those fit
(:func:`log_ticks`). Each codec's points are hollow markers; its Pareto front (the points
no other of its points beats in both rate and error) is the line with filled markers.
"spectramesh" is the codec as a user gets it (``spectramesh_auto``: rate control, KG
targets swept), listed first; "spectramesh, paper settings" (``spectramesh``) its fixed
settings. On the sequences the paper reports, its published points (Tables 2-3) are black
stars, and the paper settings' front is drawn a second time, dashed, with the
connectivity bytes left out (as the paper counts).

:func:`spectramesh.bench.rd.replot` redraws the charts of a result folder from its
``rd.csv``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..baselines import CODECS, codec_label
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
    "spectramesh_auto": ("tab:red", "o"),
    "spectramesh": ("tab:brown", "X"),
    "draco": ("tab:blue", "s"),
    "meshopt": ("tab:cyan", "D"),
    "shape_pca": ("tab:green", "^"),
    "coddyac": ("tab:purple", "v"),
    "dynapack": ("tab:orange", "P"),
}
#: the codec listed first in legends and tables: spectramesh as a user gets it
DEFAULT_CODEC = "spectramesh_auto"
#: the multiples of 10^k a log axis labels where three labels a decade fit
LOG_LABELS = (1.0, 2.0, 5.0)
#: a log axis whose labelled ticks all lie in this range reads plain numbers (0.02, 5),
#: another reads 10^k (2x10^-5)
PLAIN_RANGE = (1e-4, 1e4)
_NUMTICKS = 1000  # LogLocator: never skip decades (which subs would empty)


def codec_style(codec: str) -> tuple[str, str]:
    """The (colour, marker) of ``codec`` in a chart: :data:`CODEC_STYLE`'s, grey crosses
    for a codec it does not know."""
    return CODEC_STYLE.get(codec, ("tab:gray", "x"))


def codec_order(codecs) -> list[str]:
    """The codec names ``codecs`` (once each) in the order charts and tables list them:
    :data:`DEFAULT_CODEC` first, then the order of
    :data:`spectramesh.baselines.CODECS`, names it does not know last as given."""
    known = [DEFAULT_CODEC, *(c for c in CODECS if c != DEFAULT_CODEC)]
    names = list(dict.fromkeys(codecs))
    return sorted(names, key=lambda c: known.index(c) if c in known else len(known))


def _pyplot():
    import matplotlib  # defers matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # defers matplotlib

    return plt


def log_ticks(axis, labels=LOG_LABELS) -> tuple[float, ...]:
    """Tick the log ``axis`` (its limits set) at every 1-9 x 10^k and label some of them.

    The ``labels`` multiples of each decade are labelled where ``len(labels)`` labels a
    decade fit the axis (matplotlib's ``get_tick_space``), the decades alone elsewhere;
    the other ticks are unlabelled (and gridded). Labels are plain numbers where all lie
    in :data:`PLAIN_RANGE`, 10^k notation otherwise. Return the multiples labelled.
    """
    from matplotlib.ticker import (  # defers matplotlib
        FormatStrFormatter,
        LogFormatterSciNotation,
        LogLocator,
        NullFormatter,
    )

    lo, hi = sorted(axis.get_view_interval())
    decades = math.log10(hi / lo)
    subs = tuple(float(c) for c in labels)
    if len(subs) * decades > axis.get_tick_space():
        subs = (1.0,)
    major = LogLocator(10.0, subs=subs, numticks=_NUMTICKS)
    axis.set_major_locator(major)
    axis.set_minor_locator(LogLocator(10.0, subs=[float(c) for c in range(1, 10)
                                                  if float(c) not in subs],
                                      numticks=_NUMTICKS))
    shown = [t for t in major.tick_values(lo, hi) if lo <= t <= hi]
    if shown and PLAIN_RANGE[0] <= min(shown) and max(shown) <= PLAIN_RANGE[1]:
        axis.set_major_formatter(FormatStrFormatter("%g"))
    else:
        # label every tick the locator gives (its own thresholds would hide the 2s and 5s)
        axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False,
                                                         minor_thresholds=(np.inf, np.inf)))
    axis.set_minor_formatter(NullFormatter())
    return subs


def rd_figure(rows: list[dict], sequence: str, metric: str):
    """Return the matplotlib figure of one chart: ``metric`` against bpvf on ``sequence``.

    Parameters
    ----------
    rows : list of dict
        ``rd.csv`` rows (as :func:`spectramesh.bench.rd.read_rows` gives, or as measured);
        rows of other sequences and failed points are left out.
    sequence : str
    metric : str
        A key of :data:`CHARTS`.
    """
    plt = _pyplot()
    mine = [r for r in rows if r["sequence"] == sequence and not r.get("error")]
    paper = paper_points(sequence)
    fig, ax = plt.subplots(figsize=(8.6, 4.8))
    for codec in codec_order(r["codec"] for r in mine):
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
                    label=f"{codec_label(codec)},\nconnectivity not counted")
    if paper and metric in ("kg", "lr"):
        ax.scatter([p["bpvf"] for p in paper], [p[metric] for p in paper], marker="*",
                   s=90, color="black", zorder=4,
                   label="Chen et al. (paper)" + (", LR not comparable" if metric == "lr"
                                                   else ""))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("bits per vertex per frame (whole stream)")
    ax.set_ylabel(CHARTS[metric])
    ax.set_title(f"{sequence}: {metric.upper()} against rate")
    ax.grid(True, which="both", lw=0.3, alpha=0.6)
    log_ticks(ax.xaxis)
    log_ticks(ax.yaxis)
    # beside the axes, where it hides no curve
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    if paper and metric in ("kg", "lr"):
        fig.text(0.01, 0.005, NOTE, fontsize=5.5, color="0.3")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    return fig


def plot_sequence(rows: list[dict], sequence: str, out_dir) -> list[Path]:
    """Draw the three charts of one sequence (:func:`rd_figure`); return the files written
    (PNG and SVG each).

    Parameters
    ----------
    rows : list of dict
        ``rd.csv`` rows (as :func:`spectramesh.bench.rd.read_rows` gives, or as measured).
    sequence : str
    out_dir : path
        Files are ``<sequence>_<metric>.png`` and ``.svg``.
    """
    plt = _pyplot()
    out = Path(out_dir)
    written = []
    for metric in CHARTS:
        fig = rd_figure(rows, sequence, metric)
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
