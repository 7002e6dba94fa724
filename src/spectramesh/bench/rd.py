"""The rate-distortion sweep: every codec's parameter sets on every input, one row each.

:func:`run_rd` runs each (sequence, codec, parameters) point in a fresh worker process
(:mod:`spectramesh.bench._worker`: its own timing and peak memory, a timeout, a crash stays
a row with an ``error``), writes ``rd.csv`` after every point (an interrupted sweep keeps
what it measured), then the BD-rates (``bdrate.csv``), the plots (``<sequence>_kg``,
``_lr``, ``_sted`` as PNG and SVG) and ``meta.json`` (machine, versions, timing).
:func:`replot` redraws the plots of a result folder from its ``rd.csv``, measuring nothing.

``rd.csv`` columns: ``sequence, codec, params`` (JSON), ``bytes`` (the complete stream),
``bpvf`` (its bits per vertex per frame, connectivity included), ``kg`` (%), ``lr``,
``lr_rel`` (%), ``sted``, ``encode_s``, ``decode_s`` (wall seconds), ``peak_mb`` (MiB
above the loaded input, see :mod:`spectramesh.bench._worker`), then ``connectivity_bytes``
(the part of ``bytes`` that codes the faces), ``frames``, ``vertices``, ``error``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from tqdm import tqdm

from .. import io
from .._version import __version__
from ..baselines import CODECS, get_codec
from ..errors import UsageError
from ..runtime.parallel import child_env
from ._worker import run_job as run_here
from .bdrate import bd_rate
from .plots import plot_all

COLUMNS = ["sequence", "codec", "params", "bytes", "bpvf", "kg", "lr", "lr_rel", "sted",
           "encode_s", "decode_s", "peak_mb", "connectivity_bytes", "frames", "vertices",
           "error"]
_FLOAT = ["bpvf", "kg", "lr", "lr_rel", "sted", "encode_s", "decode_s", "peak_mb"]
_INT = ["bytes", "connectivity_bytes", "frames", "vertices"]
METRICS = ("kg", "lr", "sted")
#: KG ranges (%) of the BD-rates beside the whole curve (issue 23): the high-quality end,
#: the middle, the low-rate end; name -> (low, high), None unbounded.
KG_RANGES = {"all": (None, None), "kg<0.3": (None, 0.3), "kg0.3-1.5": (0.3, 1.5),
             "kg>1.5": (1.5, None)}
DEFAULT_TIMEOUT_S = 3600.0


@dataclass
class Job:
    """One point of the sweep."""

    sequence: str
    path: str
    codec: str
    params: dict
    keep: str | None = None
    read_options: dict = field(default_factory=dict)

    @property
    def params_json(self) -> str:
        return json.dumps(self.params, sort_keys=True, separators=(",", ":"))


def sequence_name(path, taken: set | None = None) -> str:
    """Return the sequence name of an input file: its stem (``horse_gallop``).

    When ``taken`` already holds that name, the parent folder is prefixed.
    """
    p = Path(path)
    name = p.stem
    if taken is not None and name in taken:
        name = f"{p.parent.name}_{name}"
    return name


def point_name(params: dict) -> str:
    """Return a file-name-safe name of a parameter set (``bits11-level10``)."""
    s = "-".join(f"{k}{v}" for k, v in sorted(params.items()))
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", s).strip("-") or "default"


def plan(inputs, *, quick: bool = False, codecs=None, keep_dir=None,
         budget_s: float | None = None) -> list[Job]:
    """Return the jobs of a sweep over ``inputs`` (paths) and ``codecs`` (names; all if None)."""
    names = list(CODECS) if not codecs else list(codecs)
    for n in names:
        get_codec(n)  # UsageError for an unknown name
    jobs, taken = [], set()
    for path in inputs:
        seq = sequence_name(path, taken)
        taken.add(seq)
        anim = io.read(path)
        anim.name = seq  # sweeps may depend on it (the paper's settings for its sequences)
        for name in names:
            codec = get_codec(name)
            kw = {}
            if budget_s is not None and name in OWN:
                kw["budget_s"] = budget_s
            for params in codec.sweep(quick, anim, **kw):
                keep = (str(Path(keep_dir) / f"{seq}__{name}__{point_name(params)}.npz")
                        if keep_dir is not None else None)
                jobs.append(Job(seq, str(path), name, dict(params), keep))
    return jobs


def _worker_env() -> dict:
    env = child_env()  # the worker ends with this process (kill -9 included)
    src = str(Path(__file__).resolve().parents[2])  # the folder holding the package
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_job(job: Job, timeout_s: float = DEFAULT_TIMEOUT_S, isolate: bool = True) -> dict:
    """Run one job; return its ``rd.csv`` row (with ``error`` on failure).

    ``isolate``: in a fresh worker process (default), or in this one (faster to start; for
    tests: the peak memory then includes whatever this process holds on to).
    """
    row = {"sequence": job.sequence, "codec": job.codec, "params": job.params_json}
    spec = {"input": job.path, "read_options": job.read_options, "codec": job.codec,
            "params": job.params, "keep": job.keep}
    if not isolate:
        try:
            row.update(run_here(spec))
        except Exception as exc:  # a row with the error, as the worker would report it
            row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    payload = json.dumps(spec)
    try:
        proc = subprocess.run([sys.executable, "-m", "spectramesh.bench._worker"],
                              input=payload, capture_output=True, text=True,
                              timeout=timeout_s, env=_worker_env())
    except subprocess.TimeoutExpired:
        row["error"] = f"timeout after {timeout_s:.0f} s"
        return row
    result = None
    for line in proc.stdout.splitlines()[::-1]:
        if line.startswith("RESULT "):
            result = json.loads(line[len("RESULT "):])
            break
    if result is None:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        row["error"] = f"worker exited with {proc.returncode}: {tail}"
        return row
    row.update(result)
    return row


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.10g}"
    return str(v)


def write_rows(path, rows: list[dict]) -> None:
    """Write ``rows`` to ``path`` as ``rd.csv`` (atomically: a temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k)) for k in COLUMNS})
    os.replace(tmp, path)


