// docs/format.md "The canonical basis". The pairs are found by one of two solvers, each
// followed by the spec's Rayleigh-Ritz step with the exact S and M:
//  - dense (small problems): LAPACK-style generalised eigen-decomposition of the
//    shift-invert form diag(m) x = theta (S - sigma M) x, well conditioned where masses
//    are tiny;
//  - spectrum slicing (the others): the spectrum is cut at points whose eigenvalue
//    counts are exact by Sylvester's law of inertia (negative pivots of an L D L^T
//    factor of S - x M), each slice solved by shift-invert Lanczos (Spectra) around its
//    middle in the symmetric form M^1/2 (S - sigma M)^-1 M^1/2; a slice that finds fewer
//    pairs than its count (a Krylov method can miss a copy of a repeated eigenvalue) is
//    solved again with the pairs found deflated.
// Both only have to reach the pairs to solver accuracy: steps 5-6 (whole clusters,
// orientation onto the probes) make the result canonical.
#include "basis.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <Spectra/SymEigsSolver.h>

#include "internal.hpp"


namespace smsh {

namespace {

using SpMat = Eigen::SparseMatrix<double>;
using Eigen::MatrixXd;
using Eigen::VectorXd;

constexpr double kClusterRtol = 1e-4;
constexpr uint64_t kDenseMax = 600;  // active vertices solved densely
constexpr int64_t kSlice = 30;       // eigenpairs per slice (by Weyl's law): Lanczos cost ~ K x slice
constexpr double kLanczosTol = 1e-12;

[[noreturn]] void solver_failed(const std::string &what) {
    fail(SMSH_ERR_CORRUPT, "stream decodes to invalid data: eigen-solver: " + what, "KEYFRAMES");
}

uint64_t splitmix64(uint64_t x) {
    uint64_t z = x + 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

// The generalised problem on the active vertices.
struct Problem {
    SpMat S;             // n x n, symmetric
    VectorXd m, sm;      // masses and their square roots
    std::vector<uint64_t> ids;  // each active vertex's index in the mesh
    MatrixXd Z;          // n x nc, exact M-normalised component indicators
    double scale = 1;    // 4 pi / area: the Weyl spacing of the lowest eigenvalues
    Eigen::Index n() const { return S.rows(); }
};

// Labels of the connected components, numbered in the order of their smallest vertex.
std::vector<uint32_t> components(const SpMat &S, uint64_t &count) {
    const Eigen::Index n = S.rows();
    std::vector<uint32_t> parent(static_cast<size_t>(n));
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    };
    for (Eigen::Index c = 0; c < S.outerSize(); ++c)
        for (SpMat::InnerIterator it(S, c); it; ++it)
            if (it.row() != c && it.value() != 0) {
                uint32_t a = find(uint32_t(it.row())), b = find(uint32_t(c));
                if (a != b) parent[std::max(a, b)] = std::min(a, b);  // root = smallest vertex
            }
    std::vector<uint32_t> label(static_cast<size_t>(n)), rank(static_cast<size_t>(n), UINT32_MAX);
    count = 0;
    for (Eigen::Index i = 0; i < n; ++i) {  // roots are met in increasing order
        uint32_t r = find(uint32_t(i));
        if (rank[r] == UINT32_MAX) rank[r] = uint32_t(count++);
        label[size_t(i)] = rank[r];
    }
    return label;
}

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    size_t h = v.size() / 2;
    return v.size() % 2 ? v[h] : 0.5 * (v[h - 1] + v[h]);
}

// Y <- Y - Z Z^T M Y
void deflate(MatrixXd &Y, const MatrixXd &Z, const VectorXd &m) {
    if (Z.cols() == 0 || Y.cols() == 0) return;
    Y.noalias() -= Z * (Z.transpose() * (m.asDiagonal() * Y));
}

// The spec's Rayleigh-Ritz step: pairs of the pencil on span(Y) off span(Z) (and off
// span(prev), whose overlap with Y is at the level of the residuals: one pass).
void rayleigh_ritz(const Problem &p, MatrixXd &Y, const MatrixXd *prev, VectorXd &lam) {
    deflate(Y, p.Z, p.m);
    deflate(Y, p.Z, p.m);
    if (prev && prev->cols()) deflate(Y, *prev, p.m);
    MatrixXd B = Y.transpose() * (p.m.asDiagonal() * Y);
    MatrixXd SY = p.S * Y;
    MatrixXd A = Y.transpose() * SY;
    B = 0.5 * (B + B.transpose()).eval();
    A = 0.5 * (A + A.transpose()).eval();
    Eigen::SelfAdjointEigenSolver<MatrixXd> eb(B);
    if (eb.info() != Eigen::Success) solver_failed("Rayleigh-Ritz did not converge");
    const VectorXd &beta = eb.eigenvalues();
    const double bmax = beta.size() ? beta.maxCoeff() : 0;
    std::vector<Eigen::Index> keep;
    for (Eigen::Index i = 0; i < beta.size(); ++i)
        if (beta[i] > 1e-8 * bmax) keep.push_back(i);
    MatrixXd T(Y.cols(), Eigen::Index(keep.size()));
    for (size_t c = 0; c < keep.size(); ++c)
        T.col(Eigen::Index(c)) = eb.eigenvectors().col(keep[c]) / std::sqrt(beta[keep[c]]);
    MatrixXd A2 = T.transpose() * A * T;
    A2 = 0.5 * (A2 + A2.transpose()).eval();
    Eigen::SelfAdjointEigenSolver<MatrixXd> ea(A2);
    if (ea.info() != Eigen::Success) solver_failed("Rayleigh-Ritz did not converge");
    lam = ea.eigenvalues();
    Y = (Y * (T * ea.eigenvectors())).eval();
}

// ------------------------------------------------------------------ dense solver

// All positive pairs up to `nev` (ascending), refined.
void solve_dense(const Problem &p, Eigen::Index nev, VectorXd &lam, MatrixXd &Y) {
    const Eigen::Index n = p.n(), c = p.Z.cols();
    const double sigma = -1e-2 * p.scale;
    MatrixXd B = MatrixXd(p.S);
    B.diagonal() -= sigma * p.m;
    B = 0.5 * (B + B.transpose()).eval();
    MatrixXd A = p.m.asDiagonal();
    Eigen::GeneralizedSelfAdjointEigenSolver<MatrixXd> es(A, B, Eigen::ComputeEigenvectors | Eigen::Ax_lBx);
    if (es.info() != Eigen::Success) solver_failed("the dense eigen-decomposition failed");
    const Eigen::Index want = std::min(n, nev + c);
    // theta ascending: the largest theta are the smallest lambda
    Y = es.eigenvectors().rightCols(want).rowwise().reverse();
    rayleigh_ritz(p, Y, nullptr, lam);
}

// ------------------------------------------------------------------ slicing

using Factor = Eigen::SimplicialLDLT<SpMat, Eigen::Lower, Eigen::AMDOrdering<int>>;

// S - y M for many shifts y: one pattern, one symbolic analysis.
class Pencil {
  public:
    explicit Pencil(const Problem &p) : p_(p) {
        std::vector<Eigen::Triplet<double>> t;
        t.reserve(size_t(p.S.nonZeros() + p.n()));
        for (Eigen::Index c = 0; c < p.S.outerSize(); ++c)
            for (SpMat::InnerIterator it(p.S, c); it; ++it) t.emplace_back(it.row(), c, it.value());
        for (Eigen::Index i = 0; i < p.n(); ++i) t.emplace_back(i, i, 0.0);
        A_.resize(p.n(), p.n());
        A_.setFromTriplets(t.begin(), t.end());
        A_.makeCompressed();
        count_.analyzePattern(A_);  // one fill-reducing ordering for every shift
        solve_.analyzePattern(A_);
        diag_pos_.resize(size_t(p.n()));
        diag_.resize(p.n());
        for (Eigen::Index c = 0; c < A_.outerSize(); ++c)
            for (SpMat::InnerIterator it(A_, c); it; ++it)
                if (it.row() == c) {
                    diag_pos_[size_t(c)] = Eigen::Index(&it.value() - A_.valuePtr());
                    diag_[c] = it.value();
                }
        norm_ = 0;
        for (Eigen::Index c = 0; c < A_.outerSize(); ++c) {
            double s = 0;
            for (SpMat::InnerIterator it(A_, c); it; ++it) s += std::abs(it.value());
            norm_ = std::max(norm_, s);
        }
    }

