// docs/format.md "Decoding procedure": cotangent stiffness and lumped mass, deformation
// transfer, detail transfer (n-dt, issue 21). See transfer.hpp.
//
// Arithmetic follows the reference where that is cheap (the stiffness and the masses are
// summed in the reference's order); the transfers are least-squares solutions, computed
// here with the same algebra and a sparse LDL^T (AMD ordering), agreeing to rounding.
#include "transfer.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>
#include <type_traits>

#include <Eigen/LU>
#include <Eigen/SparseCholesky>

#include "internal.hpp"

namespace smsh {

namespace {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

constexpr double COT_EPS = 1e-6;      // the sliver floor of the stiffness
constexpr double MIN_MASS = 1e-8;     // the mass floor, relative to the mean
constexpr double REL_EPS = 1e-12;     // the Tikhonov weight of deformation gradients
constexpr double MIN_QUALITY = 0.02;  // detail transfer: ghost slivers at rest
constexpr double PRIOR = 1e-6;        // detail transfer: the prior's weight

[[noreturn]] void invalid(const std::string &what) {
    fail(SMSH_ERR_CORRUPT, "stream decodes to invalid data: " + what);
}

// numpy's maximum: NaN if either is NaN.
inline double npmax(double a, double b) {
    if (std::isnan(a) || std::isnan(b)) return std::numeric_limits<double>::quiet_NaN();
    return a > b ? a : b;
}

inline double dot3(const Vec3 &a, const Vec3 &b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// numpy's einsum("ij,ij->i") on 3-vectors (laplacian.py's dots and squared lengths): it
// pairs the products as (x0 y0 + x2 y2) + x1 y1 (numpy 2.x, SSE2 lanes). Only rounding.
inline double dot_einsum(const Vec3 &a, const Vec3 &b) {
    return (a[0] * b[0] + a[2] * b[2]) + a[1] * b[1];
}

// gradients.py cross: one product minus one product per component.
inline Vec3 cross3(const Vec3 &a, const Vec3 &b) {
    return Vec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]);
}

// numpy's pairwise summation (add.reduce of a contiguous float64 array), so that means
// agree bit for bit.
double pairwise_sum(const double *a, size_t n) {
    if (n < 8) {
        double res = 0.0;
        for (size_t i = 0; i < n; ++i) res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        for (int k = 0; k < 8; ++k) r[k] = a[k];
        size_t i = 8;
        for (; i < n - (n % 8); i += 8)
            for (int k = 0; k < 8; ++k) r[k] += a[i + k];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; ++i) res += a[i];
        return res;
    }
    size_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

double mean(const std::vector<double> &v) {
    return v.empty() ? std::numeric_limits<double>::quiet_NaN()
                     : pairwise_sum(v.data(), v.size()) / double(v.size());
}

bool all_finite(const double *p, size_t n) {
    for (size_t i = 0; i < n; ++i)
        if (!std::isfinite(p[i])) return false;
    return true;
}

void check_positions(const Positions &X, Eigen::Index rows, const char *what) {
    if (X.rows() != rows)
        fail(SMSH_ERR_INTERNAL, std::string(what) + " has " + std::to_string(X.rows()) +
                                    " rows, expected " + std::to_string(rows));
    if (!all_finite(X.data(), size_t(X.size())))
        invalid(std::string(what) + " contains NaN or Inf");
}

void check_faces(const std::vector<uint32_t> &faces, size_t n, const char *what) {
    if (faces.size() % 3 != 0)
        fail(SMSH_ERR_INTERNAL, std::string(what) + ": face list of " +
                                    std::to_string(faces.size()) + " indices");
    for (uint32_t f : faces)
        if (f >= n)
            invalid(std::string(what) + ": face index " + std::to_string(f) + " >= " +
                    std::to_string(n));
}

Vec3 row(const Positions &X, uint32_t i) { return X.row(i).transpose(); }

// Per-face quantities of "Cotangent stiffness and lumped mass".
struct CotTerms {
    double dots[3], sq[3], dbl, den;
};

CotTerms cot_terms(const Positions &X, const uint32_t *f) {
    const Vec3 p0 = row(X, f[0]), p1 = row(X, f[1]), p2 = row(X, f[2]);
    const Vec3 e0 = p2 - p1, e1 = p0 - p2, e2 = p1 - p0;
    CotTerms c;
    c.dots[0] = -dot_einsum(e1, e2);
    c.dots[1] = -dot_einsum(e2, e0);
    c.dots[2] = -dot_einsum(e0, e1);
    c.sq[0] = dot_einsum(e0, e0);
    c.sq[1] = dot_einsum(e1, e1);
    c.sq[2] = dot_einsum(e2, e2);
    const Vec3 N = cross3(p1 - p0, p2 - p0);
    c.dbl = std::sqrt(dot3(N, N));
    const double floor = npmax(COT_EPS * npmax(npmax(c.sq[0], c.sq[1]), c.sq[2]), DBL_MIN);
    c.den = npmax(c.dbl, floor);
    return c;
}

// The frame E(p) = [p1 - p0 | p2 - p0 | n / sqrt(|n|)] of a triangle.
Mat3 triangle_frame(const Vec3 &p0, const Vec3 &p1, const Vec3 &p2) {
    const Vec3 e1 = p1 - p0, e2 = p2 - p0;
    const Vec3 n = cross3(e1, e2);
    const double den = std::sqrt(std::sqrt(dot3(n, n)));
    Mat3 E;
    E.col(0) = e1;
    E.col(1) = e2;
    E.col(2) = den > 0 ? Vec3(n / den) : Vec3::Zero();
    return E;
}

// "The source at rest" of deformation transfer on positions S and faces F: the frames
// Es_t, the Tikhonov weight delta and Ainv_t = (Es Es^T + delta I)^-1.
struct SourceRest {
    std::vector<Mat3> Es, Ainv;
    double delta = REL_EPS;
};

SourceRest source_inverses(const Positions &S, const std::vector<uint32_t> &F) {
    const size_t T = F.size() / 3;
    SourceRest r;
    r.Es.resize(T);
    r.Ainv.resize(T);
    std::vector<double> sq(3 * T);
    for (size_t t = 0; t < T; ++t) {
        const uint32_t *f = &F[3 * t];
        const Vec3 p0 = row(S, f[0]), p1 = row(S, f[1]), p2 = row(S, f[2]);
        r.Es[t] = triangle_frame(p0, p1, p2);
        const Vec3 a = p1 - p0, b = p2 - p1, c = p0 - p2;
        sq[3 * t] = dot3(a, a);
        sq[3 * t + 1] = dot3(b, b);
        sq[3 * t + 2] = dot3(c, c);
    }
    const double scale = T ? mean(sq) : 0.0;
    r.delta = scale > 0 ? REL_EPS * scale : REL_EPS;
    for (size_t t = 0; t < T; ++t) {
        Mat3 A = r.Es[t] * r.Es[t].transpose();
        A.diagonal().array() += r.delta;
        r.Ainv[t] = A.inverse();
    }
    return r;
}

// "The target" of deformation transfer (also step 1 of detail transfer): per face the
// hat-function gradients g_{t,c}, the projector Pr_t = G_t K, the weight w_t and the
// area A_t (0 for a dropped face); area0 is A_t before dropping.
struct Target {
    size_t V = 0, T = 0;
    std::vector<Vec3> g;     // 3 per face
    std::vector<Mat3> Pr;    // per face
    std::vector<double> w, area, area0;
    std::vector<uint32_t> weighted;  // faces with w_t > 0, increasing

