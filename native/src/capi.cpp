// The C API (include/smsh.h): every entry point catches what the C++ below throws.
#include <cstring>
#include <new>

#include "internal.hpp"
#include "connectivity.hpp"  // slice: CONNECTIVITY (n-conn)
#include "keys.hpp"  // n-keys
#include "frames.hpp"  // vertex positions (lead)
#include <memory>
#include <thread>

struct smsh_stream {
    std::vector<uint8_t> bytes;
    bool ghost = false;
    smsh::Single single;  // a ghost stream's inner stream
    smsh::Ghost g;
    std::vector<std::pair<std::string, uint64_t>> budget;
    smsh_cost cost{};
    std::unique_ptr<smsh::FrameDecoder> frames;  // built at the first frame decode, kept
    size_t threads = 1;
};

namespace {
thread_local smsh_status t_status = SMSH_OK;
thread_local std::string t_message;

smsh_status set_error(smsh_status s, const std::string &message) {
    t_status = s;
    t_message = message;
    // one line: a message never spans lines
    for (char &c : t_message)
        if (c == '\n' || c == '\r') c = ' ';
    return s;
}

template <class F>
smsh_status guarded(F &&f) {
    try {
        f();
        return SMSH_OK;
    } catch (const smsh::Error &e) {
        return set_error(e.status, e.message);
    } catch (const std::bad_alloc &) {
        return set_error(SMSH_ERR_OUT_OF_MEMORY, "out of memory");
    } catch (const std::exception &e) {
        return set_error(SMSH_ERR_INTERNAL, std::string("internal error: ") + e.what());
    } catch (...) {
        return set_error(SMSH_ERR_INTERNAL, "internal error");
    }
}

smsh_limits defaults() {
    smsh_limits l;
    smsh_limits_default(&l);
    return l;
}

smsh_cost to_c(const smsh::Cost &c) {
    return {c.vertices, c.faces, c.clusters, c.frames, c.max_bases, c.vertices_x_bases,
            c.frames_x_vertices, c.memory_bytes, c.workers, c.memory_per_worker};
}

void account(smsh_stream &s) {
    uint64_t total = s.bytes.size(), sum = 0;
    if (!s.ghost) {
        for (auto &e : s.single.sizes) {
            s.budget.push_back(e);
            sum += e.second;
        }
        s.cost = to_c(smsh::decode_cost(s.single, false));
    } else {
        uint64_t ghost = 0;
        for (auto &e : s.g.sizes) {
            sum += e.second;
            if (e.first == "GHOST") ghost = e.second;
            else s.budget.push_back(e);
        }
        s.budget.emplace_back("GHOST", ghost - s.g.inner.size - s.g.keyframes.size);
        s.budget.emplace_back("DETAIL_KEYFRAMES", s.g.keyframes.size);
        uint64_t inner_sum = 0;
        for (auto &e : s.single.sizes) {
            s.budget.emplace_back("inner " + e.first, e.second);
            inner_sum += e.second;
        }
        s.budget.emplace_back("inner container", s.g.inner.size - inner_sum);
        smsh::Cost c = smsh::decode_cost(s.single, false);
        const smsh::Params &p = s.g.params;
        c.vertices = p.vertices;
        c.faces = p.faces;
        c.frames_x_vertices = p.frames * p.vertices;
        c.memory_bytes += smsh::ghost_memory(p.vertices, p.frames, 1);
        s.cost = to_c(c);
    }
    s.budget.emplace_back("container", total - sum);
}

void open_stream(smsh_stream &s, const smsh_limits &lim) {
    smsh::Bytes data{s.bytes.data(), s.bytes.size()};
    smsh::Container c = smsh::read_container(data);
    s.ghost = smsh::has_ghost_section(c);
    if (!s.ghost) {
        s.single = smsh::parse_single(data, std::move(c));
    } else {
        s.g = smsh::parse_ghost(data, std::move(c));
        try {
            s.single = smsh::parse_single(s.g.inner, smsh::read_container(s.g.inner));
        } catch (const smsh::Error &e) {
            smsh::fail(e.status, "inner stream: " + e.message, "GHOST", int64_t(s.g.inner_at));
        }
        const smsh::Params &ip = s.single.params;
        if (ip.frames != s.g.params.frames || ip.vertices != s.g.g)
            smsh::fail(SMSH_ERR_CORRUPT,
                       "the inner stream has " + std::to_string(ip.frames) + " frames of " +
                           std::to_string(ip.vertices) + " vertices, the ghost " +
                           std::to_string(s.g.params.frames) + " of " + std::to_string(s.g.g),
                       "GHOST", int64_t(s.g.inner_at));
    }
    account(s);
    // the limits of opening it (one frame at a time, one cluster), before anything
    // expensive: the Python Decoder's check when it is created
    if (s.ghost) smsh::check_ghost_limits(s.g.params.vertices, 1, lim, 1);
    smsh::check_limits(s.single, lim, true);
}
}  // namespace

