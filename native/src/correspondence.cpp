// docs/format.md "Ghost correspondence" (n-ghost, issue 21). Compiled without fused
// multiply-add (CMakeLists): every operation the spec names is one IEEE operation, so the
// results agree with the Python reference to the last bit where the operation order is
// the spec's (everything but the mean of the tolerances, which only matters at their
// boundary).
#include "correspondence.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <limits>
#include <queue>
#include <string>
#include <utility>

#include "internal.hpp"

namespace smsh {

namespace {

constexpr double TIE_RTOL = 1e-10;
constexpr double INF = std::numeric_limits<double>::infinity();

[[noreturn]] void bad(const std::string &what) {
    fail(SMSH_ERR_CORRUPT, "stream decodes to invalid data: ghost correspondence: " + what);
}

void validate(const Positions &K, const std::vector<uint32_t> &faces,
              const std::vector<uint32_t> &kept, const std::vector<uint32_t> &ghost_faces) {
    const uint64_t n = uint64_t(K.rows());
    // Eigen's sparse indices are int: V and the 3 V entries of P must fit
    if (n > uint64_t(INT32_MAX) / 3) bad("too many vertices");
    if (!K.allFinite()) bad("non-finite key-frame position");
    if (faces.size() % 3) bad("full faces are not triples");
    if (ghost_faces.size() % 3) bad("ghost faces are not triples");
    for (uint32_t v : faces)
        if (v >= n) bad("full face index " + std::to_string(v) + " out of range");
    if (kept.empty()) bad("no ghost vertex");
    for (size_t i = 0; i < kept.size(); ++i) {
        if (kept[i] >= n) bad("ghost vertex " + std::to_string(kept[i]) + " out of range");
        if (i && kept[i] <= kept[i - 1]) bad("ghost vertices not increasing");
    }
    for (uint32_t v : ghost_faces)
        if (v >= kept.size()) bad("ghost face index " + std::to_string(v) + " out of range");
}

inline double dot(const double x[3], const double y[3]) {
    return (x[0] * y[0] + x[1] * y[1]) + x[2] * y[2];
}

// The compressed adjacency of the distinct undirected edges (both directions).
struct EdgeGraph {
    std::vector<size_t> start;  // n + 1
    std::vector<uint32_t> to;
    std::vector<double> len;
};

EdgeGraph edge_graph(const Positions &K, const std::vector<uint32_t> &faces) {
    const size_t n = size_t(K.rows());
    std::vector<std::pair<uint32_t, uint32_t>> e;
    e.reserve(faces.size());
    for (size_t f = 0; f + 2 < faces.size(); f += 3)
        for (int j = 0; j < 3; ++j) {
            uint32_t a = faces[f + j], b = faces[f + (j + 1) % 3];
            if (a == b) continue;  // a self-loop changes no distance nor reachability
            e.emplace_back(std::min(a, b), std::max(a, b));
        }
    std::sort(e.begin(), e.end());
    e.erase(std::unique(e.begin(), e.end()), e.end());
    EdgeGraph g;
    g.start.assign(n + 1, 0);
    for (auto &ab : e) {
        ++g.start[ab.first + 1];
        ++g.start[ab.second + 1];
    }
    for (size_t v = 0; v < n; ++v) g.start[v + 1] += g.start[v];
    g.to.resize(2 * e.size());
    g.len.resize(2 * e.size());
    std::vector<size_t> fill(g.start.begin(), g.start.end() - 1);
    for (auto &ab : e) {
        const double dx = K(ab.first, 0) - K(ab.second, 0);
        const double dy = K(ab.first, 1) - K(ab.second, 1);
        const double dz = K(ab.first, 2) - K(ab.second, 2);
        const double l = std::max(std::sqrt((dx * dx + dy * dy) + dz * dz), DBL_MIN);
        g.to[fill[ab.first]] = ab.second;
        g.len[fill[ab.first]++] = l;
        g.to[fill[ab.second]] = ab.first;
        g.len[fill[ab.second]++] = l;
    }
    return g;
}

// Step 1: distances (multi-source Dijkstra), tight edges, the lowest source label
// reaching each vertex along tight edges (sources claimed in increasing label order).
std::vector<int64_t> anchors(const Positions &K, const std::vector<uint32_t> &faces,
                             const std::vector<uint32_t> &kept,
                             const std::vector<bool> &on_face, double tau1) {
    const size_t n = size_t(K.rows());
    std::vector<int64_t> anchor(n, -1);
    const EdgeGraph g = edge_graph(K, faces);
    std::vector<double> d(n, INF);
    using Item = std::pair<double, uint32_t>;
    std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
    for (size_t i = 0; i < kept.size(); ++i)
        if (on_face[i]) {
            d[kept[i]] = 0.0;
            heap.emplace(0.0, kept[i]);
        }
    while (!heap.empty()) {
        auto [du, u] = heap.top();
        heap.pop();
        if (du > d[u]) continue;
        for (size_t k = g.start[u]; k < g.start[u + 1]; ++k) {
            const double nd = du + g.len[k];
            if (nd < d[g.to[k]]) {
                d[g.to[k]] = nd;
                heap.emplace(nd, g.to[k]);
            }
        }
    }
    std::vector<uint32_t> queue;
    queue.reserve(n);
    for (size_t i = 0; i < kept.size(); ++i) {
        if (!on_face[i] || anchor[kept[i]] >= 0) continue;  // claimed: by a lower label
        queue.clear();
        queue.push_back(kept[i]);
        anchor[kept[i]] = int64_t(i);
        for (size_t h = 0; h < queue.size(); ++h) {
            const uint32_t u = queue[h];
            for (size_t k = g.start[u]; k < g.start[u + 1]; ++k) {
                const uint32_t v = g.to[k];
                if (anchor[v] >= 0) continue;
                // tight: d(u), d(v) finite (d(u) is: u was reached) and within tau1
                if (d[v] < INF && d[u] + g.len[k] <= d[v] + tau1) {
                    anchor[v] = int64_t(i);
                    queue.push_back(v);
                }
            }
        }
    }
    return anchor;
}

}  // namespace

ClosestPoint closest_point_on_triangle(const double p[3], const double a[3], const double b[3],
                                       const double c[3]) {
    double ab[3], ac[3], ap[3], bp[3], cp[3];
    for (int k = 0; k < 3; ++k) {
        ab[k] = b[k] - a[k];
        ac[k] = c[k] - a[k];
        ap[k] = p[k] - a[k];
        bp[k] = p[k] - b[k];
        cp[k] = p[k] - c[k];
    }
    const double d1 = dot(ab, ap), d2 = dot(ac, ap), d3 = dot(ab, bp), d4 = dot(ac, bp);
    const double d5 = dot(ab, cp), d6 = dot(ac, cp);
    const double va = d3 * d6 - d5 * d4, vb = d5 * d2 - d1 * d6, vc = d1 * d4 - d3 * d2;
    ClosestPoint r{{1.0, 0.0, 0.0}, 0.0};
    double *w = r.w;
    if (d1 <= 0 && d2 <= 0) {
        w[0] = 1, w[1] = 0, w[2] = 0;
    } else if (d3 >= 0 && d4 <= d3) {
        w[0] = 0, w[1] = 1, w[2] = 0;
    } else if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        const double s = d1 / (d1 - d3);
        w[0] = 1 - s, w[1] = s, w[2] = 0;
    } else if (d6 >= 0 && d5 <= d6) {
        w[0] = 0, w[1] = 0, w[2] = 1;
    } else if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        const double s = d2 / (d2 - d6);
        w[0] = 1 - s, w[1] = 0, w[2] = s;
    } else if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
        const double s = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        w[0] = 0, w[1] = 1 - s, w[2] = s;
    } else {
        const double den = (va + vb) + vc;
        const double v = vb / den, u = vc / den;
        if (std::isfinite(v) && std::isfinite(u)) w[0] = 1 - v - u, w[1] = v, w[2] = u;
        else w[0] = 1, w[1] = 0, w[2] = 0;
    }
    if (!(std::isfinite(w[0]) && std::isfinite(w[1]) && std::isfinite(w[2])))
        w[0] = 1, w[1] = 0, w[2] = 0;
    double qp[3];
    for (int k = 0; k < 3; ++k) qp[k] = ((w[0] * a[k] + w[1] * b[k]) + w[2] * c[k]) - p[k];
    r.d2 = dot(qp, qp);
    return r;
}

