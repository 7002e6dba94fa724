/**
 * three.js loader of `.smsh` streams (spectramesh's animated-mesh format), in the shape of
 * `GLTFLoader` / `DRACOLoader`: `load(url, onLoad, onProgress, onError)`, `loadAsync(url)`,
 * `parse(buffer, onLoad, onError)`, `parseAsync(buffer)`.
 *
 * The result is an {@link SMSHMesh}: a `THREE.Mesh` whose indexed `BufferGeometry` holds
 * the stream's faces and vertices in the stream's order, and whose `animations[0]` is an
 * `AnimationClip` that a `THREE.AnimationMixer` plays. The clip's one track is a discrete
 * `NumberKeyframeTrack` on the mesh's `smshFrame` property (frame f at the stream's time of
 * frame f); setting `smshFrame` copies that frame of the decoded vertex cache into the
 * position attribute. Why not morph targets: see docs/web.md ("Why a frame track, not
 * morph targets") — F morph targets keep every frame twice (the attributes, and a float
 * RGBA texture on the GPU, 16 bytes a vertex a frame) and the vertex shader walks all F
 * influences per vertex; the frame track keeps the decoded frames once (12 bytes a vertex
 * a frame, in JS) and uploads one frame (12 bytes a vertex) when it changes.
 *
 * Decoding runs in a Web Worker (spectramesh-web's `decode`), cluster by cluster: the
 * loader hands the mesh over as soon as the first decoded frames arrive, and the frames of
 * later clusters fill in while it plays (`mesh.smsh.decoded` resolves when all are in).
 *
 * @module spectramesh-web/three/SMSHLoader
 */
import {
  AnimationClip,
  BufferAttribute,
  BufferGeometry,
  Box3,
  DoubleSide,
  DynamicDrawUsage,
  EventDispatcher,
  FileLoader,
  InterpolateDiscrete,
  Loader,
  Mesh,
  MeshStandardMaterial,
  NumberKeyframeTrack,
  Sphere,
  Vector3,
} from 'three';
import { decode, loadSmsh, SmshStream } from '../index.js';

/** Frame rate assumed for the clip of a stream that gives none (its fps is 0). */
export const DEFAULT_FPS = 30;

/**
 * Decoder options the loader and the glTF plugin use unless told otherwise: at most 8
 * frames per decode call, so that the first frames show once the first cluster's basis
 * is built rather than after all its frames (the total is the same).
 */
export const DECODER_DEFAULTS = Object.freeze({ chunkFrames: 8 });

const now = () => (typeof performance !== 'undefined' ? performance.now() : Date.now());

/**
 * Read what a stream is made of without decoding its frames: counts, fps, times, name and
 * the faces. Opens the stream on this thread (the faces are needed before any frame).
 *
 * @param {Uint8Array} bytes the `.smsh` stream
 * @param {{wasmURL?: string|URL, wasmBinary?: ArrayBuffer|Uint8Array, limits?: object}} [options]
 * @returns {Promise<import('./SMSHLoader').SMSHHeader>}
 */
export async function readSMSHHeader(bytes, { wasmURL, wasmBinary, limits } = {}) {
  const module = await loadSmsh(wasmBinary ? { wasmBinary } : wasmURL ? { wasmURL } : {});
  const stream = SmshStream.open(module, bytes, limits ? { limits } : {});
  try {
    return {
      frameCount: stream.frameCount,
      vertexCount: stream.vertexCount,
      faceCount: stream.faceCount,
      fps: stream.fps,
      name: stream.name,
      times: stream.times,
      faces: stream.faces(),
    };
  } finally {
    stream.close();
  }
}

/**
 * The decoded vertex cache of one stream, driving the position attribute of a geometry.
 * Dispatches `progress` ({decoded, total}) as frames arrive, `decoded` when all are in,
 * `error` ({error}) when a later cluster fails, `frame` ({frame}) when the shown frame
 * changes.
 */
