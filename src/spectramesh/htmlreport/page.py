"""The page: header figures, the player, the charts and the parameters, in one HTML file.

The template, style sheet and player script are package data (``assets/``); everything,
data included, is inlined, so the file opens from disk with no network and no server.
"""

from __future__ import annotations

import base64
import html
import json
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from .._version import __version__
from ..errors import UsageError
from . import plots
from .data import ReportData
from .player import BudgetError, FramePlan, plan_frames, player_payload
from .view import UpGuess, guess_up
from .wasm import PageDecoder

MB = 1_000_000
#: Colours of the stream's sections in the budget bar (others grey).
_SECTION_COLOURS = {
    "COEFFICIENTS": "#d62728", "KEYFRAMES": "#1f77b4", "MOTION": "#2ca02c",
    "CONNECTIVITY": "#ff7f0e", "CLUSTERS": "#9467bd", "METADATA": "#8c564b",
    "PARAMS": "#e377c2", "ISOLATED": "#17becf", "container": "#7f7f7f",
}
#: Characters of JSON per frame shown besides the arrays (its entries in two lists).
_JSON_PER_FRAME = 16


@dataclass
class RenderedReport:
    """A rendered page and what it holds."""

    html: str
    plan: FramePlan
    data: ReportData
    decoded_in_page: bool = False  # the decoded side is decoded in the page
    up: str = "y"  # the player's initial up axis
    up_guess: UpGuess | None = None  # when it was guessed


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath("assets", name).read_text(encoding="utf-8")


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _num(v, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, int | np.integer):
        return f"{int(v):,}"
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e6):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def _bytes(n: int) -> str:
    if n < 10_000:
        return f"{n:,} bytes"
    if n < 10 * MB:
        return f"{n / 1000:.1f} kB"
    return f"{n / MB:.1f} MB"


def _seconds(s) -> str:
    if s is None:
        return "not known"
    return f"{s:.3g} s" if s < 100 else f"{s / 60:.1f} min"


