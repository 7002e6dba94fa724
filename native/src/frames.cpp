// docs/format.md "Reconstructing a cluster", "Output", "Decoding a ghost stream".
#include "frames.hpp"

#include <algorithm>
#include <atomic>
#include <exception>
#include <thread>
#include <cmath>
#include <string>

#include <Eigen/Dense>


#include "basis.hpp"
#include "coefficients.hpp"
#include "connectivity.hpp"
#include "correspondence.hpp"
#include "keys.hpp"
#include "transfer.hpp"

namespace smsh {

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

const Section *find_section(const Container &c, uint16_t tag, size_t index = 0) {
    for (const Section &s : c.sections)
        if (s.tag == tag && index-- == 0) return &s;
    return nullptr;
}

const Section &need_section(const Container &c, uint16_t tag, size_t index = 0) {
    const Section *s = find_section(c, tag, index);
    if (!s) fail(SMSH_ERR_CORRUPT, std::string("missing ") + tag_name(tag) + " section");
    return *s;
}

std::vector<uint32_t> faces_of(const Section &conn, const Params &p) {
    std::vector<int32_t> F = decode_connectivity(conn.payload, p.vertices, p.faces);
    return std::vector<uint32_t>(F.begin(), F.end());
}

// Vertices on no face, increasing.
std::vector<uint64_t> unused_vertices(const std::vector<uint32_t> &faces, uint64_t V) {
    std::vector<char> used(V, 0);
    for (uint32_t v : faces) used[v] = 1;
    std::vector<uint64_t> out;
    for (uint64_t v = 0; v < V; ++v)
        if (!used[v]) out.push_back(v);
    return out;
}

// ISOLATED decoded in full (docs/format.md "ISOLATED (tag 12)"): indices and the
// aligned positions of every frame (F x k x 3). Checked at parse time already.
void read_isolated_positions(const Section &sec, uint64_t F, std::vector<uint64_t> &idx,
                             std::vector<double> &Y) {
    Reader r(sec.payload, "ISOLATED", sec.offset);
    const uint64_t k = r.varint("isolated vertex count");
    const double step = r.f64("step");
    std::vector<std::vector<int64_t>> b = read_bands(r, {k, F * k * 3});
    idx.resize(k);
    uint64_t sum = 0;
    for (uint64_t i = 0; i < k; ++i) idx[i] = sum += uint64_t(b[0][i]);
    Y.resize(F * k * 3);
    std::vector<int64_t> q(k * 3, 0);
    for (uint64_t f = 0; f < F; ++f)
        for (uint64_t j = 0; j < k * 3; ++j) {
            q[j] += b[1][f * k * 3 + j];
            Y[f * k * 3 + j] = double(q[j]) * step;
        }
}


// Runs a numerical step; its stream defect (CorruptStreamError) is located in `section`
// at `offset`, as the Python decoder's guard locates the errors of a step.
template <class F>
void relocated(const std::string &section, int64_t offset, F &&step) {
    try {
        step();
    } catch (const Error &e) {
        if (e.status != SMSH_ERR_CORRUPT) throw;
        fail(SMSH_ERR_CORRUPT, e.message, section, offset);
    }
}

// One cluster's decoding state: basis, coefficients, factored transfer.
struct ClusterState {
    uint64_t j = 0;
    int tool = SMSH_TOOL_PREDICTIVE;
    std::vector<uint32_t> frames;  // the cluster's frames, time order
    std::vector<uint32_t> coded;   // those with coefficient rows
    Positions K;
    // row-major: a frame's products stream U once each (a column-major U is read
    // three times by each product, or packed whole)
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> U;
    VectorXd m;
    ClusterCoefficients coef;
    std::unique_ptr<DeformationTransfer> dt;
    bool reimpose = false;
    const std::vector<uint8_t> *mask = nullptr;
    uint64_t offset = 0;
    std::string where;

