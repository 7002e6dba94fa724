// CONNECTIVITY (tag 2), written from docs/format.md "CONNECTIVITY (tag 2)": method 1 (the
// gated face-by-face coder, the default), method 0 (the in-order corner coder of format
// 1.0) and method 2 (the fan conquest in the coder's order).
#include "connectivity.hpp"

#include <algorithm>
#include <queue>
#include <string>
#include <unordered_map>
#include <unordered_set>

namespace smsh {
namespace {

constexpr uint64_t CONN_MAX_VERTICES = uint64_t(1) << 28;  // stored n < 2^28
constexpr uint64_t CONN_MAX_FACES = uint64_t(1) << 23;

// An ordered set of non-negative integers with ranks: rank(x) = elements below x; at(i) =
// i-th smallest. A Fenwick tree over a domain that doubles as larger values arrive (labels
// are < n, clocks count events): O(log N) per operation, portable C++ (the WASM build has
// no GNU policy-based containers).
class RankSet {
  public:
    void insert(int64_t x) {
        if (x < 0) return;  // never asked of it: labels and clocks are >= 0
        grow(x);
        if (present_[size_t(x)]) return;
        present_[size_t(x)] = 1;
        add(x, 1);
        ++size_;
    }
    void erase(int64_t x) {
        if (x < 0 || x >= int64_t(present_.size()) || !present_[size_t(x)]) return;
        present_[size_t(x)] = 0;
        add(x, -1);
        --size_;
    }
    int64_t rank(int64_t x) const {  // elements < x
        if (x <= 0) return 0;
        size_t i = std::min(size_t(x), present_.size());
        int64_t r = 0;
        for (; i > 0; i -= i & (~i + 1)) r += tree_[i];
        return r;
    }
    int64_t at(int64_t i) const {  // the (i+1)-th smallest; 0 <= i < size()
        size_t pos = 0;
        int64_t rest = i + 1;
        for (size_t step = top_; step > 0; step >>= 1)
            if (pos + step <= present_.size() && tree_[pos + step] < rest) {
                pos += step;
                rest -= tree_[pos];
            }
        return int64_t(pos);
    }
    int64_t size() const { return size_; }

  private:
    void add(int64_t x, int64_t d) {
        for (size_t i = size_t(x) + 1; i <= present_.size(); i += i & (~i + 1)) tree_[i] += d;
    }
    void grow(int64_t x) {
        if (x < int64_t(present_.size())) return;
        size_t cap = std::max<size_t>(64, present_.size());
        while (cap <= size_t(x)) cap *= 2;
        present_.resize(cap, 0);
        tree_.assign(cap + 1, 0);  // rebuilt in O(cap): amortised O(1) per insert
        for (size_t i = 1; i <= cap; ++i) {
            tree_[i] += present_[i - 1];
            size_t j = i + (i & (~i + 1));
            if (j <= cap) tree_[j] += tree_[i];
        }
        top_ = 1;
        while (top_ * 2 <= cap) top_ *= 2;
    }
    std::vector<char> present_;
    std::vector<int64_t> tree_{0};
    size_t top_ = 0;
    int64_t size_ = 0;
};

using Lists = std::unordered_map<int64_t, std::vector<int64_t>>;

const std::vector<int64_t> &list_of(const Lists &l, int64_t v) {
    static const std::vector<int64_t> empty;
    auto it = l.find(v);
    return it == l.end() ? empty : it->second;
}

bool contains(const std::vector<int64_t> &l, int64_t x) {
    return std::find(l.begin(), l.end(), x) != l.end();
}

void remove_first(std::vector<int64_t> &l, int64_t x) {
    auto it = std::find(l.begin(), l.end(), x);
    if (it != l.end()) l.erase(it);
}

std::vector<int64_t> reversed(const std::vector<int64_t> &l) {
    return std::vector<int64_t>(l.rbegin(), l.rend());
}

// The edge-candidate list of two sequences A (first) and B: the values of A also in B,
// then the other values of A, then the values of B not in A (docs/format.md).
std::vector<int64_t> merged(const std::vector<int64_t> &a, const std::vector<int64_t> &b) {
    std::vector<int64_t> both, out;
    for (int64_t x : a)
        if (contains(b, x)) both.push_back(x);
    out = both;
    for (int64_t x : a)
        if (!contains(both, x)) out.push_back(x);
    for (int64_t x : b)
        if (!contains(a, x)) out.push_back(x);
    return out;
}

// a + b when it stays far inside int64 (|result| < 2^62), else a marker out of every range.
int64_t add(int64_t a, int64_t b) {
    int64_t r;
    if (__builtin_add_overflow(a, b, &r) || r > (int64_t(1) << 62) || r < -(int64_t(1) << 62))
        return int64_t(1) << 62;
    return r;
}

constexpr int64_t NONE = -1;  // "names no vertex"

// ------------------------------------------------------------------ method 1

enum Sym : int64_t { NEXT = 0, E0 = 1, D0 = 4, P0 = 6, FAR = 9, FARX = 10, NEW = 11, WALK = 12 };
constexpr int64_t N_SYMBOLS = 13, NO_GATE = 3, N_CLASSES = 5, ROLES = 4;
constexpr int N_EDGE_CANDIDATES = 3, MAX_WALK = 64;
constexpr int64_t CLASS_OF[N_SYMBOLS] = {0, 1, 1, 1, 2, 2, 2, 2, 2, 3, 3, 4, 3};
// band layout
constexpr size_t B_G = 0, B_R = B_G + 4 * N_CLASSES, B_X = B_R + 3, B_C0 = B_X + 3 * N_CLASSES,
                 B_C1 = B_C0 + 4 * N_CLASSES, B_C2 = B_C1 + N_CLASSES, B_FAR = B_C2 + N_CLASSES,
                 B_FARX = B_FAR + ROLES, B_NEW = B_FARX + 1, B_WREF = B_NEW + ROLES,
                 B_WSTEP = B_WREF + ROLES, N_BANDS = B_WSTEP + ROLES;

// stored vertex symbol (0, -1, 1, -2, ...) -> symbol; N_SYMBOLS when unknown
int64_t unsigned_symbol(int64_t v) {
    int64_t s = v >= 0 ? 2 * v : -2 * v - 1;
    return (v > 6 || v < -6 || s >= N_SYMBOLS) ? N_SYMBOLS : s;
}

std::vector<int64_t> unique3(const std::vector<int64_t> &seq) {
    std::vector<int64_t> out;
    for (int64_t x : seq) {
        if (int(out.size()) == N_EDGE_CANDIDATES) break;
        if (!contains(out, x)) out.push_back(x);
    }
    return out;
}

struct State {
    int64_t n;
    Lists out, inn;
    std::unordered_map<int64_t, int64_t> n_open, clock;
    std::vector<int64_t> at_clock;
    RankSet act_lab, act_clk, all_clk, seen;
    std::unordered_set<int64_t> seen_set;
    int64_t last_new = -1, last_far = 0;
    int64_t prev[3] = {0, 0, 0};
    int64_t prev_gate = NO_GATE, prev_class = 0;

