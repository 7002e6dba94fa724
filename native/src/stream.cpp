// The payload sections that describe a stream (docs/format.md "Payload sections":
// PARAMS, CLUSTERS, TOOLS, ISOLATED, METADATA, GHOST) and the checks of a codec stream,
// in the order of the Python decoder (codec/stream.py ParsedStream, codec/ghost).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "internal.hpp"

namespace smsh {

namespace {
constexpr uint64_t kVertexFramesPerByte = uint64_t(1) << 16;
constexpr uint64_t kElementsPerByte = uint64_t(1) << 10;
constexpr uint64_t kMotionFixed = 9, kMotionPerFrame = 6;
constexpr uint64_t kClusterEntryMin = 13;
constexpr uint64_t kMaxNameBytes = 4096;
constexpr uint64_t kMaxDetails = 256;
constexpr uint64_t kIsoMaxDelta = uint64_t(1) << 36;
constexpr uint64_t kIsoMaxPosition = uint64_t(1) << 40;

uint64_t mag(int64_t v) { return v < 0 ? ~uint64_t(v) + 1 : uint64_t(v); }

void add_size(std::vector<std::pair<std::string, uint64_t>> &sizes, const std::string &name,
              uint64_t bytes) {
    for (auto &e : sizes)
        if (e.first == name) {
            e.second += bytes;
            return;
        }
    sizes.emplace_back(name, bytes);
}

uint64_t size_of(const std::vector<std::pair<std::string, uint64_t>> &sizes, const char *name) {
    for (auto &e : sizes)
        if (e.first == name) return e.second;
    return 0;
}

// Python's bytes.decode("utf-8"), strict: no overlong form, no surrogate, <= U+10FFFF.
bool valid_utf8(const uint8_t *s, size_t n) {
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        if (c < 0x80) { ++i; continue; }
        size_t len;
        uint32_t lo = 0x80, hi = 0xBF;
        if (c >= 0xC2 && c <= 0xDF) len = 2;
        else if (c >= 0xE0 && c <= 0xEF) {
            len = 3;
            if (c == 0xE0) lo = 0xA0;
            if (c == 0xED) hi = 0x9F;
        } else if (c >= 0xF0 && c <= 0xF4) {
            len = 4;
            if (c == 0xF0) lo = 0x90;
            if (c == 0xF4) hi = 0x8F;
        } else return false;
        if (i + len > n) return false;
        if (s[i + 1] < lo || s[i + 1] > hi) return false;
        for (size_t k = 2; k < len; ++k)
            if (s[i + k] < 0x80 || s[i + k] > 0xBF) return false;
        i += len;
    }
    return true;
}

std::vector<std::vector<Section>> by_tag(const Container &c) {
    std::vector<std::vector<Section>> out(14);
    for (const Section &s : c.sections)
        if (s.tag < 14) out[s.tag].push_back(s);
    return out;
}

// --------------------------------------------------------------------- CLUSTERS

class LabelSink : public BandSink {
  public:
    LabelSink(std::vector<uint16_t> &labels, uint64_t J) : labels_(labels), J_(J) {}
    void value(size_t, uint64_t, int64_t v) override {
        if (v < 0 || uint64_t(v) >= J_) {
            bad = true;
            v = 0;
        }
        labels_.push_back(uint16_t(v));
    }
    bool bad = false;

