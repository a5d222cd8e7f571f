// clean() and refine(): every defect built by hand, its count in the report checked, and the output
// verified manifold and consistently oriented by a small checker of its own (sorting half-edges).
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "adjacency.hpp"
#include "adjacency_components.hpp"
#include "clean_detail.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/quality.hpp"

using namespace meshcvd;

namespace {

struct Check {
    uint64_t nonmanifold_edges = 0, nonmanifold_vertices = 0, inconsistent_edges = 0, boundary_edges = 0;
    uint64_t bad_indices = 0, repeated = 0, non_finite = 0;
    bool ok() const {
        return nonmanifold_edges == 0 && nonmanifold_vertices == 0 && bad_indices == 0 && repeated == 0 &&
               non_finite == 0;
    }
};

// Independent of the library: half-edges sorted by undirected key; fans by union-find on corners
// through edges of exactly two triangles.
Check check(const Mesh& m) {
    Check c;
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices()),
                   nt = static_cast<uint32_t>(m.num_triangles());
    for (float x : m.positions) c.non_finite += !std::isfinite(x);
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t* v = &m.triangles[3 * t];
        for (int i = 0; i < 3; ++i) c.bad_indices += v[i] >= nv;
        c.repeated += v[0] == v[1] || v[1] == v[2] || v[0] == v[2];
    }
    if (c.bad_indices || c.repeated) return c;
    struct H {
        uint64_t key;
        uint32_t t;
        bool fwd;
    };
    std::vector<H> hs;
    for (uint32_t t = 0; t < nt; ++t)
        for (int i = 0; i < 3; ++i) {
            uint32_t a = m.triangles[3 * t + i], b = m.triangles[3 * t + (i + 1) % 3];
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
        ADD_FAILURE() << "corner";
        return 0u;
    };
    for (std::size_t i = 0; i < hs.size();) {
        std::size_t j = i;
        while (j < hs.size() && hs[j].key == hs[i].key) ++j;
        const std::size_t k = j - i;
        if (k == 1) ++c.boundary_edges;
        if (k > 2) ++c.nonmanifold_edges;
        if (k == 2) {
            if (hs[i].fwd == hs[i + 1].fwd) ++c.inconsistent_edges;
            for (uint32_t v : {uint32_t(hs[i].key >> 32), uint32_t(hs[i].key)}) {
                uint32_t x = find(corner(hs[i].t, v)), y = find(corner(hs[i + 1].t, v));
                if (x != y) parent[x] = y;
            }
        }
        i = j;
    }
    std::vector<uint32_t> root_of_vertex(nv, UINT32_MAX);
    std::vector<uint8_t> counted(nv, 0);
    for (uint32_t h = 0; h < 3 * nt; ++h) {
        const uint32_t v = m.triangles[h], r = find(h);
        if (root_of_vertex[v] == UINT32_MAX)
            root_of_vertex[v] = r;
        else if (root_of_vertex[v] != r && !counted[v]) {
            counted[v] = 1;
            ++c.nonmanifold_vertices;
        }
    }
    return c;
}

double signed_volume(const Mesh& m) {
    double vol = 0;
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        const float* a = &m.positions[3 * m.triangles[3 * t]];
        const float* b = &m.positions[3 * m.triangles[3 * t + 1]];
        const float* c = &m.positions[3 * m.triangles[3 * t + 2]];
        vol += (a[0] * (double(b[1]) * c[2] - double(b[2]) * c[1]) -
                a[1] * (double(b[0]) * c[2] - double(b[2]) * c[0]) +
                a[2] * (double(b[0]) * c[1] - double(b[1]) * c[0])) /
               6.0;
    }
    return vol;
}

double area(const Mesh& m) {
    double s = 0;
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        const float* a = &m.positions[3 * m.triangles[3 * t]];
        const float* b = &m.positions[3 * m.triangles[3 * t + 1]];
        const float* c = &m.positions[3 * m.triangles[3 * t + 2]];
        double u[3], v[3];
        for (int k = 0; k < 3; ++k) u[k] = double(b[k]) - a[k], v[k] = double(c[k]) - a[k];
        double x = u[1] * v[2] - u[2] * v[1], y = u[2] * v[0] - u[0] * v[2], z = u[0] * v[1] - u[1] * v[0];
        s += 0.5 * std::sqrt(x * x + y * y + z * z);
    }
    return s;
}

uint32_t add_vertex(Mesh& m, double x, double y, double z) {
    m.positions.push_back(float(x));
    m.positions.push_back(float(y));
    m.positions.push_back(float(z));
    return static_cast<uint32_t>(m.num_vertices() - 1);
}
void add_triangle(Mesh& m, uint32_t a, uint32_t b, uint32_t c) {
    m.triangles.insert(m.triangles.end(), {a, b, c});
}

// Every triangle with its own three vertices, as an STL file is.
Mesh soup(const Mesh& m) {
    Mesh s;
    for (uint32_t x : m.triangles) {
        s.positions.insert(s.positions.end(), &m.positions[3 * x], &m.positions[3 * x] + 3);
        s.triangles.push_back(static_cast<uint32_t>(s.triangles.size()));
    }
    return s;
}

// Minimal reader for the shared meshes (binary little-endian PLY, float xyz, uchar/int lists); the
// project's reader is tested elsewhere, and this keeps the test independent of it.
bool read_shared_ply(const std::string& path, Mesh& m) {
    std::ifstream f(path, std::ios::binary);
    if (!f) return false;
    std::string line;
    uint64_t nv = 0, nf = 0;
    while (std::getline(f, line)) {
        std::istringstream ls(line);
        std::string w, what;
        ls >> w;
        if (w == "element") {
            ls >> what;
            (what == "vertex" ? nv : nf) = 0;
            ls >> (what == "vertex" ? nv : nf);
        }
        if (w == "end_header") break;
    }
    m.positions.resize(3 * nv);
    f.read(reinterpret_cast<char*>(m.positions.data()), std::streamsize(12 * nv));
    for (uint64_t i = 0; i < nf && f; ++i) {
        unsigned char n = 0;
        f.read(reinterpret_cast<char*>(&n), 1);
        std::vector<int32_t> idx(n);
        f.read(reinterpret_cast<char*>(idx.data()), std::streamsize(4 * n));
        for (int k = 1; k + 1 < n; ++k)
            add_triangle(m, uint32_t(idx[0]), uint32_t(idx[k]), uint32_t(idx[k + 1]));
    }
    return bool(f);
}

}  // namespace

