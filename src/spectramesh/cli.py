"""The ``spectramesh`` command line.

Every failure is one line on stderr and a distinct exit code (see
:mod:`spectramesh.errors`): 2 usage, 3 bad input, 4 corrupt stream, 5 environment (out of
space, permission denied, ...), 6 stream beyond a decoder limit, 1 internal.
``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from . import __version__
from .errors import EnvironmentFault, SpectrameshError, UsageError


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` instead of exiting, so errors are uniform."""

    def error(self, message):  # noqa: D401 - argparse API
        where = self.prog.removeprefix("spectramesh").strip()
        raise UsageError(f"{where}: {message}" if where else message)


def _read_options(args) -> dict:
    opts = {}
    for key in ("animation", "fps", "weld", "mesh", "prim", "node"):
        v = getattr(args, key, None)
        if v not in (None, False):
            opts[key] = v
    return opts


def _add_read_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--animation", metavar="NAME", help="glTF clip by name (default: the first)")
    p.add_argument("--fps", type=float,
                   help="frame rate: glTF sampling rate (default 30); OBJ/PC2/MDD/USD override")
    p.add_argument("--weld", action="store_true",
                   help="glTF: merge seam duplicates sharing rest position and skin")
    p.add_argument("--mesh", metavar="FILE", help="PC2/MDD: the mesh that gives the faces")
    p.add_argument("--prim", metavar="PATH", help="USD: the mesh prim to read")
    p.add_argument("--node", metavar="NAME",
                   help="glTF: the mesh node (index, node or mesh name, or 'all')")


def _emit(obj, as_json: bool, lines: list[str]) -> None:
    if as_json:
        print(json.dumps(obj, indent=2, sort_keys=False, default=_json_default))
    else:
        print("\n".join(lines))


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --------------------------------------------------------------------------- info


def animation_summary(anim) -> dict:
    """Return a JSON-ready description of an animation: counts, timing, box, mesh checks."""
    from .meshcheck import mesh_report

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
        "bbox_diagonal": float(np.linalg.norm(hi - lo)),
        "raw_bytes_float32": int(X.size * 4 + anim.faces.size * 4),
        "mesh": mesh_report(X[0], anim.faces),
    }
    if "authored_to_welded" in anim.extras:
        info["welded_from"] = int(len(anim.extras["authored_to_welded"]))
    return info


def _cmd_info(args) -> int:
    from . import io

    path = Path(args.file)
    if path.suffix.lower() == ".smsh":
        from .cli_codec import _read_stream
        from .codec import stream_info

        info = stream_info(_read_stream(str(path)))
        info = {"path": str(path), "format": "smsh", **info}
        _emit(info, args.json, _info_lines(info))
        return 0
    try:
        fmt = io.format_of(path)
    except SpectrameshError:
        if not path.exists():
            raise
        # Not an animation: say what it is rather than fail, so `info` works on any file.
        info = {"path": str(path), "format": None, "bytes": path.stat().st_size,
                "note": "not an animation format spectramesh reads"}
        _emit(info, args.json, [f"{path}: {info['bytes']} bytes, not an animation"])
        return 0
    anim = io.read(path, **_read_options(args))
    info = {"path": str(path), "format": fmt, **animation_summary(anim)}
    _emit(info, args.json, _info_lines(info))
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
    from . import io

    t0 = time.perf_counter()
    anim = io.read(args.input, **_read_options(args))
    io.write(args.output, anim, force=args.force)
    if not args.quiet:
        print(f"{args.input} -> {args.output}: {anim.n_frames} frames, {anim.n_vertices} "
              f"vertices, {anim.n_faces} faces ({time.perf_counter() - t0:.2f} s)",
              file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- eval


def evaluate(original, decoded, *, stream_bytes: int | None = None, neighbours="ring1") -> dict:
    """Return the quality figures of ``decoded`` against ``original`` (two Animations).

    Keys: ``kg`` (%), ``lr``, ``lr_rel`` (%), ``sted``, ``rms_bbox`` and ``max_bbox``
    (% of the bounding-box diagonal), and ``bpvf`` when ``stream_bytes`` is given.
    """
    from . import metrics
    from .errors import InconsistentFramesError

    if original.vertices.shape != decoded.vertices.shape:
        raise InconsistentFramesError(
            f"original has shape {original.vertices.shape}, decoded {decoded.vertices.shape}"
        )
    if not np.array_equal(original.faces, decoded.faces):
        raise InconsistentFramesError("original and decoded have different face lists")
    A, B, F = original.vertices, decoded.vertices, original.faces
    lr, lr_rel = metrics.lr_errors(A, B, F, neighbours=neighbours)  # one ARAP pass for both
    out = {
        "frames": original.n_frames,
        "vertices": original.n_vertices,
        "kg": metrics.kg_error(A, B),
        "lr": lr,
        "lr_rel": lr_rel,
        "sted": metrics.sted(A, B, F),
        "rms_bbox": metrics.rms_bbox(A, B),
        "max_bbox": metrics.max_bbox(A, B),
        "neighbours": neighbours,
    }
    if stream_bytes is not None:
        out["bytes"] = int(stream_bytes)
        out["bpvf"] = metrics.bpvf(stream_bytes, original.n_frames, original.n_vertices)
    return out


def _cmd_eval(args) -> int:
    from . import io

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
    res = evaluate(original, decoded, stream_bytes=size, neighbours=neighbours)
    lines = [f"KG {res['kg']:.4f} %  LR {res['lr']:.6g}  LR_rel {res['lr_rel']:.4f} %  "
             f"STED {res['sted']:.6g}  RMS {res['rms_bbox']:.4f} %  max {res['max_bbox']:.4f} %"
             + (f"  bpvf {res['bpvf']:.4f}" if "bpvf" in res else "")]
    _emit(res, args.json, lines)
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``spectramesh`` command."""
    p = _Parser(prog="spectramesh", description="Animated triangle mesh codec and tools.")
    p.add_argument("-V", "--version", action="version", version=f"spectramesh {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary lines")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser("info", help="describe an animation file or a .smsh stream")
    s.add_argument("file")
    s.add_argument("--json", action="store_true", help="machine-readable output")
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
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("--neighbours", default="ring1",
                   help="LR neighbourhood: 'ring1' (default) or an epsilon radius")
    _add_read_options(s)
    s.set_defaults(func=_cmd_eval)

    _add_codec_commands(sub)
    return p


def _add_codec_commands(sub) -> None:
    """Register the codec commands (encode, decode) and the benchmarks (bench)."""
    from . import cli_codec
    from .bench import cli as bench_cli

    cli_codec.register(sub)
    bench_cli.register(sub)


class _Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler, ``kill``): unwound like Ctrl-C, so partial output goes."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return UsageError.exit_code
        return int(args.func(args) or 0)
    except SpectrameshError as exc:
        if debug:
            traceback.print_exc()
        print(f"spectramesh: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except _Terminated:
        print("spectramesh: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("spectramesh: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:
        if debug:
            traceback.print_exc()
        if isinstance(exc, OSError) and exc.errno is not None:
            # The system refused something no reader or writer wrapped: not a bug.
            fault = EnvironmentFault(exc.filename or "(file unknown)", exc, "access")
            print(f"spectramesh: error: {fault}", file=sys.stderr)
            return fault.exit_code
        # a bug: one line unless --debug
        print(f"spectramesh: internal error: {type(exc).__name__}: {exc} "
              "(run with --debug for the traceback)", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
