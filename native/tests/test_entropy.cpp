// Entropy-coded integers on the bytes the Python encoder writes (tests/data, made by
// make_vectors.py), and the refusals of docs/format.md "rANS".
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "builder.hpp"

using namespace smsh;
using namespace smsh_test;

namespace {
struct Vector {
    Buf bytes;
    std::vector<std::vector<int64_t>> bands;
    std::vector<uint64_t> counts;
};

Vector load(const std::string &name) {
    Vector v;
    std::string base = std::string(SMSH_TEST_DATA) + "/entropy_" + name;
    v.bytes = read_file(base + ".bin");
    std::ifstream t(base + ".txt");
    size_t nb = 0;
    t >> nb;
    for (size_t i = 0; i < nb; ++i) {
        uint64_t n;
        t >> n;
        std::vector<int64_t> band(n);
        for (auto &x : band) t >> x;
        v.bands.push_back(band);
        v.counts.push_back(n);
    }
    return v;
}

std::vector<std::vector<int64_t>> decode(const Buf &b, const std::vector<uint64_t> &counts) {
    Reader r({b.data(), b.size()}, "test");
    auto out = read_bands(r, counts);
    r.expect_end("entropy-coded data");
    return out;
}

smsh_status decode_error(const Buf &b, const std::vector<uint64_t> &counts) {
    try {
        decode(b, counts);
    } catch (const Error &e) {
        return e.status;
    }
    return SMSH_OK;
}

class PythonVectors : public ::testing::TestWithParam<const char *> {};
}  // namespace

TEST_P(PythonVectors, DecodeExactly) {
    Vector v = load(GetParam());
    ASSERT_FALSE(v.bytes.empty());
    EXPECT_EQ(decode(v.bytes, v.counts), v.bands);
}

TEST_P(PythonVectors, AWrongCountIsRefused) {
    Vector v = load(GetParam());
    bool coded = false;  // CONSTANT bands take any count
    for (size_t i = 0; i < v.bands.size(); ++i) {
        std::vector<uint64_t> c = v.counts;
        c[i] += 1;
        smsh_status st = decode_error(v.bytes, c);
        if (st != SMSH_OK) {
            EXPECT_EQ(st, SMSH_ERR_CORRUPT);
            coded = true;
        }
    }
    if (std::string(GetParam()) != "constant" && std::string(GetParam()) != "empty") {
        EXPECT_TRUE(coded);
    }
}

TEST_P(PythonVectors, EveryPrefixIsRefusedAndFlipsAreSafe) {
    Vector v = load(GetParam());
    for (size_t n = 0; n < v.bytes.size(); ++n) {
        Buf p(v.bytes.begin(), v.bytes.begin() + long(n));
        EXPECT_NE(decode_error(p, v.counts), SMSH_OK) << n;
    }
    // a flipped bit is refused with a stream error or decodes to some values (a constant
    // of an empty band, say); it never crashes (the sanitizer build checks that too)
    for (size_t i = 0; i < v.bytes.size(); ++i)
        for (int bit = 0; bit < 8; ++bit) {
            Buf x = v.bytes;
            x[i] ^= uint8_t(1 << bit);
            smsh_status st = decode_error(x, v.counts);
            EXPECT_LE(int(st), int(SMSH_ERR_TRAILING_BYTES)) << i;
        }
}

INSTANTIATE_TEST_SUITE_P(Entropy, PythonVectors,
                         ::testing::Values("constant", "empty", "small", "laplace", "escapes", "mixed", "labels"));

TEST(Frequencies, SumTo2Pow24AndFollowTheCodes) {
    std::vector<uint8_t> codes = {31, 30, 28, 25, 21, 16, 10, 3, 1, 0, 1, 5};
    auto f = frequencies_from_codes(codes);
    uint64_t sum = 0;
    for (auto x : f) {
        EXPECT_GE(x, 1u);
        sum += x;
    }
    EXPECT_EQ(sum, uint64_t(1) << 24);
    EXPECT_EQ(f[9], 1u);  // absent: the smallest frequency
    EXPECT_GT(f[0], f[1]);
}

TEST(Bands, ModelHeaderRefusals) {
    Buf kind = {2};
    EXPECT_EQ(decode_error(kind, {1}), SMSH_ERR_CORRUPT);  // unknown model kind
    Buf one = {1, 0, 0, 0x80};  // R = 0, B = 0: an alphabet of one symbol
    EXPECT_EQ(decode_error(one, {1}), SMSH_ERR_CORRUPT);
    Buf big_r = {1, 0x80, 0x10};  // R = 2048 > 2047
    EXPECT_EQ(decode_error(big_r, {1}), SMSH_ERR_CORRUPT);
    Buf zeros = {1, 1, 0, 0x00, 0, 0};  // R = 1, three codes all zero
    EXPECT_EQ(decode_error(zeros, {1}), SMSH_ERR_CORRUPT);
    Buf code0 = {1, 1, 0, 0x80, 0, 0};  // bit 1 then code 0
    EXPECT_EQ(decode_error(code0, {1}), SMSH_ERR_CORRUPT);
    Buf cut = {1, 1, 0};  // codes missing
    EXPECT_EQ(decode_error(cut, {1}), SMSH_ERR_TRUNCATED);
    Buf constant_words = {0, 2, 1, 0, 0, 0, 1, 0};  // CONSTANT 1 and one rANS word
    EXPECT_EQ(decode_error(constant_words, {3}), SMSH_ERR_CORRUPT);
    Buf constant = {0, 2, 0, 0};
    EXPECT_EQ(decode(constant, {3}), (std::vector<std::vector<int64_t>>{{1, 1, 1}}));
    Buf escape_bytes = {0, 2, 0, 1, 0};  // a byte of escape bits with no escape
    EXPECT_EQ(decode_error(escape_bytes, {3}), SMSH_ERR_CORRUPT);
    Buf trailing = {0, 2, 0, 0, 7};
    EXPECT_EQ(decode_error(trailing, {3}), SMSH_ERR_TRAILING_BYTES);
}

TEST(Bands, ZeroTopWordAndWrongFinalState) {
    // TABLE R = 1, B = 0: three codes 31 (bits 1 11111 x 3, padded: FF FF C0)
    auto table = [](std::vector<uint32_t> words) {
        Buf b = {1, 1, 0, 0xFF, 0xFF, 0xC0};
        put_varint(b, words.size());
        for (uint32_t w : words) put_le(b, w, 4);
        b.push_back(0);  // no escape bits
        return b;
    };
    EXPECT_EQ(decode(table({1u << 24}), {0}), (std::vector<std::vector<int64_t>>{{}}));
    EXPECT_EQ(decode_error(table({0}), {0}), SMSH_ERR_CORRUPT);        // a zero top word
    EXPECT_EQ(decode_error(table({1u << 24}), {1}), SMSH_ERR_CORRUPT); // not back at 2^24
    EXPECT_EQ(decode_error(table({}), {0}), SMSH_ERR_CORRUPT);         // state 0
    EXPECT_EQ(decode_error(table({5, 1u << 24}), {0}), SMSH_ERR_CORRUPT);  // words left
}
