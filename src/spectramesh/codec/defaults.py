"""The codec's defaults that the command line shows before it loads the codec.

A leaf without numpy: ``spectramesh encode --help`` prints the default target from here,
and :mod:`~spectramesh.codec.params` takes it from here too (one home).
"""

from __future__ import annotations

__all__ = ["DEFAULT_TARGET_KG"]

#: What an encode without any option aims at: a Karni-Gotsman error of this many percent
#: (about the paper's operating points; visually indistinguishable in playback).
DEFAULT_TARGET_KG = 0.5
