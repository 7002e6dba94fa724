"""Tests of the HTML report: its numbers, its data, its size budget, the CLI, and the page
itself in a real headless browser (Debian's chromium; skipped where it is absent, outside
CI)."""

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
from spectramesh import codec, metrics
from spectramesh.cli.commands import main
from spectramesh.codec import ParsedStream
from spectramesh.errors import InconsistentFramesError, OutputExistsError, UsageError
from spectramesh.htmlreport import frame_bits, plan_frames, report, report_data
from spectramesh.htmlreport.player import map_levels
from spectramesh.samples import synthetic


@pytest.fixture(scope="module")
def anim():
    V, F = synthetic.bumpy_sphere(2)
    return synthetic.bend_animation(V, F, frames=16)


@pytest.fixture(scope="module")
def stream(anim) -> bytes:
    return codec.encode(anim, clusters=2, bases=40)


@pytest.fixture(scope="module")
def page(anim, stream, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "report.html"
    report(anim, stream, out, encode_seconds=1.25)
    return out


def page_data(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    m = re.search(r'<script id="sm-data" type="application/json">(.*?)</script>', text, re.S)
    return json.loads(m.group(1))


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


def test_player_data_decodes_to_the_animations(anim, stream, page):
    D = page_data(page)
    dec = codec.decode(stream)
    V, S = anim.n_vertices, len(D["frames"])
    assert D["frames"] == list(range(anim.n_frames)) and D["stride"] == 1
    np.testing.assert_array_equal(b64(D["faces"], "<u4").reshape(-1, 3), anim.faces)
    for key, X in (("original", anim.vertices), ("decoded", dec.vertices)):
        q = b64(D[key], "<u2").reshape(S, V, 3)
        P = np.asarray(D["origin"]) + q * D["step"]
        assert np.abs(P - X).max() <= 0.5 * D["step"] * (1 + 1e-9)
    assert D["step"] * 65535 == pytest.approx(
        np.ptp(np.concatenate([anim.vertices, dec.vertices]), axis=(0, 1)).max())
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
    per_frame = plan_frames(anim.n_frames, anim.n_vertices, anim.n_faces, 10**9).bytes_per_frame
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


def test_cli_report(anim, stream, tmp_path, capsys):
    from spectramesh import io

    src = tmp_path / "bend.npz"
    io.write(src, anim)
    s = tmp_path / "bend.smsh"
    s.write_bytes(stream)
    out = tmp_path / "r.html"
    assert main(["report", str(src), str(s), "-o", str(out), "--encode-seconds", "2"]) == 0
    err = capsys.readouterr().err
    assert str(out) in err and "all 16 frames in the player" in err
    D = page_data(out)
    assert D["n_frames"] == 16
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


# ------------------------------------------------------------------------- in a browser


@pytest.fixture(scope="module")
def browser():
    from cdp import Chromium, chromium_path

    exe = chromium_path()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing in CI: .ci/run installs it (apt-get install "
                        "chromium)")
        pytest.skip("chromium is not installed (apt-get install chromium): the page tests "
                    "in a real browser are skipped")
    b = Chromium(exe, width=1100, height=900)
    yield b
    b.close()


def _state(b) -> dict:
    return b.evaluate("({frame: spectrameshPlayer.frame, playing: spectrameshPlayer.playing, "
                      "map: spectrameshPlayer.map, draws: spectrameshPlayer.draws, "
                      "webgl: spectrameshPlayer.webgl, "
                      "label: document.getElementById('frame-label').textContent})")


def _open(b, url: str) -> None:
    """Open ``url`` afresh (from another page: a fragment alone would not reload)."""
    b.navigate("about:blank")
    b.navigate(url)
    b.wait_for("window.spectrameshPlayer && spectrameshPlayer.draws > 0")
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
