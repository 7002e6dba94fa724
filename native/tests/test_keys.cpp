// KEYFRAMES and MOTION (n-keys slice) on the bytes the Python writes: key-frame vectors
// (tests/data/keys_*, made by make_keys_vectors.py) decoded bit for bit, every prefix
// and one flip per byte refused with the Python's error class, every other flip safe;
// the motion's refusals built field by field.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "builder.hpp"
#include "keys.hpp"

using namespace smsh;
using namespace smsh_test;

namespace {
struct KeyVector {
    Buf payload;
    uint64_t n = 0;
    uint64_t J = 0;
    std::vector<uint32_t> faces;
    std::vector<uint64_t> bits;  // the positions' float64 bits
    std::vector<std::pair<std::vector<size_t>, std::string>> outcomes;  // {k} or {i, b}
};

KeyVector load(const std::string &name) {
    KeyVector v;
    std::string base = std::string(SMSH_TEST_DATA) + "/keys_" + name;
    v.payload = read_file(base + ".bin");
    std::ifstream t(base + ".txt");
    uint64_t m = 0;
    t >> v.n >> m >> v.J;
    v.faces.resize(3 * m);
    for (auto &f : v.faces) t >> f;
    v.bits.resize(v.J * v.n * 3);
    for (auto &b : v.bits) t >> b;
    std::ifstream e(base + ".err");
    std::string kind;
    while (e >> kind) {
        std::vector<size_t> at(kind == "P" ? 1 : 2);
        for (auto &x : at) e >> x;
        std::string cls;
        e >> cls;
        v.outcomes.emplace_back(at, cls);
    }
    return v;
}

std::string outcome(const Buf &b, const KeyVector &v, TraversalCache *cache) {
    try {
        decode_keyframes({b.data(), b.size()}, v.faces, v.n, -1, 0, "KEYFRAMES", nullptr, cache);
    } catch (const Error &e) {
        return smsh_status_name(e.status);
    }
    return "ok";
}

std::vector<uint64_t> bits_of(const std::vector<double> &x) {
    std::vector<uint64_t> out(x.size());
    std::memcpy(out.data(), x.data(), x.size() * 8);
    return out;
}

const char *kVectors[] = {"sphere_auto", "sphere_modes", "sphere_bits4", "odd_modes", "odd_auto",
                          "legacy_sphere", "legacy_odd", "fixture_v1_0", "fixture_v1_1"};

class KeyVectors : public ::testing::TestWithParam<const char *> {};
}  // namespace

TEST_P(KeyVectors, DecodeBitForBit) {
    KeyVector v = load(GetParam());
    ASSERT_FALSE(v.payload.empty());
    uint32_t J = 0;
    auto pos = decode_keyframes({v.payload.data(), v.payload.size()}, v.faces, v.n, int64_t(v.J), 77,
                                "KEYFRAMES", &J);
    EXPECT_EQ(J, v.J);
    EXPECT_EQ(bits_of(pos), v.bits);
    TraversalCache cache;  // the same with a cache, twice
    for (int i = 0; i < 2; ++i)
        EXPECT_EQ(bits_of(decode_keyframes({v.payload.data(), v.payload.size()}, v.faces, v.n, -1, 0,
                                           "KEYFRAMES", nullptr, &cache)),
                  v.bits);
}

TEST_P(KeyVectors, OneAtATime) {
    KeyVector v = load(GetParam());
    std::vector<double> all;
    uint32_t seen = 0;
    uint32_t J = decode_keyframes_each({v.payload.data(), v.payload.size()}, v.faces, v.n, -1, 0,
                                       "KEYFRAMES", nullptr, [&](uint32_t j, const double *p) {
                                           EXPECT_EQ(j, seen++);
                                           all.insert(all.end(), p, p + 3 * v.n);
                                       });
    EXPECT_EQ(J, v.J);
    EXPECT_EQ(bits_of(all), v.bits);
}

TEST_P(KeyVectors, OtherFacesAreSafe) {
    // the payload over another mesh's faces (a damaged CONNECTIVITY would do this):
    // stream errors or some positions, never a crash
    KeyVector v = load(GetParam());
    for (const char *other : {"odd_auto", "sphere_auto"}) {
        KeyVector o = load(other);
        for (uint64_t n : {o.n, o.n + 7}) {
            KeyVector w = v;
            w.faces = o.faces;
            w.n = n;
            std::string out = outcome(v.payload, w, nullptr);
            EXPECT_TRUE(out == "ok" || out == "TruncatedStreamError" || out == "CorruptStreamError" ||
                        out == "TrailingBytesError")
                << out;
        }
    }
}

