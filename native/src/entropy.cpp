// Entropy-coded integers (docs/format.md "Entropy-coded integers", "rANS").
#include <algorithm>

#include "internal.hpp"

namespace smsh {

namespace {
constexpr uint32_t kPrecision = 24;
constexpr uint64_t kTotal = uint64_t(1) << kPrecision;
constexpr uint64_t kInitialState = kTotal;
constexpr uint64_t kMaxCentral = 2047;
constexpr uint64_t kMaxBuckets = 64;

uint64_t code_weight(unsigned c) {
    if (c == 0) return 0;
    return uint64_t(((c - 1) % 2 == 0) ? 2 : 3) << ((c - 1) / 2);
}

struct Model {
    bool table = false;
    int64_t constant = 0;
    uint64_t R = 0;
    std::vector<uint32_t> freq, cdf;  // cdf has n+1 entries
};

// The count codes: bit 0 (absent) or bit 1 and 5 bits; zero padding to a byte.
std::vector<uint8_t> read_codes(Reader &r, uint64_t n, const std::string &field) {
    size_t start = r.pos();
    Bytes avail = r.peek(size_t((n * 6 + 7) / 8));
    uint64_t nbits = uint64_t(avail.size) * 8;
    auto bit = [&](uint64_t i) { return (avail.data[i >> 3] >> (7 - (i & 7))) & 1; };
    std::vector<uint8_t> codes(n, 0);
    uint64_t pos = 0;
    for (uint64_t i = 0; i < n; ++i) {
        if (pos >= nbits) r.truncated(field, (n + 7) / 8);
        if (bit(pos)) {
            if (pos + 6 > nbits) r.truncated(field, (pos + 6 + 7) / 8);
            unsigned c = 0;
            for (int k = 1; k <= 5; ++k) c = (c << 1) | bit(pos + k);
            if (c == 0) r.corrupt(field + ": a present symbol with code 0", start);
            codes[i] = uint8_t(c);
            pos += 6;
        } else {
            pos += 1;
        }
    }
    uint64_t used = (pos + 7) / 8;
    for (uint64_t i = pos; i < used * 8; ++i)
        if (bit(i)) r.corrupt(field + ": nonzero padding", start);
    r.raw(used, field);
    return codes;
}

// Pulls bits MSB first out of the escape blob; past its end it gives zeros and the
// length check at the end refuses the stream.
class BitCursor {
  public:
    explicit BitCursor(Bytes b) : b_(b) {}
    uint64_t take(unsigned n) {
        uint64_t v = 0;
        for (unsigned i = 0; i < n; ++i) {
            uint64_t byte = pos_ >> 3;
            unsigned bit = byte < b_.size ? (b_.data[byte] >> (7 - (pos_ & 7))) & 1 : 0;
            v = (v << 1) | bit;
            ++pos_;
        }
        return v;
    }
    uint64_t used() const { return pos_; }

