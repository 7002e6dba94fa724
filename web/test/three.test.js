// The three.js parts under Node (no browser): SMSHLoader's mesh and clip against decode()
// (the same WebAssembly: bit for bit), AnimationMixer driving the frames, seek, errors,
// and SMSHGLTFPlugin on a glb built here (the rest pose + the stream in a buffer view, as
// `spectramesh decode --embed-stream` writes it). The browser side and the comparison
// with the Python decoder are tests/test_web_page.py. Needs web/dist (make web) and
// three.js (npm install in web/); outside CI their absence skips, in CI it fails.

import assert from 'node:assert/strict';
import { existsSync, readFileSync } from 'node:fs';
import { test } from 'node:test';

const dist = new URL('../dist/smsh.wasm', import.meta.url);
const three = new URL('../node_modules/three/build/three.module.js', import.meta.url);
const missing = [[dist, 'web/dist (make web)'], [three, 'three.js (npm install in web/)']]
  .filter(([u]) => !existsSync(u)).map(([, what]) => what);
if (missing.length && process.env.CI) throw new Error(`${missing.join(', ')} absent in CI`);
const skip = missing.length ? `${missing.join(', ')} absent` : false;
const opt = { skip, timeout: 120_000 };

const [THREE, api, loaderMod, pluginMod, gltfMod] = skip ? [] : await Promise.all([
  import('three'), import('../src/index.js'), import('../src/three/SMSHLoader.js'),
  import('../src/three/gltf-plugin.js'), import('three/examples/jsm/loaders/GLTFLoader.js'),
]);
const fixture = (name) => new Uint8Array(readFileSync(new URL(`../../tests/fixtures/${name}.smsh`, import.meta.url)));

function frame(positions, V, f) {
  return positions.subarray(f * V * 3, (f + 1) * V * 3);
}

test('SMSHLoader: an indexed mesh in the stream order, every frame as decode() gives it', opt, async () => {
  for (const name of ['v1_1_auto', 'v1_0_bend', 'v1_1_vertex_anyorder']) {
    const bytes = fixture(name);
    const want = await api.decode(bytes);
    const mesh = await new loaderMod.SMSHLoader().parseAsync(bytes);
    assert.ok(mesh.isMesh && mesh instanceof loaderMod.SMSHMesh);
    assert.deepEqual(Array.from(mesh.geometry.index.array), Array.from(want.faces), name);
    await mesh.smsh.decoded;
    assert.equal(mesh.smsh.decodedCount, want.frameCount);
    const V = want.vertexCount;
    const attr = mesh.geometry.getAttribute('position');
    assert.equal(attr.count, V);
    for (const f of [0, want.frameCount >> 1, want.frameCount - 1]) {
      mesh.smsh.seek(f);
      assert.equal(mesh.smsh.shownFrame, f);
      assert.deepEqual(attr.array, frame(want.positions, V, f), `${name} frame ${f}`);
    }
    // the bounds cover every frame
    const box = new THREE.Box3().setFromArray(want.positions);
    assert.ok(mesh.geometry.boundingBox.equals(box));
  }
});

