// The container (docs/format.md "Container", "Decoding order and checks").
#include <cstdio>
#include <cstring>

#include "internal.hpp"

namespace smsh {

namespace {
constexpr uint8_t kMagic[6] = {'S', 'M', 'S', 'H', '\r', '\n'};
constexpr int kFormatMinor = 1;  // the newest minor version this decoder reads
constexpr uint64_t kMaxSections = 65536;
constexpr uint64_t kHeaderSize = 26;
constexpr uint64_t kSectionHead = 12;
// Flag bits defined per minor version (major 1): none in the header, REQUIRED per section.
constexpr uint16_t kHeaderDefined = 0;
constexpr uint16_t kSectionDefined = 1;

std::string hex4(unsigned v) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%#06x", v);
    return buf;
}

Container read_v1(Bytes data, int minor) {
    Reader r(data, "header");
    r.raw(8, "magic and version");
    if (r.remaining() < kHeaderSize - 8) r.truncated("container header", kHeaderSize - 8);
    uint16_t flags = r.u16("flags");
    uint32_t count = r.u32("section count");
    uint64_t length = r.u64("stream length");
    uint32_t crc = r.u32("header CRC-32");
    if (crc != crc32(data.data, kHeaderSize - 4))
        fail(SMSH_ERR_CHECKSUM, "container header CRC-32 mismatch", "header", 22);
    bool newer = minor > kFormatMinor;
    smsh_status reserved = newer ? SMSH_ERR_UNSUPPORTED_VERSION : SMSH_ERR_CORRUPT;
    if (flags & ~kHeaderDefined)
        fail(reserved, "header flags " + hex4(flags) + " set reserved bits", "header", 8);
    if (count > kMaxSections)
        fail(SMSH_ERR_CORRUPT,
             std::to_string(count) + " sections (limit " + std::to_string(kMaxSections) + ")",
             "header", 10);
    if (length < kHeaderSize + kSectionHead * count)
        fail(SMSH_ERR_CORRUPT,
             "stream length " + std::to_string(length) + " too small for " +
                 std::to_string(count) + " sections",
             "header", 14);
    if (length > data.size)
        fail(SMSH_ERR_TRUNCATED,
             "stream is " + std::to_string(data.size) + " bytes, header says " +
                 std::to_string(length),
             "header", int64_t(data.size));
    if (length < data.size)
        fail(SMSH_ERR_TRAILING_BYTES,
             std::to_string(data.size - length) + " byte(s) after the declared end", "header",
             int64_t(length));
    Container c;
    c.major = 1;
    c.minor = minor;
    c.length = length;
    for (uint32_t i = 0; i < count; ++i) {
        uint64_t start = r.offset();
        std::string name = "section #" + std::to_string(i);
        if (r.remaining() < kSectionHead)
            fail(SMSH_ERR_TRUNCATED,
                 name + ": head needs 12 bytes, " + std::to_string(r.remaining()) + " left", name,
                 int64_t(start));
        Bytes head = r.raw(8, name + " head");
        Reader hr(head, name, start);
        uint16_t tag = hr.u16("tag");
        uint16_t sflags = hr.u16("flags");
        uint32_t size = hr.u32("length");
        uint32_t scrc = r.u32(name + " CRC-32");
        const char *known = tag_name(tag);
        name = (*known ? std::string(known) : "tag " + std::to_string(tag)) + " (#" +
               std::to_string(i) + ")";
        if (size > r.remaining())
            fail(SMSH_ERR_TRUNCATED,
                 "payload of " + std::to_string(size) + " bytes, " +
                     std::to_string(r.remaining()) + " left",
                 name, int64_t(r.offset()));
        uint64_t payload_at = r.offset();
        Bytes payload = r.raw(size, name + " payload");
        if (scrc != crc32(payload.data, payload.size, crc32(head.data, head.size)))
            fail(SMSH_ERR_CHECKSUM, "section CRC-32 mismatch", name, int64_t(start));
        if (sflags & ~kSectionDefined)
            fail(reserved, "section flags " + hex4(sflags) + " set reserved bits", name,
                 int64_t(start + 2));
        if (tag == 0) fail(SMSH_ERR_CORRUPT, "section tag 0", name, int64_t(start));
        if (!*known) {
            if (sflags & 1)
                fail(SMSH_ERR_UNSUPPORTED_VERSION,
                     "required section with unknown tag " + std::to_string(tag), name,
                     int64_t(start));
            continue;  // an unknown optional section is skipped
        }
        c.sections.push_back({tag, payload, payload_at});
    }
    r.expect_end("the last section");
    return c;
}
}  // namespace

const char *tag_name(uint16_t tag) {
    switch (tag) {
        case TAG_PARAMS: return "PARAMS";
        case TAG_CONNECTIVITY: return "CONNECTIVITY";
        case TAG_PERMUTATION: return "PERMUTATION";
        case TAG_KEYFRAMES: return "KEYFRAMES";
        case TAG_MOTION: return "MOTION";
        case TAG_CLUSTERS: return "CLUSTERS";
        case TAG_COEFFICIENTS: return "COEFFICIENTS";
        case TAG_BAND_STEPS: return "BAND_STEPS";
        case TAG_GHOST: return "GHOST";
        case TAG_INDEX: return "INDEX";
        case TAG_METADATA: return "METADATA";
        case TAG_ISOLATED: return "ISOLATED";
        case TAG_TOOLS: return "TOOLS";
        case TAG_EXTENSION: return "EXTENSION";
        default: return "";
    }
}

Container read_container(Bytes data) {
    size_t n = data.size < 6 ? data.size : 6;
    if (n && std::memcmp(data.data, kMagic, n) != 0)
        fail(SMSH_ERR_BAD_MAGIC, "not a spectramesh stream (bad magic bytes)", "header", 0);
    if (data.size < 8)
        fail(SMSH_ERR_TRUNCATED,
             "stream of " + std::to_string(data.size) + " bytes ends inside the header", "header",
             int64_t(data.size));
    int major = data.data[6], minor = data.data[7];
    // The version dispatch: major version -> reader (only major 1 exists).
    if (major != 1)
        fail(SMSH_ERR_UNSUPPORTED_VERSION,
             "format version " + std::to_string(major) + "." + std::to_string(minor) +
                 "; this decoder reads major version(s) 1",
             "header", 6);
    return read_v1(data, minor);
}

}  // namespace smsh