    // Factor S - y M into f (moving y off an eigenvalue where the factor is singular or
    // unstable); returns the number of negative pivots: the eigenvalues below y.
    int64_t factor(double &y, Factor &f) {
        for (int attempt = 0; attempt < 6; ++attempt) {
            for (Eigen::Index i = 0; i < p_.n(); ++i) A_.valuePtr()[diag_pos_[size_t(i)]] = diag_[i] - y * p_.m[i];
            f.factorize(A_);
            if (f.info() == Eigen::Success && stable(f, y)) {
                int64_t neg = 0;
                const VectorXd &D = f.vectorD();
                for (Eigen::Index i = 0; i < D.size(); ++i) neg += D[i] < 0;
                return neg;
            }
            y += (1e-7 + 1e-4 * attempt) * std::max(std::abs(y), p_.scale);
        }
        solver_failed("could not factor S - y M near y = " + std::to_string(y));
    }

    int64_t count(double &y) { return factor(y, count_); }
    // The factor of a slice's shift (its pattern analysed once, as the count's).
    int64_t solve_factor(double &y) { return factor(y, solve_); }
    const Factor &solver() const { return solve_; }

  private:
    bool stable(const Factor &f, double y) const {
        const Eigen::Index n = p_.n();
        VectorXd b(n);
        for (Eigen::Index i = 0; i < n; ++i) b[i] = std::cos(double(i));
        VectorXd x = f.solve(b);
        if (!x.allFinite()) return false;
        VectorXd r = A_.selfadjointView<Eigen::Lower>() * x - b;
        const double anorm = norm_ + std::abs(y) * p_.m.maxCoeff();
        return r.cwiseAbs().maxCoeff() <= 1e-10 * (anorm * x.cwiseAbs().maxCoeff() + 1.0);
    }