    // L_w = sum_t w_t G_t^T G_t as triplets over the vertex map idx (-1: left out).
    void laplacian(std::vector<Eigen::Triplet<double>> &trip, const std::vector<int> &idx,
                   const std::vector<uint32_t> &F) const {
        trip.reserve(trip.size() + 9 * weighted.size());
        for (uint32_t t : weighted) {
            const uint32_t *f = &F[3 * t];
            for (int a = 0; a < 3; ++a) {
                const int ia = idx[f[a]];
                if (ia < 0) continue;
                for (int b = 0; b < 3; ++b) {
                    const int ib = idx[f[b]];
                    if (ib < 0 || ib > ia) continue;  // the lower triangle
                    trip.emplace_back(ia, ib, w[t] * dot3(g[3 * t + a], g[3 * t + b]));
                }
            }
        }
    }
};

Target make_target(const Positions &K, const std::vector<uint32_t> &F) {
    Target tg;
    tg.V = size_t(K.rows());
    tg.T = F.size() / 3;
    const size_t T = tg.T;
    std::vector<Vec3> N(T);
    std::vector<double> dbl(T);
    tg.area0.resize(T);
    for (size_t t = 0; t < T; ++t) {
        const uint32_t *f = &F[3 * t];
        const Vec3 p0 = row(K, f[0]);
        N[t] = cross3(row(K, f[1]) - p0, row(K, f[2]) - p0);
        dbl[t] = std::sqrt(dot3(N[t], N[t]));
        tg.area0[t] = dbl[t] > 0 ? 0.5 * dbl[t] : 0.0;
    }
    const double min_area = T ? 1e-12 * mean(tg.area0) : 0.0;
    tg.g.assign(3 * T, Vec3::Zero());
    tg.Pr.assign(T, Mat3::Zero());
    tg.w.assign(T, 0.0);
    tg.area.assign(T, 0.0);
    for (size_t t = 0; t < T; ++t) {
        const uint32_t *f = &F[3 * t];
        const Vec3 p[3] = {row(K, f[0]), row(K, f[1]), row(K, f[2])};
        if (!(dbl[t] > 2.0 * min_area)) continue;  // dropped: gradient 0, weight 0
        tg.area[t] = 0.5 * dbl[t];
        const Vec3 nhat = N[t] / dbl[t];
        for (int c = 0; c < 3; ++c)
            tg.g[3 * t + c] = cross3(nhat, p[(c + 2) % 3] - p[(c + 1) % 3]) / dbl[t];
        Mat3 Pr = Mat3::Zero();
        for (int c = 0; c < 3; ++c) Pr += tg.g[3 * t + c] * p[c].transpose();
        tg.Pr[t] = Pr;
        double lmax2 = 0.0;
        for (int c = 0; c < 3; ++c) {
            const Vec3 e = p[(c + 1) % 3] - p[c];
            lmax2 = npmax(lmax2, dot3(e, e));
        }
        const double d2 = 2.0 * tg.area[t];
        const double s = d2 > 0 ? d2 / npmax(d2, COT_EPS * lmax2) : 0.0;
        tg.w[t] = tg.area[t] * s * s;
        if (tg.w[t] > 0) tg.weighted.push_back(uint32_t(t));
    }
    return tg;
}

Eigen::SparseMatrix<double> lower_matrix(size_t n, std::vector<Eigen::Triplet<double>> &trip) {
    Eigen::SparseMatrix<double> A{Eigen::Index(n), Eigen::Index(n)};
    A.setFromTriplets(trip.begin(), trip.end());
    trip.clear();
    trip.shrink_to_fit();
    if (!all_finite(A.valuePtr(), size_t(A.nonZeros())))
        invalid("the transfer's matrix is not finite");
    return A;
}

// A sparse LDL^T of a symmetric matrix given by its lower triangle (compressed): the
// fill-reducing ordering is Eigen's AMD, cached per thread for the last pattern seen (the
// clusters of a stream share their faces, hence usually the pattern: the symbolic work is
// then the elimination tree alone; the same pattern gives the same ordering, so the
// cache changes no result). Solved for 3 right-hand sides in one pass over the factor.
class Factor {
    // 64-bit indices where Eigen::Index is 64-bit: the factor's fill may pass 2^31 on the
    // largest meshes; 32-bit on wasm32 (Eigen's storage cannot be wider than its Index)
    using FIdx = std::conditional_t<(sizeof(Eigen::Index) >= 8), int64_t, int32_t>;
    using SpMat = Eigen::SparseMatrix<double, Eigen::ColMajor, FIdx>;
    using Perm = Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, FIdx>;

