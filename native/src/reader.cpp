// Primitive types (docs/format.md "Primitive types"), the CRC-32 and the errors.
#include <cmath>
#include <cstring>

#include "internal.hpp"

namespace smsh {

std::string located(const std::string &message, const std::string &section, int64_t offset) {
    std::string where;
    if (!section.empty()) where = "section " + section;
    if (offset >= 0) where += (where.empty() ? "" : ", ") + std::string("offset ") + std::to_string(offset);
    return where.empty() ? message : message + " (" + where + ")";
}

void fail(smsh_status status, const std::string &message, const std::string &section,
          int64_t offset) {
    throw Error(status, located(message, section, offset));
}

namespace {
struct CrcTable {
    uint32_t t[256];
    CrcTable() {
        for (uint32_t i = 0; i < 256; ++i) {
            uint32_t c = i;
            for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
            t[i] = c;
        }
    }
};
const CrcTable kCrc;
}  // namespace

uint32_t crc32(const uint8_t *data, size_t size, uint32_t crc) {
    uint32_t c = ~crc;
    for (size_t i = 0; i < size; ++i) c = kCrc.t[(c ^ data[i]) & 0xFF] ^ (c >> 8);
    return ~c;
}

void Reader::truncated(const std::string &field, uint64_t need) const {
    fail(SMSH_ERR_TRUNCATED,
         field + ": needs " + std::to_string(need) + " byte(s), " + std::to_string(remaining()) +
             " left",
         section_, int64_t(offset()));
}

void Reader::corrupt(const std::string &message, size_t at) const {
    fail(SMSH_ERR_CORRUPT, message, section_, int64_t(base_ + at));
}

Bytes Reader::raw(uint64_t n, const std::string &field) {
    if (n > remaining()) truncated(field, n);
    Bytes b{p_ + pos_, size_t(n)};
    pos_ += size_t(n);
    return b;
}

uint8_t Reader::u8(const std::string &field) { return raw(1, field).data[0]; }

uint16_t Reader::u16(const std::string &field) {
    const uint8_t *b = raw(2, field).data;
    return uint16_t(b[0] | (b[1] << 8));
}

uint32_t Reader::u32(const std::string &field) {
    const uint8_t *b = raw(4, field).data;
    return uint32_t(b[0]) | (uint32_t(b[1]) << 8) | (uint32_t(b[2]) << 16) | (uint32_t(b[3]) << 24);
}

uint64_t Reader::u64(const std::string &field) {
    const uint8_t *b = raw(8, field).data;
    uint64_t v = 0;
    for (int i = 7; i >= 0; --i) v = (v << 8) | b[i];
    return v;
}

double Reader::f64(const std::string &field, bool finite) {
    size_t start = pos_;
    uint64_t bits = u64(field);
    double v;
    std::memcpy(&v, &bits, 8);
    if (finite && !std::isfinite(v)) corrupt(field + ": non-finite value", start);
    return v;
}

float Reader::f32(const std::string &field, bool finite) {
    size_t start = pos_;
    uint32_t bits = u32(field);
    float v;
    std::memcpy(&v, &bits, 4);
    if (finite && !std::isfinite(v)) corrupt(field + ": non-finite value", start);
    return v;
}

uint64_t Reader::varint(const std::string &field, uint64_t max_value) {
    size_t start = pos_;
    uint64_t value = 0;
    for (int i = 0; i < 10; ++i) {
        if (pos_ >= n_) {
            pos_ = start;
            fail(SMSH_ERR_TRUNCATED, field + ": varint runs past the end", section_,
                 int64_t(base_ + start));
        }
        uint8_t byte = p_[pos_++];
        // the 10th byte holds bit 63 only: anything above is a value >= 2^64
        bool over = (i == 9) && (byte & 0x7E);
        value |= uint64_t(byte & 0x7F) << (7 * i);
        if (!(byte & 0x80)) {
            if (byte == 0 && i > 0) corrupt(field + ": non-canonical varint", start);
            if (over) corrupt(field + ": varint exceeds 64 bits", start);
            if (value > max_value)
                corrupt(field + ": " + std::to_string(value) + " exceeds the limit " +
                            std::to_string(max_value),
                        start);
            return value;
        }
    }
    corrupt(field + ": varint longer than 10 bytes", start);
}

int64_t Reader::svarint(const std::string &field) {
    uint64_t z = varint(field);
    return (z & 1) ? -int64_t(z >> 1) - 1 : int64_t(z >> 1);
}

Bytes Reader::blob(const std::string &field, uint64_t max_len) {
    size_t start = pos_;
    uint64_t n = varint(field + " length");
    if (n > max_len)
        corrupt(field + ": length " + std::to_string(n) + " exceeds the limit " +
                    std::to_string(max_len),
                start);
    if (n > remaining()) truncated(field, n);
    return raw(n, field);
}

void Reader::expect_end(const std::string &what) {
    if (remaining())
        fail(SMSH_ERR_TRAILING_BYTES,
             std::to_string(remaining()) + " unread byte(s) after the end of " +
                 (what.empty() ? (section_.empty() ? std::string("stream") : section_) : what),
             section_, int64_t(offset()));
}

}  // namespace smsh
