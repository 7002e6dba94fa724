"""The ``spectramesh`` command line.

Every failure is one line on stderr and a distinct exit code (see
:mod:`spectramesh.errors`): 2 usage, 3 bad input, 4 corrupt stream, 5 environment (out of
space, permission denied, ...), 6 stream beyond a decoder limit, 1 internal; SIGTERM is
unwound like Ctrl-C (exit 143). ``--debug`` shows the traceback. What the commands share
(global options, the loop over several inputs, JSON records, progress, output names) is in
:mod:`spectramesh.cli.base`;
``encode`` and ``decode`` in :mod:`spectramesh.cli.codec`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

from .. import io
from .._version import __version__
from ..blender import bl_info, write_addon_zip
from ..errors import SpectrameshError, UsageError
from . import bench as bench_cli
from . import codec as cli_codec
from .base import (
    Parser,
    add_json_option,
    emit_record,
    error_line,
    progress_for,
    read_input_bytes,
    say,
)
from .base import add_read_options as _add_read_options
from .base import read_options as _read_options

# The sub-parsers' class: every command made with it takes the global options too.
_Parser = Parser


def _emit(obj, args, lines: list[str]) -> None:
    """``--json``: the one input's object on one line (JSON Lines, as every command);
    otherwise the lines for people."""
    if args.json:
        emit_record(obj, args.pretty)
    else:
        print("\n".join(lines))


# --------------------------------------------------------------------------- info


def animation_summary(anim) -> dict:
    """Return a JSON-ready description of an animation: counts, timing, box, mesh checks."""
    from ..geometry.meshcheck import mesh_report  # defers scipy: start-up

    X = anim.vertices
    lo = X.min(axis=(0, 1))
    hi = X.max(axis=(0, 1))
    times = anim.times
    info = {
        "name": anim.name,
        "frames": anim.n_frames,
        "vertices": anim.n_vertices,
        "faces": anim.n_faces,
        "fps": anim.fps,
        "duration_s": (float(times[-1] - times[0]) if times is not None and len(times) > 1
                       else (anim.n_frames - 1) / anim.fps if anim.fps else None),
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "bbox_diagonal": float(((hi - lo) ** 2).sum() ** 0.5),
        "raw_bytes_float32": int(X.size * 4 + anim.faces.size * 4),
        "mesh": mesh_report(X[0], anim.faces),
    }
    if "authored_to_welded" in anim.extras:
        info["welded_from"] = int(len(anim.extras["authored_to_welded"]))
    return info


def _cmd_info(args) -> int:
    path = Path(args.file)
    if path.suffix.lower() == ".smsh":
        from ..codec import stream_info  # defers the codec (numpy/scipy): start-up

        info = stream_info(read_input_bytes(str(path)))
        info = {"path": str(path), "format": "smsh", **info}
        _emit(info, args, _info_lines(info))
        return 0
    try:
        fmt = io.format_of(path)
    except SpectrameshError:
        if not path.exists():
            raise
        # Not an animation: say what it is rather than fail, so `info` works on any file.
        info = {"path": str(path), "format": None, "bytes": path.stat().st_size,
                "note": "not an animation format spectramesh reads"}
        _emit(info, args, [f"{path}: {info['bytes']} bytes, not an animation"])
        return 0
    with progress_for(args, str(path)).step("read"):
        anim = io.read(path, **_read_options(args))
    info = {"path": str(path), "format": fmt, **animation_summary(anim)}
    _emit(info, args, _info_lines(info))
    return 0


def _info_lines(info: dict, indent: str = "") -> list[str]:
    lines = []
    for k, v in info.items():
        if isinstance(v, dict):
            lines.append(f"{indent}{k}:")
            lines.extend(_info_lines(v, indent + "  "))
        elif isinstance(v, float):
            lines.append(f"{indent}{k}: {v:.6g}")
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            lines.append(f"{indent}{k}:")
            for i, item in enumerate(v):
                lines.append(f"{indent}  [{i}] " + ", ".join(
                    f"{a}={b:.4g}" if isinstance(b, float) else f"{a}={b}"
                    for a, b in item.items()))
        elif isinstance(v, list) and v and isinstance(v[0], float):
            lines.append(f"{indent}{k}: [" + ", ".join(f"{x:.6g}" for x in v) + "]")
        else:
            lines.append(f"{indent}{k}: {v}")
    return lines


# --------------------------------------------------------------------------- convert


def _cmd_convert(args) -> int:
    t0 = time.perf_counter()
    progress = progress_for(args, args.input)
    with progress.step("read"):
        anim = io.read(args.input, **_read_options(args))
    with progress.step("write"):
        io.write(args.output, anim, force=args.force)
    say(args, f"{args.input} -> {args.output}: {anim.n_frames} frames, {anim.n_vertices} "
        f"vertices, {anim.n_faces} faces ({time.perf_counter() - t0:.2f} s)")
    return 0


# --------------------------------------------------------------------------- eval


def _cmd_eval(args) -> int:
    from ..metrics.quality import evaluate  # defers scipy: start-up

    progress = progress_for(args, args.decoded)
    with progress.step("read"):
        original = io.read(args.original, **_read_options(args))
        decoded = io.read(args.decoded, **_read_options(args))
    size = Path(args.stream).stat().st_size if args.stream else None
    neighbours = args.neighbours
    if neighbours != "ring1":
        try:
            neighbours = float(neighbours)
        except ValueError:
            msg = f"--neighbours must be 'ring1' or a radius, got {neighbours!r}"
            raise UsageError(msg) from None
    with progress.step("quality"):
        res = evaluate(original, decoded, stream_bytes=size, neighbours=neighbours)
    lines = [f"KG {res['kg']:.4f} %  LR {res['lr']:.6g}  LR_rel {res['lr_rel']:.4f} %  "
             f"STED {res['sted']:.6g}  RMS {res['rms_bbox']:.4f} %  max {res['max_bbox']:.4f} %"
             + (f"  bpvf {res['bpvf']:.4f}" if "bpvf" in res else "")]
    _emit(res, args, lines)
    return 0


# --------------------------------------------------------------------------- report


def _add_report_command(sub) -> None:
    """Register ``spectramesh report ORIGINAL STREAM -o report.html``."""
    s = sub.add_parser("report", help="HTML report: figures, charts, side-by-side player")
    s.add_argument("original", help="the animation that was encoded")
    s.add_argument("stream", help="the .smsh stream")
    s.add_argument("-o", "--output", required=True, help="the .html file to write")
    s.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    s.add_argument("--rd", metavar="CSV", help="rd.csv of `bench rd`: draw this stream's "
                   "point against its curves")
    s.add_argument("--rd-sequence", metavar="NAME",
                   help="the sequence of the rd.csv to compare with (default: the one of "
                   "the same frame and vertex counts)")
    s.add_argument("--budget", type=float, default=30.0, metavar="MB",
                   help="largest file size; the player's frames are subsampled to fit "
                   "(default 30)")
    s.add_argument("--bits", type=int, default=16, metavar="B",
                   help="quantisation of the player's positions, 8..16 (default 16)")
    s.add_argument("--encode-seconds", type=float, metavar="S",
                   help="the encode time to show (a stream does not record it)")
    s.add_argument("--up", choices=("y", "z"), default=None,
                   help="the player's up axis (default: guessed from the data)")
    s.add_argument("--embed-positions", action="store_true",
                   help="embed the Python-decoded positions instead of the stream and the "
                   "WebAssembly decoder (what happens without `make web`)")
    s.add_argument("--title", help="page title (default: the clip's name)")
    _add_read_options(s)
    s.set_defaults(func=_cmd_report)


def _cmd_report(args) -> int:
    from ..htmlreport import report  # defers the codec and scipy: start-up
    from ..htmlreport.page import ordinal  # defers the codec and scipy: start-up

    t0 = time.perf_counter()
    res = report(args.original, args.stream, args.output, rd=args.rd,
                 rd_sequence=args.rd_sequence, budget_mb=args.budget,
                 position_bits=args.bits, encode_seconds=args.encode_seconds, up=args.up,
                 title=args.title, read_options=_read_options(args), force=args.force,
                 decode_in_page=False if args.embed_positions else None)
    if not args.quiet:
        shown = (f"all {res.frames} frames" if res.stride == 1 else
                 f"{res.frames_shown} of {res.frames} frames (every {ordinal(res.stride)})")
        f = res.figures
        where = "decoded in the page" if res.decoded_in_page else "positions embedded"
        print(f"{res.path}: {res.bytes / 1e6:.2f} MB, {shown} in the player ({where}, up "
              f"+{res.up.upper()}); KG "
              f"{f['kg']:.4g} %, LR {f['lr']:.4g}, STED {f['sted']:.4g} "
              f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- blender-addon


def _cmd_blender_addon(args) -> int:
    names = write_addon_zip(args.output, force=args.force)
    if not args.quiet:
        need = ".".join(map(str, bl_info()["blender"]))
        print(f"{args.output}: Blender add-on, {len(names)} files (Blender >= {need}); "
              "install it with Edit > Preferences > Add-ons > Install...", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``spectramesh`` command.

    Every parser is a :class:`~spectramesh.cli.base.Parser`, which adds the global options
    (``-q``, ``-v``, ``--debug``) itself: a command added here needs nothing more for
    them to work before or after its name.
    """
    p = Parser(prog="spectramesh", description="Animated triangle mesh codec and tools.",
               epilog="Exit codes: 0 success, 1 internal error, 2 usage error, 3 bad input, "
               "4 corrupt stream, 5 environment (disk, permissions, a broken "
               "installation), 6 decoder limit, 141 stdout closed before the output was "
               "written (as a process that SIGPIPE ends); with several inputs, the highest "
               "code among the failed ones.")
    p.add_argument("-V", "--version", action="version", version=f"spectramesh {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    s = sub.add_parser("info", help="describe an animation file or a .smsh stream")
    s.add_argument("file")
    add_json_option(s)
    _add_read_options(s)
    s.set_defaults(func=_cmd_info)

    s = sub.add_parser("convert", help="convert between animation formats")
    s.add_argument("input")
    s.add_argument("output")
    s.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    _add_read_options(s)
    s.set_defaults(func=_cmd_convert)

    s = sub.add_parser("eval", help="quality of a decoded animation against the original")
    s.add_argument("original")
    s.add_argument("decoded")
    s.add_argument("--stream", metavar="FILE", help="the stream, to report bpvf")
    add_json_option(s)
    s.add_argument("--neighbours", default="ring1",
                   help="LR neighbourhood: 'ring1' (default) or an epsilon radius")
    _add_read_options(s)
    s.set_defaults(func=_cmd_eval)

    s = sub.add_parser("blender-addon", help="write the Blender add-on that opens and saves "
                       ".smsh (an installable .zip)")
    s.add_argument("-o", "--output", required=True, help="the .zip to write")
    s.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    s.set_defaults(func=_cmd_blender_addon)

    _add_codec_commands(sub)
    return p


def _add_codec_commands(sub) -> None:
    """Register the codec commands (encode, decode) and the benchmarks (bench)."""
    cli_codec.register(sub)
    bench_cli.register(sub)
    _add_report_command(sub)


#: The exit code when stdout's reader closed early: what a shell reports for a process
#: that SIGPIPE ended (``cat big | head`` gives 141 too).
BROKEN_PIPE_EXIT = 128 + 13


def _detach_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of the buffered
    output does not fail again on the closed pipe (and print a traceback) at exit."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout replaced (tests) or closed
        pass


class _Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler, ``kill``): unwound like Ctrl-C, so partial output goes."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv  # before parsing, so that a usage error can show it too
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        debug = args.debug
        if args.command is None:
            parser.print_help(sys.stderr)
            return UsageError.exit_code
        return int(args.func(args) or 0)
    except _Terminated:
        print("spectramesh: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("spectramesh: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (``| head``): the output is cut short, which is an
        # error, reported as other tools report it (killed by SIGPIPE: 128 + 13), quietly.
        _detach_stdout()
        return BROKEN_PIPE_EXIT
    except Exception as exc:  # a SpectrameshError, or a bug: one line unless --debug
        if debug:
            traceback.print_exc()
        code, line = error_line(exc)
        print(line, file=sys.stderr)
        return code
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
