/**
 * A `GLTFLoader` plugin for the `SMSH_vertex_animation` extension (docs/gltf-extension.md):
 * a mesh primitive that carries a `.smsh` stream in a buffer view beside its plain
 * geometry (the rest pose) plays it.
 *
 * ```js
 * const loader = new GLTFLoader();
 * loader.register((parser) => new SMSHGLTFPlugin(parser));
 * const gltf = await loader.loadAsync('clip.glb');
 * const mixer = new AnimationMixer(gltf.scene);
 * mixer.clipAction(gltf.animations.find((c) => c.userData.smsh)).play();
 * ```
 *
 * For each such primitive the plugin decodes the stream (spectramesh-web's `decode`, in a
 * Worker), drives the primitive's `position` attribute (replaced by a dynamic float32 one,
 * same vertex order), and appends to `gltf.animations` an `AnimationClip` whose track sets
 * the mesh's `smshFrame` (the mesh is found by its uuid, so the mixer's root is
 * `gltf.scene`); the mesh gets `mesh.smsh`, its {@link SMSHVertexAnimation}. The load
 * resolves once each stream's first frames are shown; `mesh.smsh.decoded` resolves when all
 * are in. A stream that fails rejects the load with its SmshError (kind, the decoder's
 * one-line message). Without the plugin, `GLTFLoader` shows the rest pose: the extension is
 * in `extensionsUsed`, not `extensionsRequired`.
 *
 * @module spectramesh-web/three/gltf-plugin
 */
import { DECODER_DEFAULTS, readSMSHHeader, SMSHVertexAnimation } from './SMSHLoader.js';

/** The extension's name. */
export const SMSH_EXTENSION = 'SMSH_vertex_animation';

export class SMSHGLTFPlugin {
  /**
   * @param {object} parser the `GLTFParser` (`loader.register(parser => new SMSHGLTFPlugin(parser))`)
   * @param {object} [decoderOptions] options of spectramesh-web's `decode`: `wasmURL`,
   *   `wasmBinary`, `worker`, `limits`
   */
  constructor(parser, decoderOptions = {}) {
    this.name = SMSH_EXTENSION;
    this.parser = parser;
    this.decoderOptions = { ...DECODER_DEFAULTS, ...decoderOptions };
  }

  /**
   * The primitives that carry the extension: [{mesh, primitive, ext}] of the JSON.
   * @returns {Array<{mesh: number, primitive: number, ext: {bufferView: number, restFrame?: number}}>}
   */
  _extended() {
    const out = [];
    const meshes = this.parser.json.meshes || [];
    meshes.forEach((m, mi) => {
      (m.primitives || []).forEach((p, pi) => {
        const ext = p.extensions && p.extensions[SMSH_EXTENSION];
        if (ext) out.push({ mesh: mi, primitive: pi, ext });
      });
    });
    return out;
  }

  /** @param {object} result the glTF (scene, animations, ...) before onLoad */
  async afterRoot(result) {
    const wanted = this._extended();
    if (!wanted.length) return;
    const parser = this.parser;
    // the scene's meshes of each extended primitive (a mesh used by two nodes is two objects
    // sharing one geometry: one animation per geometry)
    const found = new Map();
    for (const scene of result.scenes) {
      scene.traverse((obj) => {
        if (!obj.isMesh) return;
        const a = parser.associations.get(obj);
        if (!a || a.meshes === undefined) return;
        const w = wanted.find((x) => x.mesh === a.meshes && x.primitive === (a.primitives || 0));
        if (!w) return;
        if (!found.has(w)) found.set(w, []);
        found.get(w).push(obj);
      });
    }
    await Promise.all([...found].map(async ([w, objects]) => {
      if (!Number.isInteger(w.ext.bufferView)) {
        throw new Error(`${SMSH_EXTENSION}: mesh ${w.mesh} primitive ${w.primitive} has no bufferView`);
      }
      const view = await parser.getDependency('bufferView', w.ext.bufferView);
      const bytes = new Uint8Array(view.slice(0)); // a copy: the decoder may take it
      const header = await readSMSHHeader(bytes, this.decoderOptions);
      const byGeometry = new Map();
      for (const obj of objects) {
        const pos = obj.geometry.getAttribute('position');
        if (!pos || pos.count !== header.vertexCount) {
          throw new Error(`${SMSH_EXTENSION}: mesh ${w.mesh} primitive ${w.primitive} has ` +
            `${pos ? pos.count : 0} vertices, its stream ${header.vertexCount}`);
        }
        if (!byGeometry.has(obj.geometry)) byGeometry.set(obj.geometry, []);
        byGeometry.get(obj.geometry).push(obj);
      }
      for (const [geometry, objs] of byGeometry) {
        const anim = new SMSHVertexAnimation(geometry, header);
        anim.restFrame = Number.isInteger(w.ext.restFrame) ? w.ext.restFrame : 0;
        anim.seek(anim.restFrame);
        for (const obj of objs) {
          anim.attach(obj);
          const clip = anim.createClip(`${obj.uuid}.smshFrame`);
          clip.name = header.name || obj.name || `smsh ${w.mesh}`;
          clip.userData = { smsh: anim, mesh: w.mesh, primitive: w.primitive };
          result.animations.push(clip);
        }
        await anim.start(bytes.slice(), this.decoderOptions);
      }
    }));
  }
}
