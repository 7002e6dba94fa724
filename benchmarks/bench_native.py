"""The ``native`` section of ``make bench`` (issue 21): libsmsh against the Python decoder.

Both decoders on the same streams in one run, each decode in a fresh interpreter (its own
peak memory, ``ru_maxrss``): the Python decoder (``codec.decode(engine="python")``, its
worker processes included in the peak), libsmsh through ctypes
(:mod:`spectramesh.codec.native`) and ``smsh-decode -o OUT.f64`` (frame runs into a file:
the streaming memory). Per decoder: the whole decode's wall time, the time to the first
frame of a fresh stream (open, faces, the first cluster's basis), and the per-frame time
once a cluster's basis is built (the median over frames that follow a frame of the same
cluster, streaming one frame at a time). The native positions are compared with the
Python's (largest deviation over the bounding-box diagonal).

``python benchmarks/run.py --sections native [--only samba_6x600 tiny]`` runs it alone;
``tiny`` (a synthetic sphere, no data needed) is run only when named.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SMSH_DECODE = Path(os.environ.get("SMSH_DECODE", ROOT / "native" / "build" / "smsh-decode"))

#: (label, source under DATA or "synthetic", encode parameters, note)
NATIVE_RUNS = [
    ("samba_6x600", "samba/samba.npz", {"clusters": 6, "bases": 600},
     "samba, 6 clusters × 600 bases (format 1.0 coder): issue 21's targets"),
    ("samba", "samba/samba.npz", {}, "samba, no option (rate control)"),
    ("horse_gallop", "horse_gallop/horse_gallop.npz", {}, "horse_gallop, no option"),
    ("jump", "jump/jump.npz", {}, "jump, no option: the crane-size stream (15 830 "
     "vertices; ../shared/data has no crane)"),
    ("horse_ghost", "horse_gallop/horse_gallop.npz", {"ghost": 2000},
     "horse_gallop with a ghost of 2000 vertices (the multi-resolution scheme)"),
    ("tiny", "synthetic", {"clusters": 2, "bases": 20},
     "a synthetic bending sphere (162 vertices), only when named by --only"),
]

_ENCODE = r"""
import json, sys
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark
from spectramesh import codec, io
src, out, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
if src == "synthetic":
    from spectramesh.samples import synthetic
    V, F = synthetic.bumpy_sphere(2, seed=3)
    anim = synthetic.bend_animation(V, F, frames=12, seed=3)
else:
    anim = io.read(src)
data = codec.encode(anim, **params)
open(out, "wb").write(data)
info = codec.stream_info(data)
print("RESULT " + json.dumps({"bytes": len(data), "frames": info["frames"],
      "vertices": info["vertices"], "clusters": len(info["clusters"]),
      "ghost": "ghost" in info,
      "tools": sorted({c["tool"] for c in info["clusters"]})}))
"""

# One decoder on one stream: the whole decode, then a fresh streaming pass.
_DECODE = r"""
import json, resource, sys, time
from spectramesh.runtime.parallel import die_with_parent
die_with_parent()  # never outlive the benchmark
import numpy as np
from spectramesh import codec
engine, path, ref = sys.argv[1], sys.argv[2], sys.argv[3]
data = open(path, "rb").read()
from spectramesh.codec import api, native  # imported (and libsmsh loaded) before timing
assert api.resolve_engine(engine) == engine
def peak_mb():
    a = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    b = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return (a + b) / 1024.0
t0 = time.perf_counter()
anim = codec.decode(data, engine=engine)
total = time.perf_counter() - t0
peak = peak_mb()
X = anim.vertices
out = {"total_s": total, "peak_mb": peak, "frames": int(X.shape[0])}
if engine == "python":
    np.save(ref, X)
else:
    R = np.load(ref)
    diag = float(np.linalg.norm(R.max(axis=(0, 1)) - R.min(axis=(0, 1))))
    out["max_err_diag"] = float(np.abs(R - X).max() / diag)
    out["faces"] = int(anim.faces.shape[0])
