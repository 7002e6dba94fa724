"""What every ``spectramesh`` command shares: global options, messages, progress, output
names, ``-`` for stdin/stdout and the loop over several inputs.

- :class:`Parser` adds the global options (``-q``, ``-v``, ``--debug``) to every parser it
  makes, the sub-commands' included, so they work before or after the command name; a
  new command registered with ``sub.add_parser(...)`` gets them without doing anything.
- :func:`run_each` runs a command's function once per input and does the rest: the
  summary line (or nothing with ``-q``), detail lines (``-v``), one JSON record per
  input (``--json``), a failed input reported without stopping the others, the exit code.
- :class:`Progress` is the transient status line of the input being processed, off with
  ``-q`` or when stderr is not a terminal.
- :func:`output_plan` names the outputs as zstd does (``walk.npz`` -> ``walk.smsh``,
  ``-o DIR/``, ``-`` for stdout); :func:`read_input_bytes` / :func:`write_output_bytes`
  handle ``-``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from .. import io
from ..errors import EnvironmentFault, InputError, OutputExistsError, SpectrameshError, UsageError
from ..io import FILE_SUFFIXES, input_size
from ..runtime.files import check_output

#: ``-`` names stdin (as an input) or stdout (as ``-o``).
STDIO = "-"

#: Values of the global options when they are not given.
GLOBAL_DEFAULTS = {"quiet": False, "verbose": False, "debug": False, "progress": False}

#: Animation formats that can travel through a pipe (``-`` with ``--format``): one
#: self-contained file each (point caches need a companion mesh, OBJ sequences a folder).
PIPE_FORMATS = tuple(s.name for s in FILE_SUFFIXES if s.listed and s.self_contained)


# --------------------------------------------------------------------------- options


def add_global_options(parser: argparse.ArgumentParser) -> None:
    """Add ``-q``, ``-v`` and ``--debug`` to ``parser`` (the one definition of them).

    Their default is ``SUPPRESS`` so that a sub-command's parser does not overwrite what
    the main parser read before the command name; :meth:`Parser.parse_args` fills in
    :data:`GLOBAL_DEFAULTS` afterwards.
    """
    g = parser.add_argument_group("global options (before or after the command)")
    g.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                   help="errors only: no progress bar, no summary line")
    g.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                   help="also print the parameters used and the time of each step "
                   "(encode, decode)")
    g.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the traceback of an error")
    g.add_argument("--progress", action="store_true", default=argparse.SUPPRESS,
                   help="draw the progress bars even when stderr is not a terminal (for "
                   "programs that read them, e.g. the Blender add-on)")


class Parser(argparse.ArgumentParser):
    """argparse with the global options on every (sub-)parser, raising
    :class:`UsageError` instead of exiting, so that usage errors look like any other."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        add_global_options(self)

    def error(self, message):  # noqa: D401 - argparse API
        where = self.prog.removeprefix("spectramesh").strip()
        raise UsageError(f"{where}: {message}" if where else message)

    def parse_args(self, args=None, namespace=None):
        # Only the top-level parser's parse_args runs (sub-parsers get parse_known_args),
        # so the defaults are filled once, after every parser has had its say.
        ns = super().parse_args(args, namespace)
        for key, value in GLOBAL_DEFAULTS.items():
            if not hasattr(ns, key):
                setattr(ns, key, value)
        return ns


