"""The web example page, the three.js loader and the glTF plugin in a real headless browser
(Debian's chromium through tests/cdp.py), served over http by a local static server (ES
modules and Workers need http, not file://). Skipped where chromium, web/dist (make web),
three.js (npm install in web/) or the package are absent, outside CI; in CI they must run.

What they check: a stream opened in the example page (file input, drag and drop, ?src=)
plays; the positions read back from the geometry at the first, a middle and the last frame
equal `spectramesh decode` within 1e-6 of the bounding-box diagonal; a malformed stream
shows the decoder's class and message; the glb of `decode --embed-stream` shows the rest
pose in GLTFLoader without the plugin and plays with it; no console errors. The time to
the first frame is measured (printed with -s; docs/benchmarks.md). With
SPECTRAMESH_UPDATE_SCREENSHOT=1 the example's screenshot is written to
docs/web-example.png.
"""

from __future__ import annotations

import functools
import http.server
import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from spectramesh import codec
from spectramesh.cli.commands import main
from spectramesh.samples import synthetic

ROOT = Path(__file__).resolve().parents[1]
WEB = ROOT / "web"
NEEDED = {
    "web/dist (make web)": [WEB / "dist" / "smsh.mjs", WEB / "dist" / "smsh.wasm"],
    "three.js (cd web && npm install)": [WEB / "node_modules" / "three" / "build" /
                                         "three.module.js"],
    "the package (web/src/index.js)": [WEB / "src" / "index.js", WEB / "src" / "wasm.js"],
}
FRAMES = 30


def _missing_or_skip():
    missing = [what for what, paths in NEEDED.items() if not all(p.exists() for p in paths)]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"{', '.join(missing)} missing in CI: .ci/run builds them")
        pytest.skip(f"{', '.join(missing)} absent: the web page tests are skipped")


# ------------------------------------------------------------------------- server, browser


class _Handler(http.server.SimpleHTTPRequestHandler):
    """web/ at /, the test's files at /data/; the MIME types modules and wasm need."""

    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map,
                      ".js": "text/javascript", ".mjs": "text/javascript",
                      ".wasm": "application/wasm", ".json": "application/json",
                      ".smsh": "application/octet-stream", ".glb": "model/gltf-binary"}

    def __init__(self, *a, data: Path, **kw):
        self._data = data
        super().__init__(*a, directory=str(WEB), **kw)

    def translate_path(self, path: str) -> str:
        if path.startswith("/data/"):
            name = Path(path.split("?", 1)[0]).name
            return str(self._data / name)
        return super().translate_path(path)

    def end_headers(self):
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def log_message(self, *args):  # quiet
        pass


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    _missing_or_skip()
    data = tmp_path_factory.mktemp("web-data")
    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_Handler, data=data))
    t = threading.Thread(target=httpd.serve_forever, daemon=True)
    t.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}", data
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def browser(server):
    from cdp import chromium_for_tests

    b = chromium_for_tests(1000, 700)
    yield b
    b.close()


# ------------------------------------------------------------------------- the stream


@pytest.fixture(scope="module")
def clip(server, tmp_path_factory):
    """A 3-cluster stream in the served folder, its glb with the stream embedded, and what
    `spectramesh decode` gives for it (an .npz through the CLI)."""
    _, data = server
    V, F = synthetic.bumpy_sphere(3)
    anim = synthetic.bend_animation(V, F, frames=FRAMES)
    stream = codec.encode(anim, clusters=3, bases=60)
    (data / "clip.smsh").write_bytes(stream)
    assert main(["-q", "decode", str(data / "clip.smsh"), "-o", str(data / "clip.npz"),
                 "--engine", "python"]) == 0
    assert main(["-q", "decode", str(data / "clip.smsh"), "-o", str(data / "clip.glb"),
                 "--embed-stream", "--engine", "python"]) == 0
    with np.load(data / "clip.npz") as z:
        X = z["vertices"]
        faces = z["faces"]
    lo, hi = X.reshape(-1, 3).min(axis=0), X.reshape(-1, 3).max(axis=0)
    return {"stream": stream, "X": X, "faces": faces, "diag": float(np.linalg.norm(hi - lo)),
            "clusters": len(codec.stream_info(stream)["clusters"])}


