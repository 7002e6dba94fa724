// CONNECTIVITY (tag 2): docs/format.md "CONNECTIVITY (tag 2)", methods 0, 1 and 2.
#pragma once

#include <cstdint>
#include <vector>

#include "internal.hpp"

namespace smsh {

// Faces of one CONNECTIVITY payload, row-major (3 per face), exactly as the Python decoder
// (coding/connectivity.py decode_connectivity) returns them; every byte must be used.
// n_vertices / n_faces: the counts of PARAMS (the stored ones must equal them).
// Errors carry section "connectivity" and offsets in the payload, as the Python's.
std::vector<int32_t> decode_connectivity(Bytes payload, uint64_t n_vertices,
                                         uint64_t n_faces);

}  // namespace smsh