extern "C" {

const char *smsh_status_name(smsh_status s) {
    switch (s) {
        case SMSH_OK: return "OK";
        case SMSH_ERR_TRUNCATED: return "TruncatedStreamError";
        case SMSH_ERR_BAD_MAGIC: return "BadMagicError";
        case SMSH_ERR_UNSUPPORTED_VERSION: return "UnsupportedVersionError";
        case SMSH_ERR_CHECKSUM: return "ChecksumError";
        case SMSH_ERR_CORRUPT: return "CorruptStreamError";
        case SMSH_ERR_TRAILING_BYTES: return "TrailingBytesError";
        case SMSH_ERR_DECODE_LIMIT: return "DecodeLimitError";
        case SMSH_ERR_INVALID_ARGUMENT: return "UsageError";
        case SMSH_ERR_OUT_OF_MEMORY: return "MemoryError";
        case SMSH_ERR_INTERNAL: return "InternalError";
    }
    return "InternalError";
}

int smsh_status_exit_code(smsh_status s) {
    switch (s) {
        case SMSH_OK: return 0;
        case SMSH_ERR_TRUNCATED:
        case SMSH_ERR_BAD_MAGIC:
        case SMSH_ERR_UNSUPPORTED_VERSION:
        case SMSH_ERR_CHECKSUM:
        case SMSH_ERR_CORRUPT:
        case SMSH_ERR_TRAILING_BYTES: return 4;
        case SMSH_ERR_DECODE_LIMIT: return 6;
        case SMSH_ERR_INVALID_ARGUMENT: return 2;
        default: return 1;
    }
}

smsh_status smsh_last_error(void) { return t_status; }
const char *smsh_last_error_message(void) { return t_message.c_str(); }

void smsh_limits_default(smsh_limits *l) {
    if (!l) return;
    l->max_vertices = uint64_t(1) << 22;
    smsh_limits_set_max_memory(l, uint64_t(4) << 30);
}

void smsh_limits_unlimited(smsh_limits *l) {
    if (!l) return;
    l->max_vertices = l->max_vertices_x_bases = l->max_frames_x_vertices = l->max_memory = SMSH_NO_LIMIT;
}

void smsh_limits_set_max_memory(smsh_limits *l, uint64_t bytes) {
    if (!l) return;
    l->max_memory = bytes;
    l->max_vertices_x_bases = l->max_frames_x_vertices = bytes / 32;
}

smsh_status smsh_open(const void *data, size_t size, const smsh_limits *limits, smsh_stream **out) {
    if (!out) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_open: out is NULL");
    *out = nullptr;
    if (!data && size) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_open: data is NULL");
    smsh_stream *s = nullptr;
    smsh_status st = guarded([&] {
        s = new smsh_stream;
        try {
            const uint8_t *p = static_cast<const uint8_t *>(data);
            s->bytes.assign(p, p + size);
            open_stream(*s, limits ? *limits : defaults());
        } catch (...) {
            delete s;
            s = nullptr;
            throw;
        }
    });
    *out = s;
    return st;
}

void smsh_close(smsh_stream *s) { delete s; }

int smsh_is_ghost(const smsh_stream *s) { return s && s->ghost; }

void smsh_format_version(const smsh_stream *s, int *major, int *minor) {
    int a = s ? s->single.container.major : 0, b = s ? s->single.container.minor : 0;
    if (major) *major = a;
    if (minor) *minor = b;
}

uint64_t smsh_stream_bytes(const smsh_stream *s) { return s ? s->bytes.size() : 0; }
uint32_t smsh_frames(const smsh_stream *s) { return s ? uint32_t(s->single.params.frames) : 0; }
uint32_t smsh_vertices(const smsh_stream *s) {
    return s ? uint32_t(s->ghost ? s->g.params.vertices : s->single.params.vertices) : 0;
}
uint32_t smsh_faces(const smsh_stream *s) {
    return s ? uint32_t(s->ghost ? s->g.params.faces : s->single.params.faces) : 0;
}
uint32_t smsh_clusters(const smsh_stream *s) { return s ? uint32_t(s->single.clusters.size()) : 0; }
double smsh_fps(const smsh_stream *s) { return s ? s->single.params.fps : 0.0; }
int smsh_keyframe_method(const smsh_stream *s) { return s ? s->single.params.keyframe : 0; }
int smsh_decoder_flags(const smsh_stream *s) { return s ? s->single.params.decoder : 0; }

const char *smsh_name(const smsh_stream *s, size_t *length) {
    if (length) *length = 0;
    if (!s || !s->single.has_name) return nullptr;
    if (length) *length = s->single.name.size();
    return s->single.name.c_str();
}

int smsh_has_frame_times(const smsh_stream *s) { return s && s->single.has_times; }

smsh_status smsh_frame_times(const smsh_stream *s, double *out, size_t count) {
    if (!s || !out) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_frame_times: NULL argument");
    if (!s->single.has_times) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_frame_times: the stream has no frame times");
    if (count != s->single.times.size())
        return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_frame_times: count must be the frame count " +
                                                        std::to_string(s->single.times.size()));
    std::memcpy(out, s->single.times.data(), count * sizeof(double));
    return SMSH_OK;
}

