"""Run the ``spectramesh`` command from Blender: find it, follow its progress, turn its
failures into one message.

Blender's Python does not have spectramesh, so the add-on runs the command and exchanges
plain files with it, in an environment of the command's own (:func:`command_environment`).
Nothing here imports ``bpy``: the tests run this module with any Python. Blender 3.4 may
run Python 3.10: keep to what 3.10 has.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import NamedTuple

COMMAND = "spectramesh"

#: The command's status line on stderr (``--progress``, or an older spectramesh that drew
#: bars on any stderr): a bar ``walk.npz: encode:  50%|#####  | 1/2 [00:01<...]``, a
#: counter ``rate control: 3candidate [00:02, 1.2candidate/s]`` or a step ``walk.npz:
#: read [00:00]``. Nested bars move the cursor with ANSI escapes.
_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
_BAR = re.compile(r"^(?:(?P<desc>[^|]*?):\s*)?(?P<pct>\d{1,3})%\|[^|]*\|\s*"
                  r"(?P<n>\d+)/(?P<total>\d+)(?:\s|$)")
_COUNTER = re.compile(r"^(?P<desc>[^|\[]*?):\s*(?P<n>\d+)(?P<unit>[A-Za-z]\w*)\s*"
                      r"\[\d+(?::\d\d)+[,\]]")
_STEP = re.compile(r"^(?P<desc>[^|\[]+?)\s*\[\d+(?::\d\d)+\]$")
#: An option line of argparse's help: ``  -o OUTPUT, --output OUTPUT   the file to write``.
_OPTION = re.compile(r"^ {1,8}(?P<flags>-\S.*?)(?: {2,}(?P<help>\S.*))?$")
_FLAG = re.compile(r"(?<![\w-])(--?[A-Za-z0-9][\w-]*)")


#: The variables that point a Python at other packages, another standard library or
#: another interpreter. Blender passes on the environment of whatever started it, and
#: studio launchers (or a shell set up for Debian's Blender, whose Python reads them) set
#: these for *Blender's* Python: the command's Python would then import that folder's
#: numpy or scipy, or that standard library, instead of its own. So the command runs
#: without them. Who needs one for the command sets it in a wrapper script and names that
#: as the command (docs/blender.md). Kept: PYTHONUSERBASE and PYTHONNOUSERSITE (the user's
#: own ``pip install --user`` site, where a spectramesh installed that way lives; Blender
#: sets neither), PYTHONSTARTUP (read by interactive interpreters only) and the variables
#: that change how Python behaves, not which code it runs (PYTHONUTF8, PYTHONWARNINGS...).
FOREIGN_PYTHON = ("PYTHONPATH", "PYTHONHOME", "PYTHONPLATLIBDIR", "PYTHONEXECUTABLE")


def command_environment(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return the environment to run the command in: ``environ`` (default
    ``os.environ``, which is Blender's) without the variables of :data:`FOREIGN_PYTHON`."""
    environ = os.environ if environ is None else environ
    if os.name == "nt":  # names are case-insensitive there
        return {k: v for k, v in environ.items() if k.upper() not in FOREIGN_PYTHON}
    return {k: v for k, v in environ.items() if k not in FOREIGN_PYTHON}


class CommandError(Exception):
    """A failure to show in Blender's report area: one message, no traceback."""


def find_command(setting: str = "") -> str:
    """Return the path of the spectramesh executable.

    Parameters
    ----------
    setting : str
        The add-on preference: the executable, or a folder holding it (a virtual
        environment's ``bin``); empty means the first ``spectramesh`` on ``PATH``.

    Raises
    ------
    CommandError
        When the command is not there, saying where it was looked for.
    """
    if setting:
        path = os.path.abspath(os.path.expanduser(setting))
        if os.path.isdir(path):
            found = shutil.which(COMMAND, path=path)
            if found:
                return found
            raise CommandError(f"no {COMMAND} command in {path} (the folder set in the "
                               "add-on preferences)")
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        raise CommandError(f"{path} (the spectramesh command set in the add-on preferences) "
                           "does not exist or is not executable")
    found = shutil.which(COMMAND)
    if found is None:
        raise CommandError(f"the {COMMAND} command is not on PATH: install spectramesh "
                           "(pip install spectramesh) or set the command's path in "
                           "Preferences > Add-ons > spectramesh")
    return found


