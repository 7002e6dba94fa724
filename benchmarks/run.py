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

from bench_native import native_section, run_native  # the native section (issue 21)
from bench_web import run_web, stamp, web_section  # the web section (issue 22)
from bench_web_page import run_web_page, web_page_section  # three.js (issue 22)

from spectramesh.runtime.parallel import child_env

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
from spectramesh.runtime.parallel import die_with_parent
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
           bases=(max(stats["bases"]) if isinstance(stats.get("bases"), list)
                  else stats.get("bases")) or None,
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


def run_child(code: str, *args, what: str = "benchmark", timeout: float = 3600) -> dict:
    """Run ``code`` in a fresh interpreter (its own peak memory) and return the JSON of
    its ``RESULT`` line; raise with the end of its stderr when there is none."""
    proc = subprocess.run([sys.executable, "-c", code, *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=child_env())
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{what} of {args[0]} failed:\n{proc.stderr[-2000:]}")


def run_codec(path: Path, params: dict) -> dict:
    return run_child(_CHILD, path, json.dumps(params))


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
TOOL_TARGETS = (1.0,)
TOOL_VARIANTS = [
    ("vertex PCA", {"tool": "vertex"}),
    ("spectral PCA", {"tool": "spectral"}),
    ("auto", {}),
    ("spectral PCA, 11-bit key-frames", {"tool": "spectral", "keyframe_bits": 11}),
]

_TOOL_CHILD = r"""
import json, resource, sys, time, warnings
from spectramesh.runtime.parallel import die_with_parent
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
    try:
        return run_child(_TOOL_CHILD, path, json.dumps(params), what="tool run")
    except RuntimeError as exc:  # a failed variant is a row, not the end of the section
        return {"error": str(exc).strip().splitlines()[-1]}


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
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()
import numpy as np
from spectramesh.spectral.bench import compare
d = np.load(sys.argv[1])
V = d["vertices"][0].astype(np.float64)
F = d["faces"].astype(np.int64)
print("RESULT " + json.dumps(compare(V, F, int(sys.argv[2]))))
"""


def run_eigen(path: Path, k: int) -> dict:
    return run_child(_EIGEN_CHILD, path, k, what="eigen benchmark")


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


#: (label, source, refine levels, encode parameters, note) of the big-mesh section.
BIG_RUNS = [
    ("horse ×2, auto", "horse_gallop/horse_gallop.npz", 2, {"target_kg": 1.0},
     "issue 10 target: refine(horse_gallop, 2, 1.0), KG ≤ 1 %; the ghost is chosen by "
     "itself"),
    ("horse ×2, full resolution (vertex tool)", "horse_gallop/horse_gallop.npz", 2,
     {"target_kg": 1.0, "ghost": False, "tool": "vertex"},
     "refined twice, no ghost: rate control restricted to the vertex-domain trajectory PCA "
     "(no basis to compute), the tool it chose for the ghost"),
    ("horse ×1, ghost", "horse_gallop/horse_gallop.npz", 1, {"target_kg": 1.0, "ghost": True},
     "refined once, ghost of 10000 vertices"),
    ("horse ×1, full resolution", "horse_gallop/horse_gallop.npz", 1,
     {"target_kg": 1.0, "ghost": False},
     "refined once, the codec on the full mesh (the canonical slicing solver)"),
]

_BIG_MAKE = r"""
import sys, time
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark
import numpy as np
from spectramesh import io
from spectramesh.samples.datasets import refine
a = io.read(sys.argv[1])
t0 = time.perf_counter()
b = refine(a, int(sys.argv[2]), 1.0)
np.savez(sys.argv[3], vertices=b.vertices, faces=b.faces)
print("RESULT " + __import__("json").dumps({"refine_s": time.perf_counter() - t0,
      "frames": b.n_frames, "vertices": b.n_vertices}))
"""

_BIG_ENCODE = r"""
import json, resource, sys, time
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark
from spectramesh import codec, io
anim = io.read(sys.argv[1])
params = json.loads(sys.argv[3])
def cpu():
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
t0, c0 = time.perf_counter(), cpu(); stats = {}
data = codec.encode(anim, stats=stats, **params)
t_enc, c_enc = time.perf_counter() - t0, cpu() - c0
peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024.0
open(sys.argv[2], "wb").write(data)
from spectramesh.cli.codec import plan_text
gh = stats.get("ghost")
print("RESULT " + json.dumps({"encode_s": t_enc, "encode_cpu_s": c_enc,
      "encode_peak_mb": peak, "bytes": len(data),
      "plan": plan_text(stats), "ghost": gh, "target_met": stats.get("target_met")},
      default=str))
"""

_BIG_DECODE = r"""
import json, os, resource, sys, time
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark
from spectramesh import codec, io
from spectramesh.cli import evaluate
data = open(sys.argv[1], "rb").read()
def cpu():
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
t0, c0 = time.perf_counter(), cpu()
dec = codec.decode(data)
t_dec, c_dec = time.perf_counter() - t0, cpu() - c0
peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024.0
info = codec.stream_info(data)
anim = io.read(sys.argv[2])
res = evaluate(anim, dec, stream_bytes=len(data))
res.update(decode_s=t_dec, decode_cpu_s=c_dec, decode_peak_mb=peak,
           bpvf_without_connectivity=info["bpvf_without_connectivity"],
           sections={k: v["bpvf"] for k, v in info["sections"].items()},
           load=os.getloadavg()[0])
print("RESULT " + json.dumps(res))
"""


#: (label, file, clusters, bases) of the basis-route comparison: the codec's fixed
#: settings with the exact canonical basis against the two-level one.
BASIS_RUNS = [("samba", "samba/samba.npz", 6, 600)]

_BASIS_CHILD = r"""
import json, os, sys, time
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark
import numpy as np
from spectramesh import codec, io
from spectramesh.cli import evaluate
path, J, K, route = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
extra = 0
if route == "twolevel":
    # what a stream would be with the two-level basis on both sides (no format has it):
    # the per-cluster coders build the encoder's basis (basis_of) and the decoder's
    # (SpectralBasis, in ClusterState); the counts, shared with the forked workers, show
    # that both patches took effect
    import multiprocessing as mp
    from spectramesh.codec import coders
    from spectramesh.spectral.twolevel import TwoLevelBasis
    calls = {"encode": mp.Value("i", 0), "decode": mp.Value("i", 0)}
    def counted(side, make):
        def basis(*a, **k):
            with calls[side].get_lock():
                calls[side].value += 1
            return make(*a, **k)
        return basis
    coders.basis_of = counted("encode", lambda K_, F_, k, mass: TwoLevelBasis(K_, F_, k, mass=mass))
    coders.SpectralBasis = counted("decode", lambda K_, F_, k, mass="voronoi": TwoLevelBasis(
        K_, F_, k, mass=mass))
anim = io.read(path)
t0 = time.perf_counter(); stats = {}
data = codec.encode(anim, clusters=J, bases=K, stats=stats)
t_enc = time.perf_counter() - t0
if route == "twolevel":
    assert calls["encode"].value > 0, "the encoder did not use the two-level basis"
load = os.getloadavg()[0]
def cpu():
    import resource
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
t0, c0 = time.perf_counter(), cpu()
dec = codec.decode(data)
t_dec, c_dec = time.perf_counter() - t0, cpu() - c0
if route == "twolevel":
    assert calls["decode"].value > 0, "the decoder did not use the two-level basis"
    # the bits a stream would need to send the ghosts (gaps and ghost connectivity)
    from spectramesh.coding import entropy
    from spectramesh.coding.connectivity import encode_connectivity
    from spectramesh.geometry.simplify import qem_decimation
    from spectramesh.codec.decoder import Decoder
    for Kf in Decoder(data).keys:
        d = qem_decimation(Kf, anim.faces, int(0.6 * anim.n_vertices))
        gaps = np.diff(np.concatenate([[-1], d.kept])) - 1
        extra += len(entropy.encode_ints(gaps)) + len(encode_connectivity(d.faces, d.n_ghost))
res = evaluate(anim, dec, stream_bytes=len(data))
res.update(route=route, encode_s=t_enc, decode_s=t_dec, decode_cpu_s=c_dec,
           ghost_record_bytes=extra,
           load=0.5 * (load + os.getloadavg()[0]))
print("RESULT " + json.dumps(res))
"""


def run_basis_routes() -> list[dict]:
    rows = []
    for name, rel, J, K in BASIS_RUNS:
        src = DATA / rel
        if not src.exists():
            print(f"basis {name}: skipped ({src} absent)", file=sys.stderr)
            continue
        for route in ("exact", "twolevel"):
            r = _child(_BASIS_CHILD, src, J, K, route)
            r.update(sequence=name, clusters=J, bases=K)
            print(f"basis {name} {route}: {r['bpvf']:.4f} bpvf, KG {r['kg']:.4f} %, decode "
                  f"{r['decode_s']:.1f} s", file=sys.stderr)
            rows.append(r)
    return rows


def basis_table(rows: list[dict]) -> list[str]:
    lines = ["| sequence | J × K | basis | bpvf | KG % | LR | encode s | decode s | ms/frame | "
             "decode CPU s | +ghost record bpvf | load |", "|---" * 12 + "|"]
    base = {r["sequence"]: r for r in rows if r["route"] == "exact"}
    for r in rows:
        extra = 8.0 * r["ghost_record_bytes"] / (r["frames"] * r["vertices"])
        rel = ""
        b = base.get(r["sequence"])
        if b is not None and r is not b:
            rel = (f" ({100 * (r['bpvf'] / b['bpvf'] - 1):+.1f} % bpvf, "
                   f"{100 * (r['kg'] / b['kg'] - 1):+.1f} % KG, "
                   f"{100 * (r['decode_cpu_s'] / b['decode_cpu_s'] - 1):+.0f} % decode "
                   "CPU time)")
        lines.append(
            f"| {r['sequence']} | {r['clusters']} × {r['bases']} | {r['route']}{rel} | "
            f"{r['bpvf']:.4f} | {r['kg']:.4f} | {r['lr']:.4g} | {r['encode_s']:.1f} | "
            f"{r['decode_s']:.1f} | {1000 * r['decode_s'] / r['frames']:.0f} | "
            f"{r['decode_cpu_s']:.1f} | {extra:.4f} | {r['load']:.1f} |")
    return lines


def _child(code: str, *args) -> dict:
    return run_child(code, *args, timeout=7200)


def run_big(only=None) -> list[dict]:
    """The big-mesh runs: each input made by refine() once, then encode and decode in
    their own processes (their own peak memory)."""
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory(prefix="smsh-big-") as tmp:
        made: dict = {}
        for label, rel, levels, params, note in BIG_RUNS:
            if only and label not in only:
                continue
            src = DATA / rel
            if not src.exists():
                print(f"big {label}: skipped ({src} absent)", file=sys.stderr)
                rows.append({"label": label, "note": note, "skipped": True})
                continue
            key = (rel, levels)
            if key not in made:
                path = Path(tmp) / f"in{len(made)}.npz"
                made[key] = (path, _child(_BIG_MAKE, src, levels, path))
            path, info = made[key]
            out = Path(tmp) / "s.smsh"
            load0 = os.getloadavg()[0]
            r = {"label": label, "note": note, "params": params, **info}
            r.update(_child(_BIG_ENCODE, path, out, json.dumps(params)))
            r.update(_child(_BIG_DECODE, out, path))
            r["load"] = 0.5 * (load0 + r["load"])
            print(f"big {label}: {r['bpvf']:.3f} bpvf, KG {r['kg']:.3f} %, encode "
                  f"{r['encode_s']:.0f} s, decode {r['decode_s']:.0f} s", file=sys.stderr)
            rows.append(r)
    return rows


def big_table(rows: list[dict]) -> list[str]:
    lines = ["| run | frames × V | plan | bpvf (all) | bpvf w/o conn. | KG % | LR | LR_rel % | "
             "encode s (CPU) | decode s (CPU) | ms/frame | encode peak MB | decode peak MB | "
             "load |", "|---" * 14 + "|"]
    for r in rows:
        if r.get("skipped"):
            lines.append(f"| {r['label']} | skipped: data absent |" + " |" * 12)
            continue
        lines.append(
            f"| {r['label']} | {r['frames']} × {r['vertices']} | {r['plan']} | "
            f"{r['bpvf']:.3f} | {r['bpvf_without_connectivity']:.3f} | {r['kg']:.3f} | "
            f"{r['lr']:.4g} | {r['lr_rel']:.3f} | {r['encode_s']:.0f} ({_cpu(r, 'encode')}) | "
            f"{r['decode_s']:.0f} ({_cpu(r, 'decode')}) | "
            f"{1000 * r['decode_s'] / r['frames']:.0f} | {r['encode_peak_mb']:.0f} | "
            f"{r['decode_peak_mb']:.0f} | {r['load']:.1f} |")
    lines.append("")
    for r in rows:
        lines.append(f"- **{r['label']}**: {r['note']}.")
    return lines


def _cpu(r: dict, what: str) -> str:
    v = r.get(f"{what}_cpu_s")
    return "—" if v is None else f"{v:.0f}"


def big_budget(rows: list[dict]) -> list[str]:
    """Where the bits of the ghost streams go (bpvf per part)."""
    out = []
    for r in rows:
        if r.get("skipped") or not r.get("ghost"):
            continue
        sec = r["sections"]
        inner = sum(v for k, v in sec.items() if k.startswith("inner "))
        g = r["ghost"]
        out.append(f"- {r['label']}: full connectivity {sec.get('CONNECTIVITY', 0):.3f}, "
                   f"detail key-frames {sec.get('DETAIL_KEYFRAMES', 0):.3f} "
                   f"({len(g['detail_keyframes'])} at {g['detail_bits']} bits), ghost record "
                   f"{sec.get('GHOST', 0):.3f}, inner stream {inner:.3f} bpvf; the "
                   f"transfer's own floor (exact ghost) KG {g['floor_kg']:.3f} %.")
    return out


def big_targets(rows: list[dict]) -> list[str]:
    r = next((x for x in rows if x["label"] == "horse ×2, auto" and not x.get("skipped")),
             None)
    if r is None:
        return []
    gib = 1024.0
    ok = (r["encode_s"] <= 300 and r["decode_s"] <= 120 and r["encode_peak_mb"] <= 6 * gib
          and r["decode_peak_mb"] <= 6 * gib and r["bpvf"] <= 1.0 and r["kg"] <= 1.0)
    return [f"- horse_gallop refined twice ({r['vertices']} vertices × {r['frames']} frames): "
            f"encode {r['encode_s']:.0f} s (≤ 300), decode {r['decode_s']:.0f} s (≤ 120), "
            f"peak {r['encode_peak_mb'] / gib:.2f} / {r['decode_peak_mb'] / gib:.2f} GiB "
            f"(≤ 6), {r['bpvf']:.3f} bpvf (≤ 1.0) at KG {r['kg']:.3f} % (≤ 1): "
            f"**{'met' if ok else 'missed'}** (load average {r['load']:.1f} on 2 cores)."]
#: The library of the Dask section: every clip of ../shared/data (fixed settings, so that
#: the throughput measures the distribution, not rate control's search), and the long
#: clip whose clusters are spread.
DASK_LIBRARY = ["fox/fox_walk.npz", "fox/fox_run.npz", "fox/fox_survey.npz",
                "fox/fox_survey_soup.npz", "cesium_man/cesium_man.npz",
                "cesium_man/cesium_man_welded.npz", "horse_gallop/horse_gallop.npz",
                "chicken_crossing/chicken_crossing.npz", "samba/samba.npz", "jump/jump.npz"]
DASK_SETTINGS = {"clusters": 2, "bases": 100}
DASK_LONG = ("samba/samba.npz", {"clusters": 6, "bases": 200})
DASK_WORKERS = (1, 2)


def run_dask() -> dict:
    """Clips per minute on LocalClusters of 1 and 2 worker processes, against the serial
    encoder in this process; the long clip's clusters spread over the same workers."""
    import tempfile

    import spectramesh
    from spectramesh import io
    from spectramesh.distributed import clips as distributed

    clips = [DATA / c for c in DASK_LIBRARY if (DATA / c).exists()]
    if not clips:
        return {}
    out: dict = {"clips": [c.name for c in clips], "settings": DASK_SETTINGS,
                 "cores": len(os.sched_getaffinity(0)), "load_before": os.getloadavg()}
    t0 = time.perf_counter()
    serial = {}
    for c in clips:
        serial[c.name] = spectramesh.encode(io.read(c), workers=1, **DASK_SETTINGS)
    out["serial_s"] = time.perf_counter() - t0
    long_path, long_settings = DATA / DASK_LONG[0], DASK_LONG[1]
    t0 = time.perf_counter()
    long_serial = spectramesh.encode(io.read(long_path), workers=1, **long_settings)
    out["long"] = {"clip": long_path.name, "settings": long_settings,
                   "serial_s": time.perf_counter() - t0}
    out["runs"] = []
    for n in DASK_WORKERS:
        with tempfile.TemporaryDirectory() as tmp, distributed.connect(f"local:{n}") as client:
            t0 = time.perf_counter()  # Dask's own cost of a task: 200 that do nothing
            client.gather(client.map(abs, range(200), pure=False))
            task_ms = (time.perf_counter() - t0) / 200 * 1000.0
            t0 = time.perf_counter()
            res = distributed.encode_many(clips, Path(tmp) / "lib", client=client, split=False,
                                          **DASK_SETTINGS)
            wall = time.perf_counter() - t0
            same = all(r.ok and Path(r.output).read_bytes() == serial[Path(r.input).name]
                       for r in res)
            t0 = time.perf_counter()
            lr, = distributed.encode_many([long_path], Path(tmp) / "long", client=client,
                                          split=True, **long_settings)
            long_wall = time.perf_counter() - t0
            long_same = lr.ok and Path(lr.output).read_bytes() == long_serial
            run = {"workers": n, "wall_s": wall, "task_ms": task_ms,
                   "clips_per_min": 60.0 * len(clips) / wall,
                   "identical": same, "clip_s": {Path(r.input).name: r.seconds for r in res},
                   "cpu_s": sum(r.detail["times"]["cpu_s"] for r in res if r.ok),
                   "long_wall_s": long_wall, "long_identical": long_same,
                   "long_encode_s": lr.detail["times"]["encode_s"],
                   "long_cluster_s": lr.detail["cluster_s"],
                   "long_cluster_workers": len(lr.cluster_workers)}
        print(f"dask {n} worker(s): {run['clips_per_min']:.1f} clips/min "
              f"({wall:.1f} s), identical {same}; long clip {long_wall:.1f} s",
              file=sys.stderr)
        out["runs"].append(run)
    out["load_after"] = os.getloadavg()
    return out


def _kw(settings: dict) -> str:
    return ", ".join(f"`{k}={v}`" for k, v in settings.items())


def dask_section(d: dict) -> list[str]:
    """The Dask section of the page, from a stored :func:`run_dask`."""
    runs = d["runs"]
    one = runs[0]
    lines = [
        "| workers | library wall s | clips / min | speed-up | CPU s | CPU per worker | "
        "bytes = serial | long clip wall s | speed-up | its clusters on | bytes = serial |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        f"| serial (no Dask) | {d['serial_s']:.1f} | "
        f"{60 * len(d['clips']) / d['serial_s']:.1f} | — | — | — | — | "
        f"{d['long']['serial_s']:.1f} | — | — | — |",
    ]
    for r in runs:
        share = r["cpu_s"] / (r["wall_s"] * r["workers"])
        lines.append(
            f"| {r['workers']} | {r['wall_s']:.1f} | {r['clips_per_min']:.1f} | "
            f"{one['wall_s'] / r['wall_s']:.2f}× | {r['cpu_s']:.1f} | {100 * share:.0f} % | "
            f"{'yes' if r['identical'] else 'NO'} | "
            f"{r['long_wall_s']:.1f} | {one['long_wall_s'] / r['long_wall_s']:.2f}× | "
            f"{r['long_cluster_workers']} worker(s) | "
            f"{'yes' if r['long_identical'] else 'NO'} |")
    clip_s = one["clip_s"]
    total, longest = sum(clip_s.values()), max(clip_s.values())
    biggest = max(clip_s, key=clip_s.get)
    serial_part = max(0.0, 1.0 - one["long_cluster_s"] / one["long_encode_s"])
    J = d["long"]["settings"]["clusters"]

    def amdahl(w):
        return 1.0 / (serial_part + (1.0 - serial_part) / min(w, J))

    lines += [
        "",
        f"Load average (1, 5, 15 min) before: {', '.join(f'{x:.1f}' for x in d['load_before'])};"
        f" after: {', '.join(f'{x:.1f}' for x in d['load_after'])}, on {d['cores']} cores "
        "shared with other developers' jobs. *CPU s* is the CPU time of the clips' tasks, "
        "*CPU per worker* the share of a core each worker process got over the run: "
        "where it falls with more workers, the machine, not the distribution, was the "
        "limit, and the speed-up is a lower bound.",
        "",
        f"The work itself does not grow with the workers: the clips' tasks took "
        f"{one['cpu_s']:.1f} CPU s on 1 worker and "
        + ", ".join(f"{r['cpu_s']:.1f} on {r['workers']}" for r in runs[1:])
        + f" ({100 * (runs[-1]['cpu_s'] / one['cpu_s'] - 1):+.1f} %). With a core to "
        f"itself, a worker encodes this library at {60 * len(clip_s) / one['cpu_s']:.1f} "
        "clips per minute of CPU.",
        "",
        "Expected beyond two workers, from these runs:",
        "",
        f"- **A library** scales with the workers (about "
        f"{60 * len(clip_s) / one['cpu_s']:.0f} clips per minute per free core for clips "
        "like these) until each has about one clip: clips are "
        f"independent tasks ({max(r['task_ms'] for r in runs):.1f} ms of Dask's own per "
        f"task, measured with empty tasks, against {total / len(clip_s):.1f} s of work "
        "per clip on average here), and only the "
        "streams (kilobytes) come back. The bound is the longest clip: "
        f"{biggest} took {longest:.1f} s of the {total:.1f} s of the whole library, so "
        f"no number of workers makes this library faster than {longest:.1f} s "
        f"({total / longest:.1f}× at most) unless that clip's clusters are spread too. "
        "With inputs sent as bytes (workers that do not share the file system) the "
        "client's upload bandwidth is the other bound.",
        f"- **One long clip** spreads over at most its cluster count (J = {J} here) and "
        "keeps a serial part on the worker that runs its task (alignment, pose clustering, "
        "key-frames, assembling the stream): measured on 1 worker, the per-cluster tasks "
        f"are {100 * (1 - serial_part):.0f} % of its encode time, so Amdahl's law gives at "
        f"most {amdahl(2):.2f}× on 2 workers, {amdahl(4):.2f}× on 4 and {amdahl(J):.2f}× "
        f"on {J} or more. Each cluster task also moves its frames to a worker "
        "(frames × vertices × 24 bytes): on a network, slower than on one machine.",
        "- Rate-controlled encodes (a target, or no option) search in the clip's task, one "
        "candidate after another: they scale over a library as above, and a single such "
        "clip spreads only the bases of its candidates' clusters.",
    ]
    return lines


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
    ap.add_argument("--sections", nargs="*",
                    default=["eigen", "codec", "tools", "rd", "dask", "big", "native", "web",
                             "webpage"],
                    choices=["eigen", "codec", "tools", "rd", "dask", "big", "native", "web",
                             "webpage", "none"],
                    help="sections to run now; the page is rendered from the stored "
                         "results of every section (docs/bench/)")
    ap.add_argument("--only", nargs="*",
                    help="sequence names to run (codec section), or run labels and 'basis' "
                    "(big section), or run labels (native section; 'tiny' needs no data)")
    ap.add_argument("--quick", action="store_true", help="rd: a few points per codec")
    ap.add_argument("--rd-codecs", nargs="*",
                    help="rd: re-measure only these codecs, keeping the stored rows of the "
                         "others (e.g. spectramesh_auto after a change of the encoder)")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args(argv)
    from spectramesh._version import __version__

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

    if "big" in run:
        prev = _load("big.json", {"rows": [], "basis": []})
        basis = (run_basis_routes() if not args.only or "basis" in args.only
                 else prev.get("basis", []))
        rows = run_big(args.only)
        prev = prev["rows"]
        fresh = {r["label"] for r in rows}
        rows += [r for r in prev if r["label"] not in fresh]
        order = [b[0] for b in BIG_RUNS]
        rows.sort(key=lambda r: order.index(r["label"]) if r["label"] in order else 99)
        _store("big.json", {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                            "machine": machine(), "version": __version__, "rows": rows,
                            "basis": basis})
    if "native" in run:
        rows = run_native(DATA, args.only)
        if args.only:  # keep the stored rows of the runs not named
            fresh = {r["label"] for r in rows}
            rows += [r for r in _load("native.json", {"rows": []})["rows"]
                     if r["label"] not in fresh]
        _store("native.json", {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                               "machine": machine(), "version": __version__, "rows": rows})
    if "web" in run:
        _store("web.json", stamp(run_web(DATA, args.only), machine(), __version__))
    if "webpage" in run:
        w = run_web_page(DATA)
        if w:
            w.update(when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                     machine=machine(), version=__version__)
            _store("web_page.json", w)
    if "dask" in run:
        d = run_dask()
        if d:
            d.update(when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                     machine=machine(), version=__version__)
            _store("dask.json", d)
        else:
            print("dask: skipped (no sequence present)", file=sys.stderr)

    eigen = _load("eigen.json", {"rows": []})
    dask = _load("dask.json", None)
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
    big = _load("big.json", {"rows": []})
    if big["rows"]:
        text += [
            "## Big meshes: the ghost scheme against full resolution",
            "",
            f"Run {big['when']}, spectramesh {big['version']}, on {big['machine']}.",
            "",
            "Inputs made by `spectramesh.samples.datasets.refine(horse_gallop, levels, 1.0)` (Loop "
            "subdivision plus detail carried in the triangles' frames). Encode and decode "
            "each run in a fresh process: times are wall clock (CPU seconds of the process "
            "and its workers in brackets: the load of other jobs inflates wall clock, CPU "
            "time much less); peak memory is that process's maximum resident set plus its "
            "largest worker's (the encoder's includes reading the input). "
            "*load* is the machine's load average during the run (other jobs share it). "
            "The plan column is the encoder's summary line. See docs/big-meshes.md.",
            "",
            *big_table(big["rows"]),
            "",
            "Where the bits go (bpvf):",
            "",
            *big_budget(big["rows"]),
            "",
            "Targets (issue 10), from these runs:",
            "",
            *big_targets(big["rows"]),
            "",
        ]
    if big.get("basis"):
        text += [
            "### The basis computed on a ghost and carried to the full mesh",
            "",
            "The codec's fixed settings on samba, once with the exact canonical basis "
            "(today's streams) and once with the two-level basis "
            "(`spectramesh.spectral.twolevel`: the canonical basis of a QEM ghost of 60 % "
            "of the vertices, 1.3 K vectors, prolonged and refined by Rayleigh–Ritz on the "
            "full mesh) on both sides, in separate processes one after the other. No stream "
            "format carries the two-level basis: *+ghost record* is what sending its ghosts "
            "would add.",
            "",
            *basis_table(big["basis"]),
            "",
        ]
    text += native_section(_load("native.json", None))
    text += web_section(_load("web.json", None))
    text += web_page_section(_load("web_page.json", None))
    labels = RESULTS / "connectivity_labels.md"  # benchmarks/connectivity_labels.py --write
    if labels.exists():
        text += [labels.read_text(encoding="utf-8"), ""]
    if dask:
        text += [
            "## Many clips on Dask",
            "",
            f"Run {dask['when']}, spectramesh {dask['version']}, on {dask['machine']}.",
            "",
            f"`spectramesh.distributed.encode_many` on a `LocalCluster` of 1 and 2 "
            f"single-threaded worker processes: the library is the {len(dask['clips'])} "
            f"clips of `../shared/data` ({', '.join(dask['clips'])}), encoded with "
            f"{_kw(dask['settings'])}, one task per clip; the long clip is "
            f"{dask['long']['clip']} with {_kw(dask['long']['settings'])}, its clusters as "
            "tasks. "
            "Wall time from submission to the last stream written, cluster start-up left "
            "out; *serial* is `spectramesh.encode(..., workers=1)` in one process, one clip "
            "after the other. Every stream is compared with the serial one.",
            "",
            *dask_section(dask),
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
