"""The rate-distortion benchmark: BD-rate on curves with a known answer, the sweep runner on
a tiny input (all six codecs, the csv, the plots, kept outputs checked by an independent
KG), the report section, the CLI registration, the paper's reference points, and the
charts' names, legend order and log-axis labels."""

from __future__ import annotations

import argparse
import csv
import json
import math

import numpy as np
import pytest

from spectramesh import io
from spectramesh.baselines import CODECS, codec_label
from spectramesh.baselines.paper import paper_points, sequence_key
from spectramesh.bench.bdrate import bd_rate, pareto_front
from spectramesh.bench.plots import codec_order, log_ticks, rd_figure
from spectramesh.bench.rd import COLUMNS, point_name, read_rows, replot, run_rd, write_rows
from spectramesh.errors import InputError
from spectramesh.samples import synthetic

# --------------------------------------------------------------------------- BD-rate


@pytest.mark.parametrize("method", ["pchip", "cubic"])
def test_bd_rate_of_a_scaled_curve_is_the_scale(method):
    d = np.array([2.0, 1.1, 0.6, 0.3, 0.12])
    r = np.array([0.5, 0.9, 1.6, 3.0, 6.5])
    for ratio in (0.8, 1.25, 0.5):
        res = bd_rate(ratio * r, d, r, d, method=method)
        assert res.reason == ""
        assert res.percent == pytest.approx(100 * (ratio - 1), abs=1e-9)
        assert res.low == pytest.approx(d.min()) and res.high == pytest.approx(d.max())


@pytest.mark.parametrize("method", ["pchip", "cubic"])
def test_bd_rate_power_laws_sampled_differently(method):
    """r = c d^-a sampled at different distortions: the rate ratio at equal d is constant."""
    a = 0.7
    d_anchor = np.geomspace(0.05, 3.0, 6)
    d_test = np.geomspace(0.02, 1.5, 5)
    res = bd_rate(0.6 * d_test**-a, d_test, 1.0 * d_anchor**-a, d_anchor, method=method)
    assert res.percent == pytest.approx(-40.0, abs=1e-6)
    assert res.low == pytest.approx(0.05) and res.high == pytest.approx(1.5)


def test_bd_rate_swapped_is_the_inverse():
    d = np.array([1.5, 0.7, 0.3, 0.1])
    r1 = np.array([1.0, 2.0, 3.5, 7.0])
    r2 = np.array([1.3, 2.1, 4.9, 8.0])
    x = bd_rate(r1, d, r2, d).percent / 100 + 1
    y = bd_rate(r2, d, r1, d).percent / 100 + 1
    assert x * y == pytest.approx(1.0)


def test_bd_rate_reports_nan_with_a_reason():
    d1, r1 = np.array([1.0, 0.5, 0.25]), np.array([1.0, 2.0, 4.0])
    d2, r2 = np.array([0.1, 0.05]), np.array([3.0, 5.0])
    res = bd_rate(r1, d1, r2, d2)
    assert math.isnan(res.percent) and "no common distortion range" in res.reason
    res = bd_rate(r1[:1], d1[:1], r1, d1)
    assert math.isnan(res.percent) and "Pareto point" in res.reason
    res = bd_rate(r1, d1, r1, d1, method="cubic")  # 3 points: the cubic fit needs 4
    assert math.isnan(res.percent) and "needs 4" in res.reason
    with pytest.raises(InputError):
        bd_rate(r1, d1, r1, d1, method="spline")


def test_pareto_front_drops_dominated_and_invalid_points():
    r = [1.0, 2.0, 1.5, 3.0, 2.5, np.nan, 4.0]
    d = [1.0, 0.5, 1.2, 0.6, 0.4, 0.1, 0.0]
    fr, fd = pareto_front(r, d)
    assert fr.tolist() == [1.0, 2.0, 2.5]
    assert fd.tolist() == [1.0, 0.5, 0.4]


# --------------------------------------------------------------------------- the runner


def kg_frame_loop(A: np.ndarray, B: np.ndarray) -> float:
    """KG written independently: sums per frame, centroid of that frame's original."""
    num = den = 0.0
    for f in range(A.shape[0]):
        num += float(((A[f] - B[f]) ** 2).sum())
        den += float(((A[f] - A[f].mean(axis=0)) ** 2).sum())
    return 100.0 * math.sqrt(num / den)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    V, F = synthetic.bumpy_sphere(2, seed=5)
    path = d / "tiny.npz"
    io.write(path, synthetic.bend_animation(V, F, frames=10, seed=2))
    return path


