/**
 * The decoder's Worker: a module Web Worker in a page, a `worker_threads` Worker under
 * Node (both started by `decode()` in index.js, one per call).
 *
 * Protocol. In: one `{type: 'decode', bytes: ArrayBuffer, frames, limits, chunkFrames,
 * wasmBinary?: ArrayBuffer, wasmURL?: string}`. Out: `{type: 'meta', ...}` (the faces'
 * buffer transferred), then `{type: 'chunk', first, count, positions}` per decode call
 * (the positions' buffer transferred: the frames of one cluster, or `chunkFrames` of
 * them), then `{type: 'done'}`; on a failure `{type: 'error', status, kind, message}`
 * instead of what remains. Errors never escape the worker uncaught.
 *
 * @module spectramesh-web/worker
 * @private
 */

import { loadSmsh, SmshError, Status } from './wasm.js';
import { decodeSteps } from './steps.js';

/** @type {{post(msg: object, transfer?: Transferable[]): void, listen(fn: (msg: any) => void): void}} */
let port;
if (typeof WorkerGlobalScope !== 'undefined' && globalThis instanceof WorkerGlobalScope) {
  port = {
    post: (msg, transfer = []) => globalThis.postMessage(msg, transfer),
    listen: (fn) => { globalThis.onmessage = (e) => fn(e.data); },
  };
} else {
  const { parentPort } = await import('node:worker_threads');
  if (!parentPort) throw new Error('spectramesh-web/worker: not started as a Worker');
  port = {
    post: (msg, transfer = []) => parentPort.postMessage(msg, transfer),
    listen: (fn) => { parentPort.on('message', fn); },
  };
}

/** @param {any} req */
async function run(req) {
  try {
    const module = await loadSmsh({ wasmBinary: req.wasmBinary, wasmURL: req.wasmURL });
    for (const msg of decodeSteps(module, req.bytes, req)) {
      if (msg.type === 'meta') port.post(msg, [msg.faces.buffer]);
      else port.post(msg, [msg.positions.buffer]);
    }
    port.post({ type: 'done' });
  } catch (e) {
    const err = e instanceof SmshError ? e
      : SmshError.of(Status.INTERNAL, `the decoder's Worker failed: ${String(e && /** @type {Error} */ (e).message || e)}`);
    port.post({ type: 'error', status: err.status, kind: err.kind, message: err.message });
  }
}

port.listen((msg) => {
  if (msg && msg.type === 'decode') run(msg);
});
port.post({ type: 'ready' });