TEST_P(KeyVectors, AWrongCountIsCorrupt) {
    KeyVector v = load(GetParam());
    try {
        decode_keyframes({v.payload.data(), v.payload.size()}, v.faces, v.n, int64_t(v.J) + 1, 100);
        FAIL() << "a wrong key-frame count was accepted";
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_CORRUPT);
        EXPECT_NE(e.message.find("section KEYFRAMES, offset 10"), std::string::npos) << e.message;
    }
}

TEST_P(KeyVectors, DamageGetsThePythonsErrorClass) {
    KeyVector v = load(GetParam());
    ASSERT_EQ(v.outcomes.size(), 2 * v.payload.size());
    TraversalCache cache;
    for (auto &[at, cls] : v.outcomes) {
        Buf b;
        if (at.size() == 1) {
            b.assign(v.payload.begin(), v.payload.begin() + long(at[0]));
        } else {
            b = v.payload;
            b[at[0]] ^= uint8_t(1 << at[1]);
        }
        EXPECT_EQ(outcome(b, v, &cache), cls) << GetParam() << (at.size() == 1 ? " prefix " : " flip at ") << at[0];
    }
}

TEST_P(KeyVectors, EveryFlipIsSafe) {
    KeyVector v = load(GetParam());
    TraversalCache cache;
    for (size_t i = 0; i < v.payload.size(); ++i)
        for (int bit = 0; bit < 8; ++bit) {
            Buf x = v.payload;
            x[i] ^= uint8_t(1 << bit);
            std::string o = outcome(x, v, &cache);
            EXPECT_TRUE(o == "ok" || o == "TruncatedStreamError" || o == "CorruptStreamError" ||
                        o == "TrailingBytesError")
                << i << " " << bit << " " << o;
        }
}

INSTANTIATE_TEST_SUITE_P(Keys, KeyVectors, ::testing::ValuesIn(kVectors));

TEST(Traversal, AreOrdersOfEveryVertex) {
    KeyVector v = load("odd_auto");
    for (int method = 0; method < 2; ++method) {
        Traversal t = method ? greedy_traversal(v.faces, v.n) : legacy_traversal(v.faces, v.n);
        std::vector<uint32_t> sorted = t.order;
        std::sort(sorted.begin(), sorted.end());
        for (uint32_t i = 0; i < v.n; ++i) EXPECT_EQ(sorted[i], i);
        EXPECT_EQ(t.indptr.size(), v.n + 1);
        EXPECT_EQ(t.terms.size(), 3 * t.indptr.back());
        for (uint32_t x = 0; x < v.n; ++x) EXPECT_GT(t.indptr[x + 1], t.indptr[x]);
    }
}

TEST(Traversal, BadFacesAreACallerBug) {
    try {
        greedy_traversal({0, 1, 5}, 3);
        FAIL();
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_INTERNAL);
    }
}

// ------------------------------------------------------------------ MOTION

namespace {
Buf motion_header(uint8_t rot_bits, double step) {
    Buf b = {rot_bits};
    put_f64(b, step);
    return b;
}

smsh_status motion_error(const Buf &b, uint64_t frames) {
    try {
        decode_motion({b.data(), b.size()}, frames, 0);
    } catch (const Error &e) {
        return e.status;
    }
    return SMSH_OK;
}

void frame(Buf &b, uint64_t idx, int64_t d0, int64_t d1, int64_t d2, int64_t t0, int64_t t1, int64_t t2) {
    uint64_t z = d0 >= 0 ? uint64_t(d0) << 1 : ((~uint64_t(d0)) << 1) | 1;
    put_varint(b, (z << 2) | idx);
    for (int64_t v : {d1, d2, t0, t1, t2}) put_svarint(b, v);
}
}  // namespace

TEST(Motion, IdentityAndDeltas) {
    Buf b = motion_header(16, 0.5);
    frame(b, 0, 0, 0, 0, 2, -4, 6);     // identity, t = (1, -2, 3)
    frame(b, 0, 100, 0, 0, 1, 1, 1);    // x component 100 (delta: same idx)
    frame(b, 1, 5, 0, 0, 0, 0, 0);      // idx 1: values, not deltas
    Motion m = decode_motion({b.data(), b.size()}, 3, 0);
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int i = 0; i < 9; ++i) EXPECT_EQ(m.R[i], I[i]);
    EXPECT_EQ(m.t[0], 1.0);
    EXPECT_EQ(m.t[1], -2.0);
    EXPECT_EQ(m.t[2], 3.0);
    EXPECT_EQ(m.t[3], 1.5);
    // frame 1: q = (sqrt(1 - c^2), c, 0, 0), c = 100 / (32767 sqrt 2): a rotation about x
    double c = 100.0 / (32767.0 * std::sqrt(2.0));
    EXPECT_NEAR(m.R[9 + 5], -2 * c * std::sqrt(1 - c * c), 1e-15);
    EXPECT_EQ(m.R[9 + 0], 1.0);
    // frame 2: idx 1 dropped, so w = 5/scale, x = largest: about 180 degrees around x
    EXPECT_LT(m.R[18 + 4], -0.99);
}

