"""``spectramesh encode`` and ``spectramesh decode``: zstd's conventions.

``-o`` is optional for one input (``walk.npz`` -> ``walk.smsh`` -> ``walk.npz``, beside
the input); ``-`` is stdin or stdout; several inputs go in one call (into ``-o DIR/``
or beside each input), each reported, one failure not stopping the rest. Nothing is
overwritten without ``-f``. ``--json`` prints one JSON object per input.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from .. import io
from ..codec.defaults import DEFAULT_MAX_KG, DEFAULT_TARGET_KG
from ..errors import UsageError
from ..io import FILE_SUFFIXES, animation_stem
from ..runtime.files import atomic_path, write_bytes
from .base import (
    PIPE_FORMATS,
    STDIO,
    Job,
    Progress,
    Result,
    add_json_option,
    add_read_options,
    check_pipe_format,
    check_stdout,
    display_name,
    output_plan,
    read_animation,
    read_input_bytes,
    read_options,
    refuse_existing,
    run_each,
    say,
    timed,
    write_animation,
    write_output_bytes,
)
from .distributed import add_distributed_options, resumed, run_distributed
from .records import decode_result, encode_result, plan_text

#: Extensions ``decode --format`` accepts (formats written to one file).
DECODE_FORMATS = tuple(s.name for s in FILE_SUFFIXES if s.listed and s.one_file)
#: ``decode --engine`` (``spectramesh.codec.api.ENGINES``, not imported here: start-up).
DECODE_ENGINES = ("auto", "python", "native")

# ``plan_text`` is imported above for the callers that take it from here.
__all__ = ["DECODE_ENGINES", "DECODE_FORMATS", "plan_text", "register"]


def _add_output_options(s, output_help: str) -> None:
    s.add_argument("-o", "--output", metavar="PATH", help=output_help)
    s.add_argument("-f", "--force", action="store_true", help="overwrite existing outputs")
    add_json_option(s)
    add_distributed_options(s)


def register(sub) -> None:
    """Add the codec commands to the ``spectramesh`` sub-parsers."""
    s = sub.add_parser(
        "encode", help="compress animations into .smsh streams",
        description="Compress each INPUT into a .smsh stream: walk.npz -> walk.smsh beside "
        "it, or as -o says. '-' reads stdin (format from --format, default npz) and writes "
        "stdout.")
    s.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="animation file, OBJ folder, glob or archive; '-' for stdin")
    _add_output_options(s, "output file ('-' for stdout), or a folder to write into "
                           "(several inputs, a name ending in /, an existing folder); "
                           "default: INPUT's name with .smsh, beside it")
    s.add_argument("--format", choices=PIPE_FORMATS, metavar="EXT",
                   help="format of the animation on stdin (default npz): "
                   + ", ".join(PIPE_FORMATS))
    s.add_argument("--quality", action=argparse.BooleanOptionalAction, default=None,
                   help="decode the stream and report KG, LR, STED against the input "
                   "(default: with --json)")
    t = s.add_argument_group(
        "rate control (one target; without any option the encoder aims at KG "
        f"{DEFAULT_TARGET_KG} %)")
    t.add_argument("--target-kg", type=float, metavar="X",
                   help="the largest Karni-Gotsman error, in %%: the smallest stream that "
                   "reaches it")
    t.add_argument("--target-bpvf", type=float, metavar="Y",
                   help="the largest size, in bits per vertex per frame (whole file): the "
                   "lowest KG that fits (no stream the search saw is smaller and better)")
    t.add_argument("--target-lr-rel", type=float, metavar="Z",
                   help="the largest relative local-rigidity error LR_rel, in %%: the "
                   "1-ring LR over the original's own edge energy (scale-free); the "
                   "smallest stream that reaches it with KG within --max-kg")
    t.add_argument("--max-kg", type=float, metavar="X",
                   help="with --target-lr-rel or --target-lr: the largest KG error, in "
                   f"%%, the stream may have (default {DEFAULT_MAX_KG})")
    t.add_argument("--target-lr", type=float, metavar="Z",
                   help="deprecated: the largest LR in absolute units (length squared: "
                   "depends on the mesh's scale); use --target-lr-rel")
    g = s.add_argument_group(
        "codec parameters (fixed settings: without a target and without --tool they give "
        "format 1.0's predictive coder)")
    g.add_argument("--tool", choices=("auto", "predictive", "spectral", "vertex"),
                   default="auto",
                   help="coding tool: predictive spectral coefficients (format 1.0), "
                   "trajectory PCA of spectral coefficients with deformation transfer, or "
                   "trajectory PCA of vertex positions (default: chosen)")
    g.add_argument("--any-face-order", action="store_true",
                   help="code the faces in the coder's own order (2-4x smaller "
                   "connectivity; faces may come back reordered and rotated, the vertex "
                   "order stays exact)")
    g.add_argument("--rank", type=int, metavar="R",
                   help="temporal components of the trajectory tools (default: chosen)")
    g.add_argument("--pca-step", type=float, metavar="S",
                   help="step of the trajectory tools relative to the bounding-box "
                   "diagonal (default 2e-3)")
    g.add_argument("--clusters", type=int, metavar="J",
                   help="pose clusters (default: about one per 30 frames, at most 10)")
    g.add_argument("--bases", type=int, metavar="K",
                   help="manifold-harmonic bases per cluster (default: min(1000, V/3))")
    g.add_argument("--keyframe", choices=("medoid", "average"), default="medoid",
                   help="key-frame of a cluster: its medoid or the edge-space average")
    g.add_argument("--keyframe-bits", type=int, metavar="B",
                   help="quantisation bits of the key-frame positions (default 11)")
    g.add_argument("--coef-step", type=float, metavar="Q",
                   help="coefficient step relative to the key-frame's diagonal*sqrt(area) "
                   "(default 5e-5)")
    g.add_argument("--step-tilt", type=float, metavar="T",
                   help="growth of the step with frequency band (default 0)")
    g.add_argument("--ghost", type=int, nargs="?", const=-1, metavar="N",
                   help="multi-resolution scheme: code a decimated ghost of about N "
                   "vertices (default 10000, a quarter of smaller meshes) and restore the "
                   "detail from full-resolution "
                   "key-frames; automatic above 60000 vertices")
    g.add_argument("--no-ghost", dest="ghost", action="store_const", const=0,
                   help="never use the multi-resolution scheme")
    add_read_options(s, "reading the input")
    s.set_defaults(func=_cmd_encode)

    s = sub.add_parser(
        "decode", help="decompress .smsh streams",
        description="Decompress each INPUT .smsh stream: walk.smsh -> walk.npz beside it "
        "(--format for another format), or as -o says. '-' reads stdin and writes stdout.")
    s.add_argument("inputs", nargs="+", metavar="INPUT", help=".smsh stream; '-' for stdin")
    _add_output_options(s, "output animation, format by extension ('-' for stdout, a "
                           "new name without extension for an OBJ folder), or a folder to "
                           "write into (several inputs, a name ending in /, an existing "
                           "folder); default: INPUT's name with the --format extension")
    s.add_argument("--format", choices=DECODE_FORMATS, metavar="EXT",
                   help="format of outputs that -o does not name (stdout, default names): "
                   + ", ".join(DECODE_FORMATS) + " (default npz)")
    s.add_argument("--frames", metavar="A:B",
                   help="decode only frames A..B-1 (Python slice syntax, e.g. 10:20, :5, -3:)")
    s.add_argument("--max-vertices", type=int, metavar="N",
                   help="refuse streams of more vertices (default 4194304)")
    s.add_argument("--max-memory", metavar="SIZE",
                   help="refuse streams whose decode would need more memory, e.g. 8G, "
                   "512M (default 4G; also bounds vertices x bases and frames x vertices)")
    s.add_argument("--no-limits", action="store_true",
                   help="no decoder limits at all (trusted streams only)")
    s.add_argument("--engine", choices=DECODE_ENGINES, default="auto",
                   help="the decoder: native is libsmsh (native/, `make native`: the same "
                   "faces, positions within 1e-6 of the bounding-box diagonal, several "
                   "times faster), python this package's; auto (default) native when "
                   "libsmsh is found (SPECTRAMESH_LIBSMSH, native/build), else python")
    s.add_argument("--original", metavar="FILE",
                   help="the animation that was encoded: report KG, LR, STED against it")
    s.add_argument("--embed-stream", action="store_true",
                   help="with a .glb/.gltf output: write the decoded first frame as a plain "
                   "mesh and the stream itself in a buffer view (the SMSH_vertex_animation "
                   "extension, docs/gltf-extension.md), which the three.js plugin plays "
                   "(docs/web.md); viewers without it show that rest pose")
    add_read_options(s, "reading --original")
    s.set_defaults(func=_cmd_decode)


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


def _check_json_and_stdout(args, jobs: list[Job]) -> None:
    if args.json and any(j.output == STDIO for j in jobs):
        raise UsageError("--json prints on stdout, which -o - (or stdin's output) already "
                         "uses: name an output file")


# --------------------------------------------------------------------------- encode


def _encode_name(path: str) -> str:
    if any(c in path for c in "*?["):
        raise UsageError(f"{path}: a glob has no default output name; give -o FILE")
    return animation_stem(path) + ".smsh"


def _encode_params(args) -> dict:
    params = {"keyframe": args.keyframe, "tool": args.tool}
    if args.any_face_order:
        params["any_face_order"] = True
    for name in ("clusters", "bases", "keyframe_bits", "coef_step", "step_tilt", "rank",
                 "pca_step", "target_kg", "target_bpvf", "target_lr", "target_lr_rel",
                 "max_kg"):
        v = getattr(args, name)
        if v is not None:
            params[name] = v
    ghost = getattr(args, "ghost", None)
    if ghost is not None:
        params["ghost"] = True if ghost == -1 else ghost
    return params


def _cmd_encode(args) -> int:
    if args.format and STDIO not in args.inputs:
        raise UsageError("--format gives the format of stdin ('-'); a file's format is "
                         "its extension")
    jobs = output_plan(args.inputs, args.output, _encode_name)
    _check_json_and_stdout(args, jobs)
    params = _encode_params(args)
    from ..codec import EncodeParams  # defers the codec (numpy/scipy): start-up

    EncodeParams(**params).check()  # a bad setting is one usage error, not one per input
    if args.target_lr is not None:
        say(args, "spectramesh encode: --target-lr (absolute LR, units of length squared) "
            "is deprecated; --target-lr-rel takes the scale-free LR_rel in %")
    quality = args.quality if args.quality is not None else args.json

    if args.scheduler:
        return run_distributed(args, "encode", jobs, params=params, quality=quality)

    def encode_one(job: Job, progress: Progress) -> Result:
        return _encode_one(args, job, progress, params, quality)

    return run_each(args, "encode", jobs, encode_one)


def _encode_one(args, job: Job, progress: Progress, params: dict, quality: bool) -> Result:
    from .. import codec  # defers the codec (numpy/scipy): start-up
    from ..metrics.quality import clip_quality  # defers scipy: start-up

    out = job.output
    times: dict = {}
    t_start = time.perf_counter()
    skip, force = resumed(args, job, "encode")
    if skip is not None:
        return skip
    if out == STDIO:
        check_stdout()
    else:
        refuse_existing(out, force)  # before minutes of encoding
    with progress.step("read"), timed(times, "read_s"):
        anim, input_bytes = read_animation(job.input, args.format, **read_options(args))
    stats: dict = {}
    q = None

    def work() -> bytes:
        nonlocal q
        with progress.step("encode"), timed(times, "encode_s"):
            data = codec.encode(anim, progress=progress.bar, stats=stats, **params)
        if quality:
            with progress.step("quality"), timed(times, "quality_s"):
                back = codec.decode(data, progress=progress.bar)
                q = clip_quality(anim, back, len(data))
        return data

    data = work()
    with progress.step("write"), timed(times, "write_s"):
        if out == STDIO:
            write_output_bytes(data)
        else:
            # Created only now that the stream is ready, unnamed until complete: a
            # killed encode leaves nothing in the output folder.
            write_bytes(out, data, force=force)
    times["total_s"] = time.perf_counter() - t_start
    counts = {"frames": anim.n_frames, "vertices": anim.n_vertices, "faces": anim.n_faces,
              "input_bytes": input_bytes,
              "raw_bytes": int(anim.vertices.size * 4 + anim.faces.size * 4)}
    return encode_result(job, counts, len(data), params, stats, times, q)


# --------------------------------------------------------------------------- decode


def _decode_name(fmt: str):
    def name(path: str) -> str:
        if not path.lower().endswith(".smsh") or len(path) <= 5:
            raise UsageError(f"{path}: not a .smsh name, so no default output name; "
                             "give -o FILE")
        return Path(path).name[:-5] + "." + fmt
    return name


def _streamed_format(path: str) -> str | None:
    """The output format when ``path`` names one written frame by frame as the frames are
    decoded (point caches, ``.npz``, OBJ folders), else None (written whole)."""
    fmt = io.format_of(path, for_writing=True)
    return fmt if fmt in ("pc2", "mdd", "npz", "objseq") else None


class _Decoded:
    """What the summary needs of an animation that went to disk frame by frame."""

    def __init__(self, n_frames: int, n_vertices: int, n_faces: int):
        self.n_frames, self.n_vertices, self.n_faces = n_frames, n_vertices, n_faces


def _decode_streamed(data: bytes, out: str, kind: str, frames, info: dict, force: bool,
                     lim_kw: dict, engine: str = "python", progress=False):
    """Decode ``data`` straight into a PC2/MDD/NPZ file or an OBJ folder (atomically:
    nothing is named until it is complete); return a summary of the animation written and
    the bytes written. Memory holds one cluster's state and one frame."""
    import numpy as np  # defers numpy: start-up

    from ..codec import decode_frames, frame_selection, stream_faces  # defers the codec
    from ..io.npz import NpzWriter  # defers numpy: start-up
    from ..io.obj import ObjSequenceWriter  # defers numpy: start-up
    from ..io.pointcache import PC2_DEFAULT_FPS, CacheWriter  # defers numpy: start-up

    n = int(info["frames"])
    sel = frame_selection(frames, n)
    if sel.size == 0:
        raise UsageError("no frame selected")
    n_vertices = int(info["vertices"])
    all_times = _stream_times(data)
    if kind in ("pc2", "mdd"):
        fps = info.get("fps") or PC2_DEFAULT_FPS
        t = (all_times if all_times is not None else np.arange(n) / fps)[sel]
    else:
        fps = info.get("fps") or None
        t = all_times[sel] if all_times is not None else None
    faces = None if kind in ("pc2", "mdd") else stream_faces(data, **lim_kw)
    with atomic_path(out, force=force, unnamed=kind != "objseq",
                     directory=kind == "objseq") as tmp:
        if kind == "objseq":
            w = ObjSequenceWriter(tmp, sel.size, faces)
            fh = None
        else:
            fh = open(tmp, "wb")
            w = (CacheWriter(fh, kind, sel.size, n_vertices, t, fps) if faces is None else
                 NpzWriter(fh, sel.size, n_vertices, faces, times=t, fps=fps,
                           name=info.get("name")))
        bar = progress("decode", sel.size, "frame") if progress else None
        try:
            try:
                for _, X in decode_frames(data, sel, engine=engine, **lim_kw):
                    w.write(X)
                    if bar:
                        bar.update()
                w.close()
            except BaseException:
                w.abort()
                raise
            if fh is not None:
                fh.flush()
                size = fh.tell()
            else:
                size = sum(f.stat().st_size for f in Path(tmp).iterdir())
        finally:
            if bar:
                bar.close()
            if fh is not None:
                fh.close()
    return _Decoded(sel.size, n_vertices, int(info["faces"])), size


