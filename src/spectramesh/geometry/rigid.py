"""Rigid alignment of frames (Chen et al. 3.1.1): the global motion and quaternions.

Convention (column vectors, as the paper's eq. 1): the motion ``(R_f, t_f)`` of frame ``f``
maps the reference onto that frame,

    X_f[i] ≈ R_f @ reference[i] + t_f,

which for ``(V, 3)`` row arrays reads ``X_f ≈ reference @ R_f.T + t_f``. Removing it gives
the aligned frame ``aligned_f = (X_f - t_f) @ R_f`` (:func:`align_frames`); putting it
back is ``X_f = aligned_f @ R_f.T + t_f`` (:func:`apply_rigid`). The two are inverses up
to floating-point rounding.

:func:`quaternion_to_rotation` writes its arithmetic out in a fixed order, so that the
coded motion (:mod:`spectramesh.coding.motion`) decodes to the same bits on every machine.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError

__all__ = [
    "align_frames",
    "apply_rigid",
    "motion_arrays",
    "quaternion_to_rotation",
    "rigid_alignment",
    "rigid_transform",
    "rotation_to_quaternion",
]

# --------------------------------------------------------------------------- alignment


def _as_points(A, name: str) -> np.ndarray:
    A = np.asarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] != 3 or A.shape[0] == 0:
        raise InputError(f"{name} must have shape (n, 3) with n >= 1, got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise InputError(f"{name} contains NaN or Inf")
    return A


def _as_weights(weights, n: int) -> np.ndarray:
    if weights is None:
        return np.full(n, 1.0 / n)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape[0] != n:
        raise InputError(f"{w.shape[0]} weights for {n} points")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InputError("weights must be finite and non-negative")
    total = w.sum()
    if total <= 0:
        raise InputError("weights sum to zero")
    return w / total


def _kabsch(A: np.ndarray, B: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched Kabsch: ``A (n,3)``, ``B (F,n,3)``, ``w (n,)`` summing to one."""
    ca = w @ A                                           # (3,)
    cb = np.einsum("n,fnj->fj", w, B)                    # (F, 3)
    # H = sum_i w_i a_i b_i^T with centred points; R = V diag(1, 1, d) U^T for H = U S V^T.
    H = np.einsum("ni,fnj->fij", (A - ca) * w[:, None], B - cb[:, None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.matmul(U, Vt)))
    d[d == 0] = 1.0
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.matmul(np.matmul(Vt.transpose(0, 2, 1), D), U.transpose(0, 2, 1))
    t = cb - np.einsum("fij,j->fi", R, ca)
    return R, t


