// libFuzzer target: a small random mesh from the bytes (few distinct coordinates so that welding,
// zero areas and duplicates happen, plus extreme values), through clean() then refine(), checking the
// promises: indices in range, maps consistent, manifold and oriented output, nothing non-finite.
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <numeric>
#include <vector>

#include "adjacency.hpp"
#include "adjacency_components.hpp"
#include "clean_detail.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/error.hpp"

using namespace meshcvd;

namespace {

struct Bytes {
    const uint8_t* p;
    std::size_t n, i = 0;
    uint8_t next() { return i < n ? p[i++] : 0; }
};

void require(bool ok) {
    if (!ok) std::abort();
}

float coordinate(uint8_t b, bool allow_non_finite) {
    if (b < 224) return 0.25f * float(b % 12);  // a coarse grid: coincident and collinear points
    switch (b % 16) {
        case 0:
            return FLT_MAX;
        case 1:
            return -FLT_MAX;
        case 2:
            return FLT_MIN;
        case 3:
            return 1e-45f;  // denormal
        case 4:
            return -0.0f;
        case 5:
            return 1e30f;
        case 6:
            return -1e30f;
        case 7:
            return 3.0f + 1e-7f;
        case 8:
            return allow_non_finite ? NAN : 1.0f;
        case 9:
            return allow_non_finite ? INFINITY : 2.0f;
        default:
            return 0.1f * float(b);
    }
}

// Every edge in at most two triangles, every vertex one fan; counts edges run twice the same way.
bool manifold(const Mesh& m, uint64_t& inconsistent) {
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    struct H {
        uint64_t key;
        uint32_t t;
        bool fwd;
    };
    std::vector<H> hs;
    for (uint32_t t = 0; t < nt; ++t)
        for (int i = 0; i < 3; ++i) {
            const uint32_t a = m.triangles[3 * t + i], b = m.triangles[3 * t + (i + 1) % 3];
            if (a == b) return false;
            hs.push_back({uint64_t(std::min(a, b)) << 32 | std::max(a, b), t, a < b});
        }
    std::sort(hs.begin(), hs.end(),
              [](const H& x, const H& y) { return x.key < y.key || (x.key == y.key && x.t < y.t); });
    std::vector<uint32_t> parent(3ull * nt);
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    };
    auto corner = [&](uint32_t t, uint32_t v) {
        for (uint32_t i = 0; i < 3; ++i)
            if (m.triangles[3 * t + i] == v) return 3 * t + i;
        std::abort();
    };
    inconsistent = 0;
    for (std::size_t i = 0; i < hs.size();) {
        std::size_t j = i;
        while (j < hs.size() && hs[j].key == hs[i].key) ++j;
        if (j - i > 2) return false;
        if (j - i == 2) {
            inconsistent += hs[i].fwd == hs[i + 1].fwd;
            for (uint32_t v : {uint32_t(hs[i].key >> 32), uint32_t(hs[i].key)}) {
                const uint32_t x = find(corner(hs[i].t, v)), y = find(corner(hs[i + 1].t, v));
                if (x != y) parent[x] = y;
            }
        }
        i = j;
    }
    std::vector<uint32_t> root(m.num_vertices(), UINT32_MAX);
    for (uint32_t h = 0; h < 3 * nt; ++h) {
        const uint32_t v = m.triangles[h], r = find(h);
        if (root[v] == UINT32_MAX) root[v] = r;
        if (root[v] != r) return false;
    }
    return true;
}