    explicit State(int64_t n_) : n(n_) {}

    int64_t opens(int64_t v) const {
        auto it = n_open.find(v);
        return it == n_open.end() ? 0 : it->second;
    }

    bool gate_edge(int64_t g, int64_t &u, int64_t &w) const {
        u = prev[g];
        w = prev[(g + 1) % 3];
        return contains(list_of(out, u), w);
    }

    std::vector<int64_t> corner_candidates(int k, const std::vector<int64_t> &face) const {
        if (k == 0) return {};
        std::vector<int64_t> cand = reversed(list_of(inn, face[size_t(k) - 1]));
        if (k == 2) cand = merged(cand, reversed(list_of(out, face[0])));
        return unique3(cand);
    }

    std::vector<int64_t> x_candidates(int64_t u, int64_t w) const {
        std::vector<int64_t> cand = merged(reversed(list_of(inn, u)), reversed(list_of(out, w)));
        std::vector<int64_t> kept;
        for (int64_t y : cand)
            if (y != u && y != w) kept.push_back(y);
        return unique3(kept);
    }

    int64_t walk(int64_t a, int64_t d) const {
        const Lists &next = d > 0 ? out : inn;
        for (int64_t i = 0; i < (d > 0 ? d : -d); ++i) {
            const std::vector<int64_t> &l = list_of(next, a);
            if (l.empty()) return NONE;
            a = l.back();
        }
        return a;
    }

    int64_t by_recency(int64_t r, bool active) const {
        const RankSet &clk = active ? act_clk : all_clk;
        if (r < 0 || r >= clk.size()) return NONE;
        return at_clock[size_t(clk.at(clk.size() - 1 - r))];
    }

    int64_t by_label(int64_t ref, int64_t d) const {
        int64_t i = add(act_lab.rank(ref), d);
        return (i >= 0 && i < act_lab.size()) ? act_lab.at(i) : NONE;
    }

    int64_t unused_rank(int64_t x) const { return x - seen.rank(x); }

    int64_t unused_label(int64_t q) const {
        if (q < 0 || q >= n - seen.size()) return NONE;
        // j = number of i with seen[i] - i <= q (non-decreasing in i)
        int64_t lo = 0, hi = seen.size();
        while (lo < hi) {
            int64_t mid = (lo + hi) / 2;
            if (seen.at(mid) - mid <= q) lo = mid + 1;
            else hi = mid;
        }
        return q + lo;
    }

    void use(int64_t v) {
        if (seen_set.insert(v).second) {
            seen.insert(v);
            last_new = v;
        }
    }

    void close_face(const int64_t f[3], int64_t gate, int64_t last_symbol) {
        std::vector<int64_t> distinct;
        for (int i = 0; i < 3; ++i)
            if (!contains(distinct, f[i])) distinct.push_back(f[i]);
        std::vector<bool> was;
        for (int64_t v : distinct) was.push_back(opens(v) > 0);
        for (int s = 0; s < 3; ++s) {
            int64_t x = f[s], y = f[(s + 1) % 3];
            if (x == y) continue;  // a zero-length edge never pairs
            auto oy = out.find(y);
            if (oy != out.end() && contains(oy->second, x)) {
                remove_first(oy->second, x);
                remove_first(inn[x], y);
                n_open[x] -= 1;
                n_open[y] -= 1;
            } else {
                out[x].push_back(y);
                inn[y].push_back(x);
                n_open[x] += 1;
                n_open[y] += 1;
            }
        }
        for (size_t i = 0; i < distinct.size(); ++i) {
            int64_t v = distinct[i];
            bool before = was[i], now = opens(v) > 0;
            auto old = clock.find(v);
            if (old != clock.end()) {
                all_clk.erase(old->second);
                if (before) act_clk.erase(old->second);
            }
            if (before != now) {
                if (now) act_lab.insert(v);
                else act_lab.erase(v);
            }
            int64_t t = int64_t(at_clock.size());
            at_clock.push_back(v);
            clock[v] = t;
            all_clk.insert(t);
            if (now) act_clk.insert(t);
        }
        for (int i = 0; i < 3; ++i) prev[i] = f[i];
        prev_gate = gate;
        prev_class = CLASS_OF[last_symbol];
    }
};

struct Gated {
    Reader &r;
    int64_t n, m;
    int64_t far_modes[ROLES], new_modes[ROLES];
    std::vector<std::vector<int64_t>> bands;
    std::vector<size_t> pos;
    State st;