export class SMSHVertexAnimation extends EventDispatcher {
  /**
   * @param {BufferGeometry} geometry its `position` attribute is replaced by a dynamic
   *   float32 one of the stream's vertex count (which it must have: same vertex order)
   * @param {{frameCount: number, vertexCount: number, fps: number,
   *   times: Float64Array|null, name: string|null}} header
   */
  constructor(geometry, header) {
    super();
    const { frameCount, vertexCount } = header;
    /** @type {BufferGeometry} */
    this.geometry = geometry;
    /** Frames of the stream. */
    this.frameCount = frameCount;
    /** Vertices of a frame. */
    this.vertexCount = vertexCount;
    /** Frames per second of the stream; 0 when it does not say (the clip then uses 30). */
    this.fps = header.fps || 0;
    /** Times of the frames in seconds (the stream's METADATA), or null. */
    this.times = header.times || null;
    /** The clip name, or null. */
    this.name = header.name || null;
    /** Every frame, `frameCount * vertexCount * 3` floats, filled as the frames decode. */
    this.positions = new Float32Array(frameCount * vertexCount * 3);
    /** 1 for each decoded frame. */
    this.available = new Uint8Array(frameCount);
    /** How many frames are decoded. */
    this.decodedCount = 0;
    /** Whether the vertex normals are recomputed for each frame shown (default true). */
    this.computeNormals = true;
    /** Milliseconds from the start of the decode to the first frame shown, and to the last. */
    this.stats = { firstFrameMs: NaN, decodeMs: NaN };
    this._requested = 0;
    this._shown = -1;
    this._box = new Box3();
    const old = geometry.getAttribute('position');
    const attr = new BufferAttribute(new Float32Array(vertexCount * 3), 3);
    if (old && old.count === vertexCount) {
      for (let i = 0; i < vertexCount; i++) attr.setXYZ(i, old.getX(i), old.getY(i), old.getZ(i));
    }
    attr.setUsage(DynamicDrawUsage);
    geometry.setAttribute('position', attr);
    let resolve, reject;
    /** Resolves when every frame is decoded; rejects with the SmshError of a failed decode. */
    this.decoded = new Promise((res, rej) => { resolve = res; reject = rej; });
    this.decoded.catch(() => {}); // a player that never awaits it gets the 'error' event
    this._settle = { resolve, reject };
  }

  /** The frame last asked for (shown once decoded). */
  get frame() {
    return this._requested;
  }

  set frame(value) {
    this.seek(value);
  }

  /** The frame the position attribute holds now, -1 before the first. */
  get shownFrame() {
    return this._shown;
  }

  /** Whether every frame is decoded. */
  get complete() {
    return this.decodedCount === this.frameCount;
  }

  /** Frame rate of the clip: the stream's, else {@link DEFAULT_FPS}. */
  get clipFps() {
    return this.fps > 0 ? this.fps : DEFAULT_FPS;
  }

  /**
   * Show frame `frame` (rounded, clamped to the stream): now if it is decoded, else as
   * soon as it is (the attribute keeps the frame shown until then).
   * @param {number} frame
   */
  seek(frame) {
    let f = Math.round(Number(frame));
    if (!Number.isFinite(f)) f = 0;
    f = Math.min(Math.max(f, 0), this.frameCount - 1);
    this._requested = f;
    if (this.available[f]) this._show(f);
  }

  /**
   * The clip time (seconds from the clip's start) of a frame.
   * @param {number} frame
   */
  timeOf(frame) {
    if (this.times) return this.times[frame] - this.times[0];
    return frame / this.clipFps;
  }

  /**
   * An `AnimationClip` playing every frame at its time, for an `AnimationMixer` whose root
   * is (or contains) the object that has the `smshFrame` property.
   * @param {string} [trackName] `'.smshFrame'` for the mixer's root, else
   *   `'<object name or uuid>.smshFrame'`
   */
  createClip(trackName = '.smshFrame') {
    const F = this.frameCount;
    const times = new Float32Array(F);
    const values = new Float32Array(F);
    for (let f = 0; f < F; f++) {
      times[f] = this.timeOf(f);
      values[f] = f;
    }
    const last = F > 1 ? this.timeOf(F - 1) - this.timeOf(F - 2) : 1 / this.clipFps;
    const track = new NumberKeyframeTrack(trackName, times, values, InterpolateDiscrete);
    // the last frame is shown for one frame's time, as the others are
    return new AnimationClip(this.name || 'smsh', this.timeOf(F - 1) + last, [track]);
  }

  /**
   * Make `object.smshFrame` read and set this animation's frame (what the clip's track
   * drives) and `object.smsh` this animation.
   * @param {import('three').Object3D} object
   */
  attach(object) {
    const anim = this;
    Object.defineProperty(object, 'smshFrame', {
      configurable: true,
      enumerable: false,
      get() { return anim.frame; },
      set(v) { anim.seek(v); },
    });
    object.smsh = this;
    return object;
  }