  public:
    void compute(const Eigen::SparseMatrix<double> &A32) {
        const SpMat A = A32;
        n_ = size_t(A.rows());
        if (!n_) return;
        const FIdx *outer = A.outerIndexPtr(), *inner = A.innerIndexPtr();
        const size_t nnz = size_t(A.nonZeros());
        struct Ordering {
            std::vector<FIdx> outer, inner;
            Perm P;
        };
        thread_local std::shared_ptr<const Ordering> last;
        std::shared_ptr<const Ordering> ord = last;
        if (!ord || ord->outer.size() != n_ + 1 || ord->inner.size() != nnz ||
            !std::equal(ord->outer.begin(), ord->outer.end(), outer) ||
            !std::equal(ord->inner.begin(), ord->inner.end(), inner)) {
            auto o = std::make_shared<Ordering>();
            o->outer.assign(outer, outer + n_ + 1);
            o->inner.assign(inner, inner + nnz);
            SpMat C;
            C = A.selfadjointView<Eigen::Lower>();
            Perm Pinv;
            Eigen::AMDOrdering<FIdx>()(C, Pinv);
            o->P = Pinv.inverse();
            ord = o;
            last = o;
        }
        perm_.assign(ord->P.indices().data(), ord->P.indices().data() + n_);
        SpMat Ap(A.rows(), A.cols());
        Ap.selfadjointView<Eigen::Lower>() = A.selfadjointView<Eigen::Lower>().twistedBy(ord->P);
        Eigen::SimplicialLDLT<SpMat, Eigen::Lower, Eigen::NaturalOrdering<FIdx>> ldlt(Ap);
        if (ldlt.info() != Eigen::Success) {
            // An exactly zero pivot: the matrix is positive definite in exact arithmetic
            // but rounding made it singular (a part of slivers only: its minimiser is
            // ill-determined). Regularised by 1e-13 of the largest diagonal entry, which
            // moves a well-determined solution by rounding only.
            double dmax = 0.0;
            for (Eigen::Index j = 0; j < Ap.outerSize(); ++j) dmax = std::max(dmax, std::abs(Ap.coeff(j, j)));
            SpMat shift(Ap.rows(), Ap.cols());
            shift.setIdentity();
            Ap += (1e-13 * (dmax > 0 ? dmax : 1.0)) * shift;
            ldlt.compute(Ap);
            if (ldlt.info() != Eigen::Success) invalid("the transfer's matrix cannot be factored");
        }
        const SpMat L = ldlt.matrixL().nestedExpression();  // strictly lower, by column
        Lp_.resize(n_ + 1);
        Li_.clear();
        Lx_.clear();
        for (size_t j = 0; j < n_; ++j) {
            Lp_[j] = int64_t(Li_.size());
            for (SpMat::InnerIterator it(L, Eigen::Index(j)); it; ++it) {
                if (size_t(it.row()) <= j) continue;
                Li_.push_back(int64_t(it.row()));
                Lx_.push_back(it.value());
            }
        }
        Lp_[n_] = int64_t(Li_.size());
        const Eigen::VectorXd D = ldlt.vectorD();  // (a copy)
        D_.assign(D.data(), D.data() + n_);
    }