def _stream_times(data: bytes):
    """The frame times a stream carries (METADATA), or None."""
    from ..codec.decoder import ParsedStream  # defers the codec (numpy/scipy): start-up
    from ..codec.ghost import GhostDecoder, is_ghost_stream  # defers the codec: start-up

    s = GhostDecoder(data).inner if is_ghost_stream(data) else ParsedStream(data)
    return s.times


def _cmd_decode(args) -> int:
    fmt = args.format or "npz"
    jobs = output_plan(args.inputs, args.output, _decode_name(fmt))
    _check_json_and_stdout(args, jobs)
    if any(j.output == STDIO for j in jobs):
        check_pipe_format(fmt, "the output")
    named = [j.output for j in jobs if j.output == args.output and j.output != STDIO]
    if args.format and named and (io.format_of(named[0], for_writing=True)
                                  != io.format_of(f"x.{fmt}", for_writing=True)):
        raise UsageError(f"--format {fmt} contradicts the output name {named[0]}")
    frames = _parse_frames(args.frames) if args.frames else None
    if args.embed_stream:
        _check_embed_stream(args, jobs, fmt)
    if args.scheduler:
        if args.original:
            raise UsageError("--original with --scheduler: measure the quality with a local "
                             "decode (or encode --quality, which measures on the workers)")
        if args.engine == "native":
            raise UsageError("--engine native with --scheduler: the Dask workers decode "
                             "with the Python decoder")
        return run_distributed(args, "decode", jobs, frames=frames)
    from ..codec.api import resolve_engine  # defers the codec (numpy/scipy): start-up

    engine = resolve_engine(args.engine)  # once, before any input: native missing is usage
    originals: dict = {}

    def decode_one(job: Job, progress: Progress) -> Result:
        if args.original and "anim" not in originals:
            with progress.step("read original"):
                originals["anim"] = io.read(args.original, **read_options(args))
        return _decode_one(args, job, progress, fmt, frames, originals.get("anim"), engine)

    return run_each(args, "decode", jobs, decode_one)