  private:
    std::vector<uint16_t> &labels_;
    uint64_t J_;
};

void read_clusters(Single &s, Bytes payload, uint64_t offset) {
    const Params &p = s.params;
    Reader r(payload, "CLUSTERS", offset);
    uint64_t J = r.varint("cluster count", std::min(MAX_CLUSTERS, p.frames));
    if (J < 1) r.corrupt("no cluster", 0);
    size_t at = r.pos();
    LabelSink sink(s.labels, J);
    read_bands(r, {p.frames}, sink);
    if (sink.bad) r.corrupt("frame labels outside 0.." + std::to_string(J - 1), at);
    if (J * kClusterEntryMin > r.remaining())
        r.truncated("entries of " + std::to_string(J) + " clusters", J * kClusterEntryMin);
    std::vector<uint32_t> counts(J, 0);
    for (uint16_t l : s.labels) ++counts[l];
    bool frame_choice = p.decoder & 4;
    for (uint64_t j = 0; j < J; ++j) {
        std::string cj = "cluster " + std::to_string(j);
        Cluster c;
        c.frames = counts[j];
        at = r.pos();
        c.key_frame = int64_t(r.varint(cj + " key frame", p.frames)) - 1;
        if (c.key_frame >= 0 && s.labels[size_t(c.key_frame)] != j)
            r.corrupt(cj + ": key frame " + std::to_string(c.key_frame) + " is not one of its frames", at);
        at = r.pos();
        c.k_requested = r.varint(cj + " requested basis size", p.vertices);
        c.k = r.varint(cj + " basis size", p.vertices);
        if (c.k_requested < 1 || c.k < 1) r.corrupt(cj + ": empty basis", at);
        uint64_t nb = r.varint(cj + " band count", MAX_BANDS);
        if (nb < 1) r.corrupt(cj + ": no band");
        if (nb * 9 > r.remaining()) r.truncated(cj + ": " + std::to_string(nb) + " bands", nb * 9);
        at = r.pos();
        uint64_t sum = 0, low = UINT64_MAX;
        for (uint64_t b = 0; b < nb; ++b) {
            c.widths.push_back(r.varint(cj + " band width", c.k));
            sum += c.widths.back();  // each <= k <= 2^26: no overflow
            low = std::min(low, c.widths.back());
        }
        if (low < 1 || sum != c.k) r.corrupt(cj + ": band widths do not cover the " + std::to_string(c.k) + " bases", at);
        at = r.pos();
        bool bad = false;
        for (uint64_t b = 0; b < nb; ++b) {
            c.steps.push_back(r.f64(cj + " steps", false));
            bad |= !(std::isfinite(c.steps.back()) && c.steps.back() > 0);
        }
        if (bad) r.corrupt(cj + ": steps must be positive and finite", at);
        if (frame_choice) {
            uint64_t n_coded = c.frames - (c.key_frame >= 0 ? 1 : 0);
            at = r.pos();
            Bytes raw = r.raw((n_coded + 7) / 8, cj + " transfer mask");
            for (uint64_t i = 0; i < raw.size * 8; ++i) {
                uint8_t bit = (raw.data[i >> 3] >> (7 - (i & 7))) & 1;
                if (i < n_coded) c.transfer.push_back(bit);
                else if (bit) r.corrupt(cj + ": transfer mask padding bits set", at);
            }
        }
        s.clusters.push_back(std::move(c));
    }
    r.expect_end("CLUSTERS");
}

void read_tools(Single &s, Bytes payload, uint64_t offset, uint64_t clusters_offset) {
    Reader r(payload, "TOOLS", offset);
    size_t at = r.pos();
    uint64_t J = r.varint("cluster count", MAX_CLUSTERS);
    if (J != s.clusters.size())
        r.corrupt(std::to_string(J) + " tools for " + std::to_string(s.clusters.size()) + " clusters", at);
    at = r.pos();
    Bytes raw = r.raw(J, "cluster tools");
    for (uint64_t j = 0; j < J; ++j)
        if (raw.data[j] > 2)
            r.corrupt("cluster " + std::to_string(j) + ": unknown tool " + std::to_string(raw.data[j]), at + j);
    r.expect_end("TOOLS");
    for (uint64_t j = 0; j < J; ++j) {
        Cluster &c = s.clusters[j];
        c.tool = raw.data[j];
        if (c.tool != SMSH_TOOL_VERTEX_PCA) continue;
        if (c.key_frame >= 0 || c.k != s.params.vertices || c.steps.size() != 1)
            fail(SMSH_ERR_CORRUPT,
                 "cluster " + std::to_string(j) + ": a vertex-domain cluster needs no key frame, k = " +
                     std::to_string(s.params.vertices) + " and one band",
                 "CLUSTERS", int64_t(clusters_offset));
        if (std::any_of(c.transfer.begin(), c.transfer.end(), [](uint8_t b) { return b; }))
            fail(SMSH_ERR_CORRUPT, "cluster " + std::to_string(j) + ": a vertex-domain cluster has no transfer",
                 "CLUSTERS", int64_t(clusters_offset));
    }
}

// --------------------------------------------------------------------- ISOLATED

class IsolatedSink : public BandSink {
  public:
    IsolatedSink(uint64_t V, uint64_t F, uint64_t count) : V_(V), F_(F), tracks_(3 * count) {}
    void value(size_t band, uint64_t k, int64_t v) override {
        if (band == 0) {
            if (k == 0 ? v < 0 : v <= 0) bad_index = true;
            else if (uint64_t(v) >= V_) bad_index = true;
            else sum_ += uint64_t(v);
            return;
        }
        uint64_t m = mag(v);
        if (m > kIsoMaxDelta) {
            bad_delta = true;
            return;
        }
        if (F_ == 1) {  // the positions are the deltas
            max_q = std::max(max_q, m);
            return;
        }
        if (q_.empty()) q_.assign(size_t(tracks_), 0);
        int64_t &q = q_[size_t(k % tracks_)];
        q += v;  // |q| <= 2^24 * 2^36
        max_q = std::max(max_q, mag(q));
    }
    bool indices_bad() const { return bad_index || sum_ >= V_; }
    bool bad_index = false, bad_delta = false;
    uint64_t max_q = 0;

