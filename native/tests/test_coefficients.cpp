// The COEFFICIENTS decoder (src/coefficients.cpp) on payloads the Python encoder writes
// (tests/data/coef_*, made by make_coef_vectors.py): the decoded values, and the
// Python decoder's error class for every prefix and for bit flips of each payload.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "builder.hpp"
#include "coefficients.hpp"

using namespace smsh;
using namespace smsh_test;

namespace {

struct Vector {
    Buf bytes;
    std::map<std::string, std::vector<std::string>> f;

    std::vector<double> d(const std::string &k) const {
        std::vector<double> out;
        for (const auto &s : f.at(k)) out.push_back(std::strtod(s.c_str(), nullptr));
        return out;
    }
    std::vector<int64_t> i(const std::string &k) const {
        std::vector<int64_t> out;
        for (const auto &s : f.at(k)) out.push_back(std::strtoll(s.c_str(), nullptr, 10));
        return out;
    }
    uint64_t u(const std::string &k) const { return uint64_t(i(k).at(0)); }
    bool has(const std::string &k) const { return f.count(k) > 0; }
};

Vector load(const std::string &name) {
    Vector v;
    std::string base = std::string(SMSH_TEST_DATA) + "/coef_" + name;
    v.bytes = read_file(base + ".bin");
    std::ifstream t(base + ".txt");
    std::string line;
    while (std::getline(t, line)) {
        std::istringstream ls(line);
        std::string key, tok;
        ls >> key;
        auto &vals = v.f[key];
        while (ls >> tok) vals.push_back(tok);
    }
    return v;
}

// The decoder the vector describes, over any bytes.
struct Decoder {
    Vector v;
    MeshTraversal tr;
    TrajectoryShape shape;
    std::vector<uint64_t> widths;
    std::vector<double> steps, ckey, wsteps;

    Cluster cluster;

    explicit Decoder(const std::string &name) : v(load(name)) {
        if (v.u("kind") == 2) {
            cluster.tool = int(v.u("tool"));
            cluster.frames = uint32_t(v.u("frames"));
            cluster.key_frame = v.i("key_frame").at(0);
            cluster.k = v.u("k");
            for (int64_t w : v.i("widths")) cluster.widths.push_back(uint64_t(w));
            cluster.steps = v.d("steps");
            if (v.has("ckey")) ckey = v.d("ckey");
            if (v.has("order")) {
                for (int64_t x : v.i("order")) tr.order.push_back(uint32_t(x));
                for (int64_t x : v.i("indptr")) tr.indptr.push_back(uint64_t(x));
                for (int64_t x : v.i("terms")) tr.terms.push_back(uint32_t(x));
            }
            return;
        }
        if (v.u("kind") == 0) {
            for (int64_t w : v.i("widths")) widths.push_back(uint64_t(w));
            steps = v.d("steps");
            ckey = v.d("ckey");
            return;
        }
        shape.units = v.u("units");
        shape.frames = v.u("frames");
        shape.mesh = v.u("mesh") != 0;
        shape.mean = v.u("mean") != 0;
        wsteps = v.d("wsteps");
        if (shape.mesh) {
            for (int64_t x : v.i("order")) tr.order.push_back(uint32_t(x));
            for (int64_t x : v.i("indptr")) tr.indptr.push_back(uint64_t(x));
            for (int64_t x : v.i("terms")) tr.terms.push_back(uint32_t(x));
            shape.traversal = &tr;
        } else {
            for (int64_t b : v.i("bands")) shape.bands.push_back(uint64_t(b));
        }
    }
    Decoder(const Decoder &) = delete;

