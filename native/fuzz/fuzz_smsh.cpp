// libFuzzer target of libsmsh (issue 21, "Safe on untrusted bytes"; docs/robustness.md).
//
// One input is a whole stream: smsh_open under tight decoder limits (so one input costs
// milliseconds), then every reader of the C API on the handle, then smsh_decode_frames.
// Invariants (a violation aborts, and libFuzzer reports the input):
//   - a failing call returns a status other than OK that smsh_last_error() repeats, with
//     a non-empty one-line message; never SMSH_ERR_INTERNAL ("InternalError": a bug) and
//     never SMSH_ERR_INVALID_ARGUMENT (the target passes valid arguments);
//   - what a successful call returns is well-formed: faces within 0..V-1, positions,
//     key-frames, the motion and frame times finite, cluster entries consistent;
//   - ASan/UBSan: no memory error, no undefined behaviour, no leak.
//
// The custom mutator keeps the container sealed most of the time: it mutates one
// section's payload (or one section of a ghost stream's inner stream), then rewrites the
// lengths and every CRC-32, so that mutations reach the payload decoders instead of
// dying at the checksum; some mutations stay raw (the container's own checks).
//
// Build: make native-fuzz (clang, -DSMSH_FUZZ=ON, native/build-fuzz).
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "smsh.h"

// smsh_decode_frames may not be in the library yet (issue 21: the lead's frames slice):
// weak, so that the target links either way and calls it only when it is there.
extern "C" {
__attribute__((weak)) smsh_status smsh_decode_frames(smsh_stream *stream, uint32_t first,
                                                     uint32_t count, double *out,
                                                     size_t n_values);
__attribute__((weak)) smsh_status smsh_decode_frames_f32(smsh_stream *stream, uint32_t first,
                                                         uint32_t count, float *out,
                                                         size_t n_values);
size_t LLVMFuzzerMutate(uint8_t *data, size_t size, size_t max_size);
}