@pytest.fixture(scope="module")
def quick_run(tiny):
    out = tiny.parent / "rd-out"
    return run_rd([tiny], out, quick=True, keep=True, progress=False, isolate=False)


def test_quick_run_writes_every_codec_and_the_plots(quick_run):
    out = quick_run.parent
    with open(quick_run, newline="") as fh:
        header = next(csv.reader(fh))
    assert header[:12] == ["sequence", "codec", "params", "bytes", "bpvf", "kg", "lr",
                           "lr_rel", "sted", "encode_s", "decode_s", "peak_mb"]
    assert header == COLUMNS
    rows = read_rows(quick_run)
    assert {r["codec"] for r in rows} == set(CODECS)
    for r in rows:
        assert not r["error"], r
        assert r["sequence"] == "tiny"
        assert r["bytes"] > r["connectivity_bytes"] > 0
        assert r["bpvf"] == pytest.approx(8 * r["bytes"] / (r["frames"] * r["vertices"]))
        for k in ("kg", "lr", "lr_rel", "sted", "encode_s", "decode_s", "peak_mb"):
            assert np.isfinite(r[k]) and r[k] >= 0
    for metric in ("kg", "lr", "sted"):
        for ext in ("png", "svg"):
            assert (out / f"tiny_{metric}.{ext}").stat().st_size > 1000
    meta = json.loads((out / "meta.json").read_text())
    assert meta["points"] == len(rows) and meta["failed"] == 0
    bd = list(csv.DictReader(open(out / "bdrate.csv")))
    assert {b["anchor"] for b in bd} == set(CODECS) - {"spectramesh", "spectramesh_auto"}
    assert {b["test"] for b in bd} == {"spectramesh", "spectramesh_auto"}
    for b in bd:
        assert (b["bd_rate_percent"] != "") != (b["reason"] != "")
    from spectramesh.bench.report import markdown_section

    page = markdown_section(quick_run)
    assert "BD-rate of *spectramesh* against each baseline" in page
    assert (page.index("BD-rate of *spectramesh* ")
            < page.index("BD-rate of *spectramesh, paper settings* "))
    assert "spectramesh auto" not in page
    table = page[page.index("Rate control: requested against reached"):]
    assert table.count("| tiny |") == 2  # one row per target of the quick sweep


def test_kept_outputs_match_an_independent_kg(tiny, quick_run):
    original = io.read(tiny)
    rows = read_rows(quick_run)
    assert len(list(quick_run.parent.glob("tiny__*.npz"))) == len(rows)
    for r in rows:
        path = quick_run.parent / f"tiny__{r['codec']}__{point_name(r['params'])}.npz"
        dec = io.read(path)
        assert np.array_equal(dec.faces, original.faces)
        kg = kg_frame_loop(original.vertices, dec.vertices)
        assert r["kg"] == pytest.approx(kg, rel=1e-4), path.name


def test_isolated_workers_agree_with_in_process(tiny, quick_run, tmp_path):
    path = run_rd([tiny], tmp_path, quick=True, codecs=["dynapack"], progress=False)
    iso = read_rows(path)
    here = [r for r in read_rows(quick_run) if r["codec"] == "dynapack"]
    assert [r["params"] for r in iso] == [r["params"] for r in here]
    for a, b in zip(iso, here, strict=True):
        assert a["bytes"] == b["bytes"]
        assert a["kg"] == pytest.approx(b["kg"], rel=1e-12)
        assert a["peak_mb"] >= 0


def test_failed_point_is_a_row_not_a_crash(tiny, tmp_path, monkeypatch):
    from spectramesh.baselines.dynapack import Dynapack

    monkeypatch.setattr(Dynapack, "sweep", lambda self, quick=False, animation=None:
                        [{"bits": 2}, {"bits": 9}])
    rows = read_rows(run_rd([tiny], tmp_path, codecs=["dynapack"], progress=False,
                            isolate=False))
    assert "InputError" in rows[0]["error"] and not rows[1]["error"]


def test_report_section(quick_run, tmp_path):
    from spectramesh.bench.report import markdown_section

    md = markdown_section(quick_run.parent, link_base=quick_run.parent.parent)
    assert "#### tiny" in md and "BD-rate" in md
    assert f"]({quick_run.parent.name}/tiny_kg.png)" in md
    for cls in CODECS.values():
        assert cls.label in md
    assert md.count("\n| ") > len(read_rows(quick_run))
    assert "What each baseline leaves out" in md
    assert md == markdown_section(quick_run, link_base=quick_run.parent.parent)


