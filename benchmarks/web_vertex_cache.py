"""Why SMSHLoader plays a vertex cache through a frame track and not morph targets: the
memory and the draw time of both in headless Chromium (three.js r171, SwiftShader WebGL 2).

For a clip of V vertices x F frames (a grid, each vertex on a small random walk: only
the sizes matter), the page (web_vertex_cache.js) builds (a) a mesh with F - 1 morph
targets (X_f - X_0, what the glTF writer and three.js morphs do) driven by one-hot
influences, and (b) one dynamic position attribute that SMSHVertexAnimation refills per
frame. It counts the bytes three.js hands WebGL (texImage3D / texSubImage3D: the morph
texture; bufferData / bufferSubData: the vertex buffers; by wrapping the context's calls),
the JS typed arrays each keeps, and the median time of a frame change + draw (synced by a
readPixels) over 30 frames. Prints one JSON line.

    PYTHONPATH=src:tests python benchmarks/web_vertex_cache.py [--vertices 10242 --frames 175]
"""

from __future__ import annotations

import argparse
import functools
import http.server
import json
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

PAGE = Path(__file__).with_suffix(".js")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=10242)
    ap.add_argument("--frames", type=int, default=175)
    args = ap.parse_args()
    from cdp import Chromium, chromium_path

    web = ROOT / "web"

    class H(http.server.SimpleHTTPRequestHandler):
        extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map,
                          ".js": "text/javascript", ".mjs": "text/javascript"}

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            functools.partial(H, directory=str(web)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    b = Chromium(chromium_path())
    try:
        b.navigate(f"http://127.0.0.1:{httpd.server_address[1]}/example/index.html")
        b.wait_for("!!window.smshExample")
        js = PAGE.read_text().replace("__V__", str(args.vertices))
        out = b.evaluate(js.replace("__F__", str(args.frames)), timeout=600)
    finally:
        b.close()
        httpd.shutdown()
    print(json.dumps(json.loads(out)))


if __name__ == "__main__":
    main()
