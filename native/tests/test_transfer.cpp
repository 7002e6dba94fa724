// The numerics of docs/format.md "Cotangent stiffness and lumped mass", "Deformation
// transfer" and "Detail transfer" (src/transfer.cpp) against the Python package
// (tests/data/transfer_*.bin, made by make_transfer_vectors.py), and their defences.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <string>

#include "internal.hpp"
#include "transfer.hpp"

using namespace smsh;

namespace {

struct Arrays {
    std::map<std::string, std::vector<double>> f;
    std::map<std::string, std::vector<int64_t>> i;

    const std::vector<double> &d(const std::string &k) const { return f.at(k); }
    const std::vector<int64_t> &n(const std::string &k) const { return i.at(k); }
    Positions pos(const std::string &k) const {
        const auto &v = d(k);
        Positions X(Eigen::Index(v.size() / 3), 3);
        std::memcpy(X.data(), v.data(), v.size() * sizeof(double));
        return X;
    }
    std::vector<uint32_t> u32(const std::string &k) const {
        std::vector<uint32_t> out;
        for (int64_t x : n(k)) out.push_back(uint32_t(x));
        return out;
    }
};

Arrays load(const std::string &name, const std::string &dir = SMSH_TEST_DATA) {
    std::ifstream in(dir + "/transfer_" + name + ".bin", std::ios::binary);
    std::vector<char> b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    EXPECT_FALSE(b.empty()) << name;
    Arrays a;
    size_t p = 0;
    auto take = [&](void *dst, size_t n) {
        if (p + n > b.size()) throw std::runtime_error("truncated vector " + name);
        std::memcpy(dst, b.data() + p, n);
        p += n;
    };
    while (p < b.size()) {
        uint32_t len;
        take(&len, 4);
        std::string key(len, '\0');
        take(&key[0], len);
        char kind;
        take(&kind, 1);
        uint64_t count;
        take(&count, 8);
        if (kind == 'f') {
            auto &v = a.f[key];
            v.resize(count);
            take(v.data(), count * 8);
        } else {
            auto &v = a.i[key];
            v.resize(count);
            take(v.data(), count * 8);
        }
    }
    return a;
}

double diagonal(const Positions &X) {
    return (X.colwise().maxCoeff() - X.colwise().minCoeff()).norm();
}

// max |A - B| / diag
double rel_error(const Positions &A, const Positions &B, double diag) {
    EXPECT_EQ(A.rows(), B.rows());
    return (A - B).cwiseAbs().maxCoeff() / diag;
}

void expect_status(smsh_status want, const std::function<void()> &fn, const char *what) {
    try {
        fn();
        ADD_FAILURE() << what << ": no error";
    } catch (const Error &e) {
        EXPECT_EQ(e.status, want) << what << ": " << e.message;
    }
}

bool all_of_finite(const Eigen::SparseMatrix<double> &S) {
    for (Eigen::Index k = 0; k < S.nonZeros(); ++k)
        if (!std::isfinite(S.valuePtr()[k])) return false;
    return true;
}

// ------------------------------------------------------------- stiffness and mass

void check_laplacian(const std::string &name) {
    const Arrays a = load(name);
    const Positions X = a.pos("X");
    const auto F = a.u32("faces");
    const Eigen::SparseMatrix<double> S = stiffness(X, F);
    ASSERT_EQ(S.rows(), X.rows());
    ASSERT_EQ(S.cols(), X.rows());
    const auto &si = a.n("S_i"), &sj = a.n("S_j");
    const auto &sv = a.d("S_v");
    ASSERT_EQ(size_t(S.nonZeros()), sv.size()) << "the same entries stored";
    double smax = 0;
    for (double v : sv) smax = std::max(smax, std::abs(v));
    int exact = 0;
    for (size_t k = 0; k < sv.size(); ++k) {
        const double got = S.coeff(Eigen::Index(si[k]), Eigen::Index(sj[k]));
        EXPECT_NEAR(got, sv[k], 1e-14 * smax) << name << " S(" << si[k] << "," << sj[k] << ")";
        exact += got == sv[k];
    }
    std::printf("[ %s ] stiffness: %zu entries, %d bit-identical\n", name.c_str(), sv.size(), exact);
    // symmetric, rows summing to 0
    const Eigen::SparseMatrix<double> St = S.transpose();
    EXPECT_EQ((S - St).norm(), 0.0);
    for (int kind = 0; kind < 2; ++kind) {
        const Eigen::VectorXd m = lumped_mass(X, F, kind);
        const auto &want = a.d(kind == MASS_VORONOI ? "mass_voronoi" : "mass_barycentric");
        ASSERT_EQ(size_t(m.size()), want.size());
        int same = 0;
        for (size_t v = 0; v < want.size(); ++v) {
            EXPECT_NEAR(m[Eigen::Index(v)], want[v], 1e-14 * std::abs(want[v])) << name << " m" << v;
            EXPECT_GT(m[Eigen::Index(v)], 0.0);
            same += m[Eigen::Index(v)] == want[v];
        }
        std::printf("[ %s ] mass %d: %d / %zu bit-identical\n", name.c_str(), kind, same, want.size());
    }
}

TEST(TransferStiffness, BumpySphere) { check_laplacian("lap_sphere"); }
TEST(TransferStiffness, SpecialCases) { check_laplacian("lap_special"); }

TEST(TransferStiffness, RepeatedCornerAndUnreferenced) {
    // one regular face, one with a repeated corner, an unreferenced vertex 4
    Positions X(5, 3);
    X << 0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0, 9, 9, 9;
    const std::vector<uint32_t> F = {0, 1, 2, 1, 1, 3};
    const auto S = stiffness(X, F);
    EXPECT_EQ(S.nonZeros(), 7);  // 3 diagonal + 2 x 2 off-diagonal: the right angle's edge is 0
    EXPECT_EQ(S.coeff(1, 2), 0.0);
    EXPECT_DOUBLE_EQ(S.coeff(0, 1), -0.5);
    EXPECT_EQ(S.coeff(3, 3), 0.0);
    EXPECT_EQ(S.coeff(4, 4), 0.0);
    const auto m = lumped_mass(X, F, MASS_BARYCENTRIC);
    EXPECT_DOUBLE_EQ(m[0], 0.5 / 3);
    EXPECT_DOUBLE_EQ(m[4], 1e-8 * (0.5 / 3));  // floor: 1e-8 of the mean positive mass
}

TEST(TransferStiffness, Defences) {
    Positions X(3, 3);
    X << 0, 0, 0, 1, 0, 0, 0, 1, 0;
    const std::vector<uint32_t> F = {0, 1, 2};
    Positions bad = X;
    bad(1, 2) = std::numeric_limits<double>::quiet_NaN();
    expect_status(SMSH_ERR_CORRUPT, [&] { stiffness(bad, F); }, "NaN stiffness");
    expect_status(SMSH_ERR_CORRUPT, [&] { lumped_mass(bad, F, 0); }, "NaN mass");
    bad(1, 2) = std::numeric_limits<double>::infinity();
    expect_status(SMSH_ERR_CORRUPT, [&] { stiffness(bad, F); }, "Inf stiffness");
    expect_status(SMSH_ERR_CORRUPT, [&] { stiffness(X, {0, 1, 3}); }, "face index");
    expect_status(SMSH_ERR_CORRUPT, [&] { lumped_mass(X, F, 2); }, "mass kind");
    Positions huge = X * 1e300;  // finite, but the products overflow
    expect_status(SMSH_ERR_CORRUPT, [&] { stiffness(huge, F); }, "overflow");
    expect_status(SMSH_ERR_CORRUPT, [&] { lumped_mass(huge, F, 0); }, "overflow mass");
}

// ------------------------------------------------------------- deformation transfer

void check_dt(const std::string &name) {
    const Arrays a = load(name);
    const Positions K = a.pos("K"), S0 = a.pos("S0");
    const auto F = a.u32("faces");
    DeformationTransfer dt(K, F);
    dt.set_source(S0);
    const double diag = diagonal(K);
    for (int64_t i = 0; i < a.n("n")[0]; ++i) {
        const Positions P = a.pos("P" + std::to_string(i));
        const Positions want = a.pos("X" + std::to_string(i));
        const Positions got = dt.apply(P);
        const double err = rel_error(got, want, diag);
        std::printf("[ %s ] frame %lld: max |C++ - Python| = %.3g of the diagonal\n",
                    name.c_str(), (long long)i, err);
        EXPECT_LT(err, 1e-9) << name << " frame " << i;
    }
}

TEST(TransferDeformation, BumpySphere) { check_dt("dt_sphere"); }
TEST(TransferDeformation, SpecialCases) { check_dt("dt_special"); }

TEST(TransferDeformation, IdentityAndIsolatedVertices) {
    const Arrays a = load("dt_special");
    const Positions K = a.pos("K"), S0 = a.pos("S0");
    const auto F = a.u32("faces");
    DeformationTransfer dt(K, F);
    dt.set_source(S0);
    // P = S0 gives K back; a translated P gives K translated.
    const double diag = diagonal(K);
    EXPECT_LT(rel_error(dt.apply(S0), K, diag), 1e-9);
    Positions Pt = S0;
    Pt.rowwise() += Eigen::RowVector3d(0.5, -2.0, 1.0);
    Positions Kt = K;
    Kt.rowwise() += Eigen::RowVector3d(0.5, -2.0, 1.0);
    EXPECT_LT(rel_error(dt.apply(Pt), Kt, diag), 1e-9);
    // a vertex on no weighted face (the unreferenced one, 53) moves as P - S0
    Positions P = a.pos("P1");
    const Positions X = dt.apply(P);
    for (int c = 0; c < 3; ++c)
        EXPECT_DOUBLE_EQ(X(53, c), K(53, c) + P(53, c) - S0(53, c));
    // moving: a second transfer object from a moved one
    DeformationTransfer moved = std::move(dt);
    EXPECT_EQ(rel_error(moved.apply(P), X, diag), 0.0);
}

TEST(TransferDeformation, Defences) {
    const Arrays a = load("dt_sphere");
    const Positions K = a.pos("K"), S0 = a.pos("S0");
    const auto F = a.u32("faces");
    Positions bad = K;
    bad(7, 1) = std::numeric_limits<double>::infinity();
    expect_status(SMSH_ERR_CORRUPT, [&] { DeformationTransfer d(bad, F); }, "Inf target");
    DeformationTransfer dt(K, F);
    expect_status(SMSH_ERR_INTERNAL, [&] { dt.apply(S0); }, "apply before set_source");
    expect_status(SMSH_ERR_CORRUPT, [&] { dt.set_source(bad); }, "Inf source");
    dt.set_source(S0);
    bad = S0;
    bad(3, 0) = std::numeric_limits<double>::quiet_NaN();
    expect_status(SMSH_ERR_CORRUPT, [&] { dt.apply(bad); }, "NaN frame");
    expect_status(SMSH_ERR_INTERNAL, [&] { dt.apply(Positions(K.topRows(5))); }, "frame shape");
    // a pose whose normals overflow: as in the reference, the normal column is 0
    // there (|n| is NaN) and the result finite
    const Positions X = dt.apply(Positions(S0 * 1e300));
    EXPECT_TRUE(X.allFinite());
    // a target of huge coordinates: every area overflows, so amin = inf drops every face
    // and each vertex moves as P - S0 (the reference does the same)
    DeformationTransfer huge(Positions(K * 1e300), F);
    huge.set_source(S0);
    EXPECT_EQ(rel_error(huge.apply(S0), Positions(K * 1e300), 1.0), 0.0);
}

// ------------------------------------------------------------- detail transfer

GhostMap ghost_map(const Arrays &a, Eigen::Index V, Eigen::Index g) {
    GhostMap m;
    std::vector<Eigen::Triplet<double>> trip;
    const auto &pi = a.n("P_i"), &pj = a.n("P_j");
    const auto &pv = a.d("P_v");
    for (size_t k = 0; k < pv.size(); ++k) trip.emplace_back(int(pi[k]), int(pj[k]), pv[k]);
    m.P.resize(V, g);
    m.P.setFromTriplets(trip.begin(), trip.end());
    m.gt = a.n("gt");
    return m;
}

void check_detail(const std::string &name) {
    const Arrays a = load(name);
    const Positions K = a.pos("K"), R = a.pos("R");
    const auto F = a.u32("faces"), kept = a.u32("kept"), Fg = a.u32("ghost_faces");
    const GhostMap map = ghost_map(a, K.rows(), Eigen::Index(kept.size()));
    const double diag = diagonal(K);
    for (int reimpose = 0; reimpose < 2; ++reimpose) {
        DetailTransfer dt(K, F, kept, Fg, map, reimpose != 0);
        dt.set_rest(R);
        for (int64_t i = 0; i < a.n("n")[0]; ++i) {
            const Positions G = a.pos("G" + std::to_string(i));
            const Positions want = a.pos("X" + std::to_string(i) + "_" + std::to_string(reimpose));
            const Positions got = dt.apply(G);
            const double err = rel_error(got, want, diag);
            std::printf("[ %s ] reimpose %d frame %lld: max |C++ - Python| = %.3g of the "
                        "diagonal\n", name.c_str(), reimpose, (long long)i, err);
            EXPECT_LT(err, 1e-9) << name << " reimpose " << reimpose << " frame " << i;
            if (reimpose) {
                for (size_t v = 0; v < kept.size(); ++v)
                    EXPECT_LT((got.row(kept[v]) - G.row(Eigen::Index(v))).norm(), 1e-9 * diag);
            }
        }
    }
}

TEST(TransferDetail, BumpySphere) { check_detail("detail_sphere"); }
// two components, zero-area and repeated-corner faces, and the unreferenced vertex 53
// left out of the ghost: a zero row of P (no anchor), held at K by the prior alone
TEST(TransferDetail, SpecialCases) {
    check_detail("detail_special");
    const Arrays a = load("detail_special");
    const Positions K = a.pos("K");
    const auto kept = a.u32("kept");
    const GhostMap map = ghost_map(a, K.rows(), Eigen::Index(kept.size()));
    EXPECT_EQ(map.P.row(53).nonZeros(), 0);
    DetailTransfer dt(K, a.u32("faces"), kept, a.u32("ghost_faces"), map, true);
    dt.set_rest(a.pos("R"));
    const Positions X = dt.apply(a.pos("G1"));
    EXPECT_LT((X.row(53) - K.row(53)).norm(), 1e-12 * diagonal(K));
}

TEST(TransferDetail, Defences) {
    const Arrays a = load("detail_sphere");
    const Positions K = a.pos("K"), R = a.pos("R");
    const auto F = a.u32("faces"), kept = a.u32("kept"), Fg = a.u32("ghost_faces");
    const Eigen::Index g = Eigen::Index(kept.size());
    const GhostMap map = ghost_map(a, K.rows(), g);
    Positions bad = K;
    bad(0, 0) = std::numeric_limits<double>::quiet_NaN();
    expect_status(SMSH_ERR_CORRUPT, [&] { DetailTransfer d(bad, F, kept, Fg, map, true); },
                  "NaN key-frame");
    auto unsorted = kept;
    std::swap(unsorted[0], unsorted[1]);
    expect_status(SMSH_ERR_CORRUPT, [&] { DetailTransfer d(K, F, unsorted, Fg, map, true); },
                  "kept not increasing");
    auto fg = Fg;
    fg[4] = uint32_t(g);
    expect_status(SMSH_ERR_CORRUPT, [&] { DetailTransfer d(K, F, kept, fg, map, true); },
                  "ghost face index");
    GhostMap short_map = map;
    short_map.gt.pop_back();
    expect_status(SMSH_ERR_INTERNAL, [&] { DetailTransfer d(K, F, kept, Fg, short_map, true); },
                  "correspondence shape");
    DetailTransfer dt(K, F, kept, Fg, map, true);
    expect_status(SMSH_ERR_INTERNAL, [&] { dt.apply(R); }, "apply before set_rest");
    Positions badR = R;
    badR(2, 2) = std::numeric_limits<double>::infinity();
    expect_status(SMSH_ERR_CORRUPT, [&] { dt.set_rest(badR); }, "Inf rest");
    dt.set_rest(R);
    expect_status(SMSH_ERR_CORRUPT, [&] { dt.apply(badR); }, "Inf frame");
    // an overflowing frame: finite or CorruptStreamError, never a crash
    try {
        EXPECT_TRUE(dt.apply(Positions(R * 1e300)).allFinite());
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_CORRUPT) << e.message;
    }
    // G = R: the key-frame back, moved by the re-imposition onto R
    Positions d(g, 3);
    for (Eigen::Index v = 0; v < g; ++v) d.row(v) = R.row(v) - K.row(kept[size_t(v)]);
    const Positions want = K + map.P * d;
    EXPECT_LT(rel_error(dt.apply(R), want, diagonal(K)), 1e-9);
    DetailTransfer plain(K, F, kept, Fg, map, false);
    plain.set_rest(R);
    EXPECT_LT(rel_error(plain.apply(R), K, diagonal(K)), 1e-9);
}

