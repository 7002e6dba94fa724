/* libsmsh: a decoder of the .smsh animated-mesh stream format (docs/format.md).
 *
 * A C API with a stable ABI: an opaque handle, fixed status codes, structs whose layout
 * is fixed forever (a later version adds new functions and structs, never changes
 * these). Every function is safe on untrusted bytes: a defect of the stream is a status
 * code with a one-line message, never a crash.
 *
 * What it does: every section is read and checked, the decoder limits are enforced at
 * smsh_open, the header, counts, clusters, frame times and bit budget can be read, and
 * faces (smsh_read_faces) and vertex positions (smsh_decode_frames, any frame range, ghost
 * streams included) are decoded. The same sources build to WebAssembly (make web).
 */
#ifndef SMSH_H
#define SMSH_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(__GNUC__)
#pragma GCC visibility push(default) /* the C API is what libsmsh.so exports */
#endif

#define SMSH_API_VERSION 1 /* bumped when functions are added (never removed) */

/* Status codes: fixed forever. 1-6 are the stream-defect classes of the Python
 * decoder (spectramesh.errors, all FormatError: CLI exit code 4); 7 is its
 * DecodeLimitError (exit code 6). */
typedef enum smsh_status {
    SMSH_OK = 0,
    SMSH_ERR_TRUNCATED = 1,           /* TruncatedStreamError */
    SMSH_ERR_BAD_MAGIC = 2,           /* BadMagicError */
    SMSH_ERR_UNSUPPORTED_VERSION = 3, /* UnsupportedVersionError */
    SMSH_ERR_CHECKSUM = 4,            /* ChecksumError */
    SMSH_ERR_CORRUPT = 5,             /* CorruptStreamError */
    SMSH_ERR_TRAILING_BYTES = 6,      /* TrailingBytesError */
    SMSH_ERR_DECODE_LIMIT = 7,        /* DecodeLimitError: beyond the caller's limits */
    SMSH_ERR_INVALID_ARGUMENT = 8,    /* a caller bug (UsageError): NULL, out of range */
    SMSH_ERR_OUT_OF_MEMORY = 9,       /* the system refused an allocation */
    SMSH_ERR_INTERNAL = 10            /* a bug of libsmsh: please report it */
} smsh_status;

/* The Python class name of a status ("CorruptStreamError", "DecodeLimitError", ...;
 * "OK", "UsageError", "MemoryError", "InternalError"); never NULL. */
const char *smsh_status_name(smsh_status status);
/* The exit code of `spectramesh decode` for a status: 0, 4 (stream defects), 6 (limit),
 * 2 (invalid argument), 1 (out of memory, internal). */
int smsh_status_exit_code(smsh_status status);

/* The status and the one-line message of the last call that failed in this thread
 * (SMSH_OK and "" before any failure). The message names the field, the section and
 * the byte offset, as the Python decoder's does; it stays valid until the next failing
 * call in this thread. */
smsh_status smsh_last_error(void);
const char *smsh_last_error_message(void);

/* ------------------------------------------------------------------ decoder limits */

#define SMSH_NO_LIMIT UINT64_MAX

/* What a stream may ask of the decoder (docs/format.md, "Decoder limits"). Layout
 * fixed forever. */
typedef struct smsh_limits {
    uint64_t max_vertices;          /* default 2^22 */
    uint64_t max_vertices_x_bases;  /* default max_memory / 32 */
    uint64_t max_frames_x_vertices; /* default max_memory / 32 */
    uint64_t max_memory;            /* bytes, default 4 GiB */
} smsh_limits;

/* The Python decoder's defaults, safe for untrusted streams. */
void smsh_limits_default(smsh_limits *limits);
/* No limit at all (trusted streams only). */
void smsh_limits_unlimited(smsh_limits *limits);
/* Set max_memory, and the two products to max_memory / 32 (as --max-memory does). */
void smsh_limits_set_max_memory(smsh_limits *limits, uint64_t bytes);

/* --------------------------------------------------------------------- the stream */

typedef struct smsh_stream smsh_stream; /* opaque */

/* Read and check a whole stream: the container (magic, version, CRCs, sections), then
 * the sections that describe it (PARAMS, CLUSTERS, TOOLS, ISOLATED, METADATA; of a ghost
 * stream GHOST and its inner stream), in the Python decoder's order, so that a defect
 * gives the same status as `spectramesh decode`. Then the decoder limits (NULL: the
 * defaults) of opening it, before anything expensive (what the Python Decoder checks when
 * it is created: one frame at a time, one cluster). The bytes are copied.
 * On success *out is a handle for smsh_close; on failure *out is NULL. */
smsh_status smsh_open(const void *data, size_t size, const smsh_limits *limits,
                      smsh_stream **out);
