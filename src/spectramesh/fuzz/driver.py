"""Fuzzing of the ``.smsh`` decoder: structure-aware mutations of valid streams and random
bytes, each case run in a worker process under a time and a memory limit.

The contract being tested: whatever the bytes, :func:`spectramesh.decode` (and
:func:`spectramesh.codec.stream_info`) either returns an animation of finite values or
raises a subclass of :class:`~spectramesh.errors.FormatError`; never another exception,
never a hang, never an allocation the bytes do not justify.

Most random damage stops at the container's CRC-32 checks, so most mutations here work
on the parsed container and *re-seal* it: the payload of a section is damaged (bit flips,
bytes inserted or deleted, varints and floats overwritten with boundary values, a
payload taken from another stream), sections are dropped, repeated, reordered or
retagged, header fields are changed, and every CRC and the stream length are recomputed,
so the damage reaches the payload decoders. Raw mutations (a bit flip, a truncation)
and random bytes cover the container itself.

Running it::

    python -m spectramesh.fuzz --seconds 600 --corpus tests/fuzz/corpus

prints the cases executed, the time, the outcome counts and the failures; each failure
is saved, with its traceback, as a reproducer under ``--crashes`` (default
``tests/fuzz/crashes``). Cases run in a worker process with ``RLIMIT_AS`` set (the
memory bound, ``--memory-mb``) and a CPU-time interval timer (the time bound,
``--case-seconds``); the driver also kills a worker that does not answer within six times
that plus 30 s. Exit status: 0 when no case failed, 1 otherwise.

Feedback: a case whose outcome has not been seen before (the exception class, the section
and the message with its numbers removed; or a successful decode) joins the pool of
inputs that later cases mutate. That is a coarse stand-in for coverage which costs
nothing and drives mutations towards the checks deep in the payloads.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# CaseTimeout, Parsed, Section, check_case and seal are not used here: they are imported
# for the callers that take them from the driver (see __all__).
from .mutators import Parsed, Section, mutate, parse_sections, seal
from .outcomes import CaseResult, CaseTimeout
from .readers import READER_TARGETS, mutate_file, seed_files
from .sandbox import (
    DEFAULT_CASE_SECONDS,
    DEFAULT_MEMORY_MB,
    TARGETS,
    USD_CRASH,
    Runner,
    check_case,
    run_worker,
)
from .stream import load_corpus, seed_streams

__all__ = [
    "CaseResult",
    "CaseTimeout",
    "FuzzStats",
    "Parsed",
    "Section",
    "check_case",
    "fuzz",
    "load_corpus",
    "main",
    "mutate",
    "parse_sections",
    "seal",
    "seed_streams",
    "target_of",
]


# --------------------------------------------------------------------------- driver


@dataclass
class FuzzStats:
    """Figures of a fuzz run."""

    cases: int = 0
    deep: int = 0  #: cases that reached a payload decoder
    seconds: float = 0.0
    seeds: int = 0
    valid_seeds: int = 0
    outcomes: Counter = field(default_factory=Counter)
    strategies: Counter = field(default_factory=Counter)
    signatures: set = field(default_factory=set)
    warnings: Counter = field(default_factory=Counter)
    failures: list = field(default_factory=list)  # (sha1, signature, path or None)
    slowest: float = 0.0
    targets: Counter = field(default_factory=Counter)  #: cases per target
    target_outcomes: dict = field(default_factory=dict)  #: target -> Counter of outcomes
    sections: Counter = field(default_factory=Counter)  #: smsh: deep cases per section
    mutator_errors: Counter = field(default_factory=Counter)  #: the fuzzer's own bugs
    interrupted: bool = False  #: stopped by Ctrl-C or SIGTERM before its budget

    def summary(self) -> str:
        rate = self.cases / self.seconds if self.seconds else 0.0
        lines = [f"fuzz: {self.cases} cases in {self.seconds:.1f} s ({rate:.1f}/s), "
                 f"{len(self.failures)} failure(s); {self.deep} reached a payload decoder; "
                 f"{self.valid_seeds}/{self.seeds} seeds "
                 f"decode; {len(self.signatures)} distinct outcomes; slowest case "
                 f"{self.slowest:.2f} s"]
        lines.append("outcomes: " + ", ".join(f"{k} {v}" for k, v in
                                              self.outcomes.most_common()))
        lines.append("strategies: " + ", ".join(f"{k} {v}" for k, v in
                                                self.strategies.most_common()))
        for t, n in self.targets.most_common():
            oc = self.target_outcomes.get(t, Counter())
            lines.append(f"target {t}: {n} cases; " + ", ".join(
                f"{k} {v}" for k, v in oc.most_common(6)))
        if self.sections:
            lines.append("smsh sections reached: " + ", ".join(
                f"{k} {v}" for k, v in self.sections.most_common()))
        for w, n in self.warnings.most_common(5):
            lines.append(f"warning x{n}: {w}")
        for err, n in self.mutator_errors.most_common(5):
            lines.append(f"mutator error x{n}: {err}")
        for sha, sig, path in self.failures:
            lines.append(f"FAILURE {sig}: {path or sha}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"cases": self.cases, "deep_cases": self.deep,
                "seconds": round(self.seconds, 2), "seeds": self.seeds,
                "valid_seeds": self.valid_seeds, "outcomes": dict(self.outcomes),
                "strategies": dict(self.strategies),
                "distinct_outcomes": len(self.signatures),
                "signatures": sorted(self.signatures), "warnings": dict(self.warnings),
                "failures": [list(f) for f in self.failures],
                "slowest_case_s": round(self.slowest, 3), "targets": dict(self.targets),
                "target_outcomes": {t: dict(c) for t, c in self.target_outcomes.items()},
                "sections": dict(self.sections), "mutator_errors": dict(self.mutator_errors),
                "interrupted": self.interrupted}


def _donors(pool: list[bytes]) -> dict[int, list[bytes]]:
    d: dict[int, list[bytes]] = {}
    for s in pool:
        p = parse_sections(s)
        for sec in (p.sections if p else []):
            d.setdefault(sec.tag, []).append(sec.payload)
    return d


def fuzz(seeds: list[bytes], *, seconds: float = 10.0, max_cases: int | None = None,
         seed: int = 0, case_seconds: float = DEFAULT_CASE_SECONDS,
         memory_mb: int = DEFAULT_MEMORY_MB, crashes: str | os.PathLike | None = None,
         save_new: str | os.PathLike | None = None, log=None,
         targets: tuple[str, ...] = ("smsh",), file_seeds: dict | None = None,
         smsh_share: float = 0.5) -> FuzzStats:
    """Run mutated ``seeds`` (and random bytes) through the decoder, and mutated files
    through the readers of ``targets``, for ``seconds``.

    Parameters
    ----------
    seeds : list of bytes
        Starting streams (valid ones reach deepest).
    seconds : float
        Wall-clock budget of the run.
    max_cases : int, optional
        Stop after this many cases.
    seed : int
        Seed of the mutation generator (a run is reproducible given its seeds).
    case_seconds, memory_mb :
        Time bound of one case (soft: a CPU-time interval timer; hard: six times that
        plus 30 s of wall time, then the worker is killed) and the worker's
        address-space limit.
    crashes : path, optional
        Folder for reproducers: ``crash-<sha1>.<suffix>`` and ``.txt`` (the traceback).
    save_new : path, optional
        Folder that receives every case with a new outcome (grows a corpus).
    log : callable, optional
        Called with a progress line about every 30 s.
    targets : tuple of str
        ``"smsh"`` and any of :data:`spectramesh.fuzz.readers.READER_TARGETS`.
    file_seeds : dict target -> list of bytes, optional
        Seeds of the readers (default :func:`spectramesh.fuzz.readers.seed_files`).
    smsh_share : float
        Share of the cases that go to the decoder when readers are fuzzed too.

    Returns
    -------
    FuzzStats
    """
    rng = np.random.default_rng(seed)
    stats = FuzzStats(seeds=len(seeds))
    runner = Runner(case_seconds, memory_mb)
    readers = [t for t in targets if t != "smsh"]
    if readers and file_seeds is None:
        file_seeds = seed_files()
    pools: dict[str, list[bytes]] = {}
    firsts: dict[str, int] = {}
    t0 = time.perf_counter()
    next_log = t0 + 30.0
    try:
        for target in targets:  # the seeds themselves are cases too
            pools[target] = []
            for s in (seeds if target == "smsh" else file_seeds.get(target, [])):
                res = runner.run(s, target)
                stats.seeds += target != "smsh"
                stats.valid_seeds += res.outcome == "ok"
                _record(stats, res, s, "seed", crashes, target)
                pools[target].append(s)
            firsts[target] = len(pools[target])
        donors = _donors(pools.get("smsh", []))
        file_donors = {t: list(pools[t]) for t in readers}
        smsh = "smsh" in targets
        while time.perf_counter() - t0 < seconds and (max_cases is None
                                                       or stats.cases < max_cases):
            if smsh and (not readers or rng.random() < smsh_share):
                target = "smsh"
            else:
                target = readers[int(rng.integers(len(readers)))]
            pool, n_seeds = pools[target], firsts[target]
            # half the cases start from a seed, half from a case that reached a new check
            if not pool:
                base = b""
            elif rng.random() < 0.5 or len(pool) == n_seeds:
                base = pool[int(rng.integers(n_seeds))]
            else:
                base = pool[int(rng.integers(n_seeds, len(pool)))]
            try:
                if target == "smsh":
                    case, strategy = mutate(base, rng, donors)
                else:
                    case, strategy = mutate_file(base, target, rng, file_donors[target])
            except Exception as exc:  # noqa: BLE001 - a mutator's bug must not end the run
                stats.mutator_errors[f"{target}: {type(exc).__name__}: {exc}"[:160]] += 1
                continue
            res = runner.run(case, target)
            new = _record(stats, res, case, strategy, crashes, target)
            stats.deep += res.deep
            if new and res.deep and len(pool) < 5000:
                pool.append(case)
                if save_new is not None:
                    Path(save_new).mkdir(parents=True, exist_ok=True)
                    sha = hashlib.sha1(case).hexdigest()[:16]
                    (Path(save_new) / f"new-{sha}{_suffix(target)}").write_bytes(case)
            if log is not None and time.perf_counter() > next_log:
                next_log += 30.0
                log(f"... {stats.cases} cases, {time.perf_counter() - t0:.0f} s, "
                    f"{len(stats.failures)} failure(s), {len(stats.signatures)} outcomes")
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop, and keep the figures so far
        stats.interrupted = True
    finally:
        runner.stop()
        stats.seconds = time.perf_counter() - t0
    return stats


def _suffix(target: str) -> str:
    if target == "smsh":
        return ".smsh"
    return READER_TARGETS[target]


def target_of(path: str | os.PathLike) -> str:
    """The fuzz target a reproducer file belongs to, by its suffix."""
    suffix = Path(path).suffix.lower()
    for t, s in READER_TARGETS.items():
        if s == suffix:
            return t
    return "smsh"


def _record(stats: FuzzStats, res: CaseResult, case: bytes, strategy: str,
            crashes, target: str = "smsh") -> bool:
    """Count one result; save a failure; return whether its outcome is new."""
    stats.cases += 1
    stats.outcomes[res.outcome] += 1
    stats.strategies[strategy] += 1
    stats.targets[target] += 1
    stats.target_outcomes.setdefault(target, Counter())[res.outcome] += 1
    if target == "smsh" and res.deep:
        sec = res.signature.split("|")[1] if res.outcome not in ("ok", "FAIL") else (
            "decoded" if res.outcome == "ok" else "FAIL")
        stats.sections[re.sub(r" \(cluster \d+\)", "", sec)] += 1
    stats.slowest = max(stats.slowest, res.seconds)
    for w in res.warned:
        stats.warnings[w] += 1
    new = res.signature not in stats.signatures
    stats.signatures.add(res.signature)
    if res.outcome == USD_CRASH and crashes is not None:  # kept, to replay isolated
        d = Path(crashes)
        d.mkdir(parents=True, exist_ok=True)
        (d / f"usdcrash-{hashlib.sha1(case).hexdigest()[:16]}{_suffix(target)}").write_bytes(
            case)
    if res.outcome == "FAIL":
        sha = hashlib.sha1(case).hexdigest()[:16]
        path = None
        if crashes is not None:
            d = Path(crashes)
            d.mkdir(parents=True, exist_ok=True)
            path = d / f"crash-{sha}{_suffix(target)}"
            path.write_bytes(case)
            (d / f"crash-{sha}.txt").write_text(f"{res.signature}\n\n{res.detail}")
        stats.failures.append((sha, res.signature, str(path) if path else None))
    return new


# --------------------------------------------------------------------------- command line


def main(argv: list[str] | None = None) -> int:
    """``python -m spectramesh.fuzz``: run the fuzzer; exit 0 when no case failed."""
    ap = argparse.ArgumentParser(prog="python -m spectramesh.fuzz", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="wall-clock budget")
    ap.add_argument("--max-cases", type=int, help="stop after this many cases")
    ap.add_argument("--corpus", help="folder of seed streams (*.smsh)")
    ap.add_argument("--no-fresh", action="store_true",
                    help="do not add the seed streams made in code (seed_streams)")
    ap.add_argument("--seed", type=int, default=None, help="mutation seed (default: time)")
    ap.add_argument("--case-seconds", type=float, default=DEFAULT_CASE_SECONDS)
    ap.add_argument("--memory-mb", type=int, default=DEFAULT_MEMORY_MB)
    ap.add_argument("--crashes", default="tests/fuzz/crashes",
                    help="folder for reproducers of failures")
    ap.add_argument("--save-new", help="folder that receives cases with new outcomes")
    ap.add_argument("--replay", nargs="+", metavar="FILE", help="run these cases only")
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--targets", default="all",
                    help="comma-separated: smsh and readers (npz, obj, objtar, pc2, mdd, "
                    "glb, gltf, usda, usdc), or 'all' (default) or 'readers'")
    ap.add_argument("--smsh-share", type=float, default=0.5,
                    help="share of the cases that go to the .smsh decoder (default 0.5)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return run_worker(args.case_seconds, args.memory_mb)
    if args.replay:
        runner, bad = Runner(args.case_seconds, args.memory_mb), 0
        try:
            for f in args.replay:
                res = runner.run(Path(f).read_bytes(), target_of(f))
                bad += res.outcome == "FAIL"
                print(f"{f}: {res.outcome} ({res.seconds:.3f} s) {res.signature}")
                if res.detail:
                    print(res.detail)
        finally:
            runner.stop()
        return 1 if bad else 0
    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)  # a bounded campaign's kill keeps its figures
    targets = _parse_targets(args.targets)
    seeds = load_corpus(args.corpus)
    if not args.no_fresh:
        seeds += seed_streams()
    seed = int(time.time()) if args.seed is None else args.seed
    print(f"fuzz: {len(seeds)} stream seeds, targets {','.join(targets)}, "
          f"{args.seconds:.0f} s, mutation seed {seed}, "
          f"case bound {args.case_seconds:.0f} s / {args.memory_mb} MiB", flush=True)
    stats = fuzz(seeds, seconds=args.seconds, max_cases=args.max_cases, seed=seed,
                 case_seconds=args.case_seconds, memory_mb=args.memory_mb,
                 crashes=args.crashes, save_new=args.save_new,
                 log=lambda s: print(s, flush=True), targets=targets,
                 smsh_share=args.smsh_share)
    print(stats.summary(), flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(dict(stats.as_dict(), seed=seed), indent=1))
    return 1 if stats.failures else 0


def _parse_targets(text: str) -> tuple[str, ...]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    out: list[str] = []
    for t in names:
        group = TARGETS if t == "all" else TARGETS[1:] if t == "readers" else (t,)
        for g in group:
            if g not in TARGETS:
                raise SystemExit(f"unknown fuzz target {g!r}; known: {', '.join(TARGETS)}")
            if g not in out:
                out.append(g)
    return tuple(out)

