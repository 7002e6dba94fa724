// smsh-decode: the command line of libsmsh. Today: `smsh-decode --info IN.smsh`, the
// JSON of `spectramesh info IN.smsh --json` (--pretty: of `info --pretty`), byte for
// byte, through the public C API only. Exit codes are those of `spectramesh decode` (README, "Command line").
#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "smsh.h"

namespace {

const char *kUsage =
    "usage: smsh-decode --info [--pretty] IN.smsh | --faces OUT.txt|- IN.smsh\n"
    "\n"
    "The native decoder of .smsh streams (in progress: --info and --faces so far).\n"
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

}  // namespace

int main(int argc, char **argv) {
    bool want_info = false, pretty = false;
    std::string faces_out;  // --faces (slice: CONNECTIVITY)
    std::vector<std::string> inputs;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "-h" || a == "--help") {
            std::fputs(kUsage, stdout);
            return 0;
        }
        if (a == "--info") want_info = true;
        else if (a == "--pretty") pretty = true;
        else if (a == "--faces" && i + 1 < argc) faces_out = argv[++i];
        else if (a.size() > 1 && a[0] == '-' && a != "-") return error(2, "unrecognized argument: " + a);
        else inputs.push_back(a);
    }
    if (inputs.size() != 1) return error(2, "give one input stream (IN.smsh, or - for stdin)");
    if (!want_info && !faces_out.empty()) return write_faces(inputs[0], faces_out);
    if (!want_info)
        return error(2, "decoding to a file is not implemented yet in the native decoder; "
                        "use --info (or `spectramesh decode`)");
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