    // X = U C (V x 3), one pass over U.
    template <class Coef>
    void reconstruct(const Coef &C, Positions &X) const {
        X.resize(U.rows(), 3);
        for (Eigen::Index v = 0; v < U.rows(); ++v) X.row(v).noalias() = U.row(v) * C;
    }
    // U^T M X (k x 3), one pass over U.
    Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> project(const Positions &X) const {
        Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> G =
            Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>::Zero(U.cols(), 3);
        for (Eigen::Index v = 0; v < U.rows(); ++v)
            G.noalias() += U.row(v).transpose() * (m[v] * X.row(v));
        return G;
    }

    // Aligned positions of frame f (one of the cluster's frames) into X.
    void frame(uint32_t f, Positions &X) const {
        auto it = std::lower_bound(coded.begin(), coded.end(), f);
        const bool is_coded = it != coded.end() && *it == f;
        const uint64_t V = uint64_t(tool == SMSH_TOOL_VERTEX_PCA ? coef.cols : uint64_t(K.rows()));
        X.resize(Eigen::Index(V), 3);
        if (!is_coded) {  // the key frame
            X = K;
            return;
        }
        const uint64_t t = uint64_t(it - coded.begin());
        const double *row = coef.values.data() + t * coef.cols * 3;
        if (tool == SMSH_TOOL_VERTEX_PCA) {
            X = Eigen::Map<const Positions>(row, Eigen::Index(V), 3);
        } else {
            Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>> C(row, Eigen::Index(coef.cols), 3);
            reconstruct(C, X);
            const bool use = dt && X.allFinite() && (!mask || mask->empty() || (*mask)[t]);
            if (use) {
                X = dt->apply(X);
                if (reimpose) {
                    Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> D = C;
                    D.noalias() -= project(X);
                    Positions Y;
                    reconstruct(D, Y);
                    X += Y;
                }
            }
        }
        if (!X.allFinite())
            fail(SMSH_ERR_CORRUPT, "cluster " + std::to_string(j) + ": the coefficients decode to non-finite positions",
                 "COEFFICIENTS", int64_t(offset));
    }
};

// The frames of a single-resolution stream (of a ghost stream's inner stream).
struct SingleDecoder {
    const Single &s;
    std::vector<uint32_t> faces;
    Motion motion;
    std::vector<Positions> keys;  // per cluster (empty for VERTEX_PCA)
    std::vector<uint64_t> iso_idx;
    std::vector<double> iso_Y;
    TraversalCache traversals;
    MeshTraversal mesh_traversal;
    bool has_mesh_traversal = false;
    std::vector<std::vector<uint32_t>> cluster_frames;
    std::unique_ptr<ClusterState> state;

    explicit SingleDecoder(const Single &single) : s(single) {
        const Params &p = s.params;
        const Container &c = s.container;
        faces = faces_of(need_section(c, TAG_CONNECTIVITY), p);
        // key-frames: one per cluster with a basis, checked all at once (the Python's order)
        const Section &ks = need_section(c, TAG_KEYFRAMES);
        std::vector<uint64_t> keyed;
        for (uint64_t j = 0; j < s.clusters.size(); ++j)
            if (s.clusters[j].tool != SMSH_TOOL_VERTEX_PCA) keyed.push_back(j);
        keys.resize(s.clusters.size());
        if (!keyed.empty()) {
            decode_keyframes_each(ks.payload, faces, p.vertices, int64_t(keyed.size()), ks.offset, "KEYFRAMES",
                                  &traversals, [&](uint32_t i, const double *x) {
                                      keys[keyed[i]] = Eigen::Map<const Positions>(x, Eigen::Index(p.vertices), 3);
                                  });
        } else if (ks.payload.size) {
            fail(SMSH_ERR_CORRUPT, std::to_string(ks.payload.size) + " bytes of key-frames, but no cluster has a key-frame",
                 "KEYFRAMES", int64_t(ks.offset));
        }
        const Section &ms = need_section(c, TAG_MOTION);
        motion = decode_motion(ms.payload, p.frames, ms.offset);
        std::vector<uint64_t> want = unused_vertices(faces, p.vertices);
        const Section *is = find_section(c, TAG_ISOLATED);
        if (is) read_isolated_positions(*is, p.frames, iso_idx, iso_Y);
        if (iso_idx != want)
            fail(SMSH_ERR_CORRUPT, "ISOLATED lists " + std::to_string(iso_idx.size()) + " vertices, the faces leave " +
                                       std::to_string(want.size()) + " unused",
                 "ISOLATED");
        cluster_frames.resize(s.clusters.size());
        for (uint32_t f = 0; f < s.labels.size(); ++f) cluster_frames[s.labels[f]].push_back(f);
    }