class Status(NamedTuple):
    """One state of the command's status line."""

    step: str  # "read", "encode", "rate control", ... (the input's name left out)
    done: int | None = None  # items finished, for a bar or a counter
    total: int | None = None  # for a bar
    unit: str = ""  # for a counter: what it counts

    def describe(self) -> str:
        """Return the status as words: ``encode 1/2``, ``rate control 3 candidates``."""
        if self.total is not None:
            return f"{self.step} {self.done}/{self.total}"
        if self.done is not None:
            plural = "" if self.done == 1 or self.unit.endswith("s") else "s"
            return f"{self.step} {self.done} {self.unit}{plural}"
        return self.step


def parse_status(text: str) -> Status | None:
    """Return the :class:`Status` a piece of stderr shows, or None for any other line."""
    text = _ANSI.sub("", text).strip()
    m = _BAR.match(text)
    if m:
        return Status(_step_name(m["desc"] or ""), int(m["n"]), int(m["total"]))
    m = _COUNTER.match(text)
    if m:
        return Status(_step_name(m["desc"]), int(m["n"]), None, m["unit"])
    m = _STEP.match(text)
    if m:
        return Status(_step_name(m["desc"]))
    return None


def _step_name(desc: str) -> str:
    # "walk.npz: encode" -> "encode": the status line names the input first.
    return desc.rsplit(": ", 1)[-1].strip()


def error_message(lines: list[str], returncode: int) -> str:
    """Return the one-line message for a failed run of the command.

    Parameters
    ----------
    lines : list of str
        The last lines the command wrote on stderr (progress bars removed).
    returncode : int
        Its exit status (negative: killed by that signal).
    """
    for line in reversed(lines):
        if line.startswith(COMMAND + ": "):
            msg = line[len(COMMAND) + 2:]
            return msg[len("error: "):] if msg.startswith("error: ") else msg
    last = next((line for line in reversed(lines) if line.strip()), "")
    if returncode < 0:
        what = f"{COMMAND} was stopped by signal {-returncode}"
    else:
        what = f"{COMMAND} failed (exit status {returncode})"
    return f"{what}: {last}" if last else what


def help_options(help_text: str) -> dict[str, str]:
    """Return ``{option: help}`` for the options listed in argparse's ``--help`` output.

    Each flag of an option (``-o``, ``--output``) is a key; the help text of wrapped
    lines is joined.
    """
    out: dict[str, str] = {}
    current: list[str] = []
    for line in help_text.splitlines():
        m = _OPTION.match(line)
        if m:
            current = _FLAG.findall(m["flags"])
            for flag in current:
                out[flag] = (m["help"] or "").strip()
        elif current and line.startswith(" " * 10) and line.strip():
            for flag in current:  # a continuation line of the same option's help
                out[flag] = (out[flag] + " " + line.strip()).strip()
        else:
            current = []
    return out


def quality_targets(options: dict[str, str]) -> list[tuple[str, str]]:
    """Return ``[(option, help)]`` of the ``--target-*`` rate-control options of ``encode``."""
    return sorted((k, v) for k, v in options.items() if k.startswith("--target-"))


def run_text(command: str, args: list[str], timeout: float = 60.0) -> str:
    """Run the command to completion (in :func:`command_environment`) and return its
    standard output.

    Raises
    ------
    CommandError
        When it cannot start, fails or runs past ``timeout`` seconds.
    """
    try:
        proc = subprocess.run([command, *args], stdin=subprocess.DEVNULL,
                              capture_output=True, timeout=timeout, **_popen_options())
    except OSError as exc:
        raise CommandError(f"cannot run {command}: {exc.strerror or exc}") from None
    except subprocess.TimeoutExpired:
        raise CommandError(f"{command} {' '.join(args)} did not answer in {timeout:.0f} s"
                           ) from None
    if proc.returncode != 0:
        err = proc.stderr.decode("utf-8", "replace").splitlines()
        raise CommandError(error_message(err, proc.returncode))
    return proc.stdout.decode("utf-8", "replace")


def _popen_options() -> dict:
    # The command's own environment; no console window flashing up for every run on
    # Windows.
    options: dict = {"env": command_environment()}
    if os.name == "nt":
        options["creationflags"] = getattr(subprocess, "CREATE_NO_WINDOW", 0)
    return options


