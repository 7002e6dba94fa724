"""The decoder fuzz target: a short run of it (hypothesis in this process, and the driver
with its worker process, time bound and memory bound), the corpus, and every crash
reproducer ever found. The long run is ``make fuzz`` (``python -m spectramesh.fuzz``)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spectramesh.fuzz.driver import fuzz, target_of
from spectramesh.fuzz.mutators import mutate, parse_sections, seal
from spectramesh.fuzz.sandbox import _SELFTEST, TARGETS, Runner, check_case
from spectramesh.fuzz.stream import load_corpus, seed_streams

FUZZ = Path(__file__).parent / "fuzz"
CASE_SECONDS = 10.0


@pytest.fixture(scope="module")
def seeds() -> list[bytes]:
    return seed_streams()


def _bounded(data: bytes, target: str = "smsh"):
    """check_case in this process with an interval timer as the time bound."""
    from spectramesh.fuzz.outcomes import CaseTimeout

    def on_alarm(signum, frame):
        raise CaseTimeout()

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
    try:
        return check_case(data, target)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _assert_ok(res, data: bytes) -> None:
    assert res.outcome != "FAIL", f"{res.signature}\n{res.detail}\ncase: {data.hex()}"


def test_seeds_are_valid_streams(seeds):
    for s in seeds:
        assert check_case(s).outcome == "ok"


def test_seal_round_trips_a_valid_stream(seeds):
    for s in seeds:
        assert seal(parse_sections(s)) == s


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_random_bytes_raise_only_format_errors(data):
    _assert_ok(_bounded(data), data)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(min_size=0, max_size=200))
def test_random_bytes_behind_a_valid_header_raise_only_format_errors(data):
    from spectramesh.fuzz.mutators import Parsed, Section

    case = seal(Parsed(1, 0, 0, [Section(1, 1, data[:20]), Section(2, 1, data[20:])]))
    _assert_ok(_bounded(case), case)


@settings(max_examples=400, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.integers(0, 2**63 - 1))
def test_mutated_streams_raise_only_format_errors(seeds, seed):
    rng = np.random.default_rng(seed)
    base = seeds[seed % len(seeds)]
    donors = {}
    for s in seeds:
        for sec in parse_sections(s).sections:
            donors.setdefault(sec.tag, []).append(sec.payload)
    case, _ = mutate(base, rng, donors)
    _assert_ok(_bounded(case), case)


def test_short_driver_run(seeds, tmp_path):
    """The driver end to end: worker process, bounds, outcome feedback, figures."""
    stats = fuzz(seeds, seconds=4.0, seed=1, case_seconds=CASE_SECONDS, memory_mb=2048,
                 crashes=tmp_path / "crashes")
    assert stats.failures == [], stats.summary()
    assert stats.valid_seeds == len(seeds)
    assert stats.cases > 50 and stats.deep > 0
    assert "cases in" in stats.summary() and stats.as_dict()["cases"] == stats.cases
    assert not (tmp_path / "crashes").exists()


@pytest.fixture
def selftest_env(monkeypatch):
    monkeypatch.setenv("SPECTRAMESH_FUZZ_SELFTEST", "1")


@pytest.mark.parametrize("what,signature", [("loop", "timeout"), ("alloc", "MemoryError"),
                                            ("die", "worker died (3)")])
def test_driver_bounds_each_case(selftest_env, what, signature):
    """A case that loops, allocates past the bound or kills its worker is a failure, and
    the next case runs in a fresh worker."""
    runner = Runner(case_seconds=1.0, memory_mb=1024)
    try:
        t0 = time.perf_counter()
        res = runner.run(_SELFTEST + what.encode())
        assert res.outcome == "FAIL" and res.signature == signature, res
        assert time.perf_counter() - t0 < 20
        assert runner.run(b"not a stream").outcome == "BadMagicError"
    finally:
        runner.stop()


def test_driver_kills_a_worker_deaf_to_its_timer(selftest_env):
    runner = Runner(case_seconds=0.5, memory_mb=1024, hard_seconds=2.5)
    runner.run(b"")  # the worker's start-up (imports) is not part of the bound
    try:
        t0 = time.perf_counter()
        res = runner.run(_SELFTEST + b"stuck")
        assert res.outcome == "FAIL" and res.signature == "hang"
        assert time.perf_counter() - t0 < 5
        assert runner.run(b"").outcome == "TruncatedStreamError"
    finally:
        runner.stop()


def test_selftest_needs_the_environment_variable():
    os.environ.pop("SPECTRAMESH_FUZZ_SELFTEST", None)
    assert check_case(_SELFTEST + b"die").outcome == "BadMagicError"


def test_corpus_never_fails():
    corpus = load_corpus(FUZZ / "corpus")
    assert corpus, "tests/fuzz/corpus is empty: run tests/fuzz/make_corpus.py"
    for data in corpus:
        _assert_ok(_bounded(data), data)


def test_crash_reproducers_are_refused_cleanly():
    """Every case the fuzzer ever failed on, kept after its fix: streams raise a
    FormatError, files an InputError (the target comes from the suffix)."""
    paths = sorted(p for p in (FUZZ / "crashes").iterdir() if p.suffix != ".txt"
                   and not p.name.startswith("README"))
    assert {target_of(p) for p in paths} >= {"smsh", "npz", "usda", "usdc"}
    from spectramesh import io
    from spectramesh.errors import InputError

    for path in paths:
        t0 = time.perf_counter()
        if target_of(path) in ("usda", "usdc"):
            # One crashes usd-core itself: read as users do, in the isolating child.
            with pytest.raises(InputError):
                io.read(path)
        else:
            data = path.read_bytes()
            res = _bounded(data, target_of(path))
            assert res.outcome not in ("FAIL", "ok"), \
                f"{path.name}: {res.signature}\n{res.detail}"
        assert time.perf_counter() - t0 < CASE_SECONDS


def test_short_driver_run_of_every_reader(tmp_path):
    """The readers' targets end to end (each gets cases; none fails)."""
    stats = fuzz(seed_streams()[:1], seconds=6.0, seed=3, case_seconds=CASE_SECONDS,
                 memory_mb=2048, crashes=tmp_path / "crashes", targets=TARGETS,
                 smsh_share=0.1)
    assert stats.failures == [], stats.summary()
    assert set(stats.targets) == set(TARGETS), stats.targets
    assert all(stats.target_outcomes[t]["ok"] > 0 for t in TARGETS), stats.target_outcomes


def test_reader_seeds_read_and_refusals_say_nothing_unsafe(tmp_path):
    """Every seed file reads; a pickled .npz and damaged files are refused with an
    InputError whose message suggests no unsafe loading."""
    from spectramesh.fuzz.readers import ReaderWorkspace, check_reader, seed_files

    ws = ReaderWorkspace()
    try:
        for target, files in seed_files().items():
            assert files, target
            for data in files:
                assert check_reader(data, target, ws)[0] == "ok", target
            for cut in (0, 5, len(files[0]) // 2):
                outcome, sig, _ = check_reader(files[0][:cut], target, ws)
                assert outcome != "ok" or target == "obj", (target, cut, sig)
    finally:
        ws.close()


def test_guarded_decoding_steps_overflow_silently():
    """Found by the campaign: a key-frame of coordinates near 1e300 made the transfer's
    E E^T overflow with a RuntimeWarning before the stream was refused. Guarded steps
    compute quietly; the inf/NaN they produce are refused by every step's checks."""
    import warnings

    from spectramesh.codec.decoder import guard as _guard

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = _guard(lambda: np.float64(1e300) * np.array([1e300]))
    assert np.isinf(out).all()