def _open(b, url: str) -> None:
    b.navigate("about:blank")
    b.navigate(url)
    b.wait_for("window.smshExample && smshExample.state.draws > 0")


def _wait_decoded(b, timeout=60.0) -> dict:
    b.wait_for("(smshExample.state.anim && smshExample.state.anim.complete "
               "&& Number.isFinite(smshExample.state.firstFrameMs)) || smshExample.state.error",
               timeout=timeout)
    st = _state(b)
    assert st["error"] is None, st["error"]
    return st


def _state(b) -> dict:
    return b.evaluate(
        "(() => { const s = smshExample.state, a = s.anim; return {error: s.error, "
        "playing: s.playing, draws: s.draws, firstFrameMs: s.firstFrameMs, "
        "decodeMs: s.decodeMs, frames: a && a.frameCount, vertices: a && a.vertexCount, "
        "decoded: a && a.decodedCount, shown: a ? a.shownFrame : -1, "
        "label: document.getElementById('frame').textContent, "
        "stats: document.getElementById('stats').textContent}; })()")


def _frame_positions(b, f: int) -> np.ndarray:
    b.evaluate(f"smshExample.setPlaying(false), smshExample.seek({f})")
    b.wait_for(f"smshExample.state.anim.shownFrame === {f}")
    return np.asarray(b.evaluate("smshExample.positions()"), dtype=np.float64).reshape(-1, 3)


