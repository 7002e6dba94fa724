"""Tests of the HTML report: its numbers, its data, its size budget, the CLI, and the page
itself in a real headless browser (Debian's chromium; skipped where it is absent, outside
CI), decoding the stream in the page with libsmsh in WebAssembly (`make web`; the tests
that need it skip without it, outside CI)."""

from __future__ import annotations

import base64
import csv
import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

import spectramesh
from spectramesh import codec, htmlreport, metrics
from spectramesh.cli.commands import main
from spectramesh.codec import ParsedStream
from spectramesh.errors import InconsistentFramesError, OutputExistsError, UsageError
from spectramesh.htmlreport import frame_bits, plan_frames, report, report_data, wasm
from spectramesh.htmlreport.player import b64_len, map_levels
from spectramesh.htmlreport.view import guess_up
from spectramesh.htmlreport.wasm import find_decoder
from spectramesh.samples import synthetic


@pytest.fixture(scope="module")
def decoder():
    """The WebAssembly decoder the report inlines (`make web`)."""
    dec, why = find_decoder()
    if dec is None:
        if os.environ.get("CI"):
            pytest.fail(f"the WebAssembly decoder is missing in CI ({why}): .ci/run runs "
                        "`make web` before the tests")
        pytest.skip(f"no WebAssembly decoder ({why}): `make web` builds it")
    return dec


@pytest.fixture(scope="module")
def anim():
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=16)


@pytest.fixture(scope="module")
def stream(anim) -> bytes:
    return codec.encode(anim, clusters=2, bases=40)


