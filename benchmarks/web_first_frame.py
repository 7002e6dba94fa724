"""Time to first frame of a `.smsh` stream in the example page (web/example), headless
Chromium: from the bytes in hand (fetched) to the first frame drawn, and to the whole
stream decoded (a Worker, cluster by cluster), median of --runs fresh page loads. Also the
same for the glb of `decode --embed-stream` through the GLTFLoader plugin with --glb.

    PYTHONPATH=src:tests python benchmarks/web_first_frame.py STREAM.smsh [--glb X.glb]

Needs `make web` and `cd web && npm install`. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import json
import statistics
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stream", type=Path)
    ap.add_argument("--glb", type=Path, help="a glb with the stream embedded")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    from cdp import Chromium, chromium_path
    from test_web_page import _Handler

    files = {"clip.smsh": args.stream}
    if args.glb:
        files["clip.glb"] = args.glb

    class H(_Handler):
        def translate_path(self, path: str) -> str:
            name = Path(path.split("?", 1)[0]).name
            if path.startswith("/data/") and name in files:
                return str(files[name].resolve())
            return super().translate_path(path)

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            functools.partial(H, data=ROOT))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{httpd.server_address[1]}"
    b = Chromium(chromium_path())
    out = {"stream_bytes": args.stream.stat().st_size, "runs": args.runs}
    try:
        for name in files:
            first, total = [], []
            for _ in range(args.runs):
                b.navigate("about:blank")
                b.navigate(f"{base}/example/index.html?src=/data/{name}&paused")
                b.wait_for("!!(window.smshExample && ((smshExample.state.anim && "
                           "smshExample.state.anim.complete && Number.isFinite("
                           "smshExample.state.firstFrameMs)) || smshExample.state.error))",
                           timeout=600)
                st = b.evaluate("({e: smshExample.state.error, f: smshExample.state.firstFrameMs,"
                                " d: smshExample.state.decodeMs, F: smshExample.state.anim"
                                ".frameCount, V: smshExample.state.anim.vertexCount})")
                if st["e"]:
                    raise SystemExit(st["e"])
                first.append(st["f"])
                total.append(st["d"])
            out[name] = {"frames": st["F"], "vertices": st["V"],
                         "first_frame_ms": statistics.median(first),
                         "decoded_ms": statistics.median(total),
                         "first_frame_ms_all": first, "decoded_ms_all": total}
        out["console_errors"] = b.console_errors()
    finally:
        b.close()
        httpd.shutdown()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
