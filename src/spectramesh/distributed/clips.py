"""spectramesh on Dask's distributed scheduler: libraries of clips, and long clips, over
the workers of one machine or of many.

Clips are independent, and so are the clusters inside one clip's encoder and decoder, so
both become Dask tasks:

- :func:`encode_many` / :func:`decode_many` submit one task per clip; the streams come
  back in input order, each output is written as soon as its clip is done, a failed clip
  is reported with its error and the others go on.
- Inside a clip's task the per-cluster work (bases, projection, coding; on decode the
  bases and the reconstruction) is submitted as tasks too when the clip is long, or when
  there are fewer clips than worker threads (:func:`on_dask` does the same for one
  ``spectramesh.encode`` call in this process). The encoder and the decoder do not know:
  their :func:`~spectramesh.runtime.parallel.run_tasks` calls go to a :class:`DaskRunner`.
- Every task runs with BLAS on one thread, as the local encoder does, so the bytes are
  the serial encoder's whatever the number of workers and machines (of one CPU family:
  see docs/distributed.md).
- Workers need nothing but the package: an input is read by the worker from its path
  when every worker sees the same file there (size and modification time), and sent as
  bytes otherwise.

Rate-controlled encodes (a target, or no option) search in the clip's task, one candidate
after another; the bases of a spectral candidate's clusters go through ``run_tasks``, and
so become tasks too.
"""

from __future__ import annotations

import contextlib
import copy
import glob
import logging
import os
import sys
import tempfile
import threading
import time
import traceback
import uuid
import warnings
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .. import codec, io, metrics
from .._version import __version__
from ..animation import Animation
from ..bitstream import read_container
from ..codec import EncodeParams, ParsedStream
from ..errors import InputError, OutputExistsError, SpectrameshError, UsageError
from ..metrics.quality import clip_quality
from ..runtime.files import check_output, write_bytes
from ..runtime.parallel import default_workers, task_runner

#: Vertex-frames (frames x vertices) from which a clip's clusters become tasks of their
#: own even when there are more clips than worker threads (about 10 s of encoding).
LONG_CLIP = 2_000_000
#: Arguments larger than this (bytes) are scattered to the workers once rather than
#: carried in the task graph.
SCATTER_BYTES = 1 << 20
#: How long to wait for a first worker on a scheduler that has none (seconds).
WORKER_WAIT_S = 60.0


# --------------------------------------------------------------------------- cluster


def parse_scheduler(address: str) -> tuple[str, int | str]:
    """Return ``("local", workers)`` or ``("remote", address)`` for ``--scheduler``.

    ``local`` is a :class:`distributed.LocalCluster` of one single-threaded worker process
    per usable core, ``local:N`` of N; anything else is a scheduler's address
    (``tcp://host:8786``, ``host:8786``, ``tls://...``), or the path of the JSON file
    that ``dask scheduler --scheduler-file`` writes.
    """
    a = str(address).strip()
    if a == "local":
        return "local", default_workers(1 << 30)
    if a.startswith("local:"):
        try:
            n = int(a[6:])
        except ValueError:
            n = 0
        if n < 1:
            raise UsageError(f"--scheduler {address}: local:N takes a worker count N >= 1")
        return "local", n
    if not a:
        raise UsageError("--scheduler needs an address (tcp://host:8786), 'local' or "
                         "'local:N'")
    return "remote", a


