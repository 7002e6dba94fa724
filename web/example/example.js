/**
 * The example page (web/example/index.html): opens a `.smsh` stream the user chooses (the
 * file input, drag and drop, or `?src=URL` of a file beside the page), or a `.glb` whose
 * mesh carries one (`spectramesh decode --format glb --embed-stream`), and plays it with
 * orbit controls, a frame counter and the decode time. Nothing is fetched beyond the
 * package's folder: three.js through the import map, the decoder from ../dist/.
 *
 * URL options: `?src=clip.smsh` opens that file, `&paused` opens it still, `&frame=N` at
 * frame N. `window.smshExample` gives the page's state to scripts (the tests read it).
 */
import {
  AnimationMixer,
  Box3,
  Clock,
  Color,
  DirectionalLight,
  HemisphereLight,
  PerspectiveCamera,
  Scene,
  Vector3,
  WebGLRenderer,
} from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { SMSHLoader } from '../src/three/SMSHLoader.js';
import { SMSHGLTFPlugin } from '../src/three/gltf-plugin.js';

const $ = (id) => document.getElementById(id);
const view = $('view');
const renderer = new WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
view.appendChild(renderer.domElement);
const scene = new Scene();
scene.background = new Color(0x20232a);
scene.add(new HemisphereLight(0xffffff, 0x404050, 1.6));
const sun = new DirectionalLight(0xffffff, 1.8);
sun.position.set(1, 2, 1.5);
scene.add(sun);
const camera = new PerspectiveCamera(40, 1, 0.01, 1000);
camera.position.set(0, 0, 4);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = true;

/** What is open: the object shown, its animation, the mixer and its action. */
const state = {
  object: null, anim: null, mixer: null, action: null, name: null,
  playing: false, draws: 0, error: null, openedAt: 0,
  /** ms from the bytes in hand to the first frame drawn; to the whole stream decoded */
  firstFrameMs: NaN, decodeMs: NaN, _firstPending: false,
};

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  renderer.domElement.style.width = `${w}px`;
  renderer.domElement.style.height = `${h}px`;
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

function fit(box) {
  if (box.isEmpty()) return;
  const c = box.getCenter(new Vector3());
  const r = box.getSize(new Vector3()).length() / 2 || 1;
  const d = r / Math.sin((camera.fov * Math.PI) / 360);
  camera.position.copy(c).add(new Vector3(0.35, 0.25, 1).normalize().multiplyScalar(d * 1.05));
  camera.near = d / 100;
  camera.far = d * 100;
  camera.updateProjectionMatrix();
  controls.target.copy(c);
  controls.update();
}

function errorText(e) {
  if (!e) return 'unknown error';
  const msg = e.message || String(e);
  return e.kind && !msg.startsWith(e.kind) ? `${e.kind}: ${msg}` : msg;
}

function showError(e) {
  state.error = errorText(e);
  $('error').textContent = state.error;
}

function close() {
  if (state.object) {
    scene.remove(state.object);
    state.object.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) o.material.dispose();
    });
  }
  if (state.anim) state.anim.dispose();
  dirty = true;
  Object.assign(state, { object: null, anim: null, mixer: null, action: null, name: null,
    playing: false, error: null, firstFrameMs: NaN, decodeMs: NaN });
  $('error').textContent = '';
  $('stats').textContent = '';
  $('frame').textContent = 'no stream';
  $('play').disabled = true;
  $('scrub').disabled = true;
}

function updateStats() {
  const a = state.anim;
  if (!a) return;
  const parts = [`${a.vertexCount} vertices`, `${a.fps ? `${a.fps} fps` : 'fps unknown (30)'}`];
  parts.push(a.complete
    ? `decoded ${a.frameCount} frames in ${state.decodeMs.toFixed(0)} ms`
    : `decoding ${a.decodedCount} / ${a.frameCount} frames`);
  if (Number.isFinite(state.firstFrameMs)) parts.push(`first frame ${state.firstFrameMs.toFixed(0)} ms`);
  $('stats').textContent = parts.join(' · ');
}

function updateFrameLabel() {
  const a = state.anim;
  if (!a) return;
  const f = a.shownFrame;
  $('frame').textContent = `frame ${f} / ${a.frameCount - 1}`;
  if (document.activeElement !== $('scrub')) $('scrub').value = String(f);
}

function setPlaying(on) {
  state.playing = on;
  if (state.action) state.action.paused = !on;
  $('play').textContent = on ? 'Pause' : 'Play';
}

/** Show frame `f` now (and continue from it when playing). */
function seek(f) {
  const a = state.anim;
  if (!a) return;
  a.seek(f);
  if (state.action) state.action.time = a.timeOf(a.frame);
  updateFrameLabel();
}

/**
 * Open a stream (or a .glb carrying one).
 * @param {ArrayBuffer|Uint8Array} buffer
 * @param {string} name
 * @param {{paused?: boolean, frame?: number}} [options]
 */
