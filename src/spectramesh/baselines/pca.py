"""PCA baselines: shape space (Alexa & Müller 2000) and trajectory space (CoDDyaC, 2007).

Both factor a centred data matrix ``A ≈ L R`` (thin SVD, ``k`` components), quantise
both factors uniformly and entropy-code the integers. The steps follow the high-rate
optimum for the squared error of the product: an entry's step is inversely proportional
to the square root of how much it weighs in the reconstruction (a basis entry of
component ``j`` weighs ``s_j**2``, a coefficient weighs ``|basis_j|**2``, a mean entry
the number of rows it is added to). One number ``q`` sets them all; by default it is
chosen so that the quantisation error is ``balance`` times the truncation error of the
``k`` components (``q = balance * ||A - A_k|| / sqrt(entries / 12)``, never below
``2**-16`` of the bounding-box diagonal). On horse_gallop, balance 2 put the points of a
sweep over ``k`` on the lower hull of a (k, balance) grid (0.25 to 4) within a few percent.

The encoders work closed-loop: the coefficients are fitted (least squares) to the
*decoded* basis and mean, as the decoder will use them.
"""

from __future__ import annotations

import numpy as np

from ..animation import Animation
from ..coding import entropy
from ..coding.keyframes import coding_order, read_keyframes, write_keyframes
from ..coding.motion import decode_motion, encode_motion
from ..errors import InputError
from ..geometry.rigid import align_frames, apply_rigid, rigid_alignment
from .base import (
    Codec,
    animation_of,
    bounding_cube,
    check_animation,
    diagonal,
    is_large,
    read_frame,
    write_frame,
)

VERSION = 1
# Smallest default step, relative to the diagonal: when k components capture the input
# (almost) exactly, the balance rule would ask for no error at all.
_MIN_REL_STEP = 2.0**-16