int32_t smsh_frame_cluster(const smsh_stream *s, uint32_t frame) {
    if (!s || frame >= s->single.labels.size()) return -1;
    return s->single.labels[frame];
}

smsh_status smsh_cluster(const smsh_stream *s, uint32_t index, smsh_cluster_info *out) {
    if (!s || !out) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_cluster: NULL argument");
    if (index >= s->single.clusters.size())
        return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_cluster: no cluster " + std::to_string(index));
    const smsh::Cluster &c = s->single.clusters[index];
    smsh_cluster_info i{};
    i.tool = uint32_t(c.tool);
    i.frames = c.frames;
    i.key_frame = c.key_frame;
    i.k_requested = uint32_t(c.k_requested);
    i.k = uint32_t(c.k);
    i.bands = uint32_t(c.steps.size());
    i.step_min = i.step_max = c.steps[0];
    for (double x : c.steps) {
        i.step_min = x < i.step_min ? x : i.step_min;
        i.step_max = x > i.step_max ? x : i.step_max;
    }
    i.block = c.block.state;
    i.block_layout = c.block.layout;
    i.block_rank = c.block.rank;
    i.block_step = c.block.step;
    *out = i;
    return SMSH_OK;
}

size_t smsh_budget_count(const smsh_stream *s) { return s ? s->budget.size() : 0; }

smsh_status smsh_budget_entry(const smsh_stream *s, size_t index, const char **name, uint64_t *bytes) {
    if (!s || index >= s->budget.size())
        return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_budget_entry: no entry " + std::to_string(index));
    if (name) *name = s->budget[index].first.c_str();
    if (bytes) *bytes = s->budget[index].second;
    return SMSH_OK;
}

void smsh_decode_cost(const smsh_stream *s, smsh_cost *out) {
    if (!out) return;
    *out = s ? s->cost : smsh_cost{};
}

