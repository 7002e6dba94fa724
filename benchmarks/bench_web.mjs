// The WebAssembly side of the `web` section (benchmarks/bench_web.py): libsmsh compiled by
// `make web`, under Node, on one stream, one round.
//
//   node benchmarks/bench_web.mjs STREAM.smsh OUT.f32 [--worker]
//
// Prints `RESULT {json}` (the *_cpu_s: the process's CPU time, threads included, over the
// same span as the wall-clock figure of that name), in the order measured: load_s (compile
// + instantiate the module, this process's first), first_frame_s (a fresh handle: open,
// faces, frame 0 alone: the cold figure, the code not yet optimised by the engine),
// per_frame_ms (the median time of one frame that follows a frame of its own cluster, the
// first cluster's frames one call each),
// total_s (a fresh handle: open, faces, every frame, one decode call per run of a
// cluster's frames, the runs of a cluster together: what decode() does, without its
// copies), heap_mb (the module's memory after these), and with --worker
// decode_worker_s (decode() in a worker_threads Worker, the Worker's start included).
// Writes the whole decode's positions (float32, little-endian) to OUT.f32.

import { readFileSync, writeFileSync } from 'node:fs';

import { decode, loadSmsh, SmshStream } from '../web/src/index.js';
import { planChunks } from '../web/src/steps.js';

const [path, outPath, ...flags] = process.argv.slice(2);
const data = new Uint8Array(readFileSync(path));
const now = () => performance.now() / 1000;
const cpu = () => { const u = process.cpuUsage(); return (u.user + u.system) / 1e6; };

let t = now();
const m = await loadSmsh();
const out = { load_s: now() - t };

t = now();
let c0 = cpu();
let s = SmshStream.open(m, data);
s.faces();
const times = [];
s.decodeFrames(0, 1);
out.first_frame_s = now() - t;
out.first_frame_cpu_s = cpu() - c0;
const F = s.frameCount;
const V = s.vertexCount;
const label = s.frameCluster(0);
for (let f = 1; f < F && s.frameCluster(f) === label; f++) {
  const a = now();
  s.decodeFrames(f, 1);
  times.push(now() - a);
}
s.close();
times.sort((a, b) => a - b);
out.per_frame_ms = times.length ? 1000 * times[Math.floor(times.length / 2)] : null;
t = now();
c0 = cpu();
s = SmshStream.open(m, data);
s.faces();
const positions = new Float32Array(F * V * 3);
for (const c of planChunks(s, 0, F)) {
  s.decodeFrames(c.first, c.count, positions.subarray(c.first * V * 3, (c.first + c.count) * V * 3));
}
s.close();
out.total_s = now() - t;
out.total_cpu_s = cpu() - c0;
out.frames = F;
out.vertices = V;

out.heap_mb = m.HEAPU8.length / 2 ** 20;

if (flags.includes('--worker')) {
  t = now();
  let first = null;
  await decode(data, { onProgress: () => { if (first === null) first = now() - t; } });
  out.decode_worker_s = now() - t;
  out.decode_worker_first_chunk_s = first;
}

writeFileSync(outPath, positions);
console.log(`RESULT ${JSON.stringify(out)}`);