  private:
    Bytes b_;
    uint64_t pos_ = 0;
};
}  // namespace

std::vector<uint32_t> frequencies_from_codes(const std::vector<uint8_t> &codes) {
    size_t n = codes.size();
    uint64_t s = 0;
    size_t top = 0;
    for (size_t i = 0; i < n; ++i) {
        s += code_weight(codes[i]);
        if (code_weight(codes[i]) > code_weight(codes[top])) top = i;
    }
    std::vector<uint32_t> f(n);
    uint64_t sum = 0, free = kTotal - n;
    for (size_t i = 0; i < n; ++i) {
        f[i] = uint32_t(1 + (code_weight(codes[i]) * free) / s);  // < 2^16 * 2^24
        sum += f[i];
    }
    f[top] = uint32_t(f[top] + (kTotal - sum));
    return f;
}

void read_bands(Reader &r, const std::vector<uint64_t> &counts, BandSink &sink) {
    uint64_t total = 0;
    for (uint64_t c : counts) total += c;
    if (total > MAX_COUNT)
        fail(SMSH_ERR_INTERNAL, "band counts sum to more than " + std::to_string(MAX_COUNT));
    std::vector<Model> models(counts.size());
    for (size_t i = 0; i < counts.size(); ++i) {
        std::string band = "band " + std::to_string(i);
        size_t at = r.pos();
        uint8_t kind = r.u8(band + " model kind");
        Model &m = models[i];
        if (kind == 0) {
            m.constant = r.svarint(band + " constant");
        } else if (kind == 1) {
            m.table = true;
            m.R = r.varint(band + " central range", kMaxCentral);
            uint64_t B = r.varint(band + " escape classes", kMaxBuckets);
            uint64_t n = 2 * m.R + 1 + 2 * B;
            if (n < 2) r.corrupt(band + ": alphabet of one symbol", at);
            std::vector<uint8_t> codes = read_codes(r, n, band + " count codes");
            if (std::all_of(codes.begin(), codes.end(), [](uint8_t c) { return c == 0; }))
                r.corrupt(band + ": every count code is zero", at);
            m.freq = frequencies_from_codes(codes);
            m.cdf.assign(n + 1, 0);
            for (size_t s = 0; s < n; ++s) m.cdf[s + 1] = m.cdf[s] + m.freq[s];
        } else {
            r.corrupt(band + ": unknown model kind " + std::to_string(kind), at);
        }
    }
    uint64_t n_words = r.varint("rANS word count");
    size_t at_words = r.pos();
    if (n_words > r.remaining() / 4) r.truncated("rANS words", n_words * 4);
    Bytes words = r.raw(n_words * 4, "rANS words");
    Bytes escape = r.blob("escape bits");
    bool has_table = std::any_of(models.begin(), models.end(), [](const Model &m) { return m.table; });
    if (!has_table && n_words) r.corrupt("rANS words without a coded band", at_words);
    auto word = [&](uint64_t i) {
        const uint8_t *p = words.data + 4 * i;
        return uint64_t(p[0]) | (uint64_t(p[1]) << 8) | (uint64_t(p[2]) << 16) |
               (uint64_t(p[3]) << 24);
    };
    uint64_t top = n_words;  // words[top-1] is the top of the stack
    if (top && word(top - 1) == 0) r.corrupt("rANS words: the data ends in a zero word", at_words);
    uint64_t state = 0;
    if (top) state = word(--top);
    if (top) state = (state << 32) | word(--top);

    BitCursor bits(escape);
    bool out_of_range = false;
    for (size_t i = 0; i < counts.size(); ++i) {
        const Model &m = models[i];
        if (!m.table) {
            for (uint64_t k = 0; k < counts[i]; ++k) sink.value(i, k, m.constant);
            continue;
        }
        const uint64_t R = m.R;
        for (uint64_t k = 0; k < counts[i]; ++k) {
            uint32_t q = uint32_t(state & (kTotal - 1));
            // the symbol s with cdf[s] <= q < cdf[s+1]
            size_t s = size_t(std::upper_bound(m.cdf.begin(), m.cdf.end(), q) - m.cdf.begin()) - 1;
            state = (state >> kPrecision) * m.freq[s] + (q - m.cdf[s]);
            if (state < (uint64_t(1) << 32) && top) state = (state << 32) | word(--top);
            int64_t v;
            if (s <= 2 * R) {
                v = int64_t(s) - int64_t(R);
            } else {
                uint64_t e = s - 2 * R - 1;
                unsigned b = unsigned(e >> 1);
                bool negative = e & 1;
                uint64_t u = (uint64_t(1) << b) + bits.take(b);  // < 2^64: m < 2^b, b <= 63
                uint64_t limit = negative ? (uint64_t(1) << 63) : (uint64_t(1) << 63) - 1;
                if (u > limit - R) {
                    out_of_range = true;
                    v = 0;
                } else {
                    uint64_t mag = u + R;
                    v = negative ? int64_t(~mag + 1) : int64_t(mag);
                }
            }
            sink.value(i, k, v);
        }
    }
    if (has_table && (state != kInitialState || top))
        r.corrupt("rANS data does not end in the initial state", at_words);
    uint64_t need = (bits.used() + 7) / 8;
    if (escape.size != need)
        r.corrupt("escape bits: " + std::to_string(escape.size) + " byte(s), expected " +
                  std::to_string(need));
    for (uint64_t i = bits.used(); i < need * 8; ++i)
        if ((escape.data[i >> 3] >> (7 - (i & 7))) & 1) r.corrupt("escape bits: nonzero padding");
    if (out_of_range) r.corrupt("escaped value outside the int64 range");
}

namespace {
class Collect : public BandSink {
  public:
    explicit Collect(const std::vector<uint64_t> &counts) : out(counts.size()) {}
    void value(size_t band, uint64_t, int64_t v) override { out[band].push_back(v); }
    std::vector<std::vector<int64_t>> out;
};
}  // namespace

std::vector<std::vector<int64_t>> read_bands(Reader &r, const std::vector<uint64_t> &counts) {
    Collect c(counts);
    read_bands(r, counts, c);
    return std::move(c.out);
}

}  // namespace smsh
