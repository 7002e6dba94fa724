"""Run independent per-cluster tasks serially or on several processes, with identical results.

Clusters share nothing once the key-frames are decoded, so encoder and decoder hand them
to worker processes. Every task runs with BLAS pinned to one thread, in the serial path
too: a matrix product's rounding depends on how BLAS splits it over threads, and the
encoder's bytes must not depend on how many workers made them.

The tasks go to another engine (Dask: :mod:`spectramesh.distributed`) inside a
:func:`task_runner` block: encoder and decoder call :func:`run_tasks` the same way either
way, so their tasks, and so the bytes, are the same.

Worker processes never outlive the process that started them, however it ends (an
exception, Ctrl-C, SIGTERM, or ``kill -9`` and the OOM killer, which run no clean-up):
see :func:`die_with_parent`, which the benchmark's and the fuzzer's worker processes use
too.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from contextvars import ContextVar
from multiprocessing.connection import wait as mp_wait

from threadpoolctl import threadpool_limits

#: Environment variable naming the parent's pid for worker processes started with
#: :mod:`subprocess` (see :func:`child_env`), so that a worker started after its parent
#: already died notices it.
PARENT_PID_ENV = "SPECTRAMESH_PARENT_PID"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_POLL_SECONDS = 0.5


def default_workers(n_tasks: int) -> int:
    """Return the worker count to use for ``n_tasks`` tasks: the usable cores, at most."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, n_tasks))


def child_env(env: dict | None = None) -> dict:
    """Return ``env`` (default: this process's environment) with :data:`PARENT_PID_ENV`
    set to this process, for a worker that calls :func:`die_with_parent`."""
    out = dict(os.environ if env is None else env)
    out[PARENT_PID_ENV] = str(os.getpid())
    return out


def _end_self() -> None:
    if hasattr(signal, "SIGKILL"):
        os.kill(os.getpid(), signal.SIGKILL)
    os._exit(1)


def _set_pdeathsig() -> bool:
    """Linux: have the kernel send SIGKILL when the parent ends; False where unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(wait: Callable[[], None]) -> None:
    def run():
        wait()
        _end_self()

    threading.Thread(target=run, name="spectramesh-parent-watch", daemon=True).start()


def _parent_waiter(parent_pid: int | None) -> Callable[[], None] | None:
    """A blocking call that returns when the parent has ended, or None."""
    parent = mp.parent_process()
    if parent is not None and getattr(parent, "sentinel", None) is not None:
        sentinel = parent.sentinel
        return lambda: mp_wait([sentinel])
    if parent_pid is None:
        return None
    if os.name == "nt":  # pragma: no cover - Windows: wait on a process handle
        k32 = ctypes.windll.kernel32
        handle = k32.OpenProcess(0x00100000, False, int(parent_pid))  # SYNCHRONIZE
        if not handle:
            return lambda: None  # already gone
        return lambda: k32.WaitForSingleObject(handle, 0xFFFFFFFF)

    def poll():  # POSIX: an orphan is re-parented (to init or a sub-reaper)
        while os.getppid() == parent_pid:
            time.sleep(_POLL_SECONDS)

    return poll


def die_with_parent(parent_pid: int | None = None, *, use_prctl: bool = True) -> str:
    """Make this process end when its parent ends, however the parent ends.

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``,
    through ctypes): immediate, and it works while this process is busy in C code.
    Elsewhere (or when ``use_prctl`` is false) a daemon thread waits on the parent's
    multiprocessing sentinel, or polls the parent pid, and kills this process.

    Parameters
    ----------
    parent_pid : int, optional
        The pid the parent had when it started this process (default:
        :data:`PARENT_PID_ENV` when set); a process whose parent already ended before
        this call ends at once.
    use_prctl : bool
        Use the Linux parent-death signal where available (tests turn it off to exercise
        the portable watch).

    Returns
    -------
    str
        The mechanism: ``"prctl"``, ``"watch"``, or ``"none"`` (nothing to watch).

    Notes
    -----
    Linux sends the signal when the *thread* that started this process ends; the pools
    here are started and shut down within one call, so that thread outlives them.
    """
    if parent_pid is None and os.environ.get(PARENT_PID_ENV, "").isdigit():
        parent_pid = int(os.environ[PARENT_PID_ENV])
    how = "none"
    if use_prctl and _set_pdeathsig():
        how = "prctl"
    else:
        waiter = _parent_waiter(parent_pid)
        if waiter is not None:
            _watch(waiter)
            how = "watch"
    if parent_pid is not None and os.name != "nt" and os.getppid() != parent_pid:
        _end_self()  # the parent ended before the signal was armed
    return how


def worker_init(parent_pid: int) -> None:
    """Worker initializer: end with the parent; and Ctrl-C goes to the parent, which
    stops the workers itself (otherwise each worker prints its own KeyboardInterrupt
    traceback)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # terminate() must end a worker, not raise the command line's SIGTERM exception in
    # its task (which the pool would catch and send back)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent_pid)