def read_rows(path) -> list[dict]:
    """Read an ``rd.csv``: numbers as float / int (NaN / None where empty), ``params`` a dict."""
    out = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            row = dict(r)
            for k in _FLOAT:
                row[k] = float(r[k]) if r.get(k) not in (None, "") else float("nan")
            for k in _INT:
                row[k] = int(float(r[k])) if r.get(k) not in (None, "") else None
            row["params"] = json.loads(r["params"]) if r.get("params") else {}
            row["error"] = r.get("error") or ""
            out.append(row)
    return out


#: The codecs of this project: each is the test of a BD-rate table, never an anchor of
#: the other's.
OWN = ("spectramesh", "spectramesh_auto")


def bd_rows(rows: list[dict], test: str | None = None) -> list[dict]:
    """Return the BD-rate of ``test`` (default: each of :data:`OWN` present) against
    every baseline, per sequence and metric; for KG over the whole common range and over
    each of :data:`KG_RANGES` (``range`` column)."""
    if test is None:
        present = [t for t in OWN if any(r["codec"] == t for r in rows)]
        return [x for t in present for x in bd_rows(rows, t)]
    out = []
    good = [r for r in rows if not r.get("error")]
    for seq in dict.fromkeys(r["sequence"] for r in rows):
        mine = [r for r in good if r["sequence"] == seq]
        t = [r for r in mine if r["codec"] == test]
        for anchor in dict.fromkeys(r["codec"] for r in mine if r["codec"] not in OWN):
            a = [r for r in mine if r["codec"] == anchor]
            for metric in METRICS:
                for rng, within in (KG_RANGES.items() if metric == "kg" else
                                    [("all", (None, None))]):
                    if not t:
                        res = None
                    else:
                        res = bd_rate([r["bpvf"] for r in t], [r[metric] for r in t],
                                      [r["bpvf"] for r in a], [r[metric] for r in a],
                                      within=within)
                    out.append({
                        "sequence": seq, "metric": metric, "range": rng, "test": test,
                        "anchor": anchor,
                        "bd_rate_percent": res.percent if res else float("nan"),
                        "reason": res.reason if res else f"no {test} points",
                        "low": res.low if res else float("nan"),
                        "high": res.high if res else float("nan"),
                    })
    return out


BD_COLUMNS = ["sequence", "metric", "range", "test", "anchor", "bd_rate_percent", "reason",
              "low", "high"]