    const MeshTraversal &vertex_traversal() {
        if (!has_mesh_traversal) {
            const Traversal &t = traversals.get(1, faces, s.params.vertices);
            mesh_traversal.order = t.order;
            mesh_traversal.indptr = t.indptr;
            mesh_traversal.terms = t.terms;
            has_mesh_traversal = true;
        }
        return mesh_traversal;
    }

    ClusterState &cluster(uint64_t j) {
        if (state && state->j == j) return *state;
        state.reset();  // one cluster's working set at a time
        state = build(j);
        return *state;
    }

    // The state of cluster j (touches nothing of this decoder: threads build several
    // at once; the vertex-domain traversal must have been made first).
    std::unique_ptr<ClusterState> build(uint64_t j) const {
        auto st = std::make_unique<ClusterState>();
        const Cluster &c = s.clusters[j];
        const Section &cs = need_section(s.container, TAG_COEFFICIENTS, j);
        st->j = j;
        st->tool = c.tool;
        st->frames = cluster_frames[j];
        for (uint32_t f : st->frames)
            if (int64_t(f) != c.key_frame) st->coded.push_back(f);
        st->offset = cs.offset;
        st->mask = &c.transfer;
        const std::string where = "COEFFICIENTS (cluster " + std::to_string(j) + ")";
        if (c.tool == SMSH_TOOL_VERTEX_PCA) {
            if (!has_mesh_traversal) fail(SMSH_ERR_INTERNAL, "the vertex-domain traversal was not made");
            st->coef = decode_cluster_coefficients(c, j, cs.payload, cs.offset, nullptr, &mesh_traversal);
        } else {
            const Positions &K = keys[j];
            st->K = K;
            Basis b;
            Eigen::SparseMatrix<double> S;
            relocated(where, int64_t(cs.offset), [&] {
                S = stiffness(K, faces);
                st->m = lumped_mass(K, faces, s.params.mass);
                b = canonical_basis(S, st->m, c.k_requested);
            });
            if (uint64_t(b.U.cols()) != c.k)
                fail(SMSH_ERR_CORRUPT,
                     "cluster " + std::to_string(j) + ": the key-frame's basis has " + std::to_string(b.U.cols()) +
                         " vectors, the stream " + std::to_string(c.k) + " (a key-frame that does not match its coefficients)",
                     "CLUSTERS");
            Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> C_key = b.U.transpose() * (st->m.asDiagonal() * K);
            st->U = b.U;
            b.U.resize(0, 0);
            st->coef = decode_cluster_coefficients(c, j, cs.payload, cs.offset, C_key.data(), nullptr);
            if (!st->coded.empty() && (s.params.decoder & 1)) {
                relocated(where, int64_t(cs.offset), [&] {
                    st->dt = std::make_unique<DeformationTransfer>(K, faces);
                    Positions S0;
                    st->reconstruct(C_key, S0);
                    st->dt->set_source(S0);
                });
                st->reimpose = (s.params.decoder & 2) != 0;
            }
        }
        return st;
    }