// ------------------------------------------------------------- robustness

// Random small meshes full of defects (repeated corners, coincident and collinear
// corners, tiny and huge scales, isolated vertices): every call returns finite values
// or fails with SMSH_ERR_CORRUPT, never anything else (and never a crash, under ASan).
TEST(TransferRobustness, RandomDefectiveMeshes) {
    uint64_t state = 0x9E3779B97F4A7C15ull;
    auto next = [&] {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        return state;
    };
    auto uniform = [&] { return double(next() >> 11) * 0x1.0p-53; };
    int ok = 0, corrupt = 0;
    for (int trial = 0; trial < 300; ++trial) {
        const uint32_t V = 3 + uint32_t(next() % 12), T = 1 + uint32_t(next() % 20);
        const double scales[] = {1.0, 1e-150, 1e-300, 1e150, 1e300, 1e-10};
        const double scale = scales[next() % 6];
        Positions X(V, 3);
        for (uint32_t v = 0; v < V; ++v)
            for (int c = 0; c < 3; ++c) X(v, c) = (uniform() - 0.5) * scale;
        if (next() % 3 == 0) X.row(1) = X.row(0);                      // coincident
        if (next() % 3 == 0) X.row(2) = 0.5 * (X.row(0) + X.row(1));    // collinear
        std::vector<uint32_t> F;
        for (uint32_t t = 0; t < T; ++t)
            for (int c = 0; c < 3; ++c) F.push_back(uint32_t(next() % V));
        if (next() % 2) F[1] = F[0];  // a repeated corner
        Positions P = X;
        for (uint32_t v = 0; v < V; ++v) P(v, 0) += 0.1 * scale * uniform();
        const uint32_t g = 3 + uint32_t(next() % (V - 2));
        std::vector<uint32_t> kept;
        for (uint32_t v = 0; v < V && kept.size() < g; ++v) kept.push_back(v);
        std::vector<uint32_t> Fg;
        for (uint32_t t = 0; t < 1 + T / 2; ++t)
            for (int c = 0; c < 3; ++c) Fg.push_back(uint32_t(next() % kept.size()));
        GhostMap map;
        map.P.resize(V, Eigen::Index(kept.size()));
        std::vector<Eigen::Triplet<double>> trip;
        for (uint32_t v = 0; v < V; ++v) trip.emplace_back(int(v), int(v % kept.size()), 1.0);
        map.P.setFromTriplets(trip.begin(), trip.end());
        for (uint32_t t = 0; t < T; ++t)
            map.gt.push_back(int64_t(next() % (Fg.size() / 3 + 1)) - 1);
        Positions R(Eigen::Index(kept.size()), 3), G(Eigen::Index(kept.size()), 3);
        for (size_t i = 0; i < kept.size(); ++i) {
            R.row(Eigen::Index(i)) = X.row(kept[i]);
            G.row(Eigen::Index(i)) = P.row(kept[i]);
        }
        try {
            const auto S = stiffness(X, F);
            EXPECT_TRUE(all_of_finite(S));
            EXPECT_TRUE(lumped_mass(X, F, int(next() % 2)).allFinite());
            DeformationTransfer dt(X, F);
            dt.set_source(X);
            EXPECT_TRUE(dt.apply(P).allFinite());
            DetailTransfer dtr(X, F, kept, Fg, map, next() % 2 == 0);
            dtr.set_rest(R);
            EXPECT_TRUE(dtr.apply(G).allFinite());
            ++ok;
        } catch (const Error &e) {
            EXPECT_EQ(e.status, SMSH_ERR_CORRUPT) << e.message;
            if (std::getenv("SMSH_TRANSFER_VERBOSE")) {
                std::printf("scale %g: %s\n", scale, e.message.c_str());
                if (e.message.find("factored") != std::string::npos) {
                    std::printf("X");
                    for (Eigen::Index k = 0; k < X.size(); ++k) std::printf(" %.17g", X.data()[k]);
                    std::printf("\nF");
                    for (uint32_t f : F) std::printf(" %u", f);
                    std::printf("\n");
                }
            }
            ++corrupt;
        }
    }
    std::printf("[ random meshes ] %d decoded, %d CorruptStreamError\n", ok, corrupt);
    EXPECT_GT(ok, 100);
}