test('the clip plays through an AnimationMixer at the stream times', opt, async () => {
  const bytes = fixture('v1_1_auto');
  const mesh = await new loaderMod.SMSHLoader().parseAsync(bytes);
  await mesh.smsh.decoded;
  const a = mesh.smsh;
  const fps = a.fps || loaderMod.DEFAULT_FPS;
  const clip = mesh.animations[0];
  assert.equal(clip.tracks.length, 1);
  assert.equal(clip.tracks[0].name, '.smshFrame');
  const F = a.frameCount;
  const step = a.times ? a.times[F - 1] - a.times[F - 2] : 1 / fps;
  assert.ok(Math.abs(clip.duration - (a.timeOf(F - 1) + step)) < 1e-6, String(clip.duration));
  if (!a.times) assert.ok(Math.abs(clip.duration - F / fps) < 1e-6);
  const mixer = new THREE.AnimationMixer(mesh);
  mixer.clipAction(clip).play();
  mixer.update(0);
  assert.equal(mesh.smshFrame, 0);
  for (const f of [1, 4, a.frameCount - 1]) {
    mixer.setTime(a.timeOf(f) + 1e-4);
    assert.equal(mesh.smshFrame, f);
    assert.equal(a.shownFrame, f);
    assert.deepEqual(mesh.geometry.getAttribute('position').array,
      frame(a.positions, a.vertexCount, f));
  }
  mixer.setTime(clip.duration + a.timeOf(2) + 1e-4); // loops
  assert.equal(mesh.smshFrame, 2);
  // a clone shares the geometry and the animation, and plays the same clip
  const twin = mesh.clone();
  assert.equal(twin.smsh, a);
  const m2 = new THREE.AnimationMixer(twin);
  m2.clipAction(twin.animations[0]).play();
  m2.setTime(a.timeOf(3) + 1e-4);
  assert.equal(twin.smshFrame, 3);
});

test('seek rounds and clamps; frames shown as they arrive', opt, async () => {
  const mesh = await new loaderMod.SMSHLoader().parseAsync(fixture('v1_1_auto'));
  const a = mesh.smsh;
  await a.decoded;
  a.seek(-5);
  assert.equal(a.frame, 0);
  a.seek(1e9);
  assert.equal(a.frame, a.frameCount - 1);
  a.seek(2.4);
  assert.equal(a.shownFrame, 2);
  a.seek(Number.NaN);
  assert.equal(a.shownFrame, 0);
  // a frame asked for before it is decoded is shown when its chunk comes
  const g = new THREE.BufferGeometry();
  const b = new loaderMod.SMSHVertexAnimation(g, { frameCount: 3, vertexCount: 1, fps: 0, times: null, name: null });
  b.seek(2);
  const seen = [];
  b.addEventListener('frame', (e) => seen.push(e.frame));
  b._chunk({ first: 0, count: 2, positions: new Float32Array([0, 0, 0, 1, 1, 1]) });
  assert.equal(b.shownFrame, 0); // the first frames, until 2 is there
  b._chunk({ first: 2, count: 1, positions: new Float32Array([2, 2, 2]) });
  assert.deepEqual(seen, [0, 2]);
  assert.deepEqual(Array.from(g.getAttribute('position').array), [2, 2, 2]);
  assert.equal(b.timeOf(2), 2 / loaderMod.DEFAULT_FPS);
});

test('a malformed stream rejects with the decoder\'s SmshError, never hangs', opt, async () => {
  const good = fixture('v1_1_auto');
  const cases = [good.slice(0, good.length >> 1), new Uint8Array(16), good.slice(0, 3)];
  for (const bytes of cases) {
    const want = await api.decode(bytes).then(() => null, (e) => e);
    assert.ok(want instanceof api.SmshError);
    const got = await new loaderMod.SMSHLoader().parseAsync(bytes).then(() => null, (e) => e);
    assert.ok(got instanceof api.SmshError, String(got));
    assert.equal(got.kind, want.kind);
    assert.equal(got.message, want.message);
    assert.ok(got.message.length > 10);
  }
  await new Promise((resolve) => {
    new loaderMod.SMSHLoader().parse(new Uint8Array(8), () => assert.fail('loaded'), (e) => {
      assert.ok(e instanceof api.SmshError);
      resolve();
    });
  });
});