TieTolerances tie_tolerances(const Positions &K, const std::vector<uint32_t> &kept,
                             const std::vector<uint32_t> &ghost_faces) {
    TieTolerances t;
    const size_t m = ghost_faces.size() / 3;
    if (!m) return t;
    for (uint32_t v : ghost_faces)
        if (v >= kept.size() || kept[v] >= uint64_t(K.rows())) bad("ghost face index out of range");
    // the mean of the 3 m squared edge lengths (long double: any order is the spec's)
    long double sum = 0.0L;
    for (int j = 0; j < 3; ++j)
        for (size_t f = 0; f < m; ++f) {
            const auto x = K.row(kept[ghost_faces[3 * f + (j + 1) % 3]]);
            const auto y = K.row(kept[ghost_faces[3 * f + j]]);
            const double e[3] = {x(0) - y(0), x(1) - y(1), x(2) - y(2)};
            sum += dot(e, e);
        }
    const double l2 = double(sum / (long double)(3 * m));
    t.tau1 = TIE_RTOL * std::sqrt(l2);
    t.tau2 = TIE_RTOL * l2;
    return t;
}

GhostMap ghost_correspondence(const Positions &K, const std::vector<uint32_t> &faces,
                              const std::vector<uint32_t> &kept,
                              const std::vector<uint32_t> &ghost_faces) {
    return ghost_correspondence(K, faces, kept, ghost_faces, nullptr);
}