def _pinned(fn: Callable, args: tuple):
    with threadpool_limits(limits=1):
        return fn(*args)


_HELD_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM") if hasattr(signal, n))


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold Ctrl-C (and SIGTERM, which the command line unwinds the same way) back during
    the block and deliver it just after.

    Python swallows an exception raised while ``os.fork``'s handlers run ("Exception
    ignored"), so a Ctrl-C that lands as the workers are forked would be lost and the
    encode would go on. Blocking the signal is not enough: the kernel then hands it to
    another thread (BLAS's), and Python still runs the handler in the main thread at the
    next bytecode, inside the fork. So the signals only set a flag during the block and
    are raised again after it, to the handlers they had. (Off the main thread, signals
    are not ours to hold; a handler installed from C reads as None and is left alone.)
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {}
    for sig in _HELD_SIGNALS:
        old = signal.getsignal(sig)
        if old is None or old == signal.SIG_IGN:
            continue
        previous[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        for sig in dict.fromkeys(caught):  # now as they would have been
            signal.raise_signal(sig)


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
    from tqdm import tqdm  # defers tqdm (150 ms at import; only a bar needs it)

    return tqdm(desc=desc, total=total, leave=False, unit="cluster")


#: The runner of :func:`task_runner` in force in this thread (None: local processes).
_RUNNER: ContextVar[Callable | None] = ContextVar("spectramesh_task_runner", default=None)


def current_runner() -> Callable | None:
    """Return the task runner :func:`task_runner` put in charge here, or None (processes)."""
    return _RUNNER.get()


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


def _process_pool(workers: int, method: str) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes started by ``method`` that end with this process
    and leave Ctrl-C to it (:func:`worker_init`)."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method),
                               initializer=worker_init, initargs=(os.getpid(),))


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop ``pool``'s processes now (an error or Ctrl-C), not after their tasks."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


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
    pool = _process_pool(min(workers, n), method)
    try:
        with signals_held():  # the workers are forked here, at the first submit
            futures = [pool.submit(_pinned, fn, t) for t in tasks]
        out = []
        for f in futures:
            out.append(f.result())
            if progress:
                progress()
    except BaseException:
        # An error or Ctrl-C: stop the other workers now rather than finish their tasks.
        _stop(pool)
        raise
    pool.shutdown()
    return out


class Background:
    """One call started by :func:`run_in_background`: in another process, or (where no
    process is started) deferred to :meth:`result`, in this one."""

    def __init__(self, fn: Callable, args: tuple, pool: ProcessPoolExecutor | None = None,
                 future: Future | None = None):
        self._fn, self._args, self._pool, self._future = fn, args, pool, future

    def result(self):
        """Return the call's result (waiting for its process, or running it here); an
        error or Ctrl-C while waiting stops the process first."""
        if self._pool is None:
            return self._fn(*self._args)
        try:
            out = self._future.result()
        except BaseException:
            self.abort()
            raise
        self._pool.shutdown()
        return out

    def abort(self) -> None:
        """Stop the call's process now (an error or Ctrl-C elsewhere), not after its job;
        nothing to do when it runs in this process or has finished."""
        if self._pool is not None:
            _stop(self._pool)


def run_in_background(fn: Callable, *args, workers: int | None = None) -> Background:
    """Start ``fn(*args)`` in one other process while this one goes on; return the
    :class:`Background` whose :meth:`~Background.result` gives its value.

    The process is forked, and like :func:`run_tasks`' workers it ends with this process
    and leaves Ctrl-C to it. The call runs here instead, when :meth:`~Background.result`
    is called, where ``workers`` is 1, a :func:`task_runner` is in charge (Dask), this
    machine has one usable core, or fork is not safe (not POSIX).
    """
    if workers == 1 or current_runner() is not None or default_workers(2) < 2 \
            or "fork" not in mp.get_all_start_methods() or os.name != "posix":
        return Background(fn, args)
    pool = _process_pool(1, "fork")
    try:
        with signals_held():
            return Background(fn, args, pool, pool.submit(fn, *args))
    except BaseException:
        _stop(pool)
        raise
