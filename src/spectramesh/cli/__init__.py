"""The ``spectramesh`` command line.

* :mod:`~spectramesh.cli.commands` — the parser, ``info``/``convert``/``eval``/``report``/
  ``blender-addon`` and :func:`main`;
* :mod:`~spectramesh.cli.base` — what every command shares (global options, reading
  options, output naming, one record per input);
* :mod:`~spectramesh.cli.records` — the record and summary line of an encoded or decoded
  input (local or on Dask);
* :mod:`~spectramesh.cli.codec` — ``encode`` and ``decode``;
* :mod:`~spectramesh.cli.distributed` — the same on Dask (``--scheduler``);
* :mod:`~spectramesh.cli.bench` — ``bench rd``;
* :mod:`~spectramesh.cli.demo` — ``make demo``.

``spectramesh.cli.main`` is the console script's entry point, as it was before the
command line became a package; ``spectramesh.cli.evaluate`` is
:func:`spectramesh.metrics.quality.evaluate`.
"""

from __future__ import annotations

from .commands import build_parser, main

__all__ = ["build_parser", "evaluate", "main"]


def __getattr__(name: str):
    # ``evaluate`` on first use: the metrics import scipy, which the command line's
    # start-up does not need
    if name == "evaluate":
        from ..metrics.quality import evaluate  # defers scipy: start-up

        return evaluate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
