// The C API on the frozen fixtures (tests/fixtures, written by the Python encoder) and on
// streams built here.
#include <gtest/gtest.h>

#include "builder.hpp"

using namespace smsh;
using namespace smsh_test;

namespace {
Buf fixture(const char *name) { return read_file(std::string(SMSH_FIXTURES) + "/" + name); }

struct Open {
    smsh_stream *s = nullptr;
    smsh_status st;
    explicit Open(const Buf &b, const smsh_limits *lim = nullptr) { st = smsh_open(b.data(), b.size(), lim, &s); }
    ~Open() { smsh_close(s); }
};
}  // namespace

TEST(Api, OpensAFormat10Fixture) {
    Buf b = fixture("v1_0_bend.smsh");
    Open o(b);
    ASSERT_EQ(o.st, SMSH_OK) << smsh_last_error_message();
    int major, minor;
    smsh_format_version(o.s, &major, &minor);
    EXPECT_EQ(major, 1);
    EXPECT_EQ(minor, 0);
    EXPECT_EQ(smsh_frames(o.s), 10u);
    EXPECT_EQ(smsh_vertices(o.s), 162u);
    EXPECT_EQ(smsh_faces(o.s), 320u);
    EXPECT_EQ(smsh_clusters(o.s), 2u);
    EXPECT_EQ(smsh_fps(o.s), 30.0);
    EXPECT_EQ(smsh_stream_bytes(o.s), b.size());
    EXPECT_FALSE(smsh_is_ghost(o.s));
    size_t len;
    const char *name = smsh_name(o.s, &len);
    ASSERT_NE(name, nullptr);
    EXPECT_EQ(std::string(name, len), "bend");
    EXPECT_FALSE(smsh_has_frame_times(o.s));
    double t[10];
    EXPECT_EQ(smsh_frame_times(o.s, t, 10), SMSH_ERR_INVALID_ARGUMENT);
    smsh_cluster_info c;
    ASSERT_EQ(smsh_cluster(o.s, 0, &c), SMSH_OK);
    EXPECT_EQ(c.tool, uint32_t(SMSH_TOOL_PREDICTIVE));
    EXPECT_EQ(c.frames, 5u);
    EXPECT_EQ(c.key_frame, 9);
    EXPECT_EQ(c.k, 40u);
    EXPECT_EQ(c.block, 0);
    ASSERT_EQ(smsh_cluster(o.s, 1, &c), SMSH_OK);
    EXPECT_EQ(c.key_frame, 7);
    EXPECT_EQ(smsh_cluster(o.s, 2, &c), SMSH_ERR_INVALID_ARGUMENT);
    int in0 = 0;
    for (uint32_t f = 0; f < 10; ++f) in0 += smsh_frame_cluster(o.s, f) == 0;
    EXPECT_EQ(in0, 5);
    EXPECT_EQ(smsh_frame_cluster(o.s, 10), -1);
    smsh_cost cost;
    smsh_decode_cost(o.s, &cost);
    EXPECT_EQ(cost.memory_bytes, 1371168u);  // spectramesh info's figure
    EXPECT_EQ(cost.max_bases, 40u);
    EXPECT_EQ(smsh_check_limits(o.s, nullptr), SMSH_OK);
    // the bit budget: the sections and the container, summing to the stream
    uint64_t sum = 0;
    const char *last = nullptr;
    for (size_t i = 0; i < smsh_budget_count(o.s); ++i) {
        uint64_t bytes;
        ASSERT_EQ(smsh_budget_entry(o.s, i, &last, &bytes), SMSH_OK);
        sum += bytes;
    }
    EXPECT_STREQ(last, "container");
    EXPECT_EQ(sum, b.size());
}

