/**
 * spectramesh-web: decode `.smsh` animated-mesh streams with libsmsh in WebAssembly
 * (src/index.js).
 */
import type { SmshLimits } from './wasm.js';

export { loadSmsh, SmshError, SmshStream, Status } from './wasm.js';
export type { SmshErrorKind, SmshLimits, SmshModule, LoadOptions } from './wasm.js';

/** What `onProgress` receives: frames `first .. first + count - 1` are decoded. */
export interface DecodeProgress {
  first: number;
  count: number;
  /** Those frames' positions (count * V * 3): a view of the result's `positions`. */
  positions: Float32Array;
  /** Frames decoded so far, of `total`. */
  done: number;
  total: number;
}

export interface DecodeOptions {
  /** `[first, count]`; default all frames. */
  frames?: [number, number];
  /** Decoder limits (default: the Python decoder's, safe for untrusted streams). */
  limits?: SmshLimits;
  /** Called once per decode call (a cluster's frames, or `chunkFrames` of them). */
  onProgress?: (progress: DecodeProgress) => void;
  /** Decode in a Worker (default true: a module Web Worker in a page, worker_threads
   * under Node); false: on the calling thread. */
  worker?: boolean;
  /** Where `smsh.wasm` is (default: `dist/smsh.wasm` of the package). */
  wasmURL?: string | URL;
  /** The bytes of `smsh.wasm` (nothing fetched). */
  wasmBinary?: ArrayBuffer | ArrayBufferView;
  /** Abort: the promise rejects with the signal's reason or an "AbortError". */
  signal?: AbortSignal;
  /** At most this many frames per decode call (0, default: a cluster's run whole). */
  chunkFrames?: number;
  /** Frames of the first decode call (default 1: the first frame as soon as the first
   * cluster's basis is built; 0: like the other calls). */
  firstChunkFrames?: number;
}

export interface DecodeResult {
  /** 3 vertex indices per triangle (the stream's vertex order). */
  faces: Uint32Array;
  /** frameCount * vertexCount * 3 floats: frame, vertex, xyz. */
  positions: Float32Array;
  vertexCount: number;
  /** Frames in `positions`. */
  frameCount: number;
  /** The stream frame of `positions`' first frame. */
  firstFrame: number;
  /** Frames of the whole stream. */
  streamFrameCount: number;
  clusterCount: number;
  /** Frames per second, 0 when unknown. */
  fps: number;
  /** Seconds of the decoded frames, when the stream carries them. */
  times: Float64Array | null;
  name: string | null;
}

/** A message of the decode's steps (the Worker's protocol). */
export type DecodeMessage =
  | ({ type: 'meta'; faces: Uint32Array } & Omit<DecodeResult, 'positions' | 'faces'>)
  | { type: 'chunk'; first: number; count: number; positions: Float32Array };

/** Decode a stream, cluster by cluster (in a Worker by default); rejects with an
 * SmshError carrying the decoder's one-line message. */
export declare function decode(bytes: ArrayBuffer | ArrayBufferView,
                               options?: DecodeOptions): Promise<DecodeResult>;
