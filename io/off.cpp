// OFF (Geomview): "OFF" (also COFF, NOFF, CNOFF, STOFF... headers), counts, one vertex a line and one
// face a line. Values after x y z on a vertex line, or after the indices on a face line (colours,
// normals, texture coordinates), are ignored; '#' starts a comment.

#include <charconv>
#include <cmath>

#include "io_detail.hpp"

namespace meshcvd::detail {

namespace {

class Lines {
public:
    Lines(const char* data, std::size_t size) : p_(data), end_(data + size) {}

    /// The next line that is not blank once its comment is cut: [b, e). False at end of file.
    bool next(const char*& b, const char*& e) {
        while (p_ < end_) {
            ++line_;
            const char* nl =
                static_cast<const char*>(std::memchr(p_, '\n', static_cast<std::size_t>(end_ - p_)));
            const char* le = nl ? nl : end_;
            const char* hash =
                static_cast<const char*>(std::memchr(p_, '#', static_cast<std::size_t>(le - p_)));
            if (hash) le = hash;
            b = skip_blanks(p_, le);
            e = le;
            p_ = nl ? nl + 1 : end_;
            if (b < e) return true;
        }
        return false;
    }
    std::size_t line() const { return line_; }
    std::size_t remaining() const { return static_cast<std::size_t>(end_ - p_); }

private:
    const char* p_;
    const char* end_;
    std::size_t line_ = 0;
};

}  // namespace

Mesh parse_off(const char* data, std::size_t size, const std::string& name) {
    Lines lines(data, size);
    const char *b, *e;
    if (!lines.next(b, e)) throw InputError(name, "no triangles (the file holds only comments)");
    auto fail = [&](const std::string& msg) -> void { throw InputError(name, msg, line_pos(lines.line())); };

    // Header keyword: [ST][C][N][4][n]OFF; 4D and nD variants have other vertex layouts.
    const char* kw_end = skip_token(b, e);
    std::string kw(b, kw_end);
    if (kw.size() < 3 || kw.compare(kw.size() - 3, 3, "OFF") != 0)
        fail("not an OFF file (bad magic: the first line must start with OFF)");
    std::string prefix = kw.substr(0, kw.size() - 3);
    if (prefix.find('4') != std::string::npos || prefix.find('n') != std::string::npos)
        fail("4D and nD OFF files are not supported");
    for (char c : prefix)
        if (c != 'S' && c != 'T' && c != 'C' && c != 'N')
            fail("not an OFF file (unknown header " + quote(b, kw_end) + ")");
    const char* q = skip_blanks(kw_end, e);
    if (e - q >= 6 && std::memcmp(q, "BINARY", 6) == 0) fail("binary OFF files are not supported");
    if (q == e) {  // counts on their own line (the usual layout)
        if (!lines.next(b, e)) fail("missing vertex and face counts");
        q = b;
    }
    int64_t counts[2];
    for (int k = 0; k < 2; ++k) {
        q = skip_blanks(q, e);
        const char* r = q == e ? nullptr : parse_int(q, e, counts[k]);
        if (!r || counts[k] < 0) fail("malformed counts line (expected 'VERTICES FACES EDGES')");
        q = r;
    }
    const std::size_t nv = static_cast<std::size_t>(counts[0]), nf = static_cast<std::size_t>(counts[1]);
    if (nv >= kInvalid) fail("too many vertices for 32-bit indices");
    // Each vertex line needs at least "0 0 0\n" and each face line "0\n": no allocation from counts
    // the file cannot hold.
    const unsigned __int128 need =
        static_cast<unsigned __int128>(nv) * 6 + static_cast<unsigned __int128>(nf) * 2;
    if (need > static_cast<unsigned __int128>(lines.remaining()) + 1)
        fail("the header declares " + std::to_string(nv) + " vertices and " + std::to_string(nf) +
             " faces, more than the " + std::to_string(lines.remaining()) + " remaining bytes can hold");
    if (nf == 0) throw InputError(name, "no triangles");

    Mesh m;
    reserve_huge(m.positions, 3 * nv);
    m.positions.resize(3 * nv);
    for (std::size_t i = 0; i < nv; ++i) {
        if (!lines.next(b, e))
            fail("unexpected end of file: " + std::to_string(i) + " of " + std::to_string(nv) +
                 " vertices read");
        q = b;
        for (int c = 0; c < 3; ++c) {
            q = skip_blanks(q, e);
            float& out = m.positions[3 * i + std::size_t(c)];
            const char* r = q == e ? nullptr : parse_float(q, e, out);
            if (!r)
                fail(q == e ? "vertex with fewer than three coordinates"
                            : "malformed number " + quote(q, skip_token(q, e)));
            if (!std::isfinite(out)) fail("non-finite coordinate (NaN or infinity)");
            q = r;
        }
    }
    reserve_huge(m.triangles, 3 * std::min<std::size_t>(nf, lines.remaining() / 8 + 1));
    std::vector<uint32_t> idx;
    for (std::size_t f = 0; f < nf; ++f) {
        if (!lines.next(b, e))
            fail("unexpected end of file: " + std::to_string(f) + " of " + std::to_string(nf) +
                 " faces read");
        int64_t n;
        q = parse_int(b, e, n);
        if (!q) fail("malformed corner count " + quote(b, skip_token(b, e)));
        if (n < 3) fail("face with fewer than three corners");
        if (static_cast<uint64_t>(n) > static_cast<std::size_t>(e - q))
            fail("face line too short for its corner count");
        idx.resize(static_cast<std::size_t>(n));
        for (auto& v : idx) {
            q = skip_blanks(q, e);
            int64_t x = 0;
            const char* r = q == e ? nullptr : parse_int(q, e, x);
            if (!r)
                fail(q == e ? "face line with fewer indices than its count"
                            : "malformed index " + quote(q, skip_token(q, e)));
            if (x < 0 || static_cast<uint64_t>(x) >= nv)
                fail("vertex index " + std::to_string(x) + " out of range (the file has " +
                     std::to_string(nv) + " vertices)");
            v = static_cast<uint32_t>(x);
            q = r;
        }
        for (std::size_t k = 1; k + 1 < idx.size(); ++k) {
            m.triangles.push_back(idx[0]);
            m.triangles.push_back(idx[k]);
            m.triangles.push_back(idx[k + 1]);
        }
    }
    return m;
}

void write_off(OutBuffer& out, const Mesh& mesh) {
    const std::size_t nv = mesh.num_vertices(), nt = mesh.num_triangles();
    out.put("OFF\n" + std::to_string(nv) + " " + std::to_string(nt) + " 0\n");
    for (std::size_t i = 0; i < nv; ++i) {
        char* p = out.reserve(80);
        for (int c = 0; c < 3; ++c) {
            if (c) *p++ = ' ';
            p = format_float(p, mesh.positions[3 * i + std::size_t(c)]);
        }
        *p++ = '\n';
        out.commit(p);
    }
    for (std::size_t t = 0; t < nt; ++t) {
        char* p = out.reserve(80);
        *p++ = '3';
        for (int c = 0; c < 3; ++c) {
            *p++ = ' ';
            p = format_uint(p, mesh.triangles[3 * t + std::size_t(c)]);
        }
        *p++ = '\n';
        out.commit(p);
    }
}

}  // namespace meshcvd::detail