  /**
   * Decode `bytes` (the same stream as the header) into this cache: resolves when the
   * first frames are shown (the rest keep coming; see {@link decoded}).
   * @param {Uint8Array} bytes
   * @param {object} [options] spectramesh-web `decode` options (worker, wasmURL, limits)
   */
  start(bytes, options = {}) {
    const t0 = now();
    // dispose() stops the decode (and its Worker) unless the caller brought a signal
    this._abort = typeof AbortController === 'function' && !options.signal ? new AbortController() : null;
    if (this._abort) options = { ...options, signal: this._abort.signal };
    let first, firstFailed;
    const firstFrame = new Promise((res, rej) => { first = res; firstFailed = rej; });
    this._onFirst = () => {
      this.stats.firstFrameMs = now() - t0;
      first(this);
    };
    decode(bytes, { ...options, onProgress: (c) => this._chunk(c) }).then((result) => {
      if (!this._disposed && !this.complete && result && result.positions) {
        // a decode that gave no (or not every) chunk: take the frames from the result
        this._chunk({ first: 0, count: this.frameCount, positions: result.positions });
      }
      this.stats.decodeMs = now() - t0;
      this.dispatchEvent({ type: 'decoded' });
      this._settle.resolve(this);
    }, (error) => {
      firstFailed(error);
      this._settle.reject(error);
      if (!this._disposed) this.dispatchEvent({ type: 'error', error });
    });
    return firstFrame;
  }

  _chunk({ first, count, positions }) {
    if (this._disposed) return;
    const n = this.vertexCount * 3;
    if (this.decodedCount === 0 && positions.buffer.byteLength === this.positions.byteLength &&
        positions.byteOffset === first * n * 4) {
      // decode() hands views of its result's array: keep that one, not a second copy
      this.positions = new Float32Array(positions.buffer);
      this._adopted = true;
    } else if (!this._adopted || positions.buffer !== this.positions.buffer) {
      this.positions.set(positions.subarray(0, count * n), first * n);
    }
    let added = 0;
    for (let f = first; f < first + count; f++) {
      if (!this.available[f]) {
        this.available[f] = 1;
        added++;
      }
    }
    this.decodedCount += added;
    this._growBounds(positions, count * n);
    if (this._shown < 0 || (this._requested !== this._shown && this.available[this._requested])) {
      this._show(this.available[this._requested] ? this._requested : first);
      if (this._onFirst) {
        const f = this._onFirst;
        this._onFirst = null;
        f();
      }
    }
    this.dispatchEvent({ type: 'progress', decoded: this.decodedCount, total: this.frameCount });
  }

  _growBounds(p, n) {
    const b = this._box;
    for (let i = 0; i < n; i += 3) {
      const x = p[i], y = p[i + 1], z = p[i + 2];
      if (x < b.min.x) b.min.x = x;
      if (x > b.max.x) b.max.x = x;
      if (y < b.min.y) b.min.y = y;
      if (y > b.max.y) b.max.y = y;
      if (z < b.min.z) b.min.z = z;
      if (z > b.max.z) b.max.z = z;
    }
    // the bounds of every decoded frame: frustum culling and camera fitting see the motion
    const g = this.geometry;
    g.boundingBox = b.clone();
    g.boundingSphere = b.getBoundingSphere(g.boundingSphere || new Sphere(new Vector3(), 0));
  }

  _show(f) {
    const n = this.vertexCount * 3;
    const attr = this.geometry.getAttribute('position');
    attr.array.set(this.positions.subarray(f * n, (f + 1) * n));
    attr.needsUpdate = true;
    if (this.computeNormals && this.geometry.index) this.geometry.computeVertexNormals();
    this._shown = f;
    this.dispatchEvent({ type: 'frame', frame: f });
  }

  /** Stop the decode and drop the decoded frames (the geometry stays as shown). */
  dispose() {
    this._disposed = true;
    if (this._abort) this._abort.abort();
    this.positions = new Float32Array(0);
    this.available = new Uint8Array(this.frameCount);
  }
}