    Gated(Reader &r_, int64_t n_, int64_t m_) : r(r_), n(n_), m(m_), pos(N_BANDS, 0), st(n_) {}

    [[noreturn]] void bad(const std::string &msg) const { r.corrupt("connectivity: " + msg); }

    int64_t take(size_t b) {
        if (pos[b] >= bands[b].size()) bad("band " + std::to_string(b) + " exhausted");
        return bands[b][pos[b]++];
    }

    // the vertex of symbol s (docs/format.md, method 1, "Vertex symbols")
    int64_t vertex(int64_t t, int64_t s, int k, int role, const std::vector<int64_t> &earlier,
                   const std::vector<int64_t> &cand, bool have_before, int64_t b1, int64_t b2,
                   int64_t par) {
        const std::string face = "face " + std::to_string(t) + ": ";
        int64_t v = NONE;
        const int64_t *p = st.prev;
        if (s == NEXT) {
            v = st.last_new + 1;
            if (v >= n || st.seen_set.count(v))
                bad(face + "no new vertex " + std::to_string(v));
        } else if (s < D0) {
            if (s - E0 < int64_t(cand.size())) v = cand[size_t(s - E0)];
        } else if (s < P0) {
            if (s - D0 < int64_t(earlier.size())) v = earlier[size_t(s - D0)];
        } else if (s < FAR) {
            if (t > 0) v = p[s - P0];
        } else if (s == FAR) {
            int64_t mode = far_modes[role], d = take(B_FAR + size_t(role));
            if (mode == 0) {
                v = st.by_recency(d, true);
            } else {
                int64_t c1 = have_before ? b1 : p[k], c2 = have_before ? b2 : p[k];
                const int64_t refs[7] = {p[k], p[0], p[1], p[2], st.last_far, c1, c2};
                v = st.by_label(refs[mode - 1], d);
            }
            st.last_far = v != NONE ? v : 0;
        } else if (s == FARX) {
            v = st.by_recency(take(B_FARX), false);
            st.last_far = v != NONE ? v : 0;
        } else if (s == WALK) {
            std::vector<int64_t> refs = earlier;
            refs.insert(refs.end(), p, p + 3);
            refs.push_back(st.last_far);
            int64_t i = take(B_WREF + size_t(role)), d = take(B_WSTEP + size_t(role));
            if (i >= 0 && i < int64_t(refs.size()) && d != 0 && d >= -MAX_WALK && d <= MAX_WALK)
                v = st.walk(refs[size_t(i)], d);
            st.last_far = v != NONE ? v : 0;
        } else if (s == NEW) {
            int64_t c1 = have_before ? b1 : p[2];
            const int64_t refs[5] = {st.last_new + 1, c1, p[k], st.last_far, par};
            int64_t q = add(st.unused_rank(refs[new_modes[role]]), take(B_NEW + size_t(role)));
            v = st.unused_label(q);
        } else {
            bad(face + "unknown vertex symbol " + std::to_string(s));
        }
        if (v == NONE) bad(face + "symbol " + std::to_string(s) + " names no vertex");
        st.use(v);
        return v;
    }