    // B (n x 3, row-major) <- A^-1 B
    void solve(Positions &B) const {
        if (!n_) return;
        Positions Y(Eigen::Index(n_), 3);
        for (size_t i = 0; i < n_; ++i) Y.row(perm_[i]) = B.row(Eigen::Index(i));
        double *y = Y.data();
        for (size_t j = 0; j < n_; ++j) {
            const double y0 = y[3 * j], y1 = y[3 * j + 1], y2 = y[3 * j + 2];
            for (int64_t p = Lp_[j]; p < Lp_[j + 1]; ++p) {
                double *r = y + 3 * size_t(Li_[size_t(p)]);
                const double l = Lx_[size_t(p)];
                r[0] -= l * y0;
                r[1] -= l * y1;
                r[2] -= l * y2;
            }
        }
        for (size_t j = 0; j < n_; ++j)
            for (int c = 0; c < 3; ++c) y[3 * j + size_t(c)] /= D_[j];
        for (size_t j = n_; j-- > 0;) {
            double s0 = y[3 * j], s1 = y[3 * j + 1], s2 = y[3 * j + 2];
            for (int64_t p = Lp_[j]; p < Lp_[j + 1]; ++p) {
                const double *r = y + 3 * size_t(Li_[size_t(p)]);
                const double l = Lx_[size_t(p)];
                s0 -= l * r[0];
                s1 -= l * r[1];
                s2 -= l * r[2];
            }
            y[3 * j] = s0;
            y[3 * j + 1] = s1;
            y[3 * j + 2] = s2;
        }
        for (size_t i = 0; i < n_; ++i) B.row(Eigen::Index(i)) = Y.row(perm_[i]);
    }

  private:
    size_t n_ = 0;
    std::vector<int64_t> perm_, Lp_, Li_;
    std::vector<double> Lx_, D_;
};

void check_result(const Positions &X, const char *what) {
    if (!all_finite(X.data(), size_t(X.size()))) invalid(std::string(what) + " is not finite");
}

}  // namespace

// ------------------------------------------------------------- stiffness and mass

Eigen::SparseMatrix<double> stiffness(const Positions &X, const std::vector<uint32_t> &faces) {
    const size_t V = size_t(X.rows());
    check_positions(X, X.rows(), "stiffness positions");
    check_faces(faces, V, "stiffness");
    const size_t T = faces.size() / 3;
    // Half-cotangent weights in the reference's order: corner 0 of every face, then
    // corner 1, then corner 2; the edge opposite corner c is {f_{c+1}, f_{c+2}}.
    struct Contribution {
        uint32_t lo, hi;
        double w;
    };
    std::vector<double> wc(3 * T);
    for (size_t t = 0; t < T; ++t) {
        const CotTerms c = cot_terms(X, &faces[3 * t]);
        for (int k = 0; k < 3; ++k) wc[size_t(k) * T + t] = 0.5 * c.dots[k] / c.den;
    }
    std::vector<size_t> count(V + 1, 0);
    size_t n_contrib = 0;
    for (int k = 0; k < 3; ++k)
        for (size_t t = 0; t < T; ++t) {
            const uint32_t i = faces[3 * t + (k + 1) % 3], j = faces[3 * t + (k + 2) % 3];
            if (i == j) continue;
            ++count[std::min(i, j) + 1];
            ++n_contrib;
        }
    std::partial_sum(count.begin(), count.end(), count.begin());
    // Bucketed by the lower vertex (stable), then each bucket stably by the higher one:
    // the reference's sort of lo * V + hi, summing each edge in input order.
    std::vector<Contribution> sorted(n_contrib);
    {
        std::vector<size_t> next(count.begin(), count.end() - 1);
        for (int k = 0; k < 3; ++k)
            for (size_t t = 0; t < T; ++t) {
                const uint32_t i = faces[3 * t + (k + 1) % 3], j = faces[3 * t + (k + 2) % 3];
                if (i == j) continue;
                const uint32_t lo = std::min(i, j), hi = std::max(i, j);
                sorted[next[lo]++] = {lo, hi, wc[size_t(k) * T + t]};
            }
    }
    for (size_t v = 0; v < V; ++v)  // insertion sort (stable): the buckets are small
        for (size_t k = count[v] + 1; k < count[v + 1]; ++k) {
            const Contribution c = sorted[k];
            size_t j = k;
            for (; j > count[v] && sorted[j - 1].hi > c.hi; --j) sorted[j] = sorted[j - 1];
            sorted[j] = c;
        }
    std::vector<Contribution> edges;
    edges.reserve(n_contrib);
    for (size_t e = 0; e < n_contrib;) {
        double s = 0.0;
        size_t f = e;
        for (; f < n_contrib && sorted[f].lo == sorted[e].lo && sorted[f].hi == sorted[e].hi; ++f)
            s += sorted[f].w;
        edges.push_back({sorted[e].lo, sorted[e].hi, s});
        e = f;
    }
    // The diagonal as the reference sums it: over the edges in order, once as lo, once
    // as hi.
    std::vector<double> diag_lo(V, 0.0), diag_hi(V, 0.0);
    for (const Contribution &e : edges) {
        diag_lo[e.lo] += e.w;
        diag_hi[e.hi] += e.w;
    }
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(2 * edges.size() + V);
    for (const Contribution &e : edges) {
        if (!std::isfinite(e.w)) invalid("the stiffness matrix is not finite");
        if (e.w == 0.0) continue;  // absent
        trip.emplace_back(int(e.lo), int(e.hi), -e.w);
        trip.emplace_back(int(e.hi), int(e.lo), -e.w);
    }
    for (size_t v = 0; v < V; ++v) {
        const double d = diag_lo[v] + diag_hi[v];
        if (!std::isfinite(d)) invalid("the stiffness matrix is not finite");
        if (d != 0.0) trip.emplace_back(int(v), int(v), d);
    }
    Eigen::SparseMatrix<double> S{Eigen::Index(V), Eigen::Index(V)};
    S.setFromTriplets(trip.begin(), trip.end());  // no duplicates: nothing re-summed
    S.makeCompressed();
    return S;
}

