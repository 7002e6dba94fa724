"""Rigid alignment (spectramesh.geometry.rigid) and motion coding (spectramesh.coding.motion)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spectramesh.coding.motion import decode_motion, encode_motion
from spectramesh.errors import (
    CorruptStreamError,
    InputError,
    TrailingBytesError,
    TruncatedStreamError,
)
from spectramesh.geometry.rigid import (
    align_frames,
    apply_rigid,
    quaternion_to_rotation,
    rigid_alignment,
    rigid_transform,
    rotation_to_quaternion,
)
from spectramesh.samples.synthetic import bend_animation, bumpy_sphere


def _rotations(n, seed=0):
    return Rotation.random(n, random_state=seed).as_matrix()


def _angle(Ra, Rb):
    """Rotation angle of Ra^T Rb, per frame."""
    c = (np.trace(np.matmul(np.swapaxes(Ra, -1, -2), Rb), axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1, 1))


def test_kabsch_recovers_known_motion():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(50, 3))
    R0 = _rotations(1, 1)[0]
    t0 = np.array([1.0, -2.0, 30.0])
    R, t = rigid_transform(A, A @ R0.T + t0)
    np.testing.assert_allclose(R, R0, atol=1e-12)
    np.testing.assert_allclose(t, t0, atol=1e-12)


def test_kabsch_weights_ignore_outliers():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(30, 3))
    R0 = _rotations(1, 2)[0]
    B = A @ R0.T + 0.5
    B[:5] += rng.normal(size=(5, 3)) * 10        # outliers with zero weight
    w = np.ones(30)
    w[:5] = 0
    R, t = rigid_transform(A, B, weights=w)
    np.testing.assert_allclose(R, R0, atol=1e-12)
    np.testing.assert_allclose(t, 0.5, atol=1e-12)


def test_kabsch_reflection_gives_rotation():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(40, 3))
    B = A * np.array([-1.0, 1.0, 1.0])              # a mirror image: best fit is a reflection
    R, t = rigid_transform(A, B)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.all(np.isfinite(t))


@pytest.mark.parametrize("kind", ["point", "collinear", "coincident", "planar"])
def test_kabsch_degenerate_is_finite(kind):
    rng = np.random.default_rng(3)
    if kind == "point":
        A = np.array([[1.0, 2.0, 3.0]])
    elif kind == "collinear":
        A = np.outer(np.linspace(-1, 1, 7), [1.0, 2.0, -0.5])
    elif kind == "coincident":
        A = np.tile([[0.3, 0.1, 2.0]], (6, 1))
    else:
        A = np.c_[rng.normal(size=(10, 2)), np.zeros(10)]
    R0 = _rotations(1, 4)[0]
    B = A @ R0.T + np.array([5.0, 0.0, -1.0])
    R, t = rigid_transform(A, B)
    assert np.all(np.isfinite(R)) and np.all(np.isfinite(t))
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(A @ R.T + t, B, atol=1e-10)   # the points are still matched


def test_kabsch_rejects_bad_input():
    with pytest.raises(InputError):
        rigid_transform(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(InputError):
        rigid_transform(np.full((3, 3), np.nan), np.zeros((3, 3)))
    with pytest.raises(InputError):
        rigid_transform(np.eye(3), np.eye(3), weights=[0, 0, 0])


def test_rigid_alignment_convention_and_inverse():
    V, F = bumpy_sphere(2)
    X = bend_animation(V, F, frames=6).vertices
    R, t = rigid_alignment(X, X[0])
    assert R.shape == (6, 3, 3) and t.shape == (6, 3)
    for f in range(6):                              # batched equals one at a time
        Rf, tf = rigid_transform(X[0], X[f])
        np.testing.assert_allclose(R[f], Rf, atol=1e-12)
        np.testing.assert_allclose(t[f], tf, atol=1e-12)
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-12)
    Y = align_frames(X, R, t)
    np.testing.assert_allclose(apply_rigid(Y, R, t), X, atol=1e-12)
    # Aligned frames are closer to the reference than the raw ones.
    assert np.linalg.norm(Y - X[0]) < np.linalg.norm(X - X[0])


def test_rigid_alignment_of_moved_copies():
    V, _ = bumpy_sphere(2)
    Rs = _rotations(5, 5)
    ts = np.random.default_rng(5).normal(size=(5, 3)) * 10
    X = apply_rigid(np.broadcast_to(V, (5,) + V.shape), Rs, ts)
    R, t = rigid_alignment(X, V)
    np.testing.assert_allclose(R, Rs, atol=1e-10)
    np.testing.assert_allclose(t, ts, atol=1e-10)
    np.testing.assert_allclose(align_frames(X, R, t), np.broadcast_to(V, X.shape), atol=1e-10)


def test_identical_frames_give_identity():
    V, _ = bumpy_sphere(1)
    R, t = rigid_alignment(np.stack([V] * 4), V)
    np.testing.assert_allclose(R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(t, 0, atol=1e-12)


def test_quaternions_round_trip_and_hemisphere():
    R = np.concatenate([_rotations(50, 6), [np.eye(3), np.diag([1.0, -1.0, -1.0])]])
    q = rotation_to_quaternion(R)
    assert q.shape == (52, 4)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-12)
    # Same convention as scipy (scalar first, active rotation).
    ref = Rotation.from_quat(q, scalar_first=True).as_matrix()
    np.testing.assert_allclose(quaternion_to_rotation(q), ref, atol=1e-12)
    # Non-unit input is normalised; q and -q are the same rotation.
    np.testing.assert_allclose(quaternion_to_rotation(-3 * q), R, atol=1e-12)


def test_quaternion_rejects_reflection():
    with pytest.raises(InputError):
        rotation_to_quaternion(np.diag([-1.0, 1.0, 1.0]))
    with pytest.raises(InputError):
        quaternion_to_rotation(np.zeros(4))


def _smooth_motion(n=40):
    s = np.linspace(0, 1, n)
    rv = np.stack([0.2 * np.sin(3 * s), 3.5 * s, 0.1 * s], axis=1)   # passes 180 degrees
    R = Rotation.from_rotvec(rv).as_matrix()
    t = np.stack([2 * s, 0.3 * np.sin(5 * s), 100 + s * s], axis=1)
    return R, t


def test_motion_round_trip_bit_identical_and_deterministic():
    R, t = _smooth_motion()
    data, R_hat, t_hat = encode_motion(R, t, trans_step=1e-4)
    R_dec, t_dec = decode_motion(data, len(R))
    assert np.array_equal(R_dec, R_hat) and np.array_equal(t_dec, t_hat)
    data2, R_hat2, _ = encode_motion(R.copy(), t.copy(), trans_step=1e-4)
    assert data2 == data and np.array_equal(R_hat2, R_hat)
    assert len(data) <= 9 + 12 * len(R)


@pytest.mark.parametrize("rot_bits", [8, 12, 16, 20])
def test_motion_quantisation_error_bounds(rot_bits):
    R = np.concatenate([_rotations(200, 7), _smooth_motion()[0]])
    t = np.random.default_rng(7).normal(size=(len(R), 3)) * 5
    step = 1e-3
    data, R_hat, t_hat = encode_motion(R, t, rot_bits=rot_bits, trans_step=step)
    assert np.all(np.abs(t_hat - t) <= step / 2 + 1e-12)
    # Each of 3 components errs by at most half a step of 1/(sqrt 2 qmax); the angle
    # error is at most twice the quaternion's chordal error.
    qmax = 2 ** (rot_bits - 1) - 1
    bound = 2 * np.sqrt(3) * 0.5 / (np.sqrt(2) * qmax) * 1.5
    assert _angle(R, R_hat).max() <= bound
    np.testing.assert_allclose(np.linalg.det(R_hat), 1, atol=1e-12)
    R_dec, t_dec = decode_motion(data, len(R))
    assert np.array_equal(R_dec, R_hat) and np.array_equal(t_dec, t_hat)


def test_motion_single_and_zero_frames():
    data, R_hat, t_hat = encode_motion(np.eye(3)[None], np.zeros((1, 3)), trans_step=0.01)
    np.testing.assert_array_equal(R_hat[0], np.eye(3))
    R_dec, t_dec = decode_motion(data, 1)
    assert np.array_equal(R_dec, R_hat) and np.array_equal(t_dec, t_hat)
    data0, R0, t0 = encode_motion(np.zeros((0, 3, 3)), np.zeros((0, 3)), trans_step=0.01)
    assert R0.shape == (0, 3, 3) and decode_motion(data0, 0)[1].shape == (0, 3)


def test_motion_rejects_bad_parameters():
    R, t = _smooth_motion(3)
    with pytest.raises(InputError):
        encode_motion(R, t, trans_step=0.0)
    with pytest.raises(InputError):
        encode_motion(R, t, rot_bits=40, trans_step=0.1)
    with pytest.raises(InputError):
        encode_motion(R, t * 1e30, trans_step=1e-6)


def test_motion_decoder_rejects_damaged_streams():
    R, t = _smooth_motion(10)
    data, _, _ = encode_motion(R, t, trans_step=1e-3)
    for cut in range(len(data)):
        with pytest.raises(TruncatedStreamError):
            decode_motion(data[:cut], len(R))
    with pytest.raises(TrailingBytesError):
        decode_motion(data + b"\0", len(R))
    with pytest.raises(CorruptStreamError):
        decode_motion(bytes([99]) + data[1:], len(R))
    with pytest.raises(TruncatedStreamError):
        decode_motion(data, 10**9)            # refused before allocating