smsh_status smsh_check_limits(const smsh_stream *s, const smsh_limits *limits) {
    if (!s) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_check_limits: stream is NULL");
    smsh_limits lim = limits ? *limits : defaults();
    return guarded([&] {
        if (s->ghost) smsh::check_ghost_limits(s->g.params.vertices, s->g.params.frames, lim, 1);
        smsh::check_limits(s->single, lim, false);
    });
}

smsh_status smsh_ghost(const smsh_stream *s, smsh_ghost_info *out) {
    if (!s || !out) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_ghost: NULL argument");
    if (!s->ghost) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_ghost: not a ghost stream");
    out->vertices = uint32_t(s->g.g);
    out->faces = uint32_t(s->single.params.faces);
    out->detail_keyframes = uint32_t(s->g.details.size());
    out->reimpose = uint32_t(s->g.flags & 1);
    out->inner_bytes = s->g.inner.size;
    return SMSH_OK;
}

int64_t smsh_ghost_detail_frame(const smsh_stream *s, uint32_t d) {
    if (!s || !s->ghost || d >= s->g.details.size()) return -1;
    return int64_t(s->g.details[d]);
}

/* ------------------------------------------------ faces (slice: CONNECTIVITY, n-conn) */

smsh_status smsh_read_faces(const smsh_stream *s, int32_t *out, size_t n_faces) {
    if (!s || !out) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_read_faces: NULL argument");
    const smsh::Container &c = s->ghost ? s->g.container : s->single.container;
    const smsh::Params &p = s->ghost ? s->g.params : s->single.params;
    if (n_faces != p.faces)
        return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_read_faces: n_faces must be " +
                                                        std::to_string(p.faces));
    return guarded([&] {
        for (const smsh::Section &sec : c.sections)
            if (sec.tag == smsh::TAG_CONNECTIVITY) {
                std::vector<int32_t> F = smsh::decode_connectivity(sec.payload, p.vertices, p.faces);
                if (!F.empty()) std::memcpy(out, F.data(), F.size() * sizeof(int32_t));
                return;
            }
        smsh::fail(SMSH_ERR_CORRUPT, "missing CONNECTIVITY section");
    });
}

smsh_status smsh_decode_connectivity(const void *payload, size_t size, uint32_t n_vertices,
                                     uint32_t n_faces, int32_t *out) {
    if ((!payload && size) || (!out && n_faces))
        return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_decode_connectivity: NULL argument");
    return guarded([&] {
        smsh::Bytes b{static_cast<const uint8_t *>(payload), size};
        std::vector<int32_t> F = smsh::decode_connectivity(b, n_vertices, n_faces);
        if (!F.empty()) std::memcpy(out, F.data(), F.size() * sizeof(int32_t));
    });
}

// n-keys slice: the rigid motion
smsh_status smsh_motion(const smsh_stream *s, double *R, double *t, size_t frames) {
    if (!s) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_motion: stream is NULL");
    if (frames != s->single.params.frames)
        return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_motion: frames must be the frame count " +
                                                        std::to_string(s->single.params.frames));
    return guarded([&] {
        for (const smsh::Section &sec : s->single.container.sections) {
            if (sec.tag != smsh::TAG_MOTION) continue;
            smsh::Motion m = smsh::decode_motion(sec.payload, frames, sec.offset);
            if (R) std::memcpy(R, m.R.data(), m.R.size() * sizeof(double));
            if (t) std::memcpy(t, m.t.data(), m.t.size() * sizeof(double));
            return;
        }
        smsh::fail(SMSH_ERR_INTERNAL, "smsh_motion: no MOTION section");
    });
}

// n-wire slice: the key-frames (KEYFRAMES over CONNECTIVITY)
uint32_t smsh_keyframe_count(const smsh_stream *s) {
    if (!s) return 0;
    uint32_t J = 0;
    for (const smsh::Cluster &c : s->single.clusters) J += c.tool != SMSH_TOOL_VERTEX_PCA;
    return J;
}