    std::vector<double> operator()(const Buf &b) const {
        Bytes bytes{b.data(), b.size()};
        if (v.u("kind") == 2)
            return decode_cluster_coefficients(cluster, 1, bytes, 100, ckey.empty() ? nullptr : ckey.data(),
                                               tr.order.empty() ? nullptr : &tr)
                .values;
        if (v.u("kind") == 0) return decode_coefficient_tracks(bytes, 100, ckey.data(), v.u("n"), widths, steps);
        return decode_trajectory_block(bytes, 100, shape, wsteps);
    }
    smsh_status status(const Buf &b) const {
        try {
            (*this)(b);
        } catch (const Error &e) {
            return e.status;
        }
        return SMSH_OK;
    }
};

const char *const kVectors[] = {
    "tracks_none", "tracks_key", "tracks_previous", "tracks_linear", "tracks_lpc_band",
    "tracks_lpc_track", "tracks_reference", "tracks_mixed", "tracks_empty", "tracks_large",
    "spectral_trajectory", "spectral_shape", "vertex_trajectory_plain", "vertex_shape_plain",
    "vertex_rank1", "vertex_shape_context",
    // clusters of tests/test_native.py's recipes, as ClusterState holds them
    "stream_predictive", "stream_spectral_pca", "stream_spectral_pca_shape", "stream_vertex_pca"};

class CoefVectors : public ::testing::TestWithParam<const char *> {};

}  // namespace

TEST_P(CoefVectors, DecodesAsPython) {
    Decoder dec(GetParam());
    ASSERT_FALSE(dec.v.bytes.empty());
    std::vector<double> got = dec(dec.v.bytes), want = dec.v.d("expect");
    ASSERT_EQ(got.size(), want.size());
    if (dec.v.u("kind") == 0 || (dec.v.u("kind") == 2 && dec.v.u("tool") == SMSH_TOOL_PREDICTIVE)) {
        EXPECT_EQ(got, want);  // integers times the steps: bit-exact
    } else {
        double scale = 1;
        for (double w : want) scale = std::max(scale, std::fabs(w));
        for (size_t i = 0; i < got.size(); ++i) ASSERT_NEAR(got[i], want[i], 1e-12 * scale) << i;
    }
}

TEST_P(CoefVectors, EveryPrefixAsPython) {
    Decoder dec(GetParam());
    std::vector<int64_t> want = dec.v.i("prefix");
    ASSERT_EQ(want.size(), dec.v.bytes.size());
    for (size_t n = 0; n < dec.v.bytes.size(); ++n) {
        Buf b(dec.v.bytes.begin(), dec.v.bytes.begin() + long(n));
        ASSERT_EQ(int(dec.status(b)), int(want[n])) << "prefix of " << n << " bytes";
    }
}

TEST_P(CoefVectors, BitFlipsAsPython) {
    Decoder dec(GetParam());
    std::vector<int64_t> flips = dec.v.i("flips");
    ASSERT_EQ(flips.size() % 3, 0u);
    ASSERT_GT(flips.size(), 0u);
    for (size_t i = 0; i < flips.size(); i += 3) {
        Buf b = dec.v.bytes;
        b[size_t(flips[i])] ^= uint8_t(1u << flips[i + 1]);
        ASSERT_EQ(int(dec.status(b)), int(flips[i + 2]))
            << "byte " << flips[i] << " bit " << flips[i + 1];
    }
}

INSTANTIATE_TEST_SUITE_P(Python, CoefVectors, ::testing::ValuesIn(kVectors));

