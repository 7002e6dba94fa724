// The container and its decoding order (docs/format.md "Container", "Decoding order and
// checks", "Versions and compatibility").
#include <gtest/gtest.h>

#include "builder.hpp"

using namespace smsh;
using namespace smsh_test;

namespace {
smsh_status container_error(const Buf &b) {
    try {
        read_container({b.data(), b.size()});
    } catch (const Error &e) {
        return e.status;
    }
    return SMSH_OK;
}

Buf two_sections() {
    return container({{TAG_PARAMS, {1, 2, 3}}, {TAG_METADATA, {4, 5}, 0}});
}
}  // namespace

TEST(Container, ReadsSectionsInOrder) {
    Buf b = two_sections();
    Container c = read_container({b.data(), b.size()});
    EXPECT_EQ(c.major, 1);
    EXPECT_EQ(c.minor, 1);
    ASSERT_EQ(c.sections.size(), 2u);
    EXPECT_EQ(c.sections[0].tag, TAG_PARAMS);
    EXPECT_EQ(c.sections[0].payload.size, 3u);
    EXPECT_EQ(c.sections[0].offset, 26u + 12u);
    EXPECT_EQ(c.sections[1].tag, TAG_METADATA);
    EXPECT_EQ(c.sections[1].offset, 26u + 12u + 3u + 12u);
}

TEST(Container, MagicThenVersion) {
    Buf b = two_sections();
    EXPECT_EQ(container_error({}), SMSH_ERR_TRUNCATED);  // no byte disagrees
    EXPECT_EQ(container_error({'S', 'M', 'S'}), SMSH_ERR_TRUNCATED);
    EXPECT_EQ(container_error({'S', 'M', 'X'}), SMSH_ERR_BAD_MAGIC);
    Buf lf = b;  // a text-mode transfer: CRLF -> LF
    lf.erase(lf.begin() + 4);
    EXPECT_EQ(container_error(lf), SMSH_ERR_BAD_MAGIC);
    EXPECT_EQ(container_error(Buf(b.begin(), b.begin() + 7)), SMSH_ERR_TRUNCATED);
    Buf v2 = b;
    v2[6] = 2;  // an unknown major version, whatever follows
    EXPECT_EQ(container_error(v2), SMSH_ERR_UNSUPPORTED_VERSION);
    EXPECT_EQ(container_error(Buf(v2.begin(), v2.begin() + 8)), SMSH_ERR_UNSUPPORTED_VERSION);
    EXPECT_EQ(container_error(Buf(b.begin(), b.begin() + 25)), SMSH_ERR_TRUNCATED);
}

TEST(Container, HeaderCrcBeforeFlags) {
    Buf b = two_sections();
    b[8] = 1;  // a reserved flag, CRC not updated
    EXPECT_EQ(container_error(b), SMSH_ERR_CHECKSUM);
    fix_header_crc(b);
    EXPECT_EQ(container_error(b), SMSH_ERR_CORRUPT);  // minor 1: our own version
    b[7] = 2;  // a newer minor version may define the bit
    fix_header_crc(b);
    EXPECT_EQ(container_error(b), SMSH_ERR_UNSUPPORTED_VERSION);
    Buf v10 = container({{TAG_PARAMS, {1}}}, 0, 0);
    EXPECT_EQ(container_error(v10), SMSH_OK);  // 1.0 streams read
    Buf v12 = container({{TAG_PARAMS, {1}}}, 7, 0);
    EXPECT_EQ(container_error(v12), SMSH_OK);  // so do newer minors without new bits
}

TEST(Container, CountAndLength) {
    Buf b = two_sections();
    Buf many = b;
    many[10] = 0x01, many[11] = 0x00, many[12] = 0x01, many[13] = 0x00;  // 65537 sections
    fix_header_crc(many);
    EXPECT_EQ(container_error(many), SMSH_ERR_CORRUPT);
    Buf small = b;
    small[14] = 30;  // below 26 + 12 * 2
    for (int i = 15; i < 22; ++i) small[i] = 0;
    fix_header_crc(small);
    EXPECT_EQ(container_error(small), SMSH_ERR_CORRUPT);
    Buf cut(b.begin(), b.end() - 1);
    EXPECT_EQ(container_error(cut), SMSH_ERR_TRUNCATED);
    Buf extra = b;
    extra.push_back(0);
    EXPECT_EQ(container_error(extra), SMSH_ERR_TRAILING_BYTES);
}

