"""The ``spectramesh`` command line.

* :mod:`~spectramesh.cli.commands` — the parser, ``info``/``convert``/``eval``/``report``/
  ``blender-addon`` and :func:`main`;
* :mod:`~spectramesh.cli.base` — what every command shares (global options, reading
  options, output naming, one record per input);
* :mod:`~spectramesh.cli.codec` — ``encode`` and ``decode``;
* :mod:`~spectramesh.cli.distributed` — the same on Dask (``--scheduler``);
* :mod:`~spectramesh.cli.bench` — ``bench rd``;
* :mod:`~spectramesh.cli.demo` — ``make demo``.

``spectramesh.cli.main`` is the console script's entry point, as it was before the
command line became a package.
"""

from __future__ import annotations

from .commands import build_parser, evaluate, main

__all__ = ["build_parser", "evaluate", "main"]
