// The ghost correspondence (n-ghost slice) against the Python reference: vectors made by
// make_correspondence_vectors.py (tests/data/correspondence_*.txt) give P with the same
// sparsity and values within 1e-15, gt and the anchors exactly; bad inputs are
// SMSH_ERR_CORRUPT, never a crash.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>

#include "correspondence.hpp"
#include "internal.hpp"

using namespace smsh;

namespace {

double from_bits(uint64_t b) {
    double x;
    std::memcpy(&x, &b, sizeof x);
    return x;
}

struct CorrVector {
    Positions K;
    std::vector<uint32_t> faces, kept, ghost_faces;
    std::vector<int64_t> indptr, indices, gt, anchor;
    std::vector<double> values;
    bool ok = false;
};

CorrVector load_path(const std::string &path) {
    CorrVector v;
    std::ifstream t(path);
    uint64_t n = 0, m = 0, g = 0, tg = 0, nnz = 0, b = 0;
    if (!(t >> n >> m >> g >> tg)) return v;
    v.K.resize(Eigen::Index(n), 3);
    for (uint64_t i = 0; i < 3 * n; ++i) {
        t >> b;
        v.K.data()[i] = from_bits(b);
    }
    v.faces.resize(3 * m);
    for (auto &x : v.faces) t >> x;
    v.kept.resize(g);
    for (auto &x : v.kept) t >> x;
    v.ghost_faces.resize(3 * tg);
    for (auto &x : v.ghost_faces) t >> x;
    t >> nnz;
    v.indptr.resize(n + 1);
    for (auto &x : v.indptr) t >> x;
    v.indices.resize(nnz);
    for (auto &x : v.indices) t >> x;
    v.values.resize(nnz);
    for (auto &x : v.values) {
        t >> b;
        x = from_bits(b);
    }
    v.gt.resize(m);
    for (auto &x : v.gt) t >> x;
    v.anchor.resize(n);
    for (auto &x : v.anchor) t >> x;
    v.ok = bool(t);
    return v;
}

CorrVector load(const std::string &name) {
    return load_path(std::string(SMSH_TEST_DATA) + "/correspondence_" + name + ".txt");
}

void expect_matches(const CorrVector &v, const GhostMap &map,
                    const std::vector<int64_t> &anchor) {
    const auto &P = map.P;
    ASSERT_EQ(P.rows(), v.K.rows());
    ASSERT_EQ(P.cols(), Eigen::Index(v.kept.size()));
    ASSERT_TRUE(P.isCompressed());
    ASSERT_EQ(P.nonZeros(), Eigen::Index(v.values.size()));
    for (Eigen::Index r = 0; r <= P.rows(); ++r)
        ASSERT_EQ(P.outerIndexPtr()[r], v.indptr[size_t(r)]) << "row pointer " << r;
    double worst = 0.0;
    size_t differ = 0, at = 0;
    for (size_t k = 0; k < v.values.size(); ++k) {
        ASSERT_EQ(P.innerIndexPtr()[k], v.indices[k]) << "entry " << k;
        const double e = std::abs(P.valuePtr()[k] - v.values[k]);
        differ += e != 0.0;
        if (e > worst) worst = e, at = k;
    }
    EXPECT_LE(worst, 1e-15) << "entry " << at << " (column " << v.indices[at] << "): "
                            << P.valuePtr()[at] << " vs " << v.values[at];
    if (differ) std::printf("P: %zu of %zu values differ (at most %.3g)\n", differ,
                            v.values.size(), worst);
    EXPECT_EQ(map.gt, v.gt);
    EXPECT_EQ(anchor, v.anchor);
}

class Vectors : public ::testing::TestWithParam<const char *> {};

TEST_P(Vectors, MatchesThePythonReference) {
    CorrVector v = load(GetParam());
    ASSERT_TRUE(v.ok) << GetParam();
    std::vector<int64_t> anchor;
    GhostMap map = ghost_correspondence(v.K, v.faces, v.kept, v.ghost_faces, &anchor);
    expect_matches(v, map, anchor);
    // the four-argument form gives the same
    GhostMap again = ghost_correspondence(v.K, v.faces, v.kept, v.ghost_faces);
    EXPECT_EQ(again.gt, map.gt);
    EXPECT_EQ((again.P - map.P).norm(), 0.0);
}

INSTANTIATE_TEST_SUITE_P(Correspondence, Vectors,
                         ::testing::Values("grid50", "grid150", "sphere", "odd", "random"));

// The tie rule's point: positions moved by one ulp (each coordinate up, down or not, by
// a fixed pattern) give the same anchors and gt, and P to rounding.
TEST_P(Vectors, OneUlpMovesNothing) {
    CorrVector v = load(GetParam());
    ASSERT_TRUE(v.ok);
    uint64_t state = 12345;
    for (int round = 0; round < 3; ++round) {
        Positions K = v.K;
        for (Eigen::Index i = 0; i < K.size(); ++i) {
            state = state * 6364136223846793005ULL + 1442695040888963407ULL;
            const int s = int((state >> 33) % 3) - 1;
            if (s) K.data()[i] = std::nextafter(K.data()[i], s > 0 ? INFINITY : -INFINITY);
        }
        std::vector<int64_t> anchor;
        GhostMap map = ghost_correspondence(K, v.faces, v.kept, v.ghost_faces, &anchor);
        EXPECT_EQ(anchor, v.anchor);
        EXPECT_EQ(map.gt, v.gt);
        ASSERT_EQ(map.P.nonZeros(), Eigen::Index(v.values.size()));
        double worst = 0.0;
        for (size_t k = 0; k < v.values.size(); ++k) {
            ASSERT_EQ(map.P.innerIndexPtr()[k], v.indices[k]);
            worst = std::max(worst, std::abs(map.P.valuePtr()[k] - v.values[k]));
        }
        EXPECT_LE(worst, 1e-12);
    }
}

TEST(Correspondence, OddCaseHasWhatItClaims) {
    CorrVector v = load("odd");
    ASSERT_TRUE(v.ok);
    GhostMap map = ghost_correspondence(v.K, v.faces, v.kept, v.ghost_faces);
    const Eigen::Index n = v.K.rows();
    // the unreferenced free vertex (n - 2): no anchor, a zero row; the unreferenced
    // ghost vertex (n - 1): its unit row
    EXPECT_EQ(map.P.outerIndexPtr()[n - 1], map.P.outerIndexPtr()[n - 2]);
    ASSERT_EQ(map.P.outerIndexPtr()[n] - map.P.outerIndexPtr()[n - 1], 1);
    EXPECT_EQ(map.P.coeff(n - 1, Eigen::Index(v.kept.size()) - 1), 1.0);
    int none = 0;
    for (int64_t t : map.gt) none += t < 0;
    EXPECT_GT(none, 0);  // the unreached component's faces follow no ghost face
}

TEST(Correspondence, ClosestPointRegions) {
    const double a[3] = {0, 0, 0}, b[3] = {1, 0, 0}, c[3] = {0, 1, 0};
    struct Case {
        double p[3], w[3], d2;
    } cases[] = {
        {{-1, -1, 0}, {1, 0, 0}, 2.0},      // corner a
        {{2, -1, 0}, {0, 1, 0}, 2.0},       // corner b
        {{0.5, -1, 0}, {0.5, 0.5, 0}, 1.0}, // edge ab
        {{-1, 2, 0}, {0, 0, 1}, 2.0},       // corner c
        {{-1, 0.5, 0}, {0.5, 0, 0.5}, 1.0}, // edge ac
        {{0.25, 0.25, 2}, {0.5, 0.25, 0.25}, 4.0},  // inside
    };
    for (const auto &k : cases) {
        ClosestPoint r = closest_point_on_triangle(k.p, a, b, c);
        for (int j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(r.w[j], k.w[j]);
        EXPECT_DOUBLE_EQ(r.d2, k.d2);
    }
    // edge bc
    const double p[3] = {1, 1, 0};
    ClosestPoint r = closest_point_on_triangle(p, a, b, c);
    EXPECT_DOUBLE_EQ(r.w[0], 0.0);
    EXPECT_DOUBLE_EQ(r.w[1], 0.5);
    EXPECT_DOUBLE_EQ(r.d2, 0.5);
    // a degenerate triangle: finite, a corner or an edge point
    ClosestPoint z = closest_point_on_triangle(p, a, a, a);
    EXPECT_EQ(z.w[0], 1.0);
    EXPECT_DOUBLE_EQ(z.d2, 2.0);
}

smsh_status status_of(const Positions &K, const std::vector<uint32_t> &F,
                      const std::vector<uint32_t> &kept, const std::vector<uint32_t> &Fg) {
    try {
        ghost_correspondence(K, F, kept, Fg);
    } catch (const Error &e) {
        return e.status;
    }
    return SMSH_OK;
}

TEST(Correspondence, BadInputsAreCorrupt) {
    Positions K(4, 3);
    K << 0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0;
    const std::vector<uint32_t> F = {0, 1, 2, 0, 2, 3}, kept = {0, 1, 2}, Fg = {0, 1, 2};
    EXPECT_EQ(status_of(K, F, kept, Fg), SMSH_OK);
    EXPECT_EQ(status_of(K, {0, 1, 4}, kept, Fg), SMSH_ERR_CORRUPT);         // face index
    EXPECT_EQ(status_of(K, {0, 1}, kept, Fg), SMSH_ERR_CORRUPT);            // not triples
    EXPECT_EQ(status_of(K, F, {}, {}), SMSH_ERR_CORRUPT);                   // no ghost
    EXPECT_EQ(status_of(K, F, {0, 2, 1}, Fg), SMSH_ERR_CORRUPT);            // not increasing
    EXPECT_EQ(status_of(K, F, {0, 0, 1}, Fg), SMSH_ERR_CORRUPT);            // repeated
    EXPECT_EQ(status_of(K, F, {0, 1, 4}, Fg), SMSH_ERR_CORRUPT);            // out of range
    EXPECT_EQ(status_of(K, F, {0, 1, UINT32_MAX}, Fg), SMSH_ERR_CORRUPT);
    EXPECT_EQ(status_of(K, F, kept, {0, 1, 3}), SMSH_ERR_CORRUPT);          // ghost label
    EXPECT_EQ(status_of(K, F, kept, {0, 1}), SMSH_ERR_CORRUPT);             // not triples
    Positions bad = K;
    bad(2, 1) = std::nan("");
    EXPECT_EQ(status_of(bad, F, kept, Fg), SMSH_ERR_CORRUPT);
    bad(2, 1) = INFINITY;
    EXPECT_EQ(status_of(bad, F, kept, Fg), SMSH_ERR_CORRUPT);
    // huge but finite positions: d2 overflows to inf or NaN; refused or answered, never
    // a crash
    Positions huge = K * 1e300;
    smsh_status s = status_of(huge, F, kept, Fg);
    EXPECT_TRUE(s == SMSH_OK || s == SMSH_ERR_CORRUPT);
    // no full face, no ghost face: every free vertex has a zero row
    GhostMap m = ghost_correspondence(K, {}, kept, {});
    EXPECT_EQ(m.P.nonZeros(), 3);
    EXPECT_TRUE(m.gt.empty());
}

// Arbitrary valid inputs (random faces, repeated and degenerate ones, coincident
// positions, random ghosts): an answer of the right shape, rows summing to 0 or 1.
TEST(Correspondence, RandomInputsAreSafe) {
    uint64_t state = 99;
    auto next = [&](uint64_t mod) {
        state = state * 6364136223846793005ULL + 1442695040888963407ULL;
        return (state >> 33) % mod;
    };
    for (int round = 0; round < 200; ++round) {
        const uint64_t n = 1 + next(40), m = next(60);
        Positions K(Eigen::Index(n), 3);
        for (Eigen::Index i = 0; i < K.size(); ++i) K.data()[i] = double(next(5)) * 0.25;
        std::vector<uint32_t> F(3 * m), kept, Fg;
        for (auto &x : F) x = uint32_t(next(n));
        for (uint32_t v = 0; v < n; ++v)
            if (next(3) == 0) kept.push_back(v);
        if (kept.empty()) kept.push_back(uint32_t(next(n)));
        const uint64_t t = next(12);
        for (uint64_t k = 0; k < 3 * t; ++k) Fg.push_back(uint32_t(next(kept.size())));
        GhostMap map = ghost_correspondence(K, F, kept, Fg);
        ASSERT_EQ(map.P.rows(), Eigen::Index(n));
        ASSERT_EQ(map.gt.size(), size_t(m));
        for (int64_t x : map.gt) ASSERT_TRUE(x >= -1 && x < int64_t(t));
        Eigen::VectorXd rows = map.P * Eigen::VectorXd::Ones(Eigen::Index(kept.size()));
        for (Eigen::Index i = 0; i < rows.size(); ++i)
            ASSERT_TRUE(rows[i] == 0.0 || std::abs(rows[i] - 1.0) < 1e-12) << rows[i];
    }
}

TEST(Correspondence, Bench) {
    const char *path = std::getenv("SMSH_CORRESPONDENCE_BENCH");
    if (!path) GTEST_SKIP() << "set SMSH_CORRESPONDENCE_BENCH to a correspondence_bench.txt";
    CorrVector v = load_path(path);
    ASSERT_TRUE(v.ok);
    double best = 1e9;
    std::vector<int64_t> anchor;
    GhostMap map;
    for (int i = 0; i < 5; ++i) {
        auto t0 = std::chrono::steady_clock::now();
        map = ghost_correspondence(v.K, v.faces, v.kept, v.ghost_faces, &anchor);
        best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::printf("ghost_correspondence V=%lld g=%zu: best of 5 %.1f ms\n",
                (long long)v.K.rows(), v.kept.size(), best * 1e3);
    expect_matches(v, map, anchor);
}

}  // namespace
