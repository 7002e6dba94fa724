"""The codec's defaults that the command line shows before it loads the codec.

A leaf without numpy: ``spectramesh encode --help`` prints the default target from here,
and :mod:`~spectramesh.codec.params` takes it from here too (one home).
"""

from __future__ import annotations

__all__ = ["DEFAULT_MAX_KG", "DEFAULT_TARGET_KG"]

#: What an encode without any option aims at: a Karni-Gotsman error of this many percent
#: (about the paper's operating points; visually indistinguishable in playback).
DEFAULT_TARGET_KG = 0.5

#: The bound on the Karni-Gotsman error (%) of an LR target (``target_lr_rel``,
#: ``target_lr``) when ``max_kg`` is not given: local rigidity is blind to smooth
#: displacements, and without a bound an LR target trades position error without limit
#: (issue 23: LR 0.71 at KG 34 % on a 2.9k-vertex animal). At 3 % a decoded animation
#: is still visibly the original (the top of the range the benchmarks cover is 6 %).
DEFAULT_MAX_KG = 3.0
