// CONNECTIVITY (methods 0, 1 and 2) on the payloads the Python writes (tests/data, made by
// make_connectivity_vectors.py): the faces exactly, and the refusals of docs/format.md.
#include <gtest/gtest.h>

#include <fstream>

#include "builder.hpp"
#include "connectivity.hpp"

using namespace smsh;
using namespace smsh_test;

namespace {
struct Vector {
    Buf bytes;
    uint64_t n = 0, m = 0;
    std::vector<int32_t> faces;
};

Vector load(const std::string &name) {
    Vector v;
    std::string base = std::string(SMSH_TEST_DATA) + "/connectivity_" + name;
    v.bytes = read_file(base + ".bin");
    std::ifstream t(base + ".txt");
    t >> v.n >> v.m;
    v.faces.resize(size_t(v.m) * 3);
    for (auto &x : v.faces) t >> x;
    return v;
}

smsh_status status_of(const Buf &b, uint64_t n, uint64_t m) {
    try {
        decode_connectivity({b.data(), b.size()}, n, m);
        return SMSH_OK;
    } catch (const Error &e) {
        return e.status;
    }
}

const char *const NAMES[] = {"sphere",     "grid",        "two_spheres", "isolated",
                             "nonmanifold", "degenerate", "soup",        "shuffled",
                             "empty",      "legacy_sphere", "legacy_soup", "legacy_degenerate",
                             "any_sphere_r0_e0", "any_sphere_r1_e4", "any_shuffled_r0_e2",
                             "any_shuffled_r1_e1", "any_two_spheres_r1_e3", "any_grid_r0_e4",
                             "any_nonmanifold_r0_e1", "any_nonmanifold_r1_e0",
                             "any_degenerate_r0_e3", "any_soup_r1_e2", "any_soup_r0_e0",
                             "any_isolated_r0_e0"};
}  // namespace

TEST(Connectivity, DecodesThePythonVectorsExactly) {
    for (const char *name : NAMES) {
        Vector v = load(name);
        ASSERT_FALSE(v.bytes.empty()) << name;
        EXPECT_EQ(decode_connectivity({v.bytes.data(), v.bytes.size()}, v.n, v.m), v.faces)
            << name;
    }
}

TEST(Connectivity, TheCApiGivesTheSameFaces) {
    Vector v = load("sphere");
    std::vector<int32_t> out(v.faces.size());
    ASSERT_EQ(smsh_decode_connectivity(v.bytes.data(), v.bytes.size(), uint32_t(v.n),
                                       uint32_t(v.m), out.data()),
              SMSH_OK);
    EXPECT_EQ(out, v.faces);
    EXPECT_EQ(smsh_decode_connectivity(nullptr, 3, 1, 1, out.data()),
              SMSH_ERR_INVALID_ARGUMENT);
}

TEST(Connectivity, CountsMustMatchParams) {
    Vector v = load("grid");
    EXPECT_EQ(status_of(v.bytes, v.n + 1, v.m), SMSH_ERR_CORRUPT);
    EXPECT_EQ(status_of(v.bytes, v.n, v.m - 1), SMSH_ERR_CORRUPT);
}

TEST(Connectivity, UnknownMethodAndModesAreCorrupt) {
    Vector v = load("grid");
    Buf b = v.bytes;
    b[0] = 3;
    EXPECT_EQ(status_of(b, v.n, v.m), SMSH_ERR_CORRUPT);
    b = v.bytes;
    b[3] = 8;  // FAR mode of corner 0 (n = 56, m = 84: one byte each)
    EXPECT_EQ(status_of(b, v.n, v.m), SMSH_ERR_CORRUPT);
}

TEST(Connectivity, TrailingBytesAreRefused) {
    Vector v = load("sphere");
    Buf b = v.bytes;
    b.push_back(0);
    EXPECT_EQ(status_of(b, v.n, v.m), SMSH_ERR_TRAILING_BYTES);
}

TEST(Connectivity, EveryPrefixIsRefusedWithoutACrash) {
    for (const char *name : {"grid", "degenerate", "legacy_degenerate", "any_grid_r0_e4",
                             "any_nonmanifold_r1_e0"}) {
        Vector v = load(name);
        for (size_t k = 0; k < v.bytes.size(); ++k) {
            Buf b(v.bytes.begin(), v.bytes.begin() + long(k));
            smsh_status s = status_of(b, v.n, v.m);
            EXPECT_TRUE(s == SMSH_ERR_TRUNCATED || s == SMSH_ERR_CORRUPT) << name << " " << k;
        }
    }
}

TEST(Connectivity, BitFlipsNeverCrash) {
    for (const char *name : {"grid", "nonmanifold", "legacy_soup", "any_grid_r0_e4",
                             "any_nonmanifold_r0_e1", "any_degenerate_r0_e3"}) {
        Vector v = load(name);
        for (size_t i = 0; i < v.bytes.size(); ++i)
            for (int bit : {0, 3, 7}) {
                Buf b = v.bytes;
                b[i] ^= uint8_t(1 << bit);
                smsh_status s = status_of(b, v.n, v.m);
                EXPECT_TRUE(s == SMSH_OK || (s >= SMSH_ERR_TRUNCATED && s <= SMSH_ERR_TRAILING_BYTES))
                    << name << " " << i << " " << bit;
            }
    }
}