# --------------------------------------------------------------------------- CLI, paper


def test_cli_register_adds_bench_rd():
    from spectramesh.cli.bench import register

    p = argparse.ArgumentParser()
    register(p.add_subparsers(dest="command"))
    args = p.parse_args(["bench", "rd", "a.npz", "b.npz", "-o", "out", "--quick", "--keep",
                         "--codecs", "draco,meshopt", "dynapack"])
    assert args.inputs == ["a.npz", "b.npz"] and args.output == "out"
    assert args.quick and args.keep and args.codecs == ["draco,meshopt", "dynapack"]
    assert callable(args.func)


def test_cli_rd_runs(tiny, tmp_path, capsys):
    from spectramesh.cli.bench import register

    p = argparse.ArgumentParser()
    register(p.add_subparsers(dest="command"))
    args = p.parse_args(["bench", "rd", str(tiny), "-o", str(tmp_path), "--quick",
                         "--codecs", "meshopt"])
    args.quiet = True
    assert args.func(args) == 0
    assert len(read_rows(tmp_path / "rd.csv")) == 3


def test_paper_points():
    horse = paper_points("horse_gallop")
    samba = paper_points("samba")
    assert len(horse) == 5 and len(samba) == 5
    assert {(p["clusters"], p["bases"]) for p in horse} == {(1, 800), (2, 800), (4, 800),
                                                            (2, 600), (2, 1000)}
    assert all(0 < p["bpvf"] < 3 and 0 < p["kg"] < 2 for p in horse + samba)
    assert paper_points("jump") == [] and sequence_key("chicken_crossing") is None
    assert sequence_key("horse-gallop") == "horse_gallop"


def test_update_re_measures_one_codec_and_keeps_the_others(tiny, quick_run, tmp_path):
    import shutil

    out = tmp_path / "rd-update"
    shutil.copytree(quick_run.parent, out)
    before = read_rows(out / "rd.csv")
    run_rd([tiny], out, quick=True, codecs=["draco"], progress=False, isolate=False,
           update=True)
    after = read_rows(out / "rd.csv")
    assert len(after) == len(before)
    keep = [(r["codec"], r["params"], r["bytes"]) for r in before if r["codec"] != "draco"]
    assert [(r["codec"], r["params"], r["bytes"]) for r in after
            if r["codec"] != "draco"] == keep
    assert {r["codec"] for r in after} == {r["codec"] for r in before}
    meta = json.loads((out / "meta.json").read_text())
    assert meta["updated"] == ["draco"] and meta["points"] == len(after)


# --------------------------------------------------------------------------- the charts


def test_labels_name_the_default_spectramesh_and_the_paper_settings():
    assert codec_label("spectramesh_auto") == "spectramesh"
    assert codec_label("spectramesh") == "spectramesh, paper settings"
    assert codec_label("not_a_codec") == "not_a_codec"
    assert {"spectramesh", "spectramesh_auto"} <= set(CODECS)  # the keys stay
    assert len({cls.label for cls in CODECS.values()}) == len(CODECS)


def test_codec_order_puts_the_default_first():
    got = codec_order(["spectramesh", "draco", "mystery", "spectramesh_auto", "draco"])
    assert got == ["spectramesh_auto", "spectramesh", "draco", "mystery"]
    assert codec_order(CODECS)[:2] == ["spectramesh_auto", "spectramesh"]


def _labels(axis, which: str = "major") -> dict[float, str]:
    """The text of each tick of ``axis`` inside its view, as its formatter gives it."""
    lo, hi = sorted(axis.get_view_interval())
    if which == "major":
        locs, fmt = axis.get_majorticklocs(), axis.get_major_formatter()
    else:
        locs, fmt = axis.get_minorticklocs(), axis.get_minor_formatter()
    locs = [float(v) for v in locs if lo <= v <= hi]
    fmt.set_locs(locs)
    return dict(zip(locs, (fmt(v, i) for i, v in enumerate(locs)), strict=True))


def _mantissa(v: float) -> float:
    return round(v / 10.0 ** math.floor(math.log10(v) + 1e-9), 6)


def _log_axes(lo: float, hi: float):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.8))
    ax.plot([lo, hi], [lo, hi])
    ax.set_xscale("log")
    ax.set_yscale("log")
    return plt, fig, ax