TEST(Clean, CleanMeshPassesUnchanged) {
    const Mesh m = make_torus(4000);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.mesh.triangles, m.triangles);
    EXPECT_EQ(r.mesh.positions, m.positions);
    const CleanReport& p = r.report;
    EXPECT_EQ(p.welded_vertices + p.unreferenced_vertices + p.degenerate_triangles + p.duplicate_triangles +
                  p.nonmanifold_edges_cut + p.nonmanifold_vertices_cut + p.vertex_copies +
                  p.flipped_triangles + p.non_orientable_components,
              0u);
    EXPECT_EQ(p.components, 1u);
    for (uint32_t t = 0; t < r.triangle_origin.size(); ++t) ASSERT_EQ(r.triangle_origin[t], t);
}

TEST(Clean, WeldsTriangleSoup) {
    const Mesh m = make_sphere(2000, 0.3);
    const Mesh s = soup(m);
    const CleanResult r = clean(s);
    EXPECT_EQ(r.report.welded_vertices, s.num_vertices() - m.num_vertices());
    EXPECT_EQ(r.mesh.num_vertices(), m.num_vertices());
    EXPECT_EQ(r.mesh.num_triangles(), m.num_triangles());
    EXPECT_TRUE(check(r.mesh).ok());
    EXPECT_EQ(check(r.mesh).boundary_edges, 0u);
    // Every input corner maps to an output vertex at the same position.
    for (uint32_t v = 0; v < s.num_vertices(); ++v) {
        const uint32_t w = r.vertex_of_input_vertex[v];
        ASSERT_NE(w, kInvalid);
        for (int k = 0; k < 3; ++k) ASSERT_EQ(r.mesh.positions[3 * w + k], s.positions[3 * v + k]);
    }
    // Survivors keep input order: the first occurrence of each position keeps its rank.
    uint32_t seen = 0;
    for (uint32_t v = 0; v < s.num_vertices(); ++v) {
        const uint32_t w = r.vertex_of_input_vertex[v];
        ASSERT_LE(w, seen) << v;
        if (w == seen) ++seen;
    }
    // Without welding nothing merges and the soup stays a soup.
    CleanOptions o;
    o.weld = false;
    const CleanResult raw = clean(s, o);
    EXPECT_EQ(raw.report.welded_vertices, 0u);
    EXPECT_EQ(raw.mesh.num_vertices(), s.num_vertices());
}

TEST(Clean, NegativeZeroWeldsWithZero) {
    Mesh m;
    add_vertex(m, 0, 0, 0);
    add_vertex(m, 1, 0, 0);
    add_vertex(m, 0, 1, 0);
    add_vertex(m, -0.0, 0, -0.0);
    add_vertex(m, 1, 1, 0);
    add_triangle(m, 0, 1, 2);
    add_triangle(m, 2, 1, 4);
    add_triangle(m, 3, 1, 4);  // would be a flap over the first two if not welded with vertex 0
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.welded_vertices, 1u);
    EXPECT_EQ(r.vertex_of_input_vertex[3], r.vertex_of_input_vertex[0]);
}

TEST(Clean, DropsUnreferencedVertex) {
    Mesh m = make_grid(3, 3);
    const uint32_t extra = add_vertex(m, 5, 5, 5);
    std::rotate(m.positions.begin(), m.positions.end() - 3, m.positions.end());  // make it vertex 0
    for (uint32_t& x : m.triangles) ++x;
    (void)extra;
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.unreferenced_vertices, 1u);
    EXPECT_EQ(r.vertex_of_input_vertex[0], kInvalid);
    EXPECT_EQ(r.vertex_of_input_vertex[1], 0u);
    EXPECT_EQ(r.mesh.num_vertices(), m.num_vertices() - 1);
    CleanOptions o;
    o.drop_unreferenced = false;
    EXPECT_EQ(clean(m, o).mesh.num_vertices(), m.num_vertices());
}

TEST(Clean, DropsZeroAreaAndRepeatedIndex) {
    Mesh m = make_grid(2, 2);
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    const uint32_t p = add_vertex(m, 0.25, 0, 0);  // on the edge y = 0, between grid vertices 0 and 1
    add_triangle(m, 0, p, 1);                      // zero area, three distinct indices
    add_triangle(m, 3, 3, 4);                      // repeated index
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.degenerate_triangles, 2u);
    EXPECT_EQ(r.mesh.num_triangles(), nt);
    EXPECT_EQ(r.report.unreferenced_vertices, 1u);  // p lost its only triangle
    // A near-zero sliver stays.
    Mesh s = make_grid(2, 2);
    const uint32_t q = add_vertex(s, 0.25, -1e-6, 0);
    add_triangle(s, 0, q, 1);
    EXPECT_EQ(clean(s).report.degenerate_triangles, 0u);
    // Switched off, both stay (the repeated-index one takes no part in cutting or orienting).
    CleanOptions o;
    o.drop_degenerate = false;
    const CleanResult k = clean(m, o);
    EXPECT_EQ(k.report.degenerate_triangles, 0u);
    EXPECT_EQ(k.mesh.num_triangles(), nt + 2);
}

TEST(Clean, DropsDuplicatesKeepingTheFirst) {
    Mesh m = make_grid(2, 2);
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    const uint32_t* t1 = &m.triangles[3];
    const uint32_t a = t1[0], b = t1[1], c = t1[2];
    add_triangle(m, b, c, a);  // same orientation, rotated
    add_triangle(m, a, c, b);  // opposite orientation
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.duplicate_triangles, 2u);
    ASSERT_EQ(r.mesh.num_triangles(), nt);
    EXPECT_EQ(r.triangle_origin[1], 1u);
    EXPECT_TRUE(check(r.mesh).ok());
    CleanOptions o;
    o.drop_duplicates = false;
    const CleanResult k = clean(m, o);
    EXPECT_EQ(k.mesh.num_triangles(), nt + 2);
    EXPECT_TRUE(check(k.mesh).ok());  // still cut into a manifold
}