@contextlib.contextmanager
def connect(scheduler: str, *, wait_s: float = WORKER_WAIT_S,
            timeout_s: float = 20.0) -> Iterator:
    """Yield a :class:`distributed.Client` for ``scheduler`` (see :func:`parse_scheduler`).

    A local cluster is started here and stopped when the block ends. A remote scheduler
    must answer within ``timeout_s`` seconds and have a worker within ``wait_s``; every
    worker must have spectramesh (a warning when not this version).

    Raises
    ------
    UsageError
        When the scheduler cannot be reached, has no worker, or a worker lacks spectramesh.
    """
    from distributed import Client, LocalCluster  # defers dask

    kind, arg = parse_scheduler(scheduler)
    if kind == "local":
        # One thread per worker process: the codec's work holds the GIL in places, and
        # BLAS is pinned to one thread anyway.
        with LocalCluster(n_workers=int(arg), threads_per_worker=1, processes=True,
                          dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            check_workers(client)
            yield client
        return
    try:
        if os.path.isfile(arg):  # a scheduler file (shared file systems, HPC batch jobs)
            client = Client(scheduler_file=arg, timeout=f"{timeout_s}s")
        else:
            client = Client(arg, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {arg}: {exc}") from None
    with client:
        if not client.scheduler_info().get("workers"):
            try:
                client.wait_for_workers(1, timeout=wait_s)
            except TimeoutError:
                raise UsageError(f"no Dask worker joined {arg} within {wait_s:.0f} s; start "
                                 f"some with `dask worker {arg}`") from None
        check_workers(client)
        yield client


def check_workers(client) -> dict:
    """Return ``{worker address: spectramesh version}``; refuse workers without
    spectramesh, warn when their version differs from this one (another version may
    write other bytes)."""
    versions = client.get_versions(packages=["spectramesh"])
    out = {}
    for addr, info in versions.get("workers", {}).items():
        v = info.get("packages", {}).get("spectramesh")
        if v is None:
            raise UsageError(f"Dask worker {addr} cannot import spectramesh: install it in "
                             f"the workers' environment (spectramesh {__version__})")
        out[addr] = v
    other = {a: v for a, v in out.items() if v != __version__}
    if other:
        warnings.warn(f"{len(other)} Dask worker(s) run another spectramesh than this "
                      f"process ({__version__}): {sorted(set(other.values()))}; their "
                      "streams may differ", stacklevel=2)
    return out


def pin_blas() -> None:
    """Pin this process's BLAS and OpenMP pools to one thread, for good.

    Not a context that restores the old limits: a Dask worker may run several tasks in
    threads of one process, and one task's restore would unpin another's BLAS.
    """
    threadpool_limits(limits=1)


def _worker_address() -> str:
    try:
        from distributed import get_worker  # defers dask

        return get_worker().address
    except ValueError:  # not in a worker: run inline
        return "local"


# --------------------------------------------------------------------------- tasks


def _cluster_task(fn: Callable, args: tuple):
    """One per-cluster task on a worker: ``(fn(*args), worker address)``."""
    pin_blas()
    return fn(*args), _worker_address()


def _nbytes(x) -> int:
    if isinstance(x, np.ndarray):
        return x.nbytes
    if isinstance(x, (bytes, bytearray, memoryview)):
        return len(x)
    return 0


class DaskRunner:
    """The ``run_tasks`` of :mod:`spectramesh.runtime.parallel` as Dask tasks.

    Each ``fn(*t)`` is one task, gathered in order; large arguments (the frames of a
    cluster, the faces shared by all) are scattered once rather than carried in the
    graph. Inside a Dask task (``client`` None) the tasks are submitted with
    :func:`distributed.worker_client`, which frees the calling task's thread while they
    run, so a clip task waiting for its clusters never holds a worker hostage.

    Parameters
    ----------
    client : distributed.Client, optional
        Where to submit; None inside a Dask task.

    Attributes
    ----------
    workers : set of str
        Addresses of the workers that ran the tasks.
    tasks : int
        Tasks submitted.
    seconds : float
        Wall time from their submission to their last result.
    """

    def __init__(self, client=None):
        self.client = client
        self.workers: set[str] = set()
        self.tasks = 0
        self.seconds = 0.0

    def __call__(self, fn: Callable, tasks: list[tuple], progress=None) -> list:
        if len(tasks) <= 1:  # nothing to spread
            pin_blas()
            out = []
            for t in tasks:
                out.append(fn(*t))
                if progress:
                    progress()
            return out
        if self.client is not None:
            return self._run(self.client, fn, tasks, progress)
        from distributed import worker_client  # defers dask

        with worker_client() as client:
            return self._run(client, fn, tasks, progress)

    def _run(self, client, fn: Callable, tasks: list[tuple], progress) -> list:
        from distributed import as_completed  # defers dask

        scattered: dict[int, object] = {}

        def arg(x):
            if _nbytes(x) < SCATTER_BYTES:
                return x
            if id(x) not in scattered:
                scattered[id(x)] = client.scatter(x, hash=False)
            return scattered[id(x)]

        t0 = time.perf_counter()
        token = uuid.uuid4().hex[:10]
        name = getattr(fn, "__name__", "task").strip("_")
        futures = [client.submit(_cluster_task, fn, tuple(arg(a) for a in t), pure=False,
                                 key=f"{name}-{token}-{i}") for i, t in enumerate(tasks)]
        self.tasks += len(futures)
        try:
            if progress:
                for _ in as_completed(futures):
                    progress()
            results = client.gather(futures)  # in order; raises the first task's error
        except BaseException:
            client.cancel(futures)
            raise
        out = []
        for res, addr in results:
            self.workers.add(addr)
            out.append(res)
        self.seconds += time.perf_counter() - t0
        return out


@contextlib.contextmanager
def on_dask(client) -> Iterator[DaskRunner]:
    """Run the per-cluster work of the ``spectramesh.encode`` / ``decode`` calls made in
    this block (in this thread) as tasks of ``client``'s cluster: one long clip over many
    machines. The bytes are the same as without.

    >>> with on_dask(client):                      # doctest: +SKIP
    ...     data = spectramesh.encode(anim, clusters=8, bases=300)
    """
    runner = DaskRunner(client)
    with task_runner(runner):
        yield runner


# --------------------------------------------------------------------------- inputs


def fingerprint(path: str) -> tuple | None:
    """Return what identifies the input ``path`` across machines: sizes and modification
    times (whole seconds: file systems differ in precision) of the file, or of the files
    of a folder or a glob; None when nothing is there."""
    def stamp(p: Path) -> tuple:
        st = p.stat()
        return (st.st_size, int(st.st_mtime))

    try:
        p = Path(path)
        if p.is_file():
            return ("file",) + stamp(p)
        if p.is_dir():
            files = sorted(f for f in p.rglob("*") if f.is_file())
            return ("dir",) + tuple((str(f.relative_to(p)),) + stamp(f) for f in files)
        if any(c in str(path) for c in "*?["):
            files = sorted(Path(f) for f in glob.glob(str(path)) if os.path.isfile(f))
            return ("glob",) + tuple((str(f),) + stamp(f) for f in files) if files else None
    except OSError:
        return None
    return None


def _fingerprints(paths: list[str]) -> list:
    return [fingerprint(p) for p in paths]


class NotShared(Exception):
    """A worker does not see an input as the client does: send its bytes instead."""


@dataclass(frozen=True)
class Source:
    """An input as a worker gets it: a path it reads itself, or the input's bytes.

    The bytes (a file's, or the animation this process read from a folder or a glob)
    travel as a task argument of their own, so that Dask hands the worker the data of a
    scattered future.

    Attributes
    ----------
    path : str
        The input's path (its name, when sent).
    stamp : tuple or None
        The :func:`fingerprint` the worker must see at ``path`` (None: whatever is there).
    name : str
        The input as the user named it (for messages); default ``path``.
    """

    path: str
    stamp: tuple | None = None
    name: str = ""


@contextlib.contextmanager
def _named(local: str, src: Source) -> Iterator[None]:
    """Errors name the input as the user did, not the worker's path or copy of it."""
    try:
        yield
    except SpectrameshError as exc:
        msg = str(exc).replace(str(local), src.name or src.path)
        if msg == str(exc):
            raise
        new = copy.copy(exc)
        new.args = (msg,)
        raise new from None


def _local_path(src: Source, data, folder: Path) -> str:
    """Return a local path of a file input: its own when shared, else its bytes written
    under its own name in ``folder`` (readers take the format and the name from it)."""
    if data is None:
        if src.stamp is not None and fingerprint(src.path) != src.stamp:
            raise NotShared(src.path)
        return src.path
    p = folder / (Path(src.path).name or "input")
    p.write_bytes(data)
    return str(p)


def _read_animation(src: Source, data, mesh: Source | None, mesh_data, read_opts: dict):
    """Return ``(Animation, input bytes)`` of a clip on a worker."""
    if isinstance(data, Animation):
        return data, 0
    with tempfile.TemporaryDirectory(prefix="spectramesh-dask-") as tmp:
        opts = dict(read_opts)
        path = _local_path(src, data, Path(tmp))
        if mesh is not None:
            opts["mesh"] = _local_path(mesh, mesh_data, Path(tmp))
        with _named(path, src):
            return io.read(path, **opts), io.input_size(path)


def _failure(exc: BaseException) -> dict:
    code = exc.exit_code if isinstance(exc, SpectrameshError) else 1
    return {"ok": False, "error": str(exc), "error_type": type(exc).__name__,
            "exit_code": code, "internal": not isinstance(exc, SpectrameshError),
            "traceback": traceback.format_exc()}


def _split_here(split: bool | None, vertex_frames: int, spare_threads: bool) -> bool:
    if split is not None:
        return bool(split)
    return spare_threads or vertex_frames >= LONG_CLIP


def _run_codec(split: bool, call: Callable):
    """Run ``call()`` with its clusters on Dask (``split``) or in this thread; return
    ``(result, runner or None)``."""
    if not split:
        return call(), None
    runner = DaskRunner()
    with task_runner(runner):
        return call(), runner


def _encode_clip(src: Source, data, mesh: Source | None, mesh_data, params: dict,
                 read_opts: dict, quality: bool, split: bool | None,
                 spare_threads: bool) -> dict:
    """The task of one clip: read, encode (and measure); the stream comes back."""
    pin_blas()
    t0, cpu0 = time.perf_counter(), time.thread_time()
    times: dict = {}
    try:
        t = time.perf_counter()
        anim, input_bytes = _read_animation(src, data, mesh, mesh_data, read_opts)
        times["read_s"] = time.perf_counter() - t
        stats: dict = {}
        here = _split_here(split, anim.n_frames * anim.n_vertices, spare_threads)
        t = time.perf_counter()
        stream, runner = _run_codec(here, lambda: codec.encode(anim, stats=stats, workers=1,
                                                               **params))
        times["encode_s"] = time.perf_counter() - t
        q = None
        if quality:
            t = time.perf_counter()
            back, _ = _run_codec(here, lambda: codec.decode(stream, workers=1))
            q = clip_quality(anim, back, len(stream))
            times["quality_s"] = time.perf_counter() - t
    except NotShared:
        return {"ok": False, "not_shared": True}
    except Exception as exc:  # noqa: BLE001 - one clip's failure, reported, not fatal
        return _failure(exc)
    times["total_s"] = time.perf_counter() - t0
    times["cpu_s"] = time.thread_time() - cpu0  # this task's thread; not its clusters'
    return {"ok": True, "data": stream, "frames": anim.n_frames, "vertices": anim.n_vertices,
            "faces": anim.n_faces, "raw_bytes": int(anim.vertices.size * 4
                                                    + anim.faces.size * 4),
            "input_bytes": input_bytes, "stats": stats, "times": times, "quality": q,
            **_where(runner)}


def _where(runner: DaskRunner | None) -> dict:
    me = _worker_address()
    return {"worker": me, "cluster_tasks": runner.tasks if runner else 0,
            "cluster_workers": sorted(runner.workers) if runner else [],
            "cluster_s": runner.seconds if runner else 0.0}


def _decode_clip(src: Source, data, output: str, probe: str | None, force: bool,
                 frames, split: bool | None, spare_threads: bool,
                 limits: dict | None = None) -> dict:
    """The task of one stream: read, decode (within ``limits``: the keywords
    ``limits``, ``max_vertices``, ``max_memory`` of :func:`spectramesh.decode`), write the
    output (here when this worker sees ``probe``, the file this run made in the output
    folder; else its bytes come back)."""
    pin_blas()
    t0, cpu0 = time.perf_counter(), time.thread_time()
    times: dict = {}
    try:
        t = time.perf_counter()
        if data is None:
            path = _local_path(src, None, Path())
            with _named(path, src):
                data = io.read_file_bytes(path)
        stream = data
        times["read_s"] = time.perf_counter() - t
        info = codec.stream_info(stream)
        here = _split_here(split, info["frames"] * info["vertices"], spare_threads)
        t = time.perf_counter()
        anim, runner = _run_codec(here, lambda: codec.decode(stream, frames=frames,
                                                             workers=1, **(limits or {})))
        times["decode_s"] = time.perf_counter() - t
        t = time.perf_counter()
        payload = None
        if probe is not None and os.path.exists(probe):
            io.write(output, anim, force=force)
            out_bytes = io.input_size(output)
        else:
            with tempfile.TemporaryDirectory(prefix="spectramesh-dask-") as tmp:
                p = Path(tmp) / Path(output).name
                if io.format_of(p, for_writing=True) == "objseq":
                    raise UsageError(f"{output}: an OBJ folder is written by the workers, "
                                     "and they do not see the output folder: give one "
                                     "they share, or another --format")
                io.write(p, anim)
                payload = p.read_bytes()
            out_bytes = len(payload)
        times["write_s"] = time.perf_counter() - t
    except NotShared:
        return {"ok": False, "not_shared": True}
    except Exception as exc:  # noqa: BLE001 - one clip's failure, reported, not fatal
        return _failure(exc)
    times["ms_per_frame"] = 1000.0 * times["decode_s"] / max(anim.n_frames, 1)
    times["total_s"] = time.perf_counter() - t0
    times["cpu_s"] = time.thread_time() - cpu0  # this task's thread; not its clusters'
    return {"ok": True, "data": payload, "frames": anim.n_frames,
            "stream_frames": info["frames"], "vertices": anim.n_vertices,
            "faces": anim.n_faces, "bytes": len(stream), "output_bytes": out_bytes,
            "info": {k: info[k] for k in ("version", "clusters", "keyframe", "decoder")},
            "times": times, **_where(runner)}


# --------------------------------------------------------------------------- resume


def verify_stream(path: str) -> None:
    """Check a finished ``.smsh`` output cheaply: its header and every section's CRC
    (no decoding). Raises :class:`~spectramesh.errors.FormatError` or ``OSError``."""
    read_container(Path(path).read_bytes())


def verify_animation(path: str, stream: str | None = None) -> None:
    """Check a finished decode output: an ``.npz``'s zip CRCs and array shapes (others:
    read whole), against the counts in ``stream``'s header when given.

    Raises
    ------
    SpectrameshError or OSError
        When the output is damaged or does not match the stream.
    """
    want = None
    if stream is not None and Path(stream).is_file():
        p = ParsedStream(Path(stream).read_bytes()).params
        want = (p.n_vertices, p.n_faces)
    if str(path).lower().endswith(".npz") and Path(path).is_file():
        try:
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
                if bad is not None:
                    raise InputError(f"{path}: member {bad} fails its CRC")
        except zipfile.BadZipFile as exc:
            raise InputError(f"{path}: {exc}") from None
    anim = io.read(path)
    if want is not None and (anim.n_vertices, anim.n_faces) != want:
        raise InputError(f"{path}: {anim.n_vertices} vertices, {anim.n_faces} faces; the "
                         f"stream has {want[0]}, {want[1]}")


def finished(output: str, verify: Callable[[str], None]) -> str | None:
    """Return None when ``output`` exists and passes ``verify`` (a resumed run skips it),
    else why not: ``"missing"`` or the verification's error."""
    if not Path(output).exists():
        return "missing"
    try:
        verify(output)
    except (SpectrameshError, OSError, ValueError) as exc:
        return str(exc) or type(exc).__name__
    return None


# --------------------------------------------------------------------------- many clips


@dataclass
class ClipResult:
    """What happened to one clip of :func:`encode_many` / :func:`decode_many`.

    Attributes
    ----------
    input, output : str
    ok : bool
    skipped : bool
        A resumed run found the output finished (``ok`` too).
    error : str or None
        Why the clip failed; ``error_type`` its exception's name, ``exit_code`` the
        command line's code for it (2 usage, 3 bad input, 4 corrupt stream, 1 internal).
    frames, vertices, bytes : int or None
        Of the animation and the stream.
    bpvf : float or None
        Bits per vertex per frame of the stream.
    seconds : float or None
        Time in the clip's task (read, code, measure; not the queue).
    worker : str or None
        The worker that ran the clip's task; ``cluster_workers`` those that ran its
        per-cluster tasks (``cluster_tasks`` of them), when it was split.
    sent : bool
        The input went to the worker as bytes (the workers do not see its path).
    note : str or None
        What a resumed run did about an output that did not verify.
    detail : dict
        The task's whole report (``stats``, ``times``, ``quality``, ...).
    """

    input: str
    output: str | None
    ok: bool
    skipped: bool = False
    error: str | None = None
    error_type: str | None = None
    exit_code: int = 0
    frames: int | None = None
    vertices: int | None = None
    bytes: int | None = None
    bpvf: float | None = None
    seconds: float | None = None
    worker: str | None = None
    cluster_workers: list = field(default_factory=list)
    cluster_tasks: int = 0
    sent: bool = False
    note: str | None = None
    detail: dict = field(default_factory=dict)

    def record(self) -> dict:
        """JSON-ready summary (``detail`` left out)."""
        d = {k: getattr(self, k) for k in (
            "input", "output", "ok", "skipped", "error", "error_type", "exit_code", "frames",
            "vertices", "bytes", "bpvf", "seconds", "worker", "cluster_workers",
            "cluster_tasks", "sent", "note")}
        return d


def _failed(job_input: str, output: str | None, exc: BaseException) -> ClipResult:
    f = _failure(exc)
    return ClipResult(job_input, output, False, error=f["error"], error_type=f["error_type"],
                      exit_code=f["exit_code"], detail=f)


class _StderrBar:
    """Dask's own console progress bar, drawn on stderr (stdout carries ``--json``) in a
    thread of its own while the clips' results are written."""

    def __init__(self, futures):
        from distributed.diagnostics.progressbar import TextProgressBar  # defers dask

        class Bar(TextProgressBar):
            def _draw_bar(self, remaining, all, **kwargs):
                frac = (1 - remaining / all) if all else 1.0
                msg = (f"\r[{'#' * int(self.width * frac):<{self.width}}] | "
                       f"{int(100 * frac)}% of {all} clips | {self.elapsed:.1f} s")
                with contextlib.suppress(ValueError, OSError):
                    sys.stderr.write(msg)
                    sys.stderr.flush()

            def _draw_stop(self, **kwargs):
                with contextlib.suppress(ValueError, OSError):
                    sys.stderr.write("\33[2K\r")
                    sys.stderr.flush()

        self.bar = Bar(futures, start=False, complete=True)
        self.thread = threading.Thread(target=self._run, name="spectramesh-dask-progress",
                                       daemon=True)
        self.thread.start()

    def _run(self):
        with contextlib.suppress(Exception):  # the bar must never break the run
            self.bar._loop_runner.run_sync(self.bar.listen)

    def clear(self) -> None:
        """Clear the bar's line (before a report line)."""
        with contextlib.suppress(ValueError, OSError):
            sys.stderr.write("\33[2K\r")

    def close(self, timeout: float = 2.0) -> None:
        self.thread.join(timeout)
        self.clear()


def run_clips(client, kind: str, jobs: Sequence[tuple[str, str]], *, params: dict | None = None,
              read_options: dict | None = None, quality: bool = False, frames=None,
              force: bool = False, resume: bool = False, split: bool | None = None,
              send: bool | None = None, progress: bool = False,
              on_result: Callable[[ClipResult], None] | None = None,
              limits: dict | None = None) -> list[ClipResult]:
    """Encode or decode ``jobs`` (``(input, output)`` pairs) as tasks of ``client``.

    ``limits`` (decode): the decoder limits, as the keywords ``limits``, ``max_vertices``,
    ``max_memory`` of :func:`spectramesh.decode`.

    Outputs are written as soon as each clip is done (atomically; nothing is overwritten
    without ``force``); results are returned, and given to ``on_result`` as soon as every
    clip before them is done, in the order of ``jobs``. See :func:`encode_many` for the
    parameters.
    """
    from distributed import as_completed  # defers dask

    if kind not in ("encode", "decode"):
        raise UsageError(f"run_clips: kind is 'encode' or 'decode', not {kind!r}")
    params = dict(params or {})
    read_options = dict(read_options or {})
    if kind == "encode":
        EncodeParams(**params).check()
    results: list[ClipResult | None] = [None] * len(jobs)
    notes: dict[int, str] = {}
    pending: list[int] = []
    for i, (inp, out) in enumerate(jobs):
        if Path(out).exists():
            if resume:
                why = finished(out, verify_stream if kind == "encode" else
                               lambda o, s=inp: verify_animation(o, s))
                if why is None:
                    results[i] = ClipResult(inp, out, True, skipped=True)
                    continue
                notes[i] = f"{out} did not verify ({why}): coded again"
            elif not force:
                results[i] = _failed(inp, out, OutputExistsError(
                    f"{out} exists; use --force (-f) to overwrite it, or --resume"))
                continue
        try:  # a read-only or missing output folder now, not after the clip's work
            check_output(out, force=True, directory=Path(out).is_dir())
        except Exception as exc:  # noqa: BLE001 - this clip's failure, reported
            results[i] = _failed(inp, out, exc)
            continue
        pending.append(i)

    # Which inputs (and the mesh of a point cache) the workers see as this process does.
    mesh = read_options.pop("mesh", None)
    paths = [jobs[i][0] for i in pending] + ([str(mesh)] if mesh else [])
    here = _fingerprints(paths)
    theirs = client.run(_fingerprints, [os.path.abspath(p) for p in paths]) \
        if paths and send is None else {}
    send = {p: here[k] is not None and (send is True or any(fp[k] != here[k]
                                                             for fp in theirs.values()))
            for k, p in enumerate(paths)}
    stamps = dict(zip(paths, here, strict=True))
    payloads: dict[str, object] = {}

    def source(path: str) -> tuple[Source, object]:
        if not send[path]:
            # absolute: a worker's working folder is not this process's
            return Source(os.path.abspath(path), stamps[path], path), None
        if path not in payloads:
            payloads[path] = client.scatter(_input_payload(path, read_options), hash=False)
        return Source(path, None, path), payloads[path]

    mesh_src, mesh_data = source(str(mesh)) if mesh else (None, None)
    probes = _probes(client, {str(Path(jobs[i][1]).parent) for i in pending}) \
        if kind == "decode" else {}
    spare = len(pending) < sum(client.nthreads().values())
    token = uuid.uuid4().hex[:8]

    def submit(i: int):
        inp, out = jobs[i]
        src, data = source(inp)
        key = f"spectramesh-{kind}-{token}-{i}" + ("-sent" if data is not None else "")
        if kind == "encode":
            return client.submit(_encode_clip, src, data, mesh_src, mesh_data, params,
                                 read_options, quality, split, spare, key=key, pure=False)
        return client.submit(_decode_clip, src, data, out, probes.get(str(Path(out).parent)),
                             force or resume, frames, split, spare, limits, key=key,
                             pure=False)

    futures = {submit(i): i for i in pending}
    bar = _StderrBar(list(futures)) if progress and futures else None
    emitted = 0

    def emit_ready():
        nonlocal emitted
        while emitted < len(results) and results[emitted] is not None:
            if on_result is not None:
                if bar:
                    bar.clear()
                on_result(results[emitted])
            emitted += 1

    try:
        emit_ready()
        done = as_completed(list(futures))
        for fut in done:
            i = futures.pop(fut)
            inp, out = jobs[i]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker died, the task was lost
                results[i] = _failed(inp, out, exc)
                emit_ready()
                continue
            if res.get("not_shared") and not send[inp]:
                send[inp] = True  # a worker that joined later sees another file there
                new = submit(i)
                futures[new] = i
                done.add(new)
                continue
            payloads.pop(inp, None)  # the cluster's copy of the input is no longer needed
            results[i] = _finish(kind, inp, out, res, force or resume, send[inp])
            if i in notes:
                results[i].note = notes[i]
            emit_ready()
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        if bar:
            bar.close()
        for probe in probes.values():
            if probe is not None:
                with contextlib.suppress(OSError):
                    os.unlink(probe)
    emit_ready()
    return results  # type: ignore[return-value]


def _input_payload(path: str, read_options: dict):
    """What is sent for an input workers cannot read: a file's bytes, or the animation of
    a folder or a glob (read here with the same options)."""
    if Path(path).is_file():
        return Path(path).read_bytes()
    return io.read(path, **read_options)


def _probes(client, folders: set[str]) -> dict[str, str | None]:
    """Return ``{folder: probe}``: a file made in each output folder, when every worker
    sees it (so that they write their outputs there themselves), else None. The probes
    stay until the run ends: a worker that joins later checks the same way."""
    made: dict[str, str] = {}
    for f in sorted(folders):
        try:
            fd, name = tempfile.mkstemp(prefix=".spectramesh-probe-", dir=f)
            os.close(fd)
            made[f] = name
        except OSError:
            continue
    seen = client.run(_exist, list(made.values())) if made else {}
    out: dict[str, str | None] = {f: None for f in folders}
    for k, (f, name) in enumerate(made.items()):
        if seen and all(v[k] for v in seen.values()):
            out[f] = name
        else:
            os.unlink(name)
    return out


def _exist(paths: list[str]) -> list[bool]:
    return [os.path.exists(p) for p in paths]


def _finish(kind: str, inp: str, out: str, res: dict, force: bool, sent: bool) -> ClipResult:
    """Write a finished clip's output (when it came back as bytes) and say how it went."""
    if not res.get("ok"):
        return ClipResult(inp, out, False, error=res["error"], error_type=res["error_type"],
                          exit_code=res["exit_code"], sent=sent, detail=res)
    try:
        if res.get("data") is not None:
            write_bytes(out, res["data"], force=force)  # unnamed until complete
    except Exception as exc:  # noqa: BLE001 - this clip's output, reported
        return _failed(inp, out, exc)
    frames = res.get("stream_frames", res["frames"])
    n_bytes = len(res["data"]) if kind == "encode" else res["bytes"]
    detail = {k: v for k, v in res.items() if k != "data"}
    return ClipResult(inp, out, True, frames=res["frames"], vertices=res["vertices"],
                      bytes=n_bytes, bpvf=metrics.bpvf(n_bytes, frames, res["vertices"]),
                      seconds=res["times"]["total_s"], worker=res["worker"],
                      cluster_workers=res["cluster_workers"],
                      cluster_tasks=res["cluster_tasks"], sent=sent, detail=detail)


def _stream_name(path: str) -> str:
    return io.animation_stem(str(path)) + ".smsh"


def encode_many(paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike, *, client,
                force: bool = False, resume: bool = False, read_options: dict | None = None,
                quality: bool = False, split: bool | None = None, send: bool | None = None,
                progress: bool = False, **params) -> list[ClipResult]:
    """Encode many animations on a Dask cluster into ``out_dir/NAME.smsh``.

    Parameters
    ----------
    paths : sequence of path-like
        Animation files, OBJ folders, globs or archives (see :func:`spectramesh.io.read`).
    out_dir : path-like
        Where the streams go (created if missing); written by this process.
    client : distributed.Client
        The cluster (see :func:`connect`).
    force : bool
        Overwrite existing outputs (else each is a failed clip).
    resume : bool
        Skip outputs that exist and pass :func:`verify_stream`; encode the others again.
    read_options : dict, optional
        Keywords for :func:`spectramesh.io.read` (``fps``, ``mesh``, ...).
    quality : bool
        Also decode each stream on its worker and measure KG, LR, STED.
    split : bool, optional
        Whether a clip's clusters become tasks of their own (None: for a clip of at
        least :data:`LONG_CLIP` vertex-frames, or when clips are fewer than threads).
    send : bool, optional
        True: send every input's bytes to the workers. None: only the inputs the workers
        do not see at the same path, with the same size and time, as this process does.
    progress : bool
        Draw Dask's progress bar on stderr.
    **params
        Encoder settings, as for :func:`spectramesh.encode`; bytes are the same as its.

    Returns
    -------
    list of ClipResult
        In the order of ``paths``; failed clips have ``ok`` False and their error.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(p), str(out / _stream_name(str(p)))) for p in paths]
    _check_names(jobs)
    return run_clips(client, "encode", jobs, params=params, read_options=read_options,
                     quality=quality, force=force, resume=resume, split=split, send=send,
                     progress=progress)


def decode_many(paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike, *, client,
                fmt: str = "npz", frames=None, force: bool = False, resume: bool = False,
                split: bool | None = None, send: bool | None = None,
                progress: bool = False, limits: dict | None = None) -> list[ClipResult]:
    """Decode many ``.smsh`` streams on a Dask cluster into ``out_dir/NAME.<fmt>``.

    Workers write the outputs themselves when they see ``out_dir`` (a shared file
    system), else the files come back here. ``frames`` selects frames as
    :func:`spectramesh.decode` does; the other parameters are those of
    :func:`encode_many` (``resume`` checks an output's CRCs and counts,
    :func:`verify_animation`; ``limits`` as in :func:`run_clips`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for p in paths:
        name = Path(p).name
        stem = name[:-5] if name.lower().endswith(".smsh") else Path(p).stem
        jobs.append((str(p), str(out / f"{stem}.{fmt}")))
    _check_names(jobs)
    return run_clips(client, "decode", jobs, frames=frames, force=force,
                     resume=resume, split=split, send=send, progress=progress, limits=limits)


def _check_names(jobs) -> None:
    seen: dict[str, str] = {}
    for inp, out in jobs:
        if out in seen:
            raise UsageError(f"{seen[out]} and {inp} would both be written to {out}")
        seen[out] = inp


# --------------------------------------------------------------------------- report


def summary_table(results: Sequence[ClipResult]) -> list[str]:
    """The lines of the end-of-run table: per clip its frames, vertices, bytes, bpvf,
    seconds and worker (and ``+N`` workers that ran its clusters), then the totals."""
    rows = [("clip", "frames", "vertices", "bytes", "bpvf", "seconds", "worker")]
    for r in results:
        name = Path(r.input).name or r.input
        if not r.ok:
            rows.append((name, "", "", "", "", "", f"FAILED ({r.error_type})"))
            continue
        if r.skipped:
            rows.append((name, "", "", "", "", "", "skipped (finished)"))
            continue
        extra = [w for w in r.cluster_workers if w != r.worker]
        worker = _short(r.worker) + (f" +{len(extra)}" if extra else "")
        rows.append((name, str(r.frames), str(r.vertices), str(r.bytes), f"{r.bpvf:.3f}",
                     f"{r.seconds:.2f}", worker))
    done = [r for r in results if r.ok and not r.skipped]
    failed = sum(not r.ok for r in results)
    skipped = sum(r.skipped for r in results)
    total = (f"{len(done)} coded, {skipped} skipped, {failed} failed", "",
             "", str(sum(r.bytes for r in done)), "",
             f"{sum(r.seconds for r in done):.2f}", "")
    widths = [max(len(row[c]) for row in rows + [total]) for c in range(7)]
    right = {1, 2, 3, 4, 5}

    def fmt(row):
        return "  ".join(v.rjust(w) if c in right else v.ljust(w)
                         for c, (v, w) in enumerate(zip(row, widths, strict=True))).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return [fmt(rows[0]), rule, *map(fmt, rows[1:]), rule, fmt(total)]


def _short(address: str | None) -> str:
    return (address or "?").split("://", 1)[-1]


__all__ = ["LONG_CLIP", "ClipResult", "DaskRunner", "Source", "connect", "decode_many",
           "encode_many", "fingerprint", "on_dask", "parse_scheduler", "pin_blas",
           "run_clips", "summary_table", "verify_animation", "verify_stream"]
