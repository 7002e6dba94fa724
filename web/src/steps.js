/**
 * The steps of a decode, shared by the calling thread and the Worker: open, metadata and
 * faces, then the requested frames cluster by cluster.
 *
 * @module spectramesh-web/steps
 * @private
 */

import { SmshError, SmshStream, Status } from './wasm.js';

/**
 * `[first, count]` of the frames asked for (all when `frames` is omitted).
 * @param {unknown} frames
 * @param {number} total frames of the stream
 * @returns {[number, number]}
 */
export function resolveFrames(frames, total) {
  if (frames === undefined || frames === null) return [0, total];
  if (!Array.isArray(frames) || frames.length !== 2 ||
      !frames.every((x) => Number.isInteger(x))) {
    throw SmshError.of(Status.INVALID_ARGUMENT,
      `frames must be [first, count] (two integers), got ${JSON.stringify(frames)}`);
  }
  const [first, count] = frames;
  if (first < 0 || count < 1 || first + count > total) {
    throw SmshError.of(Status.INVALID_ARGUMENT,
      `frames [${first}, ${count}] out of range: the stream has ${total} frames ` +
      '(first >= 0, count >= 1, first + count <= frames)');
  }
  return [first, count];
}

/**
 * The decode calls for frames `first .. first + count - 1`: the runs of consecutive frames
 * of one cluster, the runs of a cluster together (each cluster's basis built once), the
 * clusters in the order of their first frame in the range; a run longer than
 * `chunkFrames` (> 0) split into pieces of that many frames; the very first piece at most
 * `firstChunkFrames` (> 0) frames, so that a player gets its first frame as soon as the
 * first cluster's basis is built (the rest of that run follows in the next call, on the
 * same cluster state: no extra cost).
 * @param {{frameCluster(f: number): number}} stream
 * @param {number} first
 * @param {number} count
 * @param {number} [chunkFrames] 0 or omitted: one piece per run
 * @param {number} [firstChunkFrames] 0 or omitted: the first piece like the others
 * @returns {{first: number, count: number, cluster: number}[]}
 */
export function planChunks(stream, first, count, chunkFrames = 0, firstChunkFrames = 0) {
  /** @type {Map<number, {first: number, count: number, cluster: number}[]>} */
  const byCluster = new Map();
  let start = first;
  let cluster = stream.frameCluster(first);
  const end = first + count;
  for (let f = first + 1; f <= end; f++) {
    const c = f < end ? stream.frameCluster(f) : NaN;
    if (c !== cluster) {
      if (!byCluster.has(cluster)) byCluster.set(cluster, []);
      byCluster.get(cluster)?.push({ first: start, count: f - start, cluster });
      start = f;
      cluster = c;
    }
  }
  const step = Number.isInteger(chunkFrames) && chunkFrames > 0 ? chunkFrames : Infinity;
  const out = [];
  for (const runs of byCluster.values()) {
    for (const run of runs) {
      for (let f = run.first; f < run.first + run.count; f += step) {
        out.push({ first: f, count: Math.min(step, run.first + run.count - f), cluster: run.cluster });
      }
    }
  }
  const lead = Number.isInteger(firstChunkFrames) && firstChunkFrames > 0 ? firstChunkFrames : 0;
  if (lead && out.length && out[0].count > lead) {
    const head = out[0];
    out.splice(0, 1, { first: head.first, count: lead, cluster: head.cluster },
      { first: head.first + lead, count: head.count - lead, cluster: head.cluster });
  }
  return out;
}

/**
 * The decode as a sequence of messages: one `meta` (metadata and faces), then one
 * `chunk` per decode call (its frames' positions, a new Float32Array). The stream is
 * closed when the sequence ends or is abandoned (`return()`).
 * @param {any} module
 * @param {ArrayBuffer|ArrayBufferView} bytes
 * @param {{frames?: [number, number], limits?: object, chunkFrames?: number,
 *   firstChunkFrames?: number}} options
 * @returns {Generator<import('../types/index.js').DecodeMessage, void, void>}
 */
export function* decodeSteps(module, bytes, { frames, limits, chunkFrames, firstChunkFrames = 1 } = {}) {
  // The whole clip: opened without limits (reading the sections that describe the stream
  // is cheap: bounded by its bytes), then refused before anything expensive when a full
  // decode is beyond them, as spectramesh.decode does (the same message, figures
  // included). A range: the limits of opening it (one frame at a time, one cluster).
  const whole = frames === undefined || frames === null;
  const s = SmshStream.open(module, bytes, { limits: whole ? { unlimited: true } : limits });
  try {
    const F = s.frameCount;
    const [first, count] = resolveFrames(frames, F);
    if (first === 0 && count === F) s.checkLimits(limits);
    const times = s.times;
    yield {
      type: 'meta',
      faces: s.faces(),
      vertexCount: s.vertexCount,
      frameCount: count,
      firstFrame: first,
      streamFrameCount: F,
      clusterCount: s.clusterCount,
      fps: s.fps,
      times: times ? times.slice(first, first + count) : null,
      name: s.name,
    };
    for (const c of planChunks(s, first, count, chunkFrames, firstChunkFrames)) {
      yield { type: 'chunk', first: c.first, count: c.count, positions: s.decodeFrames(c.first, c.count) };
    }
  } finally {
    s.close();
  }
}
