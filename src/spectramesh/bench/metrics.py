"""The quality figures of one benchmark point, as :func:`spectramesh.metrics.quality.evaluate`
defines them."""

from __future__ import annotations

from .. import metrics
from ..errors import InputError


def _lr_pair(A, B, faces) -> tuple[float, float]:
    """Return ``(lr_error, lr_rel)`` from one ARAP pass; ``lr_rel`` NaN when undefined."""
    try:
        return metrics.lr_errors(A, B, faces)
    except InputError:
        return metrics.lr_error(A, B, faces), float("nan")


def quality(original, decoded) -> dict:
    """Return ``kg`` (%), ``lr``, ``lr_rel`` (%) and ``sted`` of ``decoded`` against ``original``.

    Parameters
    ----------
    original, decoded : Animation
        Same shape and faces.

    Returns
    -------
    dict
        The values :func:`spectramesh.metrics.quality.evaluate` reports under the same keys
        (LR over 1-ring neighbourhoods, STED with its default parameters).
    """
    A, B, F = original.vertices, decoded.vertices, original.faces
    lr, lr_rel = _lr_pair(A, B, F)
    return {
        "kg": metrics.kg_error(A, B),
        "lr": lr,
        "lr_rel": lr_rel,
        "sted": metrics.sted(A, B, F),
    }