del anim, X
# streaming, one frame at a time, from a fresh stream: the first frame, then the frames
# that follow one of their own cluster (the basis already built)
info = codec.stream_info(data)
if engine == "python":
    from spectramesh.codec.decoder import ParsedStream
    from spectramesh.codec.ghost import GhostDecoder, is_ghost_stream
    s = GhostDecoder(data).inner if is_ghost_stream(data) else ParsedStream(data)
    labels = np.asarray(s.labels)
else:
    from spectramesh.codec.native import NativeStream
    with NativeStream(data) as s:
        labels = s.labels
t0 = time.perf_counter()
times = []
for f, _ in codec.decode_frames(data, engine=engine):
    times.append(time.perf_counter())
out["first_frame_s"] = times[0] - t0
steps = [b - a for a, b, f in zip(times, times[1:], range(1, len(times)))
         if labels[f] == labels[f - 1]]
out["per_frame_ms"] = 1000.0 * float(np.median(steps)) if steps else None
out["stream_s"] = times[-1] - t0
print("RESULT " + json.dumps(out))
"""


def _child(code: str, *args, timeout: float = 7200) -> dict:
    from spectramesh.runtime.parallel import child_env

    proc = subprocess.run([sys.executable, "-c", code, *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=child_env())
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip()
                       else f"exit {proc.returncode}")


def _smsh_decode(stream: Path, out: Path) -> dict:
    """``smsh-decode IN -o OUT.f64`` in its own process: wall time and peak memory.

    The peak is GNU time's ``%M`` (its child's ``ru_maxrss``): a process forked from this
    one would count this interpreter's resident set too (Linux keeps the largest across
    ``exec``). Without /usr/bin/time it is not measured."""
    timer = Path("/usr/bin/time")
    argv = [str(SMSH_DECODE), str(stream), "-o", str(out), "-f"]
    if timer.exists():
        argv = [str(timer), "-f", "SMSH-PEAK-KB %M", *argv]
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=7200)
    wall = time.perf_counter() - t0
    lines = proc.stderr.strip().splitlines()
    peak = next((float(x.split()[1]) / 1024.0 for x in lines if x.startswith("SMSH-PEAK-KB")),
                None)
    if proc.returncode:
        raise RuntimeError(next((x for x in lines if not x.startswith("SMSH-PEAK")),
                                f"exit {proc.returncode}"))
    return {"total_s": wall, "peak_mb": peak, "bytes_out": out.stat().st_size}


def run_native(data_dir: Path, only: list[str] | None) -> list[dict]:
    """Encode each stream once, then decode it with each decoder; one row per run."""
    from spectramesh.codec import native

    why = native.why_unavailable()
    rows = []
    with tempfile.TemporaryDirectory(prefix="smsh-bench-") as tmp:
        tmp = Path(tmp)
        for label, rel, params, note in NATIVE_RUNS:
            if only and label not in only:
                continue
            if label == "tiny" and not only:
                continue
            src = "synthetic" if rel == "synthetic" else data_dir / rel
            row = {"label": label, "note": note, "params": params}
            if src != "synthetic" and not Path(src).exists():
                print(f"native {label}: skipped ({src} absent)", file=sys.stderr)
                rows.append({**row, "skipped": f"{rel} absent"})
                continue
            if why is not None:
                print(f"native {label}: skipped ({why})", file=sys.stderr)
                rows.append({**row, "skipped": "libsmsh not available"})
                continue
            stream, ref = tmp / f"{label}.smsh", tmp / f"{label}.npy"
            t0 = time.perf_counter()
            row.update(_child(_ENCODE, src, stream, json.dumps(params)))
            row["encode_s"] = time.perf_counter() - t0
            for engine in ("python", "native"):
                try:
                    row[engine] = _child(_DECODE, engine, stream, ref)
                except RuntimeError as exc:
                    row[engine] = {"error": str(exc)}
            try:
                row["smsh_decode"] = _smsh_decode(stream, tmp / f"{label}.f64")
            except RuntimeError as exc:
                row["smsh_decode"] = {"error": str(exc)}
            print(f"native {label}: python {row['python'].get('total_s', float('nan')):.2f} s, "
                  f"native {row['native'].get('total_s', float('nan')):.2f} s",
                  file=sys.stderr)
            ref.unlink(missing_ok=True)
            rows.append(row)
    return rows


def _f(v, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def native_table(rows: list[dict]) -> list[str]:
    out = ["| stream | frames × V | clusters | decoder | total s | ms/frame | first frame s "
           "| ms/frame after the basis | peak MB | max error / diagonal |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "skipped" in r:
            out.append(f"| {r['label']} | skipped: {r['skipped']} |" + " |" * 8)
            continue
        head = f"| {r['label']} | {r['frames']} × {r['vertices']} | {r['clusters']} |"
        for name, key in (("Python", "python"), ("libsmsh (ctypes)", "native"),
                          ("smsh-decode -o .f64", "smsh_decode")):
            d = r.get(key, {})
            if "error" in d:
                out.append(f"{head} {name} | failed: {d['error']} |" + " |" * 5)
                continue
            ms = 1000 * d["total_s"] / r["frames"] if "total_s" in d else None
            out.append(f"{head} {name} | {_f(d.get('total_s'), '.2f')} | {_f(ms, '.1f')} | "
                       f"{_f(d.get('first_frame_s'), '.2f')} | "
                       f"{_f(d.get('per_frame_ms'), '.2f')} | {_f(d.get('peak_mb'), '.0f')} | "
                       f"{_f(d.get('max_err_diag'), '.1e')} |")
    out.append("")
    out += [f"- **{r['label']}**: {r['note']}." for r in rows]
    return out


def native_targets(rows: list[dict]) -> list[str]:
    """Issue 21's speed targets on samba 6 × 600, from the stored run."""
    r = next((x for x in rows if x["label"] == "samba_6x600" and "skipped" not in x), None)
    if r is None or "error" in r.get("python", {}) or "error" in r.get("native", {}):
        return ["- samba 6 × 600: not measured in this run."]
    p, n = r["python"], r["native"]
    ratio = n["total_s"] / p["total_s"]
    ms = 1000 * n["total_s"] / r["frames"]
    fps = 1000 / n["per_frame_ms"] if n.get("per_frame_ms") else None

    def ok(c: bool) -> str:
        return "met" if c else "**missed**"

    return [
        f"- Whole decode: {n['total_s']:.2f} s against {p['total_s']:.2f} s = "
        f"**{ratio:.2f}×** the Python's (target ≤ 0.4×: {ok(ratio <= 0.4)}); "
        f"{ms:.1f} ms/frame (target ≤ 30: {ok(ms <= 30)}).",
        f"- Time to the first frame: {n['first_frame_s']:.2f} s (target ≤ 1 s: "
        f"{ok(n['first_frame_s'] <= 1)}).",
        f"- Per frame once a cluster's basis is built: {_f(n.get('per_frame_ms'), '.2f')} ms"
        + (f" = {fps:.0f} frames/s (target ≥ 200: {ok(fps >= 200)})." if fps else "."),
        f"- Peak memory: {n['peak_mb']:.0f} MB against {p['peak_mb']:.0f} MB (target ≤ the "
        f"Python's: {ok(n['peak_mb'] <= p['peak_mb'])}).",
    ]


def native_section(stored: dict | None) -> list[str]:
    """The page's section from the stored run (``docs/bench/native.json``)."""
    if not stored or not stored.get("rows"):
        return []
    return [
        "## Native decoder: libsmsh against the Python decoder",
        "",
        f"Run {stored['when']}, spectramesh {stored['version']}, on {stored['machine']}.",
        "",
        "The same streams decoded by each decoder in a fresh process, one after the other: "
        "the Python decoder (`codec.decode(engine=\"python\")`, its worker processes on "
        "both cores), libsmsh through ctypes (`engine=\"native\"`, one thread) and "
        "`smsh-decode -o OUT.f64` (runs of frames straight into a file). *Total* is the "
        "whole clip; *first frame* the time from a fresh stream to its first frame "
        "(faces, key-frames, the first cluster's basis); *after the basis* the median time "
        "of a frame that follows one of its own cluster, one frame at a time; peak memory "
        "the process's maximum resident set (with its workers'). The error is libsmsh's "
        "largest deviation from the Python decode over the bounding-box diagonal.",
        "",
        *native_table(stored["rows"]),
        "",
        "Targets (issue 21), from this run:",
        "",
        *native_targets(stored["rows"]),
        "",
    ]