void check_basic(const Mesh& m, bool finite) {
    require(m.positions.size() % 3 == 0 && m.triangles.size() % 3 == 0);
    for (uint32_t x : m.triangles) require(x < m.num_vertices());
    if (finite)
        for (float x : m.positions) require(std::isfinite(x));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
    Bytes in{data, size};
    const uint8_t flags = in.next(), share = in.next();
    const uint32_t nv = 1 + in.next() % 48, nt = in.next() % 96;
    const bool allow_non_finite = flags & 0x80;
    Mesh m;
    for (uint32_t i = 0; i < 3 * nv; ++i) m.positions.push_back(coordinate(in.next(), allow_non_finite));
    for (uint32_t i = 0; i < 3 * nt; ++i) {
        uint8_t b = in.next();
        // Mostly nearby indices (so triangles share edges), sometimes anything.
        m.triangles.push_back(b < 200 ? (i / 3 + b % 5) % nv : b % nv);
    }
    // Sometimes repeat earlier triangles, in either orientation.
    const uint32_t repeats = in.next() % 8;
    for (uint32_t r = 0; r < repeats && nt > 0; ++r) {
        const uint32_t t = in.next() % nt;
        const uint32_t a = m.triangles[3 * t], b = m.triangles[3 * t + 1], c = m.triangles[3 * t + 2];
        if (r % 2)
            m.triangles.insert(m.triangles.end(), {a, c, b});
        else
            m.triangles.insert(m.triangles.end(), {b, c, a});
    }

    CleanOptions o;
    o.weld = !(flags & 1);
    o.drop_unreferenced = !(flags & 2);
    o.drop_degenerate = !(flags & 4);
    o.drop_duplicates = !(flags & 8);
    o.split_nonmanifold = !(flags & 16);
    o.orient = !(flags & 32);
    o.check_finite = !(flags & 64) || !allow_non_finite;
    o.min_component_share = share < 128 ? 0 : (share - 128) / 256.0;

    CleanResult r;
    try {
        r = clean(m, o);
    } catch (const Error&) {
        require(allow_non_finite && o.check_finite);
        return 0;
    }
    bool finite = true;
    for (float x : m.positions) finite &= std::isfinite(x);
    check_basic(r.mesh, finite);
    {
        // The fast path for manifold input gives what the general one gives, and what it hands out is
        // the output's own adjacency (and components).
        Adjacency adj;
        Components comps;
        const CleanResult g = detail::clean(m, o, &adj, &comps, false), f = detail::clean(m, o, &adj, &comps);
        require(f.mesh.triangles == r.mesh.triangles && g.mesh.triangles == r.mesh.triangles);
        require(f.triangle_origin == r.triangle_origin && g.triangle_origin == r.triangle_origin);
        require(f.vertex_of_input_vertex == r.vertex_of_input_vertex &&
                g.vertex_of_input_vertex == r.vertex_of_input_vertex);
        require(f.mesh.positions.size() == r.mesh.positions.size() &&
                g.mesh.positions.size() == r.mesh.positions.size());
        require(r.mesh.positions.empty() ||
                (std::memcmp(f.mesh.positions.data(), r.mesh.positions.data(), 4 * r.mesh.positions.size()) == 0 &&
                 std::memcmp(g.mesh.positions.data(), r.mesh.positions.data(), 4 * r.mesh.positions.size()) == 0));
        require(g.report.flipped_triangles == r.report.flipped_triangles &&
                g.report.components == r.report.components);
        // A mesh handed over (the command's path) is remapped and compacted in place: the same result,
        // with the identity maps left empty.
        {
            Mesh copy = m;
            Adjacency adj2;
            Components comps2;
            const CleanResult h = detail::clean(copy, o, &adj2, &comps2, true, &copy);
            require(h.mesh.triangles == r.mesh.triangles);
            require(h.mesh.positions.size() == r.mesh.positions.size() &&
                    (r.mesh.positions.empty() ||
                     std::memcmp(h.mesh.positions.data(), r.mesh.positions.data(), 4 * r.mesh.positions.size()) == 0));
            require(h.triangle_origin == r.triangle_origin ||
                    (h.triangle_origin.empty() && r.triangle_origin.size() == m.num_triangles()));
            require(h.vertex_of_input_vertex == r.vertex_of_input_vertex ||
                    (h.vertex_of_input_vertex.empty() && r.mesh.num_vertices() == m.num_vertices()));
        }
        if (adj.num_triangles > 0) {
            const Adjacency want = build_adjacency(r.mesh);
            require(adj.num_vertices == want.num_vertices && adj.num_edges == want.num_edges);
            require(adj.vt_offsets == want.vt_offsets && adj.vt_tris == want.vt_tris);
            require(adj.edge_verts == want.edge_verts && adj.tri_edges == want.tri_edges);
            require(adj.et_offsets == want.et_offsets && adj.et_tris == want.et_tris);
            require(adj.tri_neighbors == want.tri_neighbors);
            if (comps.count > 0) {
                const Components c = triangle_components(r.mesh, adj);
                require(c.count == comps.count && c.of_triangle == comps.of_triangle);
                require(c.area.size() == comps.area.size() &&
                        (c.area.empty() || std::memcmp(c.area.data(), comps.area.data(), 8 * c.area.size()) == 0));
            }
        }
    }
    require(r.triangle_origin.size() == r.mesh.num_triangles());
    for (uint32_t x : r.triangle_origin) require(x < m.num_triangles());
    require(std::is_sorted(r.triangle_origin.begin(), r.triangle_origin.end()));
    require(r.vertex_of_input_vertex.size() == m.num_vertices());
    for (uint32_t v = 0; v < nv; ++v) {
        const uint32_t w = r.vertex_of_input_vertex[v];
        if (w == kInvalid) continue;
        require(w < r.mesh.num_vertices());
        for (int k = 0; k < 3; ++k) {
            const float a = r.mesh.positions[3 * w + k], b = m.positions[3 * v + k];
            require(a == b || (std::isnan(a) && std::isnan(b)));
        }
    }
    // Each output triangle is its input triangle (through the vertex map), maybe with two corners swapped.
    for (std::size_t t = 0; t < r.mesh.num_triangles() && o.split_nonmanifold == false; ++t) {
        const uint32_t s = r.triangle_origin[t];
        uint32_t a[3], b[3];
        for (int k = 0; k < 3; ++k) {
            a[k] = r.vertex_of_input_vertex[m.triangles[3 * s + k]];
            b[k] = r.mesh.triangles[3 * t + k];
        }
        std::sort(a, a + 3);
        std::sort(b, b + 3);
        require(std::equal(a, a + 3, b));
    }
    const bool full = o.drop_degenerate && o.split_nonmanifold;
    uint64_t inconsistent = 0;
    if (full) {
        require(manifold(r.mesh, inconsistent));
        if (o.orient && r.report.non_orientable_components == 0) require(inconsistent == 0);
        if (o.drop_unreferenced) {
            std::vector<uint8_t> used(r.mesh.num_vertices(), 0);
            for (uint32_t x : r.mesh.triangles) used[x] = 1;
            for (uint8_t u : used) require(u);
        }
        // Cleaning a clean mesh changes nothing (copies made by cutting would weld again).
        if (r.report.vertex_copies == 0 && o.weld) {
            CleanOptions again = o;
            again.min_component_share = 0;
            const CleanResult r2 = clean(r.mesh, again);
            require(r2.mesh.triangles == r.mesh.triangles &&
                    r2.mesh.positions.size() == r.mesh.positions.size());
            require(r.mesh.positions.empty() || std::memcmp(r2.mesh.positions.data(), r.mesh.positions.data(),
                                                            4 * r.mesh.positions.size()) == 0);
        }
    }

    if (!finite || !full) return 0;
    RefineOptions ro;
    ro.min_triangles = r.mesh.num_triangles() * (1 + in.next() % 20);
    ro.max_edge_ratio = (in.next() % 8) * 0.5;
    ro.max_triangles = 4000;
    try {
        const RefineResult f = refine(r.mesh, ro);
        check_basic(f.mesh, true);
        require(f.triangle_origin.size() == f.mesh.num_triangles());
        for (uint32_t x : f.triangle_origin) require(x < r.mesh.num_triangles());
        require(f.mesh.num_triangles() >= ro.min_triangles);
        require(f.mesh.num_triangles() <= ro.max_triangles);
        // Kept duplicates (two triangles on the same three edges) legitimately subdivide into
        // non-manifold edges; without them refining keeps the mesh manifold and oriented.
        uint64_t inc2 = 0;
        if (o.drop_duplicates) {
            require(manifold(f.mesh, inc2));
            if (inconsistent == 0) require(inc2 == 0);
        }
    } catch (const JobError&) {
        require(ro.min_triangles > ro.max_triangles / 4);  // only when 4x steps cannot stay under the limit
    }
    return 0;
}