TEST(Clean, CutsThreeTrianglesOnOneEdge) {
    Mesh m;
    const uint32_t a = add_vertex(m, 0, 0, 0), b = add_vertex(m, 0, 0, 1);
    const uint32_t p = add_vertex(m, 1, 0, 0.5), q = add_vertex(m, -1, 0, 0.5), s = add_vertex(m, 0, 1, 0.5);
    add_triangle(m, a, b, p);
    add_triangle(m, b, a, q);
    add_triangle(m, b, a, s);
    ASSERT_EQ(check(m).nonmanifold_edges, 1u);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.nonmanifold_edges_cut, 1u);
    EXPECT_EQ(r.report.nonmanifold_vertices_cut, 0u);
    EXPECT_EQ(r.report.vertex_copies, 2u);
    EXPECT_EQ(r.mesh.num_vertices(), 7u);
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.inconsistent_edges, 0u);
    // The kept pair is the first triangle and the first one running the edge the other way.
    EXPECT_EQ(r.vertex_of_input_vertex[a], a);
    EXPECT_EQ(r.mesh.triangles[0], a);
    EXPECT_EQ(r.mesh.triangles[4], a);
    EXPECT_NE(r.mesh.triangles[7], a);
    EXPECT_EQ(r.triangle_origin, (std::vector<uint32_t>{0, 1, 2}));
}

TEST(Clean, CutsFourTrianglesOnOneEdgeIntoTwoPairs) {
    Mesh m;
    const uint32_t a = add_vertex(m, 0, 0, 0), b = add_vertex(m, 0, 0, 1);
    for (int k = 0; k < 4; ++k) {
        const double ang = k * 1.5707963;
        const uint32_t p = add_vertex(m, std::cos(ang), std::sin(ang), 0.5);
        if (k % 2 == 0)
            add_triangle(m, a, b, p);
        else
            add_triangle(m, b, a, p);
    }
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.nonmanifold_edges_cut, 1u);
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.boundary_edges, 2u * 4u);  // two manifold edges left: 4 triangles x 3 edges - 2 x 2
    EXPECT_EQ(c.inconsistent_edges, 0u);
}

TEST(Clean, CutsBookOfManyPages) {
    // 200 pages on one spine: more triangles than the vertex-list scan handles (sorted path).
    Mesh m;
    add_vertex(m, 0, 0, 0);
    add_vertex(m, 0, 0, 1);
    const uint32_t pages = 200;
    for (uint32_t i = 0; i < pages; ++i) {
        const double a = 6.283185307 * i / pages;
        add_triangle(m, 0, 1, add_vertex(m, std::cos(a), std::sin(a), 0.5));
    }
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.nonmanifold_edges_cut, 1u);
    EXPECT_EQ(r.report.vertex_copies, 2u * (pages / 2 - 1));  // pages pair up; each extra pair its own spine
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.inconsistent_edges, 0u);
    EXPECT_EQ(r.report.components, pages / 2);
    // Refining the raw book splits every page on the shared spine.
    RefineOptions o;
    o.min_triangles = 4 * pages;
    const RefineResult f = refine(m, o);
    EXPECT_EQ(f.mesh.num_triangles(), 4u * pages);
    EXPECT_EQ(f.mesh.num_vertices(), m.num_vertices() + 1 + 2 * pages);  // one spine midpoint
    EXPECT_TRUE(check(f.mesh).bad_indices == 0);
}

TEST(Clean, CutsFinOnClosedTetrahedron) {
    // The fin pairs with one tetrahedron face on their edge; the cut-off face still reaches the kept
    // pair around both ends of the edge (through the tetrahedron), so splitting fans once is not
    // enough and the face has to be isolated at one end.
    Mesh m;
    add_vertex(m, 0, 0, 0);
    add_vertex(m, 1, 0, 0);
    add_vertex(m, 0, 1, 0);
    add_vertex(m, 0, 0, 1);
    add_vertex(m, -1, -1, 0.5);
    add_triangle(m, 0, 3, 4);  // the fin, first
    add_triangle(m, 0, 2, 1);
    add_triangle(m, 0, 1, 3);
    add_triangle(m, 0, 3, 2);
    add_triangle(m, 1, 2, 3);
    ASSERT_EQ(check(m).nonmanifold_edges, 1u);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.nonmanifold_edges_cut, 1u);
    EXPECT_GE(r.report.vertex_copies, 1u);
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.inconsistent_edges, 0u);
    EXPECT_EQ(r.mesh.num_triangles(), 5u);
}

TEST(Clean, SplitsBowtieVertex) {
    Mesh m;
    const uint32_t o = add_vertex(m, 0, 0, 0);
    add_vertex(m, 1, 0, 0);
    add_vertex(m, 1, 1, 0);
    add_vertex(m, -1, 0, 0);
    add_vertex(m, -1, -1, 0);
    add_triangle(m, o, 1, 2);
    add_triangle(m, o, 3, 4);
    ASSERT_EQ(check(m).nonmanifold_vertices, 1u);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.nonmanifold_vertices_cut, 1u);
    EXPECT_EQ(r.report.nonmanifold_edges_cut, 0u);
    EXPECT_EQ(r.report.vertex_copies, 1u);
    EXPECT_EQ(r.mesh.num_vertices(), 6u);
    EXPECT_TRUE(check(r.mesh).ok());
    EXPECT_EQ(r.report.components, 2u);
    // The copy sits where the original was.
    for (int k = 0; k < 3; ++k) EXPECT_EQ(r.mesh.positions[3 * 5 + k], m.positions[k]);
    CleanOptions off;
    off.split_nonmanifold = false;
    EXPECT_EQ(check(clean(m, off).mesh).nonmanifold_vertices, 1u);
}

TEST(Clean, TwoConesTouchingAtTheirApex) {
    // Two closed fans sharing the apex: each cone is a manifold disk; the apex has two fans.
    Mesh m;
    const uint32_t apex = add_vertex(m, 0, 0, 0);
    for (int side = -1; side <= 1; side += 2) {
        const uint32_t first = static_cast<uint32_t>(m.num_vertices());
        for (int k = 0; k < 6; ++k) add_vertex(m, std::cos(k * 1.0471976), std::sin(k * 1.0471976), side);
        for (uint32_t k = 0; k < 6; ++k) add_triangle(m, apex, first + k, first + (k + 1) % 6);
    }
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.nonmanifold_vertices_cut, 1u);
    EXPECT_TRUE(check(r.mesh).ok());
    EXPECT_EQ(r.mesh.num_vertices(), 14u);
}

