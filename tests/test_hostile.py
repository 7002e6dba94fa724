"""Hostile input for the encoder, no data loss on interruption, and decoding that does
not depend on the BLAS thread count.

Each hostile mesh either encodes and decodes within the usual error, or fails with a
clear InputError: never NaN output, never another exception."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import spectramesh
from spectramesh import metrics
from spectramesh.animation import Animation
from spectramesh.errors import InputError
from spectramesh.samples import synthetic

#: The usual error of these small tests (bases=40): RMS and largest vertex error in %
#: of the bounding-box diagonal (the codec tests see 0.05-0.3 % here).
RMS_LIMIT, MAX_LIMIT = 0.5, 2.0


def _bend(V, F, frames=6, seed=0) -> Animation:
    return synthetic.bend_animation(np.asarray(V, float), np.asarray(F, np.int64),
                                    frames=frames, seed=seed)


def _sphere():
    return synthetic.icosphere(1)  # 42 vertices, 80 faces


def hostile_animations() -> dict[str, Animation]:
    V, F = _sphere()
    n = len(V)
    out = {}
    a, b = F[0, 0], F[0, 1]  # a fin: a third triangle on an edge of two
    out["non_manifold_edge"] = _bend(np.vstack([V, [[0, 0, 1.6]]]), np.vstack([F, [[a, b, n]]]))
    v = F[0, 0]  # a bow-tie: two fans joined at one vertex
    W = np.vstack([V, V[v] + [[0.3, 0.3, 0.0], [0.3, -0.3, 0.0]]])
    out["non_manifold_vertex"] = _bend(W, np.vstack([F, [[v, n, n + 1]]]))
    out["isolated_and_duplicate_vertices"] = _bend(
        np.vstack([V, V[:5], [[3.0, 0, 0], [0, 3.0, 0]]]), F)
    Fs = F.copy()  # an unwelded seam: ten faces on copies of their vertices
    Fs[:10] = n + np.arange(30).reshape(10, 3)
    out["unwelded_seam"] = _bend(np.vstack([V, V[F[:10].ravel()]]), Fs)
    Vz = np.vstack([V, (V[F[0, 0]] + V[F[0, 1]]) / 2, V[F[1, 0]] + 1e-9])
    Fz = np.vstack([F, [[F[0, 0], F[0, 1], n]], [[F[1, 0], F[1, 1], n + 1]],
                    [[F[2, 0], F[2, 0], F[2, 1]]]])
    out["zero_area_and_needle_triangles"] = _bend(Vz, Fz)
    Ff = F.copy()
    Ff[::2] = Ff[::2, ::-1]
    out["flipped_orientation"] = _bend(V, Ff)
    Ft = np.vstack([F, F[:3]])  # the same triangle twice (and once flipped)
    Ft[-1] = Ft[-1, ::-1]
    out["duplicate_faces"] = _bend(V, Ft)
    out["one_triangle"] = _bend([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    base = _bend(V, F)
    out["scale_1e-8"] = Animation(base.vertices * 1e-8, base.faces)
    out["scale_1e8"] = Animation(base.vertices * 1e8, base.faces)
    out["identical_frames"] = Animation(np.repeat(base.vertices[:1], 6, axis=0), base.faces)
    X = base.vertices.copy()
    X[3:] += [50.0, 0, 0]  # a cut: the clip jumps far away and changes shape
    X[3:, :, 2] *= 2
    out["sudden_jump"] = Animation(X, base.faces)
    return out


HOSTILE = hostile_animations()


def encode_decode(anim: Animation, **params):
    """Encode and decode; return ``(stream, decoded)`` or None for a clean InputError."""
    params = {"clusters": 2, "bases": 40, "workers": 1, **params}
    stats = params.pop("stats", None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # bases clamped: documented
            warnings.simplefilter("error", RuntimeWarning)  # overflow, 0/0: never
            data = spectramesh.encode(anim, stats=stats, **params)
            out = spectramesh.decode(data, workers=1)
    except InputError as exc:
        assert str(exc), "an InputError must say what is wrong"
        return None
    return data, out


def check_quality(anim: Animation, out: Animation) -> None:
    assert out.vertices.shape == anim.vertices.shape
    assert np.isfinite(out.vertices).all()
    assert np.array_equal(out.faces, anim.faces)
    rms = metrics.rms_bbox(anim.vertices, out.vertices)
    worst = metrics.max_bbox(anim.vertices, out.vertices)
    assert rms < RMS_LIMIT and worst < MAX_LIMIT, (rms, worst)


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_mesh_round_trip(name):
    anim = HOSTILE[name]
    res = encode_decode(anim)
    if res is not None:
        check_quality(anim, res[1])


def test_isolated_vertices_keep_their_trajectories():
    anim = HOSTILE["isolated_and_duplicate_vertices"]
    data, out = encode_decode(anim)
    step = metrics.bbox_diagonal(anim.vertices) / 2**11
    assert np.abs(out.vertices[:, -2:] - anim.vertices[:, -2:]).max() <= step


def test_identical_frames_decode_without_flicker():
    """Coded frames equal to their key-frame differ from it by the coefficients'
    quantisation only: no frame-to-frame noise above a thousandth of the diagonal."""
    anim = HOSTILE["identical_frames"]
    data, out = encode_decode(anim)
    spread = np.abs(out.vertices - out.vertices[:1]).max()
    assert spread <= 1e-3 * metrics.bbox_diagonal(anim.vertices)
    assert len(data) < 2000  # nothing to code but one pose


def test_one_triangle_one_frame():
    anim = Animation(HOSTILE["one_triangle"].vertices[:1], HOSTILE["one_triangle"].faces)
    res = encode_decode(anim, clusters=1)
    if res is not None:
        check_quality(anim, res[1])


def _components_of_very_different_sizes() -> tuple[Animation, np.ndarray]:
    """A unit sphere, a sphere 1000x smaller and a triangle 1000x smaller; the component
    of each vertex."""
    V, F = _sphere()
    V2, F2 = synthetic.icosphere(2)
    n2, n1 = len(V2), len(V)
    Vc = np.vstack([V2, V * 1e-3 + [3, 0, 0], [[5, 0, 0], [5.001, 0, 0], [5, 0.001, 0]]])
    Fc = np.vstack([F2, F + n2, [[n2 + n1, n2 + n1 + 1, n2 + n1 + 2]]])
    return _bend(Vc, Fc), np.r_[np.zeros(n2), np.ones(n1), np.full(3, 2)].astype(int)


def test_components_of_very_different_sizes():
    """Once 5 % RMS (33 % on the small sphere): the key-frame grid (11 bits) flattened the
    small parts and their translations were quantised in an area-weighted basis; see
    codec/components.py. Every part is now as precise as the rest."""
    anim, comp = _components_of_very_different_sizes()
    stats: dict = {}
    with pytest.warns(UserWarning, match="keyframe_bits raised from 11 to 14: a component of 3"):
        data = spectramesh.encode(anim, clusters=2, bases=12, workers=1, stats=stats)
    assert stats["keyframe_bits"] == 14
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        out = spectramesh.decode(data, workers=1)
    check_quality(anim, out)
    err = np.linalg.norm(out.vertices - anim.vertices, axis=2)
    diag = metrics.bbox_diagonal(anim.vertices)
    for c in range(3):  # each part within the error of the whole, not just on average
        assert err[:, comp == c].max() < 0.2 * MAX_LIMIT / 100 * diag, c


def test_vertex_merged_into_its_neighbours_keeps_its_place():
    """A vertex whose ring lies within one grid step (a tiny fan) lost its stiffness to
    the key-frame grid and decoded 26 % of the diagonal away without deformation
    transfer, 2 % with it; the encoder now moves a vertex of the fan by one step."""
    from spectramesh.codec.params import DecoderFlags

    V, F = synthetic.icosphere(3)
    ring = np.unique(F[(F == 0).any(axis=1)])
    V = V.copy()
    V[ring] = V[0] + (V[ring] - V[0]) * 1e-3
    anim = _bend(V, F)
    for flags in (DecoderFlags.NONE, None):
        extra = {} if flags is None else {"decoder": flags}
        data, out = encode_decode(anim, **extra)
        check_quality(anim, out)


def test_separate_merged_vertices_keeps_the_grid():
    """Only vertices that would lose their stiffness move, by one grid step, and the
    key-frame grid (origin, step) is unchanged; nothing moves on an ordinary mesh."""
    from spectramesh.codec.components import _active, separate_merged_vertices
    from spectramesh.coding.keyframes import quantization_grid, quantize

    V, F = synthetic.bumpy_sphere(2)
    assert separate_merged_vertices(V[None], F, 11) is not None
    assert np.array_equal(separate_merged_vertices(V[None], F, 11)[0], V)
    ring = np.unique(F[(F == 5).any(axis=1)])
    W = V.copy()
    W[ring] = W[5] + (W[ring] - W[5]) * 1e-4
    out = separate_merged_vertices(W[None], F, 11)[0]
    origin, step = quantization_grid(W[None], 11)
    assert np.allclose(quantization_grid(out[None], 11)[0], origin)
    assert quantization_grid(out[None], 11)[1] == step
    q_in, q_out = quantize(W, origin, step, 11), quantize(out, origin, step, 11)
    moved = (q_in != q_out).any(axis=1)
    assert 0 < moved.sum() <= ring.size and np.abs(q_in - q_out).max() == 1
    assert set(np.flatnonzero(moved)) <= set(ring)
    assert _active(out, F).all() and not _active(q_in * step + origin, F).all()


def test_null_band_changes_nothing_without_small_components():
    from spectramesh.codec.components import null_band
    from spectramesh.coding.coefficients import default_bands, default_steps
    from spectramesh.spectral import SpectralBasis

    V, F = _sphere()
    for Vx, Fx in ((V, F), (np.vstack([V, V + 3]), np.vstack([F, F + len(V)]))):
        basis = SpectralBasis(Vx, Fx, 20)
        bands = default_bands(basis.k)
        steps = default_steps(1e-3, bands)
        b2, s2 = null_band(basis, bands, steps)
        assert np.array_equal(b2, bands) and np.array_equal(s2, steps)
    # A component of a millionth of the area: its null mode gets a band and a step
    # sqrt(k a / A) times finer; the other bands keep theirs.
    Vs = np.vstack([V, V * 1e-3 + 3])
    basis = SpectralBasis(Vs, np.vstack([F, F + len(V)]), 20)
    bands = default_bands(basis.k)
    steps = default_steps(1e-3, bands)
    b2, s2 = null_band(basis, bands, steps)
    assert b2[0] == 0 and b2[-1] == basis.k and np.all(np.diff(b2) >= 1)
    assert b2[1] == 1 and b2[2] == 2 and s2[0] == steps[0]
    assert np.isclose(s2[1], steps[0] * np.sqrt(basis.k * 1e-6), rtol=0.05)
    assert np.array_equal(s2[-(len(steps) - 1):], steps[1:])


def test_far_from_the_origin():
    base = HOSTILE["scale_1e-8"]
    anim = Animation(base.vertices * 1e8 + 1e8, base.faces)  # unit size at 1e8
    data, out = encode_decode(anim)
    check_quality(anim, out)


def test_non_finite_and_bad_faces_are_input_errors():
    V, F = _sphere()
    X = np.repeat(V[None], 3, axis=0)
    X[1, 3, 0] = np.nan
    with pytest.raises(InputError):
        Animation(X, F)
    with pytest.raises(InputError):
        Animation(np.repeat(V[None], 3, axis=0), np.vstack([F, [[0, 1, len(V)]]]))


# --------------------------------------------------------------------------- no data loss


def run_cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "spectramesh.cli", *args],
                          capture_output=True, text=True, timeout=300, **kw)


def _digest(path: Path) -> tuple[str, int]:
    return hashlib.sha256(path.read_bytes()).hexdigest(), path.stat().st_mtime_ns


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture
def mesh_file(tmp_path) -> Path:
    from spectramesh import io

    V, F = synthetic.bumpy_sphere(2)
    path = tmp_path / "in.npz"
    io.write(path, synthetic.bend_animation(V, F, frames=6))
    return path


# The command line calls spectramesh.codec.encode; the baselines' and the fuzzer's own
# bindings are not on its path (the exit code shows the patch was reached).
@pytest.mark.patch_local
@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_exception_mid_encode_leaves_nothing(tmp_path, mesh_file, monkeypatch, exc):
    from spectramesh import codec
    from spectramesh.cli.commands import main

    before = _digest(mesh_file)

    def failing(*args, **kw):
        raise exc

    monkeypatch.setattr(codec, "encode", failing)
    out = tmp_path / "out.smsh"
    code = main(["--quiet", "encode", str(mesh_file), "-o", str(out)])
    assert code == (130 if isinstance(exc, KeyboardInterrupt) else 1)
    assert not out.exists() and _leftovers(tmp_path) == []
    assert _digest(mesh_file) == before
    # An existing output survives a failed --force encode untouched.
    out.write_bytes(b"previous")
    main(["--quiet", "encode", str(mesh_file), "-o", str(out), "--force"])
    assert out.read_bytes() == b"previous" and _leftovers(tmp_path) == []


@pytest.mark.patch_local  # the command line's codec.encode, as above
def test_output_that_appears_during_the_encode_is_not_clobbered(tmp_path, mesh_file,
                                                                monkeypatch):
    from spectramesh import codec
    from spectramesh.cli.commands import main

    out = tmp_path / "out.smsh"
    real = codec.encode

    def racing(*args, **kw):
        out.write_bytes(b"someone else's")
        return real(*args, **kw)

    monkeypatch.setattr(codec, "encode", racing)
    assert main(["--quiet", "encode", str(mesh_file), "-o", str(out), "--bases", "20"]) == 2
    assert out.read_bytes() == b"someone else's" and _leftovers(tmp_path) == []


def test_force_is_needed_to_overwrite(tmp_path, mesh_file):
    out = tmp_path / "out.smsh"
    out.write_bytes(b"keep me")
    t0 = time.perf_counter()
    proc = run_cli("encode", str(mesh_file), "-o", str(out), "--bases", "20")
    assert proc.returncode == 2 and "--force" in proc.stderr
    assert out.read_bytes() == b"keep me"
    assert time.perf_counter() - t0 < 30  # refused before encoding, not after
    proc = run_cli("--quiet", "encode", str(mesh_file), "-o", str(out), "--bases", "20",
                   "--force")
    assert proc.returncode == 0, proc.stderr
    decoded = tmp_path / "dec.npz"
    decoded.write_bytes(b"keep me too")
    assert run_cli("--quiet", "decode", str(out), "-o", str(decoded)).returncode == 2
    assert decoded.read_bytes() == b"keep me too"
    assert run_cli("--quiet", "decode", str(out), "-o", str(decoded),
                   "--force").returncode == 0
    assert spectramesh.io.read(decoded).n_frames == 6


# SIGINT, SIGTERM and SIGKILL of an encode in mid-run: tests/test_faults.py.


# --------------------------------------------------------------------------- environments


_ENCODE_SNIPPET = """
import sys, numpy as np, spectramesh
from spectramesh.samples import synthetic
V, F = synthetic.bumpy_sphere(2, seed=4)
anim = synthetic.bend_animation(V, F, frames=8, seed=4)
sys.stdout.buffer.write(spectramesh.encode(anim, clusters=2, bases=40,
                                           workers=int(sys.argv[1])))
