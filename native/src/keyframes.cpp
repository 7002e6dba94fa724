// KEYFRAMES (docs/format.md "KEYFRAMES (tag 4)"): key-frames on one quantisation grid,
// predicted along a traversal that the decoder computes from the faces (method 1 greedy
// multi-parallelogram, method 0 breadth-first), three entropy-coded residual bands each.
// Integer arithmetic wraps modulo 2^64 (as numpy's int64 does) until the grid check.
#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <queue>
#include <tuple>

#include "keys.hpp"

namespace smsh {

namespace {
constexpr unsigned kMethodTag = 0x80, kMethodGreedy = 1;
constexpr unsigned kMinBits = 4, kMaxBits = 24;
constexpr uint64_t kMaxKeyframes = uint64_t(1) << 16;
constexpr uint64_t kMinKeyframeBytes = 9;
constexpr double kMaxAbsPosition = 1e300;

void check_faces(const std::vector<uint32_t> &faces, uint64_t n) {
    if (faces.size() % 3) fail(SMSH_ERR_INTERNAL, "faces: not a multiple of 3 indices");
    for (uint32_t v : faces)
        if (v >= n) fail(SMSH_ERR_INTERNAL, "faces: a vertex index outside 0..n-1");
}

// Sorted CSR of (owner, value) pairs: ptr (n + 1) and values grouped by owner.
struct Csr {
    std::vector<uint64_t> ptr;
    std::vector<uint32_t> val;
};

Csr make_csr(std::vector<std::pair<uint32_t, uint32_t>> &pairs, uint64_t n) {
    std::sort(pairs.begin(), pairs.end());
    Csr c;
    c.ptr.assign(size_t(n) + 1, 0);
    c.val.reserve(pairs.size());
    for (auto &p : pairs) {
        ++c.ptr[p.first + 1];
        c.val.push_back(p.second);
    }
    for (size_t i = 0; i < size_t(n); ++i) c.ptr[i + 1] += c.ptr[i];
    return c;
}

int64_t floor_div(int64_t x, int64_t k) {  // k >= 1
    int64_t q = x / k;
    if ((x % k) != 0 && x < 0) --q;
    return q;
}
}  // namespace

// ------------------------------------------------------------------ method 1: greedy

Traversal greedy_traversal(const std::vector<uint32_t> &faces, uint64_t n64) {
    check_faces(faces, n64);
    const uint32_t n = uint32_t(n64);
    const size_t m = faces.size() / 3;
    // corner records (a, b, v): a = F[f][s], b = F[f][s+1], v = F[f][s+2], non-degenerate
    struct Rec { uint32_t lo, hi, v; };
    std::vector<Rec> recs;
    recs.reserve(3 * m);
    for (size_t f = 0; f < m; ++f)
        for (int s = 0; s < 3; ++s) {
            uint32_t a = faces[3 * f + s], b = faces[3 * f + (s + 1) % 3], v = faces[3 * f + (s + 2) % 3];
            if (a == b || v == a || v == b) continue;
            recs.push_back({std::min(a, b), std::max(a, b), v});
        }
    std::sort(recs.begin(), recs.end(), [](const Rec &x, const Rec &y) {
        return std::tie(x.lo, x.hi, x.v) < std::tie(y.lo, y.hi, y.v);
    });
    // parallelograms (v, lo, hi, c): two records of one edge with different apexes
    std::vector<std::array<uint32_t, 4>> P;
    for (size_t g = 0; g < recs.size();) {
        size_t e = g;
        while (e < recs.size() && recs[e].lo == recs[g].lo && recs[e].hi == recs[g].hi) ++e;
        for (size_t i = g; i < e; ++i)
            for (size_t j = g; j < e; ++j)
                if (recs[i].v != recs[j].v) P.push_back({recs[i].v, recs[g].lo, recs[g].hi, recs[j].v});
        g = e;
    }
    std::sort(P.begin(), P.end());
    // neighbours: both directions of every non-degenerate face edge, once each
    std::vector<std::pair<uint32_t, uint32_t>> edges;
    edges.reserve(6 * m);
    for (size_t f = 0; f < m; ++f)
        for (int s = 0; s < 3; ++s) {
            uint32_t a = faces[3 * f + s], b = faces[3 * f + (s + 1) % 3];
            if (a == b) continue;
            edges.emplace_back(a, b);
            edges.emplace_back(b, a);
        }
    std::sort(edges.begin(), edges.end());
    edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
    Csr nb = make_csr(edges, n);
    // the parallelograms each vertex is a member (lo, hi or c) of
    std::vector<std::pair<uint32_t, uint32_t>> member;
    member.reserve(3 * P.size());
    for (size_t p = 0; p < P.size(); ++p)
        for (int k = 1; k < 4; ++k) member.emplace_back(P[p][k], uint32_t(p));
    Csr in = make_csr(member, n);

    std::vector<uint8_t> need(P.size(), 3), done(n, 0), used(n, 0);
    std::vector<uint64_t> avail(n, 0), nbdone(n, 0);
    for (uint32_t v : faces) used[v] = 1;
    std::vector<uint32_t> seq;
    seq.reserve(n);
    using Key = std::tuple<int64_t, int64_t, uint32_t>;  // (-avail, -coded neighbours, v)
    std::priority_queue<Key, std::vector<Key>, std::greater<Key>> heap;
    for (uint32_t start = 0; start < n; ++start) {
        if (!used[start] || done[start]) continue;
        heap.emplace(0, 0, start);
        while (!heap.empty()) {
            auto [na, nn, v] = heap.top();
            heap.pop();
            if (done[v] || na != -int64_t(avail[v]) || nn != -int64_t(nbdone[v])) continue;
            done[v] = 1;
            seq.push_back(v);
            for (uint64_t i = in.ptr[v]; i < in.ptr[v + 1]; ++i) {
                uint32_t p = in.val[i];
                if (--need[p] == 0) {
                    uint32_t w = P[p][0];
                    if (!done[w]) {
                        ++avail[w];
                        heap.emplace(-int64_t(avail[w]), -int64_t(nbdone[w]), w);
                    }
                }
            }
            for (uint64_t i = nb.ptr[v]; i < nb.ptr[v + 1]; ++i) {
                uint32_t u = nb.val[i];
                if (!done[u]) {
                    ++nbdone[u];
                    heap.emplace(-int64_t(avail[u]), -int64_t(nbdone[u]), u);
                }
            }
        }
    }
    for (uint32_t v = 0; v < n; ++v)
        if (!used[v]) seq.push_back(v);
    // pos: place in seq; the virtual vertex n comes first
    std::vector<int64_t> pos(size_t(n) + 1);
    for (size_t i = 0; i < seq.size(); ++i) pos[seq[i]] = int64_t(i);
    pos[n] = -1;
    // terms: parallelograms over earlier vertices, else earlier neighbours (u, n, n),
    // else the previous vertex of seq (prev, n, n), the virtual one for the first
    std::vector<std::array<uint32_t, 4>> T;
    std::vector<uint8_t> has(n, 0);
    for (auto &p : P)
        if (std::max({pos[p[1]], pos[p[2]], pos[p[3]]}) < pos[p[0]]) {
            T.push_back(p);
            has[p[0]] = 1;
        }
    std::vector<uint8_t> hasn = has;
    for (uint32_t v = 0; v < n; ++v) {
        if (has[v]) continue;
        for (uint64_t i = nb.ptr[v]; i < nb.ptr[v + 1]; ++i)
            if (pos[nb.val[i]] < pos[v]) {
                T.push_back({v, nb.val[i], n, n});
                hasn[v] = 1;
            }
    }
    for (size_t i = 0; i < seq.size(); ++i)
        if (!hasn[seq[i]]) T.push_back({seq[i], i ? seq[i - 1] : n, n, n});
    std::sort(T.begin(), T.end());
    Traversal tr;
    tr.indptr.assign(size_t(n) + 1, 0);
    tr.terms.reserve(3 * T.size());
    for (auto &t : T) {
        ++tr.indptr[t[0] + 1];
        tr.terms.insert(tr.terms.end(), {t[1], t[2], t[3]});
    }
    for (size_t i = 0; i < size_t(n); ++i) tr.indptr[i + 1] += tr.indptr[i];
    // waves: depth = 1 + the deepest vertex of a term (virtual: -1); order by (depth, pos)
    std::vector<int64_t> depth(size_t(n) + 1, 0);
    depth[n] = -1;
    for (uint32_t v : seq) {
        int64_t d = -1;
        for (uint64_t i = tr.indptr[v]; i < tr.indptr[v + 1]; ++i)
            for (int k = 0; k < 3; ++k) d = std::max(d, depth[tr.terms[3 * i + k]]);
        depth[v] = d + 1;
    }
    tr.order = seq;
    std::stable_sort(tr.order.begin(), tr.order.end(),
                     [&](uint32_t a, uint32_t b) { return depth[a] < depth[b]; });
    return tr;
}

// ------------------------------------------------------------------ method 0: breadth-first

Traversal legacy_traversal(const std::vector<uint32_t> &faces, uint64_t n64) {
    check_faces(faces, n64);
    const uint32_t n = uint32_t(n64);
    const size_t m = faces.size() / 3;
    auto F = [&](size_t f, size_t s) { return faces[3 * f + s % 3]; };
    // face adjacency across shared edges: per face, (slot, neighbour face) sorted
    struct Half { uint32_t lo, hi; uint32_t f; uint8_t s; };
    std::vector<Half> hs;
    hs.reserve(3 * m);
    for (size_t f = 0; f < m; ++f)
        for (uint8_t s = 0; s < 3; ++s) {
            uint32_t a = F(f, s), b = F(f, s + 1);
            if (a != b) hs.push_back({std::min(a, b), std::max(a, b), uint32_t(f), s});
        }
    std::sort(hs.begin(), hs.end(), [](const Half &x, const Half &y) {
        return std::tie(x.lo, x.hi, x.f, x.s) < std::tie(y.lo, y.hi, y.f, y.s);
    });
    std::vector<std::tuple<uint32_t, uint8_t, uint32_t>> adj;  // (face, slot, neighbour)
    for (size_t g = 0; g < hs.size();) {
        size_t e = g;
        while (e < hs.size() && hs[e].lo == hs[g].lo && hs[e].hi == hs[g].hi) ++e;
        for (size_t i = g; i < e; ++i)
            for (size_t j = g; j < e; ++j)
                if (hs[i].f != hs[j].f) adj.emplace_back(hs[i].f, hs[i].s, hs[j].f);
        g = e;
    }
    std::sort(adj.begin(), adj.end());
    std::vector<uint64_t> aptr(m + 1, 0);
    for (auto &a : adj) ++aptr[std::get<0>(a) + 1];
    for (size_t i = 0; i < m; ++i) aptr[i + 1] += aptr[i];

    std::vector<uint32_t> A(n, n), B(n, n), C(n, n);
    std::vector<uint8_t> visited(m, 0), introduced(n, 0);
    std::vector<uint32_t> order;
    order.reserve(n);
    uint32_t last = n;
    size_t ptr = 0;
    std::vector<std::pair<uint32_t, uint8_t>> kids;  // (parent, slot) per child, this level
    std::vector<uint32_t> frontier, child;
    while (true) {
        while (ptr < m && visited[ptr]) ++ptr;
        if (ptr == m) break;
        visited[ptr] = 1;
        for (int s = 0; s < 3; ++s) {  // the root face: a chain
            uint32_t v = F(ptr, s);
            if (introduced[v]) continue;
            introduced[v] = 1;
            A[v] = B[v] = C[v] = last;
            last = v;
            order.push_back(v);
        }
        frontier.assign(1, uint32_t(ptr));
        while (!frontier.empty()) {
            // children: unvisited neighbours in (parent, slot, face) order, first wins
            child.clear();
            kids.clear();
            // (marking a child visited at once keeps its first occurrence only)
            for (uint32_t p : frontier)
                for (uint64_t i = aptr[p]; i < aptr[p + 1]; ++i) {
                    uint32_t c = std::get<2>(adj[i]);
                    if (visited[c]) continue;
                    visited[c] = 1;
                    child.push_back(c);
                    kids.emplace_back(p, std::get<1>(adj[i]));
                }
            if (child.empty()) break;
            // new vertices, in corner order of the children, first occurrence wins
            for (size_t i = 0; i < child.size(); ++i)
                for (int s = 0; s < 3; ++s) {
                    uint32_t v = F(child[i], s);
                    if (introduced[v]) continue;
                    introduced[v] = 1;
                    uint32_t p = kids[i].first;
                    uint8_t sl = kids[i].second;
                    A[v] = F(p, sl);
                    B[v] = F(p, sl + 1u);
                    C[v] = F(p, sl + 2u);
                    order.push_back(v);
                }
            frontier.swap(child);
        }
        last = order.empty() ? n : order.back();
    }
    for (uint32_t v = 0; v < n; ++v)
        if (!introduced[v]) {
            A[v] = B[v] = C[v] = last;
            order.push_back(v);
        }
    Traversal tr;
    tr.order = std::move(order);
    tr.indptr.resize(size_t(n) + 1);
    for (size_t i = 0; i <= size_t(n); ++i) tr.indptr[i] = i;
    tr.terms.resize(3 * size_t(n));
    for (uint32_t v = 0; v < n; ++v) {
        tr.terms[3 * v] = A[v];
        tr.terms[3 * v + 1] = B[v];
        tr.terms[3 * v + 2] = C[v];
    }
    return tr;
}

// ------------------------------------------------------------------ decoding

const Traversal &TraversalCache::get(int method, const std::vector<uint32_t> &faces, uint64_t n) {
    if (!has[method]) {
        t[method] = method ? greedy_traversal(faces, n) : legacy_traversal(faces, n);
        has[method] = true;
    }
    return t[method];
}

namespace {
// The rounded mean of v's terms over q (n + 1 rows of 3, row n zero), per coordinate:
// floor((S + k div 2) / k), S wrapping modulo 2^64.
void mean(const Traversal &tr, const std::vector<int64_t> &q, uint32_t v, int64_t out[3]) {
    uint64_t lo = tr.indptr[v], hi = tr.indptr[v + 1];
    int64_t k = int64_t(hi - lo);
    for (int c = 0; c < 3; ++c) {
        uint64_t S = 0;
        for (uint64_t i = lo; i < hi; ++i) {
            const uint32_t *t = &tr.terms[3 * i];
            S += uint64_t(q[3 * size_t(t[0]) + c]) + uint64_t(q[3 * size_t(t[1]) + c]) -
                 uint64_t(q[3 * size_t(t[2]) + c]);
        }
        out[c] = floor_div(int64_t(S + uint64_t(k / 2)), k);
    }
}

// q (n + 1 rows) from base = residual (+ offset), vertex by vertex in residual order.
void rebuild(const Traversal &tr, const std::vector<int64_t> &base, std::vector<int64_t> &q) {
    std::fill(q.begin(), q.end(), 0);
    for (uint32_t v : tr.order) {
        int64_t m[3];
        mean(tr, q, v, m);
        for (int c = 0; c < 3; ++c)
            q[3 * size_t(v) + c] = int64_t(uint64_t(base[3 * size_t(v) + c]) + uint64_t(m[c]));
    }
}

uint64_t magnitude(int64_t v) { return v < 0 ? ~uint64_t(v) + 1 : uint64_t(v); }

class Residuals : public BandSink {
  public:
    Residuals(const Traversal &tr, std::vector<int64_t> &r) : tr_(tr), r_(r) {}
    void value(size_t band, uint64_t i, int64_t v) override {
        r_[3 * size_t(tr_.order[size_t(i)]) + band] = v;
    }