TEST(Clean, FixesOneFlippedTriangle) {
    Mesh m = make_grid(6, 6);
    std::swap(m.triangles[3 * 17 + 1], m.triangles[3 * 17 + 2]);
    ASSERT_GT(check(m).inconsistent_edges, 0u);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.flipped_triangles, 1u);
    EXPECT_EQ(check(r.mesh).inconsistent_edges, 0u);
    EXPECT_EQ(r.mesh.triangles, make_grid(6, 6).triangles);
    CleanOptions o;
    o.orient = false;
    EXPECT_EQ(clean(m, o).mesh.triangles, m.triangles);
}

TEST(Clean, TurnsInsideOutSphereOutward) {
    Mesh m = make_sphere(3000, 0.5);
    ASSERT_GT(signed_volume(m), 0);
    for (std::size_t t = 0; t < m.num_triangles(); ++t)
        std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.flipped_triangles, m.num_triangles());
    EXPECT_GT(signed_volume(r.mesh), 0);
    EXPECT_EQ(check(r.mesh).inconsistent_edges, 0u);
    // Half of it flipped: the closed sphere still comes out outward, whichever half was wrong.
    Mesh h = make_sphere(3000, 0.5);
    for (std::size_t t = 0; t < h.num_triangles(); t += 2)
        std::swap(h.triangles[3 * t + 1], h.triangles[3 * t + 2]);
    const CleanResult rh = clean(h);
    EXPECT_GT(signed_volume(rh.mesh), 0);
    EXPECT_EQ(check(rh.mesh).inconsistent_edges, 0u);
}

TEST(Clean, OpenComponentKeepsMajorityOrientation) {
    Mesh m = make_grid(4, 4);
    // Flip all but a few: the few get flipped back.
    for (std::size_t t = 3; t < m.num_triangles(); ++t)
        std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.flipped_triangles, 3u);
    EXPECT_EQ(check(r.mesh).inconsistent_edges, 0u);
}

TEST(Clean, MoebiusStripIsNonOrientable) {
    Mesh m;
    const int n = 24;
    for (int i = 0; i < n; ++i) {
        const double th = 2 * 3.14159265358979 * i / n;
        for (double w : {0.3, -0.3}) {
            const double rr = 1 + w * std::cos(th / 2);
            add_vertex(m, rr * std::cos(th), rr * std::sin(th), w * std::sin(th / 2));
        }
    }
    for (int i = 0; i < n; ++i) {
        const uint32_t t0 = 2 * i, b0 = 2 * i + 1;
        uint32_t t1 = 2 * (i + 1), b1 = 2 * (i + 1) + 1;
        if (i == n - 1) t1 = 1, b1 = 0;  // the half twist
        add_triangle(m, t0, b0, b1);
        add_triangle(m, t0, b1, t1);
    }
    ASSERT_TRUE(check(m).ok());
    const CleanResult r = clean(m);
    EXPECT_EQ(r.report.non_orientable_components, 1u);
    EXPECT_EQ(r.report.flipped_triangles, 0u);
    EXPECT_EQ(r.mesh.triangles, m.triangles);  // left as it is
    EXPECT_TRUE(check(r.mesh).ok());
}

TEST(Clean, DropsSmallComponents) {
    Mesh m = make_sphere(2000, 0);
    Mesh speck = make_sphere(100, 0);
    const uint32_t base = static_cast<uint32_t>(m.num_vertices());
    for (std::size_t i = 0; i < speck.positions.size(); ++i)
        m.positions.push_back(speck.positions[i] * 0.05f + 3);
    for (uint32_t x : speck.triangles) m.triangles.push_back(base + x);
    CleanOptions o;
    o.min_component_share = 0.01;
    const CleanResult r = clean(m, o);
    EXPECT_EQ(r.report.components, 2u);
    EXPECT_EQ(r.report.dropped_components, 1u);
    EXPECT_EQ(r.report.dropped_triangles, speck.num_triangles());
    EXPECT_EQ(r.mesh.num_vertices(), base);
    EXPECT_EQ(r.vertex_of_input_vertex[base], kInvalid);
    EXPECT_EQ(clean(m).report.dropped_components, 0u);

    const Components c = triangle_components(m);
    ASSERT_EQ(c.count, 2u);
    EXPECT_EQ(c.of_triangle.front(), 0u);
    EXPECT_EQ(c.of_triangle.back(), 1u);
    EXPECT_NEAR(c.area[0] + c.area[1], area(m), 1e-9 * area(m));
    EXPECT_GT(c.area[0], 100 * c.area[1]);
}

TEST(Clean, RejectsBadInput) {
    Mesh m = make_grid(2, 2);
    Mesh bad_index = m;
    bad_index.triangles[4] = 1000;
    EXPECT_THROW(clean(bad_index), InputError);
    Mesh nan = m;
    nan.positions[5] = std::nanf("");
    EXPECT_THROW(clean(nan), InputError);
    Mesh inf = m;
    inf.positions[0] = INFINITY;
    try {
        clean(inf);
        ADD_FAILURE() << "no throw";
    } catch (const InputError& e) {
        EXPECT_EQ(e.position(), "vertex 0");
    }
    CleanOptions o;
    o.check_finite = false;
    EXPECT_NO_THROW(clean(inf, o));
    Mesh ragged = m;
    ragged.triangles.pop_back();
    EXPECT_THROW(clean(ragged), InputError);
    EXPECT_EQ(clean(Mesh{}).mesh.num_triangles(), 0u);
}

