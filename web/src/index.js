/**
 * spectramesh-web: decode `.smsh` animated-mesh streams in a page or under Node, with
 * libsmsh compiled to WebAssembly.
 *
 * ```js
 * import { decode } from 'spectramesh-web';
 * const clip = await decode(bytes, { onProgress: ({ first, count, positions }) => {} });
 * // clip.faces: Uint32Array (3 per triangle), clip.positions: Float32Array (F * V * 3)
 * ```
 *
 * @module spectramesh-web
 */

import { asBytes, loadSmsh, SmshError, SmshStream, Status } from './wasm.js';
import { decodeSteps } from './steps.js';

export { loadSmsh, SmshError, SmshStream, Status };

const IS_NODE = typeof process === 'object' && process !== null &&
  typeof process.versions?.node === 'string';

/** What the decode of the Worker protocol becomes once assembled. */
class Assembler {
  /**
   * @param {(p: import('../types/index.js').DecodeProgress) => void} [onProgress]
   */
  constructor(onProgress) {
    this.onProgress = onProgress;
    /** @type {any} */
    this.meta = null;
    /** @type {Float32Array|null} */
    this.positions = null;
    this.done = 0;
  }

  /** @param {any} msg a `meta` or `chunk` message */
  take(msg) {
    if (msg.type === 'meta') {
      this.meta = msg;
      this.positions = new Float32Array(msg.frameCount * msg.vertexCount * 3);
      return;
    }
    const { meta } = this;
    const per = meta.vertexCount * 3;
    const at = (msg.first - meta.firstFrame) * per;
    const view = /** @type {Float32Array} */ (this.positions).subarray(at, at + msg.count * per);
    view.set(msg.positions);
    this.done += msg.count;
    if (this.onProgress) {
      this.onProgress({ first: msg.first, count: msg.count, positions: view, done: this.done,
        total: meta.frameCount });
    }
  }

  /** @returns {import('../types/index.js').DecodeResult} */
  result() {
    const m = this.meta;
    return {
      faces: m.faces, positions: /** @type {Float32Array} */ (this.positions),
      vertexCount: m.vertexCount, frameCount: m.frameCount, firstFrame: m.firstFrame,
      streamFrameCount: m.streamFrameCount, clusterCount: m.clusterCount, fps: m.fps,
      times: m.times, name: m.name,
    };
  }
}

/** @param {AbortSignal|undefined} signal */
function abortError(signal) {
  const reason = signal?.reason;
  if (reason instanceof Error) return reason;
  return new DOMException('the decode was aborted', 'AbortError');
}

/**
 * Decode a `.smsh` stream: metadata, faces and the positions of the frames asked for,
 * cluster by cluster, in a Worker by default.
 *
 * `onProgress` is called once per decode call (the frames of one cluster, or
 * `chunkFrames` of them), as soon as they are decoded, so that playback can start before
 * the whole clip is: `positions` there is a view of the result's `positions` (those
 * frames). The first call holds `firstChunkFrames` frames (default 1: the first frame as
 * soon as the first cluster's basis is built; 0: a whole run like the others). Clusters come in the order of their first frame; a cluster whose frames are
 * not contiguous has all its runs decoded together (its basis is built once).
 *
 * Where: `worker: true` (default) decodes in a module Web Worker (`worker.js`) where
 * `Worker` exists (a page), in a `worker_threads` Worker under Node; `worker: false` on
 * the calling thread (the event loop gets a turn between chunks).
 *
 * Errors: the promise rejects with an {@link SmshError} whose `message` is the decoder's
 * one-line message and `kind` the Python class ("CorruptStreamError", ...); bad options
 * are an SmshError of kind "UsageError"; an aborted decode (`signal`) rejects with the
 * signal's reason or an "AbortError" DOMException; an exception thrown by `onProgress`
 * rejects the promise with it.
 *
 * @param {ArrayBuffer|ArrayBufferView} bytes the stream, whole (not modified, not transferred)
 * @param {import('../types/index.js').DecodeOptions} [options]
 * @returns {Promise<import('../types/index.js').DecodeResult>}
 */