TEST(Api, ToolsOfFormat11Fixtures) {
    Buf b = fixture("v1_1_spectral.smsh");
    Open o(b);
    ASSERT_EQ(o.st, SMSH_OK) << smsh_last_error_message();
    smsh_cluster_info c;
    ASSERT_EQ(smsh_cluster(o.s, 0, &c), SMSH_OK);
    EXPECT_EQ(c.tool, uint32_t(SMSH_TOOL_SPECTRAL_PCA));
    EXPECT_EQ(c.block, 1);
    EXPECT_GE(c.block_layout, 0);
    EXPECT_GT(c.block_step, 0);
    Buf v = fixture("v1_1_vertex_anyorder.smsh");
    Open ov(v);
    ASSERT_EQ(ov.st, SMSH_OK);
    ASSERT_EQ(smsh_cluster(ov.s, 0, &c), SMSH_OK);
    EXPECT_EQ(c.tool, uint32_t(SMSH_TOOL_VERTEX_PCA));
    EXPECT_EQ(c.key_frame, -1);
    EXPECT_EQ(c.k, 162u);
    smsh_cost cost;
    smsh_decode_cost(ov.s, &cost);
    EXPECT_EQ(cost.memory_bytes, 1397088u);
    EXPECT_EQ(cost.max_bases, 0u);
}

TEST(Api, LimitsAtOpen) {
    Buf b = fixture("v1_0_bend.smsh");
    smsh_limits lim;
    smsh_limits_default(&lim);
    EXPECT_EQ(lim.max_vertices, uint64_t(1) << 22);
    EXPECT_EQ(lim.max_memory, uint64_t(4) << 30);
    EXPECT_EQ(lim.max_vertices_x_bases, uint64_t(1) << 27);
    lim.max_vertices = 161;
    {
        Open o(b, &lim);
        EXPECT_EQ(o.st, SMSH_ERR_DECODE_LIMIT);
        EXPECT_EQ(o.s, nullptr);
        EXPECT_EQ(smsh_last_error(), SMSH_ERR_DECODE_LIMIT);
        EXPECT_NE(std::string(smsh_last_error_message()).find("--max-vertices 162"), std::string::npos)
            << smsh_last_error_message();
        EXPECT_EQ(smsh_status_exit_code(o.st), 6);
    }
    smsh_limits_default(&lim);
    lim.max_vertices_x_bases = 162 * 40 - 1;
    EXPECT_EQ(Open(b, &lim).st, SMSH_ERR_DECODE_LIMIT);
    lim.max_vertices_x_bases = 162 * 40;
    EXPECT_EQ(Open(b, &lim).st, SMSH_OK);
    // opening checks one frame at a time; a full decode needs more
    smsh_limits_default(&lim);
    lim.max_frames_x_vertices = 162;
    Open o(b, &lim);
    ASSERT_EQ(o.st, SMSH_OK);
    EXPECT_EQ(smsh_check_limits(o.s, &lim), SMSH_ERR_DECODE_LIMIT);
    smsh_limits_set_max_memory(&lim, 1 << 20);
    EXPECT_EQ(Open(b, &lim).st, SMSH_ERR_DECODE_LIMIT);
    EXPECT_NE(std::string(smsh_last_error_message()).find("--max-memory"), std::string::npos);
    smsh_limits_unlimited(&lim);
    EXPECT_EQ(Open(b, &lim).st, SMSH_OK);
}

TEST(Api, ErrorsAreOneLineWithTheirClass) {
    Buf b = fixture("v1_0_bend.smsh");
    b[b.size() - 1] ^= 1;  // the last section's payload: its CRC fails
    Open o(b);
    EXPECT_EQ(o.st, SMSH_ERR_CHECKSUM);
    EXPECT_STREQ(smsh_status_name(o.st), "ChecksumError");
    EXPECT_EQ(smsh_status_exit_code(o.st), 4);
    std::string m = smsh_last_error_message();
    EXPECT_NE(m.find("METADATA"), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos);
    EXPECT_STREQ(smsh_status_name(SMSH_ERR_TRUNCATED), "TruncatedStreamError");
    EXPECT_STREQ(smsh_status_name(SMSH_ERR_BAD_MAGIC), "BadMagicError");
    EXPECT_STREQ(smsh_status_name(SMSH_ERR_UNSUPPORTED_VERSION), "UnsupportedVersionError");
    EXPECT_STREQ(smsh_status_name(SMSH_ERR_CORRUPT), "CorruptStreamError");
    EXPECT_STREQ(smsh_status_name(SMSH_ERR_TRAILING_BYTES), "TrailingBytesError");
    EXPECT_STREQ(smsh_status_name(SMSH_ERR_DECODE_LIMIT), "DecodeLimitError");
}