class _PrettyJSON(argparse.Action):
    """``--pretty``: ``--json``, indented for people."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=False, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        namespace.pretty = True
        namespace.json = True


def add_json_option(parser: argparse.ArgumentParser,
                    what: str = "one JSON object per input, one per line") -> None:
    """Add ``--json`` (JSON Lines on stdout: one compact object per input, the convention
    of every command) and ``--pretty`` (the same objects indented, for people)."""
    parser.add_argument("--json", action="store_true", help=f"print {what} on stdout")
    parser.add_argument("--pretty", action=_PrettyJSON,
                        help="the --json objects indented, for people (implies --json)")


def add_read_options(p: argparse.ArgumentParser, title: str | None = None) -> None:
    """Add the options that :func:`read_options` hands to :func:`spectramesh.io.read`."""
    g = p.add_argument_group(title) if title else p
    g.add_argument("--animation", metavar="NAME", help="glTF clip by name (default: the first)")
    g.add_argument("--fps", type=float,
                   help="frame rate: glTF sampling rate (default 30); OBJ/PC2/MDD/USD override")
    g.add_argument("--weld", action="store_true",
                   help="glTF: merge seam duplicates sharing rest position and skin")
    g.add_argument("--mesh", metavar="FILE", help="PC2/MDD: the mesh that gives the faces")
    g.add_argument("--prim", metavar="PATH", help="USD: the mesh prim to read")
    g.add_argument("--node", metavar="NAME",
                   help="glTF: the mesh node (index, node or mesh name, or 'all')")


def read_options(args) -> dict:
    """Return the reader options given on the command line, as ``io.read`` keywords."""
    opts = {}
    for key in ("animation", "fps", "weld", "mesh", "prim", "node"):
        v = getattr(args, key, None)
        if v not in (None, False):
            opts[key] = v
    return opts


# --------------------------------------------------------------------------- messages


def say(args, line: str) -> None:
    """Print a summary line on stderr, unless ``-q``."""
    if not getattr(args, "quiet", False):
        print(line, file=sys.stderr, flush=True)


def progress_enabled(args) -> bool:
    """Whether to draw progress bars: not with ``-q``, and only when stderr is a terminal
    or ``--progress`` asks for them (as zstd's ``--progress``)."""
    if getattr(args, "quiet", False):
        return False
    if getattr(args, "progress", False):
        return True
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def broken_install(exc: ImportError) -> str:
    """The message of an import that failed while a command ran: a broken or mixed
    installation (the environment's fault, not the input's nor a bug), with what to try."""
    name = getattr(exc, "name", None)
    what = f"cannot import {name}" if name else "an import failed"
    hint = ("reinstall spectramesh's dependencies in this environment "
            f"({sys.executable} -m pip install --force-reinstall spectramesh)")
    for var in ("PYTHONPATH", "PYTHONHOME"):
        if os.environ.get(var):
            hint = (f"{var} is set ({os.environ[var]}): it can make this Python import "
                    f"another installation's packages; unset it, or {hint}")
            break
    return f"broken installation: {what} ({type(exc).__name__}: {exc}); {hint}"


def error_line(exc: BaseException, where: str | None = None) -> tuple[int, str]:
    """Return the exit code of ``exc`` and the one line that reports it, its message
    preceded by ``where`` (the input) when given."""
    at = f"{where}: " if where else ""
    if isinstance(exc, OSError) and not isinstance(exc, SpectrameshError) \
            and exc.errno is not None:
        # The system refused something no reader or writer wrapped: not a bug.
        exc = EnvironmentFault(exc.filename or "(file unknown)", exc, "access")
    if isinstance(exc, SpectrameshError):
        return exc.exit_code, f"spectramesh: error: {at}{exc}"
    if isinstance(exc, ImportError):
        return EnvironmentFault.exit_code, f"spectramesh: error: {at}{broken_install(exc)}"
    return 1, (f"spectramesh: internal error: {at}{type(exc).__name__}: {exc} "
               "(run with --debug for the traceback)")


def json_default(o):
    """``json.dumps`` hook for numpy scalars and arrays (their ``tolist``: Python numbers
    and lists; numpy itself is not imported for that), and paths."""
    if type(o).__module__ == "numpy" and hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def emit_record(record: dict, pretty: bool = False) -> None:
    """Print one JSON object on one line of stdout (JSON Lines: one record per input), or
    indented over several lines with ``pretty``."""
    print(json.dumps(record, default=json_default, indent=2 if pretty else None), flush=True)


def display_name(path: str, *, output: bool = False) -> str:
    """The name to show for an input or output: ``-`` reads as stdin / stdout."""
    if path == STDIO:
        return "stdout" if output else "stdin"
    return str(path)


# --------------------------------------------------------------------------- progress


class Progress:
    """The transient status line of one input on stderr: ``walk.npz: encode 2/5``.

    Each :meth:`step` shows its name while it runs; a library call inside it given
    ``progress=progress.bar`` turns the line into a bar over what it counts (clusters).
    Disabled (``-q``, stderr not a terminal), nothing is drawn and :attr:`bar` is False,
    which the library reads as "no bar".

    Parameters
    ----------
    label : str
        The input's name.
    enabled : bool
    """

    def __init__(self, label: str, enabled: bool):
        self.label = label
        self.enabled = enabled
        self._step = ""
        self._tqdm = None

    @property
    def bar(self):
        """The ``progress=`` argument for :func:`spectramesh.encode` / ``decode``."""
        return self._counter if self.enabled else False

    @contextlib.contextmanager
    def step(self, name: str) -> Iterator[None]:
        """Show ``name`` as the current step for the duration of the block."""
        self._step = name
        self._open(None, None)
        try:
            yield
        finally:
            self.close()

    def _counter(self, desc: str, total: int, unit: str = "cluster"):
        self._open(total, unit)
        return _StepBar(self, self._tqdm)

    def _open(self, total: int | None, unit: str | None) -> None:
        self.close()
        if not self.enabled:
            return
        from tqdm import tqdm  # defers tqdm (0.1 s) to the first status line: start-up

        # No tqdm monitor thread: encode and decode fork worker processes, and a fork
        # should not copy a thread that may hold a lock.
        tqdm.monitor_interval = 0
        desc = f"{self.label}: {self._step}" if self._step else self.label
        fmt = None if total else "{desc} [{elapsed}]"
        self._tqdm = tqdm(desc=desc, total=total, unit=unit or "it", leave=False,
                          file=sys.stderr, dynamic_ncols=True, bar_format=fmt)

    def close(self) -> None:
        """Clear the line."""
        if self._tqdm is not None:
            self._tqdm.close()
            self._tqdm = None


class _StepBar:
    """The bar a library call counts on; when the call closes it, the step it belongs to
    goes on showing (the work after the clusters: metrics, assembling the stream)."""

    def __init__(self, owner: Progress, bar):
        self._owner = owner
        self._bar = bar

    def update(self, n: int = 1) -> None:
        self._bar.update(n)

    def close(self) -> None:
        if self._owner._tqdm is self._bar:
            self._owner._open(None, None)


def progress_for(args, path: str) -> Progress:
    """The status line of the input ``path`` (by its file name: the line is narrow)."""
    label = "stdin" if path == STDIO else Path(path).name or str(path)
    return Progress(label, progress_enabled(args))


@contextlib.contextmanager
def timed(times: dict, key: str) -> Iterator[None]:
    """Store the seconds the block took in ``times[key]``."""
    t0 = time.perf_counter()
    try:
        yield
    finally:
        times[key] = time.perf_counter() - t0


# --------------------------------------------------------------------------- names


@dataclass
class Job:
    """One input of a command and where its output goes.

    Attributes
    ----------
    input : str
        A path, or ``-`` for stdin.
    output : str or None
        A path, ``-`` for stdout, or None when naming it failed (see ``error``).
    error : SpectrameshError or None
        Why this input's output could not be named; raised when its turn comes.
    """

    input: str
    output: str | None
    error: SpectrameshError | None = None


def output_plan(inputs: Sequence[str], output: str | None,
                default_name: Callable[[str], str]) -> list[Job]:
    """Return the output of every input, named the way zstd names them.

    - No ``-o``: each output beside its input, named by ``default_name(input)``
      (stdin's output is stdout).
    - ``-o -``: stdout (one input only).
    - Several inputs, ``-o DIR/`` or an existing folder: ``DIR/default_name(input)``; the
      folder is created if missing. (So an existing folder is never replaced by an
      output: an OBJ-sequence output takes a new name.)
    - Otherwise ``-o`` is the output's path.

    Parameters
    ----------
    inputs : sequence of str
    output : str or None
        The ``-o`` argument.
    default_name : callable
        File name of an input's output; raises :class:`UsageError` when it has none.

    Raises
    ------
    UsageError
        For a combination no input can be run with (``-`` among several inputs, ``-o -``
        with several, ``-o FILE`` with several, two inputs with the same output).
    """
    if not inputs:
        raise UsageError("no input given")
    several = len(inputs) > 1
    if several and STDIO in inputs:
        raise UsageError("'-' (stdin) must be the only input")
    if several and output == STDIO:
        raise UsageError("-o - (stdout) takes a single input")
    folder = None
    if output is not None and output != STDIO:
        ends_with_sep = output.endswith(("/", os.sep))
        if several or ends_with_sep or Path(output).is_dir():
            folder = Path(output)
            if folder.exists() and not folder.is_dir():
                raise UsageError(f"-o {output}: with several inputs -o names a folder, and "
                                 "this is a file")
    jobs = []
    for inp in inputs:
        if output == STDIO or (output is None and inp == STDIO):
            jobs.append(Job(inp, STDIO))
        elif output is not None and folder is None:
            jobs.append(Job(inp, output))
        elif inp == STDIO:
            jobs.append(Job(inp, None, UsageError("stdin has no name to give its output in "
                                                  f"{output}; name it: -o FILE")))
        else:
            try:
                name = default_name(inp)
            except SpectrameshError as exc:
                jobs.append(Job(inp, None, exc))
                continue
            parent = folder if folder is not None else Path(inp).parent
            jobs.append(Job(inp, str(parent / name)))
    seen: dict[str, str] = {}
    for job in jobs:
        if job.output in (None, STDIO):
            continue
        key = os.path.normpath(os.path.abspath(job.output))
        if key in seen:
            raise UsageError(f"{seen[key]} and {job.input} would both be written to "
                             f"{job.output}; name the outputs apart")
        seen[key] = job.input
    if folder is not None and any(j.output not in (None, STDIO) for j in jobs):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot create the output folder {folder}: "
                             f"{exc.strerror or exc}") from None
    return jobs


