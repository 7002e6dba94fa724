"""Trajectory PCA of one cluster's frames: a low-rank temporal transform, quantised and
entropy-coded. Encoder and decoder of the block, side by side.

A block codes a real array ``Z (units, 3, frames)``: per spatial *unit* (a vertex, or a
spectral basis function) the three coordinate tracks over the cluster's frames. It is
factored by a truncated SVD of one of two matrix layouts:

================  ===================================  =================================
layout            rows x columns                       suits
================  ===================================  =================================
``TRAJECTORY``    ``units x (3 frames)``: one row per  rig-driven motion: a rigid part's
                  unit, its x, y, z tracks end to end  trajectories are linear in its
                  (CoDDyaC, Váša & Skala 2007)         rest position, rank 4 per part
``SHAPE``         ``(3 units) x frames``: one row per  free-form deformation (shape
                  unit and coordinate                  space, Alexa & Müller 2000)
================  ===================================  =================================

``Z ≈ A E^T`` with ``r`` components: the *temporal basis* ``E`` (columns x r, unit
columns scaled by the singular values ``s_j``) and the *weights* ``A`` (rows x r). Both
are quantised uniformly with the high-rate optimal steps for the squared error of the
product: weights with step ``q``, entries of basis column ``j`` with step ``q / s_j``
(they weigh ``s_j**2``). The weights are fitted (least squares) to the *decoded* basis,
so the decoder's product is the encoder's best one (closed loop).

How the integers are predicted before entropy coding:

- temporal basis, per component: none, delta, or second-order (linear) prediction along
  the frames of each channel (:class:`TemporalPredictor`), the cheapest;
- weights: over the mesh (``SpatialCoder.MESH``: the key-frame coder's multi-parallelogram
  :class:`~spectramesh.coding.keyframes.Traversal`, for the vertex domain) or not at all,
  in octave bands of frequency (``SpatialCoder.BANDS``, for the spectral domain, where
  weights decay with frequency but do not correlate between neighbours).

An optional *mean* (vertex domain): ``Z``'s average over the units per channel and frame
(the centroid motion) is removed first and coded as integers with step ``q / sqrt(units)``
(it is added to every unit), delta-predicted over the frames.

Payload (``docs/format.md``, "Trajectory blocks")::

    u8 layout, varint r, f64 q
    f32 s[r]                       scales (>= 0, finite)
    u8 predictor[r]                TemporalPredictor of each component
    u8 weight model                WeightModel: PLAIN, or CONTEXT (MESH only), then
                                   varint band size[groups x CTX_CLASSES]
    entropy bands: [mean (3 x frames)], the temporal residuals of each component group,
                   then the weight residuals of each (component group, unit band), or
                   with CONTEXT of each (component group, context class)

Component groups are ``[0,1), [1,2), [2,4), [4,8), ...``: components of similar scale
share an entropy model, which keeps the per-band model headers few.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ..bitstream.primitives import ByteReader, ByteWriter
from ..errors import UsageError
from .entropy import code_length_bits, read_bands, write_bands
from .keyframes import Traversal

__all__ = [
    "BlockShape",
    "Layout",
    "SpatialCoder",
    "TemporalPredictor",
    "WeightModel",
    "block_header",
    "component_groups",
    "decode_block",
    "encode_block",
    "svd_layout",
]

#: The decoder refuses integer values beyond this (every product stays finite in float64).
_MAX_ABS_INT = 1 << 44
#: ... and scales beyond this.
_MAX_SCALE = 1e300


#: Context modelling of the mesh-predicted weights: the class of a weight is the
#: magnitude class of the residuals of the same unit in the previous CTX_SPAN components
#: (where one part of the mesh moves on its own, all its components have large residuals).
CTX_SPAN = 4
CTX_CLASSES = 5


class WeightModel(IntEnum):
    """How the weight residuals are grouped into entropy bands. Values are fixed forever."""

    PLAIN = 0  #: one band per (component group, unit band)
    CONTEXT = 1  #: MESH only: one band per (component group, context class)


class Layout(IntEnum):
    """Matrix layout of the factorisation. Values are fixed forever."""

    TRAJECTORY = 0
    SHAPE = 1


class SpatialCoder(IntEnum):
    """How the weights are predicted. Not stored: the cluster's tool implies it."""

    MESH = 0
    BANDS = 1


