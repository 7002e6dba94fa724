// What the tests share: the corpus of web/tools/make_corpus.py (web/build/corpus/), the
// WebAssembly build (web/dist/, `make web`) and the tolerance of issue 22.
//
// Outside CI a missing build or corpus skips the tests that need it (with the command
// that makes it); under CI (the CI environment variable, as tests/test_htmlreport.py
// reads it) it is a failure.

import { existsSync, readFileSync } from 'node:fs';
import { fileURLToPath } from 'node:url';

export const WEB = fileURLToPath(new URL('..', import.meta.url));
export const CORPUS = fileURLToPath(new URL('../build/corpus/', import.meta.url));
export const WASM = fileURLToPath(new URL('../dist/smsh.wasm', import.meta.url));
export const IN_CI = Boolean(process.env.CI);
/** Of each frame's bounding-box diagonal (issue 22: float32 rounding). */
export const TOL = 1e-6;
/** The per-test hang guard (ms): a decode that never returns fails its test. */
export const TIMEOUT = 120_000;

const haveDist = existsSync(WASM) && existsSync(new URL('../dist/smsh.mjs', import.meta.url));
const haveCorpus = existsSync(`${CORPUS}manifest.json`);

function why(have, what) {
  if (have) return false;
  if (IN_CI) throw new Error(`${what} is absent in CI`);
  return `${what} is absent`;
}

/** The `skip` option of a test that needs web/dist (false when present). */
export const needsDist = why(haveDist, 'web/dist/smsh.wasm (`make web`)');
/** The `skip` option of a test that needs the corpus and web/dist. */
export const needsCorpus = needsDist ||
  why(haveCorpus, 'web/build/corpus (`make web-test` writes it with web/tools/make_corpus.py)');

/** @returns {{cases: any[], tolerance: number, accepted: Record<string, number>}} */
export function manifest() {
  if (!haveCorpus) return { cases: [], tolerance: TOL, accepted: {} };
  return JSON.parse(readFileSync(`${CORPUS}manifest.json`, 'utf8'));
}

/** The cases of one kind ("valid", "malformed", "limit"). */
export function cases(kind) {
  return manifest().cases.filter((c) => c.kind === kind);
}

/** @param {string} name a file of the corpus @returns {Uint8Array} */
export function bytes(name) {
  return new Uint8Array(readFileSync(`${CORPUS}${name}`));
}

/** The Python decoder's positions of a valid case (Float64Array, F * V * 3). */
export function reference(c) {
  const b = readFileSync(`${CORPUS}${c.f64}`);
  return new Float64Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
}

/** The Python decoder's faces of a valid case (Int32Array, 3 per face). */
export function referenceFaces(c) {
  const b = readFileSync(`${CORPUS}${c.faces}`);
  return new Int32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength));
}

/**
 * Frames `got` (count * V * 3, from frame `first` of `ref`) within `tol` of each frame's
 * bounding-box diagonal (of the reference); returns null or what is wrong.
 * @param {Float64Array} ref all frames of the reference
 * @param {Float32Array} got
 * @param {number} V
 * @param {number} first
 * @param {number} [tol]
 */
export function farFrom(ref, got, V, first, tol = TOL) {
  const per = V * 3;
  if (got.length % per !== 0) return `${got.length} values, not a multiple of ${per}`;
  const count = got.length / per;
  for (let i = 0; i < count; i++) {
    const base = (first + i) * per;
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    for (let v = 0; v < V; v++) {
      for (let c = 0; c < 3; c++) {
        const x = ref[base + 3 * v + c];
        if (x < lo[c]) lo[c] = x;
        if (x > hi[c]) hi[c] = x;
      }
    }
    const diag = Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
    if (!Number.isFinite(diag)) return `frame ${first + i}: the reference's diagonal is ${diag}`;
    let err = 0;
    for (let k = 0; k < per; k++) {
      const r = ref[base + k];
      // beyond float32's range (a damaged stream's huge positions): its rounding, +-Infinity
      if (!Number.isFinite(Math.fround(r)) && Number.isFinite(r)) {
        if (got[i * per + k] !== Math.fround(r)) return `frame ${first + i}: ${got[i * per + k]} for ${r}`;
        continue;
      }
      const d = Math.abs(got[i * per + k] - r);
      if (!(d <= err)) err = d;
      if (Number.isNaN(d)) break; // NaN fails the frame
    }
    if (!(err <= tol * Math.max(diag, 1e-300))) {
      return `frame ${first + i}: off by ${err.toExponential(3)}, diagonal ${diag.toExponential(3)} ` +
        `(${(err / diag).toExponential(2)} of it)`;
    }
  }
  return null;
}