def refuse_existing(path: str, force: bool, *, directory: bool = False) -> None:
    """Refuse now, before minutes of work, an output that could not be written: it
    exists and ``--force`` was not given (:class:`OutputExistsError`), its folder is
    missing (:class:`UsageError`), not writable or read-only
    (:class:`~spectramesh.errors.EnvironmentFault`). Creates nothing; the atomic write
    checks again at the end."""
    if path == STDIO:
        return
    if not force and Path(path).exists():
        raise OutputExistsError(f"{path} exists; use --force (-f) to overwrite it")
    check_output(path, force=force, directory=directory)


def check_pipe_format(fmt: str, what: str) -> str:
    """Return ``fmt`` if an animation of that format can go through a pipe."""
    fmt = fmt.lower().lstrip(".")
    if fmt not in PIPE_FORMATS:
        raise UsageError(f"{what} cannot be {fmt!r} through a pipe; one of: "
                         + ", ".join(PIPE_FORMATS))
    return fmt


# --------------------------------------------------------------------------- stdin/stdout


def read_input_bytes(path: str) -> bytes:
    """Return the bytes of a file, or of stdin for ``-`` (refused when it is a terminal)."""
    if path == STDIO:
        stdin = sys.stdin
        if stdin is None or stdin.isatty():
            raise UsageError("stdin is a terminal: pipe the input in (... | spectramesh ... -)"
                             " or name a file")
        return stdin.buffer.read()
    return io.read_file_bytes(path)