async function open(buffer, name, { paused = false, frame = 0 } = {}) {
  close();
  const t0 = performance.now();
  state.openedAt = t0;
  state.name = name;
  $('stats').textContent = `opening ${name}…`;
  const bytes = buffer instanceof Uint8Array ? buffer : new Uint8Array(buffer);
  const isGltf = (bytes[0] === 0x67 && bytes[1] === 0x6c && bytes[2] === 0x54 && bytes[3] === 0x46) ||
    /\.gltf$/i.test(name);
  try {
    let object, anim, clip, root;
    if (isGltf) {
      const loader = new GLTFLoader();
      loader.register((parser) => new SMSHGLTFPlugin(parser));
      const gltf = await loader.parseAsync(bytes.slice().buffer, '');
      clip = gltf.animations.find((c) => c.userData && c.userData.smsh);
      if (!clip) throw new Error(`${name}: no mesh carries an SMSH_vertex_animation stream`);
      anim = clip.userData.smsh;
      object = root = gltf.scene;
    } else {
      const mesh = await new SMSHLoader().parseAsync(bytes);
      anim = mesh.smsh;
      clip = mesh.animations[0];
      object = root = mesh;
    }
    if (state.name !== name || state.openedAt !== t0) return; // another file was opened since
    scene.add(object);
    dirty = true;
    lastShown = -1;
    state.object = object;
    state.anim = anim;
    state.mixer = new AnimationMixer(root);
    state.action = state.mixer.clipAction(clip);
    state.action.play();
    state._firstPending = true;
    const box = new Box3().setFromObject(object);
    fit(box);
    const scrub = $('scrub');
    scrub.max = String(anim.frameCount - 1);
    scrub.disabled = false;
    $('play').disabled = false;
    anim.addEventListener('progress', updateStats);
    anim.addEventListener('decoded', () => {
      state.decodeMs = performance.now() - t0;
      updateStats();
    });
    anim.addEventListener('error', (ev) => showError(ev.error));
    if (anim.complete) state.decodeMs = performance.now() - t0;
    setPlaying(!paused);
    seek(frame);
    updateStats();
  } catch (e) {
    if (state.openedAt === t0) {
      $('stats').textContent = '';
      showError(e);
    }
  }
}

async function openURL(url, options) {
  try {
    const res = await fetch(url);
    if (!res.ok) throw new Error(`${url}: HTTP ${res.status}`);
    await open(await res.arrayBuffer(), url.split('/').pop(), options);
  } catch (e) {
    showError(e);
  }
}

$('file').addEventListener('change', async (ev) => {
  const file = ev.target.files && ev.target.files[0];
  if (file) await open(await file.arrayBuffer(), file.name);
});
$('play').addEventListener('click', () => setPlaying(!state.playing));
$('scrub').addEventListener('input', (ev) => seek(Number(ev.target.value)));
window.addEventListener('dragover', (ev) => {
  ev.preventDefault();
  document.body.classList.add('dragging');
});
window.addEventListener('dragleave', () => document.body.classList.remove('dragging'));
window.addEventListener('drop', async (ev) => {
  ev.preventDefault();
  document.body.classList.remove('dragging');
  const file = ev.dataTransfer && ev.dataTransfer.files && ev.dataTransfer.files[0];
  if (file) await open(await file.arrayBuffer(), file.name);
});

// Draw only when something changed (a frame, the camera, the window): a page left open
// costs nothing, and a software-rendered WebGL does not take the CPU from the decoder.
let dirty = true;
const redraw = () => { dirty = true; };
controls.addEventListener('change', redraw);
window.addEventListener('resize', redraw);
const clock = new Clock();
let lastShown = -1;
function tick() {
  requestAnimationFrame(tick);
  const dt = clock.getDelta();
  const a = state.anim;
  if (a) {
    $('drop').classList.add('hidden');
    // playback waits at a frame whose cluster is still decoding
    if (state.playing && a.available[a.frame]) state.mixer.update(dt);
    if (a.shownFrame !== lastShown) {
      lastShown = a.shownFrame;
      dirty = true;
    }
    updateFrameLabel();
  }
  controls.update();
  if (!dirty) return;
  dirty = false;
  renderer.render(scene, camera);
  state.draws++;
  if (state._firstPending && a && a.shownFrame >= 0) {
    state._firstPending = false;
    state.firstFrameMs = performance.now() - state.openedAt;
    updateStats();
  }
}
tick();

window.smshExample = {
  state, open, openURL, seek, setPlaying, renderer, scene, camera,
  /** The position attribute of the mesh shown, as a plain array (for the tests). */
  positions() {
    let attr = null;
    if (state.object) {
      state.object.traverse((o) => {
        if (!attr && o.isMesh && o.smsh) attr = o.geometry.getAttribute('position');
      });
    }
    return attr ? Array.from(attr.array) : null;
  },
};

const params = new URLSearchParams(location.search);
if (params.get('src')) {
  openURL(params.get('src'), { paused: params.has('paused'), frame: Number(params.get('frame') || 0) });
}
