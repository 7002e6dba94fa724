"""The ``webpage`` section of ``make bench`` (issue 22): the three.js side in headless
Chromium — time to the first frame of a stream in the example page (``.smsh`` through
SMSHLoader, and the ``--embed-stream`` glb through the GLTFLoader plugin), the glb sizes,
and the frame track against morph targets (memory handed to WebGL, draw time).

``python benchmarks/run.py --sections webpage`` runs it alone (needs ``make web``,
``cd web && npm install``, chromium and ``../shared/data/samba``). The two measurements are
also scripts of their own: ``benchmarks/web_first_frame.py``, ``web_vertex_cache.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent

#: The stream measured: samba, 6 clusters x 600 bases (the native section's samba_6x600).
SAMBA = ("samba/samba.npz", {"clusters": 6, "bases": 600})


def _script(name: str, *args) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT / "tests")])}
    out = subprocess.run([sys.executable, str(HERE / name), *map(str, args)], env=env,
                         capture_output=True, text=True, timeout=7200, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_web_page(data_dir: Path) -> dict | None:
    """Measure; None when samba is absent."""
    import shutil

    src = data_dir / SAMBA[0]
    need = [src, ROOT / "web" / "dist" / "smsh.wasm", ROOT / "web" / "src" / "index.js",
            ROOT / "web" / "node_modules" / "three" / "build" / "three.module.js"]
    missing = [str(p) for p in need if not p.exists()]
    if not shutil.which("chromium"):
        missing.append("chromium")
    if missing:
        print(f"webpage: skipped ({', '.join(missing)} absent)", file=sys.stderr)
        return None
    from spectramesh import codec, io
    from spectramesh.cli.commands import main

    with tempfile.TemporaryDirectory(prefix="bench-webpage-") as tmp:
        t = Path(tmp)
        stream = codec.encode(io.read(src), **SAMBA[1])
        (t / "samba.smsh").write_bytes(stream)
        assert main(["-q", "decode", str(t / "samba.smsh"), "-o", str(t / "embed.glb"),
                     "--embed-stream"]) == 0
        assert main(["-q", "decode", str(t / "samba.smsh"), "-o", str(t / "morph.glb")]) == 0
        sizes = {"smsh": len(stream), "glb_embed": (t / "embed.glb").stat().st_size,
                 "glb_morph": (t / "morph.glb").stat().st_size}
        first = _script("web_first_frame.py", t / "samba.smsh", "--glb", t / "embed.glb",
                        "--runs", 3)
    cache = [_script("web_vertex_cache.py", "--vertices", 10242, "--frames", 175)
             for _ in range(3)]
    chromium = subprocess.run(["chromium", "--version"], capture_output=True, text=True)
    return {"sizes": sizes, "first": first, "cache": cache, "settings": SAMBA[1],
            "chromium": chromium.stdout.strip()}


def _median(values):
    v = sorted(values)
    return v[len(v) // 2]


def web_page_section(d: dict | None) -> list[str]:
    """The section's markdown lines (nothing when never run)."""
    if not d:
        return []
    s, f = d["sizes"], d["first"]
    smsh, glb = f["clip.smsh"], f.get("clip.glb")
    c = d["cache"]
    morph_ms = _median([r["morph"]["msPerFrame"] for r in c])
    track_ms = _median([r["track"]["msPerFrame"] for r in c])
    r0 = c[0]
    lines = [
        "## Web: three.js in Chromium",
        "",
        f"Run {d['when']}, spectramesh {d['version']}, on {d['machine']}; {d['chromium']} "
        "headless (SwiftShader WebGL 2: rendering takes CPU too), three.js 0.171.0. The "
        "machine was shared with other jobs: times are medians of "
        f"{f['runs']} fresh page loads and vary with the load.",
        "",
        f"**Time to the first frame** of samba ({smsh['frames']} frames × "
        f"{smsh['vertices']} vertices, {d['settings']['clusters']} clusters × "
        f"{d['settings']['bases']} bases, {s['smsh']:,} bytes) in the example page "
        "(web/example), from the bytes in hand to the first frame drawn; the stream decodes "
        "in a Worker, 8 frames a call (`chunkFrames`), so the first frame waits for the "
        "first cluster's basis only:",
        "",
        "| route | first frame ms | all frames decoded ms |",
        "|---|---|---|",
        f"| `.smsh`, SMSHLoader | {smsh['first_frame_ms']:.0f} | {smsh['decoded_ms']:.0f} |",
    ]
    if glb:
        lines.append(f"| `--embed-stream` glb, GLTFLoader + SMSHGLTFPlugin | "
                     f"{glb['first_frame_ms']:.0f} | {glb['decoded_ms']:.0f} |")
    lines += [
        "",
        f"**glb sizes** of that clip: the stream {s['smsh']:,} bytes; `decode --format glb "
        f"--embed-stream` (rest pose + stream) {s['glb_embed']:,} bytes; `decode --format "
        f"glb` (174 morph targets) {s['glb_morph']:,} bytes "
        f"({s['glb_morph'] / s['glb_embed']:.0f}× the embedded one).",
        "",
        f"**Frame track against morph targets** (`benchmarks/web_vertex_cache.py`, "
        f"{r0['V']} vertices × {r0['F']} frames, median ms of a frame change + draw over "
        f"{len(c)} runs): morph targets hand WebGL a "
        f"{r0['morph']['glTextureBytes'] / 1e6:.1f} MB float texture on top of "
        f"{r0['morph']['jsBytes'] / 1e6:.1f} MB of JS arrays, {morph_ms:.0f} ms a frame; "
        f"SMSHLoader's frame track keeps {r0['track']['jsBytes'] / 1e6:.1f} MB of JS "
        f"arrays, no texture, uploads {r0['track']['glUploadBytesPerFrame'] / 1e3:.0f} KB a "
        f"frame change, {track_ms:.0f} ms a frame.",
        "",
    ]
    return lines