    std::vector<int32_t> run() {
        std::vector<int32_t> F(size_t(m) * 3);
        for (int64_t t = 0; t < m; ++t) {
            const std::string face = "face " + std::to_string(t) + ": ";
            int64_t f[3] = {0, 0, 0};
            int64_t g = take(B_G + size_t(st.prev_gate * N_CLASSES + st.prev_class));
            int64_t sym;
            if (g != NO_GATE) {
                int64_t u = 0, w = 0;
                if (!(g >= 0 && g < 3 && t > 0 && st.gate_edge(g, u, w)) || u == w)
                    bad(face + "gate " + std::to_string(g) + " is not an open edge");
                int64_t rot = take(B_R + size_t(g));
                if (rot < 0 || rot >= 3) bad(face + "rotation " + std::to_string(rot));
                int k = int((rot + 2) % 3);
                int64_t par = std::min(std::max(u + w - st.prev[(g + 2) % 3], int64_t(0)), n - 1);
                st.use(w);
                st.use(u);
                sym = take(B_X + size_t(g * N_CLASSES + st.prev_class));
                int64_t x = vertex(t, sym, k, 3, {w, u}, st.x_candidates(u, w), true, u, w, par);
                f[rot] = w;
                f[(rot + 1) % 3] = u;
                f[k] = x;
            } else {
                std::vector<int64_t> face_v;
                sym = NO_GATE;
                for (int k = 0; k < 3; ++k) {
                    bool have = k > 0;
                    int64_t b1 = have ? face_v[size_t(k) - 1] : 0;
                    int64_t b2 = have ? face_v[0] : 0;  // corner k-2 (k = 2), else 0
                    std::vector<int64_t> cand = st.corner_candidates(k, face_v);
                    int64_t par = k ? face_v[size_t(k) - 1] : st.prev[2];
                    size_t ctx = k == 0 ? B_C0 + size_t(st.prev_gate * N_CLASSES + st.prev_class)
                                        : (k == 1 ? B_C1 : B_C2) + size_t(CLASS_OF[sym]);
                    sym = take(ctx);
                    if (sym < 0 || sym >= N_SYMBOLS)
                        bad(face + "vertex symbol " + std::to_string(sym));
                    face_v.push_back(vertex(t, sym, k, k, face_v, cand, have, b1, b2, par));
                }
                for (int k = 0; k < 3; ++k) f[k] = face_v[size_t(k)];
            }
            for (int k = 0; k < 3; ++k) F[size_t(t) * 3 + size_t(k)] = int32_t(f[k]);
            st.close_face(f, g, sym);
        }
        for (size_t b = 0; b < N_BANDS; ++b)
            if (pos[b] != bands[b].size()) bad("values left over after the last face");
        return F;
    }
};

std::vector<int32_t> read_gated(Reader &r, int64_t n, int64_t m) {
    Gated d(r, n, m);
    size_t at = r.pos();
    bool unknown = false;
    for (int i = 0; i < ROLES; ++i) {
        d.far_modes[i] = r.u8("FAR mode");
        unknown |= d.far_modes[i] >= 8;
    }
    for (int i = 0; i < ROLES; ++i) {
        d.new_modes[i] = r.u8("NEW mode");
        unknown |= d.new_modes[i] >= 5;
    }
    if (unknown) r.corrupt("unknown value mode", at);
    at = r.pos();
    std::vector<uint64_t> counts(N_BANDS);
    for (auto &c : counts) c = r.varint("band size", 3 * CONN_MAX_FACES);
    auto total = [&](size_t lo, size_t hi) {
        uint64_t s = 0;
        for (size_t i = lo; i < hi; ++i) s += counts[i];
        return s;
    };
    uint64_t um = uint64_t(m), gated = total(B_R, B_X);
    if (total(B_G, B_R) != um || total(B_X, B_C0) != gated || gated > um ||
        total(B_C0, B_C1) != um - gated || total(B_C1, B_C2) != um - gated ||
        total(B_C2, B_FAR) != um - gated ||
        total(B_FAR, B_WREF) + 2 * total(B_WREF, B_WSTEP) > 3 * um ||
        total(B_WREF, B_WSTEP) != total(B_WSTEP, N_BANDS))
        r.corrupt("inconsistent connectivity band sizes", at);
    std::vector<uint64_t> nonzero;
    for (uint64_t c : counts)
        if (c) nonzero.push_back(c);
    std::vector<std::vector<int64_t>> coded = read_bands(r, nonzero);
    d.bands.resize(N_BANDS);
    for (size_t i = 0, j = 0; i < N_BANDS; ++i)
        if (counts[i]) d.bands[i] = std::move(coded[j++]);
    for (size_t i = B_X; i < B_FAR; ++i)
        for (auto &v : d.bands[i]) v = unsigned_symbol(v);
    return d.run();
}

// ------------------------------------------------------------------ method 0

constexpr int L_CACHE = 32, L_CACHE_SYM = 4, L_EXPL_NEW = 5, L_EXPL_SEEN = 6, L_N_SYMBOLS = 7;
// the last symbol: the final `else` of the face loop below decodes it
static_assert(L_EXPL_SEEN == L_N_SYMBOLS - 1, "L_EXPL_SEEN is the last symbol");

std::vector<int32_t> read_in_order(Reader &r, int64_t n, int64_t m) {
    auto bad = [&](const std::string &msg) { r.corrupt("connectivity: " + msg); };
    const size_t um = size_t(m);
    std::vector<int64_t> sym[3];
    for (int k = 0; k < 3; ++k) {
        if (k == 0) {
            sym[0] = std::move(read_bands(r, {uint64_t(m)})[0]);
        } else {
            std::vector<uint64_t> counts(L_N_SYMBOLS, 0);
            for (int64_t s : sym[k - 1]) counts[size_t(s)] += 1;
            std::vector<std::vector<int64_t>> b = read_bands(r, counts);
            sym[k].assign(um, 0);
            std::vector<size_t> next(L_N_SYMBOLS, 0);
            for (size_t t = 0; t < um; ++t) {
                size_t c = size_t(sym[k - 1][t]);
                sym[k][t] = b[c][next[c]++];
            }
        }
        for (int64_t s : sym[k])
            if (s < 0 || s >= L_N_SYMBOLS)
                r.corrupt("connectivity symbol of corner " + std::to_string(k) + " out of range");
    }
    std::vector<uint64_t> counts(3, 0);
    for (int k = 0; k < 3; ++k)
        for (int64_t s : sym[k])
            if (s >= L_CACHE_SYM) counts[size_t(s - L_CACHE_SYM)] += 1;
    std::vector<std::vector<int64_t>> vals = read_bands(r, counts);
    const std::vector<int64_t> &ranks = vals[0], &new_d = vals[1], &seen_d = vals[2];
    size_t ir = 0, inew = 0, iseen = 0;
    Lists inn, out;
    std::unordered_set<int64_t> seen;
    std::vector<int64_t> cache;
    int64_t last_new = -1, prev[3] = {0, 0, 0};
    std::vector<int32_t> F(um * 3);
    for (size_t t = 0; t < um; ++t) {
        const std::string face = "face " + std::to_string(t) + ": ";
        int64_t f[3] = {0, 0, 0};
        for (int k = 0; k < 3; ++k) {
            int64_t s = sym[k][t], v = 0;
            if (s == 0) {
                v = last_new + 1;
                if (v >= n || seen.count(v)) bad(face + "no new vertex " + std::to_string(v));
            } else if (s <= N_EDGE_CANDIDATES) {
                std::vector<int64_t> cand;
                if (k > 0) {
                    cand = reversed(list_of(inn, f[k - 1]));
                    if (k == 2) cand = merged(cand, reversed(list_of(out, f[0])));
                    if (cand.size() > size_t(N_EDGE_CANDIDATES)) cand.resize(N_EDGE_CANDIDATES);
                }
                if (s > int64_t(cand.size()))
                    bad(face + "edge candidate " + std::to_string(s) + " of " +
                        std::to_string(cand.size()));
                v = cand[size_t(s - 1)];
            } else if (s == L_CACHE_SYM) {
                int64_t rk = ranks[ir++];
                if (rk < 0 || rk >= int64_t(cache.size()))
                    bad(face + "cache rank " + std::to_string(rk) + " of " +
                        std::to_string(cache.size()));
                v = cache[cache.size() - 1 - size_t(rk)];
            } else if (s == L_EXPL_NEW) {
                v = add(last_new + 1, new_d[inew++]);
                if (v < 0 || v >= n || seen.count(v))
                    bad(face + "vertex " + std::to_string(v) + " is not new");
            } else {
                v = add(prev[k], seen_d[iseen++]);
                if (v < 0 || v >= n || !seen.count(v))
                    bad(face + "vertex " + std::to_string(v) + " was not used before");
            }
            f[k] = v;
            if (seen.insert(v).second) last_new = v;
        }
        for (int k = 0; k < 3; ++k) F[t * 3 + size_t(k)] = int32_t(f[k]);
        for (int s = 0; s < 3; ++s) {
            int64_t u = f[s], w = f[(s + 1) % 3];
            auto ow = out.find(w);
            if (ow != out.end() && contains(ow->second, u)) {
                remove_first(ow->second, u);
                remove_first(inn[u], w);
            } else {
                out[u].push_back(w);
                inn[w].push_back(u);
            }
        }
        for (int k = 0; k < 3; ++k) {
            remove_first(cache, f[k]);
            cache.push_back(f[k]);
        }
        if (cache.size() > size_t(L_CACHE)) cache.erase(cache.begin(), cache.end() - L_CACHE);
        for (int k = 0; k < 3; ++k) prev[k] = f[k];
    }
    return F;
}

// ------------------------------------------------------------------ method 2

constexpr int64_t N_DEG = 8, N_CANDIDATES = 8, ESC = 8, REUSE = 9, N_LABEL_SYMBOLS = 10;
constexpr int64_t K_NEW = 0, K_NEWD = 1, K_SPLIT = 2, K_MERGE = 3;
constexpr size_t Q_LEFT = 0, Q_CLOSE = Q_LEFT + N_DEG + 3, Q_RIGHT = Q_CLOSE + 1,
                 Q_KIND = Q_RIGHT + N_DEG + 1, Q_OFFSET = Q_KIND + 3, Q_MVERT = Q_OFFSET + 1,
                 Q_MOCC = Q_MVERT + 1, Q_LAB = Q_MOCC + 1, Q_ESC = Q_LAB + 6,
                 Q_REUSE = Q_ESC + 1, Q_N_BANDS = Q_REUSE + 1;
constexpr uint64_t MAX_COMPONENTS = uint64_t(1) << 23;

struct Refs {
    int64_t lv, lr, ll, lrr, par;
};

struct Conquest {
    Reader &r;
    int64_t n, m, rule, esc_mode;
    std::vector<std::vector<int64_t>> bands;
    std::vector<size_t> pos;
    // vertices
    std::vector<int64_t> deg, lab;
    std::vector<std::vector<int64_t>> occ;
    // nodes
    std::vector<int64_t> vtx, nxt, prv, opp, lid;
    std::vector<char> nalive;
    // loops
    std::vector<int64_t> size, resume;
    std::vector<char> alive;
    std::vector<int64_t> stack;
    std::priority_queue<std::pair<int64_t, int64_t>, std::vector<std::pair<int64_t, int64_t>>,
                        std::greater<std::pair<int64_t, int64_t>>>
        heap;
    int64_t cur = -1, focus = -1;
    RankSet used;
    std::unordered_set<int64_t> used_set;
    int64_t last = -1, last2 = -1, prev_lsym = ESC;
    std::vector<int32_t> faces;
    int64_t n_real = 0;

