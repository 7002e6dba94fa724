// smsh-decode: the command line of libsmsh, through the public C API only.
//   smsh-decode IN.smsh -o OUT.pc2|OUT.mdd|OUT.f64 [--frames A:B] [limits] [-f]: the
//     frames decoded cluster run by cluster run (memory: one cluster's state and a few
//     frames), written to an unnamed temporary file that gets its name only when complete;
//   smsh-decode --info IN.smsh: the JSON of `spectramesh info IN.smsh --json` (--pretty:
//     of `info --pretty`), byte for byte.
// Exit codes are those of `spectramesh decode` (README, "Command line").
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "smsh.h"

// The frame decode is being added to libsmsh (issue 21): until a build has it, smsh-decode
// links without it (weak references) and -o says so instead of failing to start.
extern "C" {
smsh_status smsh_decode_frames(smsh_stream *, uint32_t, uint32_t, double *, size_t) __attribute__((weak));
smsh_status smsh_decode_frames_f32(smsh_stream *, uint32_t, uint32_t, float *, size_t) __attribute__((weak));
}

namespace {

const char *kUsage =
    "usage: smsh-decode IN.smsh -o OUT.pc2|OUT.mdd|OUT.f64 [--frames A:B] [-f]\n"
    "                   [--max-vertices N] [--max-memory SIZE] [--no-limits]\n"
    "       smsh-decode --info [--pretty] IN.smsh\n"
    "       smsh-decode --faces OUT.txt|- IN.smsh\n"
    "\n"
    "The native decoder of .smsh streams (libsmsh).\n"
    "  -o OUT     decode into OUT, its format by extension:\n"
    "               .pc2  Blender point cache: \"POINTCACHE2\\0\", int32 version 1, int32\n"
    "                     points, float32 start frame, float32 sample rate 1, int32\n"
    "                     samples, then float32 xyz per frame (little endian), as\n"
    "                     `spectramesh decode -o OUT.pc2` writes it\n"
    "               .mdd  point cache (big endian): int32 frames, int32 points, float32\n"
    "                     times (s), then float32 xyz per frame, as `spectramesh decode`\n"
    "               .f64  raw float64 little endian, frames x vertices x 3 (no header:\n"
    "                     the counts are in --info; spectramesh itself has no .f64)\n"
    "             written to an unnamed temporary file, named OUT only when complete\n"
    "  --frames A:B  decode only frames A..B-1 (Python slice syntax, e.g. 10:20, :5,\n"
    "             -3:, or one frame N), as `spectramesh decode --frames`\n"
    "  --max-vertices N  refuse streams of more vertices (default 4194304)\n"
    "  --max-memory SIZE refuse streams whose decode would need more memory, e.g. 8G,\n"
    "             512M (default 4G; also bounds vertices x bases and frames x vertices)\n"
    "  --no-limits  no decoder limits at all (trusted streams only)\n"
    "  -f, --force  overwrite an existing OUT\n"
    "  --info     print the header, clusters, bit budget and decode cost as one line\n"
    "             of JSON (the same as `spectramesh info IN.smsh --json`)\n"
    "  --pretty   the same JSON indented (as `spectramesh info IN.smsh --pretty`)\n"
    "  --faces OUT.txt|-  write the faces, one `a b c` line each, as the Python decoder\n"
    "             returns them (decoder limits: the defaults)\n"
    "  -h, --help this help\n"
    "IN.smsh may be - for stdin.\n"
    "Exit codes: 0 ok, 1 internal error, 2 usage, 3 unreadable input, 4 corrupt or\n"
    "unsupported stream, 5 environment (permission, I/O error), 6 decoder limit.\n";

int error(int code, const std::string &message) {
    std::fprintf(stderr, "smsh-decode: error: %s\n", message.c_str());
    return code;
}

// ----------------------------------------------------------- JSON, as Python writes it

// repr(float): the shortest digits that round-trip, in fixed notation for exponents
// -4 .. 15, else d.ddde+XX.
std::string py_float(double v) {
    char buf[64];
    auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::scientific);
    std::string s(buf, r.ptr);
    size_t e = s.find('e');
    std::string mant = s.substr(0, e);
    int exp = std::stoi(s.substr(e + 1));
    bool neg = !mant.empty() && mant[0] == '-';
    if (neg) mant = mant.substr(1);
    std::string digits;
    for (char c : mant)
        if (c != '.') digits += c;
    std::string out;
    if (exp >= -4 && exp < 16) {
        int point = exp + 1;  // digits before the decimal point
        if (point <= 0) {
            out = "0." + std::string(size_t(-point), '0') + digits;
        } else if (size_t(point) >= digits.size()) {
            out = digits + std::string(size_t(point) - digits.size(), '0') + ".0";
        } else {
            out = digits.substr(0, size_t(point)) + "." + digits.substr(size_t(point));
        }
    } else {
        out = digits.substr(0, 1);
        if (digits.size() > 1) out += "." + digits.substr(1);
        char eb[32];
        std::snprintf(eb, sizeof eb, "e%c%02d", exp < 0 ? '-' : '+', exp < 0 ? -exp : exp);
        out += eb;
    }
    return neg ? "-" + out : out;
}