def thin_svd(A: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Return the first ``k`` singular triplets of ``A`` and the truncation error.

    Returns
    -------
    U : (m, k) float64
    s : (k,) float64
    Vt : (k, n) float64
    tail : float
        ``sqrt(sum of the squared singular values after the k-th)``, ``||A - U s Vt||_F``.
    """
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    # a canonical sign per component (largest entry of Vt positive): reproducible output
    flip = np.sign(Vt[np.arange(len(s)), np.argmax(np.abs(Vt), axis=1)])
    flip[flip == 0] = 1.0
    U, Vt = U * flip, Vt * flip[:, None]
    tail = float(np.sqrt(np.sum(s[k:] ** 2)))
    return U[:, :k], s[:k], Vt[:k], tail


def balanced_step(tail: float, entries: int, balance: float, scale: float) -> float:
    """Return the step ``q`` whose quantisation error is ``balance`` times ``tail``."""
    q = balance * tail / np.sqrt(max(entries, 1) / 12.0)
    return float(max(q, _MIN_REL_STEP * scale))


def _check_common(animation, components, balance, step):
    anim = check_animation(animation)
    k = int(components)
    if k < 1:
        raise InputError(f"components must be >= 1, got {components}")
    if step is None and not (np.isfinite(balance) and balance > 0):
        raise InputError(f"balance must be a positive number, got {balance}")
    if step is not None and not (np.isfinite(step) and step > 0):
        raise InputError(f"step must be a positive number, got {step}")
    return anim, k


def _column_norms(B: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(B * B, axis=0))


def _fit(basis: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Least-squares coefficients ``W (k, cols)`` with ``basis @ W ≈ A``."""
    return np.linalg.lstsq(basis, A, rcond=None)[0]


# --------------------------------------------------------------------------- shape space


class ShapePCA(Codec):
    """Alexa & Müller: PCA of the frames (shape space) after removing the rigid motion."""

    name = "shape_pca"
    label = "Shape-space PCA"
    reference = "Alexa & Müller, Representing animations by principal components, EG 2000"
    leaves_out = (
        "The paper removes an affine transform per frame; here a rigid one (rotation and "
        "translation, spectramesh's motion coder) because an affine fit is ill-posed on "
        "flat frames. The paper does not say how the mean shape is stored: it is coded by "
        "spectramesh's static coder (parallelogram prediction). Basis and coefficients "
        "are uniformly quantised with rate-optimal steps and entropy-coded without "
        "prediction, as in the paper (no later basis compression)."
    )

    def encode(self, animation, *, components: int = 16, balance: float = 2.0,
               step: float | None = None) -> bytes:
        """Return the stream of ``animation``.

        Parameters
        ----------
        animation : Animation
        components : int
            Number of principal components ``k`` (at most frames - 1 are useful).
        balance : float
            Quantisation error over truncation error, when ``step`` is None.
        step : float, optional
            The step ``q`` relative to the bounding-box diagonal (overrides ``balance``).
        """
        anim, k = _check_common(animation, components, balance, step)
        X, Fc = anim.vertices, anim.faces
        nf, n = X.shape[:2]
        diag = diagonal(X) or 1.0
        R, t = rigid_alignment(X, X[0])
        motion, R_hat, t_hat = encode_motion(R, t, rot_bits=16, trans_step=1e-5 * diag)
        M = align_frames(X, R_hat, t_hat).reshape(nf, 3 * n)
        k = min(k, nf)
        _, s, Vt, tail = thin_svd(M - M.mean(axis=0), k)
        q = (float(step) * diag if step is not None
             else balanced_step(tail, 3 * n * (k + 1) + nf * k, balance, diag))
        w = write_frame(self.name, VERSION, anim)
        w.f64(q).varint(k).blob(motion)
        # the mean shape weighs nf: step q / sqrt(nf) on the static coder's grid
        _, extent = bounding_cube(M.mean(axis=0).reshape(1, n, 3))
        bits = int(np.clip(np.ceil(np.log2(extent * np.sqrt(nf) / q + 1.0)), 4, 24))
        mean = write_keyframes(w, M.mean(axis=0).reshape(n, 3), Fc, bits=bits)[0].reshape(-1)
        IB = np.rint((Vt.T * s) / q).astype(np.int64)  # basis (3n, k), step q
        B = IB * q
        norms = _column_norms(B)
        live = norms > 0
        W = np.zeros((k, nf))
        if live.any():
            W[live] = _fit(B[:, live], (M - mean).T)
        IW = np.rint(W * (norms / q)[:, None]).astype(np.int64)  # step q / |B_j|
        entropy.write_bands(w, list(IB.T))
        entropy.write_bands(w, list(IW))
        return w.getvalue()

    def decode(self, data) -> Animation:
        """Return the :class:`~spectramesh.Animation` of a stream from :meth:`encode`."""
        fr = read_frame(data, self.name, VERSION)
        r = fr.reader
        nf, n = fr.n_frames, fr.n_vertices
        at = r.pos
        q = r.f64("step")
        k = r.varint("components", max_value=nf)
        if not q > 0 or k < 1:
            raise r.corrupt(f"step {q} / components {k} not valid", at=at)
        R_hat, t_hat = decode_motion(r.blob("motion"), nf)
        (mean,) = read_keyframes(r, fr.faces, n).reshape(1, -1)
        IB = np.stack(entropy.read_bands(r, [3 * n] * k), axis=1)
        IW = np.stack(entropy.read_bands(r, [nf] * k), axis=0)
        r.expect_end(self.name)
        B = IB * q
        norms = _column_norms(B)
        W = np.zeros((k, nf))
        live = norms > 0
        W[live] = IW[live] * (q / norms[live])[:, None]
        Y = (mean + (B @ W).T).reshape(nf, n, 3)
        return animation_of(fr, apply_rigid(Y, R_hat, t_hat))

    def sweep(self, quick: bool = False, animation=None) -> list[dict]:
        """Components 4-32 below the frame count (quick: 8, 12, 16), balance 2."""
        ks = (8, 12, 16) if quick else ((4, 8, 16, 24, 32) if is_large(animation)
                                        else (4, 8, 12, 16, 20, 24, 32))
        if animation is not None:
            ks = tuple(k for k in ks if k < animation.n_frames) or (max(1, animation.n_frames
                                                                        - 1),)
        return [{"components": k} for k in ks]


# --------------------------------------------------------------------------- trajectory space


class TrajectoryPCA(Codec):
    """CoDDyaC: PCA of the vertex trajectories, coefficients predicted over the mesh."""

    name = "coddyac"
    label = "CoDDyaC (trajectory PCA)"
    reference = ("Váša & Skala, CoDDyaC: Connectivity Driven Dynamic Mesh Compression, "
                 "3DTV-CON 2007")
    leaves_out = (
        "Coefficients are predicted by the parallelogram rule on integers along a "
        "breadth-first face traversal (CoDDyaC: an Edgebreaker-like traversal with "
        "parallelogram / neighbour prediction); the basis is uniformly quantised with "
        "rate-optimal steps and entropy-coded without prediction (no COBRA-style basis "
        "compression, which came later); residuals go to spectramesh's rANS coder, one "
        "model per component."
    )

    def encode(self, animation, *, components: int = 16, balance: float = 2.0,
               step: float | None = None) -> bytes:
        """Return the stream of ``animation``; parameters as :meth:`ShapePCA.encode`."""
        anim, k = _check_common(animation, components, balance, step)
        X, Fc = anim.vertices, anim.faces
        nf, n = X.shape[:2]
        diag = diagonal(X) or 1.0
        M = X.transpose(1, 2, 0).reshape(n, 3 * nf)  # row v: x(t), y(t), z(t)
        k = min(k, 3 * nf, n)
        _, s, Vt, tail = thin_svd(M - M.mean(axis=0), k)
        q = (float(step) * diag if step is not None
             else balanced_step(tail, n * k + 3 * nf * (k + 1), balance, diag))
        # mean trajectory: weighs n, step q / sqrt(n); delta along time
        qm = q / np.sqrt(n)
        Imean = np.rint(M.mean(axis=0) / qm).astype(np.int64)
        mean = Imean * qm
        s32 = s.astype(np.float32)
        scale = s32.astype(np.float64)
        IE = np.rint(Vt.T * (scale / q)).astype(np.int64)  # basis (3nf, k), step q / s_j
        live = scale > 0
        E = np.zeros(IE.shape)
        E[:, live] = IE[:, live] * (q / scale[live])
        C = np.zeros((n, k))
        if live.any():
            C[:, live] = _fit(E[:, live], (M - mean).T).T
        IC = np.rint(C / q).astype(np.int64)  # coefficients (n, k), step q
        tr = coding_order(Fc, n)
        res = (IC - tr.predict(IC))[tr.order]
        w = write_frame(self.name, VERSION, anim)
        w.f64(q).varint(k)
        w.array(s32, np.float32)
        entropy.write_bands(w, [np.diff(Imean, prepend=0)])
        entropy.write_bands(w, list(IE.T))
        entropy.write_bands(w, list(res.T))
        return w.getvalue()

    def decode(self, data) -> Animation:
        """Return the :class:`~spectramesh.Animation` of a stream from :meth:`encode`."""
        fr = read_frame(data, self.name, VERSION)
        r = fr.reader
        nf, n = fr.n_frames, fr.n_vertices
        at = r.pos
        q = r.f64("step")
        k = r.varint("components", max_value=min(3 * nf, n))
        if not q > 0 or k < 1:
            raise r.corrupt(f"step {q} / components {k} not valid", at=at)
        at = r.pos
        scale = r.read_array(np.float32, k, "singular values").astype(np.float64)
        if not np.all(np.isfinite(scale) & (scale >= 0)):
            raise r.corrupt("singular values must be finite and non-negative", at=at)
        (dmean,) = entropy.read_bands(r, [3 * nf])
        IE = np.stack(entropy.read_bands(r, [3 * nf] * k), axis=1)
        res = np.stack(entropy.read_bands(r, [n] * k), axis=1)
        r.expect_end(self.name)
        mean = np.cumsum(dmean) * (q / np.sqrt(n))
        live = scale > 0
        E = np.zeros(IE.shape)
        E[:, live] = IE[:, live] * (q / scale[live])
        tr = coding_order(fr.faces, n)
        R = np.empty_like(res)
        R[tr.order] = res
        IC = tr.reconstruct(R)
        M = mean + (IC * q) @ E.T
        return animation_of(fr, M.reshape(n, 3, nf).transpose(2, 0, 1))

    def sweep(self, quick: bool = False, animation=None) -> list[dict]:
        """Components 8-64 (quick: 12, 24, 48), balance 2."""
        ks = (12, 24, 48) if quick else ((8, 16, 24, 32, 48) if is_large(animation)
                                         else (8, 12, 16, 24, 32, 48, 64))
        if animation is not None:
            top = min(3 * animation.n_frames, animation.n_vertices)
            ks = tuple(k for k in ks if k <= top) or (top,)
        return [{"components": k} for k in ks]