TEST(Clean, SameResultAtAnyThreadCount) {
    // A dirty mesh: soup of a torus with flipped, duplicated and fused parts.
    Mesh m = soup(make_torus(20000, 0.35, 0.8));
    for (std::size_t t = 0; t < m.num_triangles(); t += 7)
        std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
    for (std::size_t t = 0; t < 3000; t += 3)
        m.triangles.insert(m.triangles.end(), &m.triangles[3 * t], &m.triangles[3 * t] + 3);
    // A fin on many edges: triangles hanging off existing edges.
    const std::size_t nt = m.num_triangles();
    for (std::size_t t = 0; t < nt; t += 101) {
        const uint32_t a = m.triangles[3 * t], b = m.triangles[3 * t + 1];
        const uint32_t p = add_vertex(m, m.positions[3 * a] + 0.01, m.positions[3 * a + 1], 0.5);
        add_triangle(m, a, b, p);
    }
    CleanResult one, many;
    {
        tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
        one = clean(m);
    }
    many = clean(m);
    EXPECT_EQ(one.mesh.triangles, many.mesh.triangles);
    EXPECT_EQ(one.mesh.positions, many.mesh.positions);
    EXPECT_EQ(one.triangle_origin, many.triangle_origin);
    EXPECT_GT(many.report.nonmanifold_edges_cut, 0u);
    EXPECT_GT(many.report.duplicate_triangles, 0u);
    const Check c = check(many.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.inconsistent_edges, 0u);
}

void expect_same_clean(const CleanResult& a, const CleanResult& b) {
    EXPECT_EQ(a.mesh.triangles, b.mesh.triangles);
    EXPECT_EQ(a.mesh.positions, b.mesh.positions);
    EXPECT_EQ(a.triangle_origin, b.triangle_origin);
    EXPECT_EQ(a.vertex_of_input_vertex, b.vertex_of_input_vertex);
    const CleanReport &x = a.report, &y = b.report;
    EXPECT_EQ(x.welded_vertices, y.welded_vertices);
    EXPECT_EQ(x.unreferenced_vertices, y.unreferenced_vertices);
    EXPECT_EQ(x.degenerate_triangles, y.degenerate_triangles);
    EXPECT_EQ(x.duplicate_triangles, y.duplicate_triangles);
    EXPECT_EQ(x.flipped_triangles, y.flipped_triangles);
    EXPECT_EQ(x.non_orientable_components, y.non_orientable_components);
    EXPECT_EQ(x.components, y.components);
    EXPECT_EQ(x.dropped_triangles, y.dropped_triangles);
}

void expect_same_adjacency(const Adjacency& a, const Adjacency& b) {
    EXPECT_EQ(a.num_vertices, b.num_vertices);
    EXPECT_EQ(a.num_triangles, b.num_triangles);
    EXPECT_EQ(a.num_edges, b.num_edges);
    EXPECT_EQ(a.vt_offsets, b.vt_offsets);
    EXPECT_EQ(a.vt_tris, b.vt_tris);
    EXPECT_EQ(a.edge_verts, b.edge_verts);
    EXPECT_EQ(a.tri_edges, b.tri_edges);
    EXPECT_EQ(a.et_offsets, b.et_offsets);
    EXPECT_EQ(a.et_tris, b.et_tris);
    EXPECT_EQ(a.tri_neighbors, b.tri_neighbors);
}