/**
 * A `THREE.Mesh` playing a `.smsh` stream: `smsh` is its {@link SMSHVertexAnimation},
 * `smshFrame` the frame shown, `animations[0]` the clip for an `AnimationMixer`.
 */
export class SMSHMesh extends Mesh {
  /**
   * @param {BufferGeometry} geometry
   * @param {import('three').Material} material
   * @param {SMSHVertexAnimation} animation
   */
  constructor(geometry, material, animation) {
    super(geometry, material);
    this.type = 'SMSHMesh';
    /** @type {SMSHVertexAnimation} */
    this.smsh = animation || null;
    if (animation) {
      this.name = animation.name || '';
      this.animations = [animation.createClip('.smshFrame')];
    }
  }

  /** A clone shares the geometry, hence the animation (as Mesh.clone shares geometry). */
  copy(source, recursive) {
    super.copy(source, recursive);
    this.smsh = source.smsh;
    return this;
  }

  /** The frame shown (what the clip's track sets). */
  get smshFrame() {
    return this.smsh ? this.smsh.frame : 0;
  }

  set smshFrame(value) {
    if (this.smsh) this.smsh.seek(value);
  }
}

/** Loads `.smsh` streams as {@link SMSHMesh} objects. */
export class SMSHLoader extends Loader {
  /** @param {import('three').LoadingManager} [manager] */
  constructor(manager) {
    super(manager);
    this.decoderOptions = { ...DECODER_DEFAULTS };
    /** Material of the meshes made (default: a grey `MeshStandardMaterial`, both sides). */
    this.material = null;
  }

  /**
   * Options of spectramesh-web's `decode` (and of `loadSmsh`): `wasmURL`, `wasmBinary`,
   * `worker`, `limits`.
   * @param {object} options
   */
  setDecoderOptions(options) {
    this.decoderOptions = { ...DECODER_DEFAULTS, ...options };
    return this;
  }

  /** @param {import('three').Material|null} material */
  setMaterial(material) {
    this.material = material;
    return this;
  }

  /**
   * @param {string} url
   * @param {(mesh: SMSHMesh) => void} onLoad called with the mesh once its first frames
   *   are decoded
   * @param {(event: ProgressEvent) => void} [onProgress] the download's progress
   * @param {(error: Error) => void} [onError] an SmshError (`kind`, the decoder's message)
   *   or the download's error
   */
  load(url, onLoad, onProgress, onError) {
    const loader = new FileLoader(this.manager);
    loader.setPath(this.path);
    loader.setResponseType('arraybuffer');
    loader.setRequestHeader(this.requestHeader);
    loader.setWithCredentials(this.withCredentials);
    // as GLTFLoader: the manager sees the url until the mesh is made (or fails)
    const fail = (e) => {
      if (onError) onError(e);
      else console.error(e);
      this.manager.itemError(url);
      this.manager.itemEnd(url);
    };
    this.manager.itemStart(url);
    loader.load(url, (buffer) => {
      this.parseAsync(buffer).then((mesh) => {
        onLoad(mesh);
        this.manager.itemEnd(url);
      }, fail);
    }, onProgress, fail);
  }

  /**
   * @param {ArrayBuffer|Uint8Array} buffer the `.smsh` bytes (copied: the buffer stays usable)
   * @param {(mesh: SMSHMesh) => void} onLoad
   * @param {(error: Error) => void} [onError]
   */
  parse(buffer, onLoad, onError) {
    this.parseAsync(buffer).then(onLoad, (e) => {
      if (onError) onError(e);
      else console.error(e);
    });
  }

  /**
   * @param {ArrayBuffer|Uint8Array} buffer
   * @returns {Promise<SMSHMesh>} once the first frames are shown
   */
  async parseAsync(buffer) {
    const bytes = buffer instanceof Uint8Array ? buffer.slice() : new Uint8Array(buffer.slice(0));
    const header = await readSMSHHeader(bytes, this.decoderOptions);
    const geometry = new BufferGeometry();
    geometry.setIndex(new BufferAttribute(header.faces, 1));
    const animation = new SMSHVertexAnimation(geometry, header);
    const material = this.material ||
      new MeshStandardMaterial({ color: 0xb8b8b8, roughness: 0.65, metalness: 0.0, side: DoubleSide });
    const mesh = new SMSHMesh(geometry, material, animation);
    await animation.start(bytes, this.decoderOptions);
    return mesh;
  }
}
