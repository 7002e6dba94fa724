"""Write the rANS test vectors of the native decoder's tests (tests/data/entropy_*.bin).

Each vector is what ``spectramesh.coding.entropy.encode_bands`` writes for some bands,
beside a text file of the values: a line with the band count, then per band a line with
its value count and its values. Rerun (from the repository root) only to add vectors:

    PYTHONPATH=src .venv/bin/python native/tests/make_vectors.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spectramesh.coding.entropy import encode_bands

OUT = Path(__file__).resolve().parent / "data"


def cases() -> dict[str, list[np.ndarray]]:
    rng = np.random.default_rng(21)
    i64 = np.iinfo(np.int64)
    return {
        "constant": [np.full(17, -5)],
        "empty": [np.zeros(0, np.int64)],
        "small": [rng.integers(-3, 4, size=200)],
        "laplace": [np.rint(rng.laplace(0, 40, size=1000)).astype(np.int64)],
        "escapes": [np.array([0, 1, -1, 2048, -2049, 1 << 40, -(1 << 40), i64.max, i64.min,
                              0, 3, -3, 123456789, -987654321])],
        "mixed": [np.full(5, 7), rng.integers(-2, 3, size=50), np.zeros(0, np.int64),
                  np.rint(rng.normal(0, 3000, size=300)).astype(np.int64), np.array([9])],
        "labels": [np.repeat(np.arange(4), [10, 3, 20, 7])],
    }


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, bands in cases().items():
        bands = [np.asarray(b, dtype=np.int64) for b in bands]
        (OUT / f"entropy_{name}.bin").write_bytes(encode_bands(bands))
        lines = [str(len(bands))]
        lines += [" ".join([str(b.size)] + [str(int(v)) for v in b]) for b in bands]
        (OUT / f"entropy_{name}.txt").write_text("\n".join(lines) + "\n")
        print(name, (OUT / f"entropy_{name}.bin").stat().st_size, "bytes")


if __name__ == "__main__":
    main()