  private:
    uint64_t V_, F_, tracks_, sum_ = 0;
    std::vector<int64_t> q_;
};

uint64_t read_isolated(Bytes payload, uint64_t F, uint64_t V, uint64_t offset) {
    Reader r(payload, "ISOLATED", offset);
    uint64_t count = r.varint("isolated vertex count", V);
    if (F * count * 3 + count > MAX_COUNT)
        r.corrupt(std::to_string(count) + " isolated vertices over " + std::to_string(F) +
                      " frames exceed the decoder's limit of " + std::to_string(MAX_COUNT) + " values",
                  0);
    size_t at = r.pos();
    double step = r.f64("step");
    if (!(step > 0)) r.corrupt("step is not positive", at);
    at = r.pos();
    IsolatedSink sink(V, F, count);
    read_bands(r, {count, F * count * 3}, sink);
    r.expect_end("ISOLATED");
    if (count && sink.indices_bad()) r.corrupt("isolated vertex indices are not increasing within 0..V-1", at);
    if (sink.bad_delta) r.corrupt("isolated position delta above " + std::to_string(kIsoMaxDelta), at);
    if (sink.max_q > kIsoMaxPosition)
        r.corrupt("isolated position above " + std::to_string(kIsoMaxPosition) + " steps", at);
    if (!std::isfinite(double(sink.max_q) * step))
        r.corrupt("step makes an isolated position overflow", at - 8);
    return count;
}

// --------------------------------------------------------------------- METADATA

void read_metadata(Single &s, Bytes payload, uint64_t offset) {
    Reader r(payload, "METADATA", offset);
    size_t at = r.pos();
    Bytes name = r.blob("name", kMaxNameBytes);
    if (!valid_utf8(name.data, name.size)) r.corrupt("clip name is not UTF-8", at);
    s.has_name = name.size > 0;
    s.name.assign(reinterpret_cast<const char *>(name.data), name.size);
    at = r.pos();
    uint8_t has = r.u8("has times");
    if (has == 1) {
        uint64_t F = s.params.frames;
        if (F * 8 > r.remaining()) r.truncated("times", F * 8);
        bool bad = false;
        for (uint64_t f = 0; f < F; ++f) {
            s.times.push_back(r.f64("times", false));
            bad |= !std::isfinite(s.times.back());
        }
        if (bad) r.corrupt("frame times are not finite", at + 1);
        s.has_times = true;
    } else if (has != 0) {
        r.corrupt("has-times flag " + std::to_string(has) + " is neither 0 nor 1", at);
    }
    r.expect_end("METADATA");
}

// Trajectory block header (coding/trajectory.py block_header), for the account only.
BlockHeader block_header(Bytes payload) {
    BlockHeader h;
    try {
        Reader r(payload, "trajectory block");
        uint8_t layout = r.u8("trajectory layout");
        h.layout = layout <= 1 ? layout : -1;
        h.rank = r.varint("trajectory rank");
        h.step = r.f64("trajectory step");
        h.state = 1;
    } catch (const Error &) {
        h = BlockHeader();
        h.state = -1;
    }
    return h;
}
}  // namespace