    Conquest(Reader &r_, int64_t n_, int64_t m_) : r(r_), n(n_), m(m_), rule(0), esc_mode(0) {}

    [[noreturn]] void bad(const std::string &msg) const { r.corrupt("connectivity: " + msg); }

    int64_t take(size_t b) {
        if (pos[b] >= bands[b].size()) bad("band " + std::to_string(b) + " exhausted");
        return bands[b][pos[b]++];
    }

    bool flag(size_t b) {
        int64_t x = take(b);
        if (x != 0 && x != 1) bad("flag " + std::to_string(x) + " in band " + std::to_string(b));
        return x == 1;
    }

    int64_t vertex(int64_t label) {
        if (label >= 0 && used_set.insert(label).second) {
            used.insert(label);
            last2 = last;
            last = label;
        }
        deg.push_back(0);
        lab.push_back(label);
        occ.emplace_back();
        return int64_t(lab.size()) - 1;
    }

    int64_t node(int64_t u, int64_t loop, int64_t o) {
        int64_t i = int64_t(vtx.size());
        vtx.push_back(u);
        nxt.push_back(i);
        prv.push_back(i);
        opp.push_back(o);
        lid.push_back(loop);
        occ[size_t(u)].push_back(i);
        nalive.push_back(1);
        if (rule) heap.push({lab[size_t(u)] >= 0 ? lab[size_t(u)] : n, i});
        return i;
    }

