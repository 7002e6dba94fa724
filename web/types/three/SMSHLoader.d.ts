// Types of spectramesh-web/three/SMSHLoader (web/src/three/SMSHLoader.js).
import {
  AnimationClip,
  BufferGeometry,
  EventDispatcher,
  Loader,
  LoadingManager,
  Material,
  Mesh,
  Object3D,
} from 'three';
import type { DecodeOptions } from '../index.js';

/** Frame rate assumed for the clip of a stream that gives none (its fps is 0): 30. */
export const DEFAULT_FPS: number;

/** Decoder options used unless told otherwise: `{chunkFrames: 8}`. */
export const DECODER_DEFAULTS: Readonly<SMSHDecoderOptions>;

/** What `readSMSHHeader` reads of a stream without decoding its frames. */
export interface SMSHHeader {
  frameCount: number;
  vertexCount: number;
  faceCount: number;
  /** Frames per second; 0 when the stream does not say. */
  fps: number;
  name: string | null;
  /** Frame times in seconds (METADATA), or null. */
  times: Float64Array | null;
  /** 3 vertex indices per face, the stream's order. */
  faces: Uint32Array;
}

/** Options of the decoder (spectramesh-web `decode` / `loadSmsh`). */
export type SMSHDecoderOptions = Pick<DecodeOptions, 'wasmURL' | 'wasmBinary' | 'worker' | 'limits' | 'chunkFrames'>;

/** Counts, fps, times, name and faces of a stream (opened on this thread). */
export function readSMSHHeader(bytes: Uint8Array, options?: SMSHDecoderOptions): Promise<SMSHHeader>;

export interface SMSHVertexAnimationEventMap {
  progress: { decoded: number; total: number };
  decoded: {};
  error: { error: Error };
  frame: { frame: number };
}

/** The decoded vertex cache of one stream, driving a geometry's position attribute. */
export class SMSHVertexAnimation extends EventDispatcher<SMSHVertexAnimationEventMap> {
  constructor(geometry: BufferGeometry, header: Omit<SMSHHeader, 'faces' | 'faceCount'>);
  readonly geometry: BufferGeometry;
  readonly frameCount: number;
  readonly vertexCount: number;
  /** The stream's fps; 0 when unknown (the clip then runs at DEFAULT_FPS). */
  readonly fps: number;
  readonly times: Float64Array | null;
  readonly name: string | null;
  /** frameCount * vertexCount * 3 floats, filled as frames decode. */
  positions: Float32Array;
  /** 1 for each decoded frame. */
  available: Uint8Array;
  decodedCount: number;
  /** Recompute vertex normals for each frame shown (default true). */
  computeNormals: boolean;
  /** ms from the start of the decode to the first frame in the attribute, and to the last. */
  stats: { firstFrameMs: number; decodeMs: number };
  /** For the glTF plugin: the frame the primitive's POSITION holds. */
  restFrame?: number;
  /** Resolves when every frame is decoded; rejects with the decode's SmshError. */
  readonly decoded: Promise<SMSHVertexAnimation>;
  /** The frame last asked for (shown once decoded). Setting it seeks. */
  frame: number;
  /** The frame in the position attribute now, -1 before the first. */
  readonly shownFrame: number;
  readonly complete: boolean;
  readonly clipFps: number;
  /** Show a frame (rounded, clamped) now if decoded, else as soon as it is. */
  seek(frame: number): void;
  /** Clip time (s from the clip's start) of a frame. */
  timeOf(frame: number): number;
  /** A discrete clip on `<trackName>` (default '.smshFrame': the mixer's root). */
  createClip(trackName?: string): AnimationClip;
  /** Give `object` the `smshFrame` property (what the clip drives) and `smsh` (this). */
  attach<T extends Object3D>(object: T): T & { smshFrame: number; smsh: SMSHVertexAnimation };
  /** Decode `bytes` into the cache; resolves once the first frames are shown. */
  start(bytes: Uint8Array, options?: SMSHDecoderOptions): Promise<SMSHVertexAnimation>;
  dispose(): void;
}

/** A Mesh playing a .smsh stream; `animations[0]` is its clip for an AnimationMixer. */
export class SMSHMesh extends Mesh {
  constructor(geometry?: BufferGeometry, material?: Material, animation?: SMSHVertexAnimation);
  /** Its animation (shared by clones; what the loader always sets). */
  smsh: SMSHVertexAnimation;
  /** The frame shown; what the clip's track sets. */
  smshFrame: number;
}

/** Loads .smsh streams as SMSHMesh objects (the shape of GLTFLoader / DRACOLoader). */
export class SMSHLoader extends Loader<SMSHMesh> {
  constructor(manager?: LoadingManager);
  decoderOptions: SMSHDecoderOptions;
  material: Material | null;
  setDecoderOptions(options: SMSHDecoderOptions): this;
  setMaterial(material: Material | null): this;
  load(
    url: string,
    onLoad: (mesh: SMSHMesh) => void,
    onProgress?: (event: ProgressEvent) => void,
    onError?: (error: unknown) => void,
  ): void;
  parse(buffer: ArrayBuffer | Uint8Array, onLoad: (mesh: SMSHMesh) => void, onError?: (error: unknown) => void): void;
  /** Resolves once the first frames are shown; `mesh.smsh.decoded` when all are. */
  parseAsync(buffer: ArrayBuffer | Uint8Array): Promise<SMSHMesh>;
}
