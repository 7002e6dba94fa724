"""The codec end to end: round trips, determinism, canonical bases, degenerate input,
malformed streams and the frozen v1 stream."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import spectramesh
from spectramesh import codec, metrics
from spectramesh.animation import Animation
from spectramesh.errors import FormatError
from spectramesh.samples import synthetic

FIXTURES = Path(__file__).parent / "fixtures"


def _diag(X):
    X = np.asarray(X).reshape(-1, 3)
    return float(np.linalg.norm(X.max(0) - X.min(0)))


def _roundtrip(anim, **params):
    data = spectramesh.encode(anim, **params)
    out = spectramesh.decode(data)
    assert np.array_equal(out.faces, anim.faces)
    assert out.vertices.shape == anim.vertices.shape
    assert np.all(np.isfinite(out.vertices))
    return data, out


@pytest.fixture(scope="module")
def bumpy():
    V, F = synthetic.bumpy_sphere(3)
    return synthetic.bend_animation(V, F, frames=20)


def test_bumpy_sphere_roundtrip(bumpy):
    data, out = _roundtrip(bumpy, clusters=2, bases=80)
    kg = metrics.kg_error(bumpy.vertices, out.vertices)
    assert kg < 1.0, kg
    assert out.name == bumpy.name and out.fps == pytest.approx(bumpy.fps)
    # The coefficients carry the motion: far smaller than the raw float32 positions.
    assert len(data) < bumpy.vertices.size * 4 / 8


def test_quality_improves_with_finer_steps(bumpy):
    coarse, out_c = _roundtrip(bumpy, clusters=2, bases=80, coef_step=8e-4)
    fine, out_f = _roundtrip(bumpy, clusters=2, bases=80, coef_step=5e-5)
    assert len(fine) > len(coarse)
    assert (metrics.kg_error(bumpy.vertices, out_f.vertices)
            < metrics.kg_error(bumpy.vertices, out_c.vertices))


def test_open_sheet_roundtrip():
    V, F = synthetic.grid(16, 12)
    anim = synthetic.bend_animation(V, F, frames=12)
    _, out = _roundtrip(anim, clusters=2, bases=40)
    assert metrics.kg_error(anim.vertices, out.vertices) < 2.0


def test_two_components_and_shuffled_order():
    V1, F1 = synthetic.bumpy_sphere(2, seed=1)
    V2, F2 = synthetic.bumpy_sphere(2, seed=2)
    V = np.vstack([V1, V2 * 0.5 + [2.5, 0, 0]])
    F = np.vstack([F1, F2 + len(V1)])
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(V))  # the caller's order is arbitrary: it must come back
    inv = np.argsort(perm)
    V, F = V[perm], inv[F][rng.permutation(len(F))]
    anim = synthetic.bend_animation(V, F, frames=10)
    _, out = _roundtrip(anim, clusters=2, bases=40)
    assert metrics.kg_error(anim.vertices, out.vertices) < 2.0


def test_encoding_twice_gives_identical_bytes(bumpy):
    assert spectramesh.encode(bumpy, clusters=2, bases=40) == spectramesh.encode(
        bumpy, clusters=2, bases=40)


def test_average_keyframe_roundtrip(bumpy):
    anim = Animation(bumpy.vertices[:8], bumpy.faces)
    _, out = _roundtrip(anim, clusters=1, bases=40, keyframe="average")
    assert metrics.kg_error(anim.vertices, out.vertices) < 2.0


@pytest.mark.parametrize("frames", [1, 2])
def test_one_and_two_frames(bumpy, frames):
    anim = Animation(bumpy.vertices[:frames], bumpy.faces)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, out = _roundtrip(anim, clusters=3, bases=30)
    assert metrics.rms_bbox(anim.vertices, out.vertices) < 0.5


def test_all_frames_equal(bumpy):
    anim = Animation(np.repeat(bumpy.vertices[:1], 5, axis=0), bumpy.faces)
    _, out = _roundtrip(anim, clusters=2, bases=30)
    assert metrics.rms_bbox(anim.vertices, out.vertices) < 0.1


def test_clusters_and_bases_clamped_with_warning():
    V, F = synthetic.icosphere(1)
    anim = synthetic.bend_animation(V, F, frames=3)
    with pytest.warns(UserWarning):
        _, out = _roundtrip(anim, clusters=10, bases=500)
    assert np.all(np.isfinite(out.vertices))


def test_zero_area_triangle_and_unreferenced_vertex():
    V, F = synthetic.bumpy_sphere(2)
    V = np.vstack([V, V[F[0]].mean(0), [5.0, 5.0, 5.0]])  # a point on face 0, an orphan
    a, b, _ = F[0]
    F = np.vstack([F, [a, b, len(V) - 2]]).astype(np.int64)  # nearly zero area
    F = np.vstack([F, [a, a, b]])  # exactly zero area (repeated index)
    anim = synthetic.bend_animation(V, F, frames=6)
    _, out = _roundtrip(anim, clusters=1, bases=30)
    assert metrics.rms_bbox(anim.vertices, out.vertices) < 1.0
    # The orphan has no surface: it travels in the ISOLATED section, on its own grid.
    step = _diag(anim.vertices) / 2**11
    assert np.abs(out.vertices[:, -1] - anim.vertices[:, -1]).max() <= step


def test_bad_parameters_raise_usage_error(bumpy):
    from spectramesh.errors import UsageError

    with pytest.raises(UsageError):
        spectramesh.encode(bumpy, clusters=0)
    with pytest.raises(UsageError):
        spectramesh.encode(bumpy, keyframe="mean")
    with pytest.raises(UsageError):
        spectramesh.encode(bumpy, coef_step=-1.0)


# --------------------------------------------------------------------------- malformed


@pytest.fixture(scope="module")
def small_stream():
    V, F = synthetic.icosphere(1)
    anim = synthetic.bend_animation(V, F, frames=4)
    return spectramesh.encode(anim, clusters=1, bases=12)


def test_every_truncated_prefix_raises_format_error(small_stream):
    for n in range(len(small_stream)):
        with pytest.raises(FormatError):
            spectramesh.decode(small_stream[:n])


def test_flipped_bytes_raise_format_error(small_stream):
    rng = np.random.default_rng(0)
    for pos in rng.choice(len(small_stream), size=60, replace=False):
        bad = bytearray(small_stream)
        bad[pos] ^= 1 << int(rng.integers(8))
        with pytest.raises(FormatError):
            spectramesh.decode(bytes(bad))


def test_trailing_byte_raises_format_error(small_stream):
    with pytest.raises(FormatError):
        spectramesh.decode(small_stream + b"\0")


def test_stream_info_reports_sections(small_stream):
    info = codec.stream_info(small_stream)
    assert info["bytes"] == len(small_stream)
    total = sum(s["bytes"] for s in info["sections"].values())
    assert total == len(small_stream)  # payloads + container overhead: every byte counted
    n_sections = len(info["sections"]) - 1  # COEFFICIENTS: one cluster here
    assert info["sections"]["container"]["bytes"] == 26 + 12 * n_sections
    for name in ("PARAMS", "CONNECTIVITY", "KEYFRAMES", "MOTION", "CLUSTERS", "COEFFICIENTS"):
        assert name in info["sections"]
    json.dumps(info)


# --------------------------------------------------------------------------- canonical basis


def _perturbed_decode(data, rel, monkeypatch):
    """Decode with the decoded key-frames perturbed by ``rel`` relative (a stand-in for
    another CPU or BLAS that rounds differently)."""
    from spectramesh.codec import decoder as dec_mod

    real = dec_mod.decode_keyframes
    calls = []

    def noisy(*args, **kw):
        calls.append(1)
        K = real(*args, **kw)
        rng = np.random.default_rng(7)
        return K * (1.0 + rel * rng.uniform(-1, 1, size=K.shape))

    monkeypatch.setattr(dec_mod, "decode_keyframes", noisy)
    try:
        out = spectramesh.decode(data).vertices
    finally:
        monkeypatch.setattr(dec_mod, "decode_keyframes", real)
    assert calls, "the patched key-frame decoder was not used"
    return out


@pytest.mark.patch_local  # single-resolution streams: only codec.decoder decodes key-frames
@pytest.mark.parametrize("mesh", ["bumpy", "icosphere"])
def test_decoding_survives_key_frame_perturbation(mesh, monkeypatch):
    if mesh == "bumpy":
        V, F = synthetic.bumpy_sphere(2)
    else:  # exactly repeated eigenvalues (sphere harmonics)
        V, F = synthetic.icosphere(2)
    anim = synthetic.bend_animation(V, F, frames=8)
    data = spectramesh.encode(anim, clusters=2, bases=49)  # 49 = 7^2: whole clusters
    ref = spectramesh.decode(data).vertices
    got = _perturbed_decode(data, 1e-12, monkeypatch)
    assert np.abs(got - ref).max() <= 1e-6 * _diag(ref)


_DECODE_SNIPPET = """
import sys, numpy as np, spectramesh
out = spectramesh.decode(open(sys.argv[1], 'rb').read())
np.save(sys.argv[2], out.vertices)
"""


def test_decoding_agrees_across_thread_counts(tmp_path):
    V, F = synthetic.icosphere(3)  # symmetric: repeated eigenvalues
    anim = synthetic.bend_animation(V, F, frames=6)
    stream = tmp_path / "s.smsh"
    stream.write_bytes(spectramesh.encode(anim, clusters=1, bases=64))
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads,
                   MKL_NUM_THREADS=threads)
        out = tmp_path / f"out{threads}.npy"
        subprocess.run([sys.executable, "-c", _DECODE_SNIPPET, str(stream), str(out)],
                       check=True, env=env, timeout=300)
        outs.append(np.load(out))
    assert np.abs(outs[0] - outs[1]).max() <= 1e-6 * _diag(outs[0])


@pytest.mark.parametrize("tool", ["vertex", "spectral", "predictive"])
def test_streamed_frames_do_not_depend_on_the_thread_count(tool):
    """decode_frames pins BLAS to one thread as decode()'s cluster tasks do (with two
    threads its vertex-PCA frames moved by 4e-16): the same bits with 1 or 2 threads, and
    decode()'s frames to rounding (one frame at a time is not the batch's product)."""
    from threadpoolctl import threadpool_limits

    from golden.cases import _walker  # big enough for BLAS to split the work

    data = spectramesh.encode(_walker(), tool=tool)
    ref = spectramesh.decode(data).vertices
    runs = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads):
            runs.append(dict(codec.decode_frames(data, [30, 3, 17, 0, 47])))
    for f, X in runs[1].items():
        assert np.array_equal(X, runs[0][f])
        assert np.abs(X - ref[f]).max() <= 1e-12 * _diag(ref)
        if tool == "vertex":
            assert np.array_equal(X, ref[f])


@pytest.mark.parametrize("flags", range(8))
def test_every_decoder_flag_combination_decodes(flags):
    """FRAME_CHOICE without DEFORMATION_TRANSFER (4, 6) wrote no transfer mask, which the
    reader expects whenever FRAME_CHOICE is set: the encoder's own stream was refused."""
    V, F = synthetic.bumpy_sphere(2)
    anim = synthetic.bend_animation(V, F, frames=8)
    data = spectramesh.encode(anim, clusters=2, bases=30, decoder=flags)
    out = spectramesh.decode(data)
    assert out.vertices.shape == anim.vertices.shape
    assert np.abs(out.vertices - anim.vertices).max() <= 0.05 * _diag(anim.vertices)