    // World positions of frame f (motion, isolated vertices and origin applied).
    void world(uint32_t f, Positions &X) {
        if (s.clusters[s.labels[f]].tool == SMSH_TOOL_VERTEX_PCA) vertex_traversal();
        world(f, X, cluster(s.labels[f]));
    }

    // The same with the cluster's state given (const: safe from several threads).
    void world(uint32_t f, Positions &X, const ClusterState &st) const {
        st.frame(f, X);
        const double *R = motion.R.data() + 9 * size_t(f), *t = motion.t.data() + 3 * size_t(f);
        const double *o = s.params.origin;
        const uint64_t k = iso_idx.size();
        for (uint64_t i = 0; i < k; ++i)
            for (int c = 0; c < 3; ++c) X(Eigen::Index(iso_idx[i]), c) = iso_Y[(f * k + i) * 3 + size_t(c)];
        for (Eigen::Index v = 0; v < X.rows(); ++v) {
            const double x = X(v, 0), y = X(v, 1), z = X(v, 2);
            X(v, 0) = R[0] * x + R[1] * y + R[2] * z + t[0] + o[0];
            X(v, 1) = R[3] * x + R[4] * y + R[5] * z + t[1] + o[1];
            X(v, 2) = R[6] * x + R[7] * y + R[8] * z + t[2] + o[2];
        }
        if (!X.allFinite()) fail(SMSH_ERR_CORRUPT, "the stream decodes to non-finite positions", "MOTION");
    }
};

// A ghost stream: the inner stream's frames carried to the full mesh.
struct GhostDecoder {
    const Ghost &g;
    SingleDecoder inner;
    std::vector<uint32_t> faces, ghost_faces;
    std::vector<Positions> keys;  // the detail key-frames
    int64_t cur = -1;
    std::unique_ptr<DetailTransfer> state;

    GhostDecoder(const Ghost &ghost, const Single &in) : g(ghost), inner(in) {
        faces = faces_of(need_section(g.container, TAG_CONNECTIVITY), g.params);
        ghost_faces = inner.faces;
        const uint64_t V = g.params.vertices;
        keys.resize(g.details.size());
        decode_keyframes_each(g.keyframes, faces, V, int64_t(g.details.size()), g.keyframes_at, "GHOST", nullptr,
                              [&](uint32_t d, const double *x) {
                                  keys[d] = Eigen::Map<const Positions>(x, Eigen::Index(V), 3);
                              });
    }

    // Frame f from its decoded ghost G (g x 3, world positions).
    void world(uint32_t f, const Positions &G, Positions &X) {
        const uint16_t d = g.dlabels[f];
        if (g.details[d] == f) {
            X = keys[d];
            return;
        }
        if (cur != d) {
            state.reset();
            Positions R;
            inner.world(uint32_t(g.details[d]), R);
            relocated("GHOST", -1, [&] {
                GhostMap map = ghost_correspondence(keys[d], faces, g.kept, ghost_faces);
                state = std::make_unique<DetailTransfer>(keys[d], faces, g.kept, ghost_faces, map, (g.flags & 1) != 0);
                state->set_rest(R);
            });
            cur = d;
        }
        X = state->apply(G);
        if (!X.allFinite()) fail(SMSH_ERR_CORRUPT, "the stream decodes to non-finite positions", "GHOST");
    }
};

}  // namespace

struct FrameDecoder::Impl {
    size_t threads = 1;
    std::unique_ptr<SingleDecoder> single;
    std::unique_ptr<GhostDecoder> ghost;
    uint64_t V = 0;
};

FrameDecoder::FrameDecoder(const Single &s, const Ghost *g) : p_(std::make_unique<Impl>()) {
    if (g) {
        p_->ghost = std::make_unique<GhostDecoder>(*g, s);
        p_->V = g->params.vertices;
    } else {
        p_->single = std::make_unique<SingleDecoder>(s);
        p_->V = s.params.vertices;
    }
}

FrameDecoder::~FrameDecoder() = default;