// docs/format.md "Coefficient tracks": the refusals that no Python vector reaches.
TEST(CoefficientTracks, RefusesWhatTheSpecRefuses) {
    const std::vector<uint64_t> widths = {2};
    const std::vector<double> steps = {0.5};
    const double ckey[6] = {1, 2, 3, 4, 5, 6};
    auto status = [&](const Buf &b, uint64_t n, const double *key) {
        try {
            decode_coefficient_tracks({b.data(), b.size()}, 0, key, n, widths, steps);
        } catch (const Error &e) {
            return e.status;
        }
        return SMSH_OK;
    };
    auto constant_bands = [](std::initializer_list<int64_t> values) {
        Buf b;
        for (int64_t v : values) {
            b.push_back(0);  // CONSTANT
            put_svarint(b, v);
        }
        put_varint(b, 0);  // no rANS word
        put_varint(b, 0);  // no escape bits
        return b;
    };
    // KEY, residuals all 7: Q = Qk + 7
    Buf ok = {1, 1};
    append(ok, constant_bands({7}));
    EXPECT_EQ(status(ok, 2, ckey), SMSH_OK);
    std::vector<double> c = decode_coefficient_tracks({ok.data(), ok.size()}, 0, ckey, 2, widths, steps);
    EXPECT_EQ(c[0], (2 + 7) * 0.5);
    EXPECT_EQ(c[11], (12 + 7) * 0.5);
    // band count, unknown predictor, residual above 2^46, a diverging track
    Buf b = ok;
    b[0] = 2;
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_CORRUPT);
    b = ok;
    b[1] = 7;
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_CORRUPT);
    b = {1, 1};
    append(b, constant_bands({(int64_t(1) << 46) + 1}));
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_CORRUPT);
    b = {1, 3};  // LINEAR from 2^41: 2^41, 2^42 + 2^41 > 2^42
    append(b, constant_bands({int64_t(1) << 41}));
    EXPECT_EQ(status(b, 1, ckey), SMSH_OK);
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_CORRUPT);
    // LPC_TRACK parameters out of range; REFERENCE offset beyond the key
    b = {1, 5};
    append(b, constant_bands({0, 0, 128, 0}));
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_CORRUPT);
    b = {1, 5};
    append(b, constant_bands({0, 0, 127, -128}));
    EXPECT_EQ(status(b, 2, ckey), SMSH_OK);
    b = {1, 6};
    append(b, constant_bands({0, 1}));  // d = 2 at t = 0
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_CORRUPT);
    b = {1, 6};
    append(b, constant_bands({0, 0}));
    EXPECT_EQ(status(b, 2, ckey), SMSH_OK);
    // -2^63 (a valid escape) passes the magnitude checks and wraps, as in the Python:
    // PREVIOUS gives Y = -2^63, then -2^63 + -2^63 = 0
    b = {1, 2};
    append(b, constant_bands({INT64_MIN}));
    ASSERT_EQ(status(b, 2, ckey), SMSH_OK);
    c = decode_coefficient_tracks({b.data(), b.size()}, 0, ckey, 2, widths, steps);
    EXPECT_EQ(c[1], double(INT64_MIN + 4) * 0.5);
    EXPECT_EQ(c[6 + 1], 4 * 0.5);
    // trailing bytes; a key-frame that cannot be quantised
    b = ok;
    b.push_back(0);
    EXPECT_EQ(status(b, 2, ckey), SMSH_ERR_TRAILING_BYTES);
    const double huge[6] = {1e300, 0, 0, 0, 0, 0}, nan[6] = {NAN, 0, 0, 0, 0, 0};
    EXPECT_EQ(status(ok, 2, huge), SMSH_ERR_CORRUPT);
    EXPECT_EQ(status(ok, 2, nan), SMSH_ERR_CORRUPT);
}