def write_bd(path, rows: list[dict]) -> None:
    """Write the BD-rate rows of :func:`bd_rows` as CSV."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=BD_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r[k]) for k in BD_COLUMNS})


def machine_info() -> dict:
    """Return the CPU, core count, memory and the versions of the packages measured."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        mem = float("nan")
    versions = {"python": platform.python_version(), "spectramesh": __version__}
    for pkg in ("numpy", "scipy", "DracoPy", "meshopt", "constriction", "cholespy"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": round(mem, 1),
            "platform": platform.platform(), "versions": versions}


def run_rd(inputs, out_dir, quick: bool = False, keep: bool = False, codecs=None,
           progress: bool = True, *, timeout_s: float = DEFAULT_TIMEOUT_S,
           budget_s: float | None = None, isolate: bool = True,
           update: bool = False) -> Path:
    """Run the rate-distortion sweep; return the path of ``rd.csv``.

    Parameters
    ----------
    inputs : sequence of paths
        Animations (any format :func:`spectramesh.io.read` takes).
    out_dir : path
        Created if missing; gets ``rd.csv``, ``bdrate.csv``, ``meta.json``, the plots, and
        with ``keep`` the decoded outputs ``<sequence>__<codec>__<params>.npz``.
    quick : bool
        Three points per codec instead of the full sweeps.
    keep : bool
        Keep the decoded outputs.
    codecs : sequence of str, optional
        Codec names (default: all of :data:`spectramesh.baselines.CODECS`).
    progress : bool
        Show a progress bar on stderr.
    timeout_s : float
        Limit per point; a point over it is a row with an ``error``.
    budget_s : float, optional
        Estimated seconds per sequence for spectramesh's full sweep (see
        :meth:`spectramesh.baselines.Spectramesh.sweep`).
    isolate : bool
        Run every point in a fresh process (default); False runs them in this one.
    update : bool
        Keep the rows of an existing ``rd.csv`` for the codecs not run now (a codec
        re-measured replaces its rows; the BD-rates and plots cover all of them).
    """
    inputs = [str(p) for p in inputs]
    if not inputs:
        raise UsageError("bench rd needs at least one input")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    jobs = plan(inputs, quick=quick, codecs=codecs, keep_dir=out if keep else None,
                budget_s=budget_s)
    csv_path = out / "rd.csv"
    rows: list[dict] = []
    if update and csv_path.exists():
        ran = set(codecs or CODECS)
        rows = [r for r in read_rows(csv_path) if r["codec"] not in ran]
        for r in rows:  # back to the CSV's own form
            r["params"] = json.dumps(r["params"], sort_keys=True, separators=(",", ":"))
    bar = None
    if progress:
        bar = tqdm(total=len(jobs), unit="run", desc="bench rd", file=sys.stderr)
    try:
        for job in jobs:
            if bar is not None:
                bar.set_postfix_str(f"{job.sequence} {job.codec} {job.params_json}")
            rows.append(run_job(job, timeout_s, isolate))
            write_rows(csv_path, rows)
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
    write_bd(out / "bdrate.csv", bd_rows(rows))
    plots = plot_all(rows, out)
    meta = {"quick": bool(quick), "inputs": inputs,
            "codecs": list(dict.fromkeys(r["codec"] for r in rows)),
            "updated": list(codecs or CODECS) if update else None,
            "points": len(rows), "failed": sum(1 for r in rows if r.get("error")),
            "total_s": round(time.perf_counter() - t_start, 1),
            "plots": [p.name for p in plots], "machine": machine_info()}
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return csv_path


def replot(results) -> list[Path]:
    """Redraw the charts of a :func:`run_rd` result folder from its ``rd.csv``; return the
    files written. Nothing is measured; ``rd.csv``, ``bdrate.csv`` and ``meta.json`` are
    left as they are (``python -c "from spectramesh.bench.rd import replot;
    replot('docs/bench/rd')"`` after a change of the charts).

    Parameters
    ----------
    results : path
        The folder, or its ``rd.csv``; the charts go to that folder.
    """
    res = Path(results)
    csv_path = res if res.suffix == ".csv" else res / "rd.csv"
    return plot_all(read_rows(csv_path), csv_path.parent)
