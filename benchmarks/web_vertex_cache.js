// The page side of benchmarks/web_vertex_cache.py (evaluated in the example page, with
// __V__ and __F__ replaced): morph targets against the frame track.
(async () => {
  const THREE = await import('three');
  const V = __V__, F = __F__;
  const canvas = document.createElement('canvas'); canvas.width = 640; canvas.height = 480;
  document.body.appendChild(canvas);
  const renderer = new THREE.WebGLRenderer({canvas});
  const gl = renderer.getContext();
  const bytes = {tex: 0, buf: 0};
  const t3 = gl.texImage3D.bind(gl), bd = gl.bufferData.bind(gl), bs = gl.bufferSubData.bind(gl);
  gl.texImage3D = (...a) => { const d = a[a.length - 1]; if (d && d.byteLength) bytes.tex += d.byteLength; return t3(...a); };
  const ts3 = gl.texSubImage3D.bind(gl);
  gl.texSubImage3D = (...a) => { const d = a[a.length - 1]; if (d && d.byteLength) bytes.tex += d.byteLength; return ts3(...a); };
  const px = new Uint8Array(4); const sync = () => gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
  gl.bufferData = (...a) => { const d = a[1]; if (d && d.byteLength) bytes.buf += d.byteLength; return bd(...a); };
  gl.bufferSubData = (...a) => { const d = a[2]; if (d && d.byteLength) bytes.buf += (a[4] || d.byteLength / (d.BYTES_PER_ELEMENT || 1)) * (d.BYTES_PER_ELEMENT || 1); return bs(...a); };
  const scene = new THREE.Scene(), camera = new THREE.PerspectiveCamera(40, 4 / 3, 0.1, 100);
  camera.position.set(0, 0, 40);
  // a random walk per vertex: F frames of V positions
  const X = new Float32Array(F * V * 3);
  const W = Math.ceil(Math.sqrt(V));  // a W x W grid of spacing 20 / W, in view
  for (let v = 0; v < V; v++) X.set([(v % W) * 20 / W - 10, Math.floor(v / W) * 20 / W - 10, 0], 3 * v);
  for (let f = 1; f < F; f++) for (let i = 0; i < V * 3; i++) X[f * V * 3 + i] = X[(f - 1) * V * 3 + i] + (Math.random() - 0.5) * 0.01;
  const index = new Uint32Array(3 * (V - 2)); for (let t = 0; t < V - 2; t++) index.set([t, t + 1, t + 2], 3 * t);
  const mat = new THREE.MeshNormalMaterial();
  const median = (a) => { a.sort((x, y) => x - y); return a[a.length >> 1]; };
  const out = {V, F, maxVertexUniforms: gl.getParameter(gl.MAX_VERTEX_UNIFORM_VECTORS),
    maxTextureLayers: gl.getParameter(gl.MAX_ARRAY_TEXTURE_LAYERS)};
  const errors = []; const ce = console.error; console.error = (...a) => { errors.push(a.join(' ').slice(0, 200)); };
  // (a) morph targets
  {
    bytes.tex = 0; bytes.buf = 0;
    const g = new THREE.BufferGeometry();
    g.setIndex(new THREE.BufferAttribute(index, 1));
    g.setAttribute('position', new THREE.BufferAttribute(X.slice(0, V * 3), 3));
    const targets = [];
    for (let f = 1; f < F; f++) {
      const d = new Float32Array(V * 3);
      for (let i = 0; i < V * 3; i++) d[i] = X[f * V * 3 + i] - X[i];
      targets.push(new THREE.BufferAttribute(d, 3));
    }
    g.morphAttributes.position = targets; g.morphTargetsRelative = true;
    const m = new THREE.Mesh(g, mat); m.updateMorphTargets(); scene.add(m);
    renderer.render(scene, camera);
    const times = [];
    for (let k = 0; k < 30; k++) {
      const f = k % F; const t0 = performance.now();
      m.morphTargetInfluences.fill(0); if (f > 0) m.morphTargetInfluences[f - 1] = 1;
      renderer.render(scene, camera); sync(); times.push(performance.now() - t0);
    }
    out.morph = {jsBytes: (F - 1) * V * 12 + V * 12, glTextureBytes: bytes.tex,
      glBufferBytes: bytes.buf, msPerFrame: median(times), errors: errors.splice(0)};
    scene.remove(m); g.dispose();
  }
  // (b) the frame track: one dynamic attribute refilled from the decoded cache
  {
    bytes.tex = 0; bytes.buf = 0;
    const g = new THREE.BufferGeometry();
    g.setIndex(new THREE.BufferAttribute(index, 1));
    const attr = new THREE.BufferAttribute(X.slice(0, V * 3), 3); attr.setUsage(THREE.DynamicDrawUsage);
    g.setAttribute('position', attr);
    const m = new THREE.Mesh(g, mat); scene.add(m);
    renderer.render(scene, camera);
    const first = bytes.buf; const times = [];
    for (let k = 0; k < 30; k++) {
      const f = k % F; const t0 = performance.now();
      attr.array.set(X.subarray(f * V * 3, (f + 1) * V * 3)); attr.needsUpdate = true;
      renderer.render(scene, camera); sync(); times.push(performance.now() - t0);
    }
    out.track = {jsBytes: F * V * 12 + V * 12, glTextureBytes: bytes.tex, glBufferBytesFirst: first,
      glUploadBytesPerFrame: (bytes.buf - first) / 30, msPerFrame: median(times), errors: errors.splice(0)};
  }
  console.error = ce;
  return JSON.stringify(out);
})()