/* Release a handle (NULL is fine). */
void smsh_close(smsh_stream *stream);

/* Whether the stream uses the multi-resolution scheme (a GHOST section). */
int smsh_is_ghost(const smsh_stream *stream);
/* Format version of the stream (for a ghost stream: of its inner stream, as
 * `spectramesh info` reports it). */
void smsh_format_version(const smsh_stream *stream, int *major, int *minor);
uint64_t smsh_stream_bytes(const smsh_stream *stream);
uint32_t smsh_frames(const smsh_stream *stream);
uint32_t smsh_vertices(const smsh_stream *stream); /* of the full mesh */
uint32_t smsh_faces(const smsh_stream *stream);    /* of the full mesh */
uint32_t smsh_clusters(const smsh_stream *stream); /* of the (inner) stream's CLUSTERS */
/* Frames per second; 0 when unknown. */
double smsh_fps(const smsh_stream *stream);
/* PARAMS key-frame method (0 medoid, 1 average) and decoder flags (bit 0 deformation
 * transfer, 1 re-impose, 2 frame choice), of the (inner) stream. */
int smsh_keyframe_method(const smsh_stream *stream);
int smsh_decoder_flags(const smsh_stream *stream);
/* The clip name (UTF-8, not NUL-terminated inside: use *length), NULL when none. */
const char *smsh_name(const smsh_stream *stream, size_t *length);
/* Whether METADATA carries frame times; smsh_frame_times copies them (count must be
 * smsh_frames()). */
int smsh_has_frame_times(const smsh_stream *stream);
smsh_status smsh_frame_times(const smsh_stream *stream, double *out, size_t count);
/* The cluster of a frame, or -1 for a frame out of range. */
int32_t smsh_frame_cluster(const smsh_stream *stream, uint32_t frame);

typedef enum smsh_tool {
    SMSH_TOOL_PREDICTIVE = 0,
    SMSH_TOOL_SPECTRAL_PCA = 1,
    SMSH_TOOL_VERTEX_PCA = 2
} smsh_tool;

/* One cluster of CLUSTERS (and TOOLS). Layout fixed forever. */
typedef struct smsh_cluster_info {
    uint32_t tool;        /* smsh_tool */
    uint32_t frames;      /* frames labelled with this cluster */
    int64_t key_frame;    /* the frame its key-frame reproduces, -1 for none */
    uint32_t k_requested; /* basis size asked of the eigen-solver */
    uint32_t k;           /* basis size (V for VERTEX_PCA) */
    uint32_t bands;       /* frequency bands */
    uint32_t reserved;    /* 0 */
    double step_min, step_max;
    /* trajectory block header (tools 1 and 2): 1 read, 0 none (PREDICTIVE, or an empty
     * payload), -1 unreadable; layout -1 when not a known one (0 trajectory, 1 shape) */
    int32_t block;
    int32_t block_layout;
    uint64_t block_rank;
    double block_step;
} smsh_cluster_info;

smsh_status smsh_cluster(const smsh_stream *stream, uint32_t index, smsh_cluster_info *out);

/* The bit budget of `spectramesh info`: payload bytes per section name in stream order
 * (repeated tags summed), then for a ghost stream GHOST (its own fields),
 * DETAIL_KEYFRAMES and "inner NAME" per inner entry, and "container" last (headers). */
size_t smsh_budget_count(const smsh_stream *stream);
smsh_status smsh_budget_entry(const smsh_stream *stream, size_t index, const char **name,
                              uint64_t *bytes);

/* What a full decode takes with one worker (docs/format.md "Decoder limits"). Layout
 * fixed forever. */
typedef struct smsh_cost {
    uint64_t vertices, faces, clusters, frames, max_bases, vertices_x_bases,
        frames_x_vertices, memory_bytes, workers, memory_per_worker;
} smsh_cost;

void smsh_decode_cost(const smsh_stream *stream, smsh_cost *out);
/* SMSH_OK when a full decode is within `limits` (NULL: the defaults), else
 * SMSH_ERR_DECODE_LIMIT with the message (smsh_last_error_message) naming the limit. */
smsh_status smsh_check_limits(const smsh_stream *stream, const smsh_limits *limits);

/* The ghost scheme (smsh_is_ghost): layout fixed forever. */
typedef struct smsh_ghost_info {
    uint32_t vertices;         /* ghost vertices g */
    uint32_t faces;            /* the ghost's triangles (inner PARAMS) */
    uint32_t detail_keyframes; /* D */
    uint32_t reimpose;         /* 0 or 1 */
    uint64_t inner_bytes;
} smsh_ghost_info;

smsh_status smsh_ghost(const smsh_stream *stream, smsh_ghost_info *out);
/* The frame that detail key-frame d reproduces, or -1. */
int64_t smsh_ghost_detail_frame(const smsh_stream *stream, uint32_t d);