    const Problem &p_;
    SpMat A_;
    std::vector<Eigen::Index> diag_pos_;
    VectorXd diag_;
    double norm_ = 0;
    Factor count_, solve_;
};

// y -> M^1/2 (S - sigma M)^-1 M^1/2 y, restricted to the complement of span(Q)
// (orthonormal columns in the symmetric form).
struct SliceOp {
    using Scalar = double;
    const Factor *f;
    const VectorXd *sm;
    const MatrixXd *Q;
    Eigen::Index n;
    Eigen::Index rows() const { return n; }
    Eigen::Index cols() const { return n; }
    void perform_op(const double *x, double *y) const {
        Eigen::Map<const VectorXd> in(x, n);
        VectorXd t = in;
        if (Q->cols()) t.noalias() -= *Q * (Q->transpose() * t);
        t.array() *= sm->array();
        VectorXd s = f->solve(t);
        s.array() *= sm->array();
        if (Q->cols()) s.noalias() -= *Q * (Q->transpose() * s);
        Eigen::Map<VectorXd>(y, n) = s;
    }
};

class Slicer {
  public:
    explicit Slicer(const Problem &p) : p_(p), pencil_(p) {}

    // Positive pairs found so far (ascending, refined), at least `needed` of them when
    // the problem has them.
    void extend(int64_t needed) {
        const int64_t nc = p_.Z.cols(), room = p_.n() - nc;
        needed = std::min(needed, room);
        while (int64_t(lam_.size()) < needed) next_slice();
    }

    const std::vector<double> &lam() const { return lam_; }
    const std::vector<MatrixXd> &blocks() const { return blocks_; }