// Manifold inputs take clean's fast path (one adjacency for everything, handed out to the pipeline).
// It must give what the general path gives, and what it hands out must be the output's own adjacency
// and components.
TEST(Clean, FastPathMatchesGeneralPath) {
    std::vector<std::pair<const char*, Mesh>> cases;
    cases.emplace_back("torus", make_torus(6000, 0.35, 0.8));
    {
        // Welded soup, zero-area triangles, an unreferenced vertex, a flipped triangle, a second open
        // component turned inside out, and a duplicate-free boundary.
        Mesh m = soup(make_torus(4000, 0.3, 0.9, 2));
        std::swap(m.triangles[4], m.triangles[5]);
        add_vertex(m, 7, 7, 7);
        const uint32_t a = add_vertex(m, 3, 0, 0), b = add_vertex(m, 4, 0, 0), c = add_vertex(m, 3, 1, 0),
                       d = add_vertex(m, 4, 1, 0), e = add_vertex(m, 5, 0, 0);
        add_triangle(m, a, c, b);
        add_triangle(m, b, c, d);
        add_triangle(m, a, b, e);  // collinear: zero area
        cases.emplace_back("dirty", m);
    }
    {
        Mesh m = make_torus(3000, 0.35, 0.8, 4);
        for (std::size_t t = 0; t < m.num_triangles(); ++t) std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
        cases.emplace_back("inside out", m);
    }
    // Manifold edges but vertices where two sheets touch (welded together): cut on the fast path's own
    // adjacency, which then serves the cut mesh. Two tori touching at a point, one of them inside out
    // (flipped, so the components are not handed out), and a torus with holes cut out where two holes
    // meet at a corner.
    auto touching = [](bool inside_out) {
        Mesh m = make_torus(3000, 0.35, 0.8, 5);
        const Mesh b = make_torus(2000, 0.3, 0.8, 6);
        const uint32_t base = static_cast<uint32_t>(m.num_vertices()), at = 17;
        // b shifted so that its vertex 0 lands exactly on m's vertex `at` (welded by clean).
        for (std::size_t v = 0; v < b.num_vertices(); ++v)
            add_vertex(m, b.positions[3 * v] - b.positions[0] + m.positions[3 * at] + (v == 0 ? 0.f : 2.5f),
                       b.positions[3 * v + 1] - b.positions[1] + m.positions[3 * at + 1],
                       b.positions[3 * v + 2] - b.positions[2] + m.positions[3 * at + 2]);
        for (std::size_t t = 0; t < b.num_triangles(); ++t) {
            const uint32_t x = base + b.triangles[3 * t], y = base + b.triangles[3 * t + 1],
                           z = base + b.triangles[3 * t + 2];
            inside_out ? add_triangle(m, x, z, y) : add_triangle(m, x, y, z);
        }
        return m;
    };
    cases.emplace_back("touching", touching(false));
    cases.emplace_back("touching, one inside out", touching(true));
    {
        // Two triangles of a fan removed on opposite sides of vertex v: its ring splits into two fans.
        Mesh m = make_torus(3000, 0.35, 0.8, 7);
        const Adjacency a = build_adjacency(m);
        const uint32_t v = 100, d = a.vt_offsets[v + 1] - a.vt_offsets[v];
        std::vector<uint8_t> drop(m.num_triangles(), 0);
        drop[a.vt_tris[a.vt_offsets[v]]] = 1;
        // The triangle of v's fan half way round from the first one.
        std::vector<uint32_t> fan{a.vt_tris[a.vt_offsets[v]]};
        while (fan.size() < d) {
            const uint32_t t = fan.back();
            for (int i = 0; i < 3; ++i) {
                const uint32_t nb = a.tri_neighbors[3 * t + i];
                bool at_v = false;
                for (int k = 0; k < 3; ++k) at_v |= nb != kInvalid && m.triangles[3 * nb + k] == v;
                if (at_v && std::find(fan.begin(), fan.end(), nb) == fan.end()) {
                    fan.push_back(nb);
                    break;
                }
            }
            if (fan.back() == t) break;
        }
        ASSERT_EQ(fan.size(), d);
        drop[fan[d / 2]] = 1;
        Mesh h;
        h.positions = m.positions;
        for (std::size_t t = 0; t < m.num_triangles(); ++t)
            if (!drop[t]) h.triangles.insert(h.triangles.end(), &m.triangles[3 * t], &m.triangles[3 * t + 3]);
        cases.emplace_back("holes meeting at a vertex", h);
    }
    for (auto& [name, m] : cases) {
        SCOPED_TRACE(name);
        for (int threads : {1, 2}) {
            tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
            Adjacency adj;
            Components comps;
            const CleanResult fast = detail::clean(m, {}, &adj, &comps);
            if (std::string(name).rfind("touching", 0) == 0 || std::string(name) == "holes meeting at a vertex") {
                EXPECT_EQ(fast.report.nonmanifold_vertices_cut, 1u);
                EXPECT_EQ(fast.report.vertex_copies, 1u);
                EXPECT_EQ(fast.report.nonmanifold_edges_cut, 0u);
            }
            const CleanResult general = detail::clean(m, {}, nullptr, nullptr, false);
            expect_same_clean(fast, general);
            expect_same_clean(fast, clean(m));
            {
                // Handed over: the same mesh and adjacency; a map left empty only where it is the identity.
                Mesh copy = m;
                Adjacency adj2;
                Components comps2;
                CleanResult owned = detail::clean(copy, {}, &adj2, &comps2, true, &copy);
                EXPECT_EQ(owned.mesh.positions, fast.mesh.positions);
                EXPECT_EQ(owned.mesh.triangles, fast.mesh.triangles);
                EXPECT_EQ(owned.report.welded_vertices, fast.report.welded_vertices);
                EXPECT_EQ(owned.report.flipped_triangles, fast.report.flipped_triangles);
                EXPECT_EQ(owned.report.components, fast.report.components);
                std::vector<uint32_t> iota_t(fast.mesh.num_triangles()), iota_v(m.num_vertices());
                std::iota(iota_t.begin(), iota_t.end(), 0u);
                std::iota(iota_v.begin(), iota_v.end(), 0u);
                EXPECT_EQ(owned.triangle_origin.empty() ? iota_t : owned.triangle_origin, fast.triangle_origin);
                EXPECT_EQ(owned.vertex_of_input_vertex.empty() ? iota_v : owned.vertex_of_input_vertex,
                          fast.vertex_of_input_vertex);
                if (std::string(name) == "torus") {  // nothing to do: nothing copied, no map written
                    EXPECT_TRUE(copy.positions.empty());
                    EXPECT_TRUE(copy.triangles.empty());
                    EXPECT_TRUE(owned.triangle_origin.empty());
                    EXPECT_TRUE(owned.vertex_of_input_vertex.empty());
                }
                if (std::string(name) == "dirty") {  // welded and dropped: the maps are written out
                    EXPECT_FALSE(owned.triangle_origin.empty());
                    EXPECT_FALSE(owned.vertex_of_input_vertex.empty());
                }
                expect_same_adjacency(adj2, adj);
                EXPECT_EQ(comps2.of_triangle, comps.of_triangle);
                EXPECT_EQ(comps2.area, comps.area);
            }
            if (std::string(name) == "dirty") {  // every renumbering the hand-out has to follow
                EXPECT_GT(fast.report.welded_vertices, 0u);
                EXPECT_GT(fast.report.degenerate_triangles, 0u);
                EXPECT_GT(fast.report.unreferenced_vertices, 0u);
                EXPECT_GT(fast.report.flipped_triangles, 0u);
            }
            if (std::string(name) == "inside out") {
                EXPECT_EQ(fast.report.flipped_triangles, m.num_triangles());
            }
            ASSERT_EQ(adj.num_triangles, fast.mesh.num_triangles());  // handed out
            expect_same_adjacency(adj, build_adjacency(fast.mesh));
            if (fast.report.flipped_triangles == 0) {
                ASSERT_GT(comps.count, 0u);
                const Components want = triangle_components(fast.mesh, adj);
                EXPECT_EQ(comps.count, want.count);
                EXPECT_EQ(comps.of_triangle, want.of_triangle);
                EXPECT_EQ(comps.area, want.area);  // same order of summation, so exactly equal
            } else {
                EXPECT_EQ(comps.count, 0u);
            }
        }
    }
    // A non-manifold edge: the general path, nothing handed out.
    Mesh f = make_torus(2000, 0.35, 0.8);
    const uint32_t p = add_vertex(f, 5, 5, 5);
    add_triangle(f, f.triangles[0], f.triangles[1], p);
    Adjacency adj;
    Components comps;
    const CleanResult r = detail::clean(f, {}, &adj, &comps);
    EXPECT_EQ(r.report.nonmanifold_edges_cut, 1u);
    EXPECT_EQ(adj.num_triangles, 0u);
    EXPECT_EQ(comps.count, 0u);
}