TEST(Container, SectionChecksInOrder) {
    // CRC first: a damaged tag with a damaged CRC is a checksum error
    Buf b = two_sections();
    b[26] = 0;  // tag of section 0 -> 0
    EXPECT_EQ(container_error(b), SMSH_ERR_CHECKSUM);
    Buf zero = container({{0, {1}}});
    EXPECT_EQ(container_error(zero), SMSH_ERR_CORRUPT);
    Buf reserved = container({{TAG_PARAMS, {1}, 3}});
    EXPECT_EQ(container_error(reserved), SMSH_ERR_CORRUPT);
    Buf reserved_newer = container({{TAG_PARAMS, {1}, 3}}, 2);
    EXPECT_EQ(container_error(reserved_newer), SMSH_ERR_UNSUPPORTED_VERSION);
    Buf required = container({{14, {1}, 1}});
    EXPECT_EQ(container_error(required), SMSH_ERR_UNSUPPORTED_VERSION);
    Buf optional = container({{0x8001, {1}, 0}, {TAG_PARAMS, {2}}});
    Container c = read_container({optional.data(), optional.size()});
    ASSERT_EQ(c.sections.size(), 1u);  // the unknown optional one is skipped
    EXPECT_EQ(c.sections[0].tag, TAG_PARAMS);
    // a section longer than the bytes left
    Buf longer = container({{TAG_PARAMS, {1, 2}}});
    longer[30] = 9;
    EXPECT_EQ(container_error(longer), SMSH_ERR_TRUNCATED);
    // a head cut short: count says 2, one section present
    Buf one = container({{TAG_PARAMS, Buf(20, 1)}});
    Buf fewer = container({{TAG_PARAMS, Buf(20, 1)}, {TAG_MOTION, {}}});
    fewer.resize(one.size() + 5);
    for (int i = 0; i < 8; ++i) fewer[14 + i] = uint8_t(uint64_t(fewer.size()) >> (8 * i));
    fix_header_crc(fewer);
    EXPECT_EQ(container_error(fewer), SMSH_ERR_TRUNCATED);
    // bytes after the last section, inside the declared length
    Buf after = container({{TAG_PARAMS, {1}}});
    after.push_back(0);
    for (int i = 0; i < 8; ++i) after[14 + i] = uint8_t(uint64_t(after.size()) >> (8 * i));
    fix_header_crc(after);
    EXPECT_EQ(container_error(after), SMSH_ERR_TRAILING_BYTES);
}

TEST(Container, EveryPrefixOfAFixtureIsRefused) {
    Buf b = read_file(std::string(SMSH_FIXTURES) + "/v1_1_spectral.smsh");
    ASSERT_GT(b.size(), 100u);
    EXPECT_EQ(status_of(b), SMSH_OK);
    for (size_t n = 0; n < b.size(); ++n) {
        Buf p(b.begin(), b.begin() + long(n));
        EXPECT_EQ(status_of(p), SMSH_ERR_TRUNCATED) << n;
    }
}

TEST(Container, EverySingleBitFlipOfTheHeaderIsRefused) {
    Buf b = read_file(std::string(SMSH_FIXTURES) + "/v1_0_bend.smsh");
    for (size_t i = 0; i < 26; ++i)
        for (int bit = 0; bit < 8; ++bit) {
            Buf x = b;
            x[i] ^= uint8_t(1 << bit);
            smsh_status st = status_of(x);
            EXPECT_NE(st, SMSH_OK) << i << ":" << bit;
            EXPECT_LE(int(st), int(SMSH_ERR_TRAILING_BYTES)) << i << ":" << bit;
        }
}
