"""One benchmark run in a fresh process: read, encode, decode, measure, print one result.

Run as ``python -m spectramesh.bench._worker`` with a JSON job on stdin::

    {"input": PATH, "read_options": {...}, "codec": NAME, "params": {...},
     "keep": PATH or null}

and prints ``RESULT {json}`` as its last line. A process per run gives each its own peak
memory figure and keeps one codec's crash or hang from taking the benchmark down.

peak_mb: on Linux the process's peak resident set (VmHWM) is reset just before encoding
(``/proc/self/clear_refs``), so ``peak_mb = VmHWM - VmRSS`` at that moment: what encode and
decode added to the loaded input, including native allocations (Draco, meshoptimizer,
CHOLMOD). Worker processes a codec starts (spectramesh's per-cluster pool) are added as
the largest child's peak resident set (``RUSAGE_CHILDREN``). Elsewhere ``ru_maxrss``
minus the resident size before encoding is used.
"""

from __future__ import annotations

import gc
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .. import io
from ..baselines import get_codec
from ..runtime.parallel import die_with_parent
from .metrics import quality


def _status_kb(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _reset_peak() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def run_job(job: dict) -> dict:
    """Run one job (see the module notes); return the result row as a dict.

    BLAS is pinned to one thread for the whole run: on a 2-core machine that also runs
    other work, two OpenBLAS threads made a small SVD (2338 x 177) twenty times slower.
    Codecs that parallelise on their own (spectramesh's per-cluster worker processes)
    still do.
    """
    with threadpool_limits(limits=1):
        return _run_job(job)


def _run_job(job: dict) -> dict:
    anim = io.read(job["input"], **job.get("read_options", {}))
    codec = get_codec(job["codec"])
    params = job.get("params", {})
    gc.collect()
    reset = _reset_peak()
    rss0 = _status_kb("VmRSS") or 0
    if not reset:
        rss0 = min(rss0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    t0 = time.perf_counter()
    data = codec.encode(anim, **params)
    t1 = time.perf_counter()
    dec = codec.decode(data)
    t2 = time.perf_counter()
    peak = (_status_kb("VmHWM") if reset else None) or resource.getrusage(
        resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    peak_mb = (max(peak - rss0, 0) + children) / 1024.0
    if dec.vertices.shape != anim.vertices.shape:
        raise RuntimeError(f"decoded shape {dec.vertices.shape} != {anim.vertices.shape}")
    if not np.array_equal(dec.faces, anim.faces):
        raise RuntimeError("decoded faces differ from the original's")
    row = {
        "bytes": len(data),
        "bpvf": 8.0 * len(data) / (anim.n_frames * anim.n_vertices),
        **quality(anim, dec),
        "encode_s": t1 - t0,
        "decode_s": t2 - t1,
        "peak_mb": peak_mb,
        "connectivity_bytes": int(codec.connectivity_bytes(data)),
        "frames": anim.n_frames,
        "vertices": anim.n_vertices,
    }
    if job.get("keep"):
        io.write(job["keep"], dec, force=True)
    return row


def main() -> int:
    die_with_parent()  # never outlive the benchmark that started this run
    job = json.loads(sys.stdin.read())
    try:
        row = run_job(job)
    except Exception as exc:  # report, do not crash the benchmark
        print("RESULT " + json.dumps({"error": f"{type(exc).__name__}: {exc}"}))
        return 1
    print("RESULT " + json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