  private:
    void next_slice() {
        const int64_t nc = p_.Z.cols();
        const int64_t found = int64_t(lam_.size());
        double width;
        if (found > 0 && a_ > 0) width = double(kSlice) * a_ / double(std::max<int64_t>(found, kSlice / 2));
        else width = double(kSlice) * p_.scale;
        double b = a_ + width;
        int64_t Nb = pencil_.count(b);
        for (int i = 0; i < 60 && Nb - Na_ > 2 * kSlice; ++i) {
            b = 0.5 * (a_ + b);
            Nb = pencil_.count(b);
        }
        for (int i = 0; i < 200 && Nb == Na_; ++i) {  // an empty slice: widen
            b = a_ + 2 * (b - a_);
            Nb = pencil_.count(b);
        }
        if (Nb == Na_) solver_failed("no eigenvalue above " + std::to_string(a_));
        const bool first = found == 0;
        double sigma = 0.5 * (a_ + b);
        pencil_.solve_factor(sigma);
        const Factor &f = pencil_.solver();
        // the pairs in [a, b): Nb - Na of them (the first slice: above the null space)
        int64_t cnt = Nb - (first ? nc : Na_);
        VectorXd lam;
        MatrixXd X;  // x-space vectors
        MatrixXd base(p_.n(), 0);
        if (first && nc) base = p_.sm.asDiagonal() * p_.Z;
        MatrixXd Q = base;
        pool_lam_.clear();
        pool_vec_.clear();
        std::vector<double> got_lam;
        std::vector<VectorXd> got_vec;
        for (int round = 0; round < 6; ++round) {
            const int64_t missing = cnt - int64_t(got_lam.size());
            run(f, sigma, 0.5 * (b - a_), Q, missing, got_lam, got_vec);
            // keep those in [a, b)
            select(first, b, got_lam, got_vec);
            // an eigenvalue at the cut (to rounding): move the cut inside, recount
            for (int i = 0; i < 20 && near_cut(b); ++i) {
                b -= 0.03 * (b - a_);
                Nb = pencil_.count(b);
                cnt = Nb - (first ? nc : Na_);
                select(first, b, got_lam, got_vec);
            }
            if (int64_t(got_lam.size()) == cnt) break;
            if (int64_t(got_lam.size()) > cnt)
                solver_failed("a slice found more eigenvalues than counted");
            // missing copies of a repeated eigenvalue: deflate what was found, look again
            MatrixXd all(p_.n(), base.cols() + Eigen::Index(got_vec.size()));
            all.leftCols(base.cols()) = base;
            for (size_t c = 0; c < got_vec.size(); ++c)
                all.col(base.cols() + Eigen::Index(c)) = p_.sm.cwiseProduct(got_vec[c]);
            Eigen::HouseholderQR<MatrixXd> qr(all);
            Q = qr.householderQ() * MatrixXd::Identity(p_.n(), all.cols());
        }
        if (int64_t(got_lam.size()) != cnt)
            solver_failed("a slice stays incomplete: " + std::to_string(got_lam.size()) + " of " +
                          std::to_string(cnt) + " eigenpairs");
        X.resize(p_.n(), Eigen::Index(got_vec.size()));
        for (size_t c = 0; c < got_vec.size(); ++c) X.col(Eigen::Index(c)) = got_vec[c];
        rayleigh_ritz(p_, X, blocks_.empty() ? nullptr : &blocks_.back(), lam);
        if (lam.size() != X.cols() || lam.size() != cnt) solver_failed("a slice lost vectors in Rayleigh-Ritz");
        for (Eigen::Index i = 0; i < lam.size(); ++i) lam_.push_back(lam[i]);
        blocks_.push_back(std::move(X));
        a_ = b;
        Na_ = Nb;
    }

    bool near_cut(double b) const {
        for (double l : all_lam_)
            if (std::abs(l - b) <= 1e-8 * std::abs(b)) return true;
        return false;
    }

    void select(bool first, double b, std::vector<double> &lam, std::vector<VectorXd> &vec) {
        std::vector<double> l2;
        std::vector<VectorXd> v2;
        for (size_t i = 0; i < lam.size(); ++i)
            if ((first || lam[i] >= a_) && lam[i] < b) {
                l2.push_back(lam[i]);
                v2.push_back(std::move(vec[i]));
            }
        // the others stay in pool_ for a recount after the cut moves
        for (size_t i = 0; i < lam.size(); ++i)
            if (!((first || lam[i] >= a_) && lam[i] < b) && vec[i].size()) {
                pool_lam_.push_back(lam[i]);
                pool_vec_.push_back(std::move(vec[i]));
            }
        // pool pairs back inside the (moved) cut
        std::vector<double> pl;
        std::vector<VectorXd> pv;
        for (size_t i = 0; i < pool_lam_.size(); ++i) {
            if ((first || pool_lam_[i] >= a_) && pool_lam_[i] < b) {
                l2.push_back(pool_lam_[i]);
                v2.push_back(std::move(pool_vec_[i]));
            } else {
                pl.push_back(pool_lam_[i]);
                pv.push_back(std::move(pool_vec_[i]));
            }
        }
        pool_lam_ = std::move(pl);
        pool_vec_ = std::move(pv);
        lam = std::move(l2);
        vec = std::move(v2);
    }

