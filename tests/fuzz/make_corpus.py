"""Write the fuzz corpus: small valid streams that exercise most of the format.

Run again whenever the stream format changes (seeds of an older layout still work as
fuzz inputs, but stop at the first payload that changed):

    .venv/bin/python tests/fuzz/make_corpus.py
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

import spectramesh
from spectramesh.animation import Animation
from spectramesh.codec.params import DecoderFlags
from spectramesh.fuzz.stream import seed_streams
from spectramesh.samples import synthetic

HERE = Path(__file__).parent / "corpus"


def extra_streams() -> dict[str, bytes]:
    """Seeds beyond :func:`spectramesh.fuzz.seed_streams`: more clusters, a torus, two
    components, one frame, fine key-frame bits, the mesh of one triangle."""
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        V, F = synthetic.torus(10, 6)
        out["torus_5clusters"] = spectramesh.encode(
            synthetic.bend_animation(V, F, frames=15, seed=4), clusters=5, bases=20, workers=1)
        V1, F1 = synthetic.icosphere(1)
        V = np.vstack([V1, V1 * 0.3 + [2.0, 0, 0]])
        F = np.vstack([F1, F1 + len(V1)])
        out["two_components"] = spectramesh.encode(
            synthetic.bend_animation(V, F, frames=4), clusters=1, bases=16, workers=1)
        V, F = synthetic.bumpy_sphere(1, seed=5)
        a = synthetic.bend_animation(V, F, frames=1)
        out["one_frame"] = spectramesh.encode(a, clusters=1, bases=10, workers=1)
        out["keyframe_bits_20"] = spectramesh.encode(
            synthetic.bend_animation(V, F, frames=5), clusters=1, bases=10, keyframe_bits=20,
            workers=1, decoder=DecoderFlags.DEFORMATION_TRANSFER)
        tri = Animation(np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]] * 3)
                        + np.arange(3)[:, None, None] * 0.1, np.array([[0, 1, 2]]))
        out["one_triangle"] = spectramesh.encode(tri, clusters=1, bases=3, workers=1)
    return out


def main() -> int:
    HERE.mkdir(parents=True, exist_ok=True)
    for old in HERE.glob("*.smsh"):
        old.unlink()
    streams = {f"seed{i}": s for i, s in enumerate(seed_streams())}
    streams.update(extra_streams())
    for name, data in streams.items():
        spectramesh.decode(data, workers=1)  # every seed must be valid
        (HERE / f"{name}.smsh").write_bytes(data)
        print(f"{name}.smsh: {len(data)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
