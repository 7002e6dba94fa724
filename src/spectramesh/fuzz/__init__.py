"""The fuzzer of the ``.smsh`` decoder and of every reader (``python -m spectramesh.fuzz``;
docs/robustness.md).

* :mod:`~spectramesh.fuzz.mutators` — the container parser and the structure-aware
  mutations of streams (and the byte-level one the readers' files get too);
* :mod:`~spectramesh.fuzz.outcomes` — what a case ends as, and outcome signatures;
* :mod:`~spectramesh.fuzz.stream` — the ``.smsh`` target: seed streams, corpus, the check;
* :mod:`~spectramesh.fuzz.readers` — the readers' targets: seeds, mutations, the check;
* :mod:`~spectramesh.fuzz.sandbox` — the worker process, its time and memory limits;
* :mod:`~spectramesh.fuzz.driver` — the campaign, reproducers, the command line.
"""

from __future__ import annotations

from .driver import FuzzStats, fuzz, main, target_of
from .mutators import mutate, parse_sections, seal
from .outcomes import CaseResult
from .sandbox import check_case
from .stream import load_corpus, seed_streams

__all__ = ["CaseResult", "FuzzStats", "check_case", "fuzz", "load_corpus", "main", "mutate",
           "parse_sections", "seal", "seed_streams", "target_of"]
