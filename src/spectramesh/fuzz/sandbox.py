"""The fuzz cases' sandbox: a worker process that runs each case under a time and a
memory limit, and the driver's side of it (:class:`Runner`).

Cases run in a worker process with ``RLIMIT_AS`` set (the memory bound, ``memory_mb``)
and a CPU-time interval timer (the time bound, ``case_seconds``); the driver also kills a
worker that does not answer within six times that plus 30 s.
"""

from __future__ import annotations

import json
import os
import select
import signal
import struct
import subprocess
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

from ..errors import DecodeLimitError, FormatError
from ..runtime.parallel import child_env, die_with_parent
from .outcomes import CaseResult, CaseTimeout, is_deep, signature
from .readers import ReaderWorkspace, check_reader
from .stream import check_stream

DEFAULT_CASE_SECONDS = 10.0
#: How long a fresh worker may take to import everything and say it is ready.
STARTUP_SECONDS = 300.0
_READY = '{"ready": true}'
DEFAULT_MEMORY_MB = 2048


#: Decoder memory limit of a case: half the worker's address-space bound, so that a
#: stream within the decoder's limits never reaches the bound (that would be a
#: MemoryError, a failure: the memory estimate was wrong).
_DECODE_MEMORY = (DEFAULT_MEMORY_MB << 20) // 2
_WORKSPACE = None


def _reader_workspace():
    global _WORKSPACE
    if _WORKSPACE is None:
        _WORKSPACE = ReaderWorkspace()
    return _WORKSPACE


def check_case(data: bytes, target: str = "smsh") -> CaseResult:
    """Run one case as the contract demands; return how it ended.

    ``target`` ``"smsh"``: decode ``data``; a decode that returns must give finite
    vertices and faces within the vertex count, ``stream_info`` must agree (return or
    raise a FormatError), and only FormatErrors may escape (the decoder's limits are
    half the worker's memory bound). Another target (a key of
    :data:`spectramesh.fuzz.readers.READER_TARGETS`): read ``data`` as such a file (see
    :func:`spectramesh.fuzz.readers.check_reader`). Anything else, including a
    :class:`MemoryError`, is a failure. Runs in this process: bound its time and memory
    from outside (:func:`fuzz` does).
    """
    t0 = time.perf_counter()
    if data.startswith(_SELFTEST) and os.environ.get("SPECTRAMESH_FUZZ_SELFTEST") == "1":
        return _selftest(data[len(_SELFTEST):].decode(), t0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if target != "smsh":
                outcome, sig, deep = check_reader(data, target, _reader_workspace())
            else:
                outcome, sig, deep = check_stream(data, _DECODE_MEMORY)
        except DecodeLimitError as exc:  # says which limit; no damage to locate
            outcome, sig, deep = type(exc).__name__, signature(exc), True
        except FormatError as exc:
            outcome, sig, deep = type(exc).__name__, signature(exc), is_deep(exc)
            if exc.section is None and exc.offset is None:  # the message must say where
                sig = "NOWHERE|" + sig
        except CaseTimeout:
            return CaseResult("FAIL", "timeout", time.perf_counter() - t0,
                              "case ran past its time bound:\n" + traceback.format_exc())
        except BaseException as exc:  # noqa: BLE001 - the point: nothing else may escape
            if isinstance(exc, KeyboardInterrupt):
                raise
            return CaseResult("FAIL", f"{type(exc).__name__}", time.perf_counter() - t0,
                              traceback.format_exc())
    warned = tuple(sorted({f"{w.category.__name__}: {w.message} "
                           f"({Path(w.filename).name}:{w.lineno})"[:200] for w in caught}))
    return CaseResult(outcome, sig, time.perf_counter() - t0, "", warned, deep)


_SELFTEST = b"SPECTRAMESH-FUZZ-SELFTEST:"


def _selftest(what: str, t0: float) -> CaseResult:
    """Misbehave on purpose, to test the driver's bounds (only with the environment
    variable SPECTRAMESH_FUZZ_SELFTEST=1: stream bytes alone never get here)."""
    try:
        if what == "loop":  # a Python loop: the interval timer stops it
            while True:
                pass
        elif what == "stuck":  # deaf to the timer: the driver's watchdog kills it
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM, signal.SIGPROF})
            time.sleep(3600)
        elif what == "alloc":  # above the address-space limit
            np.empty(1 << 34, dtype=np.uint8)  # address space only: never touched
        elif what == "die":
            os._exit(3)
    except CaseTimeout:
        return CaseResult("FAIL", "timeout", time.perf_counter() - t0, "self-test loop")
    except MemoryError:
        return CaseResult("FAIL", "MemoryError", time.perf_counter() - t0, "self-test alloc")
    return CaseResult("ok", "ok", time.perf_counter() - t0)


def _limit_memory(mb: int) -> None:
    try:
        import resource  # defers resource: POSIX only
    except ImportError:  # not on POSIX: the parent's watchdog is the only bound
        return
    limit = int(mb) << 20
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


