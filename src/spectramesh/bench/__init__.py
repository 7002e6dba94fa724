"""Benchmarks: the rate-distortion sweep against the baselines, BD-rates, plots, report.

* :func:`spectramesh.bench.rd.run_rd` — run the sweep, write ``rd.csv`` and the rest;
* :func:`spectramesh.bench.bdrate.bd_rate` — Bjøntegaard delta rate of two curves;
* :func:`spectramesh.bench.plots.plot_sequence` — the KG / LR / STED charts;
* :func:`spectramesh.bench.rd.replot` — redraw them from a result folder's ``rd.csv``;
* :func:`spectramesh.bench.report.markdown_section` — the tables for docs/benchmarks.md;
* :func:`spectramesh.cli.bench.register` — the ``spectramesh bench rd`` command.

The submodules are imported on use (matplotlib only when plotting).
"""

from __future__ import annotations