smsh_status smsh_keyframes(const smsh_stream *s, double *out, size_t n_values) {
    if (!s) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_keyframes: stream is NULL");
    const smsh::Params &p = s->single.params;
    const uint64_t J = smsh_keyframe_count(s), want = J * p.vertices * 3;
    if (n_values != want)
        return set_error(SMSH_ERR_INVALID_ARGUMENT,
                         "smsh_keyframes: n_values must be " + std::to_string(want));
    if (!out && n_values) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_keyframes: out is NULL");
    return guarded([&] {
        const smsh::Section *conn = nullptr, *keys = nullptr;
        for (const smsh::Section &sec : s->single.container.sections) {
            if (sec.tag == smsh::TAG_CONNECTIVITY && !conn) conn = &sec;
            if (sec.tag == smsh::TAG_KEYFRAMES && !keys) keys = &sec;
        }
        if (!conn || !keys) smsh::fail(SMSH_ERR_INTERNAL, "smsh_keyframes: a section is missing");
        std::vector<int32_t> F = smsh::decode_connectivity(conn->payload, p.vertices, p.faces);
        if (J == 0) {
            if (keys->payload.size)
                smsh::fail(SMSH_ERR_CORRUPT, std::to_string(keys->payload.size) +
                               " bytes of key-frames, but no cluster has a key-frame",
                           "KEYFRAMES", int64_t(keys->offset));
            return;
        }
        std::vector<uint32_t> faces(F.begin(), F.end());
        const size_t N = 3 * size_t(p.vertices);
        smsh::decode_keyframes_each(keys->payload, faces, p.vertices, int64_t(J), keys->offset,
                                    "KEYFRAMES", nullptr, [&](uint32_t j, const double *x) {
                                        if (N) std::memcpy(out + size_t(j) * N, x, N * sizeof(double));
                                    });
    });
}

}  // extern "C"

// vertex positions (lead)
namespace {
template <class T>
smsh_status decode_frames(smsh_stream *s, uint32_t first, uint32_t count, T *out, size_t n_values,
                          const char *fn) {
    if (!s) return set_error(SMSH_ERR_INVALID_ARGUMENT, std::string(fn) + ": stream is NULL");
    const uint64_t F = s->single.params.frames, V = smsh_vertices(s);
    if (count == 0 || uint64_t(first) + count > F)
        return set_error(SMSH_ERR_INVALID_ARGUMENT, std::string(fn) + ": frames " + std::to_string(first) + ".." +
                                                        std::to_string(uint64_t(first) + count) +
                                                        " are not a non-empty range of 0.." + std::to_string(F));
    if (uint64_t(n_values) != uint64_t(count) * V * 3)
        return set_error(SMSH_ERR_INVALID_ARGUMENT, std::string(fn) + ": n_values must be " +
                                                        std::to_string(uint64_t(count) * V * 3));
    if (!out) return set_error(SMSH_ERR_INVALID_ARGUMENT, std::string(fn) + ": out is NULL");
    return guarded([&] {
        if (!s->frames) s->frames = std::make_unique<smsh::FrameDecoder>(s->single, s->ghost ? &s->g : nullptr);
        s->frames->set_threads(s->threads);
        try {
            s->frames->decode(first, count, out);
        } catch (...) {
            s->frames.reset();  // a defect leaves no half-built state behind
            throw;
        }
    });
}
}  // namespace

extern "C" {

smsh_status smsh_decode_frames(smsh_stream *s, uint32_t first, uint32_t count, double *out, size_t n_values) {
    return decode_frames(s, first, count, out, n_values, "smsh_decode_frames");
}

smsh_status smsh_decode_frames_f32(smsh_stream *s, uint32_t first, uint32_t count, float *out, size_t n_values) {
    return decode_frames(s, first, count, out, n_values, "smsh_decode_frames_f32");
}

smsh_status smsh_set_threads(smsh_stream *s, uint32_t threads) {
    if (!s) return set_error(SMSH_ERR_INVALID_ARGUMENT, "smsh_set_threads: stream is NULL");
    s->threads = threads ? threads : std::max(1u, std::thread::hardware_concurrency());
    return SMSH_OK;
}

}  // extern "C"
