// The cotangent stiffness and lumped mass, deformation transfer and detail transfer of
// docs/format.md "Decoding procedure" (n-dt, issue 21). Internal to libsmsh.
//
// Every function checks its inputs (finite positions, face indices in range) and its
// results (finite): a defect is smsh::fail(SMSH_ERR_CORRUPT, "stream decodes to invalid
// data: ..."), as the Python decoder's guard raises CorruptStreamError; a caller's shape
// mismatch (rows, a GhostMap of other sizes, apply before set_source / set_rest) is
// SMSH_ERR_INTERNAL. A matrix that rounding makes singular is regularised (1e-13 of its
// largest diagonal), never a crash. The sparse LDL^T uses Eigen's AMD ordering, cached
// per thread for the last pattern (the clusters of a stream usually share it).
//
// apply() is const and thread-safe: several threads may transfer frames of one object.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

namespace smsh {

#ifndef SMSH_POSITIONS
#define SMSH_POSITIONS
using Positions = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
#endif

// "Cotangent stiffness and lumped mass": S (V x V, symmetric, compressed, sorted):
// S_ij = -W_ij (i != j), S_ii = sum_j W_ij. Entries that are exactly 0 (an edge whose
// summed weight is 0, the diagonal of a vertex on no edge) are not stored.
Eigen::SparseMatrix<double> stiffness(const Positions &X, const std::vector<uint32_t> &faces);

// PARAMS.mass values (docs/format.md PARAMS; codec/params.py MassKind).
enum MassKind : int { MASS_VORONOI = 0, MASS_BARYCENTRIC = 1 };

// The lumped masses m (V), floor 1e-8 * mbar applied (all positive). mass: MassKind;
// another value is SMSH_ERR_CORRUPT.
Eigen::VectorXd lumped_mass(const Positions &X, const std::vector<uint32_t> &faces, int mass);

// "Deformation transfer": DT(K, S0 -> P). The target K is factored once (constructor);
// set_source once per cluster (the source at rest); apply per frame (3 right-hand sides).
class DeformationTransfer {
  public:
    DeformationTransfer(const Positions &K, const std::vector<uint32_t> &faces);
    ~DeformationTransfer();
    DeformationTransfer(DeformationTransfer &&) noexcept;
    DeformationTransfer &operator=(DeformationTransfer &&) noexcept;

    void set_source(const Positions &S0);       // the source at rest (Es, delta, Ainv)
    Positions apply(const Positions &P) const;  // DT(K, S0 -> P); needs set_source first

    struct State;

  private:
    std::unique_ptr<State> s_;
};

// The ghost correspondence of docs/format.md "Ghost correspondence" (computed by
// ghost_correspondence, n-ghost; taken here as input).
struct GhostMap {
    Eigen::SparseMatrix<double, Eigen::RowMajor> P;  // V x g prolongation
    std::vector<int64_t> gt;  // per full face: the ghost face it follows, -1 for none
};

// "Detail transfer": the full key-frame K (V x 3) with its faces, the ghost vertices
// kept (increasing full indices), the ghost faces (ghost labels), the correspondence of
// K and the GHOST flag REIMPOSE. Factored once (constructor); set_rest once per detail
// key-frame's rest pose R = G_{detail[d]} (g x 3); apply per frame G_f (g x 3) -> V x 3.
class DetailTransfer {
  public:
    DetailTransfer(const Positions &K, const std::vector<uint32_t> &faces,
                   const std::vector<uint32_t> &kept, const std::vector<uint32_t> &ghost_faces,
                   const GhostMap &map, bool reimpose);
    ~DetailTransfer();
    DetailTransfer(DetailTransfer &&) noexcept;
    DetailTransfer &operator=(DetailTransfer &&) noexcept;

    void set_rest(const Positions &R);          // the ghost at rest (g x 3)
    Positions apply(const Positions &G) const;  // needs set_rest first

    struct State;

  private:
    std::unique_ptr<State> s_;
};

}  // namespace smsh