void put_u(std::string &o, uint32_t cp) {
    char b[16];
    std::snprintf(b, sizeof b, "\\u%04x", cp);
    o += b;
}

// json.dumps(ensure_ascii=True) of a valid UTF-8 string.
std::string py_string(const char *s, size_t n) {
    std::string o = "\"";
    for (size_t i = 0; i < n;) {
        unsigned char c = static_cast<unsigned char>(s[i]);
        uint32_t cp;
        size_t len = c < 0x80 ? 1 : c < 0xE0 ? 2 : c < 0xF0 ? 3 : 4;
        if (i + len > n) len = n - i;
        if (len == 1) cp = c;
        else {
            cp = c & (0x7F >> len);
            for (size_t k = 1; k < len; ++k) cp = (cp << 6) | (static_cast<unsigned char>(s[i + k]) & 0x3F);
        }
        i += len;
        switch (cp) {
            case '"': o += "\\\""; continue;
            case '\\': o += "\\\\"; continue;
            case '\n': o += "\\n"; continue;
            case '\r': o += "\\r"; continue;
            case '\t': o += "\\t"; continue;
            case '\b': o += "\\b"; continue;
            case '\f': o += "\\f"; continue;
            default: break;
        }
        if (cp < 0x20 || (cp > 0x7E && cp <= 0xFFFF)) put_u(o, cp);
        else if (cp > 0xFFFF) {
            cp -= 0x10000;
            put_u(o, 0xD800 + (cp >> 10));
            put_u(o, 0xDC00 + (cp & 0x3FF));
        } else o += char(cp);
    }
    return o + "\"";
}

std::string py_string(const std::string &s) { return py_string(s.data(), s.size()); }

// A JSON value built in order and printed as json.dumps(indent=2).
struct Json {
    enum Kind { SCALAR, LIST, OBJECT } kind = SCALAR;
    std::string text;  // SCALAR
    std::vector<std::pair<std::string, Json>> items;  // LIST (keys unused) / OBJECT

    static Json raw(std::string t) { Json j; j.text = std::move(t); return j; }
    static Json num(uint64_t v) { return raw(std::to_string(v)); }
    static Json inum(int64_t v) { return raw(std::to_string(v)); }
    static Json real(double v) { return raw(py_float(v)); }
    static Json str(const std::string &s) { return raw(py_string(s)); }
    static Json boolean(bool b) { return raw(b ? "true" : "false"); }
    static Json null() { return raw("null"); }
    static Json list() { Json j; j.kind = LIST; return j; }
    static Json object() { Json j; j.kind = OBJECT; return j; }
    Json &add(const std::string &key, Json v) { items.emplace_back(key, std::move(v)); return *this; }
    Json &push(Json v) { items.emplace_back("", std::move(v)); return *this; }

    // json.dumps(indent=2) with depth >= 0; json.dumps() on one line with depth < 0
    void dump(std::string &o, int depth) const {
        if (kind == SCALAR) { o += text; return; }
        if (depth < 0) {
            o += kind == LIST ? "[" : "{";
            for (size_t i = 0; i < items.size(); ++i) {
                if (i) o += ", ";
                if (kind == OBJECT) o += py_string(items[i].first) + ": ";
                items[i].second.dump(o, -1);
            }
            o += kind == LIST ? "]" : "}";
            return;
        }
        const char *open = kind == LIST ? "[" : "{", *close = kind == LIST ? "]" : "}";
        if (items.empty()) { o += open; o += close; return; }
        o += open;
        std::string pad(size_t(2 * (depth + 1)), ' ');
        for (size_t i = 0; i < items.size(); ++i) {
            o += i ? ",\n" : "\n";
            o += pad;
            if (kind == OBJECT) o += py_string(items[i].first) + ": ";
            items[i].second.dump(o, depth + 1);
        }
        o += "\n" + std::string(size_t(2 * depth), ' ') + close;
    }
};

const char *kTools[] = {"predictive", "spectral_pca", "vertex_pca"};
const char *kLayouts[] = {"trajectory", "shape"};

