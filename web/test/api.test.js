// The package's API beyond conformance: loading, progress cluster by cluster, chunking,
// the Worker under Node (worker_threads), aborting, usage errors, closed handles. Runs on
// the frozen fixtures of tests/fixtures (needs web/dist only).

import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { test } from 'node:test';

import { needsDist, TIMEOUT, WASM } from './helpers.js';

const api = needsDist ? null : await import('../src/index.js');
const opt = { skip: needsDist, timeout: TIMEOUT };
const fixture = (name) => new Uint8Array(readFileSync(new URL(`../../tests/fixtures/${name}.smsh`, import.meta.url)));

test('loadSmsh is cached per argument and exports the C API', opt, async () => {
  const a = api.loadSmsh();
  assert.equal(api.loadSmsh(), a);
  assert.equal(api.loadSmsh({}), a);
  const bin = readFileSync(WASM);
  const b = api.loadSmsh({ wasmBinary: bin });
  assert.notEqual(b, a);
  assert.equal(api.loadSmsh({ wasmBinary: bin }), b);
  const m = await b;
  for (const fn of ['_smsh_open', '_smsh_decode_frames_f32', '_smsh_read_faces', '_malloc', '_free']) {
    assert.equal(typeof m[fn], 'function', fn);
  }
  const r = await api.decode(fixture('v1_0_bend'), { wasmBinary: bin, worker: false });
  const s = await api.decode(fixture('v1_0_bend'), { wasmURL: new URL('../dist/smsh.wasm', import.meta.url), worker: false });
  assert.deepEqual(r.positions, s.positions);
});

test('a binary that cannot be had rejects, is not cached, never hangs', opt, async () => {
  for (const options of [{ wasmURL: '/nonexistent/smsh.wasm' }, { wasmBinary: new Uint8Array(16) }]) {
    await assert.rejects(api.loadSmsh(options), (e) => e instanceof api.SmshError &&
      e.kind === 'InternalError' && /could not be loaded/.test(e.message));
    const first = api.loadSmsh(options);
    await first.catch(() => {});
    assert.notEqual(api.loadSmsh(options), first, 'a failed load is forgotten');
    await api.loadSmsh(options).catch(() => {});
    for (const worker of [false, true]) {
      await assert.rejects(api.decode(fixture('v1_0_bend'), { ...options, worker }),
        (e) => e instanceof api.SmshError && e.kind === 'InternalError');
    }
  }
});

test('progress: the first cluster reaches onProgress before the rest is decoded', opt, async () => {
  // v1_0_bend: 10 frames in 2 clusters
  const data = fixture('v1_0_bend');
  const m = await api.loadSmsh();
  const s = api.SmshStream.open(m, data);
  const labels = Array.from({ length: s.frameCount }, (_, f) => s.frameCluster(f));
  const whole = s.decodeFrames(0, s.frameCount);
  s.close();
  assert.equal(new Set(labels).size, 2);
  for (const worker of [false, true]) {
    const events = [];
    const r = await api.decode(data, {
      worker,
      onProgress: (p) => events.push({ ...p, positions: p.positions.slice(), at: performance.now() }),
    });
    assert.ok(events.length >= 2, `${events.length} chunks`);
    assert.equal(events.at(-1).done, 10);
    assert.deepEqual(events.map((e) => e.total), events.map(() => 10));
    let done = 0;
    for (const e of events) {
      done += e.count;
      assert.equal(e.done, done);
      assert.deepEqual(e.positions, r.positions.subarray(e.first * 486, (e.first + e.count) * 486));
      assert.ok(new Set(labels.slice(e.first, e.first + e.count)).size === 1, 'one cluster a chunk');
    }
    assert.equal(labels[events[0].first], labels[0], 'the first frame\'s cluster first');
    assert.deepEqual(r.positions, whole, `worker ${worker}: the same as one decode call`);
  }
});

test('chunkFrames and firstChunkFrames split a cluster\'s frames into smaller decode calls', opt, async () => {
  const data = fixture('v1_1_auto'); // one cluster of 10 frames
  const whole = await api.decode(data, { worker: false });
  for (const worker of [false, true]) {
    const counts = [];
    const r = await api.decode(data, { worker, chunkFrames: 3, onProgress: (p) => counts.push([p.first, p.count]) });
    assert.deepEqual(counts, [[0, 1], [1, 2], [3, 3], [6, 3], [9, 1]]);
    assert.deepEqual(r.positions, whole.positions);
    counts.length = 0;
    await api.decode(data, { worker, chunkFrames: 4, firstChunkFrames: 0, onProgress: (p) => counts.push([p.first, p.count]) });
    assert.deepEqual(counts, [[0, 4], [4, 4], [8, 2]]);
    counts.length = 0;
    await api.decode(data, { worker, onProgress: (p) => counts.push([p.first, p.count]) });
    assert.deepEqual(counts, [[0, 1], [1, 9]], 'by default the first frame alone, then its run');
    counts.length = 0;
    await api.decode(data, { worker, firstChunkFrames: 0, onProgress: (p) => counts.push([p.first, p.count]) });
    assert.deepEqual(counts, [[0, 10]], 'cluster by cluster');
  }
});

test('frames: a range decodes those frames only; times and counts follow', opt, async () => {
  const data = fixture('v1_0_bend');
  const all = await api.decode(data, { worker: false });
  for (const worker of [false, true]) {
    const r = await api.decode(data, { worker, frames: [4, 3] });
    assert.equal(r.frameCount, 3);
    assert.equal(r.firstFrame, 4);
    assert.equal(r.streamFrameCount, 10);
    assert.deepEqual(r.positions, all.positions.subarray(4 * 486, 7 * 486));
    assert.deepEqual(r.faces, all.faces);
  }
});

