// CONNECTIVITY (tag 2), written from docs/format.md "CONNECTIVITY (tag 2)": method 1 (the
// gated face-by-face coder, the default) and method 0 (the in-order corner coder of
// format 1.0). Method 2 (the coder's order) is not decoded yet: SMSH_ERR_INTERNAL.
#include "connectivity.hpp"

#include <algorithm>
#include <ext/pb_ds/assoc_container.hpp>
#include <ext/pb_ds/tree_policy.hpp>
#include <string>
#include <unordered_map>
#include <unordered_set>

namespace smsh {
namespace {

constexpr uint64_t CONN_MAX_VERTICES = uint64_t(1) << 28;  // stored n < 2^28
constexpr uint64_t CONN_MAX_FACES = uint64_t(1) << 23;

// An ordered set with ranks: rank(x) = elements below x; at(i) = i-th smallest.
class RankSet {
  public:
    void insert(int64_t x) { t_.insert(x); }
    void erase(int64_t x) { t_.erase(x); }
    int64_t rank(int64_t x) const { return int64_t(t_.order_of_key(x)); }
    int64_t at(int64_t i) const { return *t_.find_by_order(size_t(i)); }
    int64_t size() const { return int64_t(t_.size()); }

  private:
    __gnu_pbds::tree<int64_t, __gnu_pbds::null_type, std::less<int64_t>,
                     __gnu_pbds::rb_tree_tag, __gnu_pbds::tree_order_statistics_node_update>
        t_;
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
        fail(SMSH_ERR_INTERNAL,
             "connectivity method 2 (the coder's face order) is not decoded by libsmsh yet",
             "connectivity", int64_t(at));
    }
    r.expect_end("connectivity");
    return F;
}

}  // namespace smsh