def _check_frames(b, clip) -> None:
    X, diag = clip["X"], clip["diag"]
    for f in (0, FRAMES // 2, FRAMES - 1):
        P = _frame_positions(b, f)
        err = np.abs(P - X[f]).max()
        assert err <= 1e-6 * diag, f"frame {f}: {err / diag:.3g} of the diagonal"
        assert _state(b)["label"] == f"frame {f} / {FRAMES - 1}"


def _advances(b) -> set:
    b.evaluate("smshExample.seek(0), smshExample.setPlaying(true)")
    seen, t0 = set(), time.monotonic()
    while time.monotonic() - t0 < 4.0 and len(seen) < 4:
        seen.add(_state(b)["shown"])
        time.sleep(0.1)
    return seen


def _set_file(b, path: Path) -> None:
    """Choose ``path`` in the page's file input, as a user would (CDP DOM)."""
    doc = b.send("DOM.getDocument")["root"]["nodeId"]
    node = b.send("DOM.querySelector", {"nodeId": doc, "selector": "#file"})["nodeId"]
    b.send("DOM.setFileInputFiles", {"nodeId": node, "files": [str(path)]})


# ------------------------------------------------------------------------- tests


def test_example_plays_a_chosen_file(browser, server, clip):
    base, data = server
    b = browser
    _open(b, f"{base}/example/index.html")
    assert _state(b)["frames"] is None  # nothing open yet
    _set_file(b, data / "clip.smsh")
    st = _wait_decoded(b)
    assert (st["frames"], st["vertices"]) == (FRAMES, clip["X"].shape[1])
    assert f"decoded {FRAMES} frames in" in st["stats"] and "first frame" in st["stats"]
    seen = _advances(b)
    assert len(seen) >= 3, f"playback did not advance: frames {seen}"
    faces = np.asarray(b.evaluate(
        "Array.from(smshExample.state.object.geometry.index.array)")).reshape(-1, 3)
    np.testing.assert_array_equal(faces, clip["faces"])
    _check_frames(b, clip)
    # the screenshot: the mesh drawn (not the background alone), with the bars
    b.evaluate(f"smshExample.seek({FRAMES // 2})")
    b.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    img = b.screenshot()
    mid = img[100:-100, 200:-200].astype(np.int16)
    bg = np.array([0x20, 0x23, 0x2A])
    assert (np.abs(mid - bg).max(axis=2) > 20).mean() > 0.05, "no mesh on the screen"
    if os.environ.get("SPECTRAMESH_UPDATE_SCREENSHOT"):
        from PIL import Image

        Image.fromarray(img).save(ROOT / "docs" / "web-example.png", optimize=True)
    assert b.console_errors() == []


def test_loader_load_url_and_time_to_first_frame(browser, server, clip):
    """SMSHLoader.load(url) through ?src= (FileLoader), opened still at the last frame;
    the first frame comes before the last cluster is decoded when the stream has several."""
    base, _ = server
    b = browser
    times = []
    for _ in range(3):
        _open(b, f"{base}/example/index.html?src=/data/clip.smsh&paused&frame={FRAMES - 1}")
        st = _wait_decoded(b)
        assert not st["playing"] and st["shown"] == FRAMES - 1
        times.append((st["firstFrameMs"], st["decodeMs"]))
    _check_frames(b, clip)
    first, total = (float(np.median(c)) for c in zip(*times, strict=True))
    print(f"\n[web] {FRAMES} frames x {clip['X'].shape[1]} vertices, {clip['clusters']} "
          f"clusters, {len(clip['stream'])} bytes: first frame {first:.0f} ms, all decoded "
          f"{total:.0f} ms (median of 3, chromium headless)")
    assert 0 < first <= total
    assert b.console_errors() == []


def test_drag_and_drop(browser, server, clip):
    base, _ = server
    b = browser
    _open(b, f"{base}/example/index.html")
    # a file dropped while another is opening replaces it (that decode is stopped)
    b.evaluate("smshExample.openURL('/data/clip.smsh'), 1")
    b.evaluate(
        "fetch('/data/clip.smsh').then(r => r.arrayBuffer()).then(buf => {"
        " const dt = new DataTransfer();"
        " dt.items.add(new File([buf], 'dropped.smsh'));"
        " window.dispatchEvent(new DragEvent('drop', {dataTransfer: dt, bubbles: true,"
        " cancelable: true})); return 1; })")
    _wait_decoded(b)
    assert b.evaluate("smshExample.state.name") == "dropped.smsh"
    _check_frames(b, clip)
    assert b.console_errors() == []


def test_a_malformed_stream_shows_the_decoders_message(browser, server, clip):
    base, data = server
    b = browser
    bad = bytearray(clip["stream"])
    bad = bad[: len(bad) // 2]  # truncated
    with pytest.raises(Exception) as info:
        codec.decode(bytes(bad))
    kind = type(info.value).__name__
    (data / "bad.smsh").write_bytes(bytes(bad))
    _open(b, f"{base}/example/index.html")
    _set_file(b, data / "bad.smsh")
    text = b.wait_for("smshExample.state.error", timeout=30)
    assert text.startswith(f"{kind}: ") and len(text) > len(kind) + 10, text
    assert _state(b)["frames"] is None
    assert b.console_errors() == []


def test_glb_rest_pose_without_the_plugin_and_plays_with_it(browser, server, clip):
    base, _ = server
    b = browser
    X, diag = clip["X"], clip["diag"]
    _open(b, f"{base}/example/index.html")
    # GLTFLoader alone: the plain mesh, the decoded first frame, no animation
    plain = b.evaluate(
        "import('three/addons/loaders/GLTFLoader.js').then(async ({GLTFLoader}) => {"
        " const g = await new GLTFLoader().loadAsync('/data/clip.glb');"
        " let m = null; g.scene.traverse(o => { if (o.isMesh) m = o; });"
        " return {pos: Array.from(m.geometry.attributes.position.array),"
        "  animations: g.animations.length, smsh: 'smsh' in m,"
        "  used: g.parser.json.extensionsUsed,"
        "  required: g.parser.json.extensionsRequired || []}; })", timeout=60)
    P = np.asarray(plain["pos"]).reshape(-1, 3)
    assert np.abs(P - X[0]).max() <= 1e-6 * diag
    assert plain["animations"] == 0 and not plain["smsh"]
    assert plain["used"] == ["SMSH_vertex_animation"] and plain["required"] == []
    # with the plugin (the example registers it): the stream plays on that mesh
    _open(b, f"{base}/example/index.html?src=/data/clip.glb")
    st = _wait_decoded(b)
    assert st["frames"] == FRAMES
    seen = _advances(b)
    assert len(seen) >= 3, f"playback did not advance: frames {seen}"
    _check_frames(b, clip)
    assert b.console_errors() == []


def test_loader_and_plugin_api_in_the_page(browser, server, clip):
    """The modules as a user imports them: SMSHLoader.loadAsync and an AnimationMixer
    (no example code), and the plugin's clip driving the glTF mesh through the mixer."""
    base, _ = server
    b = browser
    X, diag = clip["X"], clip["diag"]
    _open(b, f"{base}/example/index.html")
    dt = 1.0 / 30  # the synthetic clip's rate: no fps in the stream
    out = b.evaluate(
        "Promise.all([import('three'), import('/src/three/SMSHLoader.js'),"
        " import('/src/three/gltf-plugin.js'), import('three/addons/loaders/GLTFLoader.js')])"
        ".then(async ([THREE, {SMSHLoader}, {SMSHGLTFPlugin}, {GLTFLoader}]) => {"
        " const mesh = await new SMSHLoader().loadAsync('/data/clip.smsh');"
        " await mesh.smsh.decoded;"
        " const mixer = new THREE.AnimationMixer(mesh);"
        " mixer.clipAction(mesh.animations[0]).play();"
        f" mixer.update(0); mixer.update({dt} * {FRAMES // 2} + 1e-4);"
        " const a = {frame: mesh.smshFrame, pos: Array.from(mesh.geometry.attributes.position"
        ".array), duration: mesh.animations[0].duration, isMesh: mesh.isMesh,"
        " indexed: mesh.geometry.index.count};"
        " const loader = new GLTFLoader(); loader.register(p => new SMSHGLTFPlugin(p));"
        " const g = await loader.loadAsync('/data/clip.glb');"
        " const clip = g.animations.find(c => c.userData && c.userData.smsh);"
        " await clip.userData.smsh.decoded;"
        " const m2 = new THREE.AnimationMixer(g.scene); m2.clipAction(clip).play();"
        f" m2.update(0); m2.update({dt} * {FRAMES - 1} + 1e-4);"
        " let gm = null; g.scene.traverse(o => { if (o.isMesh) gm = o; });"
        " return {a, g: {frame: gm.smshFrame, pos: Array.from(gm.geometry.attributes"
        ".position.array)}}; })", timeout=60)
    a, g = out["a"], out["g"]
    assert a["isMesh"] and a["indexed"] == clip["faces"].size
    assert a["duration"] == pytest.approx(FRAMES * dt, rel=1e-6)
    assert a["frame"] == FRAMES // 2 and g["frame"] == FRAMES - 1
    for f, pos in ((FRAMES // 2, a["pos"]), (FRAMES - 1, g["pos"])):
        P = np.asarray(pos).reshape(-1, 3)
        assert np.abs(P - X[f]).max() <= 1e-6 * diag
    assert b.console_errors() == []


def test_served_page_fetches_nothing_outside_the_package(browser, server, clip):
    """Every request of the example (with a stream open) is to the local server, under
    web/ (the import map's three.js, the decoder's wasm, the modules) or the test data."""
    base, _ = server
    b = browser
    b.send("Network.enable")
    _open(b, f"{base}/example/index.html?src=/data/clip.smsh")
    _wait_decoded(b)
    urls = [p["request"]["url"] for m, p in list(b._all_events)
            if m == "Network.requestWillBeSent"]
    b.send("Network.disable")
    assert urls, "no request seen"
    outside = [u for u in urls if not u.startswith(base + "/") and not u.startswith("data:")
               and not u.startswith("blob:")]
    assert outside == [], outside
    assert any(u.endswith("/dist/smsh.wasm") for u in urls)
    assert any(u.endswith("/node_modules/three/build/three.module.js") for u in urls)
    json.dumps(urls)


def test_plugin_refuses_a_stream_of_another_mesh(browser, server, clip):
    """A primitive whose vertex count is not its stream's fails the load, with a message
    the page shows (no hang, nothing uncaught)."""
    from spectramesh.io.gltf import write_gltf

    base, data = server
    other = codec.decode((ROOT / "tests" / "fixtures" / "v1_1_auto.smsh").read_bytes(),
                         frames=slice(0, 1))
    write_gltf(data / "wrong.glb", other, embed_stream=clip["stream"])
    b = browser
    _open(b, f"{base}/example/index.html?src=/data/wrong.glb")
    text = b.wait_for("smshExample.state.error", timeout=60)
    V = clip["X"].shape[1]
    assert f"has {other.n_vertices} vertices, its stream {V}" in text, text
    assert _state(b)["frames"] is None
    assert b.console_errors() == []