// spectramesh.codec.stream_info(), from the C API.
Json info(const smsh_stream *s, const std::string &path) {
    Json o = Json::object();
    o.add("path", Json::str(path)).add("format", Json::str("smsh"));
    int major, minor;
    smsh_format_version(s, &major, &minor);
    o.add("version", Json::str(std::to_string(major) + "." + std::to_string(minor)));
    uint64_t total = smsh_stream_bytes(s);
    double fv = double(uint64_t(smsh_frames(s)) * smsh_vertices(s));
    uint64_t conn = 0;
    size_t nb = smsh_budget_count(s);
    for (size_t i = 0; i < nb; ++i) {
        const char *name;
        uint64_t bytes;
        smsh_budget_entry(s, i, &name, &bytes);
        if (!std::strcmp(name, "CONNECTIVITY") || !std::strcmp(name, "inner CONNECTIVITY")) conn += bytes;
    }
    o.add("bytes", Json::num(total));
    o.add("bpvf", Json::real(8.0 * double(total) / fv));
    o.add("bpvf_without_connectivity", Json::real(8.0 * double(total - conn) / fv));
    o.add("frames", Json::num(smsh_frames(s)));
    o.add("vertices", Json::num(smsh_vertices(s)));
    o.add("faces", Json::num(smsh_faces(s)));
    double fps = smsh_fps(s);
    o.add("fps", fps != 0 ? Json::real(fps) : Json::null());
    size_t name_len;
    const char *name = smsh_name(s, &name_len);
    o.add("name", name ? Json::raw(py_string(name, name_len)) : Json::null());
    o.add("keyframe", Json::str(smsh_keyframe_method(s) ? "average" : "medoid"));
    Json dec = Json::list();
    int flags = smsh_decoder_flags(s);
    if (flags & 1) dec.push(Json::str("deformation_transfer"));
    if (flags & 2) dec.push(Json::str("reimpose"));
    if (flags & 4) dec.push(Json::str("frame_choice"));
    o.add("decoder", dec);
    Json clusters = Json::list();
    for (uint32_t j = 0; j < smsh_clusters(s); ++j) {
        smsh_cluster_info c;
        smsh_cluster(s, j, &c);
        Json d = Json::object();
        d.add("frames", Json::num(c.frames)).add("key_frame", Json::inum(c.key_frame));
        d.add("tool", Json::str(kTools[c.tool]));
        d.add("bases", c.tool != SMSH_TOOL_VERTEX_PCA ? Json::num(c.k) : Json::null());
        d.add("bands", Json::num(c.bands)).add("step_min", Json::real(c.step_min));
        d.add("step_max", Json::real(c.step_max));
        if (c.block == 1) {
            d.add("layout", c.block_layout >= 0 ? Json::str(kLayouts[c.block_layout]) : Json::null());
            d.add("rank", Json::num(c.block_rank)).add("step", Json::real(c.block_step));
        } else if (c.block == -1) {
            d.add("rank", Json::null());
        }
        clusters.push(d);
    }
    o.add("clusters", clusters);
    Json sections = Json::object();
    for (size_t i = 0; i < nb; ++i) {
        const char *sname;
        uint64_t bytes;
        smsh_budget_entry(s, i, &sname, &bytes);
        Json e = Json::object();
        e.add("bytes", Json::num(bytes)).add("bpvf", Json::real(8.0 * double(bytes) / fv));
        sections.add(sname, e);
    }
    o.add("sections", sections);
    smsh_cost c;
    smsh_decode_cost(s, &c);
    Json cost = Json::object();
    cost.add("vertices", Json::num(c.vertices)).add("faces", Json::num(c.faces));
    cost.add("clusters", Json::num(c.clusters)).add("frames", Json::num(c.frames));
    cost.add("max_bases", Json::num(c.max_bases)).add("vertices_x_bases", Json::num(c.vertices_x_bases));
    cost.add("frames_x_vertices", Json::num(c.frames_x_vertices));
    cost.add("memory_bytes", Json::num(c.memory_bytes)).add("workers", Json::num(c.workers));
    cost.add("memory_per_worker", Json::num(c.memory_per_worker));
    cost.add("within_default_limits", Json::boolean(smsh_check_limits(s, nullptr) == SMSH_OK));
    o.add("decode_cost", cost);
    if (smsh_is_ghost(s)) {
        smsh_ghost_info g;
        smsh_ghost(s, &g);
        Json gj = Json::object();
        gj.add("vertices", Json::num(g.vertices)).add("faces", Json::num(g.faces));
        Json details = Json::list();
        for (uint32_t d = 0; d < g.detail_keyframes; ++d) details.push(Json::inum(smsh_ghost_detail_frame(s, d)));
        gj.add("detail_keyframes", details).add("reimpose", Json::boolean(g.reimpose));
        gj.add("inner_bytes", Json::num(g.inner_bytes));
        o.add("ghost", gj);
    }
    return o;
}

// Reads a file or stdin; the exit code of `spectramesh` for what the system says.
int read_all(const std::string &path, std::vector<uint8_t> &out) {
    FILE *f = path == "-" ? stdin : std::fopen(path.c_str(), "rb");
    if (!f) {
        int e = errno;
        if (e == ENOENT) return error(3, path + ": no such file");
        if (e == EISDIR) return error(3, path + ": is a folder, not a file");
        return error(e == EACCES || e == EPERM || e == EIO ? 5 : 3, path + ": cannot read: " + std::strerror(e));
    }
    char buf[1 << 16];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.insert(out.end(), buf, buf + n);
    int bad = std::ferror(f);
    int e = errno;
    if (f != stdin) std::fclose(f);
    if (bad) {
        if (e == EISDIR) return error(3, path + ": is a folder, not a file");
        return error(5, path + ": cannot read: " + std::strerror(e));
    }
    return 0;
}

