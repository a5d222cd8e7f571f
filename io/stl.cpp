// STL, ascii and binary. STL stores a triangle soup; corners are welded by exact position into an
// indexed mesh (vertex order = first appearance), so unreferenced vertices and duplicate positions
// of the original mesh do not survive a round trip through STL.

#include <charconv>
#include <cmath>

#include "io_detail.hpp"

namespace meshcvd::detail {

namespace {

inline uint32_t load_le32(const char* p) {
    const auto* b = reinterpret_cast<const unsigned char*>(p);
    return uint32_t(b[0]) | uint32_t(b[1]) << 8 | uint32_t(b[2]) << 16 | uint32_t(b[3]) << 24;
}

inline float load_le_float(const char* p) {
    uint32_t u = load_le32(p);
    float f;
    std::memcpy(&f, &u, 4);
    return f;
}

inline bool iequal(const char* b, const char* e, const char* word) {
    std::size_t n = std::strlen(word);
    if (static_cast<std::size_t>(e - b) != n) return false;
    for (std::size_t i = 0; i < n; ++i) {
        char c = b[i];
        if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
        if (c != word[i]) return false;
    }
    return true;
}

struct Tokens {
    const char* p;
    const char* end;
    std::size_t line = 1;
    bool next(const char*& b, const char*& e) {
        while (p < end && is_space(*p)) {
            if (*p == '\n') ++line;
            ++p;
        }
        if (p == end) return false;
        b = p;
        p = skip_token(p, end);
        e = p;
        return true;
    }
    void skip_line() {
        while (p < end && *p != '\n') ++p;
    }
};

/// "solid" as the first word, then (after the name line) "facet" or "endsolid", and no NUL byte early
/// on: binary files whose 80-byte header happens to begin with "solid" fail at least one of these.
bool looks_ascii(const char* data, std::size_t size) {
    Tokens t{data, data + size};
    const char *b, *e;
    if (!t.next(b, e) || !iequal(b, e, "solid")) return false;
    if (std::memchr(data, '\0', std::min<std::size_t>(size, 512))) return false;
    t.skip_line();
    if (!t.next(b, e)) return true;  // "solid name" alone: ascii, and empty
    return iequal(b, e, "facet") || iequal(b, e, "endsolid");
}

Mesh finish(std::vector<float>& soup, const std::string& name) {
    if (soup.empty()) throw InputError(name, "no triangles");
    return weld_soup(soup.data(), soup.size() / 9);
}

Mesh parse_binary(const char* data, std::size_t size, const std::string& name) {
    const std::size_t n = load_le32(data + 80);
    if (84 + 50 * static_cast<uint64_t>(n) > size) {
        throw InputError(name,
                         "truncated binary STL: the header declares " + std::to_string(n) + " triangles (" +
                             std::to_string(84 + 50 * static_cast<uint64_t>(n)) + " bytes), the file has " +
                             std::to_string(size) + " bytes",
                         byte_pos(80));
    }
    std::vector<float> soup;
    reserve_huge(soup, 9 * n);
    soup.resize(9 * n);
    for (std::size_t t = 0; t < n; ++t) {
        const char* rec = data + 84 + 50 * t + 12;  // skip the stored normal: it is recomputed by users
        for (int k = 0; k < 9; ++k) {
            float f = load_le_float(rec + 4 * k);
            if (!std::isfinite(f))
                throw InputError(name, "non-finite coordinate (NaN or infinity)", byte_pos(84 + 50 * t));
            soup[9 * t + std::size_t(k)] = f;
        }
    }
    return finish(soup, name);
}

Mesh parse_ascii(const char* data, std::size_t size, const std::string& name) {
    Tokens t{data, data + size};
    const char *b, *e;
    std::vector<float> soup, poly;
    auto fail = [&](const std::string& msg) { throw InputError(name, msg, line_pos(t.line)); };
    auto expect = [&](const char* word) {
        if (!t.next(b, e)) fail(std::string("unexpected end of file, expected '") + word + "'");
        if (!iequal(b, e, word)) fail(std::string("expected '") + word + "', found " + quote(b, e));
    };
    auto number = [&](float& out) {
        if (!t.next(b, e)) fail("unexpected end of file, expected a number");
        if (!parse_float(b, e, out)) fail("malformed number " + quote(b, e));
    };
    bool any_solid = false;
    while (t.next(b, e)) {
        if (!iequal(b, e, "solid")) fail("expected 'solid', found " + quote(b, e));
        any_solid = true;
        t.skip_line();  // the solid's name
        for (;;) {
            if (!t.next(b, e)) return finish(soup, name);  // a missing endsolid is tolerated
            if (iequal(b, e, "endsolid")) {
                t.skip_line();
                break;
            }
            if (!iequal(b, e, "facet")) fail("expected 'facet' or 'endsolid', found " + quote(b, e));
            expect("normal");
            float dummy;
            for (int k = 0; k < 3; ++k) number(dummy);
            expect("outer");
            expect("loop");
            poly.clear();
            std::size_t facet_line = t.line;
            for (;;) {
                if (!t.next(b, e)) fail("unexpected end of file inside a facet");
                if (iequal(b, e, "endloop")) break;
                if (!iequal(b, e, "vertex")) fail("expected 'vertex' or 'endloop', found " + quote(b, e));
                for (int k = 0; k < 3; ++k) {
                    float f;
                    number(f);
                    if (!std::isfinite(f)) fail("non-finite coordinate (NaN or infinity)");
                    poly.push_back(f);
                }
            }
            expect("endfacet");
            std::size_t nc = poly.size() / 3;
            if (nc < 3) throw InputError(name, "facet with fewer than three vertices", line_pos(facet_line));
            for (std::size_t k = 1; k + 1 < nc; ++k) {
                soup.insert(soup.end(), poly.begin(), poly.begin() + 3);
                soup.insert(soup.end(), poly.begin() + 3 * std::ptrdiff_t(k),
                            poly.begin() + 3 * std::ptrdiff_t(k + 2));
            }
        }
    }
    if (!any_solid) fail("not an STL file");
    return finish(soup, name);
}

inline char* store_le_float(char* p, float f) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    unsigned char b[4] = {static_cast<unsigned char>(u), static_cast<unsigned char>(u >> 8),
                          static_cast<unsigned char>(u >> 16), static_cast<unsigned char>(u >> 24)};
    std::memcpy(p, b, 4);
    return p + 4;
}

void unit_normal(const float* a, const float* b, const float* c, float n[3]) {
    double u[3], v[3];
    for (int k = 0; k < 3; ++k) {
        u[k] = double(b[k]) - a[k];
        v[k] = double(c[k]) - a[k];
    }
    double x = u[1] * v[2] - u[2] * v[1], y = u[2] * v[0] - u[0] * v[2], z = u[0] * v[1] - u[1] * v[0];
    double len = std::sqrt(x * x + y * y + z * z);
    if (!(len > 0) || !std::isfinite(len)) len = 1, x = y = z = 0;
    n[0] = float(x / len);
    n[1] = float(y / len);
    n[2] = float(z / len);
}

}  // namespace