class TemporalPredictor(IntEnum):
    """Prediction of a temporal basis column along the frames. Values are fixed forever."""

    NONE = 0
    DELTA = 1
    LINEAR = 2


@dataclass(frozen=True)
class BlockShape:
    """What the decoder knows of a block before reading it.

    Attributes
    ----------
    units : int
        Spatial units (vertices, or basis functions).
    frames : int
        Frames of the cluster coded by the block.
    spatial : SpatialCoder
    traversal : Traversal or None
        The mesh's prediction order (``MESH``).
    bands : (b+1,) int64 array or None
        Unit band boundaries (``BANDS``), from 0 to ``units``.
    mean : bool
        Whether a mean over the units is coded first.
    """

    units: int
    frames: int
    spatial: SpatialCoder
    traversal: Traversal | None = None
    bands: np.ndarray | None = None
    mean: bool = False

    def max_rank(self, layout: Layout) -> int:
        """Return the largest rank the layout allows."""
        rows, cols = _dims(layout, self.units, self.frames)
        return min(rows, cols)


def _dims(layout: Layout, units: int, frames: int) -> tuple[int, int]:
    return (units, 3 * frames) if layout == Layout.TRAJECTORY else (3 * units, frames)


def _to_matrix(Z: np.ndarray, layout: Layout) -> np.ndarray:
    """``Z (units, 3, frames)`` as the layout's matrix (a view where possible)."""
    u, c, f = Z.shape
    return Z.reshape(u, c * f) if layout == Layout.TRAJECTORY else Z.reshape(u * c, f)


def _from_matrix(M: np.ndarray, layout: Layout, units: int, frames: int) -> np.ndarray:
    return M.reshape(units, 3, frames)


def component_groups(r: int) -> np.ndarray:
    """Return the component group boundaries ``0, 1, 2, 4, 8, ... r`` (``(g+1,)`` int64)."""
    b = [0]
    step = 1
    while b[-1] < r:
        b.append(min(r, b[-1] + step))
        if len(b) > 2:
            step *= 2
    return np.array(b, dtype=np.int64)


