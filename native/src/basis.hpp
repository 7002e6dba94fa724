// The canonical basis of a cluster (docs/format.md "The canonical basis"): the smallest
// eigenpairs of S phi = lambda M phi on the active vertices, the exact component
// indicators as null space, whole eigenvalue clusters, each cluster oriented onto the
// probe hash. A function of the mesh alone: whichever solver finds the pairs, the
// result agrees with the reference decoder's to solver accuracy.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

namespace smsh {

// probe(v, j) of the spec: exact, in [-1, 1).
double probe(uint64_t v, uint64_t j);

struct Basis {
    Eigen::MatrixXd U;        // V x k, column-major; zero rows for inactive vertices
    Eigen::VectorXd evals;    // k, ascending (exact zeros for the null block)
    uint64_t components = 0;  // nc
    double margin = 0;        // smallest normalised singular value of the probe matrices
};

// S: the stiffness (V x V, symmetric, exact zeros absent), m: the masses (V, > 0).
// Throws smsh::Error(SMSH_ERR_CORRUPT) when there is no active vertex or the solver
// fails (the Python's EigenSolverError inside its guard).
Basis canonical_basis(const Eigen::SparseMatrix<double> &S, const Eigen::VectorXd &m,
                      uint64_t k_requested);

}  // namespace smsh