Mesh parse_stl(const char* data, std::size_t size, const std::string& name) {
    // A binary file's size is exactly 84 + 50 n; that test alone tells most files apart, including
    // binary files whose header begins with "solid".
    if (size >= 84 && 84 + 50 * static_cast<uint64_t>(load_le32(data + 80)) == size)
        return parse_binary(data, size, name);
    if (looks_ascii(data, size)) return parse_ascii(data, size, name);
    if (size < 84)
        throw InputError(name, "not an STL file (too short for binary STL and not ascii 'solid ...')",
                         byte_pos(0));
    return parse_binary(data, size, name);  // trailing bytes after the last record are ignored
}

void write_stl(OutBuffer& out, const Mesh& mesh, bool ascii) {
    const std::size_t nt = mesh.num_triangles();
    const float* pos = mesh.positions.data();
    const uint32_t* tri = mesh.triangles.data();
    if (ascii) {
        out.put("solid meshcvd\n");
        for (std::size_t t = 0; t < nt; ++t) {
            const float* v[3] = {pos + 3 * std::size_t(tri[3 * t]), pos + 3 * std::size_t(tri[3 * t + 1]),
                                 pos + 3 * std::size_t(tri[3 * t + 2])};
            float n[3];
            unit_normal(v[0], v[1], v[2], n);
            char* p = out.reserve(400);
            std::memcpy(p, "  facet normal", 14);
            p += 14;
            for (int k = 0; k < 3; ++k) {
                *p++ = ' ';
                p = format_float(p, n[k]);
            }
            std::memcpy(p, "\n    outer loop\n", 16);
            p += 16;
            for (int c = 0; c < 3; ++c) {
                std::memcpy(p, "      vertex", 12);
                p += 12;
                for (int k = 0; k < 3; ++k) {
                    *p++ = ' ';
                    p = format_float(p, v[c][k]);
                }
                *p++ = '\n';
            }
            std::memcpy(p, "    endloop\n  endfacet\n", 23);
            p += 23;
            out.commit(p);
        }
        out.put("endsolid meshcvd\n");
        return;
    }
    // The 80-byte header must not begin with "solid", or naive readers take the file for ascii.
    char header[84];
    std::memset(header, ' ', 80);
    const char* text = "binary STL written by meshcvd";
    std::memcpy(header, text, std::strlen(text));
    uint32_t n32 = static_cast<uint32_t>(nt);
    unsigned char cnt[4] = {static_cast<unsigned char>(n32), static_cast<unsigned char>(n32 >> 8),
                            static_cast<unsigned char>(n32 >> 16), static_cast<unsigned char>(n32 >> 24)};
    std::memcpy(header + 80, cnt, 4);
    out.put(header, 84);
    for (std::size_t t = 0; t < nt; ++t) {
        const float* v[3] = {pos + 3 * std::size_t(tri[3 * t]), pos + 3 * std::size_t(tri[3 * t + 1]),
                             pos + 3 * std::size_t(tri[3 * t + 2])};
        float n[3];
        unit_normal(v[0], v[1], v[2], n);
        char* p = out.reserve(50);
        for (int k = 0; k < 3; ++k) p = store_le_float(p, n[k]);
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k) p = store_le_float(p, v[c][k]);
        *p++ = 0;
        *p++ = 0;
        out.commit(p);
    }
}

}  // namespace meshcvd::detail
