// MOTION and KEYFRAMES (docs/format.md "MOTION (tag 5)", "KEYFRAMES (tag 4)"): the rigid
// motion of every frame and the key-frames on their quantisation grid. Internal; the
// motion is public through smsh_motion (include/smsh.h), the key-frames are decoded by
// whoever has the faces (CONNECTIVITY).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "internal.hpp"

namespace smsh {

struct Motion {
    std::vector<double> R;  // frames x 9, row-major: R[9f + 3i + j] = (R_f)_{ij}
    std::vector<double> t;  // frames x 3
};

// The MOTION payload of `frames` frames; `offset` is the payload's offset in the stream.
// Every byte must be used. Errors: TRUNCATED, CORRUPT, TRAILING_BYTES, as decode_motion.
Motion decode_motion(Bytes payload, uint64_t frames, uint64_t offset);

// A traversal (docs/format.md "KEYFRAMES", "The traversal"): the residual order and, per
// vertex, its prediction terms (a, b, c) meaning q[a] + q[b] - q[c]; index n is the
// virtual vertex (q = 0).
struct Traversal {
    std::vector<uint32_t> order;   // n vertices, in the order of the residuals
    std::vector<uint64_t> indptr;  // n + 1
    std::vector<uint32_t> terms;   // 3 per term
};

// faces: 3 per face, each index < n_vertices (else SMSH_ERR_INTERNAL: a caller bug).
Traversal greedy_traversal(const std::vector<uint32_t> &faces, uint64_t n_vertices);  // method 1
Traversal legacy_traversal(const std::vector<uint32_t> &faces, uint64_t n_vertices);  // method 0

// The traversals of one mesh, computed on first use and kept (the greedy one is also
// the prediction order of VERTEX_PCA clusters): pass the same cache for the same faces.
struct TraversalCache {
    bool has[2] = {false, false};
    Traversal t[2];  // [0] method 0 (legacy), [1] method 1 (greedy)
    const Traversal &get(int method, const std::vector<uint32_t> &faces, uint64_t n_vertices);
};

// The KEYFRAMES payload (or a ghost stream's detail key-frames blob: pass its section
// name and offset) over the decoded faces: J x n_vertices x 3 positions, row-major.
// n_keyframes: the count the stream must hold (< 0: any). *count_out (if not NULL) gets J.
// cache: the mesh's traversals (NULL: computed here). Every byte must be used. Errors
// as the Python's decode_keyframes.
std::vector<double> decode_keyframes(Bytes payload, const std::vector<uint32_t> &faces,
                                     uint64_t n_vertices, int64_t n_keyframes,
                                     uint64_t offset = 0,
                                     const std::string &section = "KEYFRAMES",
                                     uint32_t *count_out = nullptr,
                                     TraversalCache *cache = nullptr);

// The same, handing each key-frame to `sink` (j, its n_vertices x 3 positions) as soon
// as it is rebuilt and checked, with O(n_vertices) memory: a decoder can check every
// key-frame at open (the Python's error class) and keep only those it needs. A defect
// found later still throws, after the sink saw the key-frames before it. Returns J.
uint32_t decode_keyframes_each(Bytes payload, const std::vector<uint32_t> &faces,
                               uint64_t n_vertices, int64_t n_keyframes, uint64_t offset,
                               const std::string &section, TraversalCache *cache,
                               const std::function<void(uint32_t, const double *)> &sink);

}  // namespace smsh
