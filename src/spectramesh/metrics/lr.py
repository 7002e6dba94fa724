"""Local-rigidity (LR) error, Chen et al. eq. (10)–(11): an as-rigid-as-possible energy.

For one frame with original positions ``v`` and decoded positions ``v'``::

    E(V') = sum_i min_{R_i in SO(3)} sum_{j in N_i} w_ij || R_i (v_i - v_j) - (v'_i - v'_j) ||^2
    w_ij  = 1 / (|N_i| + |N_j|)

The rotation acts on the *original* edge, as in the paper's eq. (10)
(``c_i x (v_i - v_j) - v'_i + v'_j``). (Since a rotation keeps lengths,
``|R e - e'| = |e - R^T e'|``: rotating the decoded edge instead gives the same energy.)
The optimal ``R_i`` is the Kabsch / Sorkine–Alexa solution: with
``S_i = sum_j w_ij (v_i - v_j)(v'_i - v'_j)^T = U diag(s1, s2, s3) W^T`` (``s1 >= s2 >= s3``),
``R_i = W diag(1, 1, d) U^T`` with ``d = det(W U^T) = sign(det S_i)``: the sign fix keeps
``R_i`` a rotation, never a reflection. The minimum is then, in closed form,

    E_i = sum_j w_ij (|e_ij|^2 + |e'_ij|^2) - 2 (s1 + s2 + d s3),

so only singular values are computed (half the cost of a full SVD). Its rounding error
is about 1e-16 of the original's edge energy ``sum w |e|^2`` (so ``lr_rel`` is exact to
about 1e-14 %); tiny negative results of that rounding are clipped to 0.

The LR error of a sequence (eq. 11) is the mean of ``E`` over frames. It has units of
length squared: compare figures across meshes only after normalising (``lr_rel``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import InputError
from ._common import faces_of, pair_of, unique_edges

# Frames per block times edges: bounds the (block, edges, 3, 3) temporaries to about
# 40 MB each.
_BLOCK_EDGE_FRAMES = 1 << 19


def _neighbour_spec(neighbours):
    if isinstance(neighbours, str):
        if neighbours != "ring1":
            raise InputError(
                f"neighbours must be 'ring1' or a positive epsilon, got {neighbours!r}"
            )
        return None
    try:
        eps = float(neighbours)
    except (TypeError, ValueError):
        raise InputError(
            f"neighbours must be 'ring1' or a positive epsilon, got {neighbours!r}"
        ) from None
    if not np.isfinite(eps) or eps <= 0:
        raise InputError(f"epsilon must be a positive finite distance, got {neighbours!r}")
    return eps


def _edge_weights(edges: np.ndarray, n: int):
    """ARAP weights of undirected edges ``(E, 2)`` and the ``(n, E)`` vertex-edge incidence.

    Both directions of an edge contribute the same term ``w e e'^T`` to the covariances
    (``e_ji = -e_ij``), so summing undirected terms over the incidence gives every
    ``S_i = sum_{j in N_i}`` at half the cost.
    """
    a, b = edges[:, 0], edges[:, 1]
    deg = np.bincount(edges.ravel(), minlength=n)
    w = 1.0 / (deg[a] + deg[b]) if edges.size else np.zeros(0)
    k = np.arange(edges.shape[0])
    ones = np.ones(2 * k.size)
    M = sp.csr_matrix((ones, (np.concatenate([a, b]), np.tile(k, 2))), shape=(n, k.size))
    return w, M


def _arap_block(Xa, Xb, edges, w, M):
    """Energies ``(f, V)`` and denominators ``(f,)`` of a block of frames ``(f, V, 3)``."""
    f, n = Xa.shape[:2]
    m = edges.shape[0]
    if m == 0:
        return np.zeros((f, n)), np.zeros(f)
    e = Xa[:, edges[:, 0]] - Xa[:, edges[:, 1]]  # (f, E, 3) original edges
    ep = Xb[:, edges[:, 0]] - Xb[:, edges[:, 1]]  # decoded edges
    we = e * w[None, :, None]
    ee = np.einsum("fdi,fdi->df", we, e)  # w |e|^2
    # Covariances S_i = sum_j w_ij e_ij e'_ij^T and sum_j w_ij (|e|^2 + |e'|^2), summed
    # per vertex by one sparse product.
    C = np.concatenate(
        [
            np.einsum("fdi,fdj->dfij", we, ep).reshape(m, f * 9),
            ee + np.einsum("fdi,fdi->df", ep * w[None, :, None], ep),
        ],
        axis=1,
    )
    sums = np.asarray(M @ C)  # (V, 10 f)
    S = sums[:, : 9 * f].reshape(n, f, 3, 3).transpose(1, 0, 2, 3)
    sq = sums[:, 9 * f :].T  # (f, V)
    s = np.linalg.svd(S, compute_uv=False)  # descending singular values
    d = np.sign(np.linalg.det(S))  # det(W U^T): -1 when the best orthogonal map reflects
    trace = s[..., 0] + s[..., 1] + d * s[..., 2]  # max over rotations of tr(R S)
    energy = np.clip(sq - 2.0 * trace, 0.0, None)
    return energy, 2.0 * ee.sum(axis=0)  # each edge counts once from each end


def _lr_arrays(A, B, faces, neighbours):
    Xa, Xb = pair_of(A, B)
    nf, n = Xa.shape[:2]
    eps = _neighbour_spec(neighbours)
    energy = np.empty((nf, n))
    denom = np.empty(nf)
    if eps is None:
        F = faces_of(A, B, faces, n)
        edges = unique_edges(F)
        w, M = _edge_weights(edges, n)
        step = max(1, _BLOCK_EDGE_FRAMES // max(edges.shape[0], 1))
        for f0 in range(0, nf, step):
            sl = slice(f0, min(nf, f0 + step))
            energy[sl], denom[sl] = _arap_block(Xa[sl], Xb[sl], edges, w, M)
    else:
        # The paper's N_i = {j : ||v_j - v_i|| < eps} on the original of each frame; i itself
        # is left out (it adds nothing to the sum, but would change |N_i| in the weights).
        r = np.nextafter(eps, 0.0)  # query_pairs keeps distances <= r: make it strict
        for f in range(nf):
            pairs = cKDTree(Xa[f]).query_pairs(r, output_type="ndarray").astype(np.int64)
            pairs = pairs.reshape(-1, 2)
            w, M = _edge_weights(pairs, n)
            energy[f : f + 1], denom[f : f + 1] = _arap_block(
                Xa[f : f + 1], Xb[f : f + 1], pairs, w, M
            )
    return energy, denom


def lr_energy(A, B, faces=None, neighbours="ring1") -> np.ndarray:
    """Return the ARAP energy of every vertex in every frame, ``(F, V) float64``.

    Parameters
    ----------
    A : (F, V, 3) array_like or Animation
        The original animation (its positions define the neighbourhoods).
    B : (F, V, 3) array_like or Animation
        The decoded animation.
    faces : (T, 3) array_like of int, optional
        Triangles; taken from ``A`` or ``B`` when they are Animations. Needed for
        ``neighbours="ring1"`` only.
    neighbours : "ring1" or float
        ``"ring1"`` (default): ``N_i`` = the mesh neighbours of ``i`` (shared edges).
        A float ``eps``: the paper's ε-ball, ``N_i = {j != i : ||v_j - v_i|| < eps}``, with
        distances measured in each frame's original positions (units of ``A``). Keep it to
        a few edge lengths: the number of pairs grows with the cube of ``eps``.

    Returns
    -------
    (F, V) float64
        Row ``f`` holds each vertex's term of eq. (10) for frame ``f``; ``row.sum()`` is
        ``E_{V_f}(V'_f)``.
    """
    return _lr_arrays(A, B, faces, neighbours)[0]


def lr_energy_and_reference(A, B, faces=None, neighbours="ring1"):
    """Return the ARAP energies and each frame's reference energy, from one pass.

    Parameters are those of :func:`lr_energy`.

    Returns
    -------
    energy : (F, V) float64
        As :func:`lr_energy`.
    reference : (F,) float64
        The original's own edge energy of each frame, ``sum_i sum_{j in N_i} w_ij
        |v_i - v_j|^2``: what :func:`lr_rel` divides by (``lr_rel = 100 *
        energy.sum() / reference.sum()``).
    """
    return _lr_arrays(A, B, faces, neighbours)


def lr_reference(A, faces=None, neighbours="ring1") -> np.ndarray:
    """Return ``(F,) float64``: each frame's own edge energy ``sum_i sum_{j in N_i} w_ij
    |v_i - v_j|^2``, the denominator of :func:`lr_rel` (``lr_rel = 100 * lr_error /
    lr_reference(A).mean()``), without the rotations (a fraction of an LR pass).

    It scales with the square of the mesh size, as :func:`lr_error` does: rate control
    turns a scale-free LR_rel target into an LR one with it. Parameters are those of
    :func:`lr_energy` (only the original is needed).
    """
    if _neighbour_spec(neighbours) is not None:
        return _lr_arrays(A, A, faces, neighbours)[1]
    Xa, _ = pair_of(A, A)
    nf, n = Xa.shape[:2]
    F = faces_of(A, A, faces, n)
    edges = unique_edges(F)
    w, _ = _edge_weights(edges, n)
    out = np.zeros(nf)
    if edges.shape[0] == 0:
        return out
    step = max(1, _BLOCK_EDGE_FRAMES // max(edges.shape[0], 1))
    for f0 in range(0, nf, step):
        e = Xa[f0:f0 + step, edges[:, 0]] - Xa[f0:f0 + step, edges[:, 1]]
        we = e * w[None, :, None]
        # (the expression of _arap_block's denominator, so that the two agree exactly)
        out[f0:f0 + step] = 2.0 * np.einsum("fdi,fdi->df", we, e).sum(axis=0)
    return out


def lr_error(A, B, faces=None, neighbours="ring1") -> float:
    """Return the LR error, eq. (11): the ARAP energy of eq. (10) averaged over frames.

    Parameters are those of :func:`lr_energy`. The value has units of length squared
    (it scales with the square of the mesh size); see :func:`lr_rel` for a scale-free one.
    """
    return float(lr_energy(A, B, faces, neighbours).sum(axis=1).mean())


def lr_per_frame(A, B, faces=None, neighbours="ring1") -> np.ndarray:
    """Return ``(F,) float64``: the ARAP energy of each frame; its mean is :func:`lr_error`."""
    return lr_energy(A, B, faces, neighbours).sum(axis=1)


def lr_per_vertex(A, B, faces=None, neighbours="ring1") -> np.ndarray:
    """Return ``(V,) float64``: each vertex's energy averaged over frames; sums to ``lr_error``."""
    return lr_energy(A, B, faces, neighbours).mean(axis=0)


def lr_errors(A, B, faces=None, neighbours="ring1") -> tuple[float, float]:
    """Return ``(lr_error, lr_rel)`` from one ARAP pass (each alone costs a full pass).

    Parameters are those of :func:`lr_energy`; the values are those of :func:`lr_error`
    and :func:`lr_rel`.

    Raises
    ------
    InputError
        When the original has no neighbour pairs of non-zero length (``lr_rel`` undefined).
    """
    energy, denom = _lr_arrays(A, B, faces, neighbours)
    total = denom.sum()
    if total <= 0.0:
        raise InputError("lr_rel undefined: the original has no neighbours at non-zero distance")
    return float(energy.sum(axis=1).mean()), float(100.0 * energy.sum() / total)


def lr_rel(A, B, faces=None, neighbours="ring1") -> float:
    """Return the LR energy relative to the original's own edge energy, in percent.

    ``100 * sum_f E_f / sum_f sum_i sum_{j in N_i} w_ij |v_i - v_j|^2`` (totals over all
    frames, i.e. the ratio of the frame means), with ``E_f`` the energy of eq. (10).
    Unchanged when both animations are scaled together (scale ``epsilon`` with them);
    a uniform scaling ``B = s A`` (``s > 0``) gives exactly ``100 (1 - s)^2``.

    Raises
    ------
    InputError
        When the original has no neighbour pairs of non-zero length.
    """
    return lr_errors(A, B, faces, neighbours)[1]
