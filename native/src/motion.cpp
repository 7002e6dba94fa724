// MOTION (docs/format.md "MOTION (tag 5)"): smallest-three quaternions and quantised
// translations, delta-coded over the frames. The arithmetic is written out in the
// spec's order, one IEEE 754 operation at a time (compiled with -ffp-contract=off), so
// the rotations are bit-identical to the Python decoder's.
#include <cmath>

#include "keys.hpp"

namespace smsh {

namespace {
constexpr int64_t kMaxTransInt = (int64_t(1) << 52) - 1;
constexpr uint64_t kMinFrameBytes = 6;

__int128 mag128(__int128 v) { return v < 0 ? -v : v; }

// The rotation of a smallest-three quaternion: component k is dropped, c[0..2] are the
// other three in increasing component order.
void rotation(int k, const int64_t ints[3], double scale, double *R) {
    double c[3];
    for (int i = 0; i < 3; ++i) c[i] = double(ints[i]) / scale;
    double rest = (c[0] * c[0] + c[1] * c[1]) + c[2] * c[2];
    double one_minus = 1.0 - rest;
    double largest = std::sqrt(one_minus > 0.0 ? one_minus : 0.0);
    double q[4];
    for (int i = 0, j = 0; i < 4; ++i) q[i] = (i == k) ? largest : c[j++];
    double n2 = ((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3];
    double s = 1.0 / std::sqrt(n2);  // n2 > 0: either largest = 1 or some c != 0
    double w = q[0] * s, x = q[1] * s, y = q[2] * s, z = q[3] * s;
    R[0] = 1.0 - 2.0 * (y * y + z * z);
    R[1] = 2.0 * (x * y - w * z);
    R[2] = 2.0 * (x * z + w * y);
    R[3] = 2.0 * (x * y + w * z);
    R[4] = 1.0 - 2.0 * (x * x + z * z);
    R[5] = 2.0 * (y * z - w * x);
    R[6] = 2.0 * (x * z - w * y);
    R[7] = 2.0 * (y * z + w * x);
    R[8] = 1.0 - 2.0 * (x * x + y * y);
}
}  // namespace

Motion decode_motion(Bytes payload, uint64_t frames, uint64_t offset) {
    Reader r(payload, "MOTION", offset);
    unsigned rot_bits = r.u8("rot_bits");
    if (rot_bits < 4 || rot_bits > 24)
        r.corrupt("rot_bits " + std::to_string(rot_bits) + " outside [4, 24]", 0);
    double step = r.f64("trans_step");
    if (!(step > 0)) r.corrupt("trans_step is not positive", 1);
    const int64_t qmax = (int64_t(1) << (rot_bits - 1)) - 1;
    const double scale = double(qmax) * std::sqrt(2.0);
    if (frames > r.remaining() / kMinFrameBytes)
        r.truncated("motion of " + std::to_string(frames) + " frames", frames * kMinFrameBytes);

    Motion m;
    m.R.resize(size_t(frames) * 9);
    m.t.resize(size_t(frames) * 3);
    std::vector<int8_t> idx(static_cast<size_t>(frames));
    std::vector<int64_t> rot(size_t(frames) * 3), tr(size_t(frames) * 3);
    int prev_idx = -1;
    int64_t prev_rot[3] = {0, 0, 0}, prev_t[3] = {0, 0, 0};
    for (uint64_t f = 0; f < frames; ++f) {
        std::string field = "frame " + std::to_string(f);
        size_t start = r.pos();
        uint64_t head = r.varint(field + " rotation");
        int k = int(head & 3);
        uint64_t z = head >> 2;
        __int128 d[3];
        d[0] = (z & 1) ? -__int128((z + 1) >> 1) : __int128(z >> 1);
        d[1] = r.svarint(field + " rotation");
        d[2] = r.svarint(field + " rotation");
        int64_t cur[3] = {0, 0, 0};
        bool bad = false;
        for (int i = 0; i < 3; ++i) {
            __int128 v = (k == prev_idx) ? prev_rot[i] + d[i] : d[i];
            if (mag128(v) > qmax) bad = true;
            else cur[i] = int64_t(v);
        }
        if (bad) r.corrupt(field + ": rotation integer out of range", start);
        int64_t cur_t[3] = {0, 0, 0};
        for (int i = 0; i < 3; ++i) {
            __int128 v = __int128(prev_t[i]) + r.svarint(field + " translation");
            if (mag128(v) > kMaxTransInt) bad = true;
            else cur_t[i] = int64_t(v);
        }
        if (bad) r.corrupt(field + ": translation integer out of range", start);
        idx[size_t(f)] = int8_t(k);
        for (int i = 0; i < 3; ++i) {
            rot[size_t(3 * f) + i] = prev_rot[i] = cur[i];
            tr[size_t(3 * f) + i] = prev_t[i] = cur_t[i];
        }
        prev_idx = k;
    }
    r.expect_end("motion");
    for (size_t i = 0; i < m.t.size(); ++i) {
        m.t[i] = double(tr[i]) * step;
        if (!std::isfinite(m.t[i])) r.corrupt("trans_step makes a translation overflow", 1);
    }
    for (size_t f = 0; f < idx.size(); ++f) rotation(idx[f], &rot[3 * f], scale, &m.R[9 * f]);
    return m;
}

}  // namespace smsh