def ordinal(n: int) -> str:
    """``1st``, ``2nd``, ``3rd``, ``4th``, ..., ``11th``, ``21st``."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _card(key: str, value: str, detail: str = "") -> str:
    d = f'<div class="d">{detail}</div>' if detail else ""
    return f'<div class="card"><div class="k">{_e(key)}</div><div class="v">{value}</div>{d}</div>'


def _clusters_value(clusters: list[dict]) -> str:
    bases = sorted({c["bases"] for c in clusters if c.get("bases") is not None})
    if not bases:  # vertex-domain clusters: no basis
        ranks = sorted({c.get("rank") or 0 for c in clusters})
        return f"{len(clusters)} × vertex PCA, rank {'/'.join(map(str, ranks))}"
    b = str(bases[0]) if len(bases) == 1 else f"{bases[0]}–{bases[-1]}"
    return f"{len(clusters)} × {b}"


def _steps_detail(clusters: list[dict]) -> str:
    lo = min(c["step_min"] for c in clusters)
    hi = max(c["step_max"] for c in clusters)
    bands = sorted({c["bands"] for c in clusters})
    steps = _num(lo) if lo == hi else f"{_num(lo)} – {_num(hi)}"
    return f"coefficient step {steps}; {'/'.join(map(str, bands))} bands"


def summary_html(d: ReportData) -> str:
    """The header: sizes, rate, errors, times, and the bit budget by section."""
    info, fig, o = d.info, d.figures, d.original
    raw = o.vertices.size * 4 + o.faces.size * 4
    fps = o.fps or info.get("fps")
    duration = (o.n_frames - 1) / fps if fps else None
    cards = [
        _card("stream", _e(_bytes(info["bytes"])),
              f"raw float32 {_e(_bytes(raw))}, ratio 1:{raw / info['bytes']:.0f}"),
        _card("bpvf", _num(info["bpvf"]),
              f"{_num(info['bpvf_without_connectivity'])} without the connectivity"),
        _card("frames × vertices", f"{o.n_frames:,} × {o.n_vertices:,}",
              f"{o.n_faces:,} faces" + (f", {fps:g} fps, {duration:.2f} s" if fps else "")),
        _card("KG", f"{_num(fig['kg'])} %", "Karni–Gotsman error"),
        _card("LR", _num(fig["lr"]), f"LR_rel {_num(fig['lr_rel'])} %"),
        _card("STED", _num(fig["sted"]),
              f"spatial {_num(fig['sted_spatial'])}, temporal {_num(fig['sted_temporal'])}"),
        _card("RMS error", f"{_num(fig['rms_bbox'])} %",
              f"of the diagonal; max {_num(fig['max_bbox'])} %"),
        _card("clusters × bases", _e(_clusters_value(info["clusters"])),
              _e(_steps_detail(info["clusters"]))),
        _card("encode", _e(_seconds(fig["encode_s"])),
              "" if fig["encode_s"] is not None else "not recorded in the stream"),
        _card("decode", _e(_seconds(fig["decode_s"])),
              f"{1000 * fig['decode_s'] / o.n_frames:.2g} ms per frame"
              if fig["decode_s"] else ""),
    ]
    sections = info["sections"]
    total = info["bytes"]
    bar, legend = [], []
    for name, s in sorted(sections.items(), key=lambda kv: -kv[1]["bytes"]):
        colour = _SECTION_COLOURS.get(name, "#bbbbbb")
        share = 100.0 * s["bytes"] / total
        tip = f"{name}: {s['bytes']:,} bytes, {s['bpvf']:.4g} bpvf ({share:.1f} %)"
        bar.append(f'<div style="width:{share:.3f}%;background:{colour}" title="{_e(tip)}"></div>')
        legend.append(f'<span><i style="background:{colour}"></i>{_e(name)} '
                      f'{s["bpvf"]:.3g} bpvf ({share:.1f} %)</span>')
    return (
        '<section id="summary"><h2>Summary</h2>'
        f'<div class="cards">{"".join(cards)}</div>'
        f'<h2>Bit budget by section ({_num(info["bpvf"])} bpvf)</h2>'
        f'<div class="budget" id="budget">{"".join(bar)}</div>'
        f'<div class="budget-legend">{"".join(legend)}</div></section>'
    )


def params_html(d: ReportData) -> str:
    """The stream's parameters: header, decoder flags, and a row per cluster."""
    info = d.info
    coef_bits = d.bits["coefficients"]
    rows = []
    for j, c in enumerate(info["clusters"]):
        frames = np.flatnonzero(d.labels == j)
        key = "average" if c["key_frame"] < 0 else str(c["key_frame"])
        steps = _num(c["step_min"]) if c["step_min"] == c["step_max"] else (
            f"{_num(c['step_min'])} – {_num(c['step_max'])}")
        cb = coef_bits[frames].sum() / 8
        basis = c["bases"] if c.get("bases") is not None else "—"
        if c.get("rank"):
            basis = f"{basis} (rank {c['rank']}, {c.get('tool', '')})"
        rows.append(f"<tr><td>{j}</td><td>{c['frames']}</td><td>{key}</td><td>{basis}</td>"
                    f"<td>{c['bands']}</td><td>{steps}</td><td>{cb:,.0f}</td></tr>")
    flags = ", ".join(info["decoder"]) or "none"
    return (
        '<section id="params"><h2>Stream parameters</h2><dl class="kv">'
        f'<dt>format version</dt><dd>{_e(info["version"])}</dd>'
        f'<dt>clusters</dt><dd>{len(info["clusters"])}</dd>'
        f'<dt>bases per cluster</dt><dd>{", ".join(str(c["bases"]) for c in info["clusters"])}'
        '</dd>'
        f'<dt>key-frames</dt><dd>{_e(info["keyframe"])}</dd>'
        f'<dt>decoder</dt><dd>{_e(flags)}</dd></dl>'
        '<table><thead><tr><th>cluster</th><th>frames</th><th>key frame</th><th>bases</th>'
        '<th>bands</th><th>coefficient step</th><th>coefficient bytes</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></section>'
    )


_CHART_NOTES = {
    "errors": "Per frame: KG against the frame's own spread about its centroid; LR, the "
              "frame's ARAP energy (their mean is the sequence's LR); STED from the frame's "
              "edges and the temporal edges arriving at it. Dashed: the mean over frames; "
              "dotted: the key-frames. Click a chart to go to a frame.",
    "bits": "An attribution (the stream codes frames together): each cluster's coefficient "
            "bytes shared evenly by its coded frames, the key-frame bytes by the key-frames, "
            "motion and the rest (parameters, connectivity, clusters, metadata, container) "
            "evenly by all frames.",
    "clusters": "One row per pose cluster; a star marks the frame its key-frame reproduces.",
    "rd": "Hollow markers: every point of each codec in the rd.csv; lines: each codec's "
          "Pareto front; the star: this stream.",
}


