"""The coding of the global motion: each frame's rigid motion in a few bytes.

A rotation becomes a unit quaternion coded "smallest three" (the index of its
largest-magnitude component, made positive, and the other three quantised uniformly on
``[-1/sqrt 2, 1/sqrt 2]``); a translation is quantised with a uniform step. Integers are
delta-coded over time as zigzag varints. Dequantisation uses only ``+ * /`` and ``sqrt``
(correctly rounded in IEEE 754), with every sum written out in a fixed order, so the
decoder's rotations are bit-identical to the encoder's on every machine; it does not go
through :mod:`scipy.spatial.transform`, whose implementation may change between versions.

The motion itself (its convention, the alignment that finds it, the quaternions) is
:mod:`spectramesh.geometry.rigid`'s.
"""

from __future__ import annotations

import numpy as np

from ..bitstream.primitives import ByteReader, ByteWriter
from ..errors import CorruptStreamError, InputError
from ..geometry.rigid import motion_arrays, quaternion_to_rotation, rotation_to_quaternion

__all__ = ["decode_motion", "encode_motion"]

# Translation integers stay below 2**52 so that q * step is exact in float64 arithmetic.
_MAX_TRANS_INT = 1 << 52
_SQRT2 = float(np.sqrt(2.0))


def _rot_scale(rot_bits: int) -> tuple[int, float]:
    qmax = (1 << (rot_bits - 1)) - 1
    return qmax, qmax * _SQRT2


def _dequantise_rotation(idx: np.ndarray, ints: np.ndarray, rot_bits: int) -> np.ndarray:
    """Rotations ``(F, 3, 3)`` from smallest-three integers; shared by encoder and decoder."""
    _, scale = _rot_scale(rot_bits)
    c = ints.astype(np.float64) / scale                  # (F, 3)
    rest = (c[:, 0] * c[:, 0] + c[:, 1] * c[:, 1]) + c[:, 2] * c[:, 2]
    largest = np.sqrt(np.maximum(0.0, 1.0 - rest))
    q = np.empty((idx.shape[0], 4))
    for k in range(4):  # four components, not a loop over data
        others = [j for j in range(4) if j != k]
        sel = idx == k
        q[sel, k] = largest[sel]
        q[np.ix_(sel, others)] = c[sel]
    return quaternion_to_rotation(q)


