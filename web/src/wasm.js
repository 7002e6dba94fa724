/**
 * libsmsh in WebAssembly: loading the module and a handle on one stream.
 *
 * `make web` builds `../dist/smsh.mjs` (emscripten's ES module) and `../dist/smsh.wasm`;
 * this module wraps its C API (`native/include/smsh.h`, every function exported as
 * `Module._smsh_*`) in {@link SmshStream}, and turns every failing status into an
 * {@link SmshError} carrying the decoder's one-line message and the Python class name of
 * the status ("CorruptStreamError", "DecodeLimitError", ...).
 *
 * @module spectramesh-web/wasm
 */

import createSmsh from '../dist/smsh.mjs';

/** Where `make web` puts the binary, beside the ES module. */
const DEFAULT_WASM_URL = new URL('../dist/smsh.wasm', import.meta.url);

const IS_NODE = typeof process === 'object' && process !== null &&
  typeof process.versions === 'object' && process.versions !== null &&
  typeof process.versions.node === 'string';

/**
 * The status codes of `smsh.h` (fixed forever), by name.
 * @type {Readonly<Record<string, number>>}
 */
export const Status = Object.freeze({
  OK: 0,
  TRUNCATED: 1,
  BAD_MAGIC: 2,
  UNSUPPORTED_VERSION: 3,
  CHECKSUM: 4,
  CORRUPT: 5,
  TRAILING_BYTES: 6,
  DECODE_LIMIT: 7,
  INVALID_ARGUMENT: 8,
  OUT_OF_MEMORY: 9,
  INTERNAL: 10,
});

/** The Python class of each status (what `smsh_status_name` returns). */
const KIND = ['OK', 'TruncatedStreamError', 'BadMagicError', 'UnsupportedVersionError',
  'ChecksumError', 'CorruptStreamError', 'TrailingBytesError', 'DecodeLimitError',
  'UsageError', 'MemoryError', 'InternalError'];

/**
 * A failure of the decoder: a defect of the stream, a limit, a caller's mistake.
 *
 * `message` is libsmsh's one-line message (it names the field, the section and the byte
 * offset, as `spectramesh decode` does), `status` the `smsh_status` code and `kind` the
 * Python class of the same failure (`spectramesh.errors`: "TruncatedStreamError",
 * "BadMagicError", "UnsupportedVersionError", "ChecksumError", "CorruptStreamError",
 * "TrailingBytesError", "DecodeLimitError"; "UsageError" for a bad argument,
 * "MemoryError", "InternalError").
 */
export class SmshError extends Error {
  /**
   * @param {number} status an `smsh_status` code
   * @param {string} kind the Python class name of the status
   * @param {string} message the one-line message
   */
  constructor(status, kind, message) {
    super(message);
    this.name = 'SmshError';
    /** @type {number} */
    this.status = status;
    /** @type {string} */
    this.kind = kind;
  }

  /**
   * An error of a status with a message (kind from the status).
   * @param {number} status
   * @param {string} message
   * @returns {SmshError}
   */
  static of(status, message) {
    return new SmshError(status, KIND[status] ?? 'InternalError', message);
  }
}

/** @param {string} message */
function usage(message) {
  return SmshError.of(Status.INVALID_ARGUMENT, message);
}

/** @type {Map<unknown, Promise<any>>} */
const cache = new Map();

/**
 * Load (once per argument) the WebAssembly decoder.
 *
 * - `wasmBinary`: the bytes of `smsh.wasm` (ArrayBuffer or a view); nothing is fetched.
 * - `wasmURL`: where `smsh.wasm` is (resolved against the page; a `file:` URL is read
 *   with `node:fs` under Node).
 * - neither: `../dist/smsh.wasm` beside this package's `dist/smsh.mjs` (fetched in a page,
 *   read from disk under Node).
 *
 * The promise is cached per `wasmBinary` object or `wasmURL` string (a failed load is
 * forgotten, so that it can be retried). It rejects with an {@link SmshError} of kind
 * "InternalError" when the binary cannot be fetched or instantiated.
 *
 * @param {{wasmBinary?: ArrayBuffer|ArrayBufferView, wasmURL?: string|URL}} [options]
 * @returns {Promise<object>} the emscripten module (`_smsh_*`, `_malloc`, `_free`, `HEAPU8`...)
 */