// decode_cluster_coefficients: the tool's shape and layout of ClusterState's arrays.
TEST(ClusterCoefficients, PerTool) {
    Decoder tracks("tracks_mixed");
    Cluster c;
    c.frames = uint32_t(tracks.v.u("n") + 1);
    c.key_frame = 3;
    c.k = tracks.v.u("K");
    c.widths = tracks.widths;
    c.steps = tracks.steps;
    Buf &p = tracks.v.bytes;
    ClusterCoefficients got = decode_cluster_coefficients(c, 0, {p.data(), p.size()}, 0, tracks.ckey.data(), nullptr);
    EXPECT_EQ(got.rows, tracks.v.u("n"));
    EXPECT_EQ(got.cols, c.k);
    EXPECT_EQ(got.values, tracks.v.d("expect"));

    Decoder sp("spectral_shape");
    c.tool = SMSH_TOOL_SPECTRAL_PCA;
    c.frames = uint32_t(sp.shape.frames);
    c.key_frame = -1;
    c.k = sp.shape.units;
    c.widths.clear();
    for (size_t b = 0; b + 1 < sp.shape.bands.size(); ++b) c.widths.push_back(sp.shape.bands[b + 1] - sp.shape.bands[b]);
    c.steps = sp.wsteps;
    std::vector<double> key(c.k * 3);
    for (size_t i = 0; i < key.size(); ++i) key[i] = double(i) - 7.5;
    got = decode_cluster_coefficients(c, 0, {sp.v.bytes.data(), sp.v.bytes.size()}, 0, key.data(), nullptr);
    std::vector<double> Z = sp.v.d("expect");
    const uint64_t n = sp.shape.frames, K = c.k;
    ASSERT_EQ(got.rows, n);
    for (uint64_t t = 0; t < n; ++t)
        for (uint64_t k = 0; k < K; ++k)
            for (uint64_t d = 0; d < 3; ++d)
                ASSERT_NEAR(got.values[(t * K + k) * 3 + d], key[k * 3 + d] + Z[(k * 3 + d) * n + t], 1e-12);
    c.frames = 1;
    c.key_frame = 0;  // no coded frame: an empty payload only
    EXPECT_EQ(decode_cluster_coefficients(c, 0, {nullptr, 0}, 0, key.data(), nullptr).values.size(), 0u);
    EXPECT_THROW(decode_cluster_coefficients(c, 0, {sp.v.bytes.data(), 1}, 0, key.data(), nullptr), Error);

    Decoder vx("vertex_trajectory_plain");
    c.tool = SMSH_TOOL_VERTEX_PCA;
    c.frames = uint32_t(vx.shape.frames);
    c.key_frame = -1;
    c.k = vx.shape.units;
    c.widths = {c.k};
    c.steps = vx.wsteps;
    got = decode_cluster_coefficients(c, 0, {vx.v.bytes.data(), vx.v.bytes.size()}, 0, nullptr, &vx.tr);
    Z = vx.v.d("expect");
    const uint64_t nv = vx.shape.frames, V = c.k;
    ASSERT_EQ(got.rows, nv);
    ASSERT_EQ(got.cols, V);
    for (uint64_t t = 0; t < nv; ++t)
        for (uint64_t v = 0; v < V; ++v)
            for (uint64_t d = 0; d < 3; ++d)
                ASSERT_NEAR(got.values[(t * V + v) * 3 + d], Z[(v * 3 + d) * nv + t], 1e-12);
}

// Safety on any bytes: every bit of each payload flipped (of its first 512 bytes), and random payloads behind
// each vector's first bytes, decode or raise an Error (never crash, under ASan too).
TEST_P(CoefVectors, AnyDamageRaisesOnlyErrors) {
    Decoder dec(GetParam());
    const Buf &p = dec.v.bytes;
    for (size_t i = 0; i < p.size(); ++i)
        for (int bit = 0; bit < 8; ++bit) {
            if (i >= 512 && bit != int(i % 8)) continue;  // past 512 bytes, a bit per byte
            Buf b = p;
            b[i] ^= uint8_t(1u << bit);
            (void)dec.status(b);
        }
    uint64_t x = 0x9E3779B97F4A7C15ull;
    for (int trial = 0; trial < 300; ++trial) {
        Buf b(p.begin(), p.begin() + long(std::min<size_t>(p.size(), size_t(trial % 24))));
        size_t extra = size_t(trial * 7 % 97);
        for (size_t i = 0; i < extra; ++i) {
            x ^= x << 13, x ^= x >> 7, x ^= x << 17;
            b.push_back(uint8_t(x));
        }
        (void)dec.status(b);
    }
}
