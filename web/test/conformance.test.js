// The conformance corpus (web/tools/make_corpus.py): every valid stream decodes to the
// Python decoder's positions within 1e-6 of each frame's bounding-box diagonal, with the
// same faces, counts, fps, name, times and clusters; frame ranges and random access too;
// through SmshStream, decode() on this thread and decode() in a worker_threads Worker.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { bytes, cases, farFrom, needsCorpus, reference, referenceFaces, TIMEOUT } from './helpers.js';

const api = needsCorpus ? null : await import('../src/index.js');
const module = api ? await api.loadSmsh() : null;
const VALID = cases('valid');

test('the corpus holds what it should', { skip: needsCorpus }, () => {
  const plain = VALID.filter((c) => !c.damaged);
  assert.ok(plain.length >= 30, `${plain.length} valid streams`);
  assert.ok(plain.some((c) => c.ghost), 'a ghost stream');
  assert.ok(plain.some((c) => c.times), 'frame times');
  assert.ok(plain.some((c) => c.clip_name && /[^\x20-\x7e]/.test(c.clip_name)), 'a non-ASCII name');
  assert.ok(plain.some((c) => c.clusters >= 3), 'three clusters or more');
  assert.ok(cases('malformed').length >= 1000);
});

/** Check a decoded clip (`decode()`'s result) against the Python decoder's. */
function checkResult(c, r, first = 0, count = c.frames) {
  assert.equal(r.vertexCount, c.vertices);
  assert.equal(r.frameCount, count);
  assert.equal(r.firstFrame, first);
  assert.equal(r.streamFrameCount, c.frames);
  assert.equal(r.fps, c.fps ?? 0);
  assert.equal(r.name, c.clip_name);
  assert.deepEqual(r.times ? Array.from(r.times) : null,
    c.times ? c.times.slice(first, first + count) : null);
  assert.ok(r.faces instanceof Uint32Array);
  assert.deepEqual(r.faces, Uint32Array.from(referenceFaces(c)));
  assert.ok(r.positions instanceof Float32Array);
  assert.equal(r.positions.length, count * c.vertices * 3);
  const bad = farFrom(reference(c), r.positions, c.vertices, first);
  assert.equal(bad, null, `${c.name}: ${bad}`);
}

for (const c of VALID) {
  test(`SmshStream: ${c.name}`, { skip: needsCorpus, timeout: TIMEOUT }, () => {
    const s = api.SmshStream.open(module, bytes(c.smsh));
    try {
      assert.equal(s.frameCount, c.frames);
      assert.equal(s.vertexCount, c.vertices);
      assert.equal(s.faceCount, c.face_count);
      assert.equal(s.fps, c.fps ?? 0);
      assert.equal(s.name, c.clip_name);
      assert.deepEqual(s.times ? Array.from(s.times) : null, c.times);
      assert.equal(s.clusterCount, c.clusters);
      assert.equal(s.isGhost, c.ghost);
      assert.deepEqual(Array.from({ length: c.frames }, (_, f) => s.frameCluster(f)), c.labels);
      assert.equal(s.frameCluster(-1), -1);
      assert.equal(s.frameCluster(c.frames), -1);
      assert.deepEqual(s.faces(), Uint32Array.from(referenceFaces(c)));
      const ref = reference(c);
      const all = s.decodeFrames(0, c.frames);
      assert.equal(all.length, c.frames * c.vertices * 3);
      assert.equal(farFrom(ref, all, c.vertices, 0), null);
      // random access: frames out of order and repeated, one call each, on the same handle
      for (const f of c.random_access) {
        const one = s.decodeFrames(f, 1);
        const bad = farFrom(ref, one, c.vertices, f);
        assert.equal(bad, null, `frame ${f} alone: ${bad}`);
      }
      // a middle range, on a fresh handle (only the clusters that hold it are decoded)
      const a = Math.floor(c.frames / 3);
      const n = Math.max(1, Math.floor((2 * c.frames) / 3) - a);
      const t = api.SmshStream.open(module, bytes(c.smsh));
      try {
        const mid = new Float32Array(n * c.vertices * 3 + 5).fill(-7);
        const got = t.decodeFrames(a, n, mid);
        assert.equal(got.length, n * c.vertices * 3);
        assert.equal(farFrom(ref, got, c.vertices, a), null);
        assert.deepEqual(Array.from(mid.subarray(got.length)), [-7, -7, -7, -7, -7]);
      } finally {
        t.close();
      }
    } finally {
      s.close();
    }
  });
}

for (const c of VALID) {
  test(`decode() on this thread: ${c.name}`, { skip: needsCorpus, timeout: TIMEOUT }, async () => {
    const data = bytes(c.smsh);
    const seen = [];
    const r = await api.decode(data, {
      worker: false,
      onProgress: (p) => seen.push({ first: p.first, count: p.count, done: p.done, total: p.total }),
    });
    checkResult(c, r);
    // cluster by cluster: one call per run of a cluster's frames, a cluster's runs together
    assert.equal(seen.at(-1).done, c.frames);
    for (const p of seen) {
      for (let f = p.first; f < p.first + p.count; f++) assert.equal(c.labels[f], c.labels[p.first]);
    }
    const order = [...new Set(seen.map((p) => c.labels[p.first]))];
    assert.equal(order.length, new Set(c.labels).size, 'each cluster decoded in one go');
    assert.equal(order[0], c.labels[0]);
    // a range
    const a = Math.floor(c.frames / 2);
    const n = Math.min(3, c.frames - a);
    checkResult(c, await api.decode(data, { worker: false, frames: [a, n] }), a, n);
  });
}

for (const c of VALID.filter((x) => !x.damaged)) {
  test(`decode() in a worker_threads Worker: ${c.name}`, { skip: needsCorpus, timeout: TIMEOUT }, async () => {
    const data = bytes(c.smsh);
    const copy = data.slice();
    let chunks = 0;
    let early = 0;
    let settled = false;
    const p = api.decode(data, {
      onProgress: (q) => {
        chunks++;
        if (!settled) early++;
        const bad = farFrom(reference(c), q.positions, c.vertices, q.first);
        assert.equal(bad, null, bad);
      },
    });
    const r = await p;
    settled = true;
    checkResult(c, r);
    assert.equal(chunks, early, 'every chunk before the promise settles');
    assert.ok(chunks >= new Set(c.labels).size);
    assert.deepEqual(data, copy, "the caller's bytes are untouched");
    assert.equal(data.byteLength, copy.byteLength, 'not detached');
  });
}