export function loadSmsh({ wasmBinary, wasmURL } = {}) {
  const key = wasmBinary ?? (wasmURL !== undefined && wasmURL !== null ? String(wasmURL) : '');
  let p = cache.get(key);
  if (!p) {
    p = instantiate(wasmBinary, wasmURL);
    cache.set(key, p);
    p.catch(() => cache.delete(key));
  }
  return p;
}

/**
 * @param {ArrayBuffer|ArrayBufferView|undefined} wasmBinary
 * @param {string|URL|undefined|null} wasmURL
 */
async function instantiate(wasmBinary, wasmURL) {
  /** @type {Record<string, unknown>} */
  const options = {};
  try {
    if (wasmBinary !== undefined && wasmBinary !== null) {
      options.wasmBinary = asBytes(wasmBinary, 'wasmBinary');
    } else {
      const base = globalThis.location?.href ?? import.meta.url;
      const url = wasmURL !== undefined && wasmURL !== null ? new URL(String(wasmURL), base)
        : DEFAULT_WASM_URL;
      if (IS_NODE && url.protocol === 'file:') {
        const fs = await import('node:fs/promises');
        options.wasmBinary = new Uint8Array(await fs.readFile(url));
      } else {
        options.locateFile = (/** @type {string} */ path) =>
          path.endsWith('.wasm') ? url.href : path;
      }
    }
    let failure = '';
    options.printErr = (/** @type {string} */ text) => { failure = text; };
    options.print = () => {};
    const module = await createSmsh(options).catch((/** @type {unknown} */ e) => {
      throw new Error(failure || String(e && /** @type {Error} */ (e).message || e));
    });
    return module;
  } catch (e) {
    if (e instanceof SmshError) throw e;
    throw SmshError.of(Status.INTERNAL, `the WebAssembly decoder could not be loaded: ${
      String(e && /** @type {Error} */ (e).message || e).split('\n')[0]}`);
  }
}

/**
 * The bytes of `data` as a Uint8Array over the same memory (no copy).
 * @param {ArrayBuffer|ArrayBufferView} data
 * @param {string} what
 * @returns {Uint8Array}
 */
export function asBytes(data, what = 'bytes') {
  if (data instanceof Uint8Array && data.constructor === Uint8Array) return data;
  if (ArrayBuffer.isView(data)) return new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  if (data instanceof ArrayBuffer ||
      (typeof SharedArrayBuffer === 'function' && data instanceof SharedArrayBuffer)) {
    return new Uint8Array(data);
  }
  throw usage(`${what} must be an ArrayBuffer or a typed array, got ${
    data === null ? 'null' : typeof data}`);
}

const U64_MAX = (1n << 64n) - 1n;
const LIMIT_FIELDS = ['maxVertices', 'maxVerticesXBases', 'maxFramesXVertices', 'maxMemory'];

/**
 * @param {unknown} v
 * @param {string} name
 * @returns {bigint}
 */
function limitValue(v, name) {
  if (v === null || v === Infinity) return U64_MAX;
  if (typeof v === 'bigint' && v >= 0n && v <= U64_MAX) return v;
  if (typeof v === 'number' && Number.isInteger(v) && v >= 0) return BigInt(v);
  throw usage(`limits.${name} must be an integer >= 0 (or null for no limit), got ${String(v)}`);
}

/**
 * Write an `smsh_limits` struct at `ptr` from the JavaScript form of the limits (the
 * fields of Python's `DecodeLimits` in camelCase; `maxMemory` alone raises the two
 * products with it, as `--max-memory` does; `unlimited: true` starts from no limit).
 * @param {any} m the module
 * @param {number} ptr
 * @param {import('../types/wasm.js').SmshLimits|undefined} limits
 */
function writeLimits(m, ptr, limits) {
  if (limits !== undefined && limits !== null && typeof limits !== 'object') {
    throw usage(`limits must be an object, got ${typeof limits}`);
  }
  const lim = limits ?? {};
  if (lim.unlimited) m._smsh_limits_unlimited(ptr); else m._smsh_limits_default(ptr);
  const view = new DataView(m.HEAPU8.buffer);
  const set = (/** @type {number} */ i, /** @type {bigint} */ v) => view.setBigUint64(ptr + 8 * i, v, true);
  for (const key of Object.keys(lim)) {
    if (key !== 'unlimited' && !LIMIT_FIELDS.includes(key)) {
      throw usage(`limits: unknown field ${key} (known: ${LIMIT_FIELDS.join(', ')}, unlimited)`);
    }
  }
  if (lim.maxMemory !== undefined) {
    const mem = limitValue(lim.maxMemory, 'maxMemory');
    set(3, mem);
    const per = mem === U64_MAX ? U64_MAX : mem / 32n;
    set(1, per);
    set(2, per);
  }
  LIMIT_FIELDS.slice(0, 3).forEach((key, i) => {
    if (lim[key] !== undefined) set(i, limitValue(lim[key], key));
  });
}