GhostMap ghost_correspondence(const Positions &K, const std::vector<uint32_t> &faces,
                              const std::vector<uint32_t> &kept,
                              const std::vector<uint32_t> &ghost_faces,
                              std::vector<int64_t> *anchor_out) {
    validate(K, faces, kept, ghost_faces);
    const size_t n = size_t(K.rows()), g = kept.size(), t = ghost_faces.size() / 3;
    const size_t m = faces.size() / 3;
    const TieTolerances tol = tie_tolerances(K, kept, ghost_faces);
    std::vector<int64_t> label(n, -1);
    for (size_t i = 0; i < g; ++i) label[kept[i]] = int64_t(i);
    std::vector<bool> on_face(g, false);
    for (uint32_t v : ghost_faces) on_face[v] = true;

    // 1. anchors
    std::vector<int64_t> anchor = anchors(K, faces, kept, on_face, tol.tau1);
    for (size_t i = 0; i < g; ++i) anchor[kept[i]] = int64_t(i);

    // 2. candidates: the ghost faces on each ghost vertex (increasing), then per anchor
    // the faces on it or on a ghost vertex sharing a face with it (sorted, distinct)
    // (a face with a repeated corner is listed once per vertex)
    auto repeated = [&](size_t f, int j) {
        const uint32_t v = ghost_faces[3 * f + j];
        return (j >= 1 && ghost_faces[3 * f] == v) || (j == 2 && ghost_faces[3 * f + 1] == v);
    };
    std::vector<size_t> vf_start(g + 1, 0);
    for (size_t f = 0; f < t; ++f)
        for (int j = 0; j < 3; ++j)
            if (!repeated(f, j)) ++vf_start[ghost_faces[3 * f + j] + 1];
    for (size_t i = 0; i < g; ++i) vf_start[i + 1] += vf_start[i];
    std::vector<uint32_t> vf(vf_start[g]);
    {
        std::vector<size_t> fill(vf_start.begin(), vf_start.end() - 1);
        for (size_t f = 0; f < t; ++f)
            for (int j = 0; j < 3; ++j)
                if (!repeated(f, j)) vf[fill[ghost_faces[3 * f + j]]++] = uint32_t(f);
    }
    std::vector<std::vector<uint32_t>> cand(g);
    std::vector<bool> have(g, false);
    auto candidates = [&](size_t a) -> const std::vector<uint32_t> & {
        if (!have[a]) {
            have[a] = true;
            std::vector<uint32_t> &c = cand[a];
            for (size_t k = vf_start[a]; k < vf_start[a + 1]; ++k)
                for (int j = 0; j < 3; ++j) {
                    const uint32_t b = ghost_faces[3 * size_t(vf[k]) + j];
                    c.insert(c.end(), vf.begin() + std::ptrdiff_t(vf_start[b]),
                             vf.begin() + std::ptrdiff_t(vf_start[b + 1]));
                }
            std::sort(c.begin(), c.end());
            c.erase(std::unique(c.begin(), c.end()), c.end());
        }
        return cand[a];
    };
    auto corner = [&](uint32_t f, int j) -> const double * {
        return K.data() + 3 * size_t(kept[ghost_faces[3 * size_t(f) + j]]);
    };

    // 3. closest points of the free vertices; 4. P
    std::vector<int64_t> vt(n, -1);
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(g + 3 * (n - g));
    for (size_t i = 0; i < g; ++i) trip.emplace_back(int(kept[i]), int(i), 1.0);
    std::vector<ClosestPoint> cp;
    for (size_t p = 0; p < n; ++p) {
        if (label[p] >= 0 || anchor[p] < 0) continue;
        const std::vector<uint32_t> &c = candidates(size_t(anchor[p]));
        if (c.empty()) {
            trip.emplace_back(int(p), int(anchor[p]), 1.0);  // follows its anchor
            continue;
        }
        const double *x = K.data() + 3 * p;
        cp.resize(c.size());
        double mn = INF;
        for (size_t k = 0; k < c.size(); ++k) {
            cp[k] = closest_point_on_triangle(x, corner(c[k], 0), corner(c[k], 1), corner(c[k], 2));
            if (std::isnan(cp[k].d2)) bad("non-finite closest-point distance");
            mn = std::min(mn, cp[k].d2);
        }
        const double lim = mn + tol.tau2;
        size_t best = 0;  // c is sorted: the lowest face index within tau2 of the smallest
        while (!(cp[best].d2 <= lim)) ++best;  // ends: the smallest is <= lim (no NaN)
        vt[p] = c[best];
        for (int j = 0; j < 3; ++j)
            trip.emplace_back(int(p), int(ghost_faces[3 * size_t(c[best]) + j]), cp[best].w[j]);
    }
    GhostMap out;
    out.P.resize(Eigen::Index(n), Eigen::Index(g));
    out.P.setFromTriplets(trip.begin(), trip.end());  // sums repeated corners
    out.P.makeCompressed();

    // 5. triangle correspondence
    for (size_t i = 0; i < g; ++i)
        if (vf_start[i + 1] > vf_start[i]) vt[kept[i]] = vf[vf_start[i]];
    out.gt.assign(m, -1);
    for (size_t f = 0; f < m; ++f) {
        double cen[3];
        for (int k = 0; k < 3; ++k)
            cen[k] = ((K(faces[3 * f], k) + K(faces[3 * f + 1], k)) + K(faces[3 * f + 2], k)) / 3.0;
        double d2[3] = {INF, INF, INF};
        double mn = INF;
        bool any = false;
        for (int j = 0; j < 3; ++j) {
            const int64_t tri = vt[faces[3 * f + j]];
            if (tri < 0) continue;
            const uint32_t u = uint32_t(tri);
            d2[j] = closest_point_on_triangle(cen, corner(u, 0), corner(u, 1), corner(u, 2)).d2;
            if (std::isnan(d2[j])) bad("non-finite closest-point distance");
            mn = std::min(mn, d2[j]);
            any = true;
        }
        if (!any) continue;
        const double lim = mn + tol.tau2;  // the earliest corner within tau2 of the smallest
        for (int j = 0; j < 3; ++j)
            if (vt[faces[3 * f + j]] >= 0 && d2[j] <= lim) {
                out.gt[f] = vt[faces[3 * f + j]];
                break;
            }
    }
    if (anchor_out) anchor_out->swap(anchor);
    return out;
}

}  // namespace smsh
