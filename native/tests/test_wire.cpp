// smsh_keyframes / smsh_keyframe_count (n-wire) on the frozen fixtures; bit-for-bit
// conformance with the Python decoder is tests/test_native_keyframes.py.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "builder.hpp"

using namespace smsh_test;

TEST(Wire, KeyframesOfTheFixtures) {
    for (const char *name : {"v1_0_bend.smsh", "v1_1_auto.smsh", "v1_1_spectral.smsh",
                             "v1_1_vertex_anyorder.smsh"}) {
        Buf b = read_file(std::string(SMSH_FIXTURES) + "/" + name);
        smsh_stream *s = nullptr;
        ASSERT_EQ(smsh_open(b.data(), b.size(), nullptr, &s), SMSH_OK) << name;
        uint32_t J = 0;
        for (uint32_t c = 0; c < smsh_clusters(s); ++c) {
            smsh_cluster_info i;
            ASSERT_EQ(smsh_cluster(s, c, &i), SMSH_OK);
            J += i.tool != SMSH_TOOL_VERTEX_PCA;
        }
        EXPECT_EQ(smsh_keyframe_count(s), J) << name;
        const size_t n = size_t(J) * smsh_vertices(s) * 3;
        std::vector<double> K(n + 1, std::nan(""));
        EXPECT_EQ(smsh_keyframes(s, K.data(), n + 1), SMSH_ERR_INVALID_ARGUMENT);
        ASSERT_EQ(smsh_keyframes(s, n ? K.data() : nullptr, n), SMSH_OK) << smsh_last_error_message();
        for (size_t i = 0; i < n; ++i) ASSERT_TRUE(std::isfinite(K[i])) << name << " " << i;
        EXPECT_TRUE(std::isnan(K[n]));
        smsh_close(s);
    }
    EXPECT_EQ(smsh_keyframe_count(nullptr), 0u);
    EXPECT_EQ(smsh_keyframes(nullptr, nullptr, 0), SMSH_ERR_INVALID_ARGUMENT);
}