TEST(Motion, Refusals) {
    Buf ok = motion_header(16, 0.5);
    frame(ok, 0, 0, 0, 0, 0, 0, 0);
    EXPECT_EQ(motion_error(ok, 1), SMSH_OK);
    Buf trailing = ok;
    trailing.push_back(0);
    EXPECT_EQ(motion_error(trailing, 1), SMSH_ERR_TRAILING_BYTES);
    EXPECT_EQ(motion_error(ok, 2), SMSH_ERR_TRUNCATED);  // 6 bytes a frame, checked first
    for (size_t n = 0; n < ok.size(); ++n)
        EXPECT_EQ(motion_error(Buf(ok.begin(), ok.begin() + long(n)), 1), SMSH_ERR_TRUNCATED) << n;
    for (uint8_t bits : {0, 3, 25, 255}) {
        Buf b = ok;
        b[0] = bits;
        EXPECT_EQ(motion_error(b, 1), SMSH_ERR_CORRUPT);
    }
    for (double step : {0.0, -1.0, double(NAN), double(INFINITY)}) {
        Buf b = motion_header(16, step);
        frame(b, 0, 0, 0, 0, 0, 0, 0);
        EXPECT_EQ(motion_error(b, 1), SMSH_ERR_CORRUPT) << step;
    }
    Buf rot = motion_header(8, 1.0);
    frame(rot, 2, 127, -127, 0, 0, 0, 0);
    EXPECT_EQ(motion_error(rot, 1), SMSH_OK);
    rot = motion_header(8, 1.0);
    frame(rot, 2, 127, 0, 0, 0, 0, 0);
    frame(rot, 2, 1, 0, 0, 0, 0, 0);  // 128 > 2^7 - 1
    EXPECT_EQ(motion_error(rot, 2), SMSH_ERR_CORRUPT);
    Buf big = motion_header(8, 1.0);
    frame(big, 0, INT64_MAX, 0, 0, 0, 0, 0);  // a delta near 2^63 (no overflow either)
    EXPECT_EQ(motion_error(big, 1), SMSH_ERR_CORRUPT);
    Buf tr = motion_header(16, 1.0);
    frame(tr, 0, 0, 0, 0, (int64_t(1) << 52) - 1, 0, 0);
    EXPECT_EQ(motion_error(tr, 1), SMSH_OK);
    frame(tr, 0, 0, 0, 0, 1, 0, 0);  // 2^52
    EXPECT_EQ(motion_error(tr, 2), SMSH_ERR_CORRUPT);
    Buf wrap = motion_header(16, 1.0);
    frame(wrap, 0, 0, 0, 0, (int64_t(1) << 52) - 1, 0, 0);
    frame(wrap, 0, 0, 0, 0, INT64_MAX, 0, 0);  // would overflow int64
    EXPECT_EQ(motion_error(wrap, 2), SMSH_ERR_CORRUPT);
    Buf over = motion_header(16, 1e300);
    frame(over, 0, 0, 0, 0, 1 << 30, 0, 0);  // 2^30 * 1e300 = inf
    EXPECT_EQ(motion_error(over, 1), SMSH_ERR_CORRUPT);
}

TEST(Traversal, ResidualOrdersAreThePythons) {
    for (auto [mesh, vec] : {std::pair<const char *, const char *>{"sphere", "sphere_auto"}, {"odd", "odd_auto"}}) {
        KeyVector v = load(vec);
        std::ifstream t(std::string(SMSH_TEST_DATA) + "/keys_" + mesh + ".order");
        for (int method = 1; method >= 0; --method) {
            std::string line;
            std::getline(t, line);
            std::istringstream in(line);
            std::vector<uint32_t> want;
            for (uint32_t x; in >> x;) want.push_back(x);
            Traversal tr = method ? greedy_traversal(v.faces, v.n) : legacy_traversal(v.faces, v.n);
            EXPECT_EQ(tr.order, want) << mesh << " method " << method;
        }
    }
}
