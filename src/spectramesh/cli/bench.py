"""``spectramesh bench rd INPUT... -o DIR [--quick] [--keep] [--codecs ...]``."""

from __future__ import annotations

import sys
import time

from ..baselines import CODEC_NAMES
from ..errors import UsageError
from .base import progress_enabled


def register(sub) -> None:
    """Add the ``bench`` command (with its ``rd`` subcommand) to the ``spectramesh`` parsers."""
    s = sub.add_parser("bench", help="benchmarks: rate-distortion sweeps against baselines")
    bsub = s.add_subparsers(dest="bench_command", metavar="BENCH", parser_class=type(s))
    s.set_defaults(func=lambda args: _missing(s))

    r = bsub.add_parser("rd", help="rate-distortion sweep of every codec on the inputs")
    r.add_argument("inputs", nargs="+", metavar="INPUT", help="animations to code")
    r.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder for rd.csv, bdrate.csv, the plots and meta.json")
    r.add_argument("--quick", action="store_true", help="three points per codec")
    r.add_argument("--keep", action="store_true",
                   help="keep the decoded outputs as .npz in DIR")
    r.add_argument("--codecs", nargs="+", metavar="NAME",
                   help=f"codecs to run (default all: {' '.join(CODEC_NAMES)}); commas work too")
    r.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="limit per point in seconds (default 3600)")
    r.add_argument("--budget", type=float, metavar="S",
                   help="estimated seconds per sequence for spectramesh's full sweep")
    r.set_defaults(func=_cmd_rd)


def _missing(parser) -> int:
    parser.print_help(sys.stderr)
    raise UsageError("bench: choose a benchmark (rd)")


def _cmd_rd(args) -> int:
    from ..bench.rd import read_rows, run_rd  # defers the codec (numpy/scipy): start-up

    codecs = None
    if args.codecs:
        codecs = [c for item in args.codecs for c in item.split(",") if c]
    quiet = bool(getattr(args, "quiet", False))
    t0 = time.perf_counter()
    path = run_rd(args.inputs, args.output, quick=args.quick, keep=args.keep, codecs=codecs,
                  progress=progress_enabled(args), timeout_s=args.timeout,
                  budget_s=args.budget)
    rows = read_rows(path)
    failed = [r for r in rows if r["error"]]
    if not quiet:
        print(f"{path}: {len(rows)} points ({len(failed)} failed) in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    for r in failed:
        print(f"spectramesh: {r['sequence']} {r['codec']} {r['params']}: {r['error']}",
              file=sys.stderr)
    return 1 if failed else 0