/**
 * `fn(ptrs...)` with `sizes` bytes allocated in the module's memory, freed afterwards.
 * @template T
 * @param {any} m
 * @param {number[]} sizes
 * @param {(...ptrs: number[]) => T} fn
 * @returns {T}
 */
function withAlloc(m, sizes, fn) {
  /** @type {number[]} */
  const ptrs = [];
  try {
    for (const size of sizes) {
      const p = size < 2 ** 32 - 64 ? m._malloc(Math.max(8, size)) >>> 0 : 0;
      if (p === 0) {
        throw SmshError.of(Status.OUT_OF_MEMORY,
          `cannot allocate ${size} bytes in the WebAssembly decoder's memory`);
      }
      ptrs.push(p);
    }
    return fn(...ptrs);
  } finally {
    for (const p of ptrs) m._free(p);
  }
}

/**
 * The SmshError of the last failing call.
 * @param {any} m
 * @param {number} status
 */
function lastError(m, status) {
  const msg = m.UTF8ToString(m._smsh_last_error_message() >>> 0);
  const kind = m.UTF8ToString(m._smsh_status_name(status) >>> 0);
  return new SmshError(status, kind, msg || kind);
}

const registry = typeof FinalizationRegistry === 'function'
  ? new FinalizationRegistry((/** @type {{m: any, h: number}} */ held) => held.m._smsh_close(held.h))
  : null;

const utf8 = new TextDecoder('utf-8');

/**
 * One opened stream: its header, counts and metadata read once at {@link SmshStream.open},
 * faces and frames decoded on demand. A handle keeps the decoding state of the last
 * cluster used, so frames asked one call after another pay for a cluster's basis once.
 * Call {@link SmshStream#close} when done (a forgotten handle is closed when collected).
 */
export class SmshStream {
  /** @type {any} */ #m;
  /** @type {number} */ #h;
  /** @type {{frames: number, vertices: number, faces: number, clusters: number,
   *          fps: number, name: string|null, times: Float64Array|null, ghost: boolean}} */
  #info;
  /** @type {object} */ #token;