@pytest.fixture(scope="module")
def page(anim, stream, decoder, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "report.html"
    assert report(anim, stream, out, encode_seconds=1.25).decoded_in_page
    return out


@pytest.fixture(scope="module")
def embedded_page(anim, stream, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "embedded.html"
    assert not report(anim, stream, out, decode_in_page=False).decoded_in_page
    return out


def page_data(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    m = re.search(r'<script id="sm-data" type="application/json">(.*?)</script>', text, re.S)
    return json.loads(m.group(1))


def page_blob(path: Path, name: str) -> str:
    """The base64 text of the page's ``sm-stream``, ``sm-wasm`` or ``sm-glue`` element."""
    text = path.read_text(encoding="utf-8")
    m = re.search(rf'<script id="sm-{name}" type="application/octet-stream">(.*?)</script>',
                  text, re.S)
    return m.group(1)


def b64(text: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype=dtype)


# ------------------------------------------------------------------------- numbers, data


def test_figures_are_the_metrics(anim, stream):
    d = report_data(anim, stream)
    dec = codec.decode(stream)
    A, B = anim.vertices, dec.vertices
    assert d.figures["kg"] == pytest.approx(metrics.kg_error(A, B), rel=1e-12)
    lr, lr_rel = metrics.lr_errors(A, B, anim.faces)
    assert d.figures["lr"] == pytest.approx(lr, rel=1e-12)
    assert d.figures["lr_rel"] == pytest.approx(lr_rel, rel=1e-12)
    assert d.figures["sted"] == pytest.approx(metrics.sted(A, B, anim.faces), rel=1e-12)
    assert d.figures["rms_bbox"] == pytest.approx(metrics.rms_bbox(A, B), rel=1e-12)
    assert d.figures["decode_s"] > 0 and d.figures["encode_s"] is None
    np.testing.assert_allclose(d.series["lr"], metrics.lr_per_frame(A, B, anim.faces))
    # The LR map is each vertex's energy in % of its frame's mean vertex edge energy: its
    # mean over vertices and frames is LR_rel when every frame has the same edge energy,
    # and its frame means are each frame's LR_rel.
    for f in (0, 7):
        one = metrics.lr_rel(A[f:f + 1], B[f:f + 1], anim.faces)
        assert d.maps["lr"][f].mean() == pytest.approx(one, rel=1e-9)
    dist = np.linalg.norm(A - B, axis=2) * 100.0 / metrics.bbox_diagonal(A)
    np.testing.assert_allclose(d.maps["distance"], dist)


def test_frame_bits_add_up_and_go_to_key_frames(stream):
    s = ParsedStream(stream)
    bits = frame_bits(s, len(stream))
    total = sum(b.sum() for b in bits.values())
    assert total == pytest.approx(8 * len(stream), rel=1e-12)
    keys = [c.key_frame for c in s.clusters if c.key_frame >= 0]
    assert keys
    assert all(bits["key-frames"][k] > 0 for k in keys)
    others = np.setdiff1d(np.arange(s.params.n_frames), keys)
    assert np.all(bits["key-frames"][others] == 0)
    # A key frame's coefficients are not coded: none are attributed to it.
    assert all(bits["coefficients"][k] == 0 for k in keys)
    for c, j in zip(s.clusters, range(len(s.clusters)), strict=True):
        coef = len(s.section(codec.decoder.SectionTag.COEFFICIENTS, j)[0])
        assert bits["coefficients"][c.frames].sum() == pytest.approx(8 * coef)


def test_player_data_is_the_original_and_the_stream(anim, stream, decoder, page):
    D = page_data(page)
    V, S = anim.n_vertices, len(D["frames"])
    assert D["frames"] == list(range(anim.n_frames)) and D["stride"] == 1
    assert D["decoder"] == "page" and "decoded" not in D  # no decoded positions
    np.testing.assert_array_equal(b64(D["faces"], "<u4").reshape(-1, 3), anim.faces)
    q = b64(D["original"], "<u2").reshape(S, V, 3)
    P = np.asarray(D["origin"]) + q * D["step"]
    assert np.abs(P - anim.vertices).max() <= 0.5 * D["step"] * (1 + 1e-9)
    assert D["step"] * 65535 == pytest.approx(np.ptp(anim.vertices, axis=(0, 1)).max())
    assert D["labels_all"] == ParsedStream(stream).labels.tolist()
    # the decoded side: the stream itself and the decoder, byte for byte
    assert base64.b64decode(page_blob(page, "stream")) == stream
    assert base64.b64decode(page_blob(page, "wasm")) == decoder.wasm
    glue = base64.b64decode(page_blob(page, "glue")).decode("utf-8")
    assert glue == decoder.script and "import.meta" not in glue and "export default" not in glue
    lo, hi = anim.vertices.min(axis=(0, 1)), anim.vertices.max(axis=(0, 1))
    np.testing.assert_allclose(D["bbox"], [lo, hi])  # the box of every frame


def test_embedded_positions_decode_to_the_animations(anim, stream, embedded_page):
    D = page_data(embedded_page)
    dec = codec.decode(stream)
    V, S = anim.n_vertices, len(D["frames"])
    assert D["decoder"] == "embedded" and page_blob(embedded_page, "stream") == ""
    assert page_blob(embedded_page, "wasm") == "" and "labels_all" not in D
    for key, X in (("original", anim.vertices), ("decoded", dec.vertices)):
        q = b64(D[key], "<u2").reshape(S, V, 3)
        P = np.asarray(D["origin"]) + q * D["step"]
        assert np.abs(P - X).max() <= 0.5 * D["step"] * (1 + 1e-9)
    assert D["step"] * 65535 == pytest.approx(
        np.ptp(np.concatenate([anim.vertices, dec.vertices]), axis=(0, 1)).max())
    text = embedded_page.read_text(encoding="utf-8")
    assert 'id="decoder-note"' in text and "decode_in_page=False" in text


def test_maps_are_the_error_maps(anim, stream, page):
    D = page_data(page)
    V, S = anim.n_vertices, len(D["frames"])
    d = report_data(anim, stream)
    for m in D["maps"]:
        levels = b64(m["data"], "u1").reshape(S, V)
        want, vmax = map_levels(d.maps[m["key"]])
        assert m["vmax"] == pytest.approx(vmax)
        np.testing.assert_array_equal(levels, want)
        assert 0 < m["vmax"] <= m["max"]
        assert levels.max() == 255  # the scale's top is reached (values above are clamped)


def test_map_levels_scale():
    v = np.linspace(0.0, 1.0, 1001)
    levels, vmax = map_levels(v)
    assert vmax == pytest.approx(0.995)
    assert levels[0] == 0 and levels[-1] == 255 and levels[500] == round(255 * 0.5 / 0.995)
    zero, vmax0 = map_levels(np.zeros(10))  # a lossless stream: no error anywhere
    assert vmax0 == 1.0 and not zero.any()


def test_page_is_self_contained(page):
    text = page.read_text(encoding="utf-8")
    assert text.startswith("<!doctype html>")
    # nothing fetched from anywhere: no external script, style, image, font or link
    assert not re.search(r'\b(src|href)\s*=\s*"(?!#)', text)
    assert "@import" not in text and "url(" not in text.replace("url(#", "")
    for needle in ("KG", "LR_rel", "STED", "bpvf", "COEFFICIENTS", "chart-errors",
                   "chart-bits", "chart-clusters", "1.25 s", 'id="scrub"', "All 16 frames"):
        assert needle in text, needle
    assert "chart-rd" not in text  # no rd.csv given
    # every chart is inline SVG with its frame-axis mapping
    assert text.count('class="sm-svg"') == 3
    assert len(re.findall(r'class="sm-plot" id="chart-\w+" data-f0="0" data-f1="15"', text)) == 3


def test_budget_subsamples_the_player(anim, stream, tmp_path):
    full = tmp_path / "full.html"
    report(anim, stream, full)
    D = page_data(full)
    meshes = 1 if D["decoder"] == "page" else 2
    per_frame = plan_frames(anim.n_frames, anim.n_vertices, anim.n_faces, 10**9,
                            meshes=meshes).bytes_per_frame
    budget = full.stat().st_size - 6 * per_frame  # room for about 10 of the 16 frames
    small = tmp_path / "small.html"
    res = report(anim, stream, small, budget_mb=budget / 1e6)
    assert res.bytes == small.stat().st_size <= budget
    assert res.stride == 2 and res.frames_shown == 8
    D = page_data(small)
    assert D["frames"] == list(range(0, 16, 2)) and D["stride"] == 2
    text = small.read_text(encoding="utf-8")
    assert "every 2nd frame, 8 of 16" in text
    with pytest.raises(UsageError, match="budget"):
        report(anim, stream, tmp_path / "tiny.html", budget_mb=0.05)
    assert not (tmp_path / "tiny.html").exists()


def test_wrong_original_and_existing_output(anim, stream, page, tmp_path):
    other = synthetic.bend_animation(*synthetic.bumpy_sphere(1), frames=16)
    with pytest.raises(InconsistentFramesError, match="same options"):
        report(other, stream, tmp_path / "x.html")
    with pytest.raises(OutputExistsError):
        report(anim, stream, page)
    assert not (tmp_path / "x.html").exists()


def write_rd_csv(path: Path, anim, rows) -> None:
    from spectramesh.bench.rd import COLUMNS

    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for seq, codec_name, bpvf, kg in rows:
            w.writerow({"sequence": seq, "codec": codec_name, "params": "{}", "bytes": 1000,
                        "bpvf": bpvf, "kg": kg, "lr": kg * 3, "lr_rel": kg / 10,
                        "sted": kg / 20, "frames": anim.n_frames,
                        "vertices": anim.n_vertices, "error": ""})


@pytest.mark.filterwarnings("error::spectramesh.htmlreport.DecoderMissingWarning")
def test_rd_chart(anim, stream, tmp_path):
    rd = tmp_path / "rd.csv"
    write_rd_csv(rd, anim, [("bend", "spectramesh", 2.0, 1.0), ("bend", "spectramesh", 4.0, 0.4),
                            ("bend", "draco", 6.0, 0.5), ("bend", "draco", 12.0, 0.1)])
    out = tmp_path / "rd.html"
    spectramesh.report(anim, stream, out, rd=rd)
    text = out.read_text(encoding="utf-8")
    assert 'id="chart-rd"' in text and "this stream" in text and "Draco" in text
    with pytest.raises(UsageError, match="no sequence 'walk'"):
        report(anim, stream, tmp_path / "y.html", rd=rd, rd_sequence="walk")
    write_rd_csv(rd, anim, [("a", "draco", 6.0, 0.5), ("b", "draco", 6.0, 0.5)])
    with pytest.raises(UsageError, match="several sequences"):
        report(anim, stream, tmp_path / "y.html", rd=rd)
    report(anim, stream, tmp_path / "y.html", rd=rd, rd_sequence="b")


@pytest.mark.filterwarnings("error::spectramesh.htmlreport.DecoderMissingWarning")
def test_cli_report(anim, stream, decoder, tmp_path, capsys):
    from spectramesh import io

    src = tmp_path / "bend.npz"
    io.write(src, anim)
    s = tmp_path / "bend.smsh"
    s.write_bytes(stream)
    out = tmp_path / "r.html"
    assert main(["report", str(src), str(s), "-o", str(out), "--encode-seconds", "2"]) == 0
    err = capsys.readouterr().err
    assert str(out) in err and "all 16 frames in the player (decoded in the page" in err
    D = page_data(out)
    assert D["n_frames"] == 16 and D["decoder"] == "page"
    out2 = tmp_path / "r2.html"
    assert main(["report", str(src), str(s), "-o", str(out2), "--embed-positions",
                 "--up", "z"]) == 0
    assert "(positions embedded, up +Z)" in capsys.readouterr().err
    D2 = page_data(out2)
    assert D2["decoder"] == "embedded" and D2["up"] == "z"
    assert "2 s" in out.read_text(encoding="utf-8")
    assert main(["report", str(src), str(s), "-o", str(out)]) == 2  # exists
    bad = tmp_path / "bad.smsh"
    bad.write_bytes(stream[:-7])
    assert main(["report", str(src), str(bad), "-o", str(tmp_path / "b.html")]) == 4
    assert main(["report", str(src), str(tmp_path / "none.smsh"), "-o",
                 str(tmp_path / "b.html")]) == 3
    assert main(["report", str(src), str(s), "-o", str(tmp_path / "b.html"), "--bits",
                 "20"]) == 2
    assert not (tmp_path / "b.html").exists()


def test_without_the_decoder_the_report_embeds_positions(anim, stream, tmp_path,
                                                        monkeypatch):
    monkeypatch.setattr(wasm, "decoder_dirs", lambda: [tmp_path / "nowhere"])
    out = tmp_path / "r.html"
    with pytest.warns(htmlreport.DecoderMissingWarning, match="make web"):
        res = report(anim, stream, out)
    assert not res.decoded_in_page
    D = page_data(out)
    assert D["decoder"] == "embedded" and "decoded" in D
    text = out.read_text(encoding="utf-8")
    assert 'id="decoder-note"' in text and "not found" in text and "make web" in text
    with pytest.raises(UsageError, match="cannot decode in the page"):
        report(anim, stream, tmp_path / "x.html", decode_in_page=True)
    assert not (tmp_path / "x.html").exists()


def test_a_small_budget_embeds_positions(anim, stream, decoder, tmp_path):
    # the decoder alone is about a megabyte: under that, the positions are embedded
    budget = 0.6
    with pytest.warns(htmlreport.DecoderMissingWarning, match="do not fit the size budget"):
        res = report(anim, stream, tmp_path / "r.html", budget_mb=budget)
    assert not res.decoded_in_page and res.bytes <= budget * 1e6
    with pytest.raises(UsageError, match="budget"):
        report(anim, stream, tmp_path / "y.html", budget_mb=budget, decode_in_page=True)


def test_classic_script():
    module = ('var createSmsh = (() => { var _scriptDir = import.meta.url; return 1; })();\n'
              'export default createSmsh;new URL("smsh.wasm",import.meta.url)')
    script = wasm.classic_script(module)
    assert "import.meta" not in script and "export" not in script
    assert "var createSmsh" in script
    for bad in ("var x = 1;", module + "\nexport default createSmsh;",
                module + "\nimport x from './y.js';"):
        with pytest.raises(wasm.DecoderShapeError):
            wasm.classic_script(bad)


def z_up(anim):
    """The animation turned from +Y up to +Z up (x, y, z) -> (x, -z, y)."""
    from spectramesh.animation import Animation

    X = anim.vertices
    return Animation(np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1), anim.faces,
                     fps=anim.fps, name=(anim.name or "clip") + "-zup")


@pytest.fixture(scope="module")
def fox():
    from spectramesh import io
    from spectramesh.samples import sample_path

    return io.read(sample_path(), animation="Walk", fps=30.0, weld=True)


def test_guess_up_on_the_fox(fox):
    # The Fox is longer (z) than tall (y): "the tallest axis" would be wrong.
    assert np.ptp(fox.vertices[..., 2]) > np.ptp(fox.vertices[..., 1])
    g = guess_up(fox.vertices, fox.faces)
    assert g.axis == "y" and g.pieces["y"] > g.pieces["z"], g
    g = guess_up(z_up(fox).vertices, fox.faces)
    assert g.axis == "z" and g.pieces["z"] > g.pieces["y"], g
    # No feet (a sphere): the taller axis, +Y between equals.
    V, F = synthetic.icosphere(3)
    assert guess_up(V[None], F).axis == "y"
    assert guess_up((V * [1, 1, 2])[None], F).axis == "z"
    assert guess_up((V * [1, 2, 1])[None], F).axis == "y"


REAL = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.mark.data
@pytest.mark.parametrize("name", ["cesium_man/cesium_man.npz", "fox/fox_run.npz",
                                  "fox/fox_survey.npz", "horse_gallop/horse_gallop.npz",
                                  "jump/jump.npz", "samba/samba.npz"])
def test_guess_up_on_real_clips(name):
    path = REAL / name
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    z = np.load(path)
    X, F = z["vertices"].astype(np.float64), z["faces"]
    assert guess_up(X, F).axis == "y"
    assert guess_up(np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1), F).axis == "z"


def test_report_guesses_up_unless_told(fox, tmp_path):
    zf = z_up(fox)
    data = codec.encode(zf, clusters=1, bases=30)
    res = report(zf, data, tmp_path / "a.html")
    D = page_data(tmp_path / "a.html")
    assert res.up == D["up"] == "z" and D["up_reason"].startswith("+Z guessed")
    res = report(zf, data, tmp_path / "b.html", up="y")
    assert res.up == page_data(tmp_path / "b.html")["up"] == "y"


# ------------------------------------------------------------------------- in a browser


@pytest.fixture(scope="module")
def browser():
    from cdp import chromium_for_tests

    b = chromium_for_tests(1100, 900)
    yield b
    b.close()


def _state(b) -> dict:
    return b.evaluate("({frame: spectrameshPlayer.frame, playing: spectrameshPlayer.playing, "
                      "map: spectrameshPlayer.map, draws: spectrameshPlayer.draws, "
                      "webgl: spectrameshPlayer.webgl, "
                      "label: document.getElementById('frame-label').textContent})")


def _open(b, url: str, decoded: bool = True) -> None:
    """Open ``url`` afresh (from another page: a fragment alone would not reload); with
    ``decoded``, wait until the page has decoded the stream (or failed to)."""
    b.navigate("about:blank")
    b.navigate(url)
    b.wait_for("window.spectrameshPlayer && spectrameshPlayer.draws > 0")
    if decoded:
        b.wait_for("spectrameshPlayer.decode.done || spectrameshPlayer.decode.error",
                   timeout=180.0)
    # the player and its controls in view, for clicks and screenshots
    b.evaluate("document.getElementById('player-section').scrollIntoView()")


def _settle(b, frames: int = 3) -> None:
    """Let the page draw what it was told to (a few animation frames)."""
    b.evaluate(f"new Promise(r => {{ let k = {frames}; const f = () => --k ? "
               "requestAnimationFrame(f) : r(1); requestAnimationFrame(f); })")


def _rect(b, element_id: str) -> list[float]:
    return b.evaluate(f"(() => {{ const r = document.getElementById('{element_id}')"
                      ".getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()")


def _player_halves(b, img):
    """The left and right halves of the player's canvas in a screenshot, ``int16``, with
    the overlays (labels, legend) masked out as -1."""
    x, y, w, h = (int(round(v)) for v in _rect(b, "view"))
    P = img.astype(np.int16).copy()
    overlays = b.evaluate(
        "[...document.querySelectorAll('.vlabel, #legend')].filter(e => !e.hidden)"
        ".map(e => { const r = e.getBoundingClientRect(); "
        "return [r.left, r.top, r.right, r.bottom]; })")
    for r in overlays:
        x0, y0, x1, y1 = (int(round(v)) for v in r)
        P[max(0, y0 - 2):y1 + 2, max(0, x0 - 2):x1 + 2] = -1
    P = P[y + 2:y + h - 2, x + 2:x + w - 2]
    half = P.shape[1] // 2
    return P[:, :half - 2], P[:, half + 2:]


def _drawn(part) -> np.ndarray:
    """Mask of the pixels that differ from the background (the colour of the corners)."""
    bg = np.median(np.concatenate([part[-6:, :6].reshape(-1, 3),
                                   part[-6:, -6:].reshape(-1, 3)]), axis=0)
    return (part >= 0).all(axis=2) & (np.abs(part - bg).max(axis=2) > 12)


def _changed(a, b) -> np.ndarray:
    return (a >= 0).all(axis=2) & (b >= 0).all(axis=2) & (np.abs(a - b).max(axis=2) > 12)


def test_page_in_browser(browser, page):
    url = page.resolve().as_uri()
    b = browser
    # Opens playing, like a GIF, and loops.
    _open(b, url)
    s0 = _state(b)
    assert s0["webgl"] and s0["playing"]
    t0 = time.monotonic()
    seen = {s0["frame"]}
    while time.monotonic() - t0 < 3.0 and len(seen) < 4:
        time.sleep(0.15)
        seen.add(_state(b)["frame"])
    assert len(seen) >= 3, f"the player did not advance: frames {seen}"

    # #frame=N&paused opens still at frame N.
    _open(b, url + "#frame=5&paused")
    s = _state(b)
    assert (s["frame"], s["playing"]) == (5, False)
    assert s["label"].startswith("frame 5 / 15")
    time.sleep(0.5)
    assert _state(b)["frame"] == 5

    # The screenshot is not blank and shows both meshes.
    _settle(b)
    plain = b.screenshot()
    left, right = _player_halves(b, plain)
    assert plain.std() > 5
    assert _drawn(left).mean() > 0.02, "no mesh drawn in the left half"
    assert _drawn(right).mean() > 0.02, "no mesh drawn in the right half"

    # The scrub bar: a click three quarters along goes to about frame 11.
    rect = _rect(b, "scrub")
    b.click(rect[0] + 0.75 * rect[2], rect[1] + rect[3] / 2)
    s = _state(b)
    assert 9 <= s["frame"] <= 13 and not s["playing"], s
    assert s["label"].startswith(f"frame {s['frame']} / 15")
    assert b.evaluate("location.hash") == f"#frame={s['frame']}&paused"

    # The play button starts it again from there.
    btn = _rect(b, "play")
    b.click(btn[0] + btn[2] / 2, btn[1] + btn[3] / 2)
    assert _state(b)["playing"]
    b.wait_for(f"spectrameshPlayer.frame !== {s['frame']}", timeout=5.0)

    # The colour map changes the decoded mesh's pixels, and only those; its legend shows.
    _open(b, url + "#frame=5&paused")
    _settle(b)
    before = b.screenshot()
    b.evaluate("(() => { const m = document.getElementById('map'); m.value = 'distance'; "
               "m.dispatchEvent(new Event('change')); })()")
    _settle(b)
    after = b.screenshot()
    assert _state(b)["map"] == "distance"
    assert b.evaluate("!document.getElementById('legend').hidden")
    l0, r0 = _player_halves(b, before)
    l1, r1 = _player_halves(b, after)
    mesh = _drawn(r0)
    changed = _changed(r0, r1)[mesh].mean()  # of the decoded mesh's pixels
    assert changed > 0.3, f"the colour map changed {changed:.3f} of the decoded mesh's pixels"
    assert not _changed(l0, l1).any()  # the original is not coloured
    assert not (_changed(r0, r1) & ~_drawn(r1) & ~mesh).any()  # nor the background
    # ... and the fragment chooses it too
    _open(b, url + "#frame=5&paused&map=lr")
    assert _state(b)["map"] == "lr"

    # What is drawn follows the frame, in both halves (a fragment change seeks too).
    b.evaluate("location.hash = 'frame=12&paused&map=none'")
    b.wait_for("spectrameshPlayer.frame === 12")
    _settle(b)
    l2, r2 = _player_halves(b, b.screenshot())
    assert _changed(l0, l2).mean() > 0.01 and _changed(r0, r2).mean() > 0.01

    assert b.console_errors() == []


def _decoded_frames(b, anim, decoded, frames) -> None:
    """The page's decoded positions of ``frames`` are the Python decoder's, within 1e-6 of
    the diagonal (float32 rounding)."""
    tol = 1e-6 * metrics.bbox_diagonal(anim.vertices)
    for f in frames:
        got = b.evaluate(f"spectrameshPlayer.decodedFrame({f})")
        assert got is not None, f"frame {f} is not decoded in the page"
        P = np.asarray(got, dtype=np.float64).reshape(-1, 3)
        err = np.abs(P - decoded.vertices[f]).max()
        assert err <= tol, f"frame {f}: {err:.3g} from the Python decode (tolerance {tol:.3g})"


def test_page_decodes_the_stream(browser, page, anim, stream):
    b = browser
    _open(b, page.resolve().as_uri() + "#frame=0&paused")
    st = b.evaluate("spectrameshPlayer.decode")
    assert st["error"] is None and st["done"] and st["mode"] == "worker", st
    assert st["framesReady"] == st["total"] == anim.n_frames
    assert 0 < st["startedMs"] <= st["postedMs"] <= st["firstFramesMs"] <= st["totalMs"]
    _decoded_frames(b, anim, codec.decode(stream), (0, 8, 15))
    assert b.evaluate("document.getElementById('decoded-label').textContent").startswith(
        "decoded in the page (16 frames")
    assert b.evaluate("document.getElementById('decode-status').hidden")
    assert b.console_errors() == []


def test_page_decodes_on_the_main_thread_without_workers(browser, page, anim, stream):
    b = browser
    script = b.send("Page.addScriptToEvaluateOnNewDocument", {
        "source": "window.Worker = function () { throw new Error('no Worker here'); };"})
    try:
        _open(b, page.resolve().as_uri() + "#frame=3&paused")
        st = b.evaluate("spectrameshPlayer.decode")
        assert st["mode"] == "main" and st["done"] and st["error"] is None, st
        _decoded_frames(b, anim, codec.decode(stream), (0, 15))
        assert b.evaluate("spectrameshPlayer.decodedDrawn")
    finally:
        b.send("Page.removeScriptToEvaluateOnNewDocument", {"identifier": script["identifier"]})
    assert b.console_errors() == []


def test_page_shows_the_decoders_error(browser, page, stream, tmp_path):
    bad = bytearray(stream)
    bad[len(bad) // 2] ^= 0x5A
    text = page.read_text(encoding="utf-8").replace(
        base64.b64encode(stream).decode("ascii"), base64.b64encode(bytes(bad)).decode("ascii"))
    out = tmp_path / "bad.html"
    out.write_text(text, encoding="utf-8")
    b = browser
    _open(b, out.resolve().as_uri() + "#frame=2&paused")
    st = b.evaluate("spectrameshPlayer.decode")
    assert st["error"] is not None and not st["done"] and st["framesReady"] == 0, st
    try:
        codec.decode(bytes(bad))
        want = None
    except spectramesh.errors.FormatError as exc:
        want = type(exc).__name__
    assert st["error"]["kind"] == want  # the Python decoder's class for the same defect
    assert st["error"]["message"]
    shown = b.evaluate("(() => { const e = document.getElementById('decode-status'); "
                       "return e.hidden ? null : e.textContent; })()")
    assert shown and f"{want}: {st['error']['message']}" in shown
    assert not b.evaluate("spectrameshPlayer.decodedDrawn")
    assert b.console_errors() == []  # shown on the page, not thrown


def _framing(b) -> float:
    """The box of every frame is in view: return how much of the half-view its farthest
    corner reaches (1: the edge)."""
    ndc = np.asarray(b.evaluate("spectrameshPlayer.bboxNDC()"))
    assert (ndc[:, 2] > 0).all(), "a corner of the box is behind the camera"
    reach = float(np.abs(ndc[:, :2]).max())
    assert reach <= 1.0 + 1e-6, f"the box of every frame is not in view: {reach:.3f}"
    return reach


def _mesh_box(part) -> tuple[float, float, float, float]:
    """Centre (x, y) and size (w, h) of the drawn pixels, in fractions of ``part``."""
    ys, xs = np.nonzero(_drawn(part))
    h, w = part.shape[:2]
    return ((xs.min() + xs.max()) / 2 / w, (ys.min() + ys.max()) / 2 / h,
            (xs.max() - xs.min()) / w, (ys.max() - ys.min()) / h)


def test_zup_clip_opens_upright_and_framed(browser, fox, decoder, tmp_path):
    zf = z_up(fox)
    data = codec.encode(zf, clusters=1, bases=30)
    shots = {}
    for name, clip, up in (("yup", fox, "y"), ("zup", zf, "z")):
        out = tmp_path / f"{name}.html"
        res = report(clip, data if name == "zup" else codec.encode(fox, clusters=1, bases=30),
                     out)
        assert res.up == up
        b = browser
        _open(b, out.resolve().as_uri() + "#frame=0&paused")
        assert b.evaluate("spectrameshPlayer.up") == up
        assert b.evaluate("document.getElementById('up').value") == up
        assert _framing(b) >= 0.85  # the box fills the view (FILL = 0.9 at its widest)
        _settle(b)
        shots[name] = _player_halves(b, b.screenshot())
        for part in shots[name]:
            cx, cy, w, h = _mesh_box(part)
            assert abs(cx - 0.5) < 0.15 and abs(cy - 0.5) < 0.2, (name, cx, cy)
            assert max(w, h) > 0.4, (name, w, h)  # not small
    # Z-up opens as the same clip Y-up does: the same picture.
    for a, z in zip(shots["yup"], shots["zup"], strict=True):
        assert _changed(a, z).mean() < 0.02
    assert browser.console_errors() == []


# ------------------------------------------------------------------ 10k vertices x 175 frames


@pytest.fixture(scope="module")
def big(decoder, tmp_path_factory):
    """A 10,242-vertex sphere bending over 175 frames, its stream and its report."""
    V, F = synthetic.bumpy_sphere(5)
    anim = synthetic.bend_animation(V, F, frames=175)
    data = codec.encode(anim, clusters=2, bases=40)
    dec = codec.decode(data)
    out = tmp_path_factory.mktemp("big") / "big.html"
    res = report(anim, data, out, decoded=dec)
    return anim, data, dec, out, res


@pytest.mark.slow
def test_big_report_carries_the_stream_not_positions(big, decoder):
    anim, data, dec, out, res = big
    assert (anim.n_vertices, anim.n_frames) == (10242, 175)
    assert res.decoded_in_page and res.stride == 1 and res.frames_shown == 175
    D = page_data(out)
    assert D["decoder"] == "page" and "decoded" not in D
    assert base64.b64decode(page_blob(out, "stream")) == data
    # The decoded side's bytes in the page: the stream's and the decoder's (base64).
    side = sum(len(page_blob(out, k)) for k in ("stream", "wasm", "glue"))
    assert side == b64_len(len(data)) + b64_len(len(decoder.wasm)) + b64_len(
        len(decoder.script.encode("utf-8")))
    assert side < 1.34 * (len(data) + decoder.nbytes) + 8
    # Everything else is the original's side (quantised positions, error maps, faces)
    # and the page itself: no room for decoded positions (they would be 10.7 MB at 16
    # bits, 21.5 MB as float32).
    original = len(D["original"]) + sum(len(m["data"]) for m in D["maps"]) + len(D["faces"])
    rest = res.bytes - side - original
    assert 0 < rest < 1_000_000, rest
    assert 2 * 3 * anim.n_vertices * anim.n_frames > 10 * rest


@pytest.mark.slow
def test_big_report_shows_every_frame(browser, big):
    anim, data, dec, out, res = big
    b = browser
    # the main thread's long tasks (over 50 ms), to see that it stays free while decoding
    watch = b.send("Page.addScriptToEvaluateOnNewDocument", {"source": (
        "window.smLongTasks = []; new PerformanceObserver((l) => { for (const e of "
        "l.getEntries()) smLongTasks.push([e.startTime, e.duration]); })"
        ".observe({type: 'longtask', buffered: true});")})
    try:
        _open(b, out.resolve().as_uri() + "#frame=0&paused")
    finally:
        b.send("Page.removeScriptToEvaluateOnNewDocument", {"identifier": watch["identifier"]})
    st = b.evaluate("spectrameshPlayer.decode")
    assert st["done"] and st["error"] is None and st["framesReady"] == 175, st
    assert st["mode"] == "worker"
    # While the worker decodes, the page answers: no long task on its main thread after
    # the first frame (which came 10 s into decoding on a busy 2-core machine).
    tasks = b.evaluate("smLongTasks")
    assert any(t < st["postedMs"] for t, _ in tasks)  # the observer saw the page's set-up
    busy = [d for t, d in tasks if t > st["firstFramesMs"]]
    assert max(busy, default=0) < 500, busy
    assert b.evaluate("spectrameshPlayer.frames.length") == 175
    _decoded_frames(b, anim, dec, (0, 87, 174))
    for f in (0, 87, 174):  # each is drawn, and the scrub bar reaches it
        b.evaluate(f"location.hash = 'frame={f}&paused'")
        b.wait_for(f"spectrameshPlayer.frame === {f}")
        _settle(b)
        assert b.evaluate("spectrameshPlayer.decodedDrawn")
        left, right = _player_halves(b, b.screenshot())
        assert _drawn(right).mean() > 0.02
    assert b.console_errors() == []
    print(f"\n10k x 175 in Chromium, ms since the navigation: script {st['startedMs']:.0f}, "
          f"decoder started {st['postedMs']:.0f}, first frame {st['firstFramesMs']:.0f}, all "
          f"{st['totalMs']:.0f}; page {res.bytes / 1e6:.2f} MB")


@pytest.mark.slow
def test_page_decodes_a_ghost_stream(browser, decoder, tmp_path):
    from spectramesh.codec.ghost import is_ghost_stream

    anim = synthetic.bend_animation(*synthetic.bumpy_sphere(4), frames=12)
    data = codec.encode(anim, ghost=600, clusters=1)
    assert is_ghost_stream(data)
    out = tmp_path / "ghost.html"
    assert report(anim, data, out).decoded_in_page
    b = browser
    _open(b, out.resolve().as_uri() + "#frame=0&paused")
    st = b.evaluate("spectrameshPlayer.decode")
    assert st["done"] and st["error"] is None, st
    _decoded_frames(b, anim, codec.decode(data), (0, 6, 11))
    assert b.console_errors() == []


def test_subsampled_original_beside_every_decoded_frame(browser, anim, stream, page, tmp_path):
    per_frame = plan_frames(anim.n_frames, anim.n_vertices, anim.n_faces, 10**9,
                            meshes=1).bytes_per_frame
    out = tmp_path / "strided.html"
    res = report(anim, stream, out, budget_mb=(page.stat().st_size - 6 * per_frame) / 1e6)
    assert res.decoded_in_page and res.stride == 2 and res.frames_shown == 8
    assert "the decoded side and the charts have all of them" in out.read_text("utf-8")
    b = browser
    _open(b, out.resolve().as_uri() + "#frame=3&paused")
    assert b.evaluate("spectrameshPlayer.frames.length") == 16  # every decoded frame
    assert b.evaluate("spectrameshPlayer.originalFrames") == list(range(0, 16, 2))
    s = _state(b)
    assert s["frame"] == 3 and "original at frame 2" in s["label"], s
    _decoded_frames(b, anim, codec.decode(stream), (3,))
    b.evaluate("location.hash = 'frame=4&paused'")
    b.wait_for("spectrameshPlayer.frame === 4")
    assert "original at" not in _state(b)["label"]
    assert b.console_errors() == []