void FrameDecoder::set_threads(size_t n) {
#if defined(__EMSCRIPTEN__) && !defined(__EMSCRIPTEN_PTHREADS__)
    n = 1;  // a WASM build without pthreads cannot start a thread (a Web Worker decodes)
#endif
    p_->threads = std::max<size_t>(1, n);
}

namespace {

// The frames of [first, first + count) grouped by a label, groups in the order of their
// first frame: each cluster's (or detail key-frame's) state is built once per call.
std::vector<std::vector<uint32_t>> groups(uint32_t first, uint32_t count,
                                          const std::vector<uint16_t> &labels) {
    std::vector<int64_t> slot(65536, -1);
    std::vector<std::vector<uint32_t>> out;
    for (uint32_t f = first; f < first + count; ++f) {
        const uint16_t l = labels[f];
        if (slot[l] < 0) {
            slot[l] = int64_t(out.size());
            out.emplace_back();
        }
        out[size_t(slot[l])].push_back(f);
    }
    return out;
}

template <class T>
void put(const Positions &X, T *o) {
    const double *x = X.data();
    for (Eigen::Index q = 0; q < X.size(); ++q) o[q] = T(x[q]);
}

}  // namespace

template <class T>
void FrameDecoder::decode(uint32_t first, uint32_t count, T *out) {
    Positions X;
    const size_t n = size_t(p_->V) * 3;
    if (p_->single) {
        SingleDecoder &d = *p_->single;
        const auto gs = groups(first, count, d.s.labels);
        const size_t threads = std::min<size_t>(gs.size(), p_->threads);
        if (threads <= 1) {
            for (const auto &grp : gs)
                for (uint32_t f : grp) {
                    d.world(f, X);
                    put(X, out + size_t(f - first) * n);
                }
            return;
        }
        // clusters in parallel, each thread one cluster's state at a time
        for (const auto &grp : gs)
            if (d.s.clusters[d.s.labels[grp[0]]].tool == SMSH_TOOL_VERTEX_PCA) d.vertex_traversal();
        d.state.reset();
        std::atomic<size_t> next{0};
        std::vector<std::exception_ptr> errors(gs.size());
        auto work = [&] {
            Positions Y;
            for (size_t i; (i = next++) < gs.size();) {
                try {
                    std::unique_ptr<ClusterState> st = d.build(d.s.labels[gs[i][0]]);
                    for (uint32_t f : gs[i]) {
                        d.world(f, Y, *st);
                        put(Y, out + size_t(f - first) * n);
                    }
                } catch (...) {
                    errors[i] = std::current_exception();
                }
            }
        };
        std::vector<std::thread> pool;
        for (size_t t = 1; t < threads; ++t) pool.emplace_back(work);
        work();
        for (std::thread &t : pool) t.join();
        for (const std::exception_ptr &e : errors)  // the first cluster's defect, as in order
            if (e) std::rethrow_exception(e);
        return;
    }
    GhostDecoder &gd = *p_->ghost;
    SingleDecoder &in = gd.inner;
    const size_t gn = size_t(gd.g.g) * 3;
    // the ghost frames of the range, cluster by cluster of the inner stream
    std::vector<double> G(size_t(count) * gn);
    for (const auto &grp : groups(first, count, in.s.labels))
        for (uint32_t f : grp) {
            in.world(f, X);
            std::copy(X.data(), X.data() + gn, G.data() + size_t(f - first) * gn);
        }
    for (const auto &grp : groups(first, count, gd.g.dlabels))
        for (uint32_t f : grp) {
            gd.world(f, Eigen::Map<const Positions>(G.data() + size_t(f - first) * gn, Eigen::Index(gd.g.g), 3), X);
            put(X, out + size_t(f - first) * n);
        }
}

template void FrameDecoder::decode<double>(uint32_t, uint32_t, double *);
template void FrameDecoder::decode<float>(uint32_t, uint32_t, float *);

}  // namespace smsh