class Run:
    """The spectramesh command running in the background; :meth:`poll` it without blocking.

    It runs in :func:`command_environment`. Two threads drain its stdout and stderr (so a
    full pipe never stalls it); stderr is split at carriage returns and newlines, progress
    bars update :attr:`bar`, and the last other lines are kept for the error message or
    the summary.

    Parameters
    ----------
    command : str
        The executable (see :func:`find_command`).
    args : list of str
        Its arguments, e.g. ``["decode", "walk.smsh", "-o", "walk.npz"]``.

    Raises
    ------
    CommandError
        When the command cannot be started.
    """

    def __init__(self, command: str, args: list[str]):
        self.argv = [command, *args]
        try:
            self._proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                          **_popen_options())
        except OSError as exc:
            raise CommandError(f"cannot run {command}: {exc.strerror or exc}") from None
        self._lock = threading.Lock()
        self._lines: deque[str] = deque(maxlen=200)
        self._stdout: list[bytes] = []
        #: The latest :class:`Status` of the command's status line (None before the first).
        self.status: Status | None = None
        #: The latest bar of each step: ``{step: Status}``.
        self.bars: dict[str, Status] = {}
        self.started = time.monotonic()
        self._reached = 0.0
        self._threads = [
            threading.Thread(target=self._drain_stderr, daemon=True),
            threading.Thread(target=self._drain_stdout, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _drain_stdout(self) -> None:
        for chunk in iter(lambda: self._proc.stdout.read1(65536), b""):
            self._stdout.append(chunk)

    def _drain_stderr(self) -> None:
        partial = ""
        for chunk in iter(lambda: self._proc.stderr.read1(65536), b""):
            pieces = re.split(r"[\r\n]", partial + chunk.decode("utf-8", "replace"))
            partial = pieces.pop()
            for piece in pieces:
                self._take(piece)
        self._take(partial)

    def _take(self, piece: str) -> None:
        status = parse_status(piece)
        with self._lock:
            if status is not None:
                self.status = status
                if status.total:
                    self.bars[status.step] = status
            elif _ANSI.sub("", piece).strip():
                self._lines.append(_ANSI.sub("", piece).rstrip())

    def fraction(self, steps: dict[str, tuple[float, float]]) -> float:
        """Return how far the command is, 0..1, from the share of the work of each step.

        Parameters
        ----------
        steps : dict
            ``{step: (start, end)}``, e.g. ``{"read": (0, .1), "encode": (.1, .9),
            "write": (.9, 1)}``; within a step its bar (clusters) interpolates. Steps
            not listed keep the fraction reached before them, and it never goes back.
        """
        status, reached = self.status, self._reached
        if status is not None and status.step in steps:
            lo, hi = steps[status.step]
            bar = self.bars.get(status.step)
            within = min(1.0, bar.done / bar.total) if bar is not None else 0.0
            reached = max(reached, lo + (hi - lo) * within)
        self._reached = reached
        return reached

    def poll(self) -> bool:
        """Return True while the command is still running."""
        if self._proc.poll() is None:
            return True
        for t in self._threads:
            t.join(timeout=5)
        return False

    def lines(self) -> list[str]:
        """Return the last lines the command wrote on stderr (progress bars left out)."""
        with self._lock:
            return list(self._lines)

    def finish(self) -> str:
        """Wait for the command; return its last stderr line (its summary).

        Raises
        ------
        CommandError
            With the command's own error message when it failed.
        """
        self._proc.wait()
        self.poll()
        lines = self.lines()
        if self._proc.returncode != 0:
            raise CommandError(error_message(lines, self._proc.returncode))
        return lines[-1] if lines else ""

    @property
    def stdout(self) -> str:
        """Return what the command wrote on standard output."""
        return b"".join(self._stdout).decode("utf-8", "replace")

    def cancel(self, grace: float = 5.0) -> None:
        """Stop the command if it still runs.

        It gets SIGTERM, which spectramesh unwinds like Ctrl-C: it stops its workers, and
        it creates its output only once the stream is ready, so nothing is left behind.
        (Not SIGINT: a Blender started from a script or a background shell passes SIGINT
        on ignored, and the command would finish instead.) If it has not ended within
        ``grace`` seconds it is killed (its workers end with it).
        """
        if self._proc.poll() is None:
            self._proc.terminate()  # SIGTERM; TerminateProcess on Windows
            try:
                self._proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self.poll()