    void kill(int64_t i) {
        remove_first(occ[size_t(vtx[size_t(i)])], i);
        nalive[size_t(i)] = 0;
    }

    void next_focus() {
        while (!heap.empty()) {
            int64_t i = heap.top().second;
            heap.pop();
            if (nalive[size_t(i)]) {
                cur = lid[size_t(i)];
                focus = i;
                return;
            }
        }
        cur = focus = -1;
    }

    void link(int64_t i, int64_t j) {
        nxt[size_t(i)] = j;
        prv[size_t(j)] = i;
    }

    void face(int64_t a, int64_t b, int64_t c) {
        deg[size_t(a)] += 1;
        deg[size_t(b)] += 1;
        deg[size_t(c)] += 1;
        int64_t la = lab[size_t(a)], lb = lab[size_t(b)], lc = lab[size_t(c)];
        if (la >= 0 && lb >= 0 && lc >= 0) {
            faces.push_back(int32_t(la));
            faces.push_back(int32_t(lb));
            faces.push_back(int32_t(lc));
            n_real += 1;
        }
    }

    int64_t new_loop(int64_t res) {
        size.push_back(0);
        resume.push_back(res);
        alive.push_back(1);
        return int64_t(size.size()) - 1;
    }

    void pop() {
        while (!stack.empty()) {
            int64_t k = stack.back();
            stack.pop_back();
            if (alive[size_t(k)]) {
                cur = k;
                focus = resume[size_t(k)];
                return;
            }
        }
        cur = focus = -1;
    }

    size_t deg_class(int64_t u) const {
        if (lab[size_t(u)] < 0) return size_t(N_DEG);
        int64_t d = deg[size_t(u)];
        if (d < 1) fail(SMSH_ERR_INTERNAL, "connectivity: a vertex of degree 0 on a loop");
        return size_t(std::min(d, N_DEG) - 1);
    }
    size_t left_context() const {
        int64_t v = vtx[size_t(focus)];
        if (size[size_t(cur)] == 3) return Q_LEFT + size_t(N_DEG) + (deg[size_t(v)] == 1 ? 1 : 2);
        return Q_LEFT + deg_class(v);
    }
    size_t right_context() const { return Q_RIGHT + deg_class(vtx[size_t(nxt[size_t(focus)])]); }
    size_t kind_context() const {
        if (lab[size_t(vtx[size_t(focus)])] < 0) return Q_KIND + 1;
        return Q_KIND + (lab[size_t(vtx[size_t(nxt[size_t(focus)])])] < 0 ? 2 : 0);
    }

    void seed(int64_t a, int64_t b, int64_t c) {
        int64_t k = new_loop(-1);
        int64_t na = node(a, k, c), nb = node(b, k, a), nc = node(c, k, b);
        link(na, nb);
        link(nb, nc);
        link(nc, na);
        size[size_t(k)] = 3;
        resume[size_t(k)] = na;
        cur = k;
        focus = na;
        if (rule) next_focus();
        face(a, b, c);
    }

    void op_new(int64_t x) {
        int64_t o = focus, rn = nxt[size_t(o)];
        int64_t v = vtx[size_t(o)], vr = vtx[size_t(rn)];
        int64_t ox = node(x, cur, v);
        link(ox, rn);
        link(o, ox);
        opp[size_t(o)] = vr;
        size[size_t(cur)] += 1;
        face(vr, v, x);
    }

    void op_cl() {
        int64_t o = focus, l = prv[size_t(o)], rn = nxt[size_t(o)], v = vtx[size_t(o)];
        face(vtx[size_t(rn)], v, vtx[size_t(l)]);
        link(l, rn);
        opp[size_t(l)] = v;
        kill(o);
        size[size_t(cur)] -= 1;
        if (rule) next_focus();
        else focus = l;
    }

    void op_cr() {
        int64_t o = focus, rn = nxt[size_t(o)], rr = nxt[size_t(rn)];
        face(vtx[size_t(rn)], vtx[size_t(o)], vtx[size_t(rr)]);
        link(o, rr);
        opp[size_t(o)] = vtx[size_t(rn)];
        kill(rn);
        size[size_t(cur)] -= 1;
    }

    void op_close() {
        int64_t o = focus, l = prv[size_t(o)], rn = nxt[size_t(o)];
        face(vtx[size_t(rn)], vtx[size_t(o)], vtx[size_t(l)]);
        kill(o);
        kill(l);
        kill(rn);
        alive[size_t(cur)] = 0;
        if (rule) next_focus();
        else pop();
    }

    int64_t node_at(int64_t d) const {
        int64_t L = size[size_t(cur)], i = focus;
        if (d <= L - d)
            for (int64_t s = 0; s < d; ++s) i = nxt[size_t(i)];
        else
            for (int64_t s = 0; s < L - d; ++s) i = prv[size_t(i)];
        return i;
    }

