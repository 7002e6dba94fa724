"""The Markdown section of ``docs/benchmarks.md`` written from a ``bench rd`` result folder."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

from ..baselines import CODECS, codec_label
from ..baselines.paper import NOTE, paper_points
from .plots import DEFAULT_CODEC, codec_order
from .rd import METRICS, read_rows

_METRIC_TITLE = {"kg": "KG", "lr": "LR", "sted": "STED"}


def _g(v, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}g}"


def _params(p: dict) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in p.items())


def _read_bd(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["bd_rate_percent"] = float(r["bd_rate_percent"]) if r["bd_rate_percent"] else math.nan
        r.setdefault("range", "all")  # written before the KG ranges existed
        r["range"] = r["range"] or "all"
    return rows


#: The BD-rate table's columns: (metric, range, heading).
_BD_CELLS = [("kg", "all", "KG"), ("kg", "kg<0.3", "KG < 0.3 %"),
             ("kg", "kg0.3-1.5", "KG 0.3–1.5 %"), ("kg", "kg>1.5", "KG > 1.5 %"),
             ("lr", "all", "LR"), ("sted", "all", "STED")]


def markdown_section(results, link_base=None) -> str:
    """Return Markdown with every point, the BD-rates and the plots of a ``bench rd`` run.

    Parameters
    ----------
    results : path
        The output folder of :func:`spectramesh.bench.rd.run_rd`, or its ``rd.csv``.
    link_base : path, optional
        The folder of the Markdown file the section goes into: image links are made
        relative to it (default: links relative to the results folder's parent).

    Returns
    -------
    str
        Headings start at level 3 (``###``), to sit inside the caller's page.
    """
    res = Path(results)
    folder = res.parent if res.suffix == ".csv" else res
    csv_path = res if res.suffix == ".csv" else res / "rd.csv"
    rows = read_rows(csv_path)
    base = Path(link_base) if link_base is not None else folder.parent
    meta = {}
    if (folder / "meta.json").exists():
        meta = json.loads((folder / "meta.json").read_text())
    bd = _read_bd(folder / "bdrate.csv")

    def link(name: str) -> str:
        return Path(os.path.relpath(folder / name, base)).as_posix()

    out = ["### Rate–distortion sweep", ""]
    m = meta.get("machine", {})
    if m:
        v = m.get("versions", {})
        cmd = "spectramesh bench rd" + (" --quick" if meta.get("quick") else "")
        out.append(f"Measured by `{cmd}` "
                   f"on {m.get('cpu')}, {m.get('cores')} cores, {m.get('memory_gib')} GiB "
                   f"({m.get('platform')}); "
                   + ", ".join(f"{k} {val}" for k, val in v.items() if val) + ". "
                   f"{meta.get('points')} points, {meta.get('failed', 0)} failed, "
                   f"{meta.get('total_s')} s in all.")
        out.append("")
    out += [
        "Every rate is the **complete stream** in bits per vertex per frame: connectivity "
        "(faces in their order) and the vertex order included. KG in percent "
        "(per-frame-centroid definition); LR is the 1-ring ARAP energy of Chen et al. "
        "eq. 10–11 (units of length², so it depends on the mesh's scale), LR_rel that "
        "energy relative to the original's own (%); STED with w = 7 hops, dt = 1, c = 0.3. "
        "Every point runs in a fresh process with BLAS pinned to one thread; encode and "
        "decode are wall-clock seconds (spectramesh runs its clusters on worker "
        "processes, one per core; the baselines use one core). Peak is the resident "
        "memory that encode + decode added to the loaded input, in MiB (for spectramesh "
        "plus the largest worker process's peak, which counts pages it shares with its "
        "parent, so it is an overestimate).",
        "",
        f"*{codec_label(DEFAULT_CODEC)}* is the codec as a user gets it (`{DEFAULT_CODEC}`: "
        "rate control, KG targets swept); "
        f"*{codec_label('spectramesh')}* (`spectramesh`) its fixed clusters, bases and "
        "coefficient step, the paper's (clusters, bases) on the sequences the paper reports. "
        "The charts are drawn from `rd.csv` alone: `spectramesh.bench.rd.replot(folder)` "
        "redraws them without measuring anything.",
        "",
    ]
    seqs = list(dict.fromkeys(r["sequence"] for r in rows))
    notes: list[str] = []
    for test in codec_order(r.get("test", "spectramesh") for r in bd):
        tbd = [r for r in bd if r.get("test", "spectramesh") == test]
        out += [f"#### BD-rate of *{codec_label(test)}* against each baseline", "",
                "Bjøntegaard delta rate (piecewise-cubic interpolation of log-rate over "
                "log-distortion, on the common range of each pair's Pareto fronts; the KG "
                "ranges integrate only over that part of it). "
                f"Negative: *{codec_label(test)}* needs that much less rate for the same "
                "error.",
                ""]
        out.append("| sequence | against | " + " | ".join(
            f"BD-rate on {title}" for _, _, title in _BD_CELLS) + " |")
        out.append("|---|---|" + "---|" * len(_BD_CELLS))
        for seq in seqs:
            for anchor in dict.fromkeys(r["anchor"] for r in tbd if r["sequence"] == seq):
                cells = []
                for metric, rng, _ in _BD_CELLS:
                    hit = [r for r in tbd if r["sequence"] == seq and r["anchor"] == anchor
                           and r["metric"] == metric and r["range"] == rng]
                    if not hit:
                        cells.append("—")
                        continue
                    r = hit[0]
                    if math.isnan(r["bd_rate_percent"]):
                        notes.append(r["reason"])
                        cells.append(f"n/a [{len(notes)}]")
                    else:
                        cells.append(f"{r['bd_rate_percent']:+.1f} %")
                out.append(f"| {seq} | {codec_label(anchor)} | " + " | ".join(cells) + " |")
        out.append("")
    for i, n in enumerate(notes, 1):
        out.append(f"[{i}] {n}  ")
    if notes:
        out.append("")
    out += requested_reached(rows)
    for seq in seqs:
        mine = [r for r in rows if r["sequence"] == seq]
        rank = {c: i for i, c in enumerate(codec_order(r["codec"] for r in mine))}
        mine.sort(key=lambda r: rank[r["codec"]])
        fr = next((r for r in mine if r.get("frames")), {})
        out.append(f"#### {seq}" + (f" ({fr['frames']} frames, {fr['vertices']} vertices)"
                                    if fr else ""))
        out.append("")
        for metric in METRICS:
            png = f"{seq}_{metric}.png"
            if (folder / png).exists():
                out.append(f"![{seq}: {_METRIC_TITLE[metric]} against bpvf]({link(png)})")
        out.append("")
        out.append("| codec | parameters | bytes | bpvf | KG % | LR | LR_rel % | STED | "
                   "encode s | decode s | peak MiB |")
        out.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in mine:
            if r.get("error"):
                out.append(f"| {codec_label(r['codec'])} | {_params(r['params'])} | failed: "
                           f"{r['error']} |||||||||")
                continue
            out.append("| " + " | ".join([
                codec_label(r["codec"]), _params(r["params"]), _g(r["bytes"]), _g(r["bpvf"]),
                _g(r["kg"]), _g(r["lr"]), _g(r["lr_rel"]), _g(r["sted"]),
                _g(r["encode_s"], 3), _g(r["decode_s"], 3), _g(r["peak_mb"], 3)]) + " |")
        out.append("")
        paper = paper_points(seq)
        if paper:
            out.append(f"Published points drawn on the charts ({NOTE}):")
            out.append("")
            out.append("| clusters | bases | bpvf | KG % | LR | table |")
            out.append("|---|---|---|---|---|---|")
            for p in paper:
                out.append(f"| {p['clusters']} | {p['bases']} | {p['bpvf']} | {p['kg']} | "
                           f"{p['lr']} | {p['table']} |")
            out.append("")
    out += ["#### What each baseline leaves out", ""]
    for name, cls in CODECS.items():
        if name in ("spectramesh", "spectramesh_auto"):
            continue
        out.append(f"- **{cls.label}** (`{name}`; {cls.reference}). {cls.leaves_out}")
    out.append("")
    return "\n".join(out)


def requested_reached(rows: list[dict]) -> list[str]:
    """The table of rate control: each target asked for against what the stream reached."""
    auto = [r for r in rows if r["codec"] == DEFAULT_CODEC and not r.get("error")]
    if not auto:
        return []
    out = ["#### Rate control: requested against reached", "",
           f"Each *{codec_label(DEFAULT_CODEC)}* point (`{DEFAULT_CODEC}`) asks for a KG "
           "target; reached is measured on the decoded stream. In the window: within "
           "[0.85 X, X].", "",
           "| sequence | requested KG % | reached KG % | reached / requested | in window | "
           "bpvf | encode s |", "|---|---|---|---|---|---|---|"]
    for r in auto:
        p = r["params"] if isinstance(r["params"], dict) else json.loads(r["params"])
        want = p.get("target_kg")
        if want is None:
            continue
        ratio = r["kg"] / want
        ok = "yes" if 0.85 <= ratio <= 1.0 + 1e-9 else "no"
        out.append(f"| {r['sequence']} | {_g(want)} | {_g(r['kg'])} | {ratio:.3f} | {ok} | "
                   f"{_g(r['bpvf'])} | {_g(r['encode_s'], 3)} |")
    out.append("")
    return out