// ------------------------------------------------------------- timing (opt-in)

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// SMSH_TRANSFER_BENCH=DIR: the samba vectors of make_transfer_vectors.py --bench DIR.
TEST(TransferTiming, Samba) {
    const char *dir = std::getenv("SMSH_TRANSFER_BENCH");
    if (!dir) GTEST_SKIP() << "set SMSH_TRANSFER_BENCH (make_transfer_vectors.py --bench DIR)";
    using clock = std::chrono::steady_clock;
    {
        const Arrays a = load("bench_dt", dir);
        const Positions K = a.pos("K"), S0 = a.pos("S0"), P = a.pos("P0"), want = a.pos("X0");
        const auto F = a.u32("faces");
        auto t0 = clock::now();
        Eigen::SparseMatrix<double> S;
        double ts = 1e9, tm = 1e9, tc = 1e9, tsrc = 1e9, tf = 1e9;
        for (int r = 0; r < 5; ++r) {
            t0 = clock::now();
            S = stiffness(K, F);
            ts = std::min(ts, seconds_since(t0));
        }
        Eigen::VectorXd m;
        for (int r = 0; r < 5; ++r) {
            t0 = clock::now();
            m = lumped_mass(K, F, MASS_VORONOI);
            tm = std::min(tm, seconds_since(t0));
        }
        // the first: with the AMD ordering; the others reuse it (same pattern)
        t0 = clock::now();
        DeformationTransfer first(K, F);
        const double tcold = seconds_since(t0);
        for (int r = 0; r < 5; ++r) {
            t0 = clock::now();
            DeformationTransfer again(K, F);
            tc = std::min(tc, seconds_since(t0));
        }
        DeformationTransfer dt(K, F);
        for (int r = 0; r < 5; ++r) {
            t0 = clock::now();
            dt.set_source(S0);
            tsrc = std::min(tsrc, seconds_since(t0));
        }
        Positions X;
        for (int r = 0; r < 20; ++r) {
            t0 = clock::now();
            X = dt.apply(P);
            tf = std::min(tf, seconds_since(t0));
        }
        const double err = rel_error(X, want, diagonal(K));
        std::printf("[ samba %lld v, %zu f ] (min of 5-20 runs) stiffness %.1f ms, mass %.1f ms; "
                    "DT: target %.1f ms (first, with AMD: %.1f ms), set_source %.1f ms, frame "
                    "%.2f ms; max |C++ - Python| = %.3g of the diagonal\n", (long long)K.rows(),
                    F.size() / 3, 1e3 * ts, 1e3 * tm, 1e3 * tc, 1e3 * tcold, 1e3 * tsrc, 1e3 * tf,
                    err);
        EXPECT_LT(err, 1e-9);
        EXPECT_GT(S.nonZeros() + m.size(), 0);
    }
    {
        const Arrays a = load("bench_detail", dir);
        const Positions K = a.pos("K"), R = a.pos("R"), G = a.pos("G0"), want = a.pos("X0_1");
        const auto F = a.u32("faces"), kept = a.u32("kept"), Fg = a.u32("ghost_faces");
        const GhostMap map = ghost_map(a, K.rows(), Eigen::Index(kept.size()));
        double tc = 1e9, tr = 1e9, tf = 1e9;
        auto t0 = clock::now();
        for (int r = 0; r < 5; ++r) {
            t0 = clock::now();
            DetailTransfer again(K, F, kept, Fg, map, true);
            tc = std::min(tc, seconds_since(t0));
        }
        DetailTransfer dt(K, F, kept, Fg, map, true);
        for (int r = 0; r < 5; ++r) {
            t0 = clock::now();
            dt.set_rest(R);
            tr = std::min(tr, seconds_since(t0));
        }
        Positions X;
        for (int r = 0; r < 20; ++r) {
            t0 = clock::now();
            X = dt.apply(G);
            tf = std::min(tf, seconds_since(t0));
        }
        const double err = rel_error(X, want, diagonal(K));
        std::printf("[ samba, ghost of %zu ] detail: factor %.1f ms, set_rest %.1f ms, frame "
                    "%.2f ms; max |C++ - Python| = %.3g of the diagonal\n", kept.size(), 1e3 * tc,
                    1e3 * tr, 1e3 * tf, err);
        EXPECT_LT(err, 1e-9);
    }
}

}  // namespace