export async function decode(bytes, options = {}) {
  const { frames, limits, onProgress, worker = true, wasmURL, wasmBinary, signal,
    chunkFrames = 0, firstChunkFrames = 1 } = options ?? {};
  const data = asBytes(bytes);
  if (onProgress !== undefined && typeof onProgress !== 'function') {
    throw SmshError.of(Status.INVALID_ARGUMENT, 'onProgress must be a function');
  }
  if (signal?.aborted) throw abortError(signal);
  const req = { frames, limits, chunkFrames, firstChunkFrames };
  if (worker && (typeof Worker === 'function' || IS_NODE)) {
    return decodeInWorker(data, req, { onProgress, wasmURL, wasmBinary, signal });
  }
  const module = await loadSmsh({ wasmBinary, wasmURL });
  const out = new Assembler(onProgress);
  const steps = decodeSteps(module, data, req);
  try {
    for (const msg of steps) {
      out.take(msg);
      if (msg.type === 'chunk') {
        await new Promise((resolve) => setTimeout(resolve, 0)); // let the page draw
        if (signal?.aborted) throw abortError(signal);
      }
    }
  } finally {
    steps.return(undefined);
  }
  return out.result();
}

/**
 * A Worker of the platform, behind one small interface.
 * @returns {Promise<{post(msg: any, transfer?: Transferable[]): void,
 *   on(fn: (msg: any) => void, fail: (why: string) => void): void, terminate(): void}>}
 */
async function startWorker() {
  const url = new URL('./worker.js', import.meta.url);
  if (typeof Worker === 'function') {
    const w = new Worker(url, { type: 'module' });
    return {
      post: (msg, transfer = []) => w.postMessage(msg, transfer),
      on(fn, fail) {
        w.onmessage = (e) => fn(e.data);
        w.onerror = (e) => {
          e.preventDefault();
          fail(e.message || 'the Worker script could not be loaded or threw');
        };
        w.onmessageerror = () => fail('a message from the Worker could not be read');
      },
      terminate: () => w.terminate(),
    };
  }
  const { Worker: NodeWorker } = await import('node:worker_threads');
  const w = new NodeWorker(url);
  return {
    post: (msg, transfer = []) => w.postMessage(msg, transfer),
    on(fn, fail) {
      w.on('message', fn);
      w.on('error', (e) => fail(String(e && e.message || e)));
      w.on('messageerror', () => fail('a message from the Worker could not be read'));
      w.on('exit', (code) => fail(`the Worker exited (code ${code})`));
    },
    terminate: () => { w.terminate(); },
  };
}

/**
 * @param {Uint8Array} data
 * @param {{frames?: [number, number], limits?: object, chunkFrames?: number,
 *   firstChunkFrames?: number}} req
 * @param {{onProgress?: Function, wasmURL?: string|URL, wasmBinary?: ArrayBuffer|ArrayBufferView,
 *   signal?: AbortSignal}} opts
 */
async function decodeInWorker(data, req, { onProgress, wasmURL, wasmBinary, signal }) {
  const w = await startWorker();
  const out = new Assembler(/** @type {any} */ (onProgress));
  const bytes = new Uint8Array(data).buffer; // a copy, transferred: the caller's bytes stay theirs
  /** @type {Record<string, unknown>} */
  const msg = { type: 'decode', bytes, ...req };
  if (wasmBinary !== undefined && wasmBinary !== null) msg.wasmBinary = new Uint8Array(asBytes(wasmBinary, 'wasmBinary'));
  else if (wasmURL !== undefined && wasmURL !== null) {
    msg.wasmURL = new URL(String(wasmURL), globalThis.location?.href ?? import.meta.url).href;
  }
  return new Promise((resolve, reject) => {
    let settled = false;
    const finish = (/** @type {() => void} */ how) => {
      if (settled) return;
      settled = true;
      signal?.removeEventListener('abort', onAbort);
      w.terminate();
      how();
    };
    const onAbort = () => finish(() => reject(abortError(signal)));
    signal?.addEventListener('abort', onAbort);
    w.on((m) => {
      if (settled) return;
      try {
        if (m.type === 'ready') w.post(msg, [bytes]);
        else if (m.type === 'meta' || m.type === 'chunk') out.take(m);
        else if (m.type === 'done') finish(() => resolve(out.result()));
        else if (m.type === 'error') finish(() => reject(new SmshError(m.status, m.kind, m.message)));
      } catch (e) {
        finish(() => reject(e));
      }
    }, (why) => finish(() => reject(SmshError.of(Status.INTERNAL, `the decoder's Worker failed: ${why}`))));
  });
}