Eigen::VectorXd lumped_mass(const Positions &X, const std::vector<uint32_t> &faces, int mass) {
    const size_t V = size_t(X.rows());
    check_positions(X, X.rows(), "mass positions");
    check_faces(faces, V, "mass");
    if (mass != MASS_VORONOI && mass != MASS_BARYCENTRIC)
        invalid("unknown mass matrix kind " + std::to_string(mass));
    const size_t T = faces.size() / 3;
    Eigen::VectorXd m = Eigen::VectorXd::Zero(Eigen::Index(V));
    for (size_t t = 0; t < T; ++t) {
        const CotTerms c = cot_terms(X, &faces[3 * t]);
        const double area = 0.5 * c.dbl;
        double corner[3];
        if (mass == MASS_BARYCENTRIC) {
            corner[0] = corner[1] = corner[2] = area / 3.0;
        } else {
            const double cot[3] = {c.dots[0] / c.den, c.dots[1] / c.den, c.dots[2] / c.den};
            for (int k = 0; k < 3; ++k) {
                const int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
                corner[k] = (c.sq[k2] * cot[k2] + c.sq[k1] * cot[k1]) / 8.0;
            }
            if (c.dots[0] < 0 || c.dots[1] < 0 || c.dots[2] < 0)
                for (int k = 0; k < 3; ++k) corner[k] = (c.dots[k] < 0 ? 0.5 : 0.25) * area;
            if (c.dbl < c.den) corner[0] = corner[1] = corner[2] = area / 3.0;
        }
        for (int k = 0; k < 3; ++k) m[faces[3 * t + k]] += corner[k];
    }
    std::vector<double> pos;
    pos.reserve(V);
    for (size_t v = 0; v < V; ++v)
        if (m[Eigen::Index(v)] > 0) pos.push_back(m[Eigen::Index(v)]);
    const double mbar = pos.empty() ? 1.0 : mean(pos);
    const double floor = MIN_MASS * mbar;
    for (size_t v = 0; v < V; ++v) m[Eigen::Index(v)] = npmax(m[Eigen::Index(v)], floor);
    if (!all_finite(m.data(), V)) invalid("the lumped masses are not finite");
    return m;
}

// ------------------------------------------------------------- deformation transfer

struct DeformationTransfer::State {
    Positions K;
    std::vector<uint32_t> F;
    Target tg;
    std::vector<int> comp;      // part of each vertex
    std::vector<double> cw;     // centroid weight of each vertex within its part
    size_t n_comp = 0;
    std::vector<int> free_idx;  // vertex -> row of the reduced system, -1 pinned
    std::vector<uint32_t> free_vertices;
    Factor solver;
    bool has_source = false;
    // set_source: per weighted face and corner the vector H (b[f_c] += E_P H), the
    // constant part b0 and the parts' offsets cen(K - S0).
    std::vector<Vec3> H;        // 3 per weighted face: w_t Z_t^T g_{t,c}
    Positions b0;
    Positions offset;           // n_comp x 3
};

