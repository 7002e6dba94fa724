// Test helpers: byte writers and a container writer (bitstream/container.py's
// write_container), to build streams field by field.
#pragma once

#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "internal.hpp"

namespace smsh_test {

using Buf = std::vector<uint8_t>;

inline void put_le(Buf &b, uint64_t v, int n) {
    for (int i = 0; i < n; ++i) b.push_back(uint8_t(v >> (8 * i)));
}
inline void put_varint(Buf &b, uint64_t v) {
    do {
        uint8_t byte = v & 0x7F;
        v >>= 7;
        b.push_back(v ? byte | 0x80 : byte);
    } while (v);
}
inline void put_svarint(Buf &b, int64_t v) {
    put_varint(b, v >= 0 ? uint64_t(v) << 1 : ((~uint64_t(v)) << 1) | 1);
}
inline void put_f64(Buf &b, double d) {
    uint64_t u;
    std::memcpy(&u, &d, 8);
    put_le(b, u, 8);
}
inline void append(Buf &b, const Buf &x) { b.insert(b.end(), x.begin(), x.end()); }

struct Sec {
    uint16_t tag;
    Buf payload;
    uint16_t flags = 1;  // REQUIRED
};

inline Buf container(const std::vector<Sec> &sections, uint8_t minor = 1, uint16_t flags = 0) {
    Buf body;
    for (const Sec &s : sections) {
        Buf head;
        put_le(head, s.tag, 2);
        put_le(head, s.flags, 2);
        put_le(head, s.payload.size(), 4);
        uint32_t crc = smsh::crc32(s.payload.data(), s.payload.size(), smsh::crc32(head.data(), head.size()));
        append(body, head);
        put_le(body, crc, 4);
        append(body, s.payload);
    }
    Buf h = {'S', 'M', 'S', 'H', '\r', '\n', 1, minor};
    put_le(h, flags, 2);
    put_le(h, sections.size(), 4);
    put_le(h, 26 + body.size(), 8);
    put_le(h, smsh::crc32(h.data(), h.size()), 4);
    append(h, body);
    return h;
}

// Rewrites the header CRC after an edit of bytes 0..21.
inline void fix_header_crc(Buf &b) {
    uint32_t c = smsh::crc32(b.data(), 22);
    for (int i = 0; i < 4; ++i) b[22 + i] = uint8_t(c >> (8 * i));
}

inline Buf read_file(const std::string &path) {
    std::ifstream f(path, std::ios::binary);
    return Buf(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

inline smsh_status status_of(const Buf &b) {
    smsh_limits lim;
    smsh_limits_unlimited(&lim);
    smsh_stream *s = nullptr;
    smsh_status st = smsh_open(b.data(), b.size(), &lim, &s);
    smsh_close(s);
    return st;
}

}  // namespace smsh_test
