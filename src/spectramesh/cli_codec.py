"""``spectramesh encode`` and ``spectramesh decode``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .errors import UnreadableFileError, UsageError, fault_from_oserror


def register(sub) -> None:
    """Add the codec commands to the ``spectramesh`` sub-parsers."""
    from .cli import _add_read_options

    s = sub.add_parser("encode", help="compress an animation into a .smsh stream")
    s.add_argument("input")
    s.add_argument("-o", "--output", required=True, help="the .smsh file to write")
    s.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    s.add_argument("--clusters", type=int, metavar="J",
                   help="pose clusters (default: about one per 30 frames, at most 10)")
    s.add_argument("--bases", type=int, metavar="K",
                   help="manifold-harmonic bases per cluster (default: min(1000, V/3))")
    s.add_argument("--keyframe", choices=("medoid", "average"), default="medoid",
                   help="key-frame of a cluster: its medoid or the edge-space average")
    s.add_argument("--keyframe-bits", type=int, metavar="B",
                   help="quantisation bits of the key-frame positions (default 11)")
    s.add_argument("--coef-step", type=float, metavar="Q",
                   help="coefficient step relative to the key-frame's diagonal*sqrt(area) "
                   "(default 5e-5)")
    s.add_argument("--step-tilt", type=float, metavar="T",
                   help="growth of the step with frequency band (default 0)")
    _add_read_options(s)
    s.set_defaults(func=_cmd_encode)

    s = sub.add_parser("decode", help="decompress a .smsh stream")
    s.add_argument("input")
    s.add_argument("-o", "--output", required=True,
                   help="output animation (format by extension)")
    s.add_argument("-f", "--force", action="store_true", help="overwrite the output")
    s.add_argument("--frames", metavar="A:B",
                   help="decode only frames A..B-1 (Python slice syntax, e.g. 10:20, :5, -3:)")
    s.add_argument("--max-vertices", type=int, metavar="N",
                   help="refuse streams of more vertices (default 4194304)")
    s.add_argument("--max-memory", metavar="SIZE",
                   help="refuse streams whose decode would need more memory, e.g. 8G, "
                   "512M (default 4G; also bounds vertices x bases and frames x vertices)")
    s.add_argument("--no-limits", action="store_true",
                   help="no decoder limits at all (trusted streams only)")
    s.set_defaults(func=_cmd_decode)


def _read_stream(path: str) -> bytes:
    p = Path(path)
    if not p.exists():
        raise UnreadableFileError(f"{path}: no such file")
    try:
        return p.read_bytes()
    except OSError as exc:  # permission denied, an I/O error, a file that vanished
        raise fault_from_oserror(path, exc, "read") from None


def _parse_frames(text: str) -> slice:
    """``A:B`` (either side optional, negatives from the end) as a slice."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            i = int(parts[0])
            return slice(i, i + 1 if i != -1 else None)
        if len(parts) == 2:
            return slice(*(int(p) if p.strip() else None for p in parts))
    except ValueError:
        pass
    raise UsageError(f"--frames must look like A:B (e.g. 10:20), got {text!r}")


def _cmd_encode(args) -> int:
    from . import codec, io
    from .cli import _read_options
    from .io._atomic import check_output, write_bytes

    params = {"keyframe": args.keyframe}
    for name in ("clusters", "bases", "keyframe_bits", "coef_step", "step_tilt"):
        v = getattr(args, name)
        if v is not None:
            params[name] = v
    # Refuse early, before minutes of encoding, an output that exists or cannot be
    # written; the output file itself is created only when the stream is ready.
    check_output(args.output, force=args.force)
    t0 = time.perf_counter()
    anim = io.read(args.input, **_read_options(args))
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    stats: dict = {}
    data = codec.encode(anim, progress=not args.quiet, stats=stats, **params)
    t_enc = time.perf_counter() - t0
    write_bytes(args.output, data, force=args.force)
    if not args.quiet:
        bpvf = 8.0 * len(data) / (anim.n_frames * anim.n_vertices)
        print(f"{args.output}: {len(data)} bytes, {bpvf:.3f} bpvf, {stats['clusters']} "
              f"clusters x {max(stats['bases'])} bases, {anim.n_frames} frames x "
              f"{anim.n_vertices} vertices; encoded in {t_enc:.2f} s (read {t_read:.2f} s)",
              file=sys.stderr)
    return 0


def _cmd_decode(args) -> int:
    from . import codec, io
    from .codec.limits import DecodeLimits
    from .io._atomic import check_output

    limits = DecodeLimits.unlimited() if args.no_limits else None
    data = _read_stream(args.input)
    frames = _parse_frames(args.frames) if args.frames else None
    # Refuse an output that exists or cannot be written before decoding.
    check_output(args.output, force=args.force,
                 directory=io.format_of(args.output, for_writing=True) == "objseq")
    t0 = time.perf_counter()
    anim = codec.decode(data, frames=frames, progress=not args.quiet, limits=limits,
                        max_vertices=args.max_vertices, max_memory=args.max_memory)
    t_dec = time.perf_counter() - t0
    io.write(args.output, anim, force=args.force)
    if not args.quiet:
        bpvf = 8.0 * len(data) / (anim.n_frames * anim.n_vertices)
        print(f"{args.output}: {anim.n_frames} frames x {anim.n_vertices} vertices from "
              f"{len(data)} bytes ({bpvf:.3f} bpvf); decoded in {t_dec:.2f} s "
              f"({1000 * t_dec / anim.n_frames:.1f} ms/frame)", file=sys.stderr)
    return 0