"""


def _threads_env(n: int) -> dict:
    return dict(os.environ, OMP_NUM_THREADS=str(n), OPENBLAS_NUM_THREADS=str(n),
                MKL_NUM_THREADS=str(n))


def test_encoder_bytes_do_not_depend_on_threads_or_workers():
    """tests/test_codec.py checks the decoder across BLAS thread counts; the encoder's
    bytes must not depend on them either (nor on the worker count)."""
    outs = [subprocess.run([sys.executable, "-c", _ENCODE_SNIPPET, str(w)], env=_threads_env(t),
                           capture_output=True, timeout=300, check=True).stdout
            for t, w in ((1, 1), (2, 2))]
    assert outs[0] == outs[1] and outs[0][:6] == b"SMSH\r\n"


def test_cluster_decode_without_blas_pinning_agrees():
    """The decoder pins BLAS to one thread in every cluster task; decoding a cluster with
    two BLAS threads and no pinning (a stand-in for another machine's BLAS, which rounds
    differently) must still agree within 1e-6 of the diagonal: the canonical basis, not
    bit-exact arithmetic, is what keeps decoders in agreement."""
    from threadpoolctl import threadpool_limits

    from spectramesh.codec.coders import decode_cluster
    from spectramesh.codec.decoder import Decoder

    data = (Path(__file__).parent / "fixtures" / "v1_0_bend.smsh").read_bytes()
    dec = Decoder(data)
    diag = metrics.bbox_diagonal(dec.keys)
    for j in range(len(dec.stream.clusters)):
        task = dec.cluster_task(j)
        with threadpool_limits(limits=1):
            _, a = decode_cluster(*task)
        with threadpool_limits(limits=2):
            _, b = decode_cluster(*task)
        assert np.abs(a - b).max() <= 1e-6 * diag
