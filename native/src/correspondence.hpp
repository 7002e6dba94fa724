// The ghost correspondence of docs/format.md "Ghost correspondence" (n-ghost, issue 21):
// anchors by a multi-source Dijkstra with the tie rule (lowest source label along tight
// edges), candidate faces, Ericson's closest points, the prolongation P (V x g) and the
// triangle correspondence gt. Internal to libsmsh.
//
// Inputs are checked (finite positions, face indices in range, kept increasing and in
// range, at least one ghost vertex): a defect is smsh::fail(SMSH_ERR_CORRUPT, ...), never
// a crash.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "transfer.hpp"  // Positions, GhostMap (n-dt)

namespace smsh {

// K (V x 3): the detail key-frame; faces: the full faces (3 per face); kept: the full
// index of each ghost vertex (increasing); ghost_faces: the ghost faces (3 per face, in
// ghost labels). P: the unit row e_i for kept[i], a free vertex's barycentric
// coordinates in its face's corner columns (explicit zeros kept, repeated corners
// summed), a 1 in the anchor's column for a free vertex with an anchor and no face, a
// zero row for one without anchor. gt: per full face, its ghost face or -1.
GhostMap ghost_correspondence(const Positions &K, const std::vector<uint32_t> &faces,
                              const std::vector<uint32_t> &kept,
                              const std::vector<uint32_t> &ghost_faces);

// The same, also giving each full vertex's anchor (a ghost label, -1: none).
GhostMap ghost_correspondence(const Positions &K, const std::vector<uint32_t> &faces,
                              const std::vector<uint32_t> &kept,
                              const std::vector<uint32_t> &ghost_faces,
                              std::vector<int64_t> *anchor);

// "Closest point on a triangle" (Ericson 5.1.5, the spec's order of tests and
// operations): barycentric coordinates w of the closest point of p on (a, b, c) and its
// squared distance d2.
struct ClosestPoint {
    double w[3];
    double d2;
};
ClosestPoint closest_point_on_triangle(const double p[3], const double a[3], const double b[3],
                                       const double c[3]);

// The tie tolerances (tau1 for distances, tau2 for squared distances) of the ghost
// faces on the ghost positions Kg = K[kept].
struct TieTolerances {
    double tau1 = 0.0;
    double tau2 = 0.0;
};
TieTolerances tie_tolerances(const Positions &K, const std::vector<uint32_t> &kept,
                             const std::vector<uint32_t> &ghost_faces);

}  // namespace smsh
