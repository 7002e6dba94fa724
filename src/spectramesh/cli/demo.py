"""``make demo``: the main job on the bundled Khronos Fox, needing nothing outside the package.

Reads the bundled ``Fox.glb`` (the *Survey* clip, welded, baked at 30 fps), converts it
through every writable format and back, then encodes and decodes it, prints size, bpvf,
KG, LR, STED and times, and writes the HTML report (``build/demo/fox_report.html``, or
the folder given as the first argument) and prints its path.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import codec, io
from ..htmlreport import report
from ..metrics.quality import evaluate
from ..runtime.files import atomic_path
from ..samples import sample_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m spectramesh.cli.demo")
    parser.add_argument("out", nargs="?", default="build/demo",
                        help="folder for the stream and the report (default build/demo)")
    out_dir = Path(parser.parse_args(argv).out)
    src = sample_path()
    t0 = time.perf_counter()
    anim = io.read(src, animation="Survey", fps=30.0, weld=True)
    print(f"sample  {src.name}: clip {anim.name!r}, {anim.n_frames} frames, "
          f"{anim.n_vertices} vertices (welded from {len(anim.extras['authored_to_welded'])}), "
          f"{anim.n_faces} faces, read in {time.perf_counter() - t0:.2f} s")

    with tempfile.TemporaryDirectory(prefix="spectramesh-demo-") as tmp:
        tmp = Path(tmp)
        print("convert (write, read back, compare):")
        for name in ("fox.npz", "fox_obj.tar.xz", "fox.pc2", "fox.mdd", "fox.glb", "fox.usda"):
            out = tmp / name
            t0 = time.perf_counter()
            io.write(out, anim)
            opts = {"mesh": tmp / "fox.npz"} if name.endswith((".pc2", ".mdd")) else {}
            back = io.read(out, **opts)
            dt = time.perf_counter() - t0
            err = float(np.abs(back.vertices - anim.vertices).max())
            same_faces = np.array_equal(back.faces, anim.faces)
            size = sum(p.stat().st_size for p in out.rglob("*")) if out.is_dir() else (
                out.stat().st_size)
            print(f"  {name:16s} {size:9d} bytes  max |diff| {err:.2e}  "
                  f"faces {'identical' if same_faces else 'DIFFERENT'}  {dt:.2f} s")

        t0 = time.perf_counter()
        data = codec.encode(anim)
        t_enc = time.perf_counter() - t0
        t0 = time.perf_counter()
        dec = codec.decode(data)
        t_dec = time.perf_counter() - t0
        res = evaluate(anim, dec, stream_bytes=len(data))
        print(f"codec   {len(data)} bytes, {res['bpvf']:.3f} bpvf "
              f"(raw float32: {anim.vertices.size * 4} bytes); encode {t_enc:.2f} s, "
              f"decode {t_dec:.2f} s")
        print(f"quality KG {res['kg']:.3f} %, LR {res['lr']:.4g} (rel {res['lr_rel']:.3f} %), "
              f"STED {res['sted']:.4g}, RMS {res['rms_bbox']:.4f} % of the diagonal")

    out_dir.mkdir(parents=True, exist_ok=True)
    stream = out_dir / "fox.smsh"
    with atomic_path(stream, force=True) as tmp:
        tmp.write_bytes(data)
    t0 = time.perf_counter()
    rep = report(anim, data, out_dir / "fox_report.html", decoded=dec, encode_seconds=t_enc,
                 decode_seconds=t_dec, force=True)
    print(f"report  {rep.path.resolve()} ({rep.bytes / 1e6:.2f} MB, {rep.frames_shown} of "
          f"{rep.frames} frames in the player, {time.perf_counter() - t0:.2f} s); "
          f"stream {stream.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