TEST(Api, NullArguments) {
    smsh_stream *s = reinterpret_cast<smsh_stream *>(1);
    EXPECT_EQ(smsh_open(nullptr, 5, nullptr, &s), SMSH_ERR_INVALID_ARGUMENT);
    EXPECT_EQ(s, nullptr);
    EXPECT_EQ(smsh_open(nullptr, 0, nullptr, nullptr), SMSH_ERR_INVALID_ARGUMENT);
    EXPECT_EQ(smsh_open(nullptr, 0, nullptr, &s), SMSH_ERR_TRUNCATED);  // empty stream
    smsh_close(nullptr);
    EXPECT_EQ(smsh_frames(nullptr), 0u);
    EXPECT_EQ(smsh_check_limits(nullptr, nullptr), SMSH_ERR_INVALID_ARGUMENT);
}

namespace {
// A minimal stream with the given PARAMS, CLUSTERS, ... payloads (not decodable beyond
// what the API reads today: CONNECTIVITY and KEYFRAMES are filler bytes).
Buf params(uint64_t F, uint64_t V, uint64_t T, double fps = 24.0, uint8_t decoder = 0) {
    Buf p;
    put_varint(p, F);
    put_varint(p, V);
    put_varint(p, T);
    put_f64(p, fps);
    p.push_back(0);
    p.push_back(decoder);
    p.push_back(0);
    for (int i = 0; i < 3; ++i) put_f64(p, 0.0);
    return p;
}

Buf one_cluster(uint64_t F, uint64_t key_plus_one, uint64_t k) {
    Buf c;
    put_varint(c, 1);
    for (int i = 0; i < 4; ++i) c.push_back(0);  // labels: CONSTANT 0, no word, no escape bits
    put_varint(c, key_plus_one);
    put_varint(c, k);
    put_varint(c, k);
    put_varint(c, 1);
    put_varint(c, k);
    put_f64(c, 0.5);
    (void)F;
    return c;
}

Buf metadata(const std::string &name, const std::vector<double> *times) {
    Buf m;
    put_varint(m, name.size());
    m.insert(m.end(), name.begin(), name.end());
    m.push_back(times ? 1 : 0);
    if (times)
        for (double t : *times) put_f64(m, t);
    return m;
}

Buf stream(uint64_t F, Buf meta, std::vector<Sec> extra = {}) {
    std::vector<Sec> s = {{TAG_PARAMS, params(F, 4, 2)}, {TAG_CONNECTIVITY, Buf(8, 0)},
                          {TAG_KEYFRAMES, Buf(8, 0)}, {TAG_MOTION, Buf(9 + 6 * F, 0)},
                          {TAG_CLUSTERS, one_cluster(F, 1, 2)}, {TAG_COEFFICIENTS, {}}};
    for (auto &e : extra) s.push_back(e);
    if (!meta.empty()) s.push_back({TAG_METADATA, meta, 0});
    return container(s);
}
}  // namespace

TEST(Api, MetadataNameAndTimes) {
    std::vector<double> times = {0.0, 0.5, 1.25};
    Buf b = stream(3, metadata("clip \xc3\xa9", &times));
    Open o(b);
    ASSERT_EQ(o.st, SMSH_OK) << smsh_last_error_message();
    size_t len = 0;
    const char *name = smsh_name(o.s, &len);
    ASSERT_NE(name, nullptr);
    EXPECT_EQ(std::string(name, len), "clip \xc3\xa9");
    ASSERT_TRUE(smsh_has_frame_times(o.s));
    double t[3];
    ASSERT_EQ(smsh_frame_times(o.s, t, 3), SMSH_OK);
    EXPECT_EQ(t[2], 1.25);
    EXPECT_EQ(smsh_frame_times(o.s, t, 2), SMSH_ERR_INVALID_ARGUMENT);
    EXPECT_EQ(smsh_fps(o.s), 24.0);
    Buf empty = stream(3, metadata("", nullptr));
    Open e(empty);
    ASSERT_EQ(e.st, SMSH_OK);
    EXPECT_EQ(smsh_name(e.s, &len), nullptr);  // an empty name is no name
}