def check_stdout() -> None:
    """Refuse to write binary data to a terminal (as zstd does)."""
    if sys.stdout.isatty():
        raise UsageError("stdout is a terminal: redirect it (> file, | ...) or name a file "
                         "with -o")


def write_output_bytes(data: bytes) -> None:
    """Write ``data`` to stdout, whole, or raise :class:`BrokenPipeError`.

    A write blocked on a full pipe whose reader then exits returns the bytes it had passed
    on (65 536 of them) instead of failing, and ``BufferedWriter.write`` hands that count
    back: one call would cut the output short and report success. Writing until every
    byte is taken makes the next write meet the closed pipe (EPIPE)."""
    out = sys.stdout.buffer
    view = memoryview(data)
    while view:
        view = view[out.write(view):]
    out.flush()


def read_animation(path: str, fmt: str | None, **options):
    """Read an animation from a path, or from stdin (``-``) in format ``fmt``.

    Returns
    -------
    animation : Animation
    n_bytes : int
        Bytes read (a folder's or a glob's files summed).
    """
    if path == STDIO:
        data = read_input_bytes(STDIO)
        with tempfile.TemporaryDirectory(prefix="spectramesh-stdin-") as tmp:
            p = Path(tmp) / f"stdin.{fmt or 'npz'}"
            p.write_bytes(data)
            try:
                return io.read(p, **options), len(data)
            except InputError as exc:
                # Say "stdin", not the temporary file's name, and what may be wrong.
                message = str(exc).replace(str(p), "stdin")
                hint = "" if fmt else " (if stdin is not .npz, give its --format)"
                raise type(exc)(message + hint) from None
    anim = io.read(path, **options)
    return anim, input_size(path)