def chart_html(c: plots.Chart) -> str:
    """One chart with its title and note; charts over frames carry their axis mapping."""
    attrs = ""
    cls = "sm-plot static"
    if c.x0 is not None:
        cls = "sm-plot"
        attrs = (f' data-f0="{c.f0}" data-f1="{c.f1}" data-x0="{c.x0:.6f}" '
                 f'data-x1="{c.x1:.6f}" data-top="{c.top:.6f}" data-bottom="{c.bottom:.6f}"')
    note = _CHART_NOTES.get(c.name, "")
    return (f'<h3>{_e(c.title)}</h3><div class="{cls}" id="chart-{c.name}"{attrs}>{c.svg}'
            f'</div><p class="note">{_e(note)}</p>')


def rd_selection(rows: list[dict], d: ReportData, sequence: str | None) -> tuple[str, list]:
    """Return ``(sequence, rows)``: the ``rd.csv`` rows to compare this stream with.

    ``sequence`` names one; by default the one sequence whose frame and vertex counts
    are this animation's (the original's name breaks a tie).

    Raises
    ------
    UsageError
        When no sequence (or several, with no way to choose) fits.
    """
    good = [r for r in rows if not r.get("error")]
    names = list(dict.fromkeys(r["sequence"] for r in good))
    if sequence is not None:
        if sequence not in names:
            raise UsageError(f"--rd: no sequence {sequence!r} in the CSV (it has: "
                             f"{', '.join(names) or 'none'})")
        return sequence, [r for r in good if r["sequence"] == sequence]
    o = d.original
    fits = [n for n in names if any(r["sequence"] == n and r.get("frames") == o.n_frames
                                    and r.get("vertices") == o.n_vertices for r in good)]
    if len(fits) > 1 and o.name in fits:
        fits = [o.name]
    if len(fits) != 1:
        what = "no sequence" if not fits else f"several sequences ({', '.join(fits)})"
        raise UsageError(f"--rd: {what} of {o.n_frames} frames x {o.n_vertices} vertices in "
                         f"the CSV; name one with --rd-sequence")
    return fits[0], [r for r in good if r["sequence"] == fits[0]]


def _player_note(d: ReportData, plan: FramePlan, bits: int, step: float, budget: int,
                 decoder: PageDecoder | None, stream_bytes: int) -> str:
    diag = d.figures["diagonal"] or 1.0
    grid = (f"{bits} bits per coordinate (step {step:.3g}, {100 * step / diag:.2g} % of the "
            f"diagonal; the codec's RMS error is {_num(d.figures['rms_bbox'])} %)")
    n = d.original.n_frames
    if decoder is not None:
        q = (f"The decoded side is the stream itself ({_bytes(stream_bytes)}), decoded in this "
             f"page by libsmsh in WebAssembly ({_bytes(decoder.nbytes)}, inlined): every "
             "frame at full precision (float32). The original's positions are quantised to "
             f"{grid}. Error maps are computed at full precision, then stored as 256 levels.")
        if plan.stride == 1:
            s = f" All {n:,} frames are shown (size budget {budget / MB:g} MB)."
        else:
            s = (f" The original and the error maps are subsampled to stay under the size "
                 f"budget of {budget / MB:g} MB: every {ordinal(plan.stride)} frame, "
                 f"{plan.frames.size:,} of {n:,} (the decoded side and the charts have all "
                 "of them; the original shows its nearest earlier frame); a larger --budget "
                 "shows more.")
        return _e(q + s)
    q = (f"Positions are quantised to {grid} on one cube grid for both animations. Error "
         "maps are computed at full precision, then stored as 256 levels.")
    if plan.stride == 1:
        s = f" All {n:,} frames are shown (size budget {budget / MB:g} MB)."
    else:
        s = (f" Frames are subsampled to stay under the size budget of {budget / MB:g} MB: "
             f"every {ordinal(plan.stride)} frame, {plan.frames.size:,} of {n:,} (the charts have "
             "all of them); a larger --budget shows more.")
    return _e(q + s)


def _embedded_note(why: str) -> str:
    return ('<p class="note warn" id="decoder-note">The decoded side shows positions decoded '
            "by Python and quantised, not the stream decoded in the page: "
            f"{_e(why)}.</p>")


