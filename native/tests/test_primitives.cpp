// Primitive types and the CRC (docs/format.md "Primitive types", "CRC rule").
#include <gtest/gtest.h>

#include <cmath>

#include "builder.hpp"

using namespace smsh;
using smsh_test::Buf;

namespace {
uint64_t varint_of(const Buf &b, uint64_t max = UINT64_MAX) {
    Reader r({b.data(), b.size()}, "test");
    uint64_t v = r.varint("v", max);
    r.expect_end("test");
    return v;
}

smsh_status varint_error(const Buf &b, uint64_t max = UINT64_MAX) {
    try {
        varint_of(b, max);
    } catch (const Error &e) {
        return e.status;
    }
    return SMSH_OK;
}
}  // namespace

TEST(Crc32, IsTheZlibOne) {
    const char *s = "123456789";
    EXPECT_EQ(crc32(reinterpret_cast<const uint8_t *>(s), 9), 0xCBF43926u);
    EXPECT_EQ(crc32(nullptr, 0), 0u);
    // chained like zlib.crc32(b, crc)
    uint32_t c = crc32(reinterpret_cast<const uint8_t *>(s), 4);
    EXPECT_EQ(crc32(reinterpret_cast<const uint8_t *>(s) + 4, 5, c), 0xCBF43926u);
}

TEST(Varint, RoundTripsEveryLength) {
    for (uint64_t v : {uint64_t(0), uint64_t(1), uint64_t(127), uint64_t(128), uint64_t(300),
                       uint64_t(1) << 35, (uint64_t(1) << 63) - 1, uint64_t(1) << 63, UINT64_MAX}) {
        Buf b;
        smsh_test::put_varint(b, v);
        EXPECT_EQ(varint_of(b), v);
    }
    Buf max;
    smsh_test::put_varint(max, UINT64_MAX);
    EXPECT_EQ(max.size(), 10u);
}

TEST(Varint, RefusesNonCanonicalAndOverlong) {
    EXPECT_EQ(varint_error({0x80, 0x00}), SMSH_ERR_CORRUPT);  // 0 in two bytes
    EXPECT_EQ(varint_error({0x81, 0x80, 0x00}), SMSH_ERR_CORRUPT);
    EXPECT_EQ(varint_of({0x00}), 0u);  // a lone zero byte is canonical
    // 10th byte above bit 63: the value exceeds 64 bits
    EXPECT_EQ(varint_error({0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x02}), SMSH_ERR_CORRUPT);
    // more than 10 bytes
    EXPECT_EQ(varint_error(Buf(10, 0x80)), SMSH_ERR_CORRUPT);
    EXPECT_EQ(varint_error(Buf(11, 0x80)), SMSH_ERR_CORRUPT);
    // ends inside
    EXPECT_EQ(varint_error({0x80}), SMSH_ERR_TRUNCATED);
    EXPECT_EQ(varint_error({}), SMSH_ERR_TRUNCATED);
    EXPECT_EQ(varint_error(Buf(9, 0x80)), SMSH_ERR_TRUNCATED);
    // a field's own limit
    EXPECT_EQ(varint_error({0x05}, 4), SMSH_ERR_CORRUPT);
    EXPECT_EQ(varint_of({0x04}, 4), 4u);
}

TEST(Varint, ZigZag) {
    for (int64_t v : {int64_t(0), int64_t(-1), int64_t(1), int64_t(-2), INT64_MAX, INT64_MIN}) {
        Buf b;
        smsh_test::put_svarint(b, v);
        Reader r({b.data(), b.size()}, "test");
        EXPECT_EQ(r.svarint("s"), v);
    }
    Buf b = {0x03};  // z = 3 -> -2
    Reader r({b.data(), b.size()}, "test");
    EXPECT_EQ(r.svarint("s"), -2);
}

TEST(Reader, BoundsEveryField) {
    Buf b = {1, 2, 3};
    Reader r({b.data(), b.size()}, "S", 100);
    EXPECT_EQ(r.u16("a"), 0x0201);
    try {
        r.u32("b");
        FAIL();
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_TRUNCATED);
        EXPECT_NE(e.message.find("section S, offset 102"), std::string::npos) << e.message;
    }
    EXPECT_EQ(r.u8("c"), 3);
    EXPECT_NO_THROW(r.expect_end("S"));
}

TEST(Reader, FloatsMustBeFinite) {
    Buf b;
    smsh_test::put_f64(b, 1.0 / 0.0);
    Reader r({b.data(), b.size()}, "S");
    try {
        r.f64("x");
        FAIL();
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_CORRUPT);
    }
    Reader r2({b.data(), b.size()}, "S");
    EXPECT_TRUE(std::isinf(r2.f64("x", false)));
}

TEST(Reader, BlobsAndTrailingBytes) {
    Buf b = {3, 'a', 'b', 'c', 9};
    Reader r({b.data(), b.size()}, "S");
    Bytes blob = r.blob("name");
    EXPECT_EQ(blob.size, 3u);
    try {
        r.expect_end("S");
        FAIL();
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_TRAILING_BYTES);
    }
    Buf big = {5, 'a'};
    Reader r2({big.data(), big.size()}, "S");
    try {
        r2.blob("name", 4);
        FAIL();
    } catch (const Error &e) {
        EXPECT_EQ(e.status, SMSH_ERR_CORRUPT);  // over the field's limit before truncation
    }
}