namespace {

// Tight limits: a stream that asks for more is refused at smsh_open (DecodeLimitError).
constexpr uint64_t kMaxVertices = 1024;
constexpr uint64_t kMaxMemory = uint64_t(8) << 20;
// What the target allocates for an output buffer of its own (values); a bigger output
// (a count the stream may legitimately state) is not requested.
constexpr uint64_t kMaxOutput = uint64_t(1) << 21;
// smsh_decode_frames only for a basis of at most this many values (vertices x bases):
// the eigen-solver's cost grows as V k^2 and is sanitized here.
constexpr uint64_t kMaxDecode = uint64_t(1) << 15;

[[noreturn]] void violation(const char *what, const char *detail = "") {
    std::fprintf(stderr, "fuzz_smsh: invariant violated: %s %s\n", what, detail);
    std::fprintf(stderr, "  last error: %s: %s\n", smsh_status_name(smsh_last_error()),
                 smsh_last_error_message());
    std::abort();
}

// The status of a call that had valid arguments: OK, or a stream class with a message.
bool ok(smsh_status s, const char *call) {
    if (s == SMSH_OK) return true;
    if (s == SMSH_ERR_INTERNAL || std::strcmp(smsh_status_name(s), "InternalError") == 0)
        violation("SMSH_ERR_INTERNAL from", call);
    if (s == SMSH_ERR_INVALID_ARGUMENT) violation("SMSH_ERR_INVALID_ARGUMENT from", call);
    if (smsh_last_error() != s) violation("smsh_last_error() differs from the status of", call);
    const char *m = smsh_last_error_message();
    if (!m || !*m) violation("empty message from", call);
    if (std::strchr(m, '\n') || std::strchr(m, '\r')) violation("message of two lines from", call);
    return false;
}

void finite(const double *x, size_t n, const char *what) {
    for (size_t i = 0; i < n; ++i)
        if (!std::isfinite(x[i])) violation("non-finite value in", what);
}

void read_all(smsh_stream *s, uint64_t pick) {
    // header, counts and metadata
    int major = -1, minor = -1;
    smsh_format_version(s, &major, &minor);
    if (major != 1) violation("format major is not 1");
    if (smsh_stream_bytes(s) == 0) violation("zero stream bytes");
    const uint32_t F = smsh_frames(s), V = smsh_vertices(s), T = smsh_faces(s);
    const uint32_t J = smsh_clusters(s);
    if (F == 0 || V < 3 || T == 0 || J == 0 || J > F) violation("counts out of range");
    if (V > kMaxVertices) violation("vertices beyond max_vertices");
    if (!std::isfinite(smsh_fps(s)) || smsh_fps(s) < 0) violation("fps");
    (void)smsh_keyframe_method(s);
    (void)smsh_decoder_flags(s);
    size_t name_len = 0;
    const char *name = smsh_name(s, &name_len);
    if (name && name_len) {
        volatile char c = name[name_len - 1];
        (void)c;
    }
    if (smsh_has_frame_times(s)) {
        std::vector<double> t(F);
        if (ok(smsh_frame_times(s, t.data(), F), "smsh_frame_times")) finite(t.data(), F, "frame times");
    }
    std::vector<uint32_t> per(J, 0);
    for (uint32_t f = 0; f < F; ++f) {
        int32_t c = smsh_frame_cluster(s, f);
        if (c < 0 || uint32_t(c) >= J) violation("frame cluster out of range");
        ++per[uint32_t(c)];
    }
    if (smsh_frame_cluster(s, F) != -1) violation("frame cluster past the end");
    for (uint32_t j = 0; j < J; ++j) {
        smsh_cluster_info ci;
        if (!ok(smsh_cluster(s, j, &ci), "smsh_cluster")) continue;
        if (ci.frames != per[j]) violation("cluster frame count");
        if (ci.tool > 2 || ci.bands == 0 || ci.k == 0 || ci.k > V) violation("cluster entry");
        if (!(ci.step_min > 0) || !std::isfinite(ci.step_max)) violation("cluster steps");
    }
    // the bit budget and the cost
    const size_t B = smsh_budget_count(s);
    for (size_t i = 0; i < B; ++i) {
        const char *n = nullptr;
        uint64_t bytes = 0;
        if (ok(smsh_budget_entry(s, i, &n, &bytes), "smsh_budget_entry") && (!n || !*n))
            violation("budget entry without a name");
    }
    smsh_cost cost;
    smsh_decode_cost(s, &cost);
    smsh_limits lim;
    smsh_limits_default(&lim);
    ok(smsh_check_limits(s, &lim), "smsh_check_limits");
    smsh_limits_set_max_memory(&lim, kMaxMemory);
    ok(smsh_check_limits(s, &lim), "smsh_check_limits");
    // the ghost scheme
    if (smsh_is_ghost(s)) {
        smsh_ghost_info gi;
        if (ok(smsh_ghost(s, &gi), "smsh_ghost")) {
            if (gi.vertices < 3 || gi.vertices > V || gi.detail_keyframes == 0) violation("ghost info");
            for (uint32_t d = 0; d < gi.detail_keyframes; ++d) {
                int64_t f = smsh_ghost_detail_frame(s, d);
                if (f < 0 || f >= int64_t(F)) violation("detail frame out of range");
            }
            if (smsh_ghost_detail_frame(s, gi.detail_keyframes) != -1) violation("detail frame past the end");
        }
    }
    // faces
    if (uint64_t(T) * 3 <= kMaxOutput) {
        std::vector<int32_t> faces(size_t(T) * 3);
        if (ok(smsh_read_faces(s, faces.data(), T), "smsh_read_faces"))
            for (int32_t v : faces)
                if (v < 0 || uint32_t(v) >= V) violation("face index out of range");
    }
    // the rigid motion
    if (uint64_t(F) * 12 <= kMaxOutput) {
        std::vector<double> R(size_t(F) * 9), t(size_t(F) * 3);
        if (ok(smsh_motion(s, R.data(), t.data(), F), "smsh_motion")) {
            finite(R.data(), R.size(), "motion R");
            finite(t.data(), t.size(), "motion t");
        }
        ok(smsh_motion(s, nullptr, nullptr, F), "smsh_motion");
    }
    // the key-frames (of the inner stream for a ghost stream)
    {
        const uint64_t K = smsh_keyframe_count(s);
        uint64_t Vi = V;
        smsh_ghost_info gi;
        if (smsh_is_ghost(s) && smsh_ghost(s, &gi) == SMSH_OK) Vi = gi.vertices;
        const uint64_t n = K * Vi * 3;
        if (n <= kMaxOutput) {
            std::vector<double> keys(size_t(n) + 1);
            if (ok(smsh_keyframes(s, n ? keys.data() : nullptr, size_t(n)), "smsh_keyframes"))
                finite(keys.data(), size_t(n), "key-frames");
        }
    }
    // vertex positions: one cluster an input (a frame chosen by the bytes, then its
    // neighbour and the same frame as float, which the handle's cluster state serves), and
    // only a small decode (kMaxDecode: one input must stay within milliseconds)
    if (smsh_decode_frames && cost.vertices_x_bases <= kMaxDecode && uint64_t(V) * 3 <= kMaxOutput) {
        const size_t N = size_t(V) * 3;
        const uint32_t f = uint32_t(pick % F);
        const uint32_t count = (f + 1 < F && smsh_frame_cluster(s, f + 1) == smsh_frame_cluster(s, f)) ? 2 : 1;
        std::vector<double> x(N * count);
        if (ok(smsh_decode_frames(s, f, count, x.data(), x.size()), "smsh_decode_frames")) {
            finite(x.data(), x.size(), "decoded positions");
            if (smsh_decode_frames_f32) {
                std::vector<float> y(N);
                if (!ok(smsh_decode_frames_f32(s, f, 1, y.data(), y.size()), "smsh_decode_frames_f32"))
                    violation("the float decode of a frame that decoded failed");
                // (a position beyond the float range rounds to an infinity: not checked)
                for (size_t i = 0; i < N; ++i)
                    if (std::fabs(x[i]) < 3e38 && std::fabs(double(y[i]) - x[i]) > 1e-6 * (1 + std::fabs(x[i])))
                        violation("float and double decodes differ");
            }
        }
    }
}

// ------------------------------------------------------------- the custom mutator

uint32_t crc32(const uint8_t *p, size_t n, uint32_t crc = 0) {
    static uint32_t table[256];
    static bool init = false;
    if (!init) {
        for (uint32_t i = 0; i < 256; ++i) {
            uint32_t c = i;
            for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
            table[i] = c;
        }
        init = true;
    }
    crc = ~crc;
    for (size_t i = 0; i < n; ++i) crc = table[(crc ^ p[i]) & 0xFF] ^ (crc >> 8);
    return ~crc;
}

uint64_t le(const uint8_t *p, int n) {
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | p[i];
    return v;
}
void put(uint8_t *p, uint64_t v, int n) {
    for (int i = 0; i < n; ++i) p[i] = uint8_t(v >> (8 * i));
}

struct Section {
    uint16_t tag, flags;
    std::vector<uint8_t> payload;
};

constexpr uint8_t kMagic[6] = {'S', 'M', 'S', 'H', '\r', '\n'};

// The sections of a container that parses (magic, and sections within the bytes), else false.
bool parse(const uint8_t *d, size_t n, uint8_t head[8], std::vector<Section> &out) {
    if (n < 26 || std::memcmp(d, kMagic, 6) != 0) return false;
    std::memcpy(head, d, 8);
    uint64_t count = le(d + 10, 4);
    size_t pos = 26;
    for (uint64_t i = 0; i < count; ++i) {
        if (n - pos < 12) return false;
        uint64_t len = le(d + pos + 4, 4);
        if (len > n - pos - 12) return false;
        out.push_back({uint16_t(le(d + pos, 2)), uint16_t(le(d + pos + 2, 2)),
                       std::vector<uint8_t>(d + pos + 12, d + pos + 12 + len)});
        pos += 12 + len;
    }
    return pos == n;
}

std::vector<uint8_t> build(const uint8_t head[8], const std::vector<Section> &secs) {
    std::vector<uint8_t> o(26);
    std::memcpy(o.data(), head, 8);
    put(&o[8], 0, 2);
    put(&o[10], secs.size(), 4);
    for (const Section &s : secs) {
        uint8_t h[12];
        put(h, s.tag, 2);
        put(h + 2, s.flags, 2);
        put(h + 4, s.payload.size(), 4);
        uint32_t c = crc32(h, 8);
        c = crc32(s.payload.data(), s.payload.size(), c);
        put(h + 8, c, 4);
        o.insert(o.end(), h, h + 12);
        o.insert(o.end(), s.payload.begin(), s.payload.end());
    }
    put(&o[14], o.size(), 8);
    put(&o[22], crc32(o.data(), 22), 4);
    return o;
}

std::vector<uint8_t> varint(uint64_t v) {
    std::vector<uint8_t> o;
    do {
        uint8_t b = v & 0x7F;
        v >>= 7;
        o.push_back(uint8_t(b | (v ? 0x80 : 0)));
    } while (v);
    return o;
}

// Where a GHOST payload's inner stream starts (its magic, preceded by a varint length
// that reaches the payload's end) and where that varint starts; false if none.
bool inner_at(const std::vector<uint8_t> &p, size_t &magic, size_t &len_at) {
    for (size_t i = 1; i + 26 <= p.size(); ++i) {
        if (std::memcmp(&p[i], kMagic, 6) != 0) continue;
        const std::vector<uint8_t> want = varint(p.size() - i);
        if (want.size() <= i && std::memcmp(&p[i - want.size()], want.data(), want.size()) == 0) {
            magic = i;
            len_at = i - want.size();
            return true;
        }
    }
    return false;
}

// Mutate one section's payload of a parsed container and seal it again; false if the
// bytes are no container.
bool mutate_sealed(std::vector<uint8_t> &buf, size_t max_size, unsigned seed, int depth) {
    uint8_t head[8];
    std::vector<Section> secs;
    if (!parse(buf.data(), buf.size(), head, secs) || secs.empty()) return false;
    Section &s = secs[seed % secs.size()];
    size_t magic = 0, len_at = 0;
    if (s.tag == 9 && depth == 0 && (seed >> 8) % 2 && inner_at(s.payload, magic, len_at)) {
        std::vector<uint8_t> inner(s.payload.begin() + long(magic), s.payload.end());
        if (!mutate_sealed(inner, max_size, seed >> 9, 1)) return false;
        std::vector<uint8_t> p(s.payload.begin(), s.payload.begin() + long(len_at));
        std::vector<uint8_t> v = varint(inner.size());
        p.insert(p.end(), v.begin(), v.end());
        p.insert(p.end(), inner.begin(), inner.end());
        s.payload.swap(p);
    } else {
        const size_t fixed = buf.size() - s.payload.size();
        if (fixed >= max_size) return false;
        const size_t room = max_size - fixed;
        std::vector<uint8_t> p(s.payload);
        p.resize(std::max(room, p.size()) + 1);
        size_t n = LLVMFuzzerMutate(p.data(), s.payload.size(), room);
        p.resize(n);
        s.payload.swap(p);
    }
    std::vector<uint8_t> out = build(head, secs);
    if (out.size() > max_size) return false;
    buf.swap(out);
    return true;
}

// Rewrite the CRC-32s of whatever sections parse (the lengths left as they are).
void reseal_crcs(uint8_t *d, size_t n) {
    if (n < 26 || std::memcmp(d, kMagic, 6) != 0) return;
    put(d + 22, crc32(d, 22), 4);
    uint64_t count = le(d + 10, 4);
    size_t pos = 26;
    for (uint64_t i = 0; i < count && n - pos >= 12; ++i) {
        uint64_t len = le(d + pos + 4, 4);
        if (len > n - pos - 12) return;
        uint32_t c = crc32(d + pos, 8);
        c = crc32(d + pos + 12, len, c);
        put(d + pos + 8, c, 4);
        pos += 12 + len;
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    smsh_limits lim;
    smsh_limits_default(&lim);
    lim.max_vertices = kMaxVertices;
    smsh_limits_set_max_memory(&lim, kMaxMemory);
    smsh_stream *s = nullptr;
    smsh_status st = smsh_open(data, size, &lim, &s);
    if (!ok(st, "smsh_open")) {
        if (s) violation("smsh_open failed but returned a handle");
        return 0;
    }
    if (!s) violation("smsh_open returned OK without a handle");
    read_all(s, size ? uint64_t(data[size / 2]) * 257 + data[size - 1] : 0);
    smsh_close(s);
    return 0;
}

extern "C" size_t LLVMFuzzerCustomMutator(uint8_t *data, size_t size, size_t max_size,
                                          unsigned int seed) {
    const unsigned mode = seed % 10;
    if (mode < 7) {  // one payload mutated, the container sealed again
        std::vector<uint8_t> buf(data, data + size);
        if (mutate_sealed(buf, max_size, seed / 10, 0)) {
            std::memcpy(data, buf.data(), buf.size());
            return buf.size();
        }
    }
    size = LLVMFuzzerMutate(data, size, max_size);  // raw bytes
    if (mode < 9) reseal_crcs(data, size);          // mostly with the CRCs right
    return size;
}
