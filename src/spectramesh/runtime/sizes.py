"""Sizes as people write them (``8G``, ``512M``) for the memory options of every command."""

from __future__ import annotations

import re

import numpy as np

from ..errors import UsageError

__all__ = ["parse_size"]

_SIZE = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)(i?b?)\s*$", re.IGNORECASE)


def parse_size(text: str | int | float) -> int:
    """Return the bytes of a size: ``2G``, ``512M``, ``1.5g``, ``64K``, ``100000``.

    Suffixes are binary (K = 1024), case-insensitive, with an optional ``B`` or ``iB``.

    Raises
    ------
    UsageError
        For anything else (a negative size, an unknown suffix).
    """
    if isinstance(text, (int, np.integer)) and not isinstance(text, bool):
        if text < 0:
            raise UsageError(f"a size must be >= 0, got {text}")
        return int(text)
    if isinstance(text, float):
        if not (np.isfinite(text) and text >= 0):
            raise UsageError(f"a size must be >= 0, got {text}")
        return int(text)
    m = _SIZE.match(str(text))
    if not m or (m.group(3) and m.group(3).lower() == "i"):
        raise UsageError(f"not a size: {text!r} (use e.g. 2G, 512M, 64K or bytes)")
    scale = 1 << (10 * " kmgt".index(m.group(2).lower() or " "))
    return int(float(m.group(1)) * scale)
