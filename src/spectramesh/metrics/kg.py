"""Karni–Gotsman error (Chen et al. eq. 9)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ._common import pair_of


def kg_error(A, B) -> float:
    """Return the Karni–Gotsman error of a decoded animation, in percent.

    ``KG = 100 * ||A - B||_F / ||A - E(A)||_F`` where ``E(A)`` holds, for every frame,
    that frame's centroid at every vertex: the per-frame-centroid reading that the
    dynamic-mesh compression community agreed on (meshcompression.org, "A note on
    computation of KG error").

    Parameters
    ----------
    A : (F, V, 3) array_like or Animation
        The original animation.
    B : (F, V, 3) array_like or Animation
        The decoded animation, same shape.

    Returns
    -------
    float
        The error in percent; 0 for identical input.

    Raises
    ------
    InputError
        On shape mismatch, NaN / Inf, or when every frame of ``A`` is a single point.
    """
    Xa, Xb = pair_of(A, B)
    den = np.linalg.norm(Xa - Xa.mean(axis=1, keepdims=True))
    if den == 0.0:
        raise InputError("KG error undefined: every frame of the original is a single point")
    return float(100.0 * np.linalg.norm(Xa - Xb) / den)


def kg_per_frame(A, B) -> np.ndarray:
    """Return ``(F,) float64``: the Karni–Gotsman error of each frame alone, in percent.

    ``KG_f = 100 * ||A_f - B_f|| / ||A_f - E(A_f)||``: frame ``f``'s error against its own
    spread about its centroid (a frame that is a single point gives NaN). The values are
    for plots: :func:`kg_error` of the sequence is the ratio of the totals, not their mean.

    Parameters
    ----------
    A, B : (F, V, 3) array_like or Animation
        The original and the decoded animation, same shape.
    """
    Xa, Xb = pair_of(A, B)
    num = np.linalg.norm((Xa - Xb).reshape(Xa.shape[0], -1), axis=1)
    den = np.linalg.norm((Xa - Xa.mean(axis=1, keepdims=True)).reshape(Xa.shape[0], -1), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, 100.0 * num / np.where(den > 0, den, 1.0), np.nan)
