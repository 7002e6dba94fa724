"""The multi-resolution ("ghost") scheme of Chen et al. 3.3 (Fig. 8), for big meshes: a
decimated *ghost* of the mesh coded by the single-resolution codec (the *inner stream*),
and a few full-resolution *detail key-frames* whose detail deformation transfer carries
onto every decoded ghost frame. It sits above the single-resolution encoder and decoder:
it imports them, they never import it.

- :mod:`~spectramesh.codec.ghost.format`: the GHOST section (layout in docs/format.md);
- :mod:`~spectramesh.codec.ghost.decoder`: :class:`GhostDecoder`, :func:`decode_ghost`,
  :func:`decode_ghost_frames`, :func:`ghost_stream_info`;
- :mod:`~spectramesh.codec.ghost.encoder`: :func:`ghost_target` (whether a mesh takes the
  scheme) and :func:`encode_ghost`.

Stream: ``PARAMS`` (the full mesh's counts), ``CONNECTIVITY`` (the full faces), ``GHOST``
(the ghost vertices, the detail key-frames and the inner stream). A decoder rebuilds the
correspondence itself, from the decoded detail key-frames: the collapse record is not
sent.
"""

from __future__ import annotations

from .decoder import GhostDecoder, decode_ghost, decode_ghost_frames, ghost_faces, ghost_stream_info
from .encoder import AUTO_GHOST_VERTICES, DEFAULT_GHOST_VERTICES, encode_ghost, ghost_target
from .format import GhostFlags, GhostStream, is_ghost_stream

__all__ = ["AUTO_GHOST_VERTICES", "DEFAULT_GHOST_VERTICES", "GhostDecoder", "GhostFlags",
           "GhostStream", "decode_ghost", "decode_ghost_frames", "encode_ghost", "ghost_faces",
           "ghost_stream_info", "ghost_target", "is_ghost_stream"]