  /** @private Use {@link SmshStream.open}. */
  constructor(m, h, info) {
    this.#m = m;
    this.#h = h;
    this.#info = info;
    this.#token = {};
    registry?.register(this, { m, h }, this.#token);
  }

  /**
   * Read and check a whole stream (copied into the decoder's memory), within `limits`.
   * @param {any} module from {@link loadSmsh}
   * @param {ArrayBuffer|ArrayBufferView} bytes the stream, whole
   * @param {{limits?: import('../types/wasm.js').SmshLimits}} [options]
   * @returns {SmshStream}
   * @throws {SmshError} on a defect of the stream, a limit or a bad argument
   */
  static open(module, bytes, { limits } = {}) {
    const m = module;
    if (!m || typeof m._smsh_open !== 'function') {
      throw usage('SmshStream.open: module must be what loadSmsh() resolves to');
    }
    const data = asBytes(bytes);
    const h = withAlloc(m, [data.length, 32, 4], (dp, lp, op) => {
      m.HEAPU8.set(data, dp);
      writeLimits(m, lp, limits);
      const st = m._smsh_open(dp, data.length, lp, op);
      if (st !== Status.OK) throw lastError(m, st);
      return m.HEAPU32[op >>> 2];
    });
    try {
      const frames = m._smsh_frames(h) >>> 0;
      const info = {
        frames,
        vertices: m._smsh_vertices(h) >>> 0,
        faces: m._smsh_faces(h) >>> 0,
        clusters: m._smsh_clusters(h) >>> 0,
        fps: m._smsh_fps(h),
        ghost: m._smsh_is_ghost(h) !== 0,
        name: withAlloc(m, [4], (lp) => {
          const p = m._smsh_name(h, lp) >>> 0;
          if (p === 0) return null;
          const n = m.HEAPU32[lp >>> 2];
          return utf8.decode(m.HEAPU8.slice(p, p + n));
        }),
        times: !m._smsh_has_frame_times(h) ? null : withAlloc(m, [8 * frames], (tp) => {
          const st = m._smsh_frame_times(h, tp, frames);
          if (st !== Status.OK) throw lastError(m, st);
          return new Float64Array(m.HEAPU8.buffer, tp, frames).slice();
        }),
      };
      return new SmshStream(m, h, info);
    } catch (e) {
      m._smsh_close(h);
      throw e;
    }
  }

  #handle() {
    if (this.#h === 0) throw usage('the stream is closed');
    return this.#h;
  }

  /** Frames of the clip. */
  get frameCount() { return this.#info.frames; }
  /** Vertices of the (full) mesh. */
  get vertexCount() { return this.#info.vertices; }
  /** Triangles of the (full) mesh. */
  get faceCount() { return this.#info.faces; }
  /** Frames per second; 0 when unknown. */
  get fps() { return this.#info.fps; }
  /** The clip name, null when none. */
  get name() { return this.#info.name; }
  /** The time of each frame (seconds) when METADATA has them, else null (a copy). */
  get times() { return this.#info.times ? this.#info.times.slice() : null; }
  /** Clusters of the (inner) stream. */
  get clusterCount() { return this.#info.clusters; }
  /** Whether the stream uses the multi-resolution (ghost) scheme. */
  get isGhost() { return this.#info.ghost; }
  /** Whether {@link SmshStream#close} was called. */
  get closed() { return this.#h === 0; }

  /**
   * The cluster of frame `f`, -1 for a frame out of range.
   * @param {number} f
   * @returns {number}
   */
  frameCluster(f) {
    const h = this.#handle();
    if (!Number.isInteger(f) || f < 0 || f >= this.#info.frames) return -1;
    return this.#m._smsh_frame_cluster(h, f);
  }

  /**
   * The triangles, 3 vertex indices each, in the Python decoder's order.
   * @returns {Uint32Array}
   */
  faces() {
    const h = this.#handle();
    const m = this.#m;
    const n = this.#info.faces;
    return withAlloc(m, [12 * n], (fp) => {
      const st = m._smsh_read_faces(h, fp, n);
      if (st !== Status.OK) throw lastError(m, st);
      return new Uint32Array(m.HEAPU8.buffer, fp, 3 * n).slice();
    });
  }

  /**
   * Decode frames `first` .. `first + count - 1`: `count * V * 3` positions, row-major
   * (frame, vertex, xyz), computed in double and rounded to float32. Only the clusters
   * that hold the range are decoded.
   * @param {number} first
   * @param {number} count
   * @param {Float32Array} [out] where to write them (length at least count * V * 3);
   *   default a new array
   * @returns {Float32Array} `out` (the first count * V * 3 values) or the new array
   */
  decodeFrames(first, count, out) {
    const h = this.#handle();
    const m = this.#m;
    const F = this.#info.frames;
    if (!Number.isInteger(first) || !Number.isInteger(count) || first < 0 || count < 1 ||
        first + count > F) {
      throw usage(`decodeFrames(${first}, ${count}): frames out of range (the stream has ${F}: ` +
        'first >= 0, count >= 1, first + count <= frames)');
    }
    const n = count * this.#info.vertices * 3;
    if (out !== undefined && (!(out instanceof Float32Array) || out.length < n)) {
      throw usage(`decodeFrames: out must be a Float32Array of ${n} values at least`);
    }
    return withAlloc(m, [4 * n], (pp) => {
      const st = m._smsh_decode_frames_f32(h, first, count, pp, n);
      if (st !== Status.OK) throw lastError(m, st);
      const got = new Float32Array(m.HEAPU8.buffer, pp, n);
      if (out === undefined) return got.slice();
      out.set(got);
      return out.length === n ? out : out.subarray(0, n);
    });
  }

  /**
   * Refuse (SmshError "DecodeLimitError") a full decode beyond `limits` (default: the
   * Python decoder's defaults), as `spectramesh.decode` does before decoding.
   * @param {import('../types/wasm.js').SmshLimits} [limits]
   */
  checkLimits(limits) {
    const h = this.#handle();
    const m = this.#m;
    withAlloc(m, [32], (lp) => {
      writeLimits(m, lp, limits);
      const st = m._smsh_check_limits(h, lp);
      if (st !== Status.OK) throw lastError(m, st);
    });
  }

  /** Release the handle (further calls throw; closing twice is fine). */
  close() {
    if (this.#h === 0) return;
    registry?.unregister(this.#token);
    this.#m._smsh_close(this.#h);
    this.#h = 0;
  }
}