// --faces (slice: CONNECTIVITY): the faces of IN as text lines "a b c".
int write_faces(const std::string &in, const std::string &path) {
    std::vector<uint8_t> data;
    if (int rc = read_all(in, data)) return rc;
    smsh_stream *s = nullptr;
    smsh_status st = smsh_open(data.data(), data.size(), nullptr, &s);
    std::vector<int32_t> F;
    if (st == SMSH_OK) {
        F.resize(size_t(smsh_faces(s)) * 3);
        st = smsh_read_faces(s, F.data(), smsh_faces(s));
        smsh_close(s);
    }
    if (st != SMSH_OK)
        return error(smsh_status_exit_code(st), std::string(smsh_status_name(st)) + ": " + smsh_last_error_message());
    std::string out;
    for (size_t t = 0; t < F.size(); t += 3)
        out += std::to_string(F[t]) + " " + std::to_string(F[t + 1]) + " " + std::to_string(F[t + 2]) + "\n";
    FILE *f = path == "-" ? stdout : std::fopen(path.c_str(), "wb");
    if (!f) return error(5, path + ": cannot write: " + std::strerror(errno));
    bool ok = std::fwrite(out.data(), 1, out.size(), f) == out.size();
    ok = (f == stdout ? std::fflush(f) : std::fclose(f)) == 0 && ok;
    if (!ok) return error(5, path + ": cannot write: " + std::strerror(errno));
    return 0;
}

// ------------------------------------------------------------ -o: decoding into a file

std::string status_line(smsh_status st) {
    return std::string(smsh_status_name(st)) + ": " + smsh_last_error_message();
}

// repr() of a str, as the Python CLI quotes what it refuses (ASCII cases).
std::string py_repr(const std::string &t) {
    char q = (t.find('\'') != std::string::npos && t.find('"') == std::string::npos) ? '"' : '\'';
    std::string o(1, q);
    for (char c : t) {
        if (c == '\\' || c == q) o += '\\';
        if (c == '\n') o += "\\n";
        else if (c == '\t') o += "\\t";
        else o += c;
    }
    return o + q;
}

std::string strip(const std::string &t) {
    size_t a = t.find_first_not_of(" \t\n\r\f\v"), b = t.find_last_not_of(" \t\n\r\f\v");
    return a == std::string::npos ? std::string() : t.substr(a, b - a + 1);
}

// Python's int() of a str (ASCII): blanks around, a sign, digits with single underscores
// between them. Values beyond int64 saturate (a slice clips them anyway).
bool py_int(const std::string &text, int64_t &out) {
    std::string t = strip(text);
    size_t i = 0;
    bool neg = false;
    if (i < t.size() && (t[i] == '+' || t[i] == '-')) neg = t[i++] == '-';
    if (i >= t.size()) return false;
    long double v = 0;
    bool digit_before = false;
    for (; i < t.size(); ++i) {
        char c = t[i];
        if (c == '_') {
            if (!digit_before || i + 1 >= t.size() || t[i + 1] < '0' || t[i + 1] > '9') return false;
            digit_before = false;
            continue;
        }
        if (c < '0' || c > '9') return false;
        v = v * 10 + (c - '0');
        digit_before = true;
    }
    if (!digit_before) return false;
    if (neg) v = -v;
    const long double lo = static_cast<long double>(INT64_MIN), hi = static_cast<long double>(INT64_MAX);
    out = v <= lo ? INT64_MIN : v >= hi ? INT64_MAX : static_cast<int64_t>(v);
    return true;
}

// --frames A:B as `spectramesh decode --frames` reads it (a slice, step 1).
struct FrameSlice {
    bool has_start = false, has_stop = false;
    int64_t start = 0, stop = 0;
    // slice.indices(n): the first frame and the count
    void resolve(int64_t n, int64_t &first, int64_t &count) const {
        auto clip = [n](bool has, int64_t v, int64_t dflt) {
            if (!has) return dflt;
            if (v < 0) v = v < -n ? 0 : v + n;
            return std::min(v, n);
        };
        first = clip(has_start, start, 0);
        int64_t last = clip(has_stop, stop, n);
        count = std::max<int64_t>(0, last - first);
    }
};

bool parse_frames(const std::string &text, FrameSlice &out) {
    size_t colon = text.find(':');
    if (colon == std::string::npos) {  // one frame N (-1: the last)
        int64_t i;
        if (!py_int(text, i)) return false;
        out.has_start = true;
        out.start = i;
        out.has_stop = i != -1;
        out.stop = i == INT64_MAX ? i : i + 1;
        return true;
    }
    if (text.find(':', colon + 1) != std::string::npos) return false;
    std::string a = text.substr(0, colon), b = text.substr(colon + 1);
    if (!strip(a).empty()) {
        if (!py_int(a, out.start)) return false;
        out.has_start = true;
    }
    if (!strip(b).empty()) {
        if (!py_int(b, out.stop)) return false;
        out.has_stop = true;
    }
    return true;
}

