// docs/format.md "Coefficient tracks", "Trajectory blocks", "COEFFICIENTS (tag 7)".
// Integer arithmetic wraps modulo 2^64 exactly as the format's int64 (the bounds below
// keep valid streams far from it; damaged ones must decode to the same refusal).
#include "coefficients.hpp"

#include <cmath>
#include <cstring>
#include <limits>
#include <string>

namespace smsh {

namespace {

constexpr int64_t kMaxAbsQ = int64_t(1) << 40;
constexpr int64_t kMaxAbsY = int64_t(1) << 42;
constexpr int64_t kMaxAbsResidual = int64_t(1) << 46;
constexpr int64_t kMaxAbsInt = int64_t(1) << 44;
constexpr double kMaxScale = 1e300;
constexpr int kCtxSpan = 4;
constexpr int kCtxClasses = 5;
const std::string kSection = "COEFFICIENTS";

inline int64_t add(int64_t a, int64_t b) { return int64_t(uint64_t(a) + uint64_t(b)); }
inline int64_t sub(int64_t a, int64_t b) { return int64_t(uint64_t(a) - uint64_t(b)); }
inline int64_t mul(int64_t a, int64_t b) { return int64_t(uint64_t(a) * uint64_t(b)); }
// |v| in int64 (|−2^63| wraps to −2^63, as the format's int64 absolute value).
inline int64_t iabs(int64_t v) { return v < 0 ? sub(0, v) : v; }
// |v| > bound, with that absolute value: −2^63 is never above a bound.
inline bool above(int64_t v, int64_t bound) { return iabs(v) > bound; }
// Floor shift by 6 (arithmetic shift of a two's-complement int64).
inline int64_t shr6(int64_t v) { return v >= 0 ? v >> 6 : ~((~v) >> 6); }
inline int64_t lpc(int64_t y1, int64_t y2, int64_t a1, int64_t a2) {
    return shr6(add(add(mul(a1, y1), mul(a2, y2)), 32));
}
inline int64_t floor_div(int64_t a, int64_t b) {  // b >= 1
    int64_t q = a / b;
    if ((a % b != 0) && (a < 0)) --q;
    return q;
}

enum Pred { NONE = 0, KEY = 1, PREVIOUS = 2, LINEAR = 3, LPC_BAND = 4, LPC_TRACK = 5, REFERENCE = 6 };

}  // namespace

// ------------------------------------------------------------------ coefficient tracks

std::vector<double> decode_coefficient_tracks(Bytes payload, uint64_t offset, const double *c_key,
                                              uint64_t n, const std::vector<uint64_t> &widths,
                                              const std::vector<double> &steps) {
    Reader r(payload, kSection, offset);
    const size_t nb = widths.size();
    if (nb == 0 || steps.size() != nb) fail(SMSH_ERR_INTERNAL, "coefficient tracks without bands");
    std::vector<uint64_t> lo(nb + 1, 0);
    for (size_t b = 0; b < nb; ++b) lo[b + 1] = lo[b] + widths[b];
    const uint64_t K = lo[nb];
    // Qk = rint(C_key / s(k)); a key-frame that cannot be quantised is the stream's fault
    std::vector<int64_t> qk(K * 3);
    for (size_t b = 0; b < nb; ++b)
        for (uint64_t k = lo[b]; k < lo[b + 1]; ++k)
            for (int c = 0; c < 3; ++c) {
                double v = c_key[k * 3 + c];
                if (!std::isfinite(v))
                    r.corrupt("key-frame coefficients cannot be quantised: coefficients contain NaN or Inf", 0);
                double x = std::nearbyint(v / steps[b]);
                if (!(std::fabs(x) <= double(kMaxAbsQ)))
                    r.corrupt("key-frame coefficients cannot be quantised: a quantisation step is too small "
                              "for these coefficients", 0);
                qk[k * 3 + c] = int64_t(x);
            }
    size_t at = r.pos();
    if (r.varint("band count") != nb)
        r.corrupt("band count differs from the expected " + std::to_string(nb), at);
    std::vector<int> preds(nb);
    std::vector<int64_t> a1b(nb, 0), a2b(nb, 0);
    bool reference = false;
    std::vector<uint64_t> counts;
    for (size_t b = 0; b < nb; ++b) {
        at = r.pos();
        uint8_t pid = r.u8("band " + std::to_string(b) + " predictor");
        if (pid > REFERENCE)
            r.corrupt("band " + std::to_string(b) + ": unknown predictor " + std::to_string(pid), at);
        preds[b] = pid;
        if (pid == LPC_BAND) {
            Bytes a = r.raw(2, "band " + std::to_string(b) + " LPC coefficients");
            a1b[b] = int8_t(a.data[0]);
            a2b[b] = int8_t(a.data[1]);
        }
        reference |= pid == REFERENCE;
    }
    for (size_t b = 0; b < nb; ++b) counts.push_back(n * widths[b] * 3);
    std::vector<size_t> track_at(nb, 0);  // index in the bands of a0 of an LPC_TRACK band
    for (size_t b = 0; b < nb; ++b)
        if (preds[b] == LPC_TRACK) {
            track_at[b] = counts.size();
            for (int i = 0; i < 3; ++i) counts.push_back(widths[b] * 3);
        }
    if (reference) counts.push_back(n);
    at = r.pos();
    std::vector<std::vector<int64_t>> arrays = read_bands(r, counts);
    r.expect_end("coefficient payload");
    std::vector<int64_t> offsets;
    if (reference) {
        offsets = arrays.back();
        for (uint64_t t = 0; t < n; ++t) {
            int64_t d = add(offsets[t], 1);
            if (d < 1 || d > int64_t(t + 1)) r.corrupt("reference offset outside 1 .. t+1", at);
            offsets[t] = d;
        }
    }
    std::vector<int64_t> Q(n * K * 3);
    for (size_t b = 0; b < nb; ++b) {
        const uint64_t w = widths[b], m = w * 3;  // tracks of the band
        const std::vector<int64_t> &R = arrays[b];
        for (int64_t v : R)
            if (above(v, kMaxAbsResidual)) r.corrupt("coefficient residual out of range");
        const int64_t *q0 = qk.data() + lo[b] * 3;
        // Y of the band, (n, m); the track (k, c) is column (k - lo) * 3 + c
        std::vector<int64_t> Y(n * m);
        const int p = preds[b];
        if (p == NONE) {
            for (uint64_t t = 0; t < n; ++t)
                for (uint64_t i = 0; i < m; ++i) Y[t * m + i] = sub(R[t * m + i], q0[i]);
        } else if (p == KEY) {
            Y = R;
        } else if (p == REFERENCE) {
            for (uint64_t t = 0; t < n; ++t) {
                int64_t src = int64_t(t) - offsets[t];
                for (uint64_t i = 0; i < m; ++i)
                    Y[t * m + i] = add(R[t * m + i], src >= 0 ? Y[uint64_t(src) * m + i] : 0);
                for (uint64_t i = 0; i < m; ++i)
                    if (above(Y[t * m + i], kMaxAbsY)) r.corrupt("decoded coefficient track diverges");
            }
        } else {
            std::vector<int64_t> a0(m, 0), a1(m, a1b[b]), a2(m, a2b[b]);
            if (p == LPC_TRACK) {
                a0 = arrays[track_at[b]];
                a1 = arrays[track_at[b] + 1];
                a2 = arrays[track_at[b] + 2];
                for (uint64_t i = 0; i < m; ++i)
                    if (above(a0[i], kMaxAbsResidual) || a1[i] < -128 || a1[i] > 127 || a2[i] < -128 ||
                        a2[i] > 127)
                        r.corrupt("LPC parameters out of range");
            }
            std::vector<int64_t> y1(m, 0), y2(m, 0);
            for (uint64_t t = 0; t < n; ++t) {
                int64_t *y = Y.data() + t * m;
                const int64_t *res = R.data() + t * m;
                for (uint64_t i = 0; i < m; ++i) {
                    if (p == PREVIOUS)
                        y[i] = add(res[i], y1[i]);
                    else if (p == LINEAR)
                        y[i] = sub(add(res[i], mul(2, y1[i])), y2[i]);
                    else
                        y[i] = add(add(res[i], a0[i]), lpc(y1[i], y2[i], a1[i], a2[i]));
                }
                for (uint64_t i = 0; i < m; ++i)
                    if (above(y[i], kMaxAbsY)) r.corrupt("decoded coefficient track diverges");
                for (uint64_t i = 0; i < m; ++i) {
                    y2[i] = y1[i];
                    y1[i] = y[i];
                }
            }
        }
        for (uint64_t t = 0; t < n; ++t)
            for (uint64_t i = 0; i < m; ++i) Q[(t * K + lo[b]) * 3 + i] = add(Y[t * m + i], q0[i]);
    }
    std::vector<double> C(n * K * 3);
    for (size_t b = 0; b < nb; ++b)
        for (uint64_t t = 0; t < n; ++t)
            for (uint64_t i = lo[b] * 3; i < lo[b + 1] * 3; ++i) {
                double v = double(Q[t * K * 3 + i]) * steps[b];
                if (!std::isfinite(v)) r.corrupt("a quantisation step makes the coefficients overflow", 0);
                C[t * K * 3 + i] = v;
            }
    return C;
}

// ------------------------------------------------------------------ trajectory blocks

namespace {

// Component groups [0,1), [1,2), [2,4), [4,8), ... cut at r.
std::vector<uint64_t> component_groups(uint64_t r) {
    std::vector<uint64_t> b = {0};
    uint64_t step = 1;
    while (b.back() < r) {
        b.push_back(std::min(r, b.back() + step));
        if (b.size() > 2) step *= 2;
    }
    return b;
}

// The traversal's rebuild of q (n, d) from residuals in vertex order (n, d), vertex by
// vertex in coding order (every term is on vertices coded before).
std::vector<int64_t> mesh_rebuild(const MeshTraversal &tr, const std::vector<int64_t> &res, uint64_t d) {
    const uint64_t n = tr.size();
    std::vector<int64_t> qx((n + 1) * d, 0), S(d);
    for (uint32_t v : tr.order) {
        const uint64_t t0 = tr.indptr[v], t1 = tr.indptr[v + 1];
        const int64_t k = int64_t(t1 - t0);
        std::fill(S.begin(), S.end(), 0);
        for (uint64_t t = t0; t < t1; ++t) {
            const uint32_t *abc = tr.terms.data() + 3 * t;
            for (uint64_t e = 0; e < d; ++e)
                S[e] = add(S[e], sub(add(qx[abc[0] * d + e], qx[abc[1] * d + e]), qx[abc[2] * d + e]));
        }
        for (uint64_t e = 0; e < d; ++e)
            qx[v * d + e] = add(res[v * d + e], k > 0 ? floor_div(add(S[e], k / 2), k) : 0);
    }
    qx.resize(n * d);
    return qx;
}

int context_class(int64_t a) {  // min(4, bit length of a); 0 for a <= 0
    if (a <= 0) return 0;
    int bl = 0;
    while (a && bl < kCtxClasses - 1) {
        ++bl;
        a >>= 1;
    }
    return bl;
}

}  // namespace

std::vector<double> decode_trajectory_block(Bytes payload, uint64_t offset, const TrajectoryShape &shape,
                                            const std::vector<double> &weight_steps) {
    const uint64_t U = shape.units, n = shape.frames;
    std::vector<uint64_t> rowb = shape.mesh ? std::vector<uint64_t>{0, U} : shape.bands;
    if (U < 1 || n < 1 || rowb.size() < 2 || rowb.front() != 0 || rowb.back() != U ||
        weight_steps.size() != rowb.size() - 1 || (shape.mesh && (!shape.traversal || shape.traversal->size() != U)))
        fail(SMSH_ERR_INTERNAL, "a trajectory block of an invalid shape");
    Reader r(payload, kSection, offset);
    size_t at = r.pos();
    uint8_t lid = r.u8("trajectory layout");
    if (lid > 1) r.corrupt("unknown trajectory layout " + std::to_string(lid), at);
    const bool traj = lid == 0;
    const uint64_t rows = traj ? U : 3 * U, cols = traj ? 3 * n : n;
    const uint64_t rk = r.varint("trajectory rank", std::min(rows, cols));
    at = r.pos();
    double q = r.f64("trajectory step", false);
    if (!(q > 0) || q > kMaxScale)
        r.corrupt("trajectory step " + std::to_string(q) + " is not a positive number", at);
    at = r.pos();
    if (rk * 4 > r.remaining()) r.truncated("trajectory scales", rk * 4);
    std::vector<double> scale(rk);
    bool bad = false;
    for (uint64_t j = 0; j < rk; ++j) {
        scale[j] = double(r.f32("trajectory scales", false));
        bad |= !(std::isfinite(scale[j]) && scale[j] >= 0);
    }
    if (bad) r.corrupt("trajectory scales must be finite and non-negative", at);
    at = r.pos();
    Bytes praw = r.raw(rk, "temporal predictors");
    std::vector<int> preds(rk);
    uint8_t pmax = 0;
    for (uint64_t j = 0; j < rk; ++j) pmax = std::max(pmax, praw.data[j]), preds[j] = praw.data[j];
    if (pmax > 2) r.corrupt("unknown temporal predictor " + std::to_string(pmax), at);
    at = r.pos();
    uint8_t mid = r.u8("weight model");
    if (mid > 1 || (mid == 1 && !shape.mesh))
        r.corrupt("weight model " + std::to_string(mid) + " not valid here", at);
    const bool context = mid == 1;
    const uint64_t ch = traj ? 3 : 1, wch = traj ? 1 : 3;
    const std::vector<uint64_t> groups = component_groups(rk);
    const size_t ng = groups.size() - 1;
    std::vector<uint64_t> counts;
    if (shape.mean) counts.push_back(3 * n);
    for (size_t g = 0; g < ng; ++g) counts.push_back((groups[g + 1] - groups[g]) * ch * n);
    const size_t wfirst = counts.size();
    if (context) {
        at = r.pos();
        std::vector<uint64_t> cc;
        for (size_t i = 0; i < ng * kCtxClasses; ++i) cc.push_back(r.varint("context band size", U * wch * rk));
        for (size_t g = 0; g < ng; ++g) {
            uint64_t sum = 0;
            for (int k = 0; k < kCtxClasses; ++k) sum += cc[g * kCtxClasses + k];
            if (sum != U * wch * (groups[g + 1] - groups[g])) r.corrupt("context band sizes do not add up", at);
        }
        counts.insert(counts.end(), cc.begin(), cc.end());
    } else {
        for (size_t g = 0; g < ng; ++g)
            for (size_t b = 0; b + 1 < rowb.size(); ++b)
                counts.push_back((rowb[b + 1] - rowb[b]) * wch * (groups[g + 1] - groups[g]));
    }
    at = r.pos();
    std::vector<std::vector<int64_t>> arrays = read_bands(r, counts);
    r.expect_end("trajectory block");
    for (const auto &a : arrays)
        for (int64_t v : a)
            if (above(v, kMaxAbsInt)) r.corrupt("trajectory value out of range", at);
    // the mean: delta-coded along t per channel
    size_t next = 0;
    std::vector<double> base(3 * n, 0.0);
    if (shape.mean) {
        const double qm = q / std::sqrt(double(U));
        const std::vector<int64_t> &m = arrays[next++];
        for (uint64_t c = 0; c < 3; ++c) {
            int64_t x = 0;
            for (uint64_t t = 0; t < n; ++t) {
                x = add(x, m[c * n + t]);
                base[c * n + t] = double(x) * qm;
            }
        }
    }
    // the temporal basis IE (cols, r): column index channel * n + t
    std::vector<int64_t> IE(cols * rk, 0);
    for (size_t g = 0; g < ng; ++g) {
        const std::vector<int64_t> &band = arrays[next++];
        for (uint64_t j = groups[g]; j < groups[g + 1]; ++j)
            for (uint64_t c = 0; c < ch; ++c) {
                const int64_t *res = band.data() + ((j - groups[g]) * ch + c) * n;
                int64_t x1 = 0, s1 = 0;
                for (uint64_t t = 0; t < n; ++t) {
                    int64_t x;
                    if (preds[j] == 0) {
                        x = res[t];
                    } else {
                        s1 = add(s1, res[t]);  // first cumulative sum
                        x = preds[j] == 1 ? s1 : (x1 = add(x1, s1));
                    }
                    IE[(c * n + t) * rk + j] = x;
                }
            }
    }
    // the weights W3 (U, wch, r): rows in coding order (MESH) or unit order (BANDS)
    std::vector<int64_t> W3(U * wch * rk, 0);
    if (context) {
        for (size_t g = 0; g < ng; ++g) {
            const size_t src0 = wfirst + g * kCtxClasses;
            size_t ptr[kCtxClasses] = {0, 0, 0, 0, 0};
            for (uint64_t j = groups[g]; j < groups[g + 1]; ++j) {
                const uint64_t jlo = j >= uint64_t(kCtxSpan) ? j - kCtxSpan : 0;
                // the class of every (unit, channel) from the components before, then the
                // values class by class in (unit, channel) order
                std::vector<uint8_t> cls(U * wch);
                uint64_t need[kCtxClasses] = {0, 0, 0, 0, 0};
                for (uint64_t e = 0; e < U * wch; ++e) {
                    int64_t a = 0;
                    for (uint64_t i = jlo; i < j; ++i) a = add(a, iabs(W3[e * rk + i]));
                    cls[e] = uint8_t(context_class(a));
                    ++need[cls[e]];
                }
                for (int k = 0; k < kCtxClasses; ++k)
                    if (ptr[k] + need[k] > arrays[src0 + k].size()) r.corrupt("context band runs out", at);
                for (uint64_t e = 0; e < U * wch; ++e) W3[e * rk + j] = arrays[src0 + cls[e]][ptr[cls[e]]++];
            }
            for (int k = 0; k < kCtxClasses; ++k)
                if (ptr[k] != arrays[src0 + k].size()) r.corrupt("context band has values left", at);
        }
    } else {
        size_t k = wfirst;
        for (size_t g = 0; g < ng; ++g) {
            const uint64_t gw = groups[g + 1] - groups[g];
            for (size_t b = 0; b + 1 < rowb.size(); ++b, ++k) {
                const std::vector<int64_t> &src = arrays[k];
                for (uint64_t u = rowb[b]; u < rowb[b + 1]; ++u)
                    for (uint64_t c = 0; c < wch; ++c)
                        for (uint64_t i = 0; i < gw; ++i)
                            W3[(u * wch + c) * rk + groups[g] + i] = src[((u - rowb[b]) * wch + c) * gw + i];
            }
        }
    }
    // IA (rows, r), row = unit * wch + channel
    std::vector<int64_t> IA;
    if (shape.mesh) {
        const MeshTraversal &tr = *shape.traversal;
        const uint64_t d = wch * rk;
        std::vector<int64_t> res(U * d);
        for (uint64_t i = 0; i < U; ++i)
            std::memcpy(res.data() + uint64_t(tr.order[i]) * d, W3.data() + i * d, d * sizeof(int64_t));
        IA = mesh_rebuild(tr, res, d);
    } else {
        IA = std::move(W3);
    }
    for (int64_t v : IA)
        if (above(v, kMaxAbsInt)) r.corrupt("decoded trajectory weights out of range", at);
    // E_hat = IE * (q / s_j) (0 where s_j = 0); A = IA * w(row); Z = A E_hatᵀ + mean
    std::vector<double> Eh(cols * rk, 0.0), A(rows * rk);
    for (uint64_t j = 0; j < rk; ++j)
        if (scale[j] > 0) {
            const double f = q / scale[j];
            for (uint64_t i = 0; i < cols; ++i) Eh[i * rk + j] = double(IE[i * rk + j]) * f;
        }
    {
        size_t b = 0;
        for (uint64_t u = 0; u < U; ++u) {
            while (u >= rowb[b + 1]) ++b;
            for (uint64_t c = 0; c < wch; ++c)
                for (uint64_t j = 0; j < rk; ++j)
                    A[(u * wch + c) * rk + j] = double(IA[(u * wch + c) * rk + j]) * weight_steps[b];
        }
    }
    std::vector<double> Z(U * 3 * n);
    for (uint64_t row = 0; row < rows; ++row)
        for (uint64_t col = 0; col < cols; ++col) {
            double s = 0;
            const double *a = A.data() + row * rk, *e = Eh.data() + col * rk;
            for (uint64_t j = 0; j < rk; ++j) s += a[j] * e[j];
            // M[u, c n + t] (TRAJECTORY) and M[3u + c, t] (SHAPE) are both Z[u, c, t] at
            // row * cols + col
            const uint64_t at_z = row * cols + col;
            Z[at_z] = s + base[at_z % (3 * n)];
        }
    for (double v : Z)
        if (!std::isfinite(v)) r.corrupt("the trajectory block decodes to non-finite values", 0);
    return Z;
}

// ------------------------------------------------------------------ one cluster

ClusterCoefficients decode_cluster_coefficients(const Cluster &c, uint64_t j, Bytes payload,
                                                uint64_t offset, const double *c_key,
                                                const MeshTraversal *traversal) {
    ClusterCoefficients out;
    out.tool = c.tool;
    const uint64_t coded = c.frames - (c.key_frame >= 0 ? 1 : 0);
    if (c.tool == SMSH_TOOL_VERTEX_PCA) {
        TrajectoryShape shape;
        shape.units = c.k;
        shape.frames = std::max<uint64_t>(1, coded);
        shape.mesh = true;
        shape.traversal = traversal;
        shape.mean = true;
        std::vector<double> Z = decode_trajectory_block(payload, offset, shape, c.steps);
        const uint64_t U = shape.units, n = shape.frames;
        out.rows = n;
        out.cols = U;
        out.values.resize(n * U * 3);
        for (uint64_t u = 0; u < U; ++u)
            for (uint64_t d = 0; d < 3; ++d)
                for (uint64_t t = 0; t < n; ++t) out.values[(t * U + u) * 3 + d] = Z[(u * 3 + d) * n + t];
        return out;
    }
    out.rows = coded;
    out.cols = c.k;
    if (c.tool == SMSH_TOOL_SPECTRAL_PCA) {
        if (!coded) {
            if (payload.size)
                fail(SMSH_ERR_CORRUPT, "cluster " + std::to_string(j) + ": coefficients for no coded frame",
                     kSection, int64_t(offset));
            return out;
        }
        TrajectoryShape shape;
        shape.units = c.k;
        shape.frames = coded;
        shape.bands.push_back(0);
        for (uint64_t w : c.widths) shape.bands.push_back(shape.bands.back() + w);
        std::vector<double> Z = decode_trajectory_block(payload, offset, shape, c.steps);
        const uint64_t K = c.k, n = coded;
        out.values.resize(n * K * 3);
        for (uint64_t k = 0; k < K; ++k)
            for (uint64_t d = 0; d < 3; ++d)
                for (uint64_t t = 0; t < n; ++t)
                    out.values[(t * K + k) * 3 + d] = c_key[k * 3 + d] + Z[(k * 3 + d) * n + t];
        return out;
    }
    out.values = decode_coefficient_tracks(payload, offset, c_key, coded, c.widths, c.steps);
    return out;
}

}  // namespace smsh
