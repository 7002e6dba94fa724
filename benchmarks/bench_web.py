"""The ``web`` section of ``make bench`` (issue 22): libsmsh in WebAssembly (``make web``,
under Node) against native libsmsh, on the same streams, in one run.

Both decode the same way, on one thread: a fresh handle (``smsh_open``), the faces, then
every frame with one ``smsh_decode_frames_f32`` call per run of a cluster's frames (the
runs of a cluster together: what ``decode()`` of spectramesh-web does). Native is
``native/build/libsmsh.so`` through ctypes, the WebAssembly ``web/dist/smsh.wasm`` through
``benchmarks/bench_web.mjs``, each in a fresh process; the rounds alternate between the
two (the machine's load falls on both) and the figures are the medians over rounds. Also:
the time to the first frame (open, faces, frame 0 alone), the per-frame time once a
cluster's basis is built (the first cluster's frames one call each: the median), the
largest deviation of the WebAssembly positions from native over each frame's
bounding-box diagonal, and the ``.wasm`` size raw and gzipped (level 9).

``python benchmarks/run.py --sections web [--only samba_6x600 tiny]`` runs it alone;
``tiny`` (a synthetic sphere, no data needed) only when named. ``SMSH_WEB_ROUNDS``
(default 3) sets the rounds; ``SMSH_BENCH_STREAMS=DIR`` takes ``DIR/<label>.smsh``, when
there, instead of encoding the stream again (the row says so).
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_native import _ENCODE, NATIVE_RUNS, SMSH_DECODE, _child

ROOT = Path(__file__).resolve().parents[1]
WASM = ROOT / "web" / "dist" / "smsh.wasm"
NODE_SCRIPT = ROOT / "benchmarks" / "bench_web.mjs"
LIB = SMSH_DECODE.parent / "libsmsh.so"
#: the runs of the native section that this one repeats (label, source, params, note)
WEB_RUNS = [r for r in NATIVE_RUNS if r[0] in ("samba_6x600", "horse_gallop", "tiny")]

# Native libsmsh on one stream, one round: what bench_web.mjs measures, through ctypes.
_NATIVE = r"""
import ctypes, json, sys, time
import numpy as np
lib_path, path, out_path = sys.argv[1], sys.argv[2], sys.argv[3]
data = open(path, "rb").read()
t = time.perf_counter()
so = ctypes.CDLL(lib_path)
P = ctypes.c_void_p
so.smsh_open.argtypes = [ctypes.c_char_p, ctypes.c_size_t, P, ctypes.POINTER(P)]
for fn in ("smsh_frames", "smsh_vertices", "smsh_faces"):
    getattr(so, fn).argtypes = [P]
    getattr(so, fn).restype = ctypes.c_uint32
so.smsh_frame_cluster.argtypes = [P, ctypes.c_uint32]
so.smsh_frame_cluster.restype = ctypes.c_int32
so.smsh_read_faces.argtypes = [P, P, ctypes.c_size_t]
so.smsh_decode_frames_f32.argtypes = [P, ctypes.c_uint32, ctypes.c_uint32, P, ctypes.c_size_t]
so.smsh_close.argtypes = [P]
out = {"load_s": time.perf_counter() - t}
now = time.perf_counter

def opened():
    h = P()
    assert so.smsh_open(data, len(data), None, ctypes.byref(h)) == 0
    faces = np.empty((so.smsh_faces(h), 3), np.int32)
    assert so.smsh_read_faces(h, faces.ctypes.data, faces.shape[0]) == 0
    return h

def plan(h, F):
    runs, start = {}, 0
    for f in range(1, F + 1):
        if f == F or so.smsh_frame_cluster(h, f) != so.smsh_frame_cluster(h, start):
            runs.setdefault(so.smsh_frame_cluster(h, start), []).append((start, f - start))
            start = f
    return [r for rs in runs.values() for r in rs]

t, c0 = now(), time.process_time()
h = opened()
F, V = so.smsh_frames(h), so.smsh_vertices(h)
one = np.empty((V, 3), np.float32)
assert so.smsh_decode_frames_f32(h, 0, 1, one.ctypes.data, V * 3) == 0
out["first_frame_s"] = now() - t
out["first_frame_cpu_s"] = time.process_time() - c0
steps, f = [], 1
while f < F and so.smsh_frame_cluster(h, f) == so.smsh_frame_cluster(h, 0):
    a = now()
    assert so.smsh_decode_frames_f32(h, f, 1, one.ctypes.data, V * 3) == 0
    steps.append(now() - a)
    f += 1
so.smsh_close(h)
out["per_frame_ms"] = 1000 * float(np.median(steps)) if steps else None
t, c0 = now(), time.process_time()
h = opened()
X = np.empty((F, V, 3), np.float32)
for a, n in plan(h, F):
    assert so.smsh_decode_frames_f32(h, a, n, X[a:a + n].ctypes.data, n * V * 3) == 0
