"""Bits per vertex of the connectivity, and of the vertex labels inside it (issue 23 item 3).

For every shared sequence: the CONNECTIVITY section in the caller's face order (method 1,
what the encoder writes by default), in the coder's own face order with the caller's
vertex numbering (method 2, ``--any-face-order``), and in the coder's order with the
vertices renumbered by their first appearance in it (the topology alone). The difference
of the last two is what the caller's vertex order costs; log2(V!)/V is what an unmodelled
permutation would cost.

    python benchmarks/connectivity_labels.py            # print the section
    python benchmarks/connectivity_labels.py --write    # and put it in docs/benchmarks.md

``--write`` keeps the section in ``docs/bench/connectivity_labels.md``, which
``benchmarks/run.py`` carries into the page when it rewrites it.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from spectramesh.coding.connectivity import encode_connectivity, encode_connectivity_any_order

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SPECTRAMESH_DATA", ROOT.parent / "shared" / "data"))
OUT = ROOT / "docs" / "benchmarks.md"
KEPT = ROOT / "docs" / "bench" / "connectivity_labels.md"
BEGIN, END = "<!-- connectivity-labels: begin -->", "<!-- connectivity-labels: end -->"
SEQUENCES = ["horse_gallop/horse_gallop", "samba/samba", "jump/jump",
             "chicken_crossing/chicken_crossing", "cesium_man/cesium_man_welded",
             "fox/fox_survey"]


def first_appearance(F: np.ndarray, n: int) -> np.ndarray:
    """Return ``(n,)`` new labels: vertices numbered by first appearance in ``F``'s rows
    (unreferenced vertices last, in their order)."""
    flat = F.ravel()
    _, first = np.unique(flat, return_index=True)
    used = flat[np.sort(first)]
    rest = np.setdiff1d(np.arange(n), used, assume_unique=True)
    new = np.empty(n, dtype=np.int64)
    new[np.concatenate([used, rest])] = np.arange(n)
    return new


def measure(path: Path) -> dict:
    z = np.load(path)
    F = np.asarray(z["faces"], dtype=np.int64)
    n = int(z["vertices"].shape[1])
    t = time.perf_counter()
    exact = encode_connectivity(F, n)
    anyface, F2 = encode_connectivity_any_order(F, n)
    topo, _ = encode_connectivity_any_order(first_appearance(F2, n)[F2], n)
    return {"sequence": path.stem, "V": n, "T": len(F), "exact": 8 * len(exact) / n,
            "anyface": 8 * len(anyface) / n, "topology": 8 * len(topo) / n,
            "labels": 8 * (len(anyface) - len(topo)) / n,
            "log2fact": math.lgamma(n + 1) / math.log(2) / n,
            "seconds": time.perf_counter() - t}


def section(rows: list[dict]) -> str:
    out = [BEGIN, "## Connectivity: what the caller's orders cost", "",
           f"Run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
           f"{platform.processor() or platform.machine()} by "
           "`python benchmarks/connectivity_labels.py --write`. Bits per vertex of the "
           "CONNECTIVITY section: in the caller's face order (method 1, the default), in "
           "the coder's face order keeping the caller's vertex numbering (method 2, "
           "`--any-face-order`), and with the vertices renumbered by first appearance in "
           "the coder's order (the topology alone). *labels* = method 2 − topology: what "
           "the caller's vertex order costs inside method 2, against log2(V!)/V for an "
           "unmodelled permutation.", "",
           "| sequence | V | T | faces in caller's order | coder's face order | topology "
           "alone | vertex labels | log2(V!)/V |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['sequence']} | {r['V']} | {r['T']} | {r['exact']:.2f} | "
                   f"{r['anyface']:.2f} | {r['topology']:.2f} | {r['labels']:.2f} | "
                   f"{r['log2fact']:.2f} |")
    if rows:
        lo, hi = min(r["labels"] for r in rows), max(r["labels"] for r in rows)
        share = [1 - r["anyface"] / r["exact"] for r in rows]
        out += ["", f"The caller's *vertex* order costs {lo:.2f}–{hi:.2f} bits per vertex "
                "inside method 2 (log2(V!)/V would be "
                f"{min(r['log2fact'] for r in rows):.1f}–"
                f"{max(r['log2fact'] for r in rows):.1f}); the caller's *face* order is "
                f"{100 * min(share):.0f}–{100 * max(share):.0f} % of the default's "
                "connectivity."]
    out.append(END)
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="update docs/benchmarks.md")
    args = ap.parse_args()
    rows = []
    for name in SEQUENCES:
        p = DATA / f"{name}.npz"
        if p.exists():
            rows.append(measure(p))
        else:
            print(f"skipped {name}: {p} not found")
    text = section(rows)
    print(text)
    if args.write:
        KEPT.parent.mkdir(parents=True, exist_ok=True)
        KEPT.write_text(text + "\n", encoding="utf-8")
        page = OUT.read_text(encoding="utf-8")
        if BEGIN in page:
            a, b = page.index(BEGIN), page.index(END) + len(END)
            page = page[:a] + text + page[b:]
        else:
            page = page.rstrip() + "\n\n" + text + "\n"
        OUT.write_text(page, encoding="utf-8")


if __name__ == "__main__":
    main()