def svd_layout(Z: np.ndarray, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Return the singular values and right singular vectors of the layout's matrix.

    Computed from the eigen-decomposition of the smaller Gram matrix (``units`` in the
    hundred thousands against a few hundred columns: seconds, not minutes, and memory
    ``O(rows x cols)``); squaring the condition number only blurs components far below
    any quantisation step.

    Returns
    -------
    s : (p,) float64, descending
    Vt : (p, cols) float64, orthonormal rows
    """
    M = _to_matrix(np.asarray(Z, dtype=np.float64), layout)
    if M.shape[0] >= M.shape[1]:
        w, V = np.linalg.eigh(M.T @ M)
        order = np.argsort(w)[::-1]
        w, V = np.clip(w[order], 0.0, None), V[:, order]
        return np.sqrt(w), np.ascontiguousarray(V.T)
    # wide: right vectors from the left ones, V = M^T U / s
    w, U = np.linalg.eigh(M @ M.T)
    order = np.argsort(w)[::-1]
    w, U = np.clip(w[order], 0.0, None), U[:, order]
    s = np.sqrt(w)
    live = s > s[0] * 1e-12 if s.size else s > 0
    Vt = np.zeros((s.size, M.shape[1]))
    Vt[live] = (M.T @ U[:, live] / s[live]).T
    return s, Vt


def _temporal_residual(pred: TemporalPredictor, x: np.ndarray) -> np.ndarray:
    """Residual of ``x (channels, frames)`` int64 under ``pred`` along the frames."""
    if pred == TemporalPredictor.NONE:
        return x
    z = np.zeros((x.shape[0], 2), dtype=np.int64)
    xp = np.concatenate([z, x], axis=1)
    if pred == TemporalPredictor.DELTA:
        return x - xp[:, 1:-1]
    return x - (2 * xp[:, 1:-1] - xp[:, :-2])


def _temporal_rebuild(pred: TemporalPredictor, res: np.ndarray) -> np.ndarray:
    if pred == TemporalPredictor.NONE:
        return res
    if pred == TemporalPredictor.DELTA:
        return np.cumsum(res, axis=1)
    # x[t] = res[t] + 2 x[t-1] - x[t-2]: the second cumulative sum of res
    return np.cumsum(np.cumsum(res, axis=1), axis=1)


def _best_temporal(x: np.ndarray) -> tuple[TemporalPredictor, np.ndarray]:
    best = None
    for pred in TemporalPredictor:
        res = _temporal_residual(pred, x)
        bits = code_length_bits(res)
        if best is None or bits < best[0]:
            best = (bits, pred, res)
    return best[1], best[2]


def _weight_residuals(IA: np.ndarray, shape: BlockShape, layout: Layout) -> np.ndarray:
    """Weights ``IA (rows, r)`` as the residuals that are coded, ``(units, ch * r)``."""
    ch = 1 if layout == Layout.TRAJECTORY else 3
    W = IA.reshape(shape.units, ch * IA.shape[1])
    if shape.spatial == SpatialCoder.MESH:
        tr = shape.traversal
        return (W - tr.predict(W))[tr.order]
    return W


def _weight_rebuild(R: np.ndarray, shape: BlockShape, layout: Layout, r: int) -> np.ndarray:
    ch = 1 if layout == Layout.TRAJECTORY else 3
    if shape.spatial == SpatialCoder.MESH:
        tr = shape.traversal
        res = np.empty_like(R)
        res[tr.order] = R
        R = tr.reconstruct(res)
    return R.reshape(shape.units * ch, r)


def _weight_bands(W: np.ndarray, shape: BlockShape, layout: Layout, groups: np.ndarray):
    """Split the coded weights ``(units, ch * r)`` into entropy bands."""
    ch = 1 if layout == Layout.TRAJECTORY else 3
    r = W.shape[1] // ch
    W3 = W.reshape(W.shape[0], ch, r)
    rows = [np.array([0, shape.units])] if shape.spatial == SpatialCoder.MESH else \
        [np.asarray(shape.bands, dtype=np.int64)]
    out = []
    for lo, hi in zip(groups[:-1], groups[1:], strict=True):
        for a, b in zip(rows[0][:-1], rows[0][1:], strict=True):
            out.append(W3[a:b, :, lo:hi])
    return out


def _context_classes(W3: np.ndarray, j: int) -> np.ndarray:
    """Context class ``(units, ch)`` of component ``j``'s weights from components before."""
    lo = max(0, j - CTX_SPAN)
    if j == lo:
        return np.zeros(W3.shape[:2], dtype=np.int64)
    a = np.abs(W3[:, :, lo:j]).sum(axis=2)
    # 0 | 1 | 2-3 | 4-7 | >= 8: the bit length of a, capped
    bl = np.zeros(a.shape, dtype=np.int64)
    nz = a > 0
    bl[nz] = np.floor(np.log2(a[nz])).astype(np.int64) + 1
    return np.minimum(bl, CTX_CLASSES - 1)


def _context_bands(W3: np.ndarray, groups: np.ndarray) -> list[np.ndarray]:
    """The weight residuals ``W3 (units, ch, r)`` as (group, class) bands: component by
    component, within a component in (unit, channel) order."""
    out = []
    for lo, hi in zip(groups[:-1], groups[1:], strict=True):
        parts = [[] for _ in range(CTX_CLASSES)]
        for j in range(lo, hi):
            cls = _context_classes(W3, j)
            col = W3[:, :, j]
            for k in range(CTX_CLASSES):
                parts[k].append(col[cls == k])
        out += [np.concatenate(p) if p else np.zeros(0, np.int64) for p in parts]
    return out


def _weight_counts(shape: BlockShape, layout: Layout, groups: np.ndarray) -> list[int]:
    ch = 1 if layout == Layout.TRAJECTORY else 3
    rows = np.array([0, shape.units]) if shape.spatial == SpatialCoder.MESH else \
        np.asarray(shape.bands, dtype=np.int64)
    return [int(b - a) * ch * int(hi - lo)
            for lo, hi in zip(groups[:-1], groups[1:], strict=True)
            for a, b in zip(rows[:-1], rows[1:], strict=True)]


def _check_shape(shape: BlockShape) -> None:
    if shape.units < 1 or shape.frames < 1:
        raise UsageError(f"a block needs units and frames, got {shape.units}, {shape.frames}")
    if shape.spatial == SpatialCoder.MESH:
        if shape.traversal is None or len(shape.traversal.indptr) - 1 != shape.units:
            raise UsageError("a MESH block needs the traversal of its units")
    else:
        b = np.asarray(shape.bands) if shape.bands is not None else None
        if b is None or b.ndim != 1 or b[0] != 0 or b[-1] != shape.units or \
                (np.diff(b) <= 0).any():
            raise UsageError("a BANDS block needs band boundaries from 0 to units")


def _mean_step(q: float, units: int) -> float:
    return q / np.sqrt(units)


@dataclass
class EncodedBlock:
    """What :func:`encode_block` returns.

    Attributes
    ----------
    data : bytes
        The payload.
    Z_hat : (units, 3, frames) float64
        What :func:`decode_block` gives for ``data`` (up to the last bits of the BLAS
        product; nothing downstream feeds back into prediction).
    bits : dict
        Estimated bits of the parts (``mean``, ``temporal``, ``weights``).
    """

    data: bytes
    Z_hat: np.ndarray
    bits: dict


def _row_steps(shape: BlockShape, layout: Layout, weight_steps) -> np.ndarray:
    """The step of every matrix row ``(rows,)`` from the per-band weight steps."""
    ws = np.asarray(weight_steps, dtype=np.float64).reshape(-1)
    rowb = np.array([0, shape.units]) if shape.spatial == SpatialCoder.MESH else \
        np.asarray(shape.bands, dtype=np.int64)
    if ws.size != rowb.size - 1 or not (np.isfinite(ws).all() and (ws > 0).all()):
        raise UsageError(f"weight steps must be {rowb.size - 1} positive numbers")
    per_unit = np.repeat(ws, np.diff(rowb))
    return per_unit if layout == Layout.TRAJECTORY else np.repeat(per_unit, 3)


def encode_block(Z, shape: BlockShape, *, rank: int, step: float, weight_steps=None,
                 layout: Layout = Layout.TRAJECTORY, svd=None,
                 deadzone: float = 0.0) -> EncodedBlock:
    """Code ``Z (units, 3, frames)`` as a rank-``rank`` trajectory block.

    Parameters
    ----------
    Z : (units, 3, frames) array_like of float
    shape : BlockShape
    rank : int
        Components kept (clamped to the layout's maximum), >= 0.
    step : float
        The reference step ``q`` (> 0), in the units of ``Z``: temporal basis column
        ``j`` gets ``q / s_j``, the mean ``q / sqrt(units)``.
    weight_steps : (b,) float array, optional
        The weight step of each unit band (one band for ``MESH``); default ``q`` for all.
        (The decoder is given them: they are the cluster's band steps.)
    layout : Layout
    svd : (s, Vt), optional
        :func:`svd_layout` of ``Z`` (minus its mean when ``shape.mean``), when the caller
        already has it (rate control tries many steps on one factorisation).
    deadzone : float
        Rounding offset towards zero of the weights, in steps (0: plain rounding; 0.1-0.2
        saves rate at low rates for a little error).

    Returns
    -------
    EncodedBlock
    """
    Z = np.asarray(Z, dtype=np.float64)
    _check_shape(shape)
    if Z.shape != (shape.units, 3, shape.frames):
        raise UsageError(f"Z must be ({shape.units}, 3, {shape.frames}), got {Z.shape}")
    q = float(step)
    if not (np.isfinite(q) and q > 0):
        raise UsageError(f"step must be a positive number, got {step}")
    if not np.isfinite(Z).all():
        raise UsageError("Z contains NaN or Inf")
    layout = Layout(layout)
    w = ByteWriter()
    bands, bits = [], {"mean": 0.0, "temporal": 0.0, "weights": 0.0}
    base = np.zeros((1, 3, shape.frames))
    if shape.mean:
        qm = _mean_step(q, shape.units)
        Im = np.rint(Z.mean(axis=0) / qm).astype(np.int64)  # (3, frames)
        base = (Im * qm)[None]
        res = _temporal_residual(TemporalPredictor.DELTA, Im)
        bands.append(res)
        bits["mean"] = code_length_bits(res)
    Zc = Z - base
    M = _to_matrix(Zc, layout)
    rows, cols = M.shape
    r = int(min(max(0, int(rank)), rows, cols))
    if svd is None:
        s, Vt = svd_layout(Zc, layout)
    else:
        s, Vt = svd
    s = np.asarray(s[:r], dtype=np.float64)
    s32 = s.astype(np.float32)
    scale = s32.astype(np.float64)
    live = scale > 0
    E = Vt[:r].T  # (cols, r), unit columns
    with np.errstate(over="ignore"):
        IE = np.zeros((cols, r), dtype=np.int64)
        IE[:, live] = np.rint(E[:, live] * (scale[live] / q)).astype(np.int64)
    E_hat = np.zeros((cols, r))
    E_hat[:, live] = IE[:, live] * (q / scale[live])
    A = np.zeros((rows, r))
    live &= (IE != 0).any(axis=0)  # a column quantised to zero carries nothing
    if live.any():
        # least squares by the normal equations: the quantised columns stay nearly
        # orthogonal, so G is well conditioned (a QR of cols x r would be 20x slower)
        El = E_hat[:, live]
        G = El.T @ El
        G[np.diag_indices_from(G)] *= 1.0 + 1e-12
        try:
            A[:, live] = np.linalg.solve(G, El.T @ M.T).T
        except np.linalg.LinAlgError:  # dependent quantised columns: least squares
            A[:, live] = np.linalg.lstsq(El, M.T, rcond=None)[0].T
    rs = _row_steps(shape, layout, [q] * _n_row_bands(shape) if weight_steps is None
                    else weight_steps)
    x = A / rs[:, None]
    if deadzone > 0:
        x = np.sign(x) * np.maximum(np.abs(x) - float(deadzone), 0.0)
    IA = np.rint(x).astype(np.int64)
    if IA.size and np.abs(IA).max() > _MAX_ABS_INT or IE.size and np.abs(IE).max() > _MAX_ABS_INT:
        raise UsageError("the step is too small for these values")
    ch = 3 if layout == Layout.TRAJECTORY else 1
    preds, temporal = [], []
    for j in range(r):
        pred, res = _best_temporal(IE[:, j].reshape(ch, shape.frames))
        preds.append(pred)
        temporal.append(res)
    groups = component_groups(r)
    for lo, hi in zip(groups[:-1], groups[1:], strict=True):
        band = np.stack(temporal[lo:hi]) if hi > lo else np.zeros(0, np.int64)
        bands.append(band)
        bits["temporal"] += code_length_bits(band)
    W = _weight_residuals(IA, shape, layout)
    wbands = _weight_bands(W, shape, layout, groups)
    model = WeightModel.PLAIN
    wbits = sum(code_length_bits(b) for b in wbands)
    if shape.spatial == SpatialCoder.MESH and r > 1:
        wch = 1 if layout == Layout.TRAJECTORY else 3
        cbands = _context_bands(W.reshape(shape.units, wch, r), groups)
        cbits = sum(code_length_bits(b) for b in cbands) + 8 * sum(
            len(ByteWriter().varint(b.size).getvalue()) for b in cbands)
        if cbits < wbits:
            model, wbands, wbits = WeightModel.CONTEXT, cbands, cbits
    bands += wbands
    bits["weights"] = wbits
    w.u8(int(layout)).varint(r).f64(q)
    w.array(s32, np.float32)
    w.raw(bytes(int(p) for p in preds))
    w.u8(int(model))
    if model == WeightModel.CONTEXT:
        for b in wbands:
            w.varint(b.size)
    write_bands(w, bands)
    Z_hat = _from_matrix((IA * rs[:, None]) @ E_hat.T, layout, shape.units,
                         shape.frames) + base
    return EncodedBlock(w.getvalue(), Z_hat, bits)


def _n_row_bands(shape: BlockShape) -> int:
    return 1 if shape.spatial == SpatialCoder.MESH else int(np.asarray(shape.bands).size - 1)


def block_header(data) -> dict:
    """Return a block's ``layout``, ``rank`` and ``step`` without decoding it."""
    r_ = ByteReader(data, section="trajectory block")
    lid = r_.u8("trajectory layout")
    try:
        layout = Layout(lid).name.lower()
    except ValueError:
        layout = None
    return {"layout": layout, "rank": r_.varint("trajectory rank"),
            "step": r_.f64("trajectory step")}


def decode_block(data, shape: BlockShape, weight_steps=None, *, section: str | None = None,
                 base_offset: int = 0) -> np.ndarray:
    """Decode a block written by :func:`encode_block`; return ``Z_hat (units, 3, frames)``.

    ``weight_steps`` are those given to the encoder (default: the block's ``q``).

    Raises only :class:`~spectramesh.errors.FormatError` subclasses on defective bytes;
    the work is bounded by ``shape`` (the rank cannot exceed the layout's maximum).
    """
    _check_shape(shape)
    r_ = ByteReader(data, section=section, base_offset=base_offset)
    at = r_.pos
    lid = r_.u8("trajectory layout")
    try:
        layout = Layout(lid)
    except ValueError:
        raise r_.corrupt(f"unknown trajectory layout {lid}", at=at) from None
    rows, cols = _dims(layout, shape.units, shape.frames)
    r = r_.varint("trajectory rank", max_value=min(rows, cols))
    at = r_.pos
    q = r_.f64("trajectory step")
    if not q > 0 or q > _MAX_SCALE:
        raise r_.corrupt(f"trajectory step {q} is not a positive number", at=at)
    at = r_.pos
    scale = r_.read_array(np.float32, r, "trajectory scales").astype(np.float64)
    if not (np.isfinite(scale).all() and (scale >= 0).all()):
        raise r_.corrupt("trajectory scales must be finite and non-negative", at=at)
    at = r_.pos
    raw = np.frombuffer(r_.raw(r, "temporal predictors"), dtype=np.uint8)
    if raw.size and raw.max() > max(TemporalPredictor):
        raise r_.corrupt(f"unknown temporal predictor {int(raw.max())}", at=at)
    preds = [TemporalPredictor(int(p)) for p in raw]
    at = r_.pos
    mid = r_.u8("weight model")
    if mid > max(WeightModel) or (mid == WeightModel.CONTEXT and
                                  shape.spatial != SpatialCoder.MESH):
        raise r_.corrupt(f"weight model {mid} not valid here", at=at)
    model = WeightModel(mid)
    ch = 3 if layout == Layout.TRAJECTORY else 1
    wch = 1 if layout == Layout.TRAJECTORY else 3
    groups = component_groups(r)
    counts = [3 * shape.frames] if shape.mean else []
    counts += [int(hi - lo) * ch * shape.frames for lo, hi in zip(groups[:-1], groups[1:],
                                                                   strict=True)]
    if model == WeightModel.CONTEXT:
        at = r_.pos
        ccounts = [r_.varint("context band size", max_value=shape.units * wch * r)
                   for _ in range((groups.size - 1) * CTX_CLASSES)]
        for g, (lo, hi) in enumerate(zip(groups[:-1], groups[1:], strict=True)):
            if sum(ccounts[g * CTX_CLASSES:(g + 1) * CTX_CLASSES]) != shape.units * wch * (
                    hi - lo):
                raise r_.corrupt("context band sizes do not add up", at=at)
        counts += ccounts
    else:
        counts += _weight_counts(shape, layout, groups)
    at = r_.pos
    arrays = read_bands(r_, counts)
    r_.expect_end("trajectory block")
    for a in arrays:
        if a.size and np.abs(a).max() > _MAX_ABS_INT:
            raise r_.corrupt("trajectory value out of range", at=at)
    it = iter(arrays)
    base = np.zeros((1, 3, shape.frames))
    if shape.mean:
        Im = _temporal_rebuild(TemporalPredictor.DELTA, next(it).reshape(3, shape.frames))
        base = (Im * _mean_step(q, shape.units))[None]
    IE = np.zeros((cols, r), dtype=np.int64)
    for lo, hi in zip(groups[:-1], groups[1:], strict=True):
        band = next(it).reshape(hi - lo, ch, shape.frames)
        for j in range(lo, hi):
            IE[:, j] = _temporal_rebuild(preds[j], band[j - lo]).reshape(-1)
    ws = list(it)
    rowb = np.array([0, shape.units]) if shape.spatial == SpatialCoder.MESH else \
        np.asarray(shape.bands, dtype=np.int64)
    nb = rowb.size - 1
    W3 = np.empty((shape.units, wch, r), dtype=np.int64)
    if model == WeightModel.CONTEXT:
        for g, (lo, hi) in enumerate(zip(groups[:-1], groups[1:], strict=True)):
            src = ws[g * CTX_CLASSES:(g + 1) * CTX_CLASSES]
            ptr = [0] * CTX_CLASSES
            for j in range(lo, hi):
                cls = _context_classes(W3, j)
                col = np.empty((shape.units, wch), dtype=np.int64)
                for k in range(CTX_CLASSES):
                    mask = cls == k
                    m = int(mask.sum())
                    if ptr[k] + m > src[k].size:
                        raise r_.corrupt("context band runs out", at=at)
                    col[mask] = src[k][ptr[k]:ptr[k] + m]
                    ptr[k] += m
                W3[:, :, j] = col
            if any(p_ != b_.size for p_, b_ in zip(ptr, src, strict=True)):
                raise r_.corrupt("context band has values left", at=at)
    else:
        k = 0
        for lo, hi in zip(groups[:-1], groups[1:], strict=True):
            for a, b in zip(rowb[:-1], rowb[1:], strict=True):
                W3[a:b, :, lo:hi] = ws[k].reshape(b - a, wch, hi - lo)
                k += 1
        if k != len(ws) or nb * (groups.size - 1) != len(ws):
            raise r_.corrupt("trajectory weight bands do not match", at=at)
    IA = _weight_rebuild(W3.reshape(shape.units, wch * r), shape, layout, r)
    if IA.size and np.abs(IA).max() > _MAX_ABS_INT:
        raise r_.corrupt("decoded trajectory weights out of range", at=at)
    live = scale > 0
    E_hat = np.zeros((cols, r))
    with np.errstate(all="ignore"):
        E_hat[:, live] = IE[:, live] * (q / scale[live])
        rs = _row_steps(shape, layout, [q] * _n_row_bands(shape) if weight_steps is None
                        else weight_steps)
        Z = _from_matrix((IA * rs[:, None]) @ E_hat.T, layout, shape.units,
                         shape.frames) + base
    if not np.isfinite(Z).all():
        raise r_.corrupt("the trajectory block decodes to non-finite values", at=0)
    return Z
