"""meshoptimizer's vertex codec on quantised per-frame deltas (EXT_meshopt_compression style).

What gltfpack does for a vertex stream: positions quantised to integers (16-bit lanes),
vertices put in the order the GPU's vertex cache likes (``reorder_mesh``), each buffer
coded by meshoptimizer's vertex codec (``encodeVertexBuffer``, format version 1), and
the file then deflated in transport (gzip). Here every frame is one buffer of 8-byte
rows (x, y, z as uint16, one zero lane): frame 0 the quantised positions, each later
frame its difference to the previous one, modulo 2**16 (exact on integers, so no drift).
All frames share one quantisation grid (a cube around the whole animation).

The vertex order meshoptimizer's reordering gives is a function of the faces, which the
decoder has (common connectivity section): it reorders again and gets the same
permutation, so the order costs nothing in the stream. This relies on
``meshopt.reorder_mesh`` being deterministic for one library version (it is pure integer
code).

Uses the ``meshopt`` package (a wheel that vendors meshoptimizer's encoder and decoder,
shaped like its JavaScript module); the ``meshoptimizer`` package on PyPI has no wheel
for this platform.

Payload (version 1)::

    u8 bits, u8 codec level, u8 codec version, u8 post (0 none, 1 deflate)
    f64 x 3 grid origin, f64 grid step
    post-processed: per frame blob (meshoptimizer vertex buffer)
"""

from __future__ import annotations

import zlib

import numpy as np

from ..animation import Animation
from ..bitstream import ByteReader, ByteWriter
from ..errors import CorruptStreamError, InputError
from .base import (
    QUANTISER_BITS,
    Codec,
    animation_of,
    bounding_cube,
    check_animation,
    is_large,
    read_frame,
    write_frame,
)

VERSION = 1
_ROW = 8  # bytes per vertex row: 3 x uint16 + one padding lane (rows are multiples of 4)
_POST = {"none": 0, "deflate": 1}
_UNUSED = np.uint32(0xFFFFFFFF)


def _meshopt():
    try:
        import meshopt  # defers meshopt (optional: a missing one fails this baseline only)
    except ImportError as exc:  # an optional dependency of the benchmark
        raise InputError("the meshopt baseline needs the 'meshopt' package "
                         "(pip install meshopt)") from exc
    return meshopt


