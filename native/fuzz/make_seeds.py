"""Write small valid streams for the libFuzzer target's seed corpus (native/fuzz/seeds/).

Beside tests/fuzz/corpus, tests/fuzz/crashes and tests/fixtures (which `make native-fuzz`
also reads), streams of every coding tool and layout, both connectivity methods
(`any_face_order`), ISOLATED and METADATA, several clusters and the ghost scheme:
spectramesh.fuzz.seed_streams() plus a few more. Run again when the format changes:

    PYTHONPATH=src .venv/bin/python native/fuzz/make_seeds.py
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

import spectramesh
from spectramesh.animation import Animation
from spectramesh.fuzz.stream import seed_streams
from spectramesh.samples import synthetic
from spectramesh.samples.datasets import refine

HERE = Path(__file__).parent / "seeds"


def extra() -> dict[str, bytes]:
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        V, F = synthetic.bumpy_sphere(1, seed=7)
        a = synthetic.bend_animation(V, F, frames=6, seed=7)
        for tool in ("predictive", "spectral", "vertex", "auto"):
            extra = {"bases": 10} if tool != "vertex" else {}
            out[f"anyorder_{tool}"] = spectramesh.encode(
                a, clusters=2, tool=tool, any_face_order=True, workers=1, **extra)
        V, F = synthetic.icosphere(1)
        V = np.vstack([V, [[3.0, 0.0, 0.0], [0.0, 3.0, 0.0]]])
        b = synthetic.bend_animation(V, F, frames=4, seed=8)
        b = Animation(b.vertices, b.faces, times=np.arange(4) / 30.0, name="iso")
        out["isolated_anyorder"] = spectramesh.encode(b, clusters=1, bases=8,
                                                      any_face_order=True, workers=1)
        V, F = synthetic.icosphere(2)
        fine = refine(synthetic.bend_animation(V, F, frames=3, seed=9), levels=1, detail=1.0)
        out["ghost_predictive"] = spectramesh.encode(fine, ghost=120, bases=12, workers=1)
        out["ghost_spectral"] = spectramesh.encode(fine, ghost=120, tool="spectral",
                                                   bases=12, rank=2, workers=1)
    return out


def main() -> int:
    HERE.mkdir(parents=True, exist_ok=True)
    for old in HERE.glob("*.smsh"):
        old.unlink()
    streams = {f"seed{i}": s for i, s in enumerate(seed_streams())}
    streams.update(extra())
    for name, data in streams.items():
        spectramesh.decode(data, workers=1)  # every seed must be valid
        (HERE / f"{name}.smsh").write_bytes(data)
        print(f"{name}.smsh: {len(data)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