    // Shift-invert Lanczos with full re-orthogonalisation (two classical Gram-Schmidt
    // passes) and no restart: grows the Krylov space until every Ritz value in the
    // window |lambda - sigma| < half (|theta| > 1 / half) has converged, `want` of them,
    // and a converged one lies beyond (the window is seen whole). Appends the converged
    // pairs; false when the space reached its cap first (then Spectra runs instead).
    bool lanczos(const Factor &f, double sigma, double half, const MatrixXd &Q, int64_t want,
                 std::vector<double> &lam, std::vector<VectorXd> &vec) {
        const Eigen::Index n = p_.n(), room = n - Q.cols();
        const Eigen::Index maxdim = std::min<Eigen::Index>(room - 1, 5 * Eigen::Index(want) + 40);
        if (maxdim < Eigen::Index(want) + 2) return false;
        SliceOp op{&f, &p_.sm, &Q, n};
        MatrixXd B(n, maxdim + 1);
        VectorXd alpha(maxdim), beta(maxdim), w(n), c(maxdim + 1);
        auto fresh = [&](Eigen::Index k, uint64_t salt) {  // a start or restart vector
            VectorXd v(n);
            for (Eigen::Index i = 0; i < n; ++i) v[i] = probe(p_.ids[size_t(i)], 0) + 0.5 * probe(p_.ids[size_t(i)], 1 + salt);
            for (int pass = 0; pass < 2; ++pass) {
                if (Q.cols()) v.noalias() -= Q * (Q.transpose() * v);
                if (k) v.noalias() -= B.leftCols(k) * (B.leftCols(k).transpose() * v);
            }
            const double r = v.norm();
            if (!(r > 0)) solver_failed("the Krylov space exhausted the problem");
            return VectorXd(v / r);
        };
        B.col(0) = fresh(0, uint64_t(seed_++));
        const double theta_min = 1.0 / half;
        Eigen::Index next = std::max<Eigen::Index>(Eigen::Index(1.5 * double(want)), 8);
        for (Eigen::Index k = 0; k < maxdim; ++k) {
            op.perform_op(B.col(k).data(), w.data());
            const double n0 = w.norm();
            // classical Gram-Schmidt against the whole basis, a second pass when the
            // first cancelled much (DGKS: |w| < |w0| / sqrt 2)
            c.head(k + 1).noalias() = B.leftCols(k + 1).transpose() * w;
            w.noalias() -= B.leftCols(k + 1) * c.head(k + 1);
            alpha[k] = c[k];
            double r = w.norm();
            if (r < 0.7071 * n0) {
                c.head(k + 1).noalias() = B.leftCols(k + 1).transpose() * w;
                w.noalias() -= B.leftCols(k + 1) * c.head(k + 1);
                alpha[k] += c[k];
                r = w.norm();
            }
            if (r <= 1e-10 * n0) {  // an invariant subspace: go on from a fresh direction
                B.col(k + 1) = fresh(k + 1, uint64_t(seed_++) + 1000);
                r = 0;
            } else {
                B.col(k + 1) = w / r;
            }
            beta[k] = r;
            if (k + 1 < next && k + 1 < maxdim) continue;
            const Eigen::Index m = k + 1;
            Eigen::SelfAdjointEigenSolver<MatrixXd> es;
            es.computeFromTridiagonal(alpha.head(m), beta.head(m - 1), Eigen::ComputeEigenvectors);
            if (es.info() != Eigen::Success) return false;
            const VectorXd &th = es.eigenvalues();
            int64_t inside = 0, unconverged = 0;
            bool beyond = false;
            std::vector<Eigen::Index> good;
            for (Eigen::Index i = 0; i < m; ++i) {
                const bool conv = std::abs(r * es.eigenvectors()(m - 1, i)) <= kLanczosTol * std::abs(th[i]);
                const bool in = std::abs(th[i]) > theta_min;
                if (conv) good.push_back(i);
                if (in) (conv ? inside : unconverged) += 1;
                if (conv && !in && th[i] != 0) beyond = true;
            }
            if (inside >= want && unconverged == 0 && beyond) {
                MatrixXd X = B.leftCols(m) * es.eigenvectors()(Eigen::all, good);
                all_lam_.clear();
                for (size_t q = 0; q < good.size(); ++q) {
                    const double l = sigma + 1.0 / th[good[q]];
                    all_lam_.push_back(l);
                    lam.push_back(l);
                    vec.push_back(X.col(Eigen::Index(q)).cwiseQuotient(p_.sm));
                }
                return true;
            }
            next = m + std::max<Eigen::Index>(4, Eigen::Index(want) / 8);
        }
        return false;
    }