  private:
    const Traversal &tr_;
    std::vector<int64_t> &r_;
};
}  // namespace

uint32_t decode_keyframes_each(Bytes payload, const std::vector<uint32_t> &faces, uint64_t n,
                               int64_t n_keyframes, uint64_t offset, const std::string &section,
                               TraversalCache *cache,
                               const std::function<void(uint32_t, const double *)> &sink) {
    check_faces(faces, n);
    Reader r(payload, section, offset);
    size_t at = r.pos();
    unsigned bits = r.u8("key-frame method or quantisation bits");
    bool greedy = false;
    if (bits == (kMethodTag | kMethodGreedy)) {
        greedy = true;
        at = r.pos();
        bits = r.u8("quantisation bits");
    }
    if (bits < kMinBits || bits > kMaxBits)
        r.corrupt("quantisation bits " + std::to_string(bits) + " outside [4, 24]", at);
    at = r.pos();
    uint64_t J = r.varint("key-frame count", kMaxKeyframes);
    if (J == 0) r.corrupt("no key-frames", at);
    if (n_keyframes >= 0 && J != uint64_t(n_keyframes))
        r.corrupt(std::to_string(J) + " key-frames, the stream has " + std::to_string(n_keyframes) +
                      " clusters",
                  at);
    if (J * kMinKeyframeBytes > r.remaining())
        r.truncated(std::to_string(J) + " key-frames", J * kMinKeyframeBytes);
    at = r.pos();
    double origin[3];
    for (double &x : origin) x = r.f64("grid origin");
    double step = r.f64("grid step");
    if (!(step > 0)) r.corrupt("grid step is not positive", at + 24);
    const int64_t top = (int64_t(1) << bits) - 1;
    double big = std::max({std::fabs(origin[0]), std::fabs(origin[1]), std::fabs(origin[2])});
    if (big + step * double(top) > kMaxAbsPosition)
        r.corrupt("grid origin and step put positions beyond 1e300", at);
    if (3 * n > MAX_COUNT) r.corrupt(std::to_string(n) + " vertices: more than one payload can hold");
    TraversalCache local;
    const Traversal &tr = (cache ? *cache : local).get(greedy ? 1 : 0, faces, n);
    const size_t N = 3 * size_t(n);
    std::vector<int64_t> q(N + 3, 0), prev(N + 3, 0), res(N, 0), base(N, 0);
    std::vector<double> pos(N);
    for (uint64_t j = 0; j < J; ++j) {
        at = r.pos();
        unsigned mode = r.u8("key-frame mode");
        if (mode > 2 || (j == 0 && mode != 0))
            r.corrupt("key-frame " + std::to_string(j) + ": invalid mode " + std::to_string(mode), at);
        Residuals residuals(tr, res);
        read_bands(r, {n, n, n}, residuals);
        uint64_t biggest = 0;
        for (int64_t v : res) biggest = std::max(biggest, magnitude(v));
        if (n && biggest > 4 * uint64_t(top))
            r.corrupt("key-frame " + std::to_string(j) + ": residual outside the grid", at);
        if (mode == 0) {
            rebuild(tr, res, q);
        } else if (mode == 1) {
            for (size_t i = 0; i < N; ++i) q[i] = res[i] + prev[i];  // |r| <= 4 top, q in grid
        } else {
            // offset = q_{j-1} - P(q_{j-1}): the previous key-frame's parallelogram errors
            for (uint32_t v = 0; v < uint32_t(n); ++v) {
                int64_t m[3];
                mean(tr, prev, v, m);
                for (int c = 0; c < 3; ++c)
                    base[3 * size_t(v) + c] = res[3 * size_t(v) + c] + (prev[3 * size_t(v) + c] - m[c]);
            }
            rebuild(tr, base, q);
        }
        for (size_t i = 0; i < N; ++i)
            if (q[i] < 0 || q[i] > top)
                r.corrupt("key-frame " + std::to_string(j) + ": position outside the grid", at);
        for (size_t i = 0; i < N; ++i) pos[i] = double(q[i]) * step + origin[i % 3];
        sink(uint32_t(j), pos.data());
        std::swap(q, prev);
    }
    r.expect_end("KEYFRAMES");
    return uint32_t(J);
}

std::vector<double> decode_keyframes(Bytes payload, const std::vector<uint32_t> &faces,
                                     uint64_t n, int64_t n_keyframes, uint64_t offset,
                                     const std::string &section, uint32_t *count_out,
                                     TraversalCache *cache) {
    std::vector<double> out;
    const size_t N = 3 * size_t(n);
    uint32_t J = decode_keyframes_each(payload, faces, n, n_keyframes, offset, section, cache,
                                       [&](uint32_t, const double *p) { out.insert(out.end(), p, p + N); });
    if (count_out) *count_out = J;
    return out;
}

}  // namespace smsh