DeformationTransfer::DeformationTransfer(const Positions &K, const std::vector<uint32_t> &faces)
    : s_(new State) {
    State &s = *s_;
    check_positions(K, K.rows(), "the deformation-transfer target");
    check_faces(faces, size_t(K.rows()), "deformation transfer");
    s.K = K;
    s.F = faces;
    s.tg = make_target(K, faces);
    const size_t V = s.tg.V;
    // Parts: components of the graph of the weighted faces' edges (union-find).
    std::vector<uint32_t> parent(V);
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    };
    for (uint32_t t : s.tg.weighted)
        for (int c = 1; c < 3; ++c) {
            const uint32_t a = find(faces[3 * t]), b = find(faces[3 * t + c]);
            if (a != b) parent[std::max(a, b)] = std::min(a, b);  // the root: the lowest
        }
    s.comp.assign(V, -1);
    std::vector<uint32_t> pin;
    for (size_t v = 0; v < V; ++v) {
        const uint32_t r = find(uint32_t(v));
        if (s.comp[r] < 0) {
            s.comp[r] = int(pin.size());
            pin.push_back(r);  // r == v: the lowest vertex of its part
        }
        s.comp[v] = s.comp[r];
    }
    s.n_comp = pin.size();
    // Centroid weights: mu_i = sum of A_t / 3 over the weighted faces; uniform for a part
    // whose mu sum is 0.
    std::vector<double> mu(V, 0.0);
    for (uint32_t t : s.tg.weighted)
        for (int c = 0; c < 3; ++c) mu[faces[3 * t + c]] += s.tg.area[t] / 3.0;
    std::vector<double> cmass(s.n_comp, 0.0), wsum(s.n_comp, 0.0);
    for (size_t v = 0; v < V; ++v) cmass[size_t(s.comp[v])] += mu[v];
    s.cw.resize(V);
    for (size_t v = 0; v < V; ++v) {
        s.cw[v] = cmass[size_t(s.comp[v])] <= 0 ? 1.0 : mu[v];
        wsum[size_t(s.comp[v])] += s.cw[v];
    }
    for (size_t v = 0; v < V; ++v) s.cw[v] /= wsum[size_t(s.comp[v])];
    // The reduced system: every part's pin removed.
    s.free_idx.assign(V, -1);
    std::vector<bool> pinned(V, false);
    for (uint32_t p : pin) pinned[p] = true;
    for (size_t v = 0; v < V; ++v)
        if (!pinned[v]) {
            s.free_idx[v] = int(s.free_vertices.size());
            s.free_vertices.push_back(uint32_t(v));
        }
    if (!s.free_vertices.empty()) {
        std::vector<Eigen::Triplet<double>> trip;
        s.tg.laplacian(trip, s.free_idx, faces);
        s.solver.compute(lower_matrix(s.free_vertices.size(), trip));
    }
}

DeformationTransfer::~DeformationTransfer() = default;
DeformationTransfer::DeformationTransfer(DeformationTransfer &&) noexcept = default;
DeformationTransfer &DeformationTransfer::operator=(DeformationTransfer &&) noexcept = default;

void DeformationTransfer::set_source(const Positions &S0) {
    State &s = *s_;
    const size_t V = s.tg.V;
    check_positions(S0, Eigen::Index(V), "the source at rest");
    const SourceRest src = source_inverses(S0, s.F);
    // q_t = Pr_t Q_t^T = Z_t E_P^T + delta PA_t, PA_t = Pr_t Ainv_t, Z_t = PA_t Es_t; so
    // w_t G_t^T q_t adds to row f_c: E_P (w_t Z_t^T g_c) + delta w_t PA_t^T g_c.
    s.H.assign(3 * s.tg.weighted.size(), Vec3::Zero());
    s.b0 = Positions::Zero(Eigen::Index(V), 3);
    for (size_t i = 0; i < s.tg.weighted.size(); ++i) {
        const uint32_t t = s.tg.weighted[i];
        const Mat3 PA = s.tg.Pr[t] * src.Ainv[t];
        const Mat3 Z = PA * src.Es[t];
        const double w = s.tg.w[t];
        for (int c = 0; c < 3; ++c) {
            const Vec3 &g = s.tg.g[3 * t + c];
            s.H[3 * i + c] = w * (Z.transpose() * g);
            s.b0.row(s.F[3 * t + c]) += (src.delta * w * (PA.transpose() * g)).transpose();
        }
    }
    s.offset = Positions::Zero(Eigen::Index(s.n_comp), 3);
    for (size_t v = 0; v < V; ++v)
        s.offset.row(s.comp[v]) += s.cw[v] * (s.K.row(Eigen::Index(v)) - S0.row(Eigen::Index(v)));
    s.has_source = true;
}

Positions DeformationTransfer::apply(const Positions &P) const {
    const State &s = *s_;
    if (!s.has_source) fail(SMSH_ERR_INTERNAL, "DeformationTransfer::apply before set_source");
    const size_t V = s.tg.V;
    check_positions(P, Eigen::Index(V), "the deformed source");
    Positions b = s.b0;
    for (size_t i = 0; i < s.tg.weighted.size(); ++i) {
        const uint32_t *f = &s.F[3 * size_t(s.tg.weighted[i])];
        const Mat3 E = triangle_frame(row(P, f[0]), row(P, f[1]), row(P, f[2]));
        for (int c = 0; c < 3; ++c) b.row(f[c]) += (E * s.H[3 * i + c]).transpose();
    }
    Positions x = Positions::Zero(Eigen::Index(V), 3);
    if (!s.free_vertices.empty()) {
        Positions sol(Eigen::Index(s.free_vertices.size()), 3);
        for (size_t k = 0; k < s.free_vertices.size(); ++k)
            sol.row(Eigen::Index(k)) = b.row(s.free_vertices[k]);
        s.solver.solve(sol);
        for (size_t k = 0; k < s.free_vertices.size(); ++k)
            x.row(s.free_vertices[k]) = sol.row(Eigen::Index(k));
    }
    // Each part translated: cen(x) = cen(P) + cen(K) - cen(S0).
    Positions shift = s.offset;
    for (size_t v = 0; v < V; ++v)
        shift.row(s.comp[v]) += s.cw[v] * (P.row(Eigen::Index(v)) - x.row(Eigen::Index(v)));
    for (size_t v = 0; v < V; ++v) x.row(Eigen::Index(v)) += shift.row(s.comp[v]);
    check_result(x, "the deformation transfer");
    return x;
}