// spectramesh.runtime.sizes.parse_size: 2G, 512M, 1.5g, 64K, 100000 (binary suffixes,
// an optional B or iB).
bool parse_size(const std::string &text, uint64_t &out) {
    std::string t = strip(text);
    size_t i = 0;
    std::string num;
    while (i < t.size() && ((t[i] >= '0' && t[i] <= '9') || t[i] == '.')) num += t[i++];
    if (num.empty() || std::count(num.begin(), num.end(), '.') > 1 || num == ".") return false;
    while (i < t.size() && (t[i] == ' ' || t[i] == '\t')) ++i;
    int shift = 0;
    if (i < t.size()) {
        const char *units = "kmgt";
        const char *u = std::strchr(units, std::tolower(static_cast<unsigned char>(t[i])));
        if (u && *u) {
            shift = 10 * int(u - units + 1);
            ++i;
        }
    }
    std::string tail;
    for (; i < t.size(); ++i) tail += char(std::tolower(static_cast<unsigned char>(t[i])));
    if (!(tail.empty() || tail == "b" || tail == "ib")) return false;
    long double v = std::strtold(num.c_str(), nullptr) * std::pow(2.0L, shift);
    out = v >= 1.8e19L ? UINT64_MAX : static_cast<uint64_t>(v);
    return true;
}

enum class Kind { PC2, MDD, F64 };

bool output_kind(const std::string &path, Kind &kind) {
    std::string low;
    for (char c : path) low += char(std::tolower(static_cast<unsigned char>(c)));
    auto ends = [&](const char *e) {
        size_t n = std::strlen(e);
        return low.size() > n && low.compare(low.size() - n, n, e) == 0;
    };
    if (ends(".pc2")) kind = Kind::PC2;
    else if (ends(".mdd")) kind = Kind::MDD;
    else if (ends(".f64")) kind = Kind::F64;
    else return false;
    return true;
}

std::string parent_of(const std::string &path) {
    size_t slash = path.find_last_of('/');
    if (slash == std::string::npos) return ".";
    return slash == 0 ? "/" : path.substr(0, slash);
}

