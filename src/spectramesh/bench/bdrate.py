"""Bjøntegaard delta rate (BD-rate) between two rate-distortion curves.

G. Bjøntegaard, "Calculation of average PSNR differences between RD-curves" (VCEG-M33,
2001), with the piecewise-cubic interpolation that later recommendations use (VCEG-AL22,
JCTVC-B055): the log of the rate is interpolated as a function of the quality, over the
quality range both curves cover, and the mean log-rate difference is turned into a
percentage,

    BD-rate = 10 ** ( mean over the common range of (log10 r_test - log10 r_anchor) ) - 1.

Negative: the test codec needs that much less rate than the anchor for the same quality.

Here the quality axis is ``log10`` of a distortion (KG %, LR, STED: lower is better),
the analogue of PSNR (``20 log10`` of an inverse RMS error): a constant rate ratio at a
constant distortion ratio is the same BD-rate at every scale. Before interpolating, each
curve is reduced to its Pareto front (points that no other point beats in both rate and
distortion), so that sweeps over several parameters give one monotone curve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from ..errors import InputError

METHODS = ("pchip", "cubic")


@dataclass(frozen=True)
class BDRate:
    """A BD-rate and how it was obtained.

    Attributes
    ----------
    percent : float
        The BD-rate in percent, NaN when it cannot be computed (see ``reason``).
    reason : str
        Empty, or why ``percent`` is NaN.
    low, high : float
        The common distortion range integrated over (NaN when there is none).
    n_test, n_anchor : int
        Pareto points of each curve that were used.
    """

    percent: float
    reason: str
    low: float
    high: float
    n_test: int
    n_anchor: int


def pareto_front(rate, distortion) -> tuple[np.ndarray, np.ndarray]:
    """Return the points not beaten by another in both rate and distortion.

    Parameters
    ----------
    rate, distortion : (n,) array_like
        Positive, finite values (others are dropped).

    Returns
    -------
    rate, distortion : (m,) float64
        Sorted by increasing rate and strictly decreasing distortion.
    """
    r = np.asarray(rate, dtype=np.float64).reshape(-1)
    d = np.asarray(distortion, dtype=np.float64).reshape(-1)
    if r.shape != d.shape:
        raise InputError(f"rate and distortion differ in length: {r.size} and {d.size}")
    ok = np.isfinite(r) & np.isfinite(d) & (r > 0) & (d > 0)
    r, d = r[ok], d[ok]
    o = np.lexsort((d, r))
    r, d = r[o], d[o]
    best = np.minimum.accumulate(d)
    keep = np.ones(r.size, dtype=bool)
    keep[1:] = d[1:] < best[:-1]
    return r[keep], d[keep]


def _log_rate_integral(q: np.ndarray, y: np.ndarray, lo: float, hi: float, method: str):
    """Integral over [lo, hi] of the interpolated log-rate ``y(q)``; q increasing."""
    if method == "pchip":
        return float(PchipInterpolator(q, y, extrapolate=False).integrate(lo, hi))
    p = np.polyint(np.polyfit(q, y, 3))
    return float(np.polyval(p, hi) - np.polyval(p, lo))


def bd_rate(rate_test, dist_test, rate_anchor, dist_anchor, *, method: str = "pchip",
            within: tuple[float | None, float | None] | None = None) -> BDRate:
    """Return the BD-rate of a test curve against an anchor curve.

    Parameters
    ----------
    rate_test, dist_test : (n,) array_like
        Rates (e.g. bpvf) and distortions (lower is better, e.g. KG %) of the test codec.
    rate_anchor, dist_anchor : (m,) array_like
        The same for the anchor.
    method : {"pchip", "cubic"}
        Piecewise-cubic Hermite interpolation (default; any number of points >= 2) or the
        original least-squares cubic fit (needs 4 points per curve).
    within : (low, high), optional
        Integrate only over distortions in ``[low, high]`` (None: unbounded on that side),
        e.g. ``(None, 0.3)`` for the high-quality end of a KG curve. The curves are still
        interpolated through all their points.

    Returns
    -------
    BDRate
        ``percent`` is NaN, with a ``reason``, when a curve has too few valid points or the
        two curves share no distortion range.
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    rt, dt = pareto_front(rate_test, dist_test)
    ra, da = pareto_front(rate_anchor, dist_anchor)
    need = 2 if method == "pchip" else 4
    nan = float("nan")
    for label, r in (("test", rt), ("anchor", ra)):
        if r.size < need:
            return BDRate(nan, f"{label} curve has {r.size} Pareto point(s), needs {need}",
                          nan, nan, rt.size, ra.size)
    # quality axis: -log10(distortion), increasing along each front
    qt, qa = -np.log10(dt), -np.log10(da)
    lo, hi = max(qt[0], qa[0]), min(qt[-1], qa[-1])
    if within is not None and hi > lo:
        d_lo, d_hi = within
        if d_hi is not None:
            lo = max(lo, -np.log10(d_hi))
        if d_lo is not None:
            hi = min(hi, -np.log10(d_lo))
        if not hi > lo:
            return BDRate(nan, (f"the curves share no distortion range inside "
                                f"[{d_lo}, {d_hi}] (test {dt.min():.4g}-{dt.max():.4g}, "
                                f"anchor {da.min():.4g}-{da.max():.4g})"),
                          nan, nan, rt.size, ra.size)
    if not hi > lo:
        return BDRate(nan, (f"no common distortion range (test {dt.min():.4g}-{dt.max():.4g}, "
                            f"anchor {da.min():.4g}-{da.max():.4g})"),
                      nan, nan, rt.size, ra.size)
    it = _log_rate_integral(qt, np.log10(rt), lo, hi, method)
    ia = _log_rate_integral(qa, np.log10(ra), lo, hi, method)
    pct = 100.0 * (10.0 ** ((it - ia) / (hi - lo)) - 1.0)
    return BDRate(float(pct), "", float(10.0 ** -hi), float(10.0 ** -lo), rt.size, ra.size)