def write_animation(path: str, animation, fmt: str | None, *, force: bool,
                    **options) -> int:
    """Write an animation to a path, or to stdout (``-``) in format ``fmt``; return the
    bytes written. ``options`` go to the format's writer (``embed_stream`` of glTF)."""
    if path == STDIO:
        with tempfile.TemporaryDirectory(prefix="spectramesh-stdout-") as tmp:
            p = Path(tmp) / f"stdout.{fmt or 'npz'}"
            io.write(p, animation, **options)
            data = p.read_bytes()
        write_output_bytes(data)
        return len(data)
    io.write(path, animation, force=force, **options)
    return input_size(path)


# --------------------------------------------------------------------------- the loop


@dataclass
class Result:
    """What processing one input gives :func:`run_each`.

    Attributes
    ----------
    record : dict
        The JSON record (``--json``); its ``params``, ``times`` and ``quality`` entries,
        when present, are also the ``-v`` detail lines.
    line : str
        The summary line.
    """

    record: dict
    line: str


def detail_lines(record: dict) -> list[str]:
    """The ``-v`` lines of a record: its ``params``, ``times`` and ``quality``."""
    lines = []
    for key in ("params", "times", "quality"):
        value = record.get(key)
        if not value:
            continue
        parts = []
        for k, v in value.items():
            if isinstance(v, float):
                parts.append(f"{k} {v:.3f}" if key == "times" else f"{k} {v:.6g}")
            elif isinstance(v, list) and len(v) > 8:
                parts.append(f"{k} [{', '.join(map(str, v[:8]))}, ... ({len(v)})]")
            else:
                parts.append(f"{k} {v}")
        lines.append(f"  {key}: " + ", ".join(parts))
    return lines


def run_each(args, command: str, jobs: Sequence[Job],
             process: Callable[[Job, Progress], Result]) -> int:
    """Run ``process`` on every job; report each; return the exit code.

    A failed input is reported (one line on stderr, a record with ``"ok": false`` under
    ``--json``) and the next one is run. Ctrl-C stops them all.

    Returns
    -------
    int
        0 when every input succeeded, else the highest exit code among the failed ones
        (2 usage, 3 bad input, 4 corrupt stream, 5 environment, 6 decoder limit, 1
        internal error).
    """
    codes = []
    as_json = bool(getattr(args, "json", False))
    pretty = bool(getattr(args, "pretty", False))
    for job in jobs:
        progress = progress_for(args, job.input)
        try:
            if job.error is not None:
                raise job.error
            result = process(job, progress)
        except (KeyboardInterrupt, BrokenPipeError):
            raise
        except Exception as exc:  # noqa: BLE001 - one input's failure, reported, not fatal
            message = str(exc)
            # With several inputs, say which one failed (most messages name it already).
            where = job.input if len(jobs) > 1 and job.input not in message else None
            code, line = error_line(exc, where)
            if getattr(args, "debug", False):
                traceback.print_exc()
            print(line, file=sys.stderr, flush=True)
            if as_json:
                emit_record({"command": command, "input": job.input, "output": job.output,
                             "ok": False, "error": message, "error_type": type(exc).__name__,
                             "exit_code": code}, pretty)
            codes.append(code)
            continue
        finally:
            progress.close()
        if as_json:
            emit_record({"command": command, "input": job.input, "output": job.output,
                         "ok": True, **result.record}, pretty)
        say(args, result.line)
        if getattr(args, "verbose", False):
            for line in detail_lines(result.record):
                say(args, line)
    if len(jobs) > 1 and codes:
        say(args, f"spectramesh: {command}: {len(codes)} of {len(jobs)} inputs failed")
    return max(codes, default=0)