    void op_split(int64_t d) {
        int64_t o = focus, L = size[size_t(cur)], k = cur, rn = nxt[size_t(o)];
        int64_t y = node_at(d);
        int64_t v = vtx[size_t(o)], vy = vtx[size_t(y)], vr = vtx[size_t(rn)];
        int64_t nw = new_loop(rn), front, back;
        if (d <= L - d) {
            int64_t i = rn;
            for (int64_t s = 0; s < d; ++s) {
                lid[size_t(i)] = nw;
                i = nxt[size_t(i)];
            }
            front = k;
            back = nw;
        } else {
            int64_t i = nxt[size_t(y)];
            while (i != o) {
                lid[size_t(i)] = nw;
                i = nxt[size_t(i)];
            }
            lid[size_t(o)] = nw;
            front = nw;
            back = k;
            resume[size_t(k)] = rn;
        }
        int64_t y2 = node(vy, front, opp[size_t(y)]);
        link(y2, nxt[size_t(y)]);
        link(o, y2);
        link(y, rn);
        opp[size_t(o)] = vr;
        opp[size_t(y)] = v;
        size[size_t(front)] = L - d + 1;
        size[size_t(back)] = d;
        if (!rule) stack.push_back(back);
        cur = front;
        face(vr, v, vy);
    }

    void op_merge(int64_t z) {
        int64_t o = focus, k = cur, k2 = lid[size_t(z)], rn = nxt[size_t(o)];
        int64_t v = vtx[size_t(o)], vz = vtx[size_t(z)], vr = vtx[size_t(rn)];
        bool first = size[size_t(k)] >= size[size_t(k2)];
        int64_t keep = first ? k : k2, drop = first ? k2 : k, start = first ? z : o;
        int64_t i = start;
        do {
            lid[size_t(i)] = keep;
            i = nxt[size_t(i)];
        } while (i != start);
        int64_t z2 = node(vz, keep, opp[size_t(z)]);
        link(z2, nxt[size_t(z)]);
        link(o, z2);
        link(z, rn);
        opp[size_t(o)] = vr;
        opp[size_t(z)] = v;
        size[size_t(keep)] = size[size_t(k)] + size[size_t(k2)] + 1;
        alive[size_t(drop)] = 0;
        cur = keep;
        face(vr, v, vz);
    }

    Refs label_refs() const {
        int64_t o = focus, rn = nxt[size_t(o)];
        auto of = [&](int64_t u, int64_t dflt) {
            int64_t x = lab[size_t(u)];
            return x >= 0 ? x : dflt;
        };
        int64_t lv = of(vtx[size_t(o)], last), lr = of(vtx[size_t(rn)], last);
        int64_t par = std::min(std::max(lv + lr - of(opp[size_t(o)], lv), int64_t(0)), n - 1);
        return {lv, lr, of(vtx[size_t(prv[size_t(o)])], lv), of(vtx[size_t(nxt[size_t(rn)])], lr),
                par};
    }

    int64_t unused_rank(int64_t x) const {
        x = std::min(std::max(x, int64_t(0)), n);
        return x - used.rank(x);
    }

    int64_t unused_label(int64_t q) const {
        if (q < 0 || q >= n - used.size()) return NONE;
        int64_t lo = 0, hi = used.size();
        while (lo < hi) {
            int64_t mid = (lo + hi) / 2;
            if (used.at(mid) - mid <= q) lo = mid + 1;
            else hi = mid;
        }
        return q + lo;
    }

    int64_t label(const Refs *refs) {
        static const size_t LCLASS[N_LABEL_SYMBOLS] = {0, 1, 2, 3, 3, 3, 3, 3, 4, 5};
        int64_t sym = take(Q_LAB + LCLASS[prev_lsym]);
        int64_t lb = NONE;
        if (sym < N_CANDIDATES) {
            std::vector<int64_t> seq;
            if (!refs)
                seq = {last + 1, last - 1, last + 2, last2 + 1};
            else
                seq = {last + 1,     refs->lr + 1,  refs->lr - 1,  refs->lv + 1, refs->lv - 1,
                       last - 1,     refs->par,     refs->ll + 1,  refs->ll - 1, refs->lrr + 1,
                       refs->lrr - 1, last2 + 1,    last2 - 1};
            std::vector<int64_t> cand;
            for (int64_t c : seq)
                if (c >= 0 && c < n && !used_set.count(c) && !contains(cand, c)) {
                    cand.push_back(c);
                    if (int64_t(cand.size()) == N_CANDIDATES) break;
                }
            if (sym >= int64_t(cand.size()))
                bad("label candidate " + std::to_string(sym) + " of " + std::to_string(cand.size()));
            lb = cand[size_t(sym)];
        } else if (sym == ESC) {
            int64_t ref;
            if (!refs) ref = esc_mode == 4 ? 0 : last + 1;
            else {
                const int64_t e[5] = {last + 1, refs->lr, refs->lv, refs->par, 0};
                ref = e[esc_mode];
            }
            lb = unused_label(add(unused_rank(ref), take(Q_ESC)));
            if (lb == NONE) bad("ESC label out of range");
        } else if (sym == REUSE) {
            int64_t j = add(used.rank(refs ? refs->lv : last), take(Q_REUSE));
            if (j < 0 || j >= used.size()) bad("REUSE label out of range");
            lb = used.at(j);
        } else {
            bad("label symbol " + std::to_string(sym));
        }
        prev_lsym = sym;
        return vertex(lb);
    }

