"""``make bench``: codec figures on the real sequences, written to docs/benchmarks.md.

Each run is a fresh subprocess so that its peak memory (``ru_maxrss``) is its own. Every
number in the generated page comes from this script; nothing is typed in by hand.
Sequences missing from ``../shared/data`` are reported as skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from spectramesh.codec.parallel import child_env

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SPECTRAMESH_DATA", ROOT.parent / "shared" / "data"))
OUT = ROOT / "docs" / "benchmarks.md"

#: (sequence, file, encode parameters, note): the paper's settings where it gives them
#: (Tables 2 and 3) or format 1.0's defaults (the fixed predictive coder: "before"), and
#: the encoder's own choice without any option (rate control at its default KG: "after").
CODEC_RUNS = [
    ("horse_gallop", "horse_gallop/horse_gallop.npz", {"clusters": 2, "bases": 800},
     "paper Table 2/3: 2 clusters, 800 bases (format 1.0 coder)"),
    ("horse_gallop", "horse_gallop/horse_gallop.npz", {}, "no option: rate control"),
    ("samba", "samba/samba.npz", {"clusters": 6, "bases": 600},
     "paper Table 2/3: 6 clusters, 600 bases (format 1.0 coder)"),
    ("samba", "samba/samba.npz", {}, "no option: rate control"),
    ("jump", "jump/jump.npz", {"clusters": 7, "bases": 1000},
     "format 1.0 defaults (7 clusters, 1000 bases)"),
    ("jump", "jump/jump.npz", {}, "no option: rate control"),
    ("chicken_crossing", "chicken_crossing/chicken_crossing.npz",
     {"clusters": 10, "bases": 1000}, "format 1.0 defaults (10 clusters, 1000 bases)"),
    ("chicken_crossing", "chicken_crossing/chicken_crossing.npz", {},
     "no option: rate control"),
    ("cesium_man_welded", "cesium_man/cesium_man_welded.npz", {"clusters": 2, "bases": 779},
     "format 1.0 defaults (2 clusters, 779 bases)"),
    ("cesium_man_welded", "cesium_man/cesium_man_welded.npz", {}, "no option: rate control"),
]

_CHILD = r"""
import json, resource, sys, time
from spectramesh.codec.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark (kill -9 included)
import numpy as np
from spectramesh import codec, io, metrics
from spectramesh.cli import evaluate
path, params = sys.argv[1], json.loads(sys.argv[2])
anim = io.read(path)
t0 = time.perf_counter(); stats = {}
data = codec.encode(anim, stats=stats, **params)
t_enc = time.perf_counter() - t0
t0 = time.perf_counter()
dec = codec.decode(data)
t_dec = time.perf_counter() - t0
res = evaluate(anim, dec, stream_bytes=len(data))
info = codec.stream_info(data)
plan = stats["plan"]
res.update(encode_s=t_enc, decode_s=t_dec, clusters=stats["clusters"], plan=plan,
           bases=max(stats["bases"]) if stats.get("bases") else None,
           rank=plan.get("rank"), tool=plan["tool"],
           bpvf_without_connectivity=info["bpvf_without_connectivity"],
           sections={k: v["bpvf"] for k, v in info["sections"].items()},
           faces_exact=bool(np.array_equal(dec.faces, anim.faces)),
           peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
print("RESULT " + json.dumps(res))
"""


def machine() -> str:
    """One line naming the machine and the numerical packages (from bench.rd)."""
    from spectramesh.bench.rd import machine_info

    m = machine_info()
    v = m.get("versions", {})
    return (f"{m.get('cpu')}, {m.get('cores')} cores, {m.get('memory_gib', float('nan')):.0f} GiB; "
            f"Python {v.get('python')}, numpy {v.get('numpy')}, scipy {v.get('scipy')}")


def run_codec(path: Path, params: dict) -> dict:
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(path), json.dumps(params)],
                          capture_output=True, text=True, timeout=3600, env=child_env())
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"benchmark of {path} failed:\n{proc.stderr[-2000:]}")


def _setting(r: dict) -> str:
    tool = r.get("tool", "predictive")
    if tool == "vertex_pca":
        return f"vertex PCA: rank {r.get('rank')}"
    if tool == "spectral_pca":
        return f"spectral PCA: {r['clusters']} × {r['bases']}, rank {r.get('rank')}"
    return f"predictive: {r['clusters']} × {r['bases']}"


def codec_table(results: list[tuple[str, str, dict | None]]) -> list[str]:
    sec = ["KEYFRAMES", "CONNECTIVITY", "COEFFICIENTS", "MOTION"]
    lines = [
        "| sequence | frames × V | tool: J × K, rank | bpvf (all) | bpvf w/o conn. | " +
        " | ".join(s.lower() for s in sec) + " | other | KG % | LR | LR_rel % | STED | "
        "encode s | decode s | ms/frame | peak MB |",
        "|---" * (14 + len(sec) - 1) + "|",
    ]
    for name, _note, r in results:
        if r is None:
            lines.append(f"| {name} | skipped: data absent |" + " |" * (13 + len(sec) - 1))
            continue
        parts = r["sections"]
        other = sum(v for k, v in parts.items() if k not in sec)
        lines.append(
            f"| {name} | {r['frames']} × {r['vertices']} | {_setting(r)} | "
            f"{r['bpvf']:.3f} | {r['bpvf_without_connectivity']:.3f} | "
            + " | ".join(f"{parts.get(s, 0.0):.3f}" for s in sec)
            + f" | {other:.3f} | {r['kg']:.3f} | {r['lr']:.4g} | {r['lr_rel']:.3f} | "
            f"{r['sted']:.4f} | {r['encode_s']:.1f} | {r['decode_s']:.1f} | "
            f"{1000 * r['decode_s'] / r['frames']:.1f} | {r['peak_mb']:.0f} |"
        )
    lines.append("")
    for name, note, r in results:
        lines.append(f"- **{name}**: {note}." + (
            "" if r is None or r["faces_exact"] else " FACES DIFFER (bug)."))
    return lines


#: (sequence, file, K values) of the eigen-solver comparison, on frame 0.
EIGEN_RUNS = [
    ("samba", "samba/samba.npz", (200, 600, 1000)),
    ("horse_gallop", "horse_gallop/horse_gallop.npz", (200, 600)),
    ("jump", "jump/jump.npz", (200, 600)),
]

#: Sequences of the rate-distortion comparison (cesium_man welded: the closed surface;
#: the authored file codes 935 seam duplicates twice).
RD_RUNS = ["horse_gallop/horse_gallop.npz", "samba/samba.npz", "jump/jump.npz",
           "chicken_crossing/chicken_crossing.npz", "cesium_man/cesium_man_welded.npz"]

#: The tool ablation (issue 9): each target coded with one tool only, with the encoder's
#: choice, and with that choice but the key-frames at format 1.0's fixed 11 bits.
TOOL_TARGETS = (1.0, 0.5)
TOOL_VARIANTS = [
    ("vertex PCA", {"tool": "vertex"}),
    ("spectral PCA", {"tool": "spectral"}),
    ("auto", {}),
    ("spectral PCA, 11-bit key-frames", {"tool": "spectral", "keyframe_bits": 11}),
]

_TOOL_CHILD = r"""
import json, resource, sys, time, warnings
from spectramesh.codec.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark (kill -9 included)
from spectramesh import codec, io, metrics
path, params = sys.argv[1], json.loads(sys.argv[2])
anim = io.read(path)
t0 = time.perf_counter(); stats = {}
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    data = codec.encode(anim, stats=stats, **params)
t_enc = time.perf_counter() - t0
t0 = time.perf_counter()
dec = codec.decode(data)
t_dec = time.perf_counter() - t0
info = codec.stream_info(data)
print("RESULT " + json.dumps({
    "bytes": len(data), "bpvf": info["bpvf"], "kg": metrics.kg_error(anim.vertices, dec.vertices),
    "plan": stats["plan"], "target_met": stats.get("target_met", True),
    "sections": {k: v["bpvf"] for k, v in info["sections"].items()},
    "encode_s": t_enc, "decode_s": t_dec, "frames": anim.n_frames,
    "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def run_tool(path: Path, params: dict) -> dict:
    proc = subprocess.run([sys.executable, "-c", _TOOL_CHILD, str(path), json.dumps(params)],
                          capture_output=True, text=True, timeout=3600, env=child_env())
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}


def tools_table(rows: list[dict]) -> list[str]:
    """bpvf (and KG reached) of each variant per sequence and target, and what the
    encoder's choice saves against each single tool."""
    names = [n for n, _ in TOOL_VARIANTS]
    out = ["| sequence | KG target % | " + " | ".join(names) + " | chosen |",
           "|---|---|" + "---|" * (len(names) + 1)]
    for seq in dict.fromkeys(r["sequence"] for r in rows):
        for t in TOOL_TARGETS:
            cells, chosen = [], ""
            for n in names:
                r = next((x for x in rows if x["sequence"] == seq and x["target"] == t
                          and x["variant"] == n), None)
                if r is None or "error" in r:
                    cells.append("—" if r is None else "failed")
                    continue
                miss = "" if r.get("target_met", True) else " (missed)"
                cells.append(f"{r['bpvf']:.3f} ({r['kg']:.3f}){miss}")
                if n == "auto":
                    pl = r["plan"]
                    chosen = pl["tool"] + (f", {pl['clusters']} × {pl.get('bases')}"
                                           if pl["tool"] != "vertex_pca" else "") + \
                        f", rank {pl.get('rank')}"
            out.append(f"| {seq} | {t:g} | " + " | ".join(cells) + f" | {chosen} |")
    return out


RESULTS = ROOT / "docs" / "bench"

_EIGEN_CHILD = r"""
import json, sys
from spectramesh.codec.parallel import die_with_parent
die_with_parent()
import numpy as np
from spectramesh.spectral.bench import compare
d = np.load(sys.argv[1])
V = d["vertices"][0].astype(np.float64)
F = d["faces"].astype(np.int64)
print("RESULT " + json.dumps(compare(V, F, int(sys.argv[2]))))
"""


def run_eigen(path: Path, k: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", _EIGEN_CHILD, str(path), str(k)],
                          capture_output=True, text=True, timeout=3600, env=child_env())
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"eigen benchmark of {path} failed:\n{proc.stderr[-2000:]}")


def eigen_table(rows: list[dict]) -> list[str]:
    lines = ["| sequence | V | K asked | K basis | basis s | reference eigsh s | speed-up | "
             "max principal angle (rad, dim) | basis peak MB | eigsh peak MB |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ang = r.get("max_angle")
        lines.append(
            f"| {r['sequence']} | {r['n']} | {r['k']} | {r['k_basis']} | {r['fast_s']:.2f} | "
            f"{r['reference_s']:.2f} | {r['ratio']:.1f}× | "
            + (f"{ang:.1e} ({r.get('angle_dim')})" if ang is not None else "—")
            + f" | {_mb(r.get('fast_peak_mb'))} | {_mb(r.get('reference_peak_mb'))} |")
    return lines


def _mb(v) -> str:
    return "—" if v is None else f"{v:.0f}"


def speed_targets(eigen: list[dict], codec: list) -> list[str]:
    """Issue-4 targets, computed from the stored runs."""
    ref = {(r["sequence"], r["k"]): r for r in eigen}
    out = []
    s600 = ref.get(("samba", 600))
    samba = next((r for n, _, r in codec if n == "samba" and r
                  and r.get("tool", "predictive") == "predictive"), None)
    if s600:
        out.append(f"- K = 600 basis of samba frame 0: {s600['fast_s']:.2f} s against "
                   f"{s600['reference_s']:.2f} s for the reference: **{s600['ratio']:.1f}×** "
                   "(target ≥ 10×).")
    if s600 and samba:
        out.append(f"- Decoding all of samba ({samba['frames']} frames, {samba['clusters']} "
                   f"clusters, {samba['bases']} bases): {samba['decode_s']:.1f} s = "
                   f"{1000 * samba['decode_s'] / samba['frames']:.0f} ms/frame, against one "
                   f"reference eigsh call of {s600['reference_s']:.1f} s (targets: below that, "
                   "and under 50 ms/frame).")
        out.append(f"- Encoding samba: {samba['encode_s']:.1f} s = "
                   f"{samba['encode_s'] / s600['reference_s']:.2f} reference eigsh calls "
                   "(target: under 3).")
    return out


def _store(name: str, obj) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    tmp = RESULTS / f".{name}.tmp"
    tmp.write_text(json.dumps(obj, indent=1))
    tmp.replace(RESULTS / name)


def _load(name: str, default):
    p = RESULTS / name
    return json.loads(p.read_text()) if p.exists() else default


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sections", nargs="*", default=["eigen", "codec", "tools", "rd"],
                    choices=["eigen", "codec", "tools", "rd", "none"],
                    help="sections to run now; the page is rendered from the stored "
                         "results of every section (docs/bench/)")
    ap.add_argument("--only", nargs="*", help="sequence names to run (codec section)")
    ap.add_argument("--quick", action="store_true", help="rd: a few points per codec")
    ap.add_argument("--rd-codecs", nargs="*",
                    help="rd: re-measure only these codecs, keeping the stored rows of the "
                         "others (e.g. spectramesh_auto after a change of the encoder)")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args(argv)
    from spectramesh import __version__

    run = set(args.sections)
    if "eigen" in run:
        rows = []
        for name, rel, ks in EIGEN_RUNS:
            path = DATA / rel
            if not path.exists():
                print(f"eigen {name}: skipped ({path} absent)", file=sys.stderr)
                continue
            for k in ks:
                r = run_eigen(path, k)
                r["sequence"] = name
                print(f"eigen {name} K={k}: {r['fast_s']:.2f} s vs {r['reference_s']:.2f} s "
                      f"({r['ratio']:.1f}x)", file=sys.stderr)
                rows.append(r)
        _store("eigen.json", {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                              "machine": machine(), "version": __version__, "rows": rows})
    if "codec" in run:
        results = []
        for name, rel, params, note in CODEC_RUNS:
            if args.only and name not in args.only:
                continue
            path = DATA / rel
            if not path.exists():
                print(f"{name}: skipped ({path} absent)", file=sys.stderr)
                results.append((name, note, None))
                continue
            t0 = time.perf_counter()
            r = run_codec(path, params)
            print(f"{name}: {r['bpvf']:.3f} bpvf, KG {r['kg']:.3f} % "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
            results.append((name, note, r))
        _store("codec.json", {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                              "machine": machine(), "version": __version__,
                              "rows": results})
    if "tools" in run:
        rows = []
        for rel in RD_RUNS:
            path = DATA / rel
            if not path.exists():
                continue
            seq = Path(rel).stem
            for t in TOOL_TARGETS:
                for name, params in TOOL_VARIANTS:
                    r = run_tool(path, {"target_kg": t, **params})
                    r.update(sequence=seq, target=t, variant=name)
                    print(f"tools {seq} {t} {name}: {r.get('bpvf', float('nan')):.3f} bpvf",
                          file=sys.stderr)
                    rows.append(r)
        _store("tools.json", {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                              "machine": machine(), "version": __version__, "rows": rows})
    if "rd" in run:
        from spectramesh.bench.rd import run_rd

        inputs = [DATA / s for s in RD_RUNS if (DATA / s).exists()]
        if inputs:
            run_rd(inputs, RESULTS / "rd", quick=args.quick, codecs=args.rd_codecs or None,
                   update=bool(args.rd_codecs))
        else:
            print("rd: skipped (no sequence present)", file=sys.stderr)

    eigen = _load("eigen.json", {"rows": []})
    codec = _load("codec.json", {"rows": []})
    tools = _load("tools.json", {"rows": []})
    text = [
        "# Benchmarks",
        "",
        "Generated by `make bench` (`benchmarks/run.py`); every figure below comes from "
        "its stored runs in `docs/bench/` (re-render without re-running: "
        "`benchmarks/run.py --sections none`). None is typed in.",
        "",
    ]
    if codec["rows"]:
        text += [
            "## Codec on the real sequences",
            "",
            f"Run {codec['when']}, spectramesh {codec['version']}, on {codec['machine']}.",
            "",
            "bpvf counts the whole `.smsh` file (header, connectivity, key-frames, motion, "
            "clusters, coefficients); *w/o conn.* leaves the connectivity out, as the paper "
            "does. The section columns are bpvf. KG is the Karni–Gotsman error (per-frame "
            "centroid), LR the paper's local-rigidity error with 1-ring neighbourhoods, "
            "LR_rel the same energy relative to the original's, STED the spatio-temporal "
            "edge difference. Times are wall clock of one process using both cores (encode, "
            "then decode); peak memory is the process's maximum resident set.",
            "",
            *codec_table([tuple(r) for r in codec["rows"]]),
            "",
        ]
    if eigen["rows"]:
        text += [
            "## Eigen-solver: the canonical basis against the reference",
            "",
            f"Run {eigen['when']}, spectramesh {eigen['version']}, on {eigen['machine']}.",
            "",
            "Frame 0 of each sequence, one BLAS thread, both in the same process: the "
            "canonical basis (`SpectralBasis`, default method: Laplacian, solve and "
            "canonicalisation) against `scipy.sparse.linalg.eigsh` in shift-invert mode with "
            "a sparse factorisation. The angle is the largest principal angle between the "
            "two spans (M inner product) up to the last eigenvalue gap below K.",
            "",
            *eigen_table(eigen["rows"]),
            "",
            "Speed targets (issue 4), from these runs:",
            "",
            *speed_targets(eigen["rows"], [tuple(r) for r in codec["rows"]]),
            "",
        ]
    if tools["rows"]:
        text += [
            "## Coding tools: what each saves",
            "",
            f"Run {tools['when']}, spectramesh {tools['version']}, on {tools['machine']}.",
            "",
            "Each cell: bpvf of the whole file (KG % reached) for a KG target, with rate "
            "control restricted to one tool (`tool=`), free to choose (`auto`), or choosing "
            "the spectral tool's settings but with format 1.0's fixed 11-bit key-frames "
            "instead of the precision it picks. The last column is what `auto` chose.",
            "",
            *tools_table(tools["rows"]),
            "",
        ]
    if (RESULTS / "rd" / "rd.csv").exists():
        from spectramesh.bench.report import markdown_section

        text += [
            "## Rate–distortion against the codecs users would pick instead",
            "",
            markdown_section(RESULTS / "rd", link_base=args.output.parent),
            "",
        ]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_suffix(".md.tmp")
    tmp.write_text("\n".join(text))
    tmp.replace(args.output)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