#: Targets read by usd-core, and the outcome of a case that crashes it (see Runner.run).
USD_TARGETS = ("usda", "usdc")
USD_CRASH = "UsdCoreCrash"
#: Case targets in the order of their protocol byte.
TARGETS = ("smsh", "npz", "obj", "objtar", "pc2", "mdd", "glb", "gltf", "usda", "usdc")


def run_worker(case_seconds: float, memory_mb: int) -> int:
    """Read cases (target byte, u32 length, bytes) on stdin, answer one JSON line per
    case on stdout (``python -m spectramesh.fuzz --worker``)."""
    global _DECODE_MEMORY
    # The codec and the readers are imported (with their memory) at the top of this
    # package's modules, before the limit; usd-core and pygltflib here.
    for mod in ("pygltflib", "pxr.Usd", "pxr.UsdGeom", "pxr.Sdf"):
        try:
            __import__(mod)
        except ImportError:
            pass
    die_with_parent()  # a killed driver leaves no worker behind
    _DECODE_MEMORY = (int(memory_mb) << 20) // 2
    ws = _reader_workspace()
    _limit_memory(memory_mb)
    try:
        return _serve(case_seconds)
    finally:
        ws.close()


def _serve(case_seconds: float) -> int:
    """The worker's loop: each case under the interval timer."""

    def on_alarm(signum, frame):
        raise CaseTimeout()

    # CPU time, not wall time: on a shared, loaded machine a case's bound means the same.
    signal.signal(signal.SIGPROF, on_alarm)
    inp, out = sys.stdin.buffer, sys.stdout
    out.write(_READY + "\n")  # imports done: the driver's bounds start with the cases
    out.flush()
    while True:
        head = inp.read(5)
        if len(head) < 5:
            return 0
        kind, n = struct.unpack("<BI", head)
        data = inp.read(n)
        signal.setitimer(signal.ITIMER_PROF, case_seconds)
        try:
            res = check_case(data, TARGETS[kind])
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
        out.write(json.dumps(res.__dict__) + "\n")
        out.flush()


class Runner:
    """A worker process and the watchdog around it."""

    def __init__(self, case_seconds: float, memory_mb: int, hard_seconds: float | None = None):
        self.case_seconds, self.memory_mb = case_seconds, memory_mb
        #: the watchdog: a worker silent for this long is killed (the timer is the soft bound)
        self.hard_seconds = 6 * case_seconds + 30 if hard_seconds is None else hard_seconds
        self.proc: subprocess.Popen | None = None

    def _start(self) -> None:
        env = child_env(dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                             MKL_NUM_THREADS="1", PYTHONWARNINGS="ignore"))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "spectramesh.fuzz", "--worker",
             "--case-seconds", str(self.case_seconds), "--memory-mb", str(self.memory_mb)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        # Its start-up (imports of numpy, scipy, usd-core: seconds, more on a loaded
        # machine) is not part of any case's time bound.
        ready, _, _ = select.select([self.proc.stdout], [], [], STARTUP_SECONDS)
        line = self.proc.stdout.readline() if ready else b""
        if line.strip() != _READY.encode():
            self.stop()
            raise RuntimeError(f"the fuzz worker did not start within {STARTUP_SECONDS} s")

    def stop(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            self.proc = None

    def run(self, data: bytes, target: str = "smsh") -> CaseResult:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        t0 = time.perf_counter()
        try:
            self.proc.stdin.write(struct.pack("<BI", TARGETS.index(target), len(data)) + data)
            self.proc.stdin.flush()
        except BrokenPipeError:
            self.stop()
            return CaseResult("FAIL", "worker died", 0.0, "the worker closed its input")
        # Hard bound: the interval timer cannot interrupt a long call inside C code.
        ready, _, _ = select.select([self.proc.stdout], [], [], self.hard_seconds)
        if not ready:
            self.stop()
            return CaseResult("FAIL", "hang", time.perf_counter() - t0,
                              f"no answer within {self.hard_seconds:.0f} s: killed")
        line = self.proc.stdout.readline()
        if not line:
            code = self.proc.wait()
            self.proc = None
            if target in USD_TARGETS and code < 0:
                # usd-core crashed in the worker, which reads USD in-process on purpose:
                # spectramesh.io.read isolates USD, so users get an UnreadableFileError
                # (tests/test_faults.py). Counted apart, not a failure of spectramesh.
                return CaseResult(USD_CRASH, f"{USD_CRASH}|{target}|signal {-code}",
                                  time.perf_counter() - t0, deep=True)
            return CaseResult("FAIL", f"worker died ({code})", time.perf_counter() - t0,
                              f"the worker exited with status {code} (a signal if < 0)")
        res = CaseResult(**{k: (tuple(v) if k == "warned" else v)
                            for k, v in json.loads(line).items()})
        if res.outcome == "FAIL":
            self.stop()  # a failed worker may hold damaged state: start afresh
        return res


__all__ = ["DEFAULT_CASE_SECONDS", "DEFAULT_MEMORY_MB", "STARTUP_SECONDS", "TARGETS", "USD_CRASH",
           "USD_TARGETS", "Runner", "check_case", "run_worker"]