    std::vector<int32_t> run(int64_t n_comp) {
        for (int64_t comp = 0; comp < n_comp; ++comp) {
            int64_t a = label(nullptr), b = label(nullptr), c = label(nullptr);
            seed(a, b, c);
            while (cur >= 0) {
                if (n_real > m) bad("more faces than declared");
                int64_t L = size[size_t(cur)];
                if (L >= 3) {
                    if (flag(left_context())) {
                        if (L == 3 && flag(Q_CLOSE)) op_close();
                        else op_cl();
                        continue;
                    }
                    if (flag(right_context())) {
                        op_cr();
                        continue;
                    }
                }
                int64_t kind = take(kind_context());
                if (kind == K_NEW) {
                    Refs refs = label_refs();
                    op_new(label(&refs));
                } else if (kind == K_NEWD) {
                    op_new(vertex(-1));
                } else if (kind == K_SPLIT) {
                    if (L < 3) bad("split of a loop of two");
                    int64_t v = take(Q_OFFSET);
                    int64_t d = v >= 0 ? add(v, 2) : add(L, v);
                    if (!(d >= 2 && d < L))
                        bad("split offset " + std::to_string(v) + " in a loop of " + std::to_string(L));
                    op_split(d);
                } else if (kind == K_MERGE) {
                    int64_t t = take(Q_MVERT), j = take(Q_MOCC);
                    int64_t nv = int64_t(lab.size());
                    if (t < 0 || t >= nv) bad("merge target out of range");
                    int64_t u = nv - 1 - t;
                    if (j < 0 || j >= int64_t(occ[size_t(u)].size())) bad("merge target out of range");
                    int64_t z = occ[size_t(u)][size_t(j)];
                    if (lid[size_t(z)] == cur) bad("merge within one loop");
                    op_merge(z);
                } else {
                    bad("unknown operation " + std::to_string(kind));
                }
            }
        }
        if (n_real != m)
            bad(std::to_string(n_real) + " faces decoded, " + std::to_string(m) + " declared");
        for (size_t b = 0; b < Q_N_BANDS; ++b)
            if (pos[b] != bands[b].size()) bad("values left over after the last face");
        return std::move(faces);
    }
};

std::vector<int32_t> read_any_order(Reader &r, int64_t n, int64_t m) {
    Conquest d(r, n, m);
    size_t at = r.pos();
    uint64_t n_comp = r.varint("component count", MAX_COMPONENTS);
    if (n_comp > uint64_t(m) || (m && !n_comp))
        r.corrupt(std::to_string(n_comp) + " components for " + std::to_string(m) + " faces", at);
    at = r.pos();
    d.rule = r.u8("focus rule");
    if (d.rule >= 2) r.corrupt("unknown focus rule " + std::to_string(d.rule), at);
    at = r.pos();
    d.esc_mode = r.u8("ESC mode");
    if (d.esc_mode >= 5) r.corrupt("unknown ESC mode " + std::to_string(d.esc_mode), at);
    at = r.pos();
    uint64_t limit = std::min(20 * uint64_t(m) + 6 * n_comp, MAX_COUNT), sum = 0;
    std::vector<uint64_t> counts(Q_N_BANDS);
    for (auto &c : counts) {
        c = r.varint("band size", limit);
        sum += c;
    }
    if (sum > limit) r.corrupt("connectivity band sizes exceed the face count", at);
    std::vector<uint64_t> nonzero;
    for (uint64_t c : counts)
        if (c) nonzero.push_back(c);
    std::vector<std::vector<int64_t>> coded = read_bands(r, nonzero);
    d.bands.resize(Q_N_BANDS);
    d.pos.assign(Q_N_BANDS, 0);
    for (size_t i = 0, j = 0; i < Q_N_BANDS; ++i)
        if (counts[i]) d.bands[i] = std::move(coded[j++]);
    for (size_t i = Q_LAB; i < Q_ESC; ++i)
        for (auto &v : d.bands[i]) {
            int64_t s = v >= 0 ? 2 * v : -2 * v - 1;
            v = (v > 5 || v < -5 || s >= N_LABEL_SYMBOLS) ? N_LABEL_SYMBOLS : s;
        }
    return d.run(int64_t(n_comp));
}

}  // namespace

std::vector<int32_t> decode_connectivity(Bytes payload, uint64_t n_vertices, uint64_t n_faces) {
    Reader r(payload, "connectivity");
    size_t at = r.pos();
    uint8_t method = r.u8("connectivity method");
    if (method > 2) r.corrupt("unknown connectivity method " + std::to_string(method), at);
    uint64_t n = r.varint("vertex count", CONN_MAX_VERTICES - 1);
    if (n == 0 || n != n_vertices)
        r.corrupt("vertex count " + std::to_string(n) + ", expected " +
                  std::to_string(n_vertices));
    at = r.pos();
    uint64_t m = r.varint("face count", CONN_MAX_FACES);
    if (m != n_faces)
        r.corrupt("face count " + std::to_string(m) + ", expected " + std::to_string(n_faces),
                  at);
    std::vector<int32_t> F;
    if (method == 0) {
        F = read_in_order(r, int64_t(n), int64_t(m));
    } else if (method == 1) {
        F = read_gated(r, int64_t(n), int64_t(m));
    } else {
        F = read_any_order(r, int64_t(n), int64_t(m));
    }
    r.expect_end("connectivity");
    return F;
}

}  // namespace smsh