// runtime.files.check_output: refuse now an output that could not be written.
int check_output(const std::string &out, bool force) {
    struct stat st;
    bool exists = ::stat(out.c_str(), &st) == 0;
    if (exists && !force) return error(2, out + " exists; use --force (-f) to overwrite it");
    if (exists && S_ISDIR(st.st_mode)) return error(2, out + " is a folder");
    std::string parent = parent_of(out);
    if (::stat(parent.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
        return error(2, "output folder " + parent + " does not exist");
    struct statvfs vfs;
    if (::statvfs(parent.c_str(), &vfs) == 0 && (vfs.f_flag & ST_RDONLY))
        return error(5, out + ": cannot write: read-only file system");
    if (::access(parent.c_str(), W_OK | X_OK) != 0) return error(5, out + ": cannot write: permission denied");
    return 0;
}

// The temporary output: an O_TMPFILE file (nothing named if the process dies), else a
// hidden named file removed on failure and on SIGINT/SIGTERM/SIGHUP.
char g_tmp_name[4096] = "";

void on_signal(int sig) {
    if (g_tmp_name[0]) ::unlink(g_tmp_name);
    const char *msg = sig == SIGINT ? "smsh-decode: interrupted\n" : "smsh-decode: terminated\n";
    ssize_t w = ::write(2, msg, std::strlen(msg));
    (void)w;
    ::_exit(sig == SIGINT ? 130 : 128 + sig);
}

struct TempOut {
    int fd = -1;
    bool unnamed = false;
    std::string named;  // the hidden name (fallback only)

    int open(const std::string &out) {
        std::string parent = parent_of(out);
        struct sigaction sa {};
        sa.sa_handler = on_signal;  // Ctrl-C and kill: 130 / 143 as `spectramesh`
        sigemptyset(&sa.sa_mask);
        for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaction(sig, &sa, nullptr);
#ifdef O_TMPFILE
        fd = ::open(parent.c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0666);
        if (fd >= 0) {
            unnamed = true;
            return 0;
        }
#endif
        size_t slash = out.find_last_of('/');
        std::string base = slash == std::string::npos ? out : out.substr(slash + 1);
        std::string tmpl = (parent == "." && slash == std::string::npos ? std::string() : parent + "/") + "." +
                           base + ".XXXXXX.tmp";
        if (tmpl.size() >= sizeof g_tmp_name) return error(2, out + ": name too long");
        std::vector<char> buf(tmpl.begin(), tmpl.end());
        buf.push_back('\0');
        fd = ::mkstemps(buf.data(), 4);
        if (fd < 0) return error(5, out + ": cannot write: " + std::strerror(errno));
        named = buf.data();
        std::memcpy(g_tmp_name, named.c_str(), named.size() + 1);
        ::fchmod(fd, 0666 & ~current_umask());
        return 0;
    }

    static mode_t current_umask() {
        mode_t m = ::umask(0);
        ::umask(m);
        return m;
    }

    bool write_all(const void *p, size_t n) {
        const char *c = static_cast<const char *>(p);
        while (n) {
            ssize_t w = ::write(fd, c, n);
            if (w < 0) {
                if (errno == EINTR) continue;
                return false;
            }
            c += w;
            n -= size_t(w);
        }
        return true;
    }

    void discard() {
        if (fd >= 0) ::close(fd);
        fd = -1;
        if (!named.empty()) {
            ::unlink(named.c_str());
            g_tmp_name[0] = '\0';
        }
    }

    // Give the complete file the name `out` (replacing it only with force).
    int commit(const std::string &out, bool force) {
        if (::fsync(fd) != 0 && errno != EINVAL && errno != EROFS) {
            int e = errno;
            discard();
            return error(5, out + ": cannot write: " + std::strerror(e));
        }
        std::string from = named;
        if (unnamed) {
            std::string proc = "/proc/self/fd/" + std::to_string(fd);
            if (!force) {
                if (::linkat(AT_FDCWD, proc.c_str(), AT_FDCWD, out.c_str(), AT_SYMLINK_FOLLOW) != 0) {
                    int e = errno;
                    discard();
                    if (e == EEXIST)
                        return error(2, out + " appeared while it was being written; use --force (-f) to overwrite it");
                    return error(5, out + ": cannot write: " + std::strerror(e));
                }
                ::close(fd);
                fd = -1;
                return 0;
            }
            for (int attempt = 0; attempt < 100; ++attempt) {
                char suffix[32];
                std::snprintf(suffix, sizeof suffix, ".%06x.tmp", unsigned(std::rand()) & 0xFFFFFFu);
                size_t slash = out.find_last_of('/');
                std::string dir = slash == std::string::npos ? std::string() : out.substr(0, slash + 1);
                std::string cand = dir + "." + (slash == std::string::npos ? out : out.substr(slash + 1)) + suffix;
                if (::linkat(AT_FDCWD, proc.c_str(), AT_FDCWD, cand.c_str(), AT_SYMLINK_FOLLOW) == 0) {
                    from = cand;
                    break;
                }
                if (errno != EEXIST) {
                    int e = errno;
                    discard();
                    return error(5, out + ": cannot write: " + std::strerror(e));
                }
            }
            named = from;  // removed by discard() if the rename fails
            std::memcpy(g_tmp_name, named.c_str(), std::min(named.size() + 1, sizeof g_tmp_name - 1));
        }
        if (!force) {  // fallback without force: never clobber what appeared meanwhile
            if (::link(from.c_str(), out.c_str()) != 0) {
                int e = errno;
                discard();
                if (e == EEXIST)
                    return error(2, out + " appeared while it was being written; use --force (-f) to overwrite it");
                return error(5, out + ": cannot write: " + std::strerror(e));
            }
            discard();
            return 0;
        }
        if (::rename(from.c_str(), out.c_str()) != 0) {
            int e = errno;
            discard();
            return error(5, out + ": cannot write: " + std::strerror(e));
        }
        named.clear();
        g_tmp_name[0] = '\0';
        ::close(fd);
        fd = -1;
        return 0;
    }
};

void put_le32(std::string &h, uint32_t v) {
    for (int i = 0; i < 4; ++i) h += char((v >> (8 * i)) & 0xFF);
}
void put_be32(std::string &h, uint32_t v) {
    for (int i = 3; i >= 0; --i) h += char((v >> (8 * i)) & 0xFF);
}
uint32_t f32_bits(float f) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    return u;
}

constexpr bool kLittleEndian = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;

struct DecodeOptions {
    std::string input, output;
    bool force = false, no_limits = false;
    bool have_frames = false;
    FrameSlice frames;
    std::string max_vertices, max_memory;  // as given (checked after the stream, as Python)
    bool have_max_vertices = false, have_max_memory = false;
};

// The limits of the options, or an error message (Python raises it once the stream is
// read: a corrupt stream is reported first).
std::string make_limits(const DecodeOptions &o, smsh_limits &lim) {
    if (o.no_limits) smsh_limits_unlimited(&lim);
    else smsh_limits_default(&lim);
    if (o.have_max_memory) {
        uint64_t bytes;
        if (!parse_size(o.max_memory, bytes))
            return "not a size: " + py_repr(o.max_memory) + " (use e.g. 2G, 512M, 64K or bytes)";
        smsh_limits_set_max_memory(&lim, bytes);
    }
    if (o.have_max_vertices) {
        int64_t v;
        py_int(o.max_vertices, v);  // checked as an int when parsed
        if (v < 0) return "max_vertices must be >= 0, got " + std::to_string(v);
        lim.max_vertices = uint64_t(v);
    }
    return "";
}

// -o OUT: `spectramesh decode IN -o OUT.pc2|.mdd` (the point-cache path: frame by frame,
// the streaming decoder's limits), and raw float64 frames for .f64.
int decode_to_file(const DecodeOptions &o) {
    Kind kind;
    if (!output_kind(o.output, kind))
        return error(2, o.output + ": smsh-decode writes .pc2, .mdd or .f64 (other formats: "
                                   "`spectramesh decode`)");
    if (!smsh_decode_frames || !smsh_decode_frames_f32)
        return error(1, "this libsmsh has no frame decode yet (smsh_decode_frames): rebuild it "
                        "(`make native`) from a newer source");
    if (int rc = check_output(o.output, o.force)) return rc;
    std::vector<uint8_t> data;
    if (int rc = read_all(o.input, data)) return rc;
    smsh_limits lim, unlimited;
    smsh_limits_unlimited(&unlimited);
    std::string limit_problem = make_limits(o, lim);
    smsh_stream *s = nullptr;
    smsh_status st = smsh_open(data.data(), data.size(), limit_problem.empty() ? &lim : &unlimited, &s);
    std::string refused;  // a decoder limit, reported after the frame selection (Python's order)
    if (st == SMSH_ERR_DECODE_LIMIT) {
        refused = status_line(st);
        st = smsh_open(data.data(), data.size(), &unlimited, &s);
    }
    if (st != SMSH_OK) return error(smsh_status_exit_code(st), status_line(st));
    struct Closer {
        smsh_stream *s;
        ~Closer() { smsh_close(s); }
    } closer{s};
    if (!limit_problem.empty()) return error(2, limit_problem);
    const int64_t n = smsh_frames(s);
    const uint32_t V = smsh_vertices(s);
    int64_t first = 0, count = n;
    if (o.have_frames) o.frames.resolve(n, first, count);
    if (count == 0) return error(2, "no frame selected");
    if (!refused.empty()) return error(smsh_status_exit_code(SMSH_ERR_DECODE_LIMIT), refused);

    // the header (the Python's CacheWriter): times from METADATA, else frame / fps
    double fps = smsh_fps(s);
    if (!(fps > 0)) fps = 30.0;  // PC2_DEFAULT_FPS
    std::vector<double> times;
    if (smsh_has_frame_times(s)) {
        times.resize(size_t(n));
        st = smsh_frame_times(s, times.data(), times.size());
        if (st != SMSH_OK) return error(smsh_status_exit_code(st), status_line(st));
    }
    auto time_of = [&](int64_t f) { return times.empty() ? double(f) / fps : times[size_t(f)]; };
    std::string head;
    if (kind == Kind::PC2) {
        head.append("POINTCACHE2\0", 12);
        put_le32(head, 1);
        put_le32(head, V);
        put_le32(head, f32_bits(float(time_of(first) * fps)));
        put_le32(head, f32_bits(1.0f));
        put_le32(head, uint32_t(count));
    } else if (kind == Kind::MDD) {
        put_be32(head, uint32_t(count));
        put_be32(head, V);
        for (int64_t f = first; f < first + count; ++f) put_be32(head, f32_bits(float(time_of(f))));
    }
    TempOut tmp;
    if (int rc = tmp.open(o.output)) return rc;
    auto write_fail = [&](int e) {
        tmp.discard();
        return error(5, o.output + ": cannot write: " + std::strerror(e));
    };
    if (!head.empty() && !tmp.write_all(head.data(), head.size())) return write_fail(errno);
    // a run of frames of one cluster per call (the handle keeps that cluster's state),
    // at most ~8 MiB of positions at once
    const size_t per_frame = size_t(V) * 3;
    const int64_t chunk = std::max<int64_t>(1, int64_t((size_t(8) << 20) / std::max<size_t>(1, per_frame * 8)));
    std::vector<double> X64;
    std::vector<float> X32;
    for (int64_t f = first; f < first + count;) {
        int32_t c = smsh_frame_cluster(s, uint32_t(f));
        int64_t e = f + 1;
        while (e < first + count && e - f < chunk && smsh_frame_cluster(s, uint32_t(e)) == c) ++e;
        size_t values = size_t(e - f) * per_frame;
        const void *bytes;
        size_t nbytes;
        if (kind == Kind::F64) {
            X64.resize(values);
            st = smsh_decode_frames(s, uint32_t(f), uint32_t(e - f), X64.data(), values);
            if (!kLittleEndian)
                for (double &x : X64) {
                    uint64_t u;
                    std::memcpy(&u, &x, 8);
                    u = __builtin_bswap64(u);
                    std::memcpy(&x, &u, 8);
                }
            bytes = X64.data();
            nbytes = values * 8;
        } else {
            X32.resize(values);
            st = smsh_decode_frames_f32(s, uint32_t(f), uint32_t(e - f), X32.data(), values);
            if ((kind == Kind::MDD) == kLittleEndian)
                for (float &x : X32) {
                    uint32_t u;
                    std::memcpy(&u, &x, 4);
                    u = __builtin_bswap32(u);
                    std::memcpy(&x, &u, 4);
                }
            bytes = X32.data();
            nbytes = values * 4;
        }
        if (st != SMSH_OK) {
            tmp.discard();
            return error(smsh_status_exit_code(st), status_line(st));
        }
        if (!tmp.write_all(bytes, nbytes)) return write_fail(errno);
        f = e;
    }
    return tmp.commit(o.output, o.force);
}

}  // namespace