def cache_order(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """Return the vertex order meshoptimizer's reordering gives: ``order[new] = old``.

    Vertices no face uses come last, in their own order.

    Parameters
    ----------
    F : (m,3) int64
    n_vertices : int

    Returns
    -------
    (n_vertices,) int64 permutation
    """
    mo = _meshopt()
    if len(F) == 0:
        return np.arange(n_vertices, dtype=np.int64)
    _, remap, unique = mo.reorder_mesh(np.ascontiguousarray(F, dtype=np.uint32).reshape(-1),
                                       triangles=True, optsize=False)
    full = np.full(n_vertices, _UNUSED, dtype=np.uint32)  # its remap ends at the last used
    part = np.asarray(remap, dtype=np.uint32)[:n_vertices]
    full[:part.size] = part
    remap = full
    used = remap != _UNUSED
    order = np.empty(n_vertices, dtype=np.int64)
    order[remap[used].astype(np.int64)] = np.flatnonzero(used)
    order[int(unique):] = np.flatnonzero(~used)
    return order


class MeshoptDeltas(Codec):
    """meshoptimizer vertex codec (v1) on per-frame deltas of 16-bit quantised positions."""

    name = "meshopt"
    label = "meshoptimizer deltas"
    reference = ("meshoptimizer vertex codec as in gltfpack / EXT_meshopt_compression, on "
                 "quantised per-frame deltas")
    leaves_out = (
        "gltfpack stores morph targets as deltas to the base mesh; here each frame is a "
        "delta to the previous frame (better for animation). No meshoptimizer filter "
        "(they target normals, quaternions and exponents). Transport compression is zlib "
        "deflate level 9 over the whole stream (what gzip serving does); brotli, which "
        "is somewhat better, is not installed."
    )

    def encode(self, animation, *, bits: int = 12, level: int = 2, codec_version: int = 1,
               post: str = "deflate") -> bytes:
        """Return the stream of ``animation``.

        Parameters
        ----------
        animation : Animation
        bits : int
            Quantisation bits over the animation's bounding cube (1-16).
        level : int
            meshoptimizer vertex codec level (0-3).
        codec_version : int
            meshoptimizer vertex codec format version (0 or 1).
        post : {"deflate", "none"}
            Transport compression of the whole payload.
        """
        anim = check_animation(animation)
        mo = _meshopt()
        if not 1 <= int(bits) <= 16:
            raise InputError(f"bits must be in 1..16, got {bits}")
        if post not in _POST:
            raise InputError(f"post must be one of {sorted(_POST)}, got {post!r}")
        bits, level, codec_version = int(bits), int(level), int(codec_version)
        X = anim.vertices
        origin, extent = bounding_cube(X)
        step = extent / float((1 << bits) - 1) if extent > 0 else 1.0
        q = np.clip(np.rint((X - origin) / step), 0, (1 << bits) - 1).astype(np.int64)
        q = q[:, cache_order(anim.faces, anim.n_vertices)]
        d = np.diff(q, axis=0, prepend=np.zeros((1,) + q.shape[1:], np.int64))
        rows = np.zeros(q.shape[:2] + (4,), dtype=np.uint16)
        rows[..., :3] = (d & 0xFFFF).astype(np.uint16)
        body = ByteWriter()
        for f in range(anim.n_frames):
            body.blob(mo.encode_vertex_buffer_level(rows[f], level, codec_version))
        payload = body.getvalue()
        if post == "deflate":
            payload = zlib.compress(payload, 9)
        w = write_frame(self.name, VERSION, anim)
        w.u8(bits).u8(level).u8(codec_version).u8(_POST[post])
        for x in origin:
            w.f64(float(x))
        w.f64(step)
        w.raw(payload)
        return w.getvalue()

    def decode(self, data) -> Animation:
        """Return the :class:`~spectramesh.Animation` of a stream from :meth:`encode`."""
        mo = _meshopt()
        fr = read_frame(data, self.name, VERSION)
        r = fr.reader
        at = r.pos
        bits = r.u8("bits")
        r.u8("codec level")
        r.u8("codec version")
        post = r.u8("post")
        if not 1 <= bits <= 16 or post not in _POST.values():
            raise r.corrupt(f"bits {bits} / post {post} not valid", at=at)
        origin = np.array([r.f64("grid origin") for _ in range(3)])
        step = r.f64("grid step")
        if not step > 0:
            raise r.corrupt(f"grid step {step} is not positive")
        payload = bytes(r.raw(r.remaining, "payload"))
        if post == _POST["deflate"]:
            d = zlib.decompressobj()
            try:
                # bounded: a frame of V rows never codes to more than ~V*_ROW*2 bytes
                payload = d.decompress(payload, fr.n_frames * (fr.n_vertices * _ROW * 2 + 64))
            except zlib.error as exc:
                raise CorruptStreamError(f"meshopt payload: {exc}") from None
            if d.unconsumed_tail or d.unused_data or not d.eof:
                raise CorruptStreamError("meshopt payload does not inflate cleanly")
        body = ByteReader(payload, section=self.name)
        n = fr.n_vertices
        rows = np.empty((fr.n_frames, n, 4), dtype=np.uint16)
        for f in range(fr.n_frames):
            blob = body.blob("vertex buffer")
            try:
                out = mo.decode_vertex_buffer(bytes(blob), n, _ROW)
            except (ValueError, RuntimeError) as exc:
                raise CorruptStreamError(f"frame {f}: meshopt decode failed: {exc}") from None
            rows[f] = np.asarray(out).view(np.uint16).reshape(n, 4)
        body.expect_end(self.name)
        q = np.cumsum(rows[..., :3], axis=0, dtype=np.uint16)  # wraps modulo 2**16
        if q.size and int(q.max()) > (1 << bits) - 1:
            raise CorruptStreamError("decoded positions outside the quantisation grid")
        order = cache_order(fr.faces, n)
        X = np.empty((fr.n_frames, n, 3))
        X[:, order] = q.astype(np.float64) * step + origin
        return animation_of(fr, X)

    def sweep(self, quick: bool = False, animation=None) -> list[dict]:
        """Bits 6-14 (large sequences: 6-12; quick: 7, 9, 12), codec v1 level 2, deflate."""
        bits = (7, 9, 12) if quick else QUANTISER_BITS[is_large(animation)]
        return [{"bits": b} for b in bits]
