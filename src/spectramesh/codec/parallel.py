"""Run independent per-cluster tasks serially or on several processes, with identical results.

Clusters share nothing once the key-frames are decoded, so encoder and decoder hand them
to worker processes. Every task runs with BLAS pinned to one thread, in the serial path
too: a matrix product's rounding depends on how BLAS splits it over threads, and the
encoder's bytes must not depend on how many workers made them.

The tasks go to another engine (Dask: :mod:`spectramesh.distributed`) inside a
:func:`task_runner` block: encoder and decoder call :func:`run_tasks` the same way either
way, so their tasks, and so the bytes, are the same.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextvars import ContextVar

from threadpoolctl import threadpool_limits


def default_workers(n_tasks: int) -> int:
    """Return the worker count to use for ``n_tasks`` tasks: the usable cores, at most."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, n_tasks))


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C goes to the parent, which stops the workers itself
    (otherwise each worker prints its own KeyboardInterrupt traceback)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pinned(fn: Callable, args: tuple):
    with threadpool_limits(limits=1):
        return fn(*args)


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Hold SIGINT back during the block (POSIX): Python swallows a KeyboardInterrupt
    raised while ``os.fork``'s handlers run ("Exception ignored"), so a Ctrl-C that lands
    as the workers are forked would be lost; held, it arrives just after."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def progress_bar(progress, desc: str, total: int):
    """Return the progress bar that a ``progress=`` argument asks for, or None.

    Parameters
    ----------
    progress : bool or callable
        False: no bar. True: a tqdm bar on stderr, cleared when done. A callable
        ``(desc, total) -> bar`` makes the bar itself (the command line draws its own
        status line this way); the bar needs ``update()`` and ``close()``.
    desc : str
        What is being counted (``"encode"``, ``"decode"``).
    total : int
        How many tasks (clusters).
    """
    if not progress:
        return None
    if callable(progress):
        return progress(desc, total)
    from tqdm import tqdm

    return tqdm(desc=desc, total=total, leave=False, unit="cluster")


#: The runner of :func:`task_runner` in force in this thread (None: local processes).
_RUNNER: ContextVar[Callable | None] = ContextVar("spectramesh_task_runner", default=None)


@contextlib.contextmanager
def task_runner(runner: Callable | None) -> Iterator[None]:
    """Send the :func:`run_tasks` calls made in this block (in this thread) to ``runner``.

    Parameters
    ----------
    runner : callable or None
        ``runner(fn, tasks, progress) -> [fn(*t) for t in tasks]`` (in order), e.g.
        :class:`spectramesh.distributed.DaskRunner`; it must pin BLAS to one thread in
        each task as :func:`run_tasks` does. None: the local processes again.
    """
    token = _RUNNER.set(runner)
    try:
        yield
    finally:
        _RUNNER.reset(token)


def run_tasks(fn: Callable, tasks: Sequence[tuple], workers: int | None = None,
              progress=None) -> list:
    """Return ``[fn(*t) for t in tasks]``, computed by ``workers`` processes, or by the
    runner of an enclosing :func:`task_runner` block.

    Parameters
    ----------
    fn : callable
        A module-level function (picklable).
    tasks : sequence of tuples
        Arguments of each call.
    workers : int, optional
        Processes to use; default :func:`default_workers`; 1 runs in this process.
    progress : callable, optional
        Called once per finished task (e.g. a progress bar's ``update``).
    """
    runner = _RUNNER.get()
    if runner is not None:
        return runner(fn, list(tasks), progress)
    n = len(tasks)
    workers = default_workers(n) if workers is None else max(1, int(workers))
    if workers == 1 or n <= 1:
        out = []
        for t in tasks:
            out.append(_pinned(fn, t))
            if progress:
                progress()
        return out
    # fork is fastest where it is safe (Linux); elsewhere spawn re-imports the package.
    method = "fork" if "fork" in mp.get_all_start_methods() and os.name == "posix" else "spawn"
    pool = ProcessPoolExecutor(max_workers=min(workers, n), mp_context=mp.get_context(method),
                               initializer=_ignore_sigint)
    try:
        with _sigint_held():  # the workers are forked here, at the first submit
            futures = [pool.submit(_pinned, fn, t) for t in tasks]
        out = []
        for f in futures:
            out.append(f.result())
            if progress:
                progress()
    except BaseException:
        # An error or Ctrl-C: stop the other workers now rather than finish their tasks.
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return out