so.smsh_close(h)
out.update(total_s=now() - t, total_cpu_s=time.process_time() - c0, frames=F, vertices=V)
X.tofile(out_path)
print("RESULT " + json.dumps(out))
"""


def _node(stream: Path, out: Path, worker: bool) -> dict:
    node = shutil.which("node")
    if node is None:
        raise RuntimeError("node is not installed")
    argv = [node, str(NODE_SCRIPT), str(stream), str(out)] + (["--worker"] if worker else [])
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=7200)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip()
                       else f"node exit {proc.returncode}")


def _max_err(a_path: Path, b_path: Path, V: int) -> float:
    """Largest |a - b| of a frame over that frame's bounding-box diagonal (of b)."""
    a = np.fromfile(a_path, dtype="<f4").reshape(-1, V, 3).astype(np.float64)
    b = np.fromfile(b_path, dtype="<f4").reshape(-1, V, 3).astype(np.float64)
    diag = np.linalg.norm(b.max(axis=1) - b.min(axis=1), axis=1)
    return float((np.abs(a - b).max(axis=(1, 2)) / diag).max())


def wasm_size() -> dict | None:
    if not WASM.is_file():
        return None
    raw = WASM.read_bytes()
    mjs = WASM.with_suffix(".mjs").read_bytes()
    return {"wasm_bytes": len(raw), "wasm_gzip_bytes": len(gzip.compress(raw, 9, mtime=0)),
            "mjs_bytes": len(mjs), "mjs_gzip_bytes": len(gzip.compress(mjs, 9, mtime=0))}