Params read_params(Bytes payload, uint64_t offset) {
    Reader r(payload, "PARAMS", offset);
    Params p;
    p.frames = r.varint("frame count", MAX_FRAMES);
    p.vertices = r.varint("vertex count", MAX_VERTICES);
    p.faces = r.varint("face count", MAX_FACES);
    if (p.frames < 1 || p.vertices < 3 || p.faces < 1)
        r.corrupt("empty animation (" + std::to_string(p.frames) + " frames, " + std::to_string(p.vertices) +
                      " vertices, " + std::to_string(p.faces) + " faces)",
                  0);
    if (p.frames * p.vertices * 3 > MAX_OUTPUT_VALUES)
        r.corrupt(std::to_string(p.frames) + " frames of " + std::to_string(p.vertices) +
                      " vertices exceed the decoder's output limit",
                  0);
    size_t at = r.pos();
    p.fps = r.f64("fps");
    if (p.fps < 0) r.corrupt("negative fps", at);
    at = r.pos();
    p.keyframe = r.u8("key-frame method");
    if (p.keyframe > 1) r.corrupt("unknown key-frame method " + std::to_string(p.keyframe), at);
    at = r.pos();
    p.decoder = r.u8("decoder flags");
    if (p.decoder & ~7) r.corrupt("decoder flags set reserved bits", at);
    at = r.pos();
    p.mass = r.u8("mass kind");
    if (p.mass > 1) r.corrupt("unknown mass kind " + std::to_string(p.mass), at);
    at = r.pos();
    double big = 0;
    for (double &x : p.origin) {
        x = r.f64("origin");
        big = std::max(big, std::fabs(x));
    }
    if (big > 1e300) r.corrupt("origin beyond 1e300", at);
    r.expect_end("PARAMS");
    return p;
}

bool has_ghost_section(const Container &c) {
    return std::any_of(c.sections.begin(), c.sections.end(),
                       [](const Section &s) { return s.tag == TAG_GHOST; });
}

Single parse_single(Bytes data, Container c) {
    Single s;
    s.container = std::move(c);
    auto tags = by_tag(s.container);
    for (uint16_t t : {TAG_PARAMS, TAG_CONNECTIVITY, TAG_KEYFRAMES, TAG_MOTION, TAG_CLUSTERS})
        if (tags[t].size() != 1)
            fail(SMSH_ERR_CORRUPT,
                 std::string("a codec stream has exactly one ") + tag_name(t) + " section, this one has " +
                     std::to_string(tags[t].size()),
                 tag_name(t));
    for (const Section &sec : s.container.sections) add_size(s.sizes, tag_name(sec.tag), sec.payload.size);
    const Section &ps = tags[TAG_PARAMS][0];
    s.params = read_params(ps.payload, ps.offset);
    const Params &p = s.params;
    // counts the bytes cannot justify, before anything is allocated
    uint64_t motion = size_of(s.sizes, "MOTION");
    uint64_t need = kMotionFixed + kMotionPerFrame * p.frames;
    if (motion < need)
        fail(SMSH_ERR_TRUNCATED,
             std::to_string(p.frames) + " frames need at least " + std::to_string(need) +
                 " bytes of motion, the section has " + std::to_string(motion),
             "MOTION", int64_t(tags[TAG_MOTION][0].offset));
    if (p.frames * p.vertices > kVertexFramesPerByte * data.size)
        fail(SMSH_ERR_CORRUPT,
             std::to_string(p.frames) + " frames of " + std::to_string(p.vertices) + " vertices from " +
                 std::to_string(data.size) + " bytes exceed the expansion limit of 65536 vertex-frames per byte",
             "PARAMS");
    uint64_t mesh = size_of(s.sizes, "CONNECTIVITY") + size_of(s.sizes, "KEYFRAMES") + size_of(s.sizes, "ISOLATED");
    if (p.vertices + p.faces > kElementsPerByte * mesh)
        fail(SMSH_ERR_CORRUPT,
             std::to_string(p.vertices) + " vertices and " + std::to_string(p.faces) + " faces from " +
                 std::to_string(mesh) +
                 " bytes of connectivity and geometry exceed the expansion limit of 1024 per byte",
             "PARAMS");
    const Section &cs = tags[TAG_CLUSTERS][0];
    read_clusters(s, cs.payload, cs.offset);
    if (tags[TAG_TOOLS].size() > 1)
        fail(SMSH_ERR_CORRUPT, std::to_string(tags[TAG_TOOLS].size()) + " TOOLS sections (at most one)", "TOOLS");
    if (tags[TAG_TOOLS].size() == 1)
        read_tools(s, tags[TAG_TOOLS][0].payload, tags[TAG_TOOLS][0].offset, cs.offset);
    if (tags[TAG_COEFFICIENTS].size() != s.clusters.size())
        fail(SMSH_ERR_CORRUPT,
             std::to_string(s.clusters.size()) + " clusters but " + std::to_string(tags[TAG_COEFFICIENTS].size()) +
                 " COEFFICIENTS sections",
             "COEFFICIENTS");
    if (tags[TAG_ISOLATED].size() > 1)
        fail(SMSH_ERR_CORRUPT, std::to_string(tags[TAG_ISOLATED].size()) + " ISOLATED sections (at most one)",
             "ISOLATED");
    if (tags[TAG_ISOLATED].size() == 1)
        s.isolated = read_isolated(tags[TAG_ISOLATED][0].payload, p.frames, p.vertices, tags[TAG_ISOLATED][0].offset);
    if (!tags[TAG_METADATA].empty()) read_metadata(s, tags[TAG_METADATA][0].payload, tags[TAG_METADATA][0].offset);
    for (size_t j = 0; j < s.clusters.size(); ++j)
        if (s.clusters[j].tool != SMSH_TOOL_PREDICTIVE && tags[TAG_COEFFICIENTS][j].payload.size)
            s.clusters[j].block = block_header(tags[TAG_COEFFICIENTS][j].payload);
    return s;
}

