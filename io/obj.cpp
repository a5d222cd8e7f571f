// Wavefront OBJ: only `v` and `f` lines matter; faces may be `v`, `v/t`, `v//n` or `v/t/n`, with
// 1-based or negative (relative to the vertices read so far) indices. Polygons are fan-triangulated.

#include <charconv>
#include <cmath>

#include "io_detail.hpp"

namespace meshcvd::detail {

Mesh parse_obj(const char* data, std::size_t size, const std::string& name) {
    Mesh m;
    const char* p = data;
    const char* end = data + size;
    std::size_t line = 0;
    std::vector<uint32_t> corners;
    // Positive indices may refer to vertices defined further down (the format does not forbid it), so
    // they are checked once all vertices are known; the largest one and its line are remembered.
    uint64_t max_index = 0;
    std::size_t max_line = 0;
    {
        // A quick first pass counting "v " and "f " lines lets both arrays be allocated once.
        std::size_t nv = 0, nf = 0;
        for (const char* s = data; s < end;) {
            const char* t = skip_blanks(s, end);
            if (t + 1 < end && is_blank(t[1])) {
                nv += t[0] == 'v';
                nf += t[0] == 'f';
            }
            const char* nl =
                static_cast<const char*>(std::memchr(t, '\n', static_cast<std::size_t>(end - t)));
            s = nl ? nl + 1 : end;
        }
        reserve_huge(m.positions, 3 * nv);
        reserve_huge(m.triangles, 3 * nf);
    }
    while (p < end) {
        ++line;
        const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<std::size_t>(end - p)));
        const char* le = nl ? nl : end;
        const char* q = skip_blanks(p, le);
        p = nl ? nl + 1 : end;
        if (q == le || (q + 1 < le && !is_blank(q[1]))) continue;  // not the keyword "v" or "f"
        if (q[0] == 'v') {
            float xyz[3];
            q += 1;
            for (int c = 0; c < 3; ++c) {
                q = skip_blanks(q, le);
                const char* r = q == le ? nullptr : parse_float(q, le, xyz[c]);
                if (!r) {
                    throw InputError(name,
                                     q == le ? "vertex with fewer than three coordinates"
                                             : "malformed number " + quote(q, skip_token(q, le)),
                                     line_pos(line));
                }
                if (!std::isfinite(xyz[c]))
                    throw InputError(name, "non-finite coordinate (NaN or infinity)", line_pos(line));
                q = r;
            }
            if (m.positions.size() / 3 >= kInvalid - 1)
                throw InputError(name, "too many vertices for 32-bit indices", line_pos(line));
            m.positions.insert(m.positions.end(), xyz, xyz + 3);
        } else if (q[0] == 'f') {
            q += 1;
            corners.clear();
            const int64_t nv = static_cast<int64_t>(m.positions.size() / 3);
            for (;;) {
                q = skip_blanks(q, le);
                if (q == le) break;
                int64_t v;
                const char* r = parse_int(q, le, v, '/');
                if (!r)
                    throw InputError(name, "malformed face corner " + quote(q, skip_token(q, le)),
                                     line_pos(line));
                if (v == 0) throw InputError(name, "vertex index 0 (OBJ indices start at 1)", line_pos(line));
                int64_t idx;
                if (v < 0) {
                    idx = nv + v;
                    if (idx < 0)
                        throw InputError(
                            name, "relative vertex index " + std::to_string(v) + " before the first vertex",
                            line_pos(line));
                } else {
                    idx = v - 1;
                    if (static_cast<uint64_t>(v) > max_index) {
                        max_index = static_cast<uint64_t>(v);
                        max_line = line;
                    }
                    if (v >= int64_t(kInvalid))
                        throw InputError(name, "vertex index " + std::to_string(v) + " out of range",
                                         line_pos(line));
                }
                corners.push_back(static_cast<uint32_t>(idx));
                // the texture and normal parts ("/t", "//n", "/t/n") are not needed: skip to the blank
                q = skip_token(r, le);
            }
            if (corners.size() < 3)
                throw InputError(name, "face with fewer than three corners", line_pos(line));
            for (std::size_t k = 1; k + 1 < corners.size(); ++k) {
                m.triangles.push_back(corners[0]);
                m.triangles.push_back(corners[k]);
                m.triangles.push_back(corners[k + 1]);
            }
        }
    }
    if (max_index > m.positions.size() / 3)
        throw InputError(name,
                         "vertex index " + std::to_string(max_index) + " out of range (the file has " +
                             std::to_string(m.positions.size() / 3) + " vertices)",
                         line_pos(max_line));
    if (m.triangles.empty()) throw InputError(name, "no triangles");
    return m;
}

void write_obj(OutBuffer& out, const Mesh& mesh) {
    out.put("# written by meshcvd\n");
    const std::size_t nv = mesh.num_vertices(), nt = mesh.num_triangles();
    for (std::size_t i = 0; i < nv; ++i) {
        char* p = out.reserve(80);
        *p++ = 'v';
        for (int c = 0; c < 3; ++c) {
            *p++ = ' ';
            p = format_float(p, mesh.positions[3 * i + std::size_t(c)]);
        }
        *p++ = '\n';
        out.commit(p);
    }
    for (std::size_t t = 0; t < nt; ++t) {
        char* p = out.reserve(80);
        *p++ = 'f';
        for (int c = 0; c < 3; ++c) {
            *p++ = ' ';
            p = format_uint(p, uint64_t(mesh.triangles[3 * t + std::size_t(c)]) + 1);
        }
        *p++ = '\n';
        out.commit(p);
    }
}

}  // namespace meshcvd::detail
