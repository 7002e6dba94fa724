/**
 * libsmsh in WebAssembly: loading the module and a handle on one stream
 * (`spectramesh-web/wasm`, src/wasm.js).
 */

/** The emscripten module of `dist/smsh.mjs`: every `smsh_*` function of `smsh.h` as
 * `_smsh_*`, `_malloc`, `_free`, `UTF8ToString` and the heap views (re-read them after
 * any call that may grow the memory). */
export interface SmshModule {
  HEAPU8: Uint8Array;
  HEAPU32: Uint32Array;
  HEAPF32: Float32Array;
  HEAPF64: Float64Array;
  _malloc(size: number): number;
  _free(ptr: number): void;
  UTF8ToString(ptr: number, maxBytesToRead?: number): string;
  [name: `_smsh_${string}`]: (...args: number[]) => number;
}

/** The status codes of `smsh.h`, by name. */
export declare const Status: Readonly<{
  OK: 0; TRUNCATED: 1; BAD_MAGIC: 2; UNSUPPORTED_VERSION: 3; CHECKSUM: 4; CORRUPT: 5;
  TRAILING_BYTES: 6; DECODE_LIMIT: 7; INVALID_ARGUMENT: 8; OUT_OF_MEMORY: 9; INTERNAL: 10;
}>;

/** The Python class of a failure (`spectramesh.errors`), or of a caller's mistake. */
export type SmshErrorKind =
  | 'TruncatedStreamError' | 'BadMagicError' | 'UnsupportedVersionError' | 'ChecksumError'
  | 'CorruptStreamError' | 'TrailingBytesError' | 'DecodeLimitError' | 'UsageError'
  | 'MemoryError' | 'InternalError';

/** A failure of the decoder: `message` is libsmsh's one-line message (field, section,
 * byte offset), `status` the `smsh_status` code, `kind` the Python class name. */
export declare class SmshError extends Error {
  constructor(status: number, kind: string, message: string);
  readonly name: 'SmshError';
  status: number;
  kind: SmshErrorKind | string;
  /** An error of a status with a message (`kind` from the status). */
  static of(status: number, message: string): SmshError;
}

/** What a stream may ask of the decoder (Python's `DecodeLimits`, camelCase). A number
 * or bigint >= 0; `null` or `Infinity`: no limit. `maxMemory` alone also sets the two
 * products to `maxMemory / 32` (as `--max-memory` does). `unlimited: true` starts from
 * no limit instead of the defaults (safe for untrusted streams). */
export interface SmshLimits {
  maxVertices?: number | bigint | null;
  maxVerticesXBases?: number | bigint | null;
  maxFramesXVertices?: number | bigint | null;
  maxMemory?: number | bigint | null;
  unlimited?: boolean;
}

export interface LoadOptions {
  /** The bytes of `smsh.wasm`: nothing is fetched. */
  wasmBinary?: ArrayBuffer | ArrayBufferView;
  /** Where `smsh.wasm` is (relative to the page; a `file:` URL is read from disk under
   * Node). Default: `dist/smsh.wasm` of this package. */
  wasmURL?: string | URL;
}

/** Load (once per `wasmBinary` object or `wasmURL`) the decoder; rejects with an
 * SmshError of kind "InternalError" when the binary cannot be had. */
export declare function loadSmsh(options?: LoadOptions): Promise<SmshModule>;

/** The bytes as a Uint8Array over the same memory (no copy). */
export declare function asBytes(data: ArrayBuffer | ArrayBufferView, what?: string): Uint8Array;

/** One opened stream. Frames asked one call after another pay for a cluster's basis
 * once (the handle keeps the last cluster's state). Close it when done. */
export declare class SmshStream {
  private constructor();
  /** Read and check a whole stream (copied), within `limits`; throws SmshError. */
  static open(module: SmshModule, bytes: ArrayBuffer | ArrayBufferView,
              options?: { limits?: SmshLimits }): SmshStream;
  readonly frameCount: number;
  readonly vertexCount: number;
  readonly faceCount: number;
  /** Frames per second, 0 when unknown. */
  readonly fps: number;
  readonly name: string | null;
  /** Seconds, one per frame, when the stream carries them (a copy). */
  readonly times: Float64Array | null;
  readonly clusterCount: number;
  readonly isGhost: boolean;
  readonly closed: boolean;
  /** The cluster of frame `f`, -1 out of range. */
  frameCluster(f: number): number;
  /** 3 vertex indices per triangle, in the Python decoder's order. */
  faces(): Uint32Array;
  /** Frames `first .. first + count - 1`: count * V * 3 floats (frame, vertex, xyz),
   * into `out` when given (its first count * V * 3 values; returned as a view). */
  decodeFrames(first: number, count: number, out?: Float32Array): Float32Array;
  /** Throws SmshError "DecodeLimitError" when a full decode exceeds `limits`. */
  checkLimits(limits?: SmshLimits): void;
  close(): void;
}