// ------------------------------------------------------------- detail transfer

struct DetailTransfer::State {
    Positions K;
    std::vector<uint32_t> F, kept, Fg;
    Eigen::SparseMatrix<double, Eigen::RowMajor> P;
    std::vector<int64_t> gt;
    bool reimpose = false;
    Target tg;
    Eigen::VectorXd prior;  // pi
    Factor solver;
    bool has_rest = false;
    SourceRest rest;
    Positions KmPR;                // K - P R
    std::vector<uint32_t> reliable, unreliable;  // weighted faces of each kind
    std::vector<Vec3> h;           // per reliable face and corner: w_t Pr_t^T g_c
};

DetailTransfer::DetailTransfer(const Positions &K, const std::vector<uint32_t> &faces,
                               const std::vector<uint32_t> &kept,
                               const std::vector<uint32_t> &ghost_faces, const GhostMap &map,
                               bool reimpose)
    : s_(new State) {
    State &s = *s_;
    check_positions(K, K.rows(), "the detail key-frame");
    const size_t V = size_t(K.rows());
    check_faces(faces, V, "detail transfer");
    const size_t g = kept.size();
    for (size_t i = 0; i < g; ++i)
        if (kept[i] >= V || (i && kept[i] <= kept[i - 1]))
            invalid("ghost vertices must be increasing indices of the full mesh");
    check_faces(ghost_faces, g, "detail transfer (ghost faces)");
    const size_t T = faces.size() / 3, Tg = ghost_faces.size() / 3;
    if (size_t(map.P.rows()) != V || size_t(map.P.cols()) != g || map.gt.size() != T)
        fail(SMSH_ERR_INTERNAL, "the ghost correspondence does not match the meshes");
    for (int64_t x : map.gt)
        if (x < -1 || x >= int64_t(Tg)) fail(SMSH_ERR_INTERNAL, "ghost correspondence face out of range");
    if (!all_finite(map.P.valuePtr(), size_t(map.P.nonZeros())))
        invalid("the ghost prolongation is not finite");
    s.K = K;
    s.F = faces;
    s.kept = kept;
    s.Fg = ghost_faces;
    s.P = map.P;
    s.P.makeCompressed();
    s.gt = map.gt;
    s.reimpose = reimpose;
    s.tg = make_target(K, faces);
    // Prior weights: mu over all faces (dropped ones included), floored.
    std::vector<double> mu(V, 0.0);
    for (size_t t = 0; t < T; ++t)
        for (int c = 0; c < 3; ++c) mu[faces[3 * t + c]] += s.tg.area0[t] / 3.0;
    const double mfloor = 1e-12 * npmax(V ? mean(mu) : 0.0, 1e-300);
    for (double &m : mu) m = npmax(m, mfloor);
    std::vector<int> idx(V);
    std::iota(idx.begin(), idx.end(), 0);
    std::vector<Eigen::Triplet<double>> trip;
    s.tg.laplacian(trip, idx, faces);
    Eigen::SparseMatrix<double> L = lower_matrix(V, trip);
    Eigen::VectorXd d = L.diagonal();
    std::vector<double> ratio;
    for (size_t v = 0; v < V; ++v)
        if (d[Eigen::Index(v)] > 0) ratio.push_back(d[Eigen::Index(v)] / mu[v]);
    double rho = 1.0;
    if (!ratio.empty()) {
        const size_t n = ratio.size(), mid = n / 2;
        std::nth_element(ratio.begin(), ratio.begin() + std::ptrdiff_t(mid), ratio.end());
        rho = ratio[mid];
        if (n % 2 == 0) {
            const double lo = *std::max_element(ratio.begin(), ratio.begin() + std::ptrdiff_t(mid));
            rho = (lo + rho) / 2.0;  // numpy: mean of the two middle values
        }
    }
    s.prior.resize(Eigen::Index(V));
    for (size_t v = 0; v < V; ++v) s.prior[Eigen::Index(v)] = PRIOR * rho * mu[v];
    Eigen::SparseMatrix<double> Pi{Eigen::Index(V), Eigen::Index(V)};
    std::vector<Eigen::Triplet<double>> dtrip;
    for (size_t v = 0; v < V; ++v) dtrip.emplace_back(int(v), int(v), s.prior[Eigen::Index(v)]);
    Pi.setFromTriplets(dtrip.begin(), dtrip.end());
    L = L + Pi;
    L.makeCompressed();
    if (!all_finite(L.valuePtr(), size_t(L.nonZeros())))
        invalid("the transfer's matrix is not finite");
    s.solver.compute(L);
}