    // One run for `want` pairs nearest sigma (window half-width `half`); appends the
    // converged pairs.
    void run(const Factor &f, double sigma, double half, const MatrixXd &Q, int64_t want,
             std::vector<double> &lam, std::vector<VectorXd> &vec) {
        const Eigen::Index n = p_.n();
        const Eigen::Index room = n - Q.cols();
        if (want <= 0) return;
        if (lanczos(f, sigma, half, Q, want, lam, vec)) return;
        Eigen::Index nev = Eigen::Index(want + std::max<int64_t>(8, want / 4));
        nev = std::min(nev, room - 2);
        if (nev < want) solver_failed("the problem is too small for a Lanczos run");
        Eigen::Index ncv = std::min<Eigen::Index>(room, std::max<Eigen::Index>(2 * nev + 1, nev + 20));
        SliceOp op{&f, &p_.sm, &Q, n};
        VectorXd v0(n);
        for (Eigen::Index i = 0; i < n; ++i) v0[i] = probe(p_.ids[size_t(i)], 0) + 0.5 * probe(p_.ids[size_t(i)], 1 + seed_);
        ++seed_;
        if (Q.cols()) v0 -= Q * (Q.transpose() * v0);
        Spectra::SymEigsSolver<SliceOp> eigs(op, nev, ncv);
        eigs.init(v0.data());
        eigs.compute(Spectra::SortRule::LargestMagn, 1000, kLanczosTol, Spectra::SortRule::LargestAlge);
        VectorXd theta = eigs.eigenvalues();
        MatrixXd Yv = eigs.eigenvectors();
        all_lam_.clear();
        for (Eigen::Index i = 0; i < theta.size(); ++i) {
            if (theta[i] == 0) continue;
            const double l = sigma + 1.0 / theta[i];
            all_lam_.push_back(l);
            lam.push_back(l);
            vec.push_back(Yv.col(i).cwiseQuotient(p_.sm));
        }
    }

    const Problem &p_;
    Pencil pencil_;
    double a_ = 0;
    int64_t Na_ = 0;
    int seed_ = 0;
    std::vector<double> lam_;
    std::vector<MatrixXd> blocks_;
    std::vector<double> all_lam_, pool_lam_;
    std::vector<VectorXd> pool_vec_;
};

// Cluster bounds of ascending positive eigenvalues: starts of the clusters, then size.
std::vector<Eigen::Index> cluster_bounds(const std::vector<double> &lam, double atol) {
    std::vector<Eigen::Index> b{0};
    for (size_t j = 0; j + 1 < lam.size(); ++j)
        if (lam[j + 1] - lam[j] > kClusterRtol * std::abs(lam[j + 1]) + atol) b.push_back(Eigen::Index(j + 1));
    b.push_back(Eigen::Index(lam.size()));
    return b;
}

// The end e of the cluster that holds pair kp (1-based), given the bounds.
Eigen::Index cluster_end(const std::vector<Eigen::Index> &bounds, int64_t kp) {
    if (kp == 0) return 0;
    for (Eigen::Index b : bounds)
        if (b >= kp) return b;
    return bounds.back();
}

}  // namespace