// Components come from a parallel union-find (and, on consistently oriented meshes, clean's
// orientation too): checked against a plain breadth-first search of the test's own, with the parts'
// triangles interleaved so that components meet in every chunk, for 1, a few (chunked area sums) and
// many (more than 16: summed in triangle order) parts. Flips: 1 turns one part inside out (still
// consistent: the union-find, then that component inverted), 2 besides flips one triangle of the
// first part (inconsistent: clean's orienting search runs instead).
TEST(Clean, ComponentsOfInterleavedParts) {
    for (uint32_t parts : {1u, 5u, 40u}) {
        for (int flips : {0, 1, 2}) {
            SCOPED_TRACE(std::to_string(parts) + " parts, flips " + std::to_string(flips));
            Mesh m;
            std::vector<Mesh> pieces;
            uint64_t flipped = 0;
            for (uint32_t p = 0; p < parts; ++p) {
                pieces.push_back(make_sphere(parts == 1 ? 60000 : 3000, 0.5, p + 1));
                Mesh& q = pieces.back();
                for (std::size_t i = 0; i < q.positions.size(); i += 3) q.positions[i] += 3.0f * p;
                if (flips >= 1 && p == parts / 2) {
                    for (std::size_t t = 0; t < q.num_triangles(); ++t) std::swap(q.triangles[3 * t + 1], q.triangles[3 * t + 2]);
                    flipped += q.num_triangles();
                }
                if (flips == 2 && p == 0) {
                    std::swap(q.triangles[3 * 7 + 1], q.triangles[3 * 7 + 2]);
                    flipped += p == parts / 2 ? -1 : 1;  // (one part only: that triangle is then right already)
                }
            }
            // Round-robin over the parts' triangles.
            std::vector<uint32_t> base;
            for (const Mesh& p : pieces) {
                base.push_back(static_cast<uint32_t>(m.num_vertices()));
                m.positions.insert(m.positions.end(), p.positions.begin(), p.positions.end());
            }
            for (std::size_t k = 0;; ++k) {
                bool any = false;
                for (uint32_t p = 0; p < parts; ++p)
                    if (k < pieces[p].num_triangles()) {
                        any = true;
                        const uint32_t* v = &pieces[p].triangles[3 * k];
                        add_triangle(m, base[p] + v[0], base[p] + v[1], base[p] + v[2]);
                    }
                if (!any) break;
            }
            // Reference: breadth-first search through edges of exactly two triangles.
            const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
            std::vector<std::pair<uint64_t, uint32_t>> he;
            for (uint32_t t = 0; t < nt; ++t)
                for (int i = 0; i < 3; ++i) {
                    const uint32_t a = m.triangles[3 * t + i], b = m.triangles[3 * t + (i + 1) % 3];
                    he.push_back({uint64_t(std::min(a, b)) << 32 | std::max(a, b), t});
                }
            std::sort(he.begin(), he.end());
            std::vector<std::vector<uint32_t>> nb(nt);
            for (std::size_t i = 0; i + 1 < he.size(); ++i)
                if (he[i].first == he[i + 1].first && (i + 2 == he.size() || he[i + 2].first != he[i].first) &&
                    (i == 0 || he[i - 1].first != he[i].first)) {
                    nb[he[i].second].push_back(he[i + 1].second);
                    nb[he[i + 1].second].push_back(he[i].second);
                }
            std::vector<uint32_t> want(nt, UINT32_MAX);
            uint32_t count = 0;
            for (uint32_t s = 0; s < nt; ++s) {
                if (want[s] != UINT32_MAX) continue;
                std::vector<uint32_t> q{s};
                want[s] = count;
                for (std::size_t i = 0; i < q.size(); ++i)
                    for (uint32_t x : nb[q[i]])
                        if (want[x] == UINT32_MAX) want[x] = count, q.push_back(x);
                ++count;
            }
            ASSERT_EQ(count, parts);
            for (int threads : {1, 2}) {
                tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
                const Components c = triangle_components(m);
                EXPECT_EQ(c.count, parts);
                EXPECT_EQ(c.of_triangle, want);
                double sum = 0;
                for (double a : c.area) sum += a;
                EXPECT_NEAR(sum, area(m), 1e-9 * area(m));
                Adjacency adj;
                Components comps;
                const CleanResult r = detail::clean(m, {}, &adj, &comps);
                EXPECT_EQ(r.report.components, parts);
                EXPECT_EQ(r.report.flipped_triangles, flipped);
                EXPECT_GT(signed_volume(r.mesh), 0.0);
                const Check ch = check(r.mesh);
                EXPECT_TRUE(ch.ok());
                EXPECT_EQ(ch.inconsistent_edges, 0u);
                if (flipped == 0) {
                    EXPECT_EQ(comps.count, parts);
                    EXPECT_EQ(comps.of_triangle, want);
                    EXPECT_EQ(comps.area, c.area);  // same order of summation, so exactly equal
                }
            }
        }
    }
}

TEST(Refine, SubdividesToMinimum) {
    const Mesh m = make_sphere(1000, 0.5);
    const uint64_t nt = m.num_triangles();
    RefineOptions o;
    o.min_triangles = 10 * nt;
    o.max_edge_ratio = 0;
    const RefineResult r = refine(m, o);
    EXPECT_EQ(r.subdivisions, 2u);
    EXPECT_EQ(r.long_edge_splits, 0u);
    EXPECT_EQ(r.mesh.num_triangles(), 16 * nt);
    // Euler characteristic V - E + F is unchanged and E = 3F/2 on a closed mesh: V' = V + 7.5 F.
    EXPECT_EQ(r.mesh.num_vertices(), m.num_vertices() + 15 * nt / 2);
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.boundary_edges, 0u);
    EXPECT_EQ(c.inconsistent_edges, 0u);
    EXPECT_NEAR(area(r.mesh), area(m), 1e-5 * area(m));
    EXPECT_NEAR(signed_volume(r.mesh), signed_volume(m), 1e-5 * signed_volume(m));
    ASSERT_EQ(r.triangle_origin.size(), r.mesh.num_triangles());
    // Children cover their parent: per input triangle, 16 children with the parent's total area.
    std::vector<uint32_t> children(nt, 0);
    for (uint32_t x : r.triangle_origin) ++children[x];
    for (uint32_t k : children) ASSERT_EQ(k, 16u);
}

TEST(Refine, KeepsBoundariesOfOpenMesh) {
    const Mesh m = make_grid(5, 3, 2.0, 1.0);
    RefineOptions o;
    o.min_triangles = 100;
    const RefineResult r = refine(m, o);
    EXPECT_EQ(r.subdivisions, 1u);
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.boundary_edges, 2 * check(m).boundary_edges);
    EXPECT_EQ(c.inconsistent_edges, 0u);
    EXPECT_NEAR(area(r.mesh), 2.0, 1e-6);
}

