// The canonical basis against the Python reference (vectors: make_basis_vectors.py).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "basis.hpp"
#include "internal.hpp"

namespace {

struct Vector {
    Eigen::SparseMatrix<double> S;
    Eigen::VectorXd m, evals;
    Eigen::MatrixXd U;
    uint64_t k_requested = 0;
};

bool load(const std::string &path, Vector &v) {
    FILE *f = std::fopen(path.c_str(), "rb");
    if (!f) return false;
    std::vector<double> d;
    double x;
    while (std::fread(&x, 8, 1, f) == 1) d.push_back(x);
    std::fclose(f);
    size_t at = 0;
    const auto V = Eigen::Index(d[0]), nnz = Eigen::Index(d[1]), k = Eigen::Index(d[3]);
    v.k_requested = uint64_t(d[2]);
    at = 4;
    std::vector<Eigen::Triplet<double>> t;
    for (Eigen::Index i = 0; i < nnz; ++i, at += 3) t.emplace_back(Eigen::Index(d[at]), Eigen::Index(d[at + 1]), d[at + 2]);
    v.S.resize(V, V);
    v.S.setFromTriplets(t.begin(), t.end());
    v.m = Eigen::Map<Eigen::VectorXd>(d.data() + at, V);
    at += size_t(V);
    v.U = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(d.data() + at, V, k);
    at += size_t(V * k);
    v.evals = Eigen::Map<Eigen::VectorXd>(d.data() + at, k);
    return true;
}

void check(const std::string &path) {
    Vector v;
    ASSERT_TRUE(load(path, v)) << path;
    smsh::Basis b = smsh::canonical_basis(v.S, v.m, v.k_requested);
    ASSERT_EQ(b.U.cols(), v.U.cols()) << path;
    // U^T M U = I
    Eigen::MatrixXd G = b.U.transpose() * v.m.asDiagonal() * b.U;
    EXPECT_LT((G - Eigen::MatrixXd::Identity(G.rows(), G.cols())).cwiseAbs().maxCoeff(), 1e-9) << path;
    for (Eigen::Index j = 0; j < b.evals.size(); ++j)
        EXPECT_NEAR(b.evals[j], v.evals[j], 1e-9 * std::max(1.0, std::abs(v.evals[j]))) << path << " eigenvalue " << j;
    // columns agree in the M norm (they are M-unit vectors)
    double worst = 0;
    Eigen::Index at = 0;
    for (Eigen::Index j = 0; j < b.U.cols(); ++j) {
        Eigen::VectorXd d = b.U.col(j) - v.U.col(j);
        double e = std::sqrt(d.dot(v.m.asDiagonal() * d));
        if (e > worst) worst = e, at = j;
    }
    EXPECT_LT(worst, 1e-7) << path << " column " << at;
}

}  // namespace

TEST(Basis, ProbeHash) {
    EXPECT_EQ(smsh::probe(0, 0), -0.05532035403458946);
    EXPECT_EQ(smsh::probe(0, 1), 0.3277664240392997);
    EXPECT_EQ(smsh::probe(1, 0), -0.34471602744825747);
    EXPECT_EQ(smsh::probe(12345, 2), -0.49723055867169896);
    EXPECT_EQ(smsh::probe(67108863, 7), -0.9676266228676298);
}

TEST(Basis, SphereDense) { check(SMSH_TEST_DATA "/basis_sphere_dense.bin"); }
TEST(Basis, SphereSlices) { check(SMSH_TEST_DATA "/basis_sphere_slices.bin"); }
TEST(Basis, GridDense) { check(SMSH_TEST_DATA "/basis_grid_dense.bin"); }
TEST(Basis, GridSlices) { check(SMSH_TEST_DATA "/basis_grid_slices.bin"); }

// A large vector (samba, K = 600) kept out of the repository: SMSH_BASIS_BIG=path
TEST(Basis, Big) {
    const char *p = std::getenv("SMSH_BASIS_BIG");
    if (!p) GTEST_SKIP() << "SMSH_BASIS_BIG not set";
    check(p);
}

TEST(Basis, NoActiveVertex) {
    Eigen::SparseMatrix<double> S(3, 3);
    Eigen::VectorXd m = Eigen::VectorXd::Ones(3);
    try {
        smsh::canonical_basis(S, m, 2);
        FAIL() << "no error";
    } catch (const smsh::Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_CORRUPT);
    }
}