// --------------------------------------------------------------------- GHOST

namespace {
std::vector<int64_t> decode_ints(Bytes blob, uint64_t count, uint64_t offset) {
    Reader r(blob, "GHOST", offset);
    std::vector<std::vector<int64_t>> out = read_bands(r, {count});
    r.expect_end("entropy-coded data");
    return std::move(out[0]);
}
}  // namespace

Ghost parse_ghost(Bytes data, Container c) {
    Ghost g;
    g.container = std::move(c);
    auto tags = by_tag(g.container);
    for (uint16_t t : {TAG_PARAMS, TAG_CONNECTIVITY, TAG_GHOST})
        if (tags[t].size() != 1)
            fail(SMSH_ERR_CORRUPT,
                 std::string("a ghost stream has exactly one ") + tag_name(t) + " section, this one has " +
                     std::to_string(tags[t].size()),
                 tag_name(t));
    std::vector<std::string> extra;
    for (const Section &s : g.container.sections) {
        uint16_t t = s.tag;
        if (t != TAG_PARAMS && t != TAG_CONNECTIVITY && t != TAG_GHOST && t != TAG_METADATA && t != TAG_INDEX &&
            t != TAG_EXTENSION && std::find(extra.begin(), extra.end(), tag_name(t)) == extra.end())
            extra.push_back(tag_name(t));
    }
    if (!extra.empty()) {
        std::sort(extra.begin(), extra.end());
        std::string list;
        for (auto &e : extra) list += (list.empty() ? "" : ", ") + e;
        fail(SMSH_ERR_CORRUPT, "a ghost stream has no " + list + " section (they belong to its inner stream)",
             extra[0]);
    }
    for (const Section &sec : g.container.sections) add_size(g.sizes, tag_name(sec.tag), sec.payload.size);
    g.params = read_params(tags[TAG_PARAMS][0].payload, tags[TAG_PARAMS][0].offset);
    const Params &p = g.params;
    if (p.frames * p.vertices > kVertexFramesPerByte * data.size)
        fail(SMSH_ERR_CORRUPT,
             std::to_string(p.frames) + " frames of " + std::to_string(p.vertices) + " vertices from " +
                 std::to_string(data.size) + " bytes exceed the expansion limit of 65536 vertex-frames per byte",
             "PARAMS");
    const Section &gs = tags[TAG_GHOST][0];
    Reader r(gs.payload, "GHOST", gs.offset);
    size_t at = r.pos();
    uint8_t layout = r.u8("layout");
    if (layout != 0) r.corrupt("unknown ghost layout " + std::to_string(layout), at);
    at = r.pos();
    g.flags = r.u8("flags");
    if (g.flags & ~1) r.corrupt("ghost flags set reserved bits", at);
    at = r.pos();
    g.g = r.varint("ghost vertex count", p.vertices);
    if (g.g < 3) r.corrupt("a ghost of " + std::to_string(g.g) + " vertices", at);
    Bytes blob = r.blob("ghost vertices");
    uint64_t at_k = r.offset() - blob.size;
    std::vector<int64_t> gaps = decode_ints(blob, g.g, at_k);
    if (*std::min_element(gaps.begin(), gaps.end()) < 0)
        fail(SMSH_ERR_CORRUPT, "negative gap between ghost vertices", "GHOST", int64_t(at_k));
    uint64_t kept = 0;  // kept[i] = kept[i-1] + gap + 1; checked against V as it grows
    bool outside = false;
    for (size_t i = 0; i < gaps.size(); ++i) {
        uint64_t step = uint64_t(gaps[i]) + (i ? 1 : 0);
        if (step >= p.vertices || kept + step >= p.vertices) outside = true;
        if (outside) break;
        kept += step;
        g.kept.push_back(uint32_t(kept));
    }
    if (outside) fail(SMSH_ERR_CORRUPT, "ghost vertex outside the mesh", "GHOST", int64_t(at_k));
    at = r.pos();
    uint64_t D = r.varint("detail key-frame count", std::min(kMaxDetails, p.frames));
    if (D < 1) r.corrupt("no detail key-frame", at);
    at = r.pos();
    for (uint64_t d = 0; d < D; ++d) g.details.push_back(r.varint("detail frame", p.frames - 1));
    {
        std::vector<uint64_t> sorted = g.details;
        std::sort(sorted.begin(), sorted.end());
        if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end())
            r.corrupt("a frame is the detail key-frame of two clusters", at);
    }
    blob = r.blob("detail labels");
    uint64_t at_l = r.offset() - blob.size;
    std::vector<int64_t> labels = decode_ints(blob, p.frames, at_l);
    for (int64_t l : labels)
        if (l < 0 || uint64_t(l) >= D)
            fail(SMSH_ERR_CORRUPT, "detail labels outside 0.." + std::to_string(D - 1), "GHOST", int64_t(at_l));
    for (uint64_t d = 0; d < D; ++d)
        if (uint64_t(labels[size_t(g.details[d])]) != d)
            fail(SMSH_ERR_CORRUPT, "a detail key-frame's frame belongs to another one", "GHOST", int64_t(at_l));
    g.dlabels.assign(labels.begin(), labels.end());
    g.keyframes = r.blob("detail key-frames");
    g.keyframes_at = r.offset() - g.keyframes.size;
    g.inner = r.blob("inner stream");
    g.inner_at = r.offset() - g.inner.size;
    r.expect_end("GHOST");
    uint64_t mesh = tags[TAG_CONNECTIVITY][0].payload.size + g.keyframes.size;
    if (p.vertices + p.faces > kElementsPerByte * mesh)
        fail(SMSH_ERR_CORRUPT,
             std::to_string(p.vertices) + " vertices and " + std::to_string(p.faces) + " faces from " +
                 std::to_string(mesh) + " bytes of connectivity and detail key-frames exceed the expansion limit",
             "GHOST", int64_t(gs.offset));
    return g;
}

