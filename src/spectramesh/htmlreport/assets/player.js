/* spectramesh report: the side-by-side player (plain WebGL 2, no library, no network).
 *
 * Reads the JSON in #sm-data (see spectramesh/htmlreport/player.py for the layout), draws
 * the original (left) and the decoded animation (right) in one canvas with one camera,
 * plays them in a loop, and follows the fragment: #frame=N&paused opens still at frame N;
 * &map=distance|lr|none and &speed=S choose the colour map and the speed.
 *
 * The decoded side (D.decoder === "page") is the stream itself (#sm-stream, base64),
 * decoded here by libsmsh in WebAssembly (#sm-wasm, the binary; #sm-glue, emscripten's
 * module as a classic script defining createSmsh): in a Worker made from a Blob URL, or,
 * where no Worker can start, on the main thread a few frames at a time; cluster by cluster,
 * each batch of frames drawn as it arrives. A failure shows the decoder's one-line
 * message and its class ("CorruptStreamError: ..."), never an uncaught exception.
 * window.spectrameshPlayer exposes the state for tests and for the console.
 */
(function () {
  "use strict";

  const D = JSON.parse(document.getElementById("sm-data").textContent);
  const $ = (id) => document.getElementById(id);

  function decode64(text, Type) {
    const bin = atob(text);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }

  function bytes64(id) {
    const text = document.getElementById(id).textContent.trim();
    return decode64(text, Uint8Array);
  }

  const V = D.n_vertices;
  const S = D.frames.length; // frames of the original (and the maps) in the page
  const inPage = D.decoder === "page";
  // The timeline: every frame when the decoded side is decoded here, else those embedded.
  const T = inPage ? Array.from({ length: D.n_frames }, (_, f) => f) : D.frames;
  const TL = inPage ? D.labels_all : D.labels;
  const N = T.length;

  // The decoded side decoded in the page: F x V x 3 float32, a flag per frame.
  const decode = {
    mode: inPage ? "pending" : "embedded", // "worker" | "main" once started
    ready: inPage ? new Uint8Array(D.n_frames) : null,
    positions: null,
    framesReady: 0,
    done: !inPage,
    error: null, // {kind, message}
    // times in ms since the page's navigation began (performance.now())
    startedMs: performance.now(), // this script started
    postedMs: null, // the stream and the decoder handed to the worker
    firstFramesMs: null, // the first batch of decoded frames in hand
    totalMs: null, // every frame in hand
  };
  startDecode(); // first: the decoder starts while the rest of the page is set up

  const faces = decode64(D.faces, Uint32Array);
  const qOriginal = decode64(D.original, Uint16Array);
  const qDecoded = inPage ? null : decode64(D.decoded, Uint16Array);
  const maps = D.maps.map((m) => Object.assign({}, m, { levels: decode64(m.data, Uint8Array) }));
  const lut = decode64(D.lut, Uint8Array);
  const fps = D.fps > 0 ? D.fps : 30;

  const state = {
    t: 0, // time in frames of the original animation
    playing: true,
    speed: 1,
    map: "none",
    flat: false,
    up: D.up === "z" ? "z" : "y",
    yaw: 0.6,
    pitch: 0.25,
    zoom: 1,
    pan: [0, 0, 0],
    fitDist: null, // camera distance that frames the box of every frame (resetView)
    fitAspect: null, // the viewport aspect it was fitted for
    pristine: true, // the view is still the fitted one (refitted on resize)
    shown: 0, // index into T of the frame on screen
    draws: 0,
  };


  // ------------------------------------------------------------------ frames and time

  function shownIndexAt(t) {
    const f = Math.floor(t + 1e-9);
    const k = inPage ? f : Math.floor(f / D.stride);
    return Math.max(0, Math.min(N - 1, k));
  }

  function nearestShown(frame) {
    if (inPage) return Math.max(0, Math.min(N - 1, Math.round(frame)));
    let best = 0;
    for (let k = 0; k < N; k++) {
      if (Math.abs(T[k] - frame) < Math.abs(T[best] - frame)) best = k;
    }
    return best;
  }

  // The original's (and the maps') frame for timeline index k: its nearest earlier one.
  function originalIndex(k) {
    return inPage ? Math.min(S - 1, Math.floor(T[k] / D.stride)) : k;
  }

  function seekShown(k) {
    k = Math.max(0, Math.min(N - 1, k | 0));
    state.t = T[k];
    state.shown = k;
    requestDraw();
  }

  // ------------------------------------------------------------------ geometry per frame

  function dequantise(q, k, out) { // frame k of the quantised frames q
    const o = D.origin, s = D.step, base = k * V * 3;
    for (let i = 0; i < V; i++) {
      const j = base + 3 * i;
      out[3 * i] = o[0] + q[j] * s;
      out[3 * i + 1] = o[1] + q[j + 1] * s;
      out[3 * i + 2] = o[2] + q[j + 2] * s;
    }
    return out;
  }

  function vertexNormals(P, out) {
    out.fill(0);
    for (let t = 0; t < faces.length; t += 3) {
      const a = 3 * faces[t], b = 3 * faces[t + 1], c = 3 * faces[t + 2];
      const ux = P[b] - P[a], uy = P[b + 1] - P[a + 1], uz = P[b + 2] - P[a + 2];
      const vx = P[c] - P[a], vy = P[c + 1] - P[a + 1], vz = P[c + 2] - P[a + 2];
      // area-weighted: the cross product's length is twice the area
      const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      for (const v of [a, b, c]) {
        out[v] += nx; out[v + 1] += ny; out[v + 2] += nz;
      }
    }
    for (let i = 0; i < out.length; i += 3) {
      const l = Math.hypot(out[i], out[i + 1], out[i + 2]) || 1;
      out[i] /= l; out[i + 1] /= l; out[i + 2] /= l;
    }
    return out;
  }

  // ------------------------------------------------------------------ WebGL

  const canvas = $("view");
  const gl = canvas.getContext("webgl2", { antialias: true, preserveDrawingBuffer: true });

  const VS = `#version 300 es
  in vec3 position; in vec3 normal; in float level;
  uniform mat4 view; uniform mat4 proj;
  out vec3 vNormal; out vec3 vView; out float vLevel;
  void main() {
    vec4 p = view * vec4(position, 1.0);
    vView = p.xyz;
    vNormal = mat3(view) * normal;
    vLevel = level;
    gl_Position = proj * p;
  }`;
  const FS = `#version 300 es
  precision highp float;
  in vec3 vNormal; in vec3 vView; in float vLevel;
  uniform sampler2D lut; uniform bool useMap; uniform bool flatShade;
  out vec4 colour;
  void main() {
    vec3 toEye = normalize(-vView);
    vec3 n;
    if (flatShade) {
      n = normalize(cross(dFdx(vView), dFdy(vView)));
      if (dot(n, toEye) < 0.0) n = -n;
    } else {
      n = normalize(vNormal);
      if (!gl_FrontFacing) n = -n; // two-sided: back faces lit as seen
    }
    vec3 base = useMap ? texture(lut, vec2((vLevel * 255.0 + 0.5) / 256.0, 0.5)).rgb
                       : vec3(0.78, 0.78, 0.80);
    vec3 key = normalize(vec3(0.35, 0.55, 1.0));
    float diffuse = max(dot(n, key), 0.0);
    float fill = 0.5 + 0.5 * n.y;
    float spec = pow(max(dot(n, normalize(key + toEye)), 0.0), 40.0);
    vec3 c = base * (0.28 + 0.62 * diffuse + 0.12 * fill) + 0.08 * spec;
    colour = vec4(pow(c, vec3(1.0 / 1.1)), 1.0);
  }`;

  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }

  let prog = null, meshes = null, uni = null;

  // What a mesh draws at timeline index k: [key, fill(out) -> whether there is a frame].
  const sources = {
    original: (k) => [originalIndex(k), (P) => { dequantise(qOriginal, originalIndex(k), P); return true; }],
    decoded: (k) => inPage
      ? [decode.ready[T[k]] ? T[k] : -2 - T[k], (P) => {
        if (!decode.ready[T[k]]) return false;
        P.set(decode.positions.subarray(T[k] * V * 3, (T[k] + 1) * V * 3));
        return true;
      }]
      : [k, (P) => { dequantise(qDecoded, k, P); return true; }],
  };

  function makeMesh(source) {
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const mk = (loc, size, type, norm, data) => {
      const buf = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, buf);
      gl.bufferData(gl.ARRAY_BUFFER, data, gl.DYNAMIC_DRAW);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, type, norm, 0, 0);
      return buf;
    };
    const P = new Float32Array(3 * V), Nrm = new Float32Array(3 * V), L = new Uint8Array(V);
    const m = {
      source, vao, P, N: Nrm, L, has: false,
      pos: mk(gl.getAttribLocation(prog, "position"), 3, gl.FLOAT, false, P),
      nrm: mk(gl.getAttribLocation(prog, "normal"), 3, gl.FLOAT, false, Nrm),
      lvl: mk(gl.getAttribLocation(prog, "level"), 1, gl.UNSIGNED_BYTE, true, L),
      loaded: -1, loadedMap: null,
    };
    const ib = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, faces, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    return m;
  }

  function initGL() {
    if (!gl) return false;
    prog = gl.createProgram();
    gl.attachShader(prog, compile(gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, compile(gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
    uni = {};
    for (const u of ["view", "proj", "lut", "useMap", "flatShade"]) uni[u] = gl.getUniformLocation(prog, u);
    const tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, tex);
    const rgba = new Uint8Array(256 * 4);
    for (let i = 0; i < 256; i++) {
      rgba.set(lut.subarray(3 * i, 3 * i + 3), 4 * i);
      rgba[4 * i + 3] = 255;
    }
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, 256, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, rgba);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    meshes = [makeMesh(sources.original), makeMesh(sources.decoded)];
    meshes[1].colourable = true;
    gl.enable(gl.DEPTH_TEST);
    return true;
  }

  function loadFrame(m, k) {
    const map = m.colourable ? maps.find((x) => x.key === state.map) : null;
    const key = map ? map.key : null;
    const mk = originalIndex(k); // the maps' frame
    const [frameKey, fill] = m.source(k);
    if (m.loaded === frameKey && m.loadedMap === key && m.loadedMapFrame === mk) return;
    if (m.loaded !== frameKey) {
      m.has = fill(m.P);
      if (m.has) {
        vertexNormals(m.P, m.N);
        gl.bindBuffer(gl.ARRAY_BUFFER, m.pos);
        gl.bufferSubData(gl.ARRAY_BUFFER, 0, m.P);
        gl.bindBuffer(gl.ARRAY_BUFFER, m.nrm);
        gl.bufferSubData(gl.ARRAY_BUFFER, 0, m.N);
      }
    }
    if (map && (m.loadedMap !== key || m.loadedMapFrame !== mk)) {
      m.L.set(map.levels.subarray(mk * V, (mk + 1) * V));
      gl.bindBuffer(gl.ARRAY_BUFFER, m.lvl);
      gl.bufferSubData(gl.ARRAY_BUFFER, 0, m.L);
    }
    m.loaded = frameKey;
    m.loadedMap = key;
    m.loadedMapFrame = mk;
  }

  // ------------------------------------------------------------------ camera

  function upVector() { return state.up === "z" ? [0, 0, 1] : [0, 1, 0]; }

  const FOV = 35 * Math.PI / 180;
  const FILL = 0.9; // the box's farthest corner at 90 % of the half-view

  function viewDirection() {
    // Orbit about the animation's centre: yaw about the up axis, pitch towards it.
    const cy = Math.cos(state.yaw), sy = Math.sin(state.yaw);
    const cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    // from the target to the eye: the front of a +Z-up clip is -Y, of a +Y-up one +Z
    return state.up === "z" ? [sy * cp, -cy * cp, sp] : [sy * cp, sp, cy * cp];
  }

  function corners() {
    const [lo, hi] = D.bbox, out = [];
    for (let i = 0; i < 8; i++) {
      out.push([i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]]);
    }
    return out;
  }

  // The distance from the box's centre at which every corner of the box of all frames is
  // in view (at FILL of the half-width or half-height), looking along -dir.
  function fitDistance(dir, up, aspect) {
    const z = norm(dir), x = norm(cross(up, z)), y = cross(z, x);
    const ty = Math.tan(FOV / 2) * FILL, tx = ty * aspect;
    let d = 0;
    for (const c of corners()) {
      const r = sub(c, D.centre);
      const rz = dot(r, z);
      d = Math.max(d, rz + Math.abs(dot(r, x)) / tx, rz + Math.abs(dot(r, y)) / ty);
    }
    return d > 0 ? d : 1;
  }

  function halfAspect() {
    const W = canvas.width, H = canvas.height;
    return Math.max(1, Math.floor(W / 2)) / Math.max(1, H);
  }

  function cameraFrame() {
    const up = upVector();
    const dir = viewDirection();
    if (state.fitDist === null) {
      state.fitAspect = halfAspect();
      state.fitDist = fitDistance(dir, up, state.fitAspect);
    }
    const dist = state.fitDist / state.zoom;
    const target = [D.centre[0] + state.pan[0], D.centre[1] + state.pan[1], D.centre[2] + state.pan[2]];
    const eye = [target[0] + dir[0] * dist, target[1] + dir[1] * dist, target[2] + dir[2] * dist];
    return { eye, target, up, fov: FOV, dist };
  }

  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

  function lookAt(eye, target, up) {
    const z = norm(sub(eye, target));
    const x = norm(cross(up, z));
    const y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
  }

  function perspective(fov, aspect, near, far) {
    const f = 1 / Math.tan(fov / 2);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1,
      0, 0, (2 * far * near) / (near - far), 0]);
  }

  // ------------------------------------------------------------------ drawing

  let drawPending = false;
  function requestDraw() { drawPending = true; }

  function resize() {
    const r = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
      if (state.pristine) state.fitDist = null; // refit the untouched view to the new shape
      requestDraw();
    }
  }

  function draw() {
    const k = state.shown;
    const W = canvas.width, H = canvas.height, half = Math.floor(W / 2);
    const cam = cameraFrame();
    const view = lookAt(cam.eye, cam.target, cam.up);
    const near = Math.max(cam.dist - 4 * D.radius, cam.dist / 100);
    const proj = perspective(cam.fov, half / H, near, cam.dist + 4 * D.radius);
    gl.useProgram(prog);
    gl.uniformMatrix4fv(uni.view, false, view);
    gl.uniformMatrix4fv(uni.proj, false, proj);
    gl.uniform1i(uni.lut, 0);
    gl.uniform1i(uni.flatShade, state.flat ? 1 : 0);
    gl.enable(gl.SCISSOR_TEST);
    meshes.forEach((m, side) => {
      loadFrame(m, k);
      const x = side * half, w = side ? W - half : half;
      gl.viewport(x, 0, w, H);
      gl.scissor(x, 0, w, H);
      gl.clearColor(side ? 0.965 : 0.945, side ? 0.965 : 0.945, side ? 0.97 : 0.95, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      if (!m.has) return; // not decoded yet
      gl.uniform1i(uni.useMap, m.colourable && state.map !== "none" ? 1 : 0);
      gl.bindVertexArray(m.vao);
      gl.drawElements(gl.TRIANGLES, faces.length, gl.UNSIGNED_INT, 0);
    });
    gl.bindVertexArray(null);
    gl.disable(gl.SCISSOR_TEST);
    state.draws++;
  }

  // ------------------------------------------------------------------ controls

  const play = $("play"), scrub = $("scrub"), label = $("frame-label");
  const speed = $("speed"), mapSel = $("map"), flat = $("flat"), upSel = $("up");
  scrub.max = String(N - 1);
  upSel.value = state.up;

  for (const m of maps) {
    const o = document.createElement("option");
    o.value = m.key;
    o.textContent = m.label;
    mapSel.appendChild(o);
  }

  function fmt(v) {
    if (v === 0) return "0";
    const a = Math.abs(v);
    return a >= 0.01 && a < 1e4 ? v.toPrecision(3).replace(/\.?0+$/, "") : v.toExponential(2);
  }

  function updateLegend() {
    const legend = $("legend");
    const map = maps.find((x) => x.key === state.map);
    legend.hidden = !map;
    if (!map) return;
    const bar = $("legend-bar");
    const ctx = bar.getContext("2d");
    const img = ctx.createImageData(256, 1);
    for (let i = 0; i < 256; i++) {
      img.data.set(lut.subarray(3 * i, 3 * i + 3), 4 * i);
      img.data[4 * i + 3] = 255;
    }
    bar.width = 256;
    bar.height = 1;
    ctx.putImageData(img, 0, 0);
    $("legend-title").textContent = `${map.label} (${map.unit})`;
    $("legend-lo").textContent = "0";
    $("legend-mid").textContent = fmt(map.vmax / 2);
    $("legend-hi").textContent = "\u2265 " + fmt(map.vmax);
    $("legend-note").textContent =
      `scale: 0 to the ${map.percentile}th percentile over the frames shown; largest ${fmt(map.max)}`;
  }

  function updateUI() {
    const k = state.shown, f = T[k];
    scrub.value = String(k);
    const secs = (f / fps).toFixed(2);
    const o = D.frames[originalIndex(k)];
    const orig = o !== f ? `, original at frame ${o}` : "";
    label.textContent = `frame ${f} / ${D.n_frames - 1}  (${secs} s, cluster ${TL[k]}${orig})`;
    updateDecodeStatus();
    play.textContent = state.playing ? "Pause" : "Play";
    play.setAttribute("aria-pressed", state.playing ? "false" : "true");
    const player = $("player");
    player.dataset.frame = String(f);
    player.dataset.playing = state.playing ? "1" : "0";
    player.dataset.map = state.map;
    for (const c of document.querySelectorAll(".sm-cursor")) {
      const p = c.parentElement.dataset;
      const x0 = +p.x0, x1 = +p.x1, f0 = +p.f0, f1 = +p.f1;
      c.style.left = `${100 * (x0 + ((f - f0) / (f1 - f0 || 1)) * (x1 - x0))}%`;
    }
  }

  function setPlaying(on) {
    state.playing = on;
    last = null;
    if (!on) writeHash();
    updateUI();
  }

  function writeHash() {
    const parts = [`frame=${T[state.shown]}`];
    if (!state.playing) parts.push("paused");
    if (state.map !== "none") parts.push(`map=${state.map}`);
    if (state.speed !== 1) parts.push(`speed=${state.speed}`);
    history.replaceState(null, "", "#" + parts.join("&"));
  }

  function readHash() {
    const params = new URLSearchParams(location.hash.replace(/^#/, ""));
    if (params.has("frame")) {
      const f = parseInt(params.get("frame"), 10);
      if (Number.isFinite(f)) seekShown(nearestShown(f));
    }
    state.playing = !params.has("paused");
    const m = params.get("map");
    if (m !== null && (m === "none" || maps.some((x) => x.key === m))) state.map = m;
    const s = parseFloat(params.get("speed"));
    if (s > 0) state.speed = s;
    mapSel.value = state.map;
    speed.value = String(state.speed);
    if (speed.value !== String(state.speed)) {
      const o = document.createElement("option");
      o.value = o.textContent = String(state.speed);
      speed.appendChild(o);
      speed.value = o.value;
    }
    last = null;
    updateLegend();
    updateUI();
    requestDraw();
  }

  play.addEventListener("click", () => setPlaying(!state.playing));
  scrub.addEventListener("input", () => {
    seekShown(parseInt(scrub.value, 10));
    last = null;
    if (!state.playing) writeHash();
    updateUI();
  });
  speed.addEventListener("change", () => { state.speed = parseFloat(speed.value) || 1; last = null; });
  mapSel.addEventListener("change", () => {
    state.map = mapSel.value;
    updateLegend();
    if (!state.playing) writeHash();
    requestDraw();
  });
  flat.addEventListener("change", () => { state.flat = flat.checked; requestDraw(); });
  upSel.addEventListener("change", () => { state.up = upSel.value; resetView(); });
  $("reset").addEventListener("click", () => resetView());

  function resetView() {
    state.yaw = 0.6; state.pitch = 0.25; state.zoom = 1; state.pan = [0, 0, 0];
    state.fitDist = null; // fitted again to the box of every frame
    state.pristine = true;
    requestDraw();
  }

  // Orbit (left drag), pan (right drag or shift-drag), zoom (wheel), reset (double-click).
  let drag = null;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    state.pristine = false;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    const h = canvas.getBoundingClientRect().height || 1;
    if (drag.pan) {
      const cam = cameraFrame();
      const z = norm(sub(cam.eye, cam.target)), x = norm(cross(cam.up, z)), y = cross(z, x);
      const s = (2 * cam.dist * Math.tan(cam.fov / 2)) / h;
      for (let i = 0; i < 3; i++) state.pan[i] += (-dx * x[i] + dy * y[i]) * s;
    } else {
      state.yaw -= dx * 0.01;
      state.pitch = Math.max(-1.55, Math.min(1.55, state.pitch + dy * 0.01));
    }
    requestDraw();
  });
  const endDrag = () => { drag = null; };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    state.pristine = false;
    state.zoom = Math.max(0.1, Math.min(50, state.zoom * Math.exp(-e.deltaY * 0.0015)));
    requestDraw();
  }, { passive: false });
  canvas.addEventListener("dblclick", resetView);

  document.addEventListener("keydown", (e) => {
    // Form controls keep their own keys (space on a button clicks it, arrows move the
    // scrub bar): handling them here too would act twice.
    if (e.target.closest && e.target.closest("input, select, button, textarea")) return;
    if (e.altKey || e.ctrlKey || e.metaKey) return;
    if (e.key === " ") { e.preventDefault(); setPlaying(!state.playing); }
    else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
      e.preventDefault();
      setPlaying(false);
      seekShown(state.shown + (e.key === "ArrowRight" ? 1 : -1));
      writeHash();
      updateUI();
    }
  });

  // Charts over frames: the current frame is a line; a click seeks there.
  for (const el of document.querySelectorAll(".sm-plot[data-x0]")) {
    const c = document.createElement("div");
    c.className = "sm-cursor";
    c.style.top = `${100 * +el.dataset.top}%`;
    c.style.height = `${100 * (+el.dataset.bottom - +el.dataset.top)}%`;
    el.appendChild(c);
    el.addEventListener("click", (e) => {
      const r = el.getBoundingClientRect();
      const u = (e.clientX - r.left) / r.width, p = el.dataset;
      const frac = (u - +p.x0) / (+p.x1 - +p.x0);
      if (frac < -0.02 || frac > 1.02) return;
      const f = Math.round(+p.f0 + frac * (+p.f1 - +p.f0));
      seekShown(nearestShown(f));
      last = null;
      if (!state.playing) writeHash();
      updateUI();
    });
  }

  // ------------------------------------------------------------------ the in-page decoder

  /* The decode itself, the same code in a Worker and on the main thread (its source is
   * put into the Worker's Blob: it may use nothing from around it). `job` holds the
   * stream and the wasm binary (ArrayBuffers); `post(message, transfer)` sends "open"
   * {frames, vertices}, then "frames" {first, count, positions} cluster by cluster (each
   * cluster's frames in runs of consecutive frames, in chunks: the handle keeps the last
   * cluster's basis, so a cluster is paid for once), then "done", or "error" {kind,
   * message} with libsmsh's status class and one-line message. `pause()` between chunks
   * lets the main thread breathe. Every allocation is freed whatever happens. */
  async function smshDecodeJob(createSmsh, job, post, pause) {
    let M = null, h = 0, buf = 0;
    const failure = () => ({
      type: "error",
      kind: M.UTF8ToString(M._smsh_status_name(M._smsh_last_error())),
      message: M.UTF8ToString(M._smsh_last_error_message()),
    });
    try {
      const t0 = performance.now();
      M = await createSmsh({ wasmBinary: job.wasm, locateFile: (p) => p,
        print: () => {}, printErr: () => {} });
      const t1 = performance.now();
      const n = job.stream.byteLength;
      const src = M._malloc(Math.max(1, n)), out = M._malloc(4);
      M.HEAPU8.set(new Uint8Array(job.stream), src);
      const st = M._smsh_open(src, n, 0, out); // 0: the default limits
      M._free(src);
      h = st === 0 ? M.HEAPU32[out >> 2] : 0;
      M._free(out);
      if (st !== 0) { post(failure()); return; }
      const F = M._smsh_frames(h), V = M._smsh_vertices(h);
      post({ type: "open", frames: F, vertices: V, loadMs: t1 - t0, openMs: performance.now() - t1 });
      const label = new Int32Array(F);
      const order = []; // clusters by their first frame
      for (let f = 0; f < F; f++) {
        label[f] = M._smsh_frame_cluster(h, f);
        if (order.indexOf(label[f]) < 0) order.push(label[f]);
      }
      // chunks of at most 4 MiB (32 frames); the first ones small, so that the first
      // frame shows as soon as its cluster's basis is built
      const chunk = Math.max(1, Math.min(32, Math.floor((1 << 22) / Math.max(1, 12 * V))));
      buf = M._malloc(Math.max(4, chunk * V * 12));
      let size = 1;
      for (const j of order) {
        for (let f = 0; f < F;) {
          if (label[f] !== j) { f++; continue; }
          let count = 1;
          while (f + count < F && label[f + count] === j && count < size) count++;
          size = Math.min(chunk, 2 * size);
          const values = count * V * 3;
          if (M._smsh_decode_frames_f32(h, f, count, buf, values) !== 0) {
            post(failure());
            return;
          }
          const positions = new Float32Array(M.HEAPF32.buffer, buf, values).slice();
          post({ type: "frames", first: f, count, positions }, [positions.buffer]);
          f += count;
          await pause();
        }
      }
      post({ type: "done" });
    } catch (err) {
      post({ type: "error", kind: "InternalError",
        message: "the decoder could not run: " + (err && err.message ? err.message : String(err)) });
    } finally {
      if (M && h) M._smsh_close(h);
      if (M && buf) M._free(buf);
    }
  }

  function updateDecodeStatus() {
    const status = $("decode-status"), lab = $("decoded-label");
    if (!inPage) { lab.textContent = "decoded (embedded positions)"; status.hidden = true; return; }
    const total = D.n_frames;
    if (decode.error) {
      lab.textContent = "decoded: the decoder failed";
      status.textContent = `The stream could not be decoded in the page: ${decode.error.kind}: ${decode.error.message}`;
      status.className = "error";
      status.hidden = false;
      return;
    }
    lab.textContent = decode.done
      ? `decoded in the page (${total} frames, ${((decode.totalMs - decode.postedMs) / 1000).toFixed(2)} s)`
      : `decoded in the page: ${decode.framesReady} / ${total} frames`;
    const here = decode.ready[T[state.shown]];
    status.textContent = here ? "" : `decoding: frame ${T[state.shown]} not yet decoded (${decode.framesReady} / ${total})`;
    status.className = "";
    status.hidden = !!here;
  }

  function onDecoderMessage(msg) {
    if (decode.error || decode.done) return;
    if (msg.type === "open") {
      if (msg.frames !== D.n_frames || msg.vertices !== V) {
        decode.error = { kind: "InconsistentFramesError", message: `the stream holds ${msg.frames} frames of ${msg.vertices} vertices, the report ${D.n_frames} of ${V}` };
      } else {
        decode.positions = new Float32Array(D.n_frames * V * 3);
        decode.loadMs = msg.loadMs; // the module compiled and instantiated
        decode.openMs = msg.openMs;
      }
    } else if (msg.type === "frames") {
      decode.positions.set(msg.positions, msg.first * V * 3);
      decode.ready.fill(1, msg.first, msg.first + msg.count);
      decode.framesReady += msg.count;
      if (decode.firstFramesMs === null) decode.firstFramesMs = performance.now();
      const f = T[state.shown];
      if (f >= msg.first && f < msg.first + msg.count) requestDraw();
    } else if (msg.type === "done") {
      decode.done = true;
      decode.totalMs = performance.now();
      if (decode.worker) decode.worker.terminate(); // its memory: the stream, the decoder
    } else if (msg.type === "error") {
      decode.error = { kind: msg.kind || "InternalError", message: msg.message || "" };
    }
    if (decode.error) {
      if (decode.worker) decode.worker.terminate();
      requestDraw();
    }
    updateDecodeStatus();
  }

  function decodeOnMainThread(glue, job) {
    decode.mode = "main";
    let createSmsh;
    try {
      createSmsh = new Function(glue + "\nreturn createSmsh;")();
    } catch (err) {
      const msg = { type: "error", kind: "InternalError", message: "the decoder could not load: " + err.message };
      queueMicrotask(() => onDecoderMessage(msg));
      return;
    }
    const pause = () => new Promise((r) => setTimeout(r, 0));
    smshDecodeJob(createSmsh, job, onDecoderMessage, pause);
  }

  // Called before the rest of the script has run: every message is handled later (worker
  // messages are tasks, the main thread's decode posts after an await, errors here are
  // queued), once the player's state exists.
  function startDecode() {
    if (!inPage) return;
    let glue, job;
    try {
      glue = new TextDecoder().decode(bytes64("sm-glue"));
      job = { stream: bytes64("sm-stream").buffer, wasm: bytes64("sm-wasm").buffer };
    } catch (err) {
      const msg = { type: "error", kind: "InternalError", message: "the page's stream or decoder is damaged: " + err.message };
      queueMicrotask(() => onDecoderMessage(msg));
      return;
    }
    decode.postedMs = performance.now();
    let worker = null;
    try {
      const src = glue + "\n" + smshDecodeJob.toString() +
        "\nself.onmessage = (e) => smshDecodeJob(createSmsh, e.data, (m, t) => self.postMessage(m, t || []), () => Promise.resolve());\n";
      const url = URL.createObjectURL(new Blob([src], { type: "text/javascript" }));
      worker = new Worker(url);
      URL.revokeObjectURL(url);
    } catch (err) {
      worker = null; // no Worker here (or not from a Blob): decode on the main thread
    }
    if (!worker) { decodeOnMainThread(glue, job); return; }
    decode.mode = "worker";
    decode.worker = worker;
    let heard = false;
    worker.onmessage = (e) => { heard = true; onDecoderMessage(e.data); };
    worker.onerror = (e) => {
      e.preventDefault();
      worker.terminate();
      if (!heard) decodeOnMainThread(glue, { stream: bytes64("sm-stream").buffer, wasm: bytes64("sm-wasm").buffer });
      else onDecoderMessage({ type: "error", kind: "InternalError", message: "the decoder's worker failed: " + (e.message || "no message") });
    };
    worker.postMessage(job, [job.stream, job.wasm]);
  }

  // ------------------------------------------------------------------ main loop

  let last = null;
  function tick(now) {
    if (state.playing) {
      if (last !== null) {
        const dt = Math.min(0.25, (now - last) / 1000);
        state.t = (state.t + dt * fps * state.speed) % D.n_frames;
      }
      last = now;
      const k = shownIndexAt(state.t);
      if (k !== state.shown) {
        state.shown = k;
        requestDraw();
      }
    }
    resize();
    if (drawPending && prog) {
      drawPending = false;
      draw();
    }
    updateUI();
    requestAnimationFrame(tick);
  }

  let ok = false;
  try {
    ok = initGL();
  } catch (err) {
    $("gl-message").textContent = "The player could not start: " + err.message;
    $("gl-message").hidden = false;
    throw err;
  }
  if (!ok) {
    $("gl-message").textContent =
      "This browser has no WebGL 2: the player cannot draw (the numbers and charts below do not need it).";
    $("gl-message").hidden = false;
  }
  window.addEventListener("hashchange", readHash);
  readHash();
  window.spectrameshPlayer = {
    get frame() { return T[state.shown]; },
    get playing() { return state.playing; },
    get map() { return state.map; },
    get draws() { return state.draws; },
    get webgl() { return ok; },
    get up() { return state.up; },
    frames: T.slice(), // the timeline
    originalFrames: D.frames.slice(),
    /** Where the decoded side stands: mode "worker" | "main" | "embedded", frames ready,
     * done, error {kind, message}, times in ms since the navigation began. */
    get decode() {
      return { mode: decode.mode, framesReady: decode.framesReady, total: D.n_frames,
        done: decode.done, error: decode.error, loadMs: decode.loadMs, openMs: decode.openMs,
        startedMs: decode.startedMs, postedMs: decode.postedMs,
        firstFramesMs: decode.firstFramesMs, totalMs: decode.totalMs };
    },
    /** The decoded positions of a frame, V x 3 flat (null while not decoded). */
    decodedFrame(frame) {
      if (!inPage) {
        const k = nearestShown(frame);
        if (T[k] !== frame) return null;
        return Array.from(dequantise(qDecoded, k, new Float32Array(3 * V)));
      }
      if (!decode.ready || !decode.ready[frame]) return null;
      return Array.from(decode.positions.subarray(frame * V * 3, (frame + 1) * V * 3));
    },
    /** Whether the decoded side draws a mesh now. */
    get decodedDrawn() { return !!(meshes && meshes[1].has); },
    /** The box of every frame's corners in normalised device coordinates of the view. */
    bboxNDC() {
      const cam = cameraFrame();
      const view = lookAt(cam.eye, cam.target, cam.up);
      const proj = perspective(cam.fov, halfAspect(), cam.dist / 100, cam.dist * 100);
      return corners().map((c) => {
        const v = [0, 1, 2, 3].map((r) => view[r] * c[0] + view[4 + r] * c[1] + view[8 + r] * c[2] + view[12 + r]);
        const p = [0, 1, 2, 3].map((r) => proj[r] * v[0] + proj[4 + r] * v[1] + proj[8 + r] * v[2] + proj[12 + r] * v[3]);
        return [p[0] / p[3], p[1] / p[3], p[3]];
      });
    },
    seek(frame) { seekShown(nearestShown(frame)); updateUI(); },
    setPlaying,
  };
  requestAnimationFrame(tick);
})();