TEST(Refine, SplitsLongEdges) {
    // A fine grid with a long strip glued to one side: the strip's triangles are long.
    Mesh m = make_grid(20, 20);
    const uint32_t a = add_vertex(m, 1.0 + 8.0, 0, 0), b = add_vertex(m, 1.0 + 8.0, 1.0, 0);
    // Grid vertex (20, j) has index j * 21 + 20; fan the right side to the far segment ab.
    for (uint32_t j = 0; j < 20; ++j) add_triangle(m, j * 21 + 20, a, (j + 1) * 21 + 20);
    add_triangle(m, a, b, 20 * 21 + 20);
    ASSERT_TRUE(check(m).ok());
    RefineOptions o;
    o.max_edge_ratio = 3.0;
    const RefineResult r = refine(m, o);
    EXPECT_GT(r.long_edge_splits, 0u);
    EXPECT_EQ(r.subdivisions, 0u);
    const Check c = check(r.mesh);
    EXPECT_TRUE(c.ok());
    EXPECT_EQ(c.inconsistent_edges, 0u);
    EXPECT_NEAR(area(r.mesh), area(m), 1e-5 * area(m));
    // The longest edge got shorter than in the input.
    auto longest = [](const Mesh& x) {
        double best = 0;
        for (std::size_t t = 0; t < x.num_triangles(); ++t)
            for (int i = 0; i < 3; ++i) {
                const float* p = &x.positions[3 * x.triangles[3 * t + i]];
                const float* q = &x.positions[3 * x.triangles[3 * t + (i + 1) % 3]];
                best =
                    std::max(best, std::hypot(double(p[0]) - q[0], double(p[1]) - q[1], double(p[2]) - q[2]));
            }
        return best;
    };
    EXPECT_LT(longest(r.mesh), 0.5 * longest(m));
    for (uint32_t x : r.triangle_origin) ASSERT_LT(x, m.num_triangles());
}

TEST(Refine, OverLimitThrowsJobError) {
    const Mesh m = make_sphere(1000, 0.5);
    RefineOptions o;
    o.min_triangles = 1000000;
    o.max_triangles = 500000;
    try {
        refine(m, o);
        ADD_FAILURE() << "no throw";
    } catch (const JobError& e) {
        EXPECT_NE(std::string(e.what()).find("N too large"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("limit 500000"), std::string::npos) << e.what();
    }
    EXPECT_THROW(refine(Mesh{}, o), JobError);
    Mesh rep = make_grid(1, 1);
    rep.triangles[1] = rep.triangles[0];
    EXPECT_THROW(refine(rep, o), InputError);
}

TEST(Clean, SharedNastyMeshes) {
    const std::string dir = std::string(MESHCVD_SHARED_DIR) + "/meshes/";
    struct Case {
        const char* name;
        bool nm_edges, nm_vertices, duplicates, degenerate, welded;
    };
    // From MANIFEST.md. Ogre's non-manifold vertices sit on its 9 duplicate-coordinate vertices and
    // go away with welding.
    const Case cases[] = {{"dragon_vrip_res2", true, true, true, false, false},
                          {"dragon_vrip_res4", true, true, true, false, false},
                          {"ogre", false, false, false, true, true},
                          {"truck", true, true, false, false, false},
                          {"beast", true, false, true, false, false}};
    int found = 0;
    for (const Case& k : cases) {
        Mesh m;
        if (!read_shared_ply(dir + k.name + ".ply", m)) continue;
        ++found;
        SCOPED_TRACE(k.name);
        const CleanResult r = clean(m);
        const Check c = check(r.mesh);
        EXPECT_TRUE(c.ok());
        EXPECT_EQ(c.nonmanifold_edges, 0u);
        EXPECT_EQ(c.nonmanifold_vertices, 0u);
        // The project's own checker agrees.
        const Topology tp = check_topology(r.mesh);
        EXPECT_EQ(tp.nonmanifold_edges, 0u);
        EXPECT_EQ(tp.nonmanifold_vertices, 0u);
        EXPECT_EQ(tp.degenerate_triangles, 0u);
        EXPECT_EQ(tp.duplicate_triangles, 0u);
        EXPECT_EQ(tp.unreferenced_vertices, 0u);
        // Inconsistent edges can only remain inside non-orientable components.
        if (r.report.non_orientable_components == 0) {
            EXPECT_EQ(c.inconsistent_edges, 0u);
        }
        if (k.nm_edges) {
            EXPECT_GT(r.report.nonmanifold_edges_cut, 0u);
        }
        if (k.nm_vertices) {
            EXPECT_GT(r.report.nonmanifold_vertices_cut, 0u);
        }
        if (k.duplicates) {
            EXPECT_GT(r.report.duplicate_triangles, 0u);
        }
        if (k.degenerate) {
            EXPECT_GT(r.report.degenerate_triangles, 0u);
        }
        if (k.welded) {
            EXPECT_GT(r.report.welded_vertices, 0u);
        }
        EXPECT_EQ(r.triangle_origin.size(), r.mesh.num_triangles());
        for (uint32_t x : r.triangle_origin) ASSERT_LT(x, m.num_triangles());
        // Refining the cleaned mesh keeps it manifold and oriented.
        RefineOptions ro;
        ro.min_triangles = 2 * r.mesh.num_triangles();
        const RefineResult f = refine(r.mesh, ro);
        const Check cf = check(f.mesh);
        EXPECT_TRUE(cf.ok());
        EXPECT_EQ(cf.inconsistent_edges, c.inconsistent_edges * 2);
        std::printf(
            "%-18s in %zu tris: welded %llu unref %llu degen %llu dup %llu nm-edges %llu nm-verts %llu "
            "copies %llu flipped %llu non-orientable %llu components %llu\n",
            k.name, m.num_triangles(), (unsigned long long)r.report.welded_vertices,
            (unsigned long long)r.report.unreferenced_vertices,
            (unsigned long long)r.report.degenerate_triangles,
            (unsigned long long)r.report.duplicate_triangles,
            (unsigned long long)r.report.nonmanifold_edges_cut,
            (unsigned long long)r.report.nonmanifold_vertices_cut, (unsigned long long)r.report.vertex_copies,
            (unsigned long long)r.report.flipped_triangles,
            (unsigned long long)r.report.non_orientable_components, (unsigned long long)r.report.components);
    }
    if (found == 0) GTEST_SKIP() << "shared meshes not found in " << dir;
}