def render(d: ReportData, *, budget_bytes: int = 30 * MB, bits: int = 16,
           title: str | None = None, sources: dict | None = None,
           rd_rows: list[dict] | None = None, rd_sequence: str | None = None,
           up: str | None = None, stream: bytes | None = None,
           decoder: PageDecoder | None = None, why_embedded: str = "") -> RenderedReport:
    """Return the page of ``d`` as one HTML string within ``budget_bytes`` (UTF-8).

    Parameters
    ----------
    d : ReportData
    budget_bytes : int
        Largest size of the file; the player's frames are subsampled to fit.
    bits : int
        Position quantisation of the player, 8 to 16.
    title : str, optional
        Default: the clip's name.
    sources : dict, optional
        ``{"original": ..., "stream": ...}``: where the inputs came from, shown on the page.
    rd_rows, rd_sequence
        ``rd.csv`` rows of a ``bench rd`` sweep and the sequence to compare with
        (see :func:`rd_selection`).
    up : "y", "z" or None
        The player's initial up axis; None: guessed from the data
        (:func:`spectramesh.htmlreport.view.guess_up`).
    stream, decoder : bytes, PageDecoder, optional
        The stream and the WebAssembly decoder: with both, the page holds them and decodes
        the decoded side itself (every frame); else it embeds the decoded positions.
    why_embedded : str
        Why there is no decoder, for the page's note when the positions are embedded.
    """
    if up not in ("y", "z", None):
        raise UsageError(f"up must be 'y' or 'z', got {up!r}")
    guess = None
    if up is None:
        guess = guess_up(d.original.vertices, d.original.faces)
        up = guess.axis
    in_page = stream is not None and decoder is not None
    if not in_page and not why_embedded:
        why_embedded = "no stream or no decoder was given to the page"
    name = d.original.name or d.info.get("name") or "animation"
    title = title or f"spectramesh report: {name}"
    sources = sources or {}
    charts = [plots.error_chart(d), plots.bits_chart(d), plots.cluster_chart(d)]
    if rd_rows is not None:
        seq, rows = rd_selection(rd_rows, d, rd_sequence)
        point = {"bpvf": d.info["bpvf"], "kg": d.figures["kg"], "lr": d.figures["lr"],
                 "sted": d.figures["sted"]}
        charts.append(plots.rd_chart(rows, seq, point))
    sub = " · ".join(f"{k}: <code>{_e(v)}</code>" for k, v in sources.items())
    fixed = {
        "VERSION": _e(__version__),
        "TITLE": _e(title),
        "SUBTITLE": sub,
        "CSS": _asset("report.css"),
        "SUMMARY": summary_html(d),
        "CHARTS": '<section id="charts"><h2>Charts</h2>'
                  + "".join(chart_html(c) for c in charts) + "</section>",
        "PARAMS": params_html(d),
        "FOOTER": (f"Made by spectramesh {_e(__version__)} (<code>spectramesh report</code>). "
                   "One self-contained file: it needs no network and no server."),
        "JS": _asset("player.js").replace("</script", "<\\/script"),
        "STREAM": base64.b64encode(stream).decode("ascii") if in_page else "",
        "WASM": base64.b64encode(decoder.wasm).decode("ascii") if in_page else "",
        "GLUE": (base64.b64encode(decoder.script.encode("utf-8")).decode("ascii")
                 if in_page else ""),
        "DECODER_NOTE": "" if in_page else _embedded_note(why_embedded),
    }
    o = d.original
    room = budget_bytes
    for _ in range(4):  # the size estimate is close; re-plan if the result overshoots
        shell = _fill(fixed, data="", note="")
        rest = room - len(shell.encode("utf-8")) - 600  # 600: the note and JSON keys
        per_frame_json = _JSON_PER_FRAME * o.n_frames + (8 * o.n_frames if in_page else 0)
        plan = plan_frames(o.n_frames, o.n_vertices, o.n_faces, rest - per_frame_json,
                           meshes=1 if in_page else 2)
        payload = player_payload(d, plan, bits=bits, in_page=in_page)
        payload["up"] = up
        payload["up_reason"] = guess.reason if guess else f"+{up.upper()} as asked"
        data = json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
        note = _player_note(d, plan, bits, payload["step"], budget_bytes, decoder if in_page
                            else None, len(stream) if in_page else 0)
        if guess is not None:
            note += _e(f" Up: {guess.reason}; the selector changes it.")
        page = _fill(fixed, data=data, note=note)
        size = len(page.encode("utf-8"))
        if size <= budget_bytes or plan.stride >= o.n_frames:
            break
        room -= size - budget_bytes + plan.bytes_per_frame
    if size > budget_bytes:
        raise BudgetError(f"the report needs {size / MB:.2f} MB with a single frame in the "
                          f"player, over the budget of {budget_bytes / MB:g} MB")
    return RenderedReport(page, plan, d, in_page, up, guess)


def _fill(fixed: dict, *, data: str, note: str) -> str:
    page = _asset("report.html")
    values = dict(fixed, DATA=data, PLAYER_NOTE=note)
    out = []
    # One pass over the markers: inlined text that happens to contain "@@" is left alone.
    parts = page.split("@@")
    for i, part in enumerate(parts):
        out.append(values[part] if i % 2 else part)
    return "".join(out)