double probe(uint64_t v, uint64_t j) {
    static const uint64_t key = splitmix64(0x5EC70A11ull);
    const uint64_t h = splitmix64(splitmix64((v << 24) | j) ^ key);
    return double(h >> 11) * 0x1p-52 - 1.0;
}

Basis canonical_basis(const SpMat &S_all, const VectorXd &m_all, uint64_t k_requested) {
    const Eigen::Index V = S_all.rows();
    if (S_all.cols() != V || m_all.size() != V) fail(SMSH_ERR_INTERNAL, "canonical_basis: sizes differ");
    // 1. active vertices
    std::vector<char> active(size_t(V), 0);
    for (Eigen::Index c = 0; c < S_all.outerSize(); ++c)
        for (SpMat::InnerIterator it(S_all, c); it; ++it)
            if (it.value() != 0) active[size_t(it.row())] = 1;
    Problem p;
    std::vector<int64_t> where(size_t(V), -1);
    for (Eigen::Index i = 0; i < V; ++i)
        if (active[size_t(i)]) {
            where[size_t(i)] = int64_t(p.ids.size());
            p.ids.push_back(uint64_t(i));
        }
    const Eigen::Index n = Eigen::Index(p.ids.size());
    if (n == 0) fail(SMSH_ERR_CORRUPT, "stream decodes to invalid data: the key-frame has no triangle of positive extent: no basis", "KEYFRAMES");
    {
        std::vector<Eigen::Triplet<double>> t;
        t.reserve(size_t(S_all.nonZeros()));
        for (Eigen::Index c = 0; c < S_all.outerSize(); ++c)
            for (SpMat::InnerIterator it(S_all, c); it; ++it)
                if (it.value() != 0) t.emplace_back(Eigen::Index(where[size_t(it.row())]), Eigen::Index(where[size_t(c)]), it.value());
        p.S.resize(n, n);
        p.S.setFromTriplets(t.begin(), t.end());
        p.S.makeCompressed();
    }
    p.m.resize(n);
    for (Eigen::Index i = 0; i < n; ++i) p.m[i] = m_all[Eigen::Index(p.ids[size_t(i)])];
    if (!(p.m.array() > 0).all() || !p.m.allFinite()) fail(SMSH_ERR_CORRUPT, "stream decodes to invalid data: masses are not positive", "KEYFRAMES");
    p.sm = p.m.cwiseSqrt();
    p.scale = 4.0 * M_PI / p.m.sum();
    // 2. components and the null block
    uint64_t nc = 0;
    std::vector<uint32_t> lab = components(p.S, nc);
    {
        std::vector<double> mass(nc, 0.0);
        for (Eigen::Index i = 0; i < n; ++i) mass[lab[size_t(i)]] += p.m[i];
        p.Z = MatrixXd::Zero(n, Eigen::Index(nc));
        for (Eigen::Index i = 0; i < n; ++i) p.Z(i, lab[size_t(i)]) = 1.0 / std::sqrt(mass[lab[size_t(i)]]);
    }
    // 3. size
    const int64_t kr = int64_t(std::min<uint64_t>(k_requested, uint64_t(n)));
    const int64_t kp = std::max<int64_t>(kr - int64_t(nc), 0);
    const int64_t room = n - int64_t(nc);
    std::vector<double> diag_ratio(static_cast<size_t>(n));
    for (Eigen::Index i = 0; i < n; ++i) diag_ratio[size_t(i)] = p.S.coeff(i, i) / p.m[i];
    const double atol = 64 * 0x1p-52 * median(diag_ratio);
    // 4-5. pairs and whole clusters
    std::vector<double> lam;
    MatrixXd Phi(n, 0);
    Eigen::Index e = 0;
    std::vector<Eigen::Index> bounds{0};
    if (kp > 0) {
        int64_t pad = 6 + kr / 50;
        const bool dense = uint64_t(n) <= kDenseMax || 2 * (kp + pad) + 1 + int64_t(nc) >= n;
        if (dense) {
            VectorXd l;
            solve_dense(p, Eigen::Index(room), l, Phi);
            lam.assign(l.data(), l.data() + l.size());
            if (int64_t(lam.size()) != room) solver_failed("the dense solve lost pairs");
        } else {
            Slicer sl(p);
            while (true) {
                sl.extend(kp + pad);
                bounds = cluster_bounds(sl.lam(), atol);
                e = cluster_end(bounds, kp);
                if (e < Eigen::Index(sl.lam().size()) || int64_t(sl.lam().size()) >= room) break;
                pad *= 2;
            }
            lam = sl.lam();
            Phi.resize(n, Eigen::Index(lam.size()));
            Eigen::Index col = 0;
            for (const MatrixXd &b : sl.blocks()) {
                Phi.middleCols(col, b.cols()) = b;
                col += b.cols();
            }
            // slices are ordered; the refinement can swap neighbours by ~1e-14
            std::vector<Eigen::Index> order(lam.size());
            std::iota(order.begin(), order.end(), 0);
            std::stable_sort(order.begin(), order.end(), [&](Eigen::Index a, Eigen::Index b) { return lam[size_t(a)] < lam[size_t(b)]; });
            bool sorted = true;
            for (size_t i = 0; i < order.size(); ++i) sorted &= order[i] == Eigen::Index(i);
            if (!sorted) {
                MatrixXd P2(n, Phi.cols());
                std::vector<double> l2(lam.size());
                for (size_t i = 0; i < order.size(); ++i) {
                    P2.col(Eigen::Index(i)) = Phi.col(order[i]);
                    l2[i] = lam[size_t(order[i])];
                }
                Phi = std::move(P2);
                lam = std::move(l2);
            }
        }
        bounds = cluster_bounds(lam, atol);
        e = cluster_end(bounds, kp);
        for (double l : lam)
            if (!(l > 0) || !std::isfinite(l)) { solver_failed("a positive eigenvalue is not positive"); }
    }
    // 6. orientation
    Basis out;
    out.components = nc;
    out.margin = INFINITY;
    const Eigen::Index k = Eigen::Index(nc) + e;
    out.U = MatrixXd::Zero(V, k);
    out.evals = VectorXd::Zero(k);
    if (e > 0) {
        Eigen::Index dmax = 1;
        for (size_t i = 0; i + 1 < bounds.size() && bounds[i] < e; ++i) dmax = std::max(dmax, bounds[i + 1] - bounds[i]);
        MatrixXd MP(n, dmax);
        for (Eigen::Index i = 0; i < n; ++i)
            for (Eigen::Index j = 0; j < dmax; ++j) MP(i, j) = p.m[i] * probe(p.ids[size_t(i)], uint64_t(j));
        for (size_t ci = 0; ci + 1 < bounds.size() && bounds[ci] < e; ++ci) {
            const Eigen::Index s = bounds[ci], d = bounds[ci + 1] - s;
            auto blk = Phi.middleCols(s, d);
            VectorXd scale2(d);
            for (Eigen::Index j = 0; j < d; ++j) scale2[j] = (blk.col(j).array().square() * p.m.array().square() / 3.0).sum();
            if (d == 1) {
                const double b = MP.col(0).dot(blk.col(0));
                if (b < 0) blk.col(0) *= -1.0;
                out.margin = std::min(out.margin, std::abs(b) / std::sqrt(scale2[0]));
            } else {
                MatrixXd B = blk.transpose() * MP.leftCols(d);
                Eigen::JacobiSVD<MatrixXd> svd(B, Eigen::ComputeFullU | Eigen::ComputeFullV);
                out.margin = std::min(out.margin, svd.singularValues()[d - 1] / std::sqrt(scale2.mean()));
                MatrixXd R = svd.matrixU() * svd.matrixV().transpose();
                blk = (blk * R).eval();
            }
        }
    }
    // 7. result
    for (Eigen::Index i = 0; i < n; ++i) {
        const Eigen::Index r = Eigen::Index(p.ids[size_t(i)]);
        out.U.row(r).head(Eigen::Index(nc)) = p.Z.row(i);
        if (e) out.U.row(r).segment(Eigen::Index(nc), e) = Phi.row(i).head(e);
    }
    for (Eigen::Index j = 0; j < e; ++j) out.evals[Eigen::Index(nc) + j] = lam[size_t(j)];
    return out;
}

}  // namespace smsh