// What argparse takes for an option rather than a value: a word starting with '-' that
// is not a negative number (-3, -.5); "-" alone is a value (stdin).
bool looks_like_option(const std::string &w) {
    if (w.size() < 2 || w[0] != '-') return false;
    size_t i = 1, digits = 0, dots = 0;
    for (; i < w.size(); ++i) {
        if (w[i] >= '0' && w[i] <= '9') ++digits;
        else if (w[i] == '.' && !dots) ++dots;
        else return true;
    }
    return digits == 0 || (dots && w.back() == '.');
}

int main(int argc, char **argv) {
    bool want_info = false, pretty = false;
    std::string faces_out;  // --faces (slice: CONNECTIVITY)
    DecodeOptions dec;
    bool have_output = false;
    std::vector<std::string> inputs;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i], value;
        bool inline_value = false;
        if (a.rfind("--", 0) == 0 && a.find('=') != std::string::npos) {  // --frames=-3:
            value = a.substr(a.find('=') + 1);
            a = a.substr(0, a.find('='));
            inline_value = true;
        }
        bool missing = false;
        auto takes_value = [&](const char *name) {
            if (a != name) return false;
            if (!inline_value) {
                // argparse: a next word that looks like an option (not a negative number
                // such as -3) is no value: `--frames=-3:`, not `--frames -3:`
                if (i + 1 >= argc || looks_like_option(argv[i + 1])) {
                    missing = true;
                    return true;
                }
                value = argv[++i];
            }
            inline_value = true;
            return true;
        };
        if (a == "-h" || a == "--help") {
            std::fputs(kUsage, stdout);
            return 0;
        }
        if (a == "--info") want_info = true;
        else if (a == "--pretty") pretty = true;
        else if (a == "-f" || a == "--force") dec.force = true;
        else if (a == "--no-limits") dec.no_limits = true;
        else if (a == "--faces" && i + 1 < argc) faces_out = argv[++i];
        else if (takes_value("-o") || takes_value("--output")) {
            if (missing) return error(2, "argument -o/--output: expected one argument");
            dec.output = value;
            have_output = true;
        } else if (takes_value("--frames")) {
            if (missing) return error(2, "argument --frames: expected one argument");
            if (!parse_frames(value, dec.frames))
                return error(2, "--frames must look like A:B (e.g. 10:20), got " + py_repr(value));
            dec.have_frames = true;
        } else if (takes_value("--max-vertices")) {
            if (missing) return error(2, "argument --max-vertices: expected one argument");
            int64_t v;
            if (!py_int(value, v)) return error(2, "argument --max-vertices: invalid int value: " + py_repr(value));
            dec.max_vertices = value;
            dec.have_max_vertices = true;
        } else if (takes_value("--max-memory")) {
            if (missing) return error(2, "argument --max-memory: expected one argument");
            dec.max_memory = value;
            dec.have_max_memory = true;
        } else if (a.size() > 1 && a[0] == '-' && a != "-") return error(2, "unrecognized argument: " + a);
        else inputs.push_back(a);
    }
    if (inputs.size() != 1) return error(2, "give one input stream (IN.smsh, or - for stdin)");
    if (!want_info && faces_out.empty() && have_output) {
        dec.input = inputs[0];
        return decode_to_file(dec);
    }
    if (!want_info && !faces_out.empty()) return write_faces(inputs[0], faces_out);
    if (!want_info)
        return error(2, "give -o OUT.pc2|OUT.mdd|OUT.f64 (or --info); other formats: "
                        "`spectramesh decode`");
    std::vector<uint8_t> data;
    if (int rc = read_all(inputs[0], data)) return rc;
    smsh_limits unlimited;  // `info` reports the cost, it does not refuse
    smsh_limits_unlimited(&unlimited);
    smsh_stream *s = nullptr;
    smsh_status st = smsh_open(data.data(), data.size(), &unlimited, &s);
    // one line: the error class of the Python decoder, then what and where
    if (st != SMSH_OK)
        return error(smsh_status_exit_code(st), std::string(smsh_status_name(st)) + ": " + smsh_last_error_message());
    std::string out;
    info(s, inputs[0]).dump(out, pretty ? 0 : -1);
    out += "\n";
    smsh_close(s);
    if (std::fwrite(out.data(), 1, out.size(), stdout) != out.size() || std::fflush(stdout) != 0)
        return error(5, std::string("stdout: cannot write: ") + std::strerror(errno));
    return 0;
}