test('bad arguments are SmshError of kind UsageError (rejections, never throws)', opt, async () => {
  const data = fixture('v1_0_bend');
  const usage = (e) => e instanceof api.SmshError && e.kind === 'UsageError' && e.status === 8 &&
    e.message.length > 0;
  for (const worker of [false, true]) {
    for (const frames of [[0, 0], [-1, 2], [9, 2], [0, 11], [1.5, 2], [3], 'all', [0, 1, 2]]) {
      await assert.rejects(api.decode(data, { worker, frames }), usage, JSON.stringify(frames));
    }
    await assert.rejects(api.decode(data, { worker, limits: { maxVertices: -1 } }), usage);
    await assert.rejects(api.decode(data, { worker, limits: { maxVertexes: 10 } }), usage);
    await assert.rejects(api.decode(data, { worker, limits: 7 }), usage);
  }
  const p = api.decode('not bytes');
  assert.ok(p instanceof Promise);
  await assert.rejects(p, usage);
  await assert.rejects(api.decode(null), usage);
  await assert.rejects(api.decode(data, { onProgress: 3 }), usage);
  // the bytes as an ArrayBuffer, a DataView and a Node Buffer
  const ref = await api.decode(data, { worker: false });
  for (const b of [data.buffer.slice(0), new DataView(data.buffer.slice(0)), readFileSync(
    new URL('../../tests/fixtures/v1_0_bend.smsh', import.meta.url))]) {
    assert.deepEqual((await api.decode(b, { worker: false })).positions, ref.positions);
  }
  // an empty stream is a stream defect, not a crash
  await assert.rejects(api.decode(new Uint8Array(0), { worker: false }),
    (e) => e.kind === 'TruncatedStreamError' && e.message.length > 0);
});

test('SmshStream: arguments, a closed handle, close twice', opt, async () => {
  const m = await api.loadSmsh();
  assert.throws(() => api.SmshStream.open({}, fixture('v1_0_bend')), (e) => e.kind === 'UsageError');
  assert.throws(() => api.SmshStream.open(m, fixture('v1_0_bend').subarray(0, 30)),
    (e) => e instanceof api.SmshError && e.kind === 'TruncatedStreamError');
  const s = api.SmshStream.open(m, fixture('v1_0_bend'));
  for (const [a, b] of [[0, 0], [-1, 1], [10, 1], [0, 11], [0.5, 1]]) {
    assert.throws(() => s.decodeFrames(a, b), (e) => e.kind === 'UsageError', `${a}, ${b}`);
  }
  assert.throws(() => s.decodeFrames(0, 2, new Float32Array(10)), (e) => e.kind === 'UsageError');
  assert.throws(() => s.decodeFrames(0, 2, new Float64Array(972)), (e) => e.kind === 'UsageError');
  assert.equal(s.frameCluster(2.5), -1);
  s.checkLimits();
  assert.throws(() => s.checkLimits({ maxVertices: 100 }), (e) => e.kind === 'DecodeLimitError');
  assert.equal(s.closed, false);
  s.close();
  s.close();
  assert.equal(s.closed, true);
  assert.throws(() => s.faces(), (e) => e.kind === 'UsageError' && /closed/.test(e.message));
  assert.throws(() => s.decodeFrames(0, 1), (e) => e.kind === 'UsageError');
  assert.equal(s.frameCount, 10); // the metadata stays readable
});

test('many handles opened and closed leave the memory where it was', opt, async () => {
  const m = await api.loadSmsh();
  const data = fixture('v1_1_spectral');
  const warm = api.SmshStream.open(m, data);
  warm.decodeFrames(0, 10);
  warm.close();
  const before = m.HEAPU8.length;
  for (let i = 0; i < 2000; i++) {
    const s = api.SmshStream.open(m, data);
    s.faces();
    if (i % 100 === 0) s.decodeFrames(i % 10, 1); // a cluster's state, freed by close
    s.close();
  }
  assert.equal(m.HEAPU8.length, before, 'the heap did not grow');
});

test('an aborted decode rejects with AbortError and stops its Worker', opt, async () => {
  const data = fixture('v1_0_bend');
  const done = new AbortController();
  done.abort();
  await assert.rejects(api.decode(data, { signal: done.signal }), { name: 'AbortError' });
  for (const worker of [false, true]) {
    const ctl = new AbortController();
    const seen = [];
    await assert.rejects(api.decode(data, {
      worker, signal: ctl.signal, onProgress: (p) => { seen.push(p.first); ctl.abort(); },
    }), { name: 'AbortError' });
    assert.equal(seen.length, 1, `worker ${worker}: nothing after the abort`);
  }
});

test('an exception of onProgress rejects the decode', opt, async () => {
  for (const worker of [false, true]) {
    await assert.rejects(api.decode(fixture('v1_0_bend'), {
      worker, onProgress: () => { throw new RangeError('mine'); },
    }), { name: 'RangeError', message: 'mine' });
  }
});

test('decodes in several Workers at once', opt, async () => {
  const names = ['v1_0_bend', 'v1_1_auto', 'v1_1_spectral', 'v1_1_vertex_anyorder'];
  const alone = [];
  for (const n of names) alone.push(await api.decode(fixture(n), { worker: false }));
  const together = await Promise.all(names.map((n) => api.decode(fixture(n))));
  together.forEach((r, i) => assert.deepEqual(r.positions, alone[i].positions, names[i]));
});