/** A glb as `decode --embed-stream` writes it: frame 0 + faces + the stream's view. */
function embedGlb(rest, faces, stream) {
  const pad = (n) => (4 - (n % 4)) % 4;
  const parts = [new Uint8Array(faces.buffer.slice(0)), new Uint8Array(rest.buffer.slice(rest.byteOffset, rest.byteOffset + rest.byteLength)), stream];
  const views = [];
  let off = 0;
  for (const p of parts) {
    views.push({ buffer: 0, byteOffset: off, byteLength: p.byteLength });
    off += p.byteLength + pad(p.byteLength);
  }
  views[0].target = 34963;
  views[1].target = 34962;
  const V = rest.length / 3;
  const lo = [0, 1, 2].map((c) => Math.min(...rest.filter((_, i) => i % 3 === c)));
  const hi = [0, 1, 2].map((c) => Math.max(...rest.filter((_, i) => i % 3 === c)));
  const json = {
    asset: { version: '2.0' }, scene: 0, scenes: [{ nodes: [0] }], nodes: [{ mesh: 0, name: 'n' }],
    extensionsUsed: ['SMSH_vertex_animation'],
    meshes: [{ primitives: [{ attributes: { POSITION: 1 }, indices: 0, mode: 4,
      extensions: { SMSH_vertex_animation: { bufferView: 2, restFrame: 0 } } }] }],
    accessors: [{ bufferView: 0, componentType: 5125, count: faces.length, type: 'SCALAR' },
      { bufferView: 1, componentType: 5126, count: V, type: 'VEC3', min: lo, max: hi }],
    bufferViews: views, buffers: [{ byteLength: off }],
  };
  const text = new TextEncoder().encode(JSON.stringify(json));
  const jsonChunk = new Uint8Array(text.length + pad(text.length)).fill(0x20);
  jsonChunk.set(text);
  const bin = new Uint8Array(off);
  let at = 0;
  for (const p of parts) {
    bin.set(p, at);
    at += p.byteLength + pad(p.byteLength);
  }
  const total = 12 + 8 + jsonChunk.length + 8 + bin.length;
  const out = new Uint8Array(total);
  const dv = new DataView(out.buffer);
  dv.setUint32(0, 0x46546c67, true);
  dv.setUint32(4, 2, true);
  dv.setUint32(8, total, true);
  dv.setUint32(12, jsonChunk.length, true);
  dv.setUint32(16, 0x4e4f534a, true);
  out.set(jsonChunk, 20);
  dv.setUint32(20 + jsonChunk.length, bin.length, true);
  dv.setUint32(24 + jsonChunk.length, 0x004e4942, true);
  out.set(bin, 28 + jsonChunk.length);
  return out.buffer;
}

test('SMSHGLTFPlugin: the rest pose without it, the stream playing with it', opt, async () => {
  const stream = fixture('v1_1_auto');
  const want = await api.decode(stream);
  const V = want.vertexCount;
  const glb = embedGlb(frame(want.positions, V, 0).slice(), want.faces, stream);
  const parse = (loader) => new Promise((res, rej) => loader.parse(glb.slice(0), '', res, rej));
  const meshOf = (g) => { let m = null; g.scene.traverse((o) => { if (o.isMesh) m = o; }); return m; };

  const plain = await parse(new gltfMod.GLTFLoader());
  assert.equal(plain.animations.length, 0);
  assert.deepEqual(meshOf(plain).geometry.getAttribute('position').array, frame(want.positions, V, 0));

  const loader = new gltfMod.GLTFLoader();
  loader.register((parser) => new pluginMod.SMSHGLTFPlugin(parser));
  const g = await parse(loader);
  const clip = g.animations.find((c) => c.userData && c.userData.smsh);
  assert.ok(clip);
  const mesh = meshOf(g);
  assert.equal(mesh.smsh, clip.userData.smsh);
  await mesh.smsh.decoded;
  const mixer = new THREE.AnimationMixer(g.scene);
  mixer.clipAction(clip).play();
  const last = want.frameCount - 1;
  mixer.setTime(mesh.smsh.timeOf(last) + 1e-4);
  assert.equal(mesh.smshFrame, last);
  assert.deepEqual(mesh.geometry.getAttribute('position').array, frame(want.positions, V, last));
  assert.deepEqual(Array.from(mesh.geometry.index.array), Array.from(want.faces));
});