DetailTransfer::~DetailTransfer() = default;
DetailTransfer::DetailTransfer(DetailTransfer &&) noexcept = default;
DetailTransfer &DetailTransfer::operator=(DetailTransfer &&) noexcept = default;

void DetailTransfer::set_rest(const Positions &R) {
    State &s = *s_;
    const size_t V = s.tg.V, g = s.kept.size(), Tg = s.Fg.size() / 3;
    check_positions(R, Eigen::Index(g), "the ghost at rest");
    s.rest = source_inverses(R, s.Fg);
    s.KmPR = s.K - Positions(s.P * R);
    // Ghost faces that are slivers at rest; the normals of the ghost at rest.
    std::vector<double> quality(Tg);
    std::vector<Vec3> ng(Tg);
    for (size_t t = 0; t < Tg; ++t) {
        const uint32_t *f = &s.Fg[3 * t];
        const Vec3 a = row(R, f[0]), b = row(R, f[1]), c = row(R, f[2]);
        ng[t] = cross3(b - a, c - a);
        const Vec3 ab = b - a, bc = c - b, ca = a - c;
        const double l2 = npmax(npmax(dot3(ab, ab), dot3(bc, bc)), dot3(ca, ca));
        quality[t] = l2 > 0 ? std::sqrt(dot3(ng[t], ng[t])) / l2 : 0.0;
    }
    s.reliable.clear();
    s.unreliable.clear();
    s.h.clear();
    for (uint32_t t : s.tg.weighted) {
        const int64_t gt = s.gt[t];
        bool bad = gt < 0;
        if (!bad) {
            const uint32_t *f = &s.F[3 * size_t(t)];
            const Vec3 k0 = row(s.K, f[0]);
            const Vec3 nK = cross3(row(s.K, f[1]) - k0, row(s.K, f[2]) - k0);
            bad = quality[size_t(gt)] < MIN_QUALITY || !(dot3(nK, ng[size_t(gt)]) > 0);
        }
        if (bad) {
            s.unreliable.push_back(t);
        } else {
            s.reliable.push_back(t);
            for (int c = 0; c < 3; ++c)
                s.h.push_back(s.tg.w[t] * (s.tg.Pr[t].transpose() * s.tg.g[3 * t + c]));
        }
    }
    (void)V;
    s.has_rest = true;
}

Positions DetailTransfer::apply(const Positions &G) const {
    const State &s = *s_;
    if (!s.has_rest) fail(SMSH_ERR_INTERNAL, "DetailTransfer::apply before set_rest");
    const size_t V = s.tg.V, g = s.kept.size(), Tg = s.Fg.size() / 3;
    check_positions(G, Eigen::Index(g), "the ghost frame");
    // The ghost's deformation gradients Q_g = (E(G on g) Es_g^T + delta I) Ainv_g.
    std::vector<Mat3> Q(Tg);
    for (size_t t = 0; t < Tg; ++t) {
        const uint32_t *f = &s.Fg[3 * t];
        Mat3 B = triangle_frame(row(G, f[0]), row(G, f[1]), row(G, f[2])) *
                 s.rest.Es[t].transpose();
        B.diagonal().array() += s.rest.delta;
        Q[t] = B * s.rest.Ainv[t];
    }
    const Positions x0 = Positions(s.P * G) + s.KmPR;
    Positions b(Eigen::Index(V), 3);
    for (size_t v = 0; v < V; ++v) b.row(Eigen::Index(v)) = s.prior[Eigen::Index(v)] * x0.row(Eigen::Index(v));
    // Reliable faces: w_t G_t^T (Pr_t Q^T) adds Q (w_t Pr_t^T g_c) to row f_c.
    for (size_t i = 0; i < s.reliable.size(); ++i) {
        const uint32_t t = s.reliable[i];
        const Mat3 &Qt = Q[size_t(s.gt[t])];
        for (int c = 0; c < 3; ++c)
            b.row(s.F[3 * size_t(t) + c]) += (Qt * s.h[3 * i + c]).transpose();
    }
    // Unreliable faces: q_t = G_t x0.
    for (uint32_t t : s.unreliable) {
        const uint32_t *f = &s.F[3 * size_t(t)];
        Mat3 q = Mat3::Zero();
        for (int c = 0; c < 3; ++c) q += s.tg.g[3 * t + c] * x0.row(f[c]);
        for (int c = 0; c < 3; ++c)
            b.row(f[c]) += (s.tg.w[t] * (q.transpose() * s.tg.g[3 * t + c])).transpose();
    }
    Positions x = b;
    s.solver.solve(x);
    if (s.reimpose) {
        Positions d(Eigen::Index(g), 3);
        for (size_t i = 0; i < g; ++i) d.row(Eigen::Index(i)) = G.row(Eigen::Index(i)) - x.row(s.kept[i]);
        x += s.P * d;
    }
    check_result(x, "the detail transfer");
    return x;
}

}  // namespace smsh
