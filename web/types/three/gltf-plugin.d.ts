// Types of spectramesh-web/three/gltf-plugin (web/src/three/gltf-plugin.js).
import type { GLTF, GLTFLoaderPlugin, GLTFParser } from 'three/examples/jsm/loaders/GLTFLoader.js';
import type { SMSHDecoderOptions } from './SMSHLoader.js';

/** 'SMSH_vertex_animation' (docs/gltf-extension.md). */
export const SMSH_EXTENSION: string;

/**
 * GLTFLoader plugin: `loader.register(parser => new SMSHGLTFPlugin(parser))`. Each mesh
 * primitive carrying the extension plays its stream: `gltf.animations` gets a clip
 * (`clip.userData.smsh` is the SMSHVertexAnimation, `mesh.smsh` too) for an
 * AnimationMixer on `gltf.scene`.
 */
export class SMSHGLTFPlugin implements GLTFLoaderPlugin {
  constructor(parser: GLTFParser, decoderOptions?: SMSHDecoderOptions);
  readonly name: string;
  parser: GLTFParser;
  decoderOptions: SMSHDecoderOptions;
  afterRoot(result: GLTF): Promise<void>;
}