def encode_motion(R, t, *, rot_bits: int = 16, trans_step: float):
    """Quantise and code the rigid motion of every frame.

    Parameters
    ----------
    R : (F, 3, 3) array_like
        Rotations (``det = +1``), as
        :func:`~spectramesh.geometry.rigid.rigid_alignment` returns them.
    t : (F, 3) array_like
        Translations.
    rot_bits : int
        Bits per quantised quaternion component, 4 to 24. At 16 bits the rotation error
        is below ~4e-5 rad.
    trans_step : float
        Quantisation step of the translation (same unit as the vertices); the error per
        component is at most ``trans_step / 2``.

    Returns
    -------
    data : bytes
        ``u8 rot_bits, f64 trans_step``, then per frame four svarints of rotation (the
        first carries the dropped component's index in its two low bits) and three
        svarints of translation; every integer is the difference to the previous
        frame's (rotation: when the dropped index is unchanged), the first frame's
        the value itself. Typically 5–10 bytes a frame for smooth motion.
    R_hat : (F, 3, 3) float64
        The rotations the decoder will produce (bit-identical).
    t_hat : (F, 3) float64
        The translations the decoder will produce (bit-identical).

    Notes
    -----
    For a closed loop, remove the motion with ``R_hat, t_hat`` (not ``R, t``) before
    the rest of the encoder, so that the decoder's
    :func:`~spectramesh.geometry.rigid.apply_rigid` puts back exactly what was taken out.
    """
    R, t = motion_arrays(R, t)
    if R.ndim != 3:
        raise InputError(f"R must have shape (F, 3, 3), got {R.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError("t contains NaN or Inf")
    rot_bits = int(rot_bits)
    if not 4 <= rot_bits <= 24:
        raise InputError(f"rot_bits must be in [4, 24], got {rot_bits}")
    trans_step = float(trans_step)
    if not np.isfinite(trans_step) or trans_step <= 0:
        raise InputError(f"trans_step must be a positive number, got {trans_step}")
    n = R.shape[0]

    q = rotation_to_quaternion(R)                          # (F, 4), w >= 0
    idx = np.argmax(np.abs(q), axis=1)
    q *= np.where(q[np.arange(n), idx] < 0, -1.0, 1.0)[:, None]
    keep = np.ones((n, 4), dtype=bool)
    keep[np.arange(n), idx] = False
    qmax, scale = _rot_scale(rot_bits)
    rot_ints = np.clip(np.rint(q[keep].reshape(n, 3) * scale), -qmax, qmax).astype(np.int64)

    qt = np.rint(t / trans_step)
    if np.any(np.abs(qt) >= _MAX_TRANS_INT):
        raise InputError("trans_step is too small for the translations' magnitude")
    trans_ints = qt.astype(np.int64)

    # Delta coding over time; rotations only while the dropped index stays the same.
    rot_delta = rot_ints.copy()
    same = np.zeros(n, dtype=bool)
    same[1:] = idx[1:] == idx[:-1]
    rot_delta[same] -= rot_ints[np.flatnonzero(same) - 1]
    trans_delta = np.diff(trans_ints, axis=0, prepend=np.zeros((1, 3), dtype=np.int64))

    w = ByteWriter().u8(rot_bits).f64(trans_step)
    zz = np.where(rot_delta[:, 0] >= 0, 2 * rot_delta[:, 0], -2 * rot_delta[:, 0] - 1)
    for f in range(n):  # per frame, a few bytes each
        w.varint((int(zz[f]) << 2) | int(idx[f]))
        w.svarint(int(rot_delta[f, 1])).svarint(int(rot_delta[f, 2]))
        for c in range(3):
            w.svarint(int(trans_delta[f, c]))

    R_hat = _dequantise_rotation(idx, rot_ints, rot_bits)
    t_hat = trans_ints.astype(np.float64) * trans_step
    return w.getvalue(), R_hat, t_hat


def decode_motion(data, n_frames: int, *, section: str = "MOTION",
                  base_offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Decode the output of :func:`encode_motion`.

    Parameters
    ----------
    data : bytes-like
        Exactly the bytes :func:`encode_motion` returned.
    n_frames : int
        Number of frames coded.
    section, base_offset : str, int
        Name of the section and stream offset of ``data[0]``, quoted in errors.

    Returns
    -------
    R_hat : (F, 3, 3) float64
    t_hat : (F, 3) float64
        Bit-identical to the encoder's ``R_hat, t_hat``.

    Raises
    ------
    TruncatedStreamError
        The bytes end early, or are fewer than the 6 per frame that any frame takes
        (checked before anything is allocated).
    CorruptStreamError
        A value no valid encoder writes (``rot_bits`` out of range, a step that is not
        positive or makes a translation overflow, an integer out of range, a
        non-canonical varint).
    TrailingBytesError
        Bytes follow the last frame.
    """
    n = int(n_frames)
    if n < 0:
        raise CorruptStreamError(f"negative frame count {n}", section=section,
                                 offset=base_offset)
    r = ByteReader(data, section=section, base_offset=base_offset)
    rot_bits = r.u8("rot_bits")
    if not 4 <= rot_bits <= 24:
        raise r.corrupt(f"rot_bits {rot_bits} outside [4, 24]", at=0)
    trans_step = r.f64("trans_step")
    if trans_step <= 0:
        raise r.corrupt(f"trans_step {trans_step} is not positive", at=1)
    qmax, _ = _rot_scale(rot_bits)
    # Each frame takes at least 6 bytes: refuse impossible counts before allocating.
    if n * 6 > r.remaining:
        raise r.truncated(f"motion of {n} frames", n * 6)

    idx = np.empty(n, dtype=np.int64)
    rot_ints = np.empty((n, 3), dtype=np.int64)
    trans_ints = np.empty((n, 3), dtype=np.int64)
    prev_idx = -1
    prev_rot = [0, 0, 0]
    prev_t = [0, 0, 0]
    tmax = _MAX_TRANS_INT - 1
    for f in range(n):  # bounded by the bytes: each pass consumes at least 6
        start = r.pos
        head = r.varint(f"frame {f} rotation")
        k = head & 3
        z = head >> 2
        d = [(z >> 1) if not z & 1 else -((z + 1) >> 1),
             r.svarint(f"frame {f} rotation"), r.svarint(f"frame {f} rotation")]
        cur = [p + v for p, v in zip(prev_rot, d, strict=True)] if k == prev_idx else d
        if any(abs(v) > qmax for v in cur):
            raise r.corrupt(f"frame {f}: rotation integer out of range", at=start)
        cur_t = [p + r.svarint(f"frame {f} translation") for p in prev_t]
        if any(abs(v) > tmax for v in cur_t):
            raise r.corrupt(f"frame {f}: translation integer out of range", at=start)
        idx[f] = k
        rot_ints[f] = cur
        trans_ints[f] = cur_t
        prev_idx, prev_rot, prev_t = k, cur, cur_t
    r.expect_end("motion")
    with np.errstate(over="ignore", invalid="ignore"):
        t_hat = trans_ints.astype(np.float64) * trans_step
    if not np.isfinite(t_hat).all():
        raise r.corrupt(f"trans_step {trans_step} makes a translation overflow", at=1)
    return _dequantise_rotation(idx, rot_ints, rot_bits), t_hat
