"""The golden cases: what :mod:`record` writes to ``manifest.json`` and ``test_golden.py``
recomputes and compares, exactly.

Every import of spectramesh the golden files make is in the block below, through names a
reorganisation is expected to keep: if a module moves, update its line here and nothing
else. Everything else is hashing and canonical JSON.

The manifest holds, per case, digests, not data: the sha256 of the stream ``encode()``
writes, of the decoded arrays (``float64``/``int64``, C order, with their shape and dtype)
and the canonical JSON of ``stream_info()``; for the frozen streams of
``tests/fixtures/*.smsh`` the same, without encoding.
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

# --- the only imports of spectramesh (one line each to update if modules move) ---------
from spectramesh import Animation
from spectramesh.codec import decode, decode_frames, encode, stream_info
from spectramesh.samples import datasets, synthetic

# ----------------------------------------------------------------------------------------

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "manifest.json"
FIXTURES = HERE.parent / "fixtures"

#: Version of the manifest's own layout (not of the codec's format).
MANIFEST_LAYOUT = 1


# --------------------------------------------------------------------------- inputs


def _walker(frames: int = 48) -> Animation:
    """A bumpy sphere that bends, twists and walks (the recipe of test_ratecontrol's
    ``walker``, copied so that the golden cases depend on no other test file)."""
    V, F = synthetic.bumpy_sphere(3)
    base = synthetic.bend_animation(V, F, frames=frames, amount=0.8)
    X = base.vertices.copy()
    t = np.linspace(0, 2 * np.pi, frames)
    w = 0.5 * (1.0 + np.tanh(3.0 * V[:, 2]))
    for i in range(frames):
        a = 0.4 * np.sin(t[i]) * w
        c, s = np.cos(a), np.sin(a)
        x, y = X[i, :, 0].copy(), X[i, :, 1].copy()
        X[i, :, 0], X[i, :, 1] = c * x - s * y, s * x + c * y
        X[i] += [0.05 * i, 0, 0.02 * np.sin(3 * t[i])]
    return Animation(X, F, fps=30.0, name="walker")


def _frozen() -> Animation:
    """The animation of the frozen streams (test_codec's ``frozen_animation``)."""
    V, F = synthetic.bumpy_sphere(2, seed=3)
    return synthetic.bend_animation(V, F, frames=10, seed=3)


def _refined() -> Animation:
    """test_ghost's ``refined``: a 162-vertex bending sphere, Loop-refined twice
    (2562 vertices, 12 frames), with detail."""
    V, F = synthetic.bumpy_sphere(2)
    coarse = synthetic.bend_animation(V, F, frames=12, amount=0.8)
    return datasets.refine(coarse, levels=2, detail=1.0)


#: The input animations, by name (made in code, deterministic).
ANIMATIONS = {"walker": _walker, "frozen": _frozen, "refined": _refined}


@functools.cache
def animation(name: str) -> Animation:
    """The input animation ``name`` (built once per process)."""
    return ANIMATIONS[name]()


# --------------------------------------------------------------------------- cases


@dataclass(frozen=True)
class Case:
    """One encode: ``encode(animation(anim), workers=w, **params)`` for each ``w``.

    With several worker counts the streams (and their decodes with the same worker
    counts) must be identical. ``frames``: a random-access selection (out of order, with
    a repeat) decoded with ``decode(frames=)`` and ``decode_frames(frames=)``.
    """

    name: str
    anim: str
    params: dict
    workers: tuple[int, ...] = (1,)
    frames: tuple[int, ...] | None = None
    note: str = field(default="", compare=False)


#: Random-access selections.
_RA48 = (30, 3, 17, 17, 0, 47)
_RA12 = (11, 2, 2, 0, 7)
_RA10 = (9, 2, 2, 0)

CASES = [
    # the default: no option, rate control at DEFAULT_TARGET_KG
    Case("default", "walker", {}, note="no option: rate control at the default KG"),
    # fixed settings alone: format 1.0's predictive coder
    Case("predictive_fixed", "walker", {"clusters": 3, "bases": 40}, workers=(1, 2),
         frames=_RA48),
    Case("predictive_tool", "walker",
         {"tool": "predictive", "clusters": 2, "bases": 60, "coef_step": 1e-4,
          "keyframe_bits": 12}),
    Case("predictive_options", "walker",
         {"clusters": 2, "bases": 50, "keyframe": "average", "mass": "barycentric",
          "step_tilt": 0.5, "rot_bits": 14, "trans_step": 2e-5}),
    Case("predictive_transfer_reimpose", "walker",
         {"clusters": 2, "bases": 40, "decoder": 3},
         note="decoder flags DEFORMATION_TRANSFER | REIMPOSE, no FRAME_CHOICE"),
    Case("predictive_lowpass", "walker", {"clusters": 2, "bases": 40, "decoder": 0},
         note="decoder flags NONE: low-pass reconstruction only"),
    # the trajectory tools
    Case("spectral_pca", "walker", {"tool": "spectral", "bases": 60}, workers=(1, 2),
         frames=_RA48),
    Case("spectral_pca_fixed", "walker",
         {"tool": "spectral", "clusters": 2, "bases": 40, "rank": 4, "layout": "trajectory"}),
    Case("vertex_pca", "walker", {"tool": "vertex"}, frames=_RA48),
    Case("vertex_pca_shape", "walker", {"tool": "vertex", "rank": 5, "layout": "shape"}),
    Case("vertex_pca_unaligned", "walker", {"tool": "vertex", "align": False,
                                            "pca_step": 1e-3}),
    # the three rate-control targets
    Case("target_kg", "walker", {"target_kg": 1.0}, workers=(1, 2), frames=_RA48),
    Case("target_bpvf", "walker", {"target_bpvf": 2.0}),
    Case("target_lr", "walker", {"target_lr": 0.003}),
    # the connectivity coder's own face order
    Case("any_face_order_vertex", "walker", {"tool": "vertex", "any_face_order": True}),
    Case("any_face_order_predictive", "walker",
         {"clusters": 2, "bases": 40, "any_face_order": True}),
    Case("any_face_order_target_kg", "walker", {"target_kg": 1.0, "any_face_order": True}),
    # the multi-resolution scheme, forced, on a datasets.refine mesh
    Case("ghost_vertex", "refined", {"ghost": 400, "tool": "vertex", "pca_step": 5e-4},
         frames=_RA12),
    Case("ghost_target_kg", "refined", {"ghost": 400, "target_kg": 1.5}, workers=(1, 2),
         frames=_RA12),
    Case("ghost_any_face_order", "refined",
         {"ghost": 400, "tool": "vertex", "pca_step": 5e-4, "any_face_order": True}),
    Case("ghost_default_size", "refined", {"ghost": True, "tool": "vertex"},
         note="ghost=True: a quarter of the vertices"),
    # the recipes of the frozen streams, with today's encoder
    Case("frozen_recipe_v1_0_bend", "frozen", {"clusters": 2, "bases": 40}, frames=_RA10),
    Case("frozen_recipe_v1_1_vertex_anyorder", "frozen",
         {"tool": "vertex", "any_face_order": True}),
    Case("frozen_recipe_v1_1_spectral", "frozen",
         {"tool": "spectral", "clusters": 2, "bases": 40}),
    Case("frozen_recipe_v1_1_auto", "frozen", {"target_kg": 1.0}),
]
CASE_NAMES = [c.name for c in CASES]
CASE_BY_NAME = {c.name: c for c in CASES}
assert len(CASE_BY_NAME) == len(CASES), "case names must be unique"


def fixture_paths() -> list[Path]:
    """The frozen streams, by name."""
    return sorted(FIXTURES.glob("*.smsh"))


FIXTURE_NAMES = [p.stem for p in fixture_paths()]
#: Random-access selection of the frozen streams (10 frames each).
FIXTURE_FRAMES = _RA10


# --------------------------------------------------------------------------- digests


def sha256(data) -> str:
    return hashlib.sha256(bytes(data)).hexdigest()


def array_digest(a, dtype) -> dict:
    """The dtype and shape of ``a`` and the sha256 of ``np.ascontiguousarray(a, dtype)``."""
    a = np.asarray(a)
    return {"dtype": str(a.dtype), "shape": [int(n) for n in a.shape],
            "sha256": sha256(np.ascontiguousarray(a, dtype=dtype).tobytes())}


def animation_digest(anim: Animation) -> dict:
    """Everything a decoded (or input) :class:`Animation` carries, as digests."""
    return {
        "vertices": array_digest(anim.vertices, np.float64),
        "faces": array_digest(anim.faces, np.int64),
        "times": None if anim.times is None else array_digest(anim.times, np.float64),
        "fps": None if anim.fps is None else float(anim.fps),
        "name": anim.name,
    }


def canonical(obj):
    """``obj`` made JSON-safe deterministically: numpy scalars as Python numbers, arrays
    and tuples as lists, keys as strings (json.dumps sorts them)."""
    if isinstance(obj, dict):
        return {str(k): canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return canonical(obj.tolist())
    if isinstance(obj, np.generic):
        return canonical(obj.item())
    if isinstance(obj, bytes | bytearray | memoryview):
        return {"sha256": sha256(obj), "bytes": len(bytes(obj))}
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"no canonical JSON for {type(obj).__name__}: {obj!r}")


def dumps(obj) -> str:
    """The canonical JSON text of ``obj`` (sorted keys; floats as repr, so exact)."""
    return json.dumps(canonical(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def info(data: bytes) -> dict:
    """Canonical ``stream_info(data)``. It has no wall-clock or machine-dependent field
    (``decode_cost`` is computed for one worker and the default limits, both fixed), so
    nothing is dropped."""
    return json.loads(dumps(stream_info(data)))


def _random_access(data: bytes, frames: tuple[int, ...]) -> dict:
    sel = list(frames)
    part = decode(data, frames=sel, workers=1)
    # decode_frames does not pin BLAS to one thread as decode's tasks do (run_tasks), and
    # its output depends on the thread count (vertex_pca: the last bits of some positions
    # differ between OPENBLAS_NUM_THREADS=1 and 2): pinned here, so that the manifest does
    # not depend on the machine's cores.
    with threadpool_limits(limits=1):
        streamed = list(decode_frames(data, frames=sel))
    return {
        "frames": sel,
        "decode": animation_digest(part),
        "decode_frames": {"indices": [int(i) for i, _ in streamed],
                          "vertices": array_digest(np.stack([x for _, x in streamed]),
                                                   np.float64)},
    }


def _encode(anim: Animation, case: Case, workers: int) -> bytes:
    # A missed target (or any other codec warning) fails the case: a golden case must not
    # sit on an edge where the encoder gives up.
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        return encode(anim, workers=workers, **case.params)


def compute_case(case: Case) -> dict:
    """The manifest entry of ``case``; raises AssertionError if worker counts disagree."""
    anim = animation(case.anim)
    streams = {w: _encode(anim, case, w) for w in case.workers}
    data = streams[case.workers[0]]
    for w, d in streams.items():
        assert d == data, (f"{case.name}: encode with workers={w} differs from "
                           f"workers={case.workers[0]}")
    decoded = {w: animation_digest(decode(data, workers=w)) for w in case.workers}
    for w, d in decoded.items():
        assert d == decoded[case.workers[0]], (
            f"{case.name}: decode with workers={w} differs from workers={case.workers[0]}")
    out = {
        "animation": case.anim,
        "params": canonical(case.params),
        "workers": list(case.workers),
        "bytes": len(data),
        "encode_sha256": sha256(data),
        "decoded": decoded[case.workers[0]],
        "stream_info": info(data),
    }
    if case.frames is not None:
        out["random_access"] = _random_access(data, case.frames)
    return json.loads(dumps(out))


def compute_fixture(name: str) -> dict:
    """The manifest entry of ``tests/fixtures/<name>.smsh``."""
    data = (FIXTURES / f"{name}.smsh").read_bytes()
    out = {
        "bytes": len(data),
        "stream_sha256": sha256(data),
        "decoded": animation_digest(decode(data, workers=1)),
        "stream_info": info(data),
        "random_access": _random_access(data, FIXTURE_FRAMES),
    }
    return json.loads(dumps(out))


def compute_input(name: str) -> dict:
    return json.loads(dumps(animation_digest(animation(name))))


def environment() -> dict:
    """What the manifest was recorded with (for information: not compared). The bytes
    are meant not to depend on it, but a different numpy, scipy or BLAS may round a
    factorisation differently; a failure message shows both."""
    import scipy
    from threadpoolctl import threadpool_info

    blas = sorted({(d.get("internal_api", ""), d.get("version") or "",
                    d.get("architecture") or "") for d in threadpool_info()
                   if d.get("user_api") == "blas"})
    return {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "machine": platform.machine(),
            "platform": sys.platform,
            "blas": [{"api": a, "version": v, "architecture": arch} for a, v, arch in blas]}


def diff(expected, got, path: str = "") -> list[str]:
    """The paths where two canonical JSON values differ (type included: 1 is not 1.0)."""
    if isinstance(expected, dict) and isinstance(got, dict):
        out = []
        for k in sorted(set(expected) | set(got)):
            p = f"{path}.{k}" if path else k
            if k not in expected:
                out.append(f"{p}: new, {json.dumps(got[k])[:200]}")
            elif k not in got:
                out.append(f"{p}: missing (was {json.dumps(expected[k])[:200]})")
            else:
                out += diff(expected[k], got[k], p)
        return out
    if isinstance(expected, list) and isinstance(got, list) and len(expected) == len(got):
        return [d for i, (a, b) in enumerate(zip(expected, got, strict=True))
                for d in diff(a, b, f"{path}[{i}]")]
    if json.dumps(expected) != json.dumps(got):
        return [f"{path}: {json.dumps(expected)[:200]} -> {json.dumps(got)[:200]}"]
    return []


def record() -> dict:
    """The whole manifest, recomputed."""
    out = {
        "layout": MANIFEST_LAYOUT,
        "about": "Golden manifest of spectramesh's codec: written by tests/golden/record.py, "
                 "checked by tests/test_golden.py. Regenerate only on a deliberate format "
                 "or behaviour change.",
        "inputs": {name: compute_input(name) for name in ANIMATIONS},
        "encode": {c.name: compute_case(c) for c in CASES},
        "fixtures": {name: compute_fixture(name) for name in FIXTURE_NAMES},
    }
    out["environment"] = environment()  # last: every library the codec loads is loaded
    return out


def manifest_text(manifest: dict) -> str:
    """The file's text: canonical JSON, indented, sorted keys, newline at the end."""
    return json.dumps(canonical(manifest), sort_keys=True, indent=1, allow_nan=False) + "\n"


def load_manifest() -> dict:
    return json.loads(MANIFEST.read_text())