/* ------------------------------------------------ faces (slice: CONNECTIVITY, n-conn) */

/* The faces of the stream (of the full mesh for a ghost stream), row-major, 3 vertex
 * indices per face, exactly as the Python decoder returns them (`spectramesh.decode(...)
 * .faces`: same order, same first corner). n_faces must be smsh_faces(stream); out
 * holds 3 * n_faces values. Decodes CONNECTIVITY each call: methods 0, 1 (the caller's
 * face order) and 2 (`--any-face-order`: the coder's order, as the Python returns it). */
smsh_status smsh_read_faces(const smsh_stream *stream, int32_t *out, size_t n_faces);
/* The same for a bare CONNECTIVITY payload (what coding.connectivity.decode_connectivity
 * reads) with PARAMS' counts; every byte must be used. */
smsh_status smsh_decode_connectivity(const void *payload, size_t size, uint32_t n_vertices,
                                     uint32_t n_faces, int32_t *out);

/* ---------------------------------------------------- n-keys slice: the rigid motion */

/* The rigid motion of every frame (docs/format.md "MOTION (tag 5)"; of the inner stream
 * for a ghost stream): a frame's world positions are R_f x + t_f + origin of its aligned
 * positions x. R gets frames x 9 doubles, row-major (R[9f + 3i + j] = (R_f)_ij, acting on
 * column vectors), t frames x 3; either may be NULL; `frames` must be smsh_frames().
 * Bit-identical to the Python decoder's. Decoded from the MOTION section at each call
 * (6 or more bytes a frame): a defect is a stream status (TRUNCATED, CORRUPT,
 * TRAILING_BYTES), the outputs then untouched. */
smsh_status smsh_motion(const smsh_stream *stream, double *R, double *t, size_t frames);

/* --------------------------------- n-wire slice: the key-frames (KEYFRAMES, tag 4) */

/* How many key-frames the stream holds, J: one per cluster whose tool is not
 * SMSH_TOOL_VERTEX_PCA, key-frame j belonging to the j-th such cluster in cluster order
 * (of the inner stream for a ghost stream; 0 for NULL). */
uint32_t smsh_keyframe_count(const smsh_stream *stream);
/* The key-frames (docs/format.md "KEYFRAMES (tag 4)"), J x V x 3 positions row-major
 * (out[3 (V j + v) + c]), V the vertices of the stream's PARAMS: for a ghost stream
 * those of its inner stream (the ghost mesh, smsh_ghost().vertices), whose key-frames
 * they are; the detail key-frames are not read here. n_values must be J * V * 3 (out
 * may be NULL when it is 0). Bit-identical to the Python Decoder's `keys`. Decodes
 * CONNECTIVITY then KEYFRAMES at each call, in the Python Decoder's order and with its
 * error classes (a KEYFRAMES payload that is not empty when J is 0 is CORRUPT); on a
 * stream defect the contents of out are unspecified. */
smsh_status smsh_keyframes(const smsh_stream *stream, double *out, size_t n_values);

/* ------------------------------------------- vertex positions (issue 21: frames) */

/* Decode frames first .. first + count - 1 into out: count x V x 3 values, row-major
 * (out[3 (V i + v) + c], frame first + i), world positions exactly as the Python
 * `spectramesh.decode(data, frames=range(first, first + count)).vertices` gives them to
 * 1e-6 of the bounding-box diagonal (docs/format.md "Decoding procedure"), vertices in
 * the stream's (the caller's) order. n_values must be count * V * 3. Random access: only
 * the clusters that hold the range are decoded. The handle keeps the decoding state of
 * the last cluster used (its basis and factored transfer: one cluster's working set), so
 * a player that asks for frames one call after another pays for a cluster once; a handle
 * is therefore not to be used by two threads at once (open one per thread). The stream
 * is checked as the Python decoder checks it (same status class on a defect); on failure
 * the contents of out are unspecified. */
smsh_status smsh_decode_frames(smsh_stream *stream, uint32_t first, uint32_t count,
                               double *out, size_t n_values);
/* The same into a float buffer (computed in double, rounded at the end). */
smsh_status smsh_decode_frames_f32(smsh_stream *stream, uint32_t first, uint32_t count,
                                   float *out, size_t n_values);
/* Threads for the clusters of one smsh_decode_frames call (default 1: the caller's
 * thread only; 0: one per core). Each thread holds one cluster's state, so memory grows
 * with the count (smsh_decode_cost's memory_per_worker each); the frames are the same
 * whatever the count. A defect is reported as the first cluster's in frame order. */
smsh_status smsh_set_threads(smsh_stream *stream, uint32_t threads);

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#ifdef __cplusplus
}
#endif

#endif /* SMSH_H */
