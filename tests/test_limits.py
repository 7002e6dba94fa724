"""Decoder limits (decompression bombs): refused before any expensive step, raised on
request, reported by stream_info; the memory estimate against measured peaks."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

import spectramesh
from spectramesh.bitstream import SectionTag
from spectramesh.codec import coders, stream_info
from spectramesh.codec import decoder as decoder_module
from spectramesh.codec.limits import (
    DEFAULT_MAX_MEMORY,
    DecodeLimits,
    check_limits,
    decode_cost,
    resolve_limits,
)
from spectramesh.codec.params import ClusterInfo, StreamParams, read_params, write_clusters
from spectramesh.codec.params import write_params as _write_params
from spectramesh.errors import DecodeLimitError, UsageError
from spectramesh.fuzz.driver import parse_sections, seal
from spectramesh.runtime.sizes import parse_size
from spectramesh.samples import synthetic


@pytest.fixture(scope="module")
def small_stream() -> bytes:
    V, F = synthetic.grid(12, 10)
    return spectramesh.encode(synthetic.bend_animation(V, F, frames=6), clusters=2, bases=30,
                              workers=1)


def bomb(small: bytes, n_vertices: int, bases: int, frames: int | None = None) -> bytes:
    """A stream whose PARAMS and CLUSTERS ask for ``n_vertices`` and one cluster of
    ``bases``, every section present and sealed (as a small crafted file would be):
    what the limits must refuse before the connectivity is even decoded."""
    T = SectionTag
    p = parse_sections(small)
    by_tag = {s.tag: s for s in p.sections}
    params = read_params(by_tag[T.PARAMS].payload)
    n_frames = params.n_frames if frames is None else frames
    n_faces = 2 * n_vertices
    by_tag[T.PARAMS].payload = _write_params(StreamParams(
        n_frames, n_vertices, n_faces, params.fps, params.keyframe, params.decoder,
        params.mass, params.origin))
    steps = np.full(1, 1e-3)
    info = ClusterInfo(np.arange(n_frames), 0, bases, bases, np.array([0, bases]), steps,
                       np.ones(n_frames - 1, bool) if params.decoder & 4 else None)
    by_tag[T.CLUSTERS].payload = write_clusters(np.zeros(n_frames, np.int64), [info])
    # The expansion rule wants a byte of connectivity per 1024 elements: pad it.
    need = (n_vertices + n_faces) // 1024 + 1
    conn = by_tag[T.CONNECTIVITY]
    conn.payload += bytes(max(0, need - len(conn.payload)))
    if n_frames != params.n_frames:  # MOTION holds 6 bytes a frame at least
        by_tag[T.MOTION].payload += bytes(6 * n_frames)
    coef = [s for s in p.sections if s.tag == T.COEFFICIENTS]
    p.sections = [s for s in p.sections if s.tag != T.COEFFICIENTS] + coef[:1]
    return seal(p)


def test_parse_size():
    assert parse_size("2G") == 2 << 30 and parse_size("512m") == 512 << 20
    assert parse_size("64K") == 65536 and parse_size("1.5g") == 3 << 29
    assert parse_size("100000") == 100000 and parse_size(4096) == 4096
    assert parse_size("2GiB") == 2 << 30 and parse_size("3kb") == 3072
    for bad in ("", "G", "-1G", "2X", "two", "1e3", "2Gi"):
        with pytest.raises(UsageError):
            parse_size(bad)


def test_resolve_limits():
    lim = resolve_limits()
    assert lim == DecodeLimits() and lim.max_memory == DEFAULT_MAX_MEMORY
    assert lim.max_vertices_x_bases == DEFAULT_MAX_MEMORY // 32
    raised = resolve_limits(max_memory="64G", max_vertices=10**8)
    assert raised.max_memory == 64 << 30 and raised.max_vertices == 10**8
    assert raised.max_vertices_x_bases == raised.max_frames_x_vertices == 2 << 30
    assert resolve_limits(DecodeLimits.unlimited()) == DecodeLimits(None, None, None, None)
    with pytest.raises(UsageError):
        resolve_limits(max_vertices=-1)


@pytest.mark.patch_local  # a single-resolution bomb: the decoder's own connectivity and basis
def test_bomb_is_refused_by_default_before_any_expensive_step(small_stream, monkeypatch):
    """The issue's bomb, scaled up: a 500 x 500 grid's count of vertices and one
    cluster of 1000 bases, in a few KB. Refused from PARAMS and CLUSTERS alone: the
    connectivity decoder and the eigen-solver are never called."""
    data = bomb(small_stream, 250_000, 1000)
    assert len(data) < 4096

    def never(*a, **k):
        raise AssertionError("expensive decoding step reached")

    real_connectivity = decoder_module.decode_connectivity
    monkeypatch.setattr(decoder_module, "decode_connectivity", never)
    monkeypatch.setattr(coders, "SpectralBasis", never)  # the decoder's basis (coders.py)
    # the patches take effect: a stream within the limits reaches both steps
    with pytest.raises(AssertionError, match="expensive"):
        decoder_module.Decoder(small_stream)
    monkeypatch.setattr(decoder_module, "decode_connectivity", real_connectivity)
    with pytest.raises(AssertionError, match="expensive"):
        coders.decode_cluster(*decoder_module.Decoder(small_stream).cluster_task(0))
    monkeypatch.setattr(decoder_module, "decode_connectivity", never)
    t0 = time.perf_counter()
    with pytest.raises(DecodeLimitError, match=r"250,000 vertices x 1,000.*--max-memory 8G"):
        spectramesh.decode(data)
    with pytest.raises(DecodeLimitError):
        list(spectramesh.codec.decode_frames(data))
    with pytest.raises(DecodeLimitError):
        decoder_module.Decoder(data)
    assert time.perf_counter() - t0 < 2.0
    info = stream_info(data)["decode_cost"]
    assert info["vertices_x_bases"] == 250_000_000 and not info["within_default_limits"]
    assert info["memory_bytes"] > 6 << 30
    # Raised limits let it through to the decoding steps (here: the sentinel).
    with pytest.raises(AssertionError, match="expensive"):
        spectramesh.decode(data, max_memory="8G")
    with pytest.raises(AssertionError, match="expensive"):
        spectramesh.decode(data, limits=DecodeLimits.unlimited())


def test_issue_stream_estimate_matches_the_measured_decode(small_stream):
    """The issue measured a 250 x 250 grid, 2 frames, one cluster of 1000 bases: 1.9 GB.
    The estimate for those counts is within 30 % of it (and within the default limits:
    a large mesh is legitimate, only the caller decides what it trusts)."""
    info = stream_info(bomb(small_stream, 62_500, 1000, frames=2))["decode_cost"]
    assert 0.7 * 1.9e9 < info["memory_bytes"] < 1.3 * 1.9e9
    assert info["within_default_limits"]


def test_each_limit_names_its_option(small_stream):
    data = bomb(small_stream, 20_000, 100)
    with pytest.raises(DecodeLimitError, match=r"20,000 vertices.*--max-vertices 20000"):
        spectramesh.decode(data, max_vertices=10_000)
    with pytest.raises(DecodeLimitError, match=r"would take about .*--max-memory"):
        spectramesh.decode(data, limits=DecodeLimits(max_memory=1 << 20, max_vertices=None,
                                                     max_vertices_x_bases=None,
                                                     max_frames_x_vertices=None))
    frames = bomb(small_stream, 20_000, 10, frames=500)
    with pytest.raises(DecodeLimitError, match=r"500 frames x 20,000 vertices.*--frames"):
        spectramesh.decode(frames, max_memory="256M")


def test_fewer_workers_rather_than_refuse(small_stream):
    """Two clusters at once exceed the memory limit, one fits: the decode goes on with
    one worker."""
    stream = decoder_module.ParsedStream(small_stream)
    two = decode_cost(stream, workers=2)
    one = decode_cost(stream, workers=1)
    assert two.workers == 2 and two.memory_bytes > one.memory_bytes
    lim = DecodeLimits(max_memory=(one.memory_bytes + two.memory_bytes) // 2)
    assert check_limits(stream, lim, workers=2).workers == 1
    out = spectramesh.decode(small_stream, workers=2, max_memory=lim.max_memory)
    assert np.array_equal(out.vertices, spectramesh.decode(small_stream, workers=1).vertices)
    with pytest.raises(DecodeLimitError):
        check_limits(stream, DecodeLimits(max_memory=one.memory_bytes - 1))


def test_random_access_and_streaming_cost_less(small_stream):
    stream = decoder_module.ParsedStream(small_stream)
    full = decode_cost(stream)
    part = decode_cost(stream, np.array([0, 1]))
    streaming = decode_cost(stream, None, 1, streaming=True)
    assert part.frames == 2 and part.memory_bytes < full.memory_bytes
    assert streaming.frames_x_vertices == stream.params.n_vertices
    assert streaming.memory_bytes < full.memory_bytes


def test_stream_info_reports_the_cost(small_stream):
    info = stream_info(small_stream)
    cost = info["decode_cost"]
    assert cost["vertices"] == info["vertices"] and cost["frames"] == info["frames"]
    assert cost["max_bases"] == max(c["bases"] for c in info["clusters"])
    assert cost["within_default_limits"] and 0 < cost["memory_bytes"] < 1 << 30


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "spectramesh.cli", *args],
                          capture_output=True, text=True, timeout=120)


def test_cli_limits(small_stream, tmp_path):
    data = bomb(small_stream, 20_000, 100)
    src = tmp_path / "bomb.smsh"
    src.write_bytes(data)
    out = tmp_path / "out.npz"
    proc = run_cli("--quiet", "decode", str(src), "-o", str(out), "--max-vertices", "1000")
    assert proc.returncode == 6, proc.stderr
    assert proc.stderr.count("\n") == 1 and "--max-vertices 20000" in proc.stderr
    proc = run_cli("--quiet", "decode", str(src), "-o", str(out), "--max-memory", "1M")
    assert proc.returncode == 6 and "--max-memory" in proc.stderr
    proc = run_cli("--quiet", "decode", str(src), "-o", str(out), "--max-memory", "lots")
    assert proc.returncode == 2 and "not a size" in proc.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bomb.smsh"]
    good = tmp_path / "good.smsh"
    good.write_bytes(small_stream)
    proc = run_cli("--quiet", "decode", str(good), "-o", str(out), "--max-memory", "2G",
                   "--max-vertices", "200")
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("info", str(good), "--json")
    assert '"decode_cost"' in proc.stdout and '"memory_bytes"' in proc.stdout