def _check_embed_stream(args, jobs: list[Job], fmt: str) -> None:
    """``--embed-stream``: glTF outputs only, the whole stream (no --frames), here."""
    for j in jobs:
        out_fmt = fmt if j.output == STDIO else io.format_of(j.output, for_writing=True)
        if out_fmt not in ("glb", "gltf"):
            raise UsageError(f"--embed-stream writes glTF (.glb, .gltf), not {out_fmt}: "
                             f"{display_name(j.output, output=True)}")
    for flag, given in (("--frames", args.frames), ("--original", args.original),
                        ("--scheduler", args.scheduler)):
        if given:
            raise UsageError(f"--embed-stream with {flag}: the glb carries the whole stream "
                             "and its first frame")


def _decode_one(args, job: Job, progress: Progress, fmt: str, frames: slice | None,
                original, engine: str = "python") -> Result:
    from .. import codec  # defers the codec (numpy/scipy): start-up
    from ..animation import Animation  # defers numpy: start-up
    from ..codec.limits import DecodeLimits  # defers the codec: start-up
    from ..metrics.quality import clip_quality  # defers scipy: start-up

    out = job.output
    times: dict = {}
    t_start = time.perf_counter()
    skip, force = resumed(args, job, "decode")
    if skip is not None:
        return skip
    if out == STDIO:
        check_stdout()
    else:  # before the decode, not after
        refuse_existing(out, force,
                        directory=io.format_of(out, for_writing=True) == "objseq")
    with progress.step("read"), timed(times, "read_s"):
        data = read_input_bytes(job.input)
    limits = DecodeLimits.unlimited() if args.no_limits else None
    lim_kw = {"limits": limits, "max_vertices": args.max_vertices,
              "max_memory": args.max_memory}
    info = codec.stream_info(data)
    q = None
    if args.embed_stream:
        # the rest pose (frame 0) as the plain mesh, the stream beside it
        with progress.step("decode"), timed(times, "decode_s"):
            anim = codec.decode(data, frames=slice(0, 1), engine=engine, **lim_kw)
        with progress.step("write"), timed(times, "write_s"):
            out_bytes = write_animation(out, anim, fmt, force=force, embed_stream=data)
    elif original is None and out != STDIO and _streamed_format(out) is not None:
        # written frame by frame as the frames are decoded: never held whole
        with progress.step("decode"), timed(times, "decode_s"):
            anim, out_bytes = _decode_streamed(data, out, _streamed_format(out), frames,
                                               info, force, lim_kw, engine, progress.bar)
    else:
        with progress.step("decode"), timed(times, "decode_s"):
            anim = codec.decode(data, frames=frames, progress=progress.bar, engine=engine,
                                **lim_kw)
        if original is not None:
            with progress.step("quality"), timed(times, "quality_s"):
                sel = original.vertices if frames is None else original.vertices[frames]
                q = clip_quality(Animation(sel, original.faces), anim, len(data))
        with progress.step("write"), timed(times, "write_s"):
            out_bytes = write_animation(out, anim, fmt, force=force)
    times["ms_per_frame"] = 1000.0 * times["decode_s"] / anim.n_frames
    times["total_s"] = time.perf_counter() - t_start
    counts = {"frames": anim.n_frames, "stream_frames": info["frames"],
              "vertices": anim.n_vertices, "faces": anim.n_faces, "bytes": len(data),
              "output_bytes": out_bytes, "engine": engine}
    return decode_result(job, counts, info, times, q)