def rigid_transform(A, B, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Return the rotation and translation that best map points ``A`` onto ``B``.

    Minimises ``sum_i w_i |R a_i + t - b_i|^2`` over rotations ``R`` (``det R = +1``:
    reflections are excluded) and translations ``t`` (Kabsch / Besl–McKay, by SVD).

    Parameters
    ----------
    A, B : (n, 3) array_like
        Corresponding points.
    weights : (n,) array_like, optional
        Non-negative weights (uniform by default).

    Returns
    -------
    R : (3, 3) float64
        Rotation, ``B ≈ A @ R.T + t``.
    t : (3,) float64

    Notes
    -----
    Degenerate input (one point, collinear or coincident points) returns a finite
    rotation; where the rotation is not determined by the points, any minimiser may be
    returned.
    """
    A = _as_points(A, "A")
    B = _as_points(B, "B")
    if A.shape != B.shape:
        raise InputError(f"A and B differ in shape: {A.shape} vs {B.shape}")
    R, t = _kabsch(A, B[None], _as_weights(weights, A.shape[0]))
    return R[0], t[0]


def rigid_alignment(X, reference, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Return, for every frame, the rigid motion that maps ``reference`` onto it.

    Parameters
    ----------
    X : (F, V, 3) array_like
        The frames.
    reference : (V, 3) array_like
        The reference shape (the paper uses frame 0).
    weights : (V,) array_like, optional
        Non-negative per-vertex weights (uniform by default; vertex areas are a choice
        that does not depend on the sampling density).

    Returns
    -------
    R : (F, 3, 3) float64
        Rotations, ``X[f] ≈ reference @ R[f].T + t[f]``.
    t : (F, 3) float64
    """
    A = _as_points(reference, "reference")
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != A.shape:
        raise InputError(f"X must have shape (F, {A.shape[0]}, 3), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("X contains NaN or Inf")
    return _kabsch(A, X, _as_weights(weights, A.shape[0]))


def motion_arrays(R, t) -> tuple[np.ndarray, np.ndarray]:
    """Return the rigid motion ``R, t`` as float64 arrays of matching shapes.

    Parameters
    ----------
    R : (F, 3, 3) or (3, 3) array_like
        Rotations.
    t : (F, 3) or (3,) array_like
        Translations.

    Returns
    -------
    R : (F, 3, 3) or (3, 3) float64
    t : (F, 3) or (3,) float64

    Raises
    ------
    InputError
        When the shapes do not match.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,) or R.shape[:-2] != t.shape[:-1]:
        raise InputError(f"R must be (F, 3, 3) and t (F, 3); got {R.shape} and {t.shape}")
    return R, t


def align_frames(X, R, t) -> np.ndarray:
    """Return the frames with their rigid motion removed: ``(X[f] - t[f]) @ R[f]``.

    Parameters
    ----------
    X : (F, V, 3) or (V, 3) array_like
    R : (F, 3, 3) or (3, 3) array_like
    t : (F, 3) or (3,) array_like

    Returns
    -------
    (F, V, 3) or (V, 3) float64
        The inverse of :func:`apply_rigid`.
    """
    R, t = motion_arrays(R, t)
    X = np.asarray(X, dtype=np.float64)
    return np.matmul(X - t[..., None, :], R)


def apply_rigid(Y, R, t) -> np.ndarray:
    """Return the frames moved by their rigid motion: ``Y[f] @ R[f].T + t[f]``.

    Parameters
    ----------
    Y : (F, V, 3) or (V, 3) array_like
    R : (F, 3, 3) or (3, 3) array_like
    t : (F, 3) or (3,) array_like

    Returns
    -------
    (F, V, 3) or (V, 3) float64
        The inverse of :func:`align_frames`.
    """
    R, t = motion_arrays(R, t)
    Y = np.asarray(Y, dtype=np.float64)
    return np.matmul(Y, np.swapaxes(R, -1, -2)) + t[..., None, :]


# --------------------------------------------------------------------------- quaternions


def rotation_to_quaternion(R) -> np.ndarray:
    """Return unit quaternions ``(w, x, y, z)`` of rotation matrices, with ``w >= 0``.

    Parameters
    ----------
    R : (..., 3, 3) array_like
        Rotation matrices (``det = +1``); slightly non-orthogonal input is projected to
        the nearest rotation.

    Returns
    -------
    (..., 4) float64
        Canonical hemisphere: ``w >= 0``, and where ``w == 0`` the first non-zero of
        ``x, y, z`` is positive.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise InputError(f"R must have shape (..., 3, 3), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise InputError("R contains NaN or Inf")
    if np.any(np.linalg.det(R) <= 0):
        raise InputError("R holds a reflection or a singular matrix, not a rotation")
    flat = R.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat(canonical=True, scalar_first=True)
    return np.asarray(q, dtype=np.float64).reshape(R.shape[:-2] + (4,))


def quaternion_to_rotation(q) -> np.ndarray:
    """Return the rotation matrices of quaternions ``(w, x, y, z)``.

    The quaternions are normalised first; the arithmetic is written out in a fixed
    order (no library call), so the result is bit-identical on every IEEE 754 machine.

    Parameters
    ----------
    q : (..., 4) array_like
        Quaternions, scalar first; need not be unit, must not be zero.

    Returns
    -------
    (..., 3, 3) float64
        ``R @ v`` rotates the column vector ``v`` by ``q``.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise InputError(f"q must have shape (..., 4), got {q.shape}")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n2 = ((w * w + x * x) + y * y) + z * z
    if not np.all(np.isfinite(n2)) or np.any(n2 == 0):
        raise InputError("quaternions must be finite and non-zero")
    s = 1.0 / np.sqrt(n2)
    w, x, y, z = w * s, x * s, y * s, z * s
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - w * z)
    R[..., 0, 2] = 2.0 * (x * z + w * y)
    R[..., 1, 0] = 2.0 * (x * y + w * z)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - w * x)
    R[..., 2, 0] = 2.0 * (x * z - w * y)
    R[..., 2, 1] = 2.0 * (y * z + w * x)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R
