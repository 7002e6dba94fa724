// Internal declarations of libsmsh: errors, the bounds-checked reader, the parsed
// stream. Not installed; the public API is include/smsh.h.
#pragma once

#include <cstddef>
#include <cstdint>
#include <exception>
#include <string>
#include <utility>
#include <vector>

#include "smsh.h"

namespace smsh {

// A stream defect or a limit, carried to the C API boundary (which catches it).
struct Error : std::exception {
    smsh_status status;
    std::string message;
    Error(smsh_status s, std::string m) : status(s), message(std::move(m)) {}
    const char *what() const noexcept override { return message.c_str(); }
};

// The Python decoder's message layout: "what (section S, offset N)". offset < 0: none.
std::string located(const std::string &message, const std::string &section, int64_t offset);
[[noreturn]] void fail(smsh_status status, const std::string &message,
                       const std::string &section = "", int64_t offset = -1);

uint32_t crc32(const uint8_t *data, size_t size, uint32_t crc = 0);

struct Bytes {
    const uint8_t *data = nullptr;
    size_t size = 0;
};

// Reads little-endian fields, checking every read against the bytes left
// (bitstream/primitives.py's ByteReader): TruncatedStreamError names the field, the
// section and the absolute offset.
class Reader {
  public:
    Reader(Bytes b, std::string section, uint64_t base = 0)
        : p_(b.data), n_(b.size), section_(std::move(section)), base_(base) {}

    size_t pos() const { return pos_; }
    size_t remaining() const { return n_ - pos_; }
    uint64_t offset() const { return base_ + pos_; }
    uint64_t base() const { return base_; }
    const std::string &section() const { return section_; }
    const uint8_t *here() const { return p_ + pos_; }

    [[noreturn]] void truncated(const std::string &field, uint64_t need) const;
    [[noreturn]] void corrupt(const std::string &message, size_t at) const;
    [[noreturn]] void corrupt(const std::string &message) const { corrupt(message, pos_); }

    Bytes raw(uint64_t n, const std::string &field);
    uint8_t u8(const std::string &field);
    uint16_t u16(const std::string &field);
    uint32_t u32(const std::string &field);
    uint64_t u64(const std::string &field);
    double f64(const std::string &field, bool finite = true);
    float f32(const std::string &field, bool finite = true);
    uint64_t varint(const std::string &field, uint64_t max_value = UINT64_MAX);
    int64_t svarint(const std::string &field);
    Bytes blob(const std::string &field, uint64_t max_len = UINT64_MAX);
    Bytes peek(size_t n) const { return {p_ + pos_, n < remaining() ? n : remaining()}; }
    void expect_end(const std::string &what);