// --------------------------------------------------------------------- limits

namespace {
constexpr uint64_t kPerVK = 24, kPerV = 6144, kPerNV = 176, kPerFV = 48;

std::string with_commas(uint64_t n) {
    std::string s = std::to_string(n), out;
    for (size_t i = 0; i < s.size(); ++i) {
        if (i && (s.size() - i) % 3 == 0) out += ',';
        out += s[i];
    }
    return out;
}

std::string human(uint64_t n) {
    const char *units[] = {"GiB", "MiB", "KiB"};
    const int shifts[] = {30, 20, 10};
    for (int i = 0; i < 3; ++i)
        if (n >= (uint64_t(1) << shifts[i])) {
            char buf[32];
            std::snprintf(buf, sizeof buf, "%.3g %s", double(n) / double(uint64_t(1) << shifts[i]), units[i]);
            return buf;
        }
    return std::to_string(n) + " bytes";
}

std::string size_option(uint64_t n) {
    const char *suffix[] = {"G", "M", "K"};
    const int shifts[] = {30, 20, 10};
    for (int i = 0; i < 3; ++i) {
        uint64_t unit = uint64_t(1) << shifts[i];
        if (n >= unit) return std::to_string(n / unit + (n % unit ? 1 : 0)) + suffix[i];
    }
    return std::to_string(n);
}

[[noreturn]] void refuse(const std::string &what, uint64_t cap, const std::string &how) {
    fail(SMSH_ERR_DECODE_LIMIT, "the stream asks for " + what + ", more than the decoder's limit of " +
                                    with_commas(cap) + "; if you trust it, raise the limit (" + how + ")");
}
}  // namespace

