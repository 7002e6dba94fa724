"""The fuzzer of the ``.smsh`` decoder and of every reader (``python -m spectramesh.fuzz``;
docs/robustness.md).

* :mod:`~spectramesh.fuzz.driver` — the campaign: worker processes under time and memory
  limits, the pool, reproducers, the command line;
* :mod:`~spectramesh.fuzz.readers` — seeds and mutations of the readers' files.
"""

from __future__ import annotations

from .driver import (
    CaseResult,
    FuzzStats,
    check_case,
    fuzz,
    load_corpus,
    main,
    mutate,
    parse_sections,
    seal,
    seed_streams,
    target_of,
)

__all__ = ["CaseResult", "FuzzStats", "check_case", "fuzz", "load_corpus", "main", "mutate",
           "parse_sections", "seal", "seed_streams", "target_of"]