  private:
    const uint8_t *p_;
    size_t n_;
    size_t pos_ = 0;
    std::string section_;
    uint64_t base_;
};

// ------------------------------------------------------------------ container

enum Tag : uint16_t {
    TAG_PARAMS = 1, TAG_CONNECTIVITY = 2, TAG_PERMUTATION = 3, TAG_KEYFRAMES = 4,
    TAG_MOTION = 5, TAG_CLUSTERS = 6, TAG_COEFFICIENTS = 7, TAG_BAND_STEPS = 8,
    TAG_GHOST = 9, TAG_INDEX = 10, TAG_METADATA = 11, TAG_ISOLATED = 12, TAG_TOOLS = 13,
    TAG_EXTENSION = 0xFFFF
};
// The name of a known tag, "" for an unknown one.
const char *tag_name(uint16_t tag);

struct Section {
    uint16_t tag;
    Bytes payload;
    uint64_t offset;  // of the payload in the stream
};

struct Container {
    int major = 0, minor = 0;
    uint64_t length = 0;
    std::vector<Section> sections;  // known tags only, in stream order
};

// docs/format.md "Decoding order and checks" (bitstream/container.py).
Container read_container(Bytes data);

// ------------------------------------------------------------------ entropy

constexpr uint64_t MAX_COUNT = uint64_t(1) << 27;

// Receives each decoded value: band index, index in the band, value. Values are handed
// out as they are decoded; the defects found only at the end (rANS state, escape bits,
// escaped values out of range) are raised after the last one, so a caller records
// its own checks and raises them after read_bands returns.
class BandSink {
  public:
    virtual ~BandSink() = default;
    virtual void value(size_t band, uint64_t index, int64_t v) = 0;
};

// docs/format.md "Entropy-coded integers" (coding/entropy.py read_bands).
void read_bands(Reader &r, const std::vector<uint64_t> &counts, BandSink &sink);
// Collects the values (for tests and small bands).
std::vector<std::vector<int64_t>> read_bands(Reader &r, const std::vector<uint64_t> &counts);

// Frequencies (sum 2^24) of count codes; exposed for the tests.
std::vector<uint32_t> frequencies_from_codes(const std::vector<uint8_t> &codes);

// ------------------------------------------------------------------ the stream

constexpr uint64_t MAX_FRAMES = uint64_t(1) << 24;
constexpr uint64_t MAX_VERTICES = uint64_t(1) << 26;
constexpr uint64_t MAX_FACES = uint64_t(1) << 27;
constexpr uint64_t MAX_CLUSTERS = 4096;
constexpr uint64_t MAX_BANDS = 256;
constexpr uint64_t MAX_OUTPUT_VALUES = uint64_t(1) << 32;

struct Params {
    uint64_t frames = 0, vertices = 0, faces = 0;
    double fps = 0;
    int keyframe = 0, decoder = 0, mass = 0;
    double origin[3] = {0, 0, 0};
};

struct BlockHeader {
    int state = 0;  // 1 read, 0 none, -1 unreadable
    int layout = -1;
    uint64_t rank = 0;
    double step = 0;
};

struct Cluster {
    uint32_t frames = 0;
    int64_t key_frame = -1;
    uint64_t k_requested = 0, k = 0;
    std::vector<uint64_t> widths;
    std::vector<double> steps;
    std::vector<uint8_t> transfer;  // one per coded frame (FRAME_CHOICE), else empty
    int tool = SMSH_TOOL_PREDICTIVE;
    BlockHeader block;
};

struct Cost {
    uint64_t vertices = 0, faces = 0, clusters = 0, frames = 0, max_bases = 0,
             vertices_x_bases = 0, frames_x_vertices = 0, memory_bytes = 0, workers = 1,
             memory_per_worker = 0;
};

// A single-resolution stream, checked as codec/stream.py's ParsedStream does.
struct Single {
    Container container;
    Params params;
    std::vector<uint16_t> labels;  // cluster of each frame
    std::vector<Cluster> clusters;
    bool has_name = false;
    std::string name;
    bool has_times = false;
    std::vector<double> times;
    std::vector<std::pair<std::string, uint64_t>> sizes;  // bytes per section name
    uint64_t isolated = 0;                                // isolated vertices
};

struct Ghost {
    Container container;
    Params params;  // the full mesh's
    int flags = 0;
    uint64_t g = 0;
    std::vector<uint64_t> details;
    std::vector<uint32_t> kept;    // ghost vertex i is full vertex kept[i]
    std::vector<uint16_t> dlabels; // detail key-frame of each frame
    Bytes keyframes, inner;
    uint64_t keyframes_at = 0, inner_at = 0;
    std::vector<std::pair<std::string, uint64_t>> sizes;
};

Params read_params(Bytes payload, uint64_t offset);
// `c` is read_container(data), read once by the caller.
Single parse_single(Bytes data, Container c);
Ghost parse_ghost(Bytes data, Container c);
bool has_ghost_section(const Container &c);

// Decoder limits (codec/limits.py): the cost of decoding every frame (streaming: one
// frame at a time), one worker; check_* raise SMSH_ERR_DECODE_LIMIT.
Cost decode_cost(const Single &s, bool streaming);
void check_limits(const Single &s, const smsh_limits &lim, bool streaming);
uint64_t ghost_memory(uint64_t vertices, uint64_t frames, uint64_t transfers);
void check_ghost_limits(uint64_t vertices, uint64_t frames, const smsh_limits &lim,
                        uint64_t transfers);

}  // namespace smsh