# --------------------------------------------------------------------------- frozen stream


def frozen_animation() -> Animation:
    """The animation of tests/fixtures/v1_0_bend.smsh (made in code, never changes)."""
    V, F = synthetic.bumpy_sphere(2, seed=3)
    return synthetic.bend_animation(V, F, frames=10, seed=3)


def test_frozen_v1_stream_keeps_decoding():
    data = (FIXTURES / "v1_0_bend.smsh").read_bytes()
    expected = np.load(FIXTURES / "v1_0_bend_decoded.npz")
    out = spectramesh.decode(data)
    assert np.array_equal(out.faces, expected["faces"])
    assert np.abs(out.vertices - expected["vertices"]).max() <= 1e-6 * _diag(out.vertices)
    original = frozen_animation()
    assert np.array_equal(out.faces, original.faces)
    assert metrics.kg_error(original.vertices, out.vertices) < 2.0


@pytest.mark.parametrize("stem", ["v1_1_vertex_anyorder", "v1_1_spectral", "v1_1_auto"])
def test_frozen_v1_1_streams_keep_decoding(stem):
    data = (FIXTURES / f"{stem}.smsh").read_bytes()
    assert data[6:8] == b"\x01\x01"
    expected = np.load(FIXTURES / f"{stem}_decoded.npz")
    out = spectramesh.decode(data)
    assert np.array_equal(out.faces, expected["faces"])
    assert np.abs(out.vertices - expected["vertices"]).max() <= 1e-6 * _diag(out.vertices)
    assert metrics.kg_error(frozen_animation().vertices, out.vertices) < 3.0