TEST(Api, MetadataRefusals) {
    std::vector<double> bad = {0.0, 1.0 / 0.0, 1.0};
    EXPECT_EQ(status_of(stream(3, metadata("x", &bad))), SMSH_ERR_CORRUPT);
    EXPECT_EQ(status_of(stream(3, metadata("\xed\xa0\x80", nullptr))), SMSH_ERR_CORRUPT);  // a surrogate
    EXPECT_EQ(status_of(stream(3, metadata("\xc0\xaf", nullptr))), SMSH_ERR_CORRUPT);      // overlong
    EXPECT_EQ(status_of(stream(3, metadata(std::string(4097, 'a'), nullptr))), SMSH_ERR_CORRUPT);
    EXPECT_EQ(status_of(stream(3, metadata(std::string(4096, 'a'), nullptr))), SMSH_OK);
    Buf flag = metadata("x", nullptr);
    flag.back() = 2;
    EXPECT_EQ(status_of(stream(3, flag)), SMSH_ERR_CORRUPT);
    Buf more = metadata("x", nullptr);
    more.push_back(0);
    EXPECT_EQ(status_of(stream(3, more)), SMSH_ERR_TRAILING_BYTES);
    std::vector<double> two = {0.0, 1.0};
    EXPECT_EQ(status_of(stream(3, metadata("x", &two))), SMSH_ERR_TRUNCATED);
}

TEST(Api, StreamStructureRefusals) {
    Buf ok = stream(3, {});
    EXPECT_EQ(status_of(ok), SMSH_OK) << smsh_last_error_message();
    // a second CLUSTERS section
    EXPECT_EQ(status_of(stream(3, {}, {{TAG_CLUSTERS, one_cluster(3, 1, 2)}})), SMSH_ERR_CORRUPT);
    // two COEFFICIENTS for one cluster
    EXPECT_EQ(status_of(stream(3, {}, {{TAG_COEFFICIENTS, {}}})), SMSH_ERR_CORRUPT);
    // TOOLS: the cluster count must match; a vertex-domain cluster needs k = V, no key
    Buf tools = {1, 1};
    EXPECT_EQ(status_of(stream(3, {}, {{TAG_TOOLS, tools}})), SMSH_OK);
    Buf vertex = {1, 2};
    EXPECT_EQ(status_of(stream(3, {}, {{TAG_TOOLS, vertex}})), SMSH_ERR_CORRUPT);
    Buf unknown = {1, 3};
    EXPECT_EQ(status_of(stream(3, {}, {{TAG_TOOLS, unknown}})), SMSH_ERR_CORRUPT);
    Buf count = {2, 0, 0};
    EXPECT_EQ(status_of(stream(3, {}, {{TAG_TOOLS, count}})), SMSH_ERR_CORRUPT);
}

TEST(Api, ParamsRefusals) {
    auto with_params = [](Buf p) {
        return container({{TAG_PARAMS, p}, {TAG_CONNECTIVITY, Buf(8, 0)}, {TAG_KEYFRAMES, Buf(8, 0)},
                          {TAG_MOTION, Buf(27, 0)}, {TAG_CLUSTERS, one_cluster(3, 1, 2)},
                          {TAG_COEFFICIENTS, {}}});
    };
    EXPECT_EQ(status_of(with_params(params(3, 4, 2))), SMSH_OK);
    EXPECT_EQ(status_of(with_params(params(3, 2, 2))), SMSH_ERR_CORRUPT);       // V < 3
    EXPECT_EQ(status_of(with_params(params(3, 4, 2, -1.0))), SMSH_ERR_CORRUPT); // fps < 0
    EXPECT_EQ(status_of(with_params(params(3, 4, 2, 24.0, 8))), SMSH_ERR_CORRUPT);  // reserved flag
    EXPECT_EQ(status_of(with_params(params((uint64_t(1) << 24) + 1, 4, 2))), SMSH_ERR_CORRUPT);
    // MOTION too short for the frames: truncated, before anything else
    EXPECT_EQ(status_of(with_params(params(4, 4, 2))), SMSH_ERR_TRUNCATED);
    Buf p = params(3, 4, 2);
    p.push_back(0);
    EXPECT_EQ(status_of(with_params(p)), SMSH_ERR_TRAILING_BYTES);
    // the expansion limit: vertices + faces <= 1024 x the mesh bytes (16 here)
    EXPECT_EQ(status_of(with_params(params(1, 16384, 1))), SMSH_ERR_CORRUPT);
}