def _median(rounds: list[dict], key: str):
    vals = [r[key] for r in rounds if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def run_web(data_dir: Path, only: list[str] | None) -> dict:
    """Encode each stream once, then alternate native and WebAssembly rounds on it."""
    rounds = int(os.environ.get("SMSH_WEB_ROUNDS", "3"))
    rows = []
    why = None if LIB.is_file() else f"{LIB} absent (`make native`)"
    if not WASM.is_file():
        why = f"{WASM} absent (`make web`)"
    with tempfile.TemporaryDirectory(prefix="smsh-web-bench-") as tmp:
        tmp = Path(tmp)
        for label, rel, params, note in WEB_RUNS:
            if only and label not in only or (label == "tiny" and not only):
                continue
            src = "synthetic" if rel == "synthetic" else data_dir / rel
            row = {"label": label, "note": note, "params": params, "rounds": rounds}
            if src != "synthetic" and not Path(src).exists():
                rows.append({**row, "skipped": f"{rel} absent"})
                continue
            if why:
                rows.append({**row, "skipped": why})
                continue
            stream = tmp / f"{label}.smsh"
            cached = Path(os.environ.get("SMSH_BENCH_STREAMS", "/nonexistent")) / f"{label}.smsh"
            if cached.is_file():  # a stream encoded before with these parameters
                from spectramesh.codec import stream_info

                info = stream_info(cached.read_bytes())
                shutil.copy(cached, stream)
                row.update(bytes=info["bytes"], frames=info["frames"], vertices=info["vertices"],
                           clusters=len(info["clusters"]), stream=str(cached))
            else:
                row.update(_child(_ENCODE, src, stream, json.dumps(params)))
            nat, web = [], []
            for i in range(rounds):
                nat.append(_child(_NATIVE, LIB, stream, tmp / "native.f32"))
                web.append(_node(stream, tmp / "wasm.f32", worker=(i == 0)))
                print(f"web {label} round {i + 1}: native {nat[-1]['total_s']:.2f} s, "
                      f"wasm {web[-1]['total_s']:.2f} s", file=sys.stderr)
            keys = ("total_s", "total_cpu_s", "first_frame_s", "first_frame_cpu_s",
                    "per_frame_ms", "load_s")
            row["native"] = {k: _median(nat, k) for k in keys}
            row["wasm"] = {k: _median(web, k) for k in (*keys, "heap_mb")}
            row["wasm"]["decode_worker_s"] = web[0].get("decode_worker_s")
            row["wasm"]["decode_worker_first_chunk_s"] = web[0].get("decode_worker_first_chunk_s")
            row["all_rounds"] = {"native": [r["total_s"] for r in nat],
                                 "wasm": [r["total_s"] for r in web]}
            row["max_err_diag"] = _max_err(tmp / "wasm.f32", tmp / "native.f32", row["vertices"])
            row["ratio"] = row["wasm"]["total_s"] / row["native"]["total_s"]
            row["cpu_ratio"] = row["wasm"]["total_cpu_s"] / row["native"]["total_cpu_s"]
            rows.append(row)
    return {"rows": rows, "size": wasm_size(), "node": _node_version()}


def _node_version() -> str | None:
    node = shutil.which("node")
    if node is None:
        return None
    return subprocess.run([node, "--version"], capture_output=True, text=True).stdout.strip()


def _f(v, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def web_section(stored: dict | None) -> list[str]:
    """The page's section from the stored run (``docs/bench/web.json``)."""
    if not stored or not stored.get("rows"):
        return []
    out = [
        "## WebAssembly decoder: libsmsh in the browser build against native",
        "",
        f"Run {stored['when']}, spectramesh {stored['version']}, on {stored['machine']}; "
        f"Node {stored.get('node')}.",
        "",
        "The same stream decoded by native libsmsh (`native/build/libsmsh.so`, ctypes, one "
        "thread) and by `web/dist/smsh.wasm` (`make web`, under Node: `benchmarks/"
        "bench_web.mjs`), each in a fresh process, the rounds alternating; medians over the "
        "rounds. *Total*: open, faces and every frame, one decode call per run of a cluster's "
        "frames (what `decode()` of spectramesh-web does, without its copies); *first frame*: "
        "open, faces, frame 0 alone; *after the basis*: the median of one frame following a "
        "frame of its own cluster. The error is the WebAssembly positions' largest deviation "
        "from native's over each frame's bounding-box diagonal.",
        "",
        "| stream | frames × V | decoder | total s | total CPU s | ms/frame | first frame s "
        "| ms/frame after the basis | × native (wall, CPU) | max error / diagonal |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in stored["rows"]:
        if "skipped" in r:
            out.append(f"| {r['label']} | skipped: {r['skipped']} |" + " |" * 8)
            continue
        head = f"| {r['label']} | {r['frames']} × {r['vertices']} |"
        for name, key in (("native libsmsh", "native"), ("WASM (Node)", "wasm")):
            d = r[key]
            ratio = d["total_s"] / r["native"]["total_s"]
            cpu = d["total_cpu_s"] / r["native"]["total_cpu_s"]
            err = r["max_err_diag"] if key == "wasm" else None
            out.append(f"{head} {name} | {_f(d['total_s'], '.2f')} | "
                       f"{_f(d['total_cpu_s'], '.2f')} | "
                       f"{_f(1000 * d['total_s'] / r['frames'], '.1f')} | "
                       f"{_f(d['first_frame_s'], '.3f')} | {_f(d['per_frame_ms'], '.2f')} | "
                       f"{ratio:.2f}, {cpu:.2f} | {_f(err, '.1e')} |")
    out.append("")
    for r in stored["rows"]:
        if "skipped" in r:
            continue
        w = r["wasm"]
        per_round = [b / a for a, b in zip(r["all_rounds"]["native"], r["all_rounds"]["wasm"],
                                           strict=True)]
        src = f" (the stream `{r['stream']}`, encoded before)" if r.get("stream") else ""
        out.append(f"- **{r['label']}**: {r['note']}{src}; {r['rounds']} rounds (totals native "
                   f"{', '.join(f'{x:.2f}' for x in r['all_rounds']['native'])} s, WASM "
                   f"{', '.join(f'{x:.2f}' for x in r['all_rounds']['wasm'])} s: "
                   f"{', '.join(f'{x:.2f}×' for x in per_round)} round by round); first frame "
                   f"CPU time native {_f(r['native'].get('first_frame_cpu_s'), '.2f')} s, WASM "
                   f"{_f(w.get('first_frame_cpu_s'), '.2f')} s; "
                   f"`decode()` in a worker_threads Worker: "
                   f"{_f(w.get('decode_worker_s'), '.2f')} s (first chunk "
                   f"{_f(w.get('decode_worker_first_chunk_s'), '.2f')} s); module load "
                   f"{_f(w.get('load_s'), '.3f')} s; WASM heap {_f(w.get('heap_mb'), '.0f')} MB.")
    size = stored.get("size")
    if size:
        out += ["", f"`web/dist/smsh.wasm`: {size['wasm_bytes'] / 1e6:.2f} MB raw, "
                f"{size['wasm_gzip_bytes'] / 1e6:.2f} MB gzipped (level 9); `smsh.mjs` "
                f"{size['mjs_bytes'] / 1e3:.0f} kB ({size['mjs_gzip_bytes'] / 1e3:.0f} kB "
                "gzipped). Issue 22: ≤ 1 MB uncompressed."]
    r = next((x for x in stored["rows"] if x["label"] == "samba_6x600" and "skipped" not in x),
             None)
    if r:
        def ok(x: float) -> str:
            return "met" if x <= 2.5 else "**missed**"

        out += ["", f"Target (issue 22): WASM ≤ 2.5× native on samba 6 × 600: "
                f"**{r['ratio']:.2f}×** wall-clock ({ok(r['ratio'])}), **{r['cpu_ratio']:.2f}×** "
                f"CPU time ({ok(r['cpu_ratio'])}; the machine is shared, so the CPU time is the "
                "steadier figure)."]
    out.append("")
    return out


def stamp(result: dict, machine: str, version: str) -> dict:
    return {**result, "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": machine, "version": version}