Cost decode_cost(const Single &s, bool streaming) {
    const Params &p = s.params;
    uint64_t V = p.vertices, F = p.frames;
    std::vector<uint64_t> counts(s.clusters.size(), 0);
    for (uint16_t l : s.labels) ++counts[l];
    uint64_t out_frames = streaming ? std::min<uint64_t>(F, 1) : F;
    Cost c;
    c.vertices = V;
    c.faces = p.faces;
    c.frames = F;
    for (size_t j = 0; j < s.clusters.size(); ++j) {
        if (!counts[j]) continue;
        const Cluster &cl = s.clusters[j];
        uint64_t n = streaming ? 1 : counts[j];
        uint64_t bytes;
        if (cl.tool != SMSH_TOOL_VERTEX_PCA) {
            bytes = kPerVK * V * cl.k + kPerNV * n * V;
            c.max_bases = std::max<uint64_t>(c.max_bases, cl.k);
        } else {
            uint64_t m = cl.frames;
            bytes = kPerNV * m * V + 8 * V * std::min(V, 3 * m);
        }
        c.memory_per_worker = std::max(c.memory_per_worker, bytes);
        ++c.clusters;
    }
    c.vertices_x_bases = V * c.max_bases;
    c.frames_x_vertices = out_frames * V;
    c.workers = 1;
    c.memory_bytes = kPerV * V + kPerFV * out_frames * V + c.memory_per_worker;
    return c;
}

void check_limits(const Single &s, const smsh_limits &lim, bool streaming) {
    Cost c = decode_cost(s, streaming);
    uint64_t need = std::max({c.memory_bytes, 32 * c.vertices_x_bases, 32 * c.frames_x_vertices});
    std::string raise = "--max-memory " + size_option(need) + ", or max_memory=" + std::to_string(need);
    if (c.vertices > lim.max_vertices)
        refuse(with_commas(c.vertices) + " vertices", lim.max_vertices,
               "--max-vertices " + std::to_string(c.vertices) + ", or max_vertices=" + std::to_string(c.vertices));
    if (c.vertices_x_bases > lim.max_vertices_x_bases)
        refuse("a basis of " + with_commas(c.vertices) + " vertices x " + with_commas(c.max_bases) + " (" +
                   with_commas(c.vertices_x_bases) + " values)",
               lim.max_vertices_x_bases, raise);
    if (c.frames_x_vertices > lim.max_frames_x_vertices)
        refuse(with_commas(c.frames) + " frames x " + with_commas(c.vertices) + " vertices (" +
                   with_commas(c.frames_x_vertices) + " positions)",
               lim.max_frames_x_vertices, raise + "; or decode fewer frames (--frames)");
    if (c.memory_bytes > lim.max_memory)
        fail(SMSH_ERR_DECODE_LIMIT, "decoding this stream would take about " + human(c.memory_bytes) +
                                        " of memory (" + with_commas(c.frames) + " frames x " +
                                        with_commas(c.vertices) + " vertices, bases of up to " +
                                        with_commas(c.max_bases) + "), more than the limit of " +
                                        human(lim.max_memory) + "; if you trust it, raise the limit (" + raise + ")");
}

uint64_t ghost_memory(uint64_t V, uint64_t n, uint64_t transfers) {
    return kPerV * V * std::max<uint64_t>(1, transfers) + (kPerFV + kPerNV) * n * V;
}

void check_ghost_limits(uint64_t V, uint64_t n, const smsh_limits &lim, uint64_t transfers) {
    uint64_t memory = ghost_memory(V, n, transfers);
    uint64_t need = std::max(memory, 32 * n * V);
    std::string raise = "--max-memory " + size_option(need) + ", or max_memory=" + std::to_string(need);
    if (V > lim.max_vertices)
        refuse(with_commas(V) + " vertices", lim.max_vertices,
               "--max-vertices " + std::to_string(V) + ", or max_vertices=" + std::to_string(V));
    if (n * V > lim.max_frames_x_vertices)
        refuse(with_commas(n) + " frames x " + with_commas(V) + " vertices (" + with_commas(n * V) + " positions)",
               lim.max_frames_x_vertices, raise + "; or decode fewer frames (--frames)");
    if (memory > lim.max_memory)
        fail(SMSH_ERR_DECODE_LIMIT, "decoding this stream would take about " + human(memory) + " of memory (" +
                                        with_commas(n) + " frames x " + with_commas(V) +
                                        " vertices), more than the limit of " + human(lim.max_memory) +
                                        "; if you trust it, raise the limit (" + raise + ")");
}

}  // namespace smsh
