"""Coding stages: entropy coding of integers, coefficient tracks, key-frames.

- :mod:`.entropy`: signed integer arrays with exact integer models (rANS).
- :mod:`.coefficients`: one cluster's spectral coefficient tracks (quantise, predict, code).
- :mod:`.keyframes`: the static mesh coder of the key-frames.
- :mod:`.connectivity`: the triangle list.
- :mod:`.motion`: the rigid motion of every frame.

Submodules are imported on use (``from spectramesh.coding import entropy``), so importing
the package stays cheap.
"""

from __future__ import annotations
