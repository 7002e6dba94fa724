"""``spectramesh encode|decode --scheduler ADDRESS``: the clips as tasks of a Dask cluster,
``--resume``, and the table at the end of a run.

The records (``--json``), summary lines and exit codes are those of a local run
(:func:`spectramesh.cli.base.run_each`), with the worker that ran each clip added; the
work itself is :func:`spectramesh.distributed.run_clips`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UsageError
from .base import (
    STDIO,
    Job,
    Result,
    detail_lines,
    display_name,
    emit_record,
    progress_enabled,
    read_options,
    say,
)
from .records import decode_result, encode_result


def add_distributed_options(parser) -> None:
    """Add ``--scheduler``, ``--resume`` and ``--send-inputs`` to an encode/decode parser."""
    g = parser.add_argument_group("many clips, many machines (Dask; see docs/distributed.md)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the clips, and the clusters of long clips, as tasks of a Dask "
                   "cluster: a scheduler's address (tcp://host:8786, started with `dask "
                   "scheduler`) or its --scheduler-file, 'local' (one worker process per "
                   "core, started and stopped by this command) or 'local:N'")
    g.add_argument("--resume", action="store_true",
                   help="skip outputs that exist and verify (a stream: its header and "
                   "CRCs; an animation: its CRCs and counts); code the others again")
    g.add_argument("--send-inputs", action="store_true",
                   help="with --scheduler: send every input's bytes to the workers "
                   "(default: only those the workers do not see at the same path)")


def resumed(args, job: Job, command: str) -> tuple[Result | None, bool]:
    """For a local run: ``(Result, force)``. The Result (a skipped input) when ``--resume``
    finds the output finished; ``force`` True when an existing output that does not
    verify is to be replaced."""
    # defers the codec (numpy/scipy), which distributed imports: start-up
    from ..distributed.clips import finished, verify_animation, verify_stream

    force = bool(args.force)
    out = job.output
    if not getattr(args, "resume", False) or out in (None, STDIO) or not Path(out).exists():
        return None, force
    if command == "encode":
        verify = verify_stream
    else:
        def verify(o):
            return verify_animation(o, None if job.input == STDIO else job.input)
    why = finished(out, verify)
    if why is None:
        return Result({"skipped": True}, _skipped_line(job)), force
    say(args, f"spectramesh: {out} does not verify ({why}): {command} again")
    return None, True


def _skipped_line(job: Job) -> str:
    return (f"{display_name(job.input)} -> {display_name(job.output, output=True)}: "
            "finished, skipped (--resume)")


def _error_line(error: str, error_type: str, code: int, internal: bool, where: str | None):
    at = f"{where}: " if where else ""
    if internal:
        return (f"spectramesh: internal error: {at}{error_type}: {error} (run with --debug "
                "for the traceback)")
    return f"spectramesh: error: {at}{error}"


def _result_of(command: str, job: Job, r, params: dict | None) -> Result:
    """The record and summary line of a finished clip, as a local run writes them."""
    d = r.detail
    if command == "encode":
        counts = {k: d[k] for k in ("frames", "vertices", "faces", "input_bytes",
                                    "raw_bytes")}
        res = encode_result(job, counts, r.bytes, params or {}, d["stats"], d["times"],
                            d["quality"])
    else:
        counts = {k: d[k] for k in ("frames", "stream_frames", "vertices", "faces", "bytes",
                                    "output_bytes")}
        res = decode_result(job, counts, d["info"], d["times"], None)
    where = {"worker": r.worker, "cluster_workers": r.cluster_workers,
             "cluster_tasks": r.cluster_tasks, "sent": r.sent}
    res.record.update(where)
    res.line += f" on {r.worker.split('://', 1)[-1]}"
    if len(set(r.cluster_workers) - {r.worker}):
        res.line += f" (+{len(set(r.cluster_workers) - {r.worker})} for its clusters)"
    return res


def _decode_limits(args) -> dict:
    """The decoder limits the command line asked for (``decode --max-vertices``,
    ``--max-memory``, ``--no-limits``), as keywords of :func:`spectramesh.decode`."""
    from ..codec.limits import DecodeLimits  # defers the codec (numpy/scipy): start-up

    return {"limits": DecodeLimits.unlimited() if getattr(args, "no_limits", False) else None,
            "max_vertices": getattr(args, "max_vertices", None),
            "max_memory": getattr(args, "max_memory", None)}


def run_distributed(args, command: str, jobs: list[Job], *, params: dict | None = None,
                    quality: bool = False, frames=None) -> int:
    """Run ``command`` ("encode" or "decode") on every job as tasks of ``--scheduler``.

    Each clip is reported as it finishes (in input order), a failed one with its error
    while the others go on; a table closes the run. Returns the exit code of
    :func:`~spectramesh.cli.base.run_each`: 0, or the highest code of the failed inputs.
    """
    # defers the codec (numpy/scipy), which distributed imports: start-up
    from ..distributed.clips import connect, run_clips, summary_table

    if any(j.input == STDIO or j.output == STDIO for j in jobs):
        raise UsageError("--scheduler: stdin and stdout ('-') cannot go to workers; name "
                         "the input and output files")
    as_json = bool(args.json)
    codes: list[int] = []
    several = len(jobs) > 1

    def failed(job: Job, error: str, error_type: str, code: int, internal: bool,
               tb: str | None = None) -> None:
        where = job.input if several and job.input not in error else None
        if getattr(args, "debug", False) and tb:
            print(tb, file=sys.stderr)
        print(_error_line(error, error_type, code, internal, where), file=sys.stderr,
              flush=True)
        if as_json:
            emit_record({"command": command, "input": job.input, "output": job.output,
                         "ok": False, "error": error, "error_type": error_type,
                         "exit_code": code}, args.pretty)
        codes.append(code)

    for job in jobs:  # outputs that could not be named: known before any work
        if job.error is not None:
            e = job.error
            failed(job, str(e), type(e).__name__, e.exit_code, False)
    runnable = [j for j in jobs if j.error is None]
    by_key = {(j.input, j.output): j for j in runnable}

    def report(r) -> None:
        job = by_key[(r.input, r.output)]
        if r.note:
            say(args, f"spectramesh: {r.note}")
        if not r.ok:
            failed(job, r.error, r.error_type, r.exit_code,
                   bool(r.detail.get("internal")) if r.detail else False,
                   r.detail.get("traceback") if r.detail else None)
            return
        res = Result({"skipped": True}, _skipped_line(job)) if r.skipped else \
            _result_of(command, job, r, params)
        if as_json:
            emit_record({"command": command, "input": job.input, "output": job.output,
                         "ok": True, **res.record}, args.pretty)
        say(args, res.line)
        if getattr(args, "verbose", False):
            for line in detail_lines(res.record):
                say(args, line)

    results = []
    if runnable:
        with connect(args.scheduler) as client:
            info = client.scheduler_info()
            threads = sum(w.get("nthreads", 0) for w in info["workers"].values())
            n = len(runnable)
            say(args, f"spectramesh: {command}: {n} input{'s' * (n != 1)} on "
                f"{info.get('address', args.scheduler)} ({len(info['workers'])} workers, "
                f"{threads} threads)")
            results = run_clips(
                client, command, [(j.input, j.output) for j in runnable], params=params,
                read_options=read_options(args), quality=quality, frames=frames,
                force=args.force, resume=args.resume,
                send=True if args.send_inputs else None,
                progress=progress_enabled(args), on_result=report,
                limits=_decode_limits(args) if command == "decode" else None)
    if results and not getattr(args, "quiet", False):
        for line in summary_table(results):
            say(args, line)
    if several and codes:
        say(args, f"spectramesh: {command}: {len(codes)} of {len(jobs)} inputs failed")
    return max(codes, default=0)
