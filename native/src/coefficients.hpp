// The COEFFICIENTS section of one cluster (docs/format.md "Coefficient tracks",
// "Trajectory blocks", "COEFFICIENTS (tag 7)"): the PREDICTIVE tool's quantised,
// predicted coefficient tracks and the SPECTRAL_PCA / VERTEX_PCA trajectory blocks,
// decoded to what the Python's ClusterState holds before the basis is applied.
#pragma once

#include <cstdint>
#include <vector>

#include "internal.hpp"

namespace smsh {

// Coefficient tracks: C_hat (n, K, 3), row-major (t, k, c). `c_key` is C_key (K, 3)
// row-major; `widths` and `steps` are the cluster's bands (CLUSTERS). `offset` is where
// the payload sits in the stream (error messages). Errors: SMSH_ERR_TRUNCATED,
// SMSH_ERR_CORRUPT, SMSH_ERR_TRAILING as the Python's decode_cluster_coefficients.
std::vector<double> decode_coefficient_tracks(Bytes payload, uint64_t offset, const double *c_key,
                                              uint64_t n, const std::vector<uint64_t> &widths,
                                              const std::vector<double> &steps);

// The key-frame coder's traversal (docs/format.md "KEYFRAMES"; the same fields as the
// KEYFRAMES decoder's Traversal): vertices in coding order; the terms (a, b, c) of vertex
// v are terms[3 i .. 3 i + 2] for i in indptr[v] .. indptr[v+1]-1, indices 0 .. n (n: the
// virtual vertex at the origin), each term on vertices earlier in the order.
struct MeshTraversal {
    std::vector<uint32_t> order;
    std::vector<uint64_t> indptr;
    std::vector<uint32_t> terms;
    uint64_t size() const { return indptr.empty() ? 0 : indptr.size() - 1; }
};

struct TrajectoryShape {
    uint64_t units = 0, frames = 0;
    bool mesh = false;                  // MESH spatial coder (else BANDS)
    const MeshTraversal *traversal = nullptr;  // MESH
    std::vector<uint64_t> bands;        // BANDS: unit band boundaries 0 .. units
    bool mean = false;
};

// Trajectory block: Z_hat (units, 3, frames), row-major (u, c, t). `weight_steps`: one
// per unit band (one for MESH), finite and > 0.
std::vector<double> decode_trajectory_block(Bytes payload, uint64_t offset, const TrajectoryShape &shape,
                                            const std::vector<double> &weight_steps);

// One cluster's decoded coefficients, as ClusterState holds them:
//   PREDICTIVE, SPECTRAL_PCA: C (rows = coded frames, K, 3), (t, k, c) order;
//   VERTEX_PCA: the aligned positions Y (rows = the cluster's frames, V, 3), (t, v, c).
struct ClusterCoefficients {
    int tool = SMSH_TOOL_PREDICTIVE;
    uint64_t rows = 0, cols = 0;  // values: rows * cols * 3
    std::vector<double> values;
};

// `c_key` (k, 3): the projection of the decoded key-frame on its basis (not used for
// VERTEX_PCA); `traversal`: the mesh's (VERTEX_PCA only). `j`: the cluster's index.
ClusterCoefficients decode_cluster_coefficients(const Cluster &c, uint64_t j, Bytes payload,
                                                uint64_t offset, const double *c_key,
                                                const MeshTraversal *traversal);

}  // namespace smsh