def test_log_ticks_label_decades_twos_and_fives_only():
    """The axis of issue 20 (0.08 ... 30): 0.08 and 0.09 beside 0.1 were labelled."""
    plt, fig, ax = _log_axes(0.08, 30.0)
    try:
        assert log_ticks(ax.xaxis) == (1.0, 2.0, 5.0)
        major = _labels(ax.xaxis)
        assert all(_mantissa(v) in (1.0, 2.0, 5.0) for v in major)
        assert {_mantissa(v) for v in major} == {1.0, 2.0, 5.0}
        assert major[0.1] == "0.1" and major[0.2] == "0.2" and major[20.0] == "20"
        assert all(major.values())  # every major tick labelled
        minor = _labels(ax.xaxis, "minor")
        assert minor and set(minor.values()) == {""}  # 0.08, 0.09, 0.3, ... unlabelled
        assert {_mantissa(v) for v in minor} == {3.0, 4.0, 6.0, 7.0, 8.0, 9.0}
    finally:
        plt.close(fig)


def test_log_ticks_label_decades_alone_where_twos_and_fives_do_not_fit():
    plt, fig, ax = _log_axes(1e-7, 3.0)  # seven decades on 4.8 inches
    try:
        assert log_ticks(ax.yaxis) == (1.0,)
        major = _labels(ax.yaxis)
        assert sorted(major) == pytest.approx([10.0**k for k in range(-7, 1)])
        assert major[1e-3] == r"$\mathdefault{10^{-3}}$"  # beyond the plain range: 10^k
        assert set(_labels(ax.yaxis, "minor").values()) == {""}
    finally:
        plt.close(fig)


def _chart_rows(sequence: str) -> list[dict]:
    rows = []
    for codec, k in (("spectramesh", 1.0), ("draco", 8.0), ("spectramesh_auto", 0.8)):
        for i, kg in enumerate((2.0, 0.5, 0.1)):
            rows.append({"sequence": sequence, "codec": codec, "params": "{}", "error": "",
                         "bpvf": k * (i + 1), "kg": kg, "lr": kg / 100, "sted": kg / 10,
                         "bytes": 1000, "connectivity_bytes": 100, "frames": 10,
                         "vertices": 80})
    return rows


def test_rd_figure_legend_lists_the_default_spectramesh_first():
    import matplotlib.pyplot as plt

    fig = rd_figure(_chart_rows("horse_gallop"), "horse_gallop", "kg")
    try:
        (ax,) = fig.axes
        names = [t.get_text() for t in ax.get_legend().get_texts()]
        assert names[:3] == ["spectramesh", "spectramesh, paper settings",
                             "spectramesh, paper settings,\nconnectivity not counted"]
        assert names[3] == "Draco per frame" and names[-1] == "Chen et al. (paper)"
        for axis in (ax.xaxis, ax.yaxis):
            assert all(_mantissa(v) in (1.0, 2.0, 5.0) for v in _labels(axis))
            assert set(_labels(axis, "minor").values()) <= {""}
    finally:
        plt.close(fig)


def test_replot_redraws_the_charts_from_the_csv(tmp_path):
    write_rows(tmp_path / "rd.csv", _chart_rows("tiny"))
    before = (tmp_path / "rd.csv").read_bytes()
    files = replot(tmp_path)
    assert sorted(p.name for p in files) == sorted(
        f"tiny_{m}.{e}" for m in ("kg", "lr", "sted") for e in ("png", "svg"))
    assert all(p.stat().st_size > 1000 for p in files)
    assert (tmp_path / "rd.csv").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["rd.csv", *(p.name for p in files)])


def test_bd_rate_within_a_distortion_range():
    from spectramesh.bench.bdrate import bd_rate

    d = np.array([0.05, 0.1, 0.3, 0.8, 1.5, 3.0, 6.0])
    anchor = 1.0 / d  # rate falls as distortion grows
    # the test codec: half the rate above KG 0.3, the same below it
    test = np.where(d >= 0.3, 0.5 * anchor, anchor)
    whole = bd_rate(test, d, anchor, d)
    low = bd_rate(test, d, anchor, d, within=(None, 0.3))
    mid = bd_rate(test, d, anchor, d, within=(0.3, 1.5))
    high = bd_rate(test, d, anchor, d, within=(1.5, None))
    assert mid.percent == pytest.approx(-50.0, abs=1.0)  # pchip bends near the kink at 0.3
    assert high.percent == pytest.approx(-50.0, abs=1e-6)
    assert abs(low.percent) < abs(mid.percent)  # only its top edge is halved
    assert -50.0 < whole.percent < 0.0
    assert (mid.low, mid.high) == pytest.approx((0.3, 1.5))
    none = bd_rate(test, d, anchor, d, within=(10.0, 20.0))
    assert np.isnan(none.percent) and "inside" in none.reason