def test_parallel_encode_and_decode_match_serial(bumpy):
    serial = spectramesh.encode(bumpy, clusters=3, bases=40, workers=1)
    parallel = spectramesh.encode(bumpy, clusters=3, bases=40, workers=2)
    assert serial == parallel
    a = spectramesh.decode(serial, workers=1).vertices
    b = spectramesh.decode(serial, workers=2).vertices
    np.testing.assert_array_equal(a, b)


def test_corrupt_cluster_payload_raises_format_error_from_worker(bumpy):
    data = bytearray(spectramesh.encode(bumpy, clusters=2, bases=40))
    # Damage the last COEFFICIENTS payload but keep its CRC valid: the error must come
    # from the payload decoder (in a worker process) as a FormatError.
    from spectramesh.bitstream import SectionTag, read_container, write_container

    _, sections = read_container(bytes(data))
    sections = [(t, bytes(mv)) for t, mv in sections]
    idx = max(i for i, (t, _) in enumerate(sections) if t == SectionTag.COEFFICIENTS)
    tag, payload = sections[idx]
    sections[idx] = (tag, payload[: len(payload) // 2])
    bad = write_container(None, sections)
    with pytest.raises(FormatError):
        spectramesh.decode(bad, workers=2)


def test_random_access_and_streaming_match_full_decode(bumpy):
    data = spectramesh.encode(bumpy, clusters=3, bases=40)
    full = spectramesh.decode(data, workers=1)
    part = spectramesh.decode(data, frames=slice(5, 12), workers=1)
    np.testing.assert_allclose(part.vertices, full.vertices[5:12], rtol=0, atol=1e-12)
    picked = spectramesh.decode(data, frames=[17, 2, 2], workers=1)
    np.testing.assert_allclose(picked.vertices, full.vertices[[17, 2, 2]], rtol=0, atol=1e-12)
    streamed = list(codec.decode_frames(data))
    assert [f for f, _ in streamed] == list(range(bumpy.n_frames))
    np.testing.assert_allclose(np.stack([v for _, v in streamed]), full.vertices,
                               rtol=0, atol=1e-12)


def test_decode_frames_cli(tmp_path, bumpy):
    from spectramesh import io
    from spectramesh.cli.commands import main

    io.write(tmp_path / "a.npz", bumpy)
    assert main(["-q", "encode", str(tmp_path / "a.npz"), "-o", str(tmp_path / "a.smsh"),
                 "--clusters", "2", "--bases", "40"]) == 0
    assert main(["-q", "decode", str(tmp_path / "a.smsh"), "-o", str(tmp_path / "p.npz"),
                 "--frames", "3:7", "--engine", "python"]) == 0
    part = io.read(tmp_path / "p.npz")
    full = spectramesh.decode((tmp_path / "a.smsh").read_bytes())
    np.testing.assert_allclose(part.vertices, full.vertices[3:7], rtol=0, atol=1e-12)
    assert main(["decode", str(tmp_path / "a.smsh"), "-o", str(tmp_path / "q.npz"),
                 "--frames", "x:y"]) == 2
