// Count-preserving vertex relocation (relocate.hpp): a valence-3 vertex at a sliver is collapsed and
// re-inserted in a high-valence fan; N, manifoldness, orientation and genus stay, the sliver goes.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "closest_point.hpp"
#include "improve.hpp"
#include "meshcvd/coarsen.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/quality.hpp"
#include "relocate.hpp"

using namespace meshcvd;

namespace {

constexpr double kPi = 3.14159265358979323846;

void cross_of(const Mesh& m, size_t t, double n[3], double c[3]) {
    const float* p[3];
    for (int k = 0; k < 3; ++k) p[k] = &m.positions[3ull * m.triangles[3 * t + k]];
    double u[3], w[3];
    for (int k = 0; k < 3; ++k) {
        u[k] = double(p[1][k]) - p[0][k];
        w[k] = double(p[2][k]) - p[0][k];
        c[k] = (double(p[0][k]) + p[1][k] + p[2][k]) / 3.0;
    }
    n[0] = u[1] * w[2] - u[2] * w[1];
    n[1] = u[2] * w[0] - u[0] * w[2];
    n[2] = u[0] * w[1] - u[1] * w[0];
}

// Turns every triangle to face away from `centre_of(centroid)` (a sphere's centre, a torus's tube axis).
template <class F>
void orient_outward(Mesh& m, F&& centre_of) {
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        double n[3], c[3], o[3];
        cross_of(m, t, n, c);
        centre_of(c, o);
        const double d = n[0] * (c[0] - o[0]) + n[1] * (c[1] - o[1]) + n[2] * (c[2] - o[2]);
        if (d < 0) std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
    }
}

// Latitude-longitude sphere (radius 1), rings x sectors, quads split the same way: the poles have
// valence `sectors` (the high-valence fans a relocation may split).
Mesh make_uv_sphere(int rings, int sectors) {
    Mesh m;
    auto push = [&](double th, double ph) {
        m.positions.push_back(float(std::sin(th) * std::cos(ph)));
        m.positions.push_back(float(std::sin(th) * std::sin(ph)));
        m.positions.push_back(float(std::cos(th)));
    };
    push(0, 0);
    for (int i = 1; i < rings; ++i)
        for (int j = 0; j < sectors; ++j) push(kPi * i / rings, 2 * kPi * (j + 0.5 * (i % 2)) / sectors);
    push(kPi, 0);
    const uint32_t south = static_cast<uint32_t>(m.num_vertices() - 1);
    auto v = [&](int i, int j) { return static_cast<uint32_t>(1 + (i - 1) * sectors + (j % sectors)); };
    auto tri = [&](uint32_t a, uint32_t b, uint32_t c) {
        m.triangles.push_back(a);
        m.triangles.push_back(b);
        m.triangles.push_back(c);
    };
    for (int j = 0; j < sectors; ++j) tri(0, v(1, j), v(1, j + 1));
    for (int i = 1; i + 1 < rings; ++i)
        for (int j = 0; j < sectors; ++j) {
            tri(v(i, j), v(i + 1, j), v(i + 1, j + 1));
            tri(v(i, j), v(i + 1, j + 1), v(i, j + 1));
        }
    for (int j = 0; j < sectors; ++j) tri(south, v(rings - 1, j + 1), v(rings - 1, j));
    orient_outward(m, [](const double*, double o[3]) { o[0] = o[1] = o[2] = 0; });
    return m;
}

// Regular torus grid (major radius 1, minor r), every vertex of valence 6.
Mesh make_grid_torus(int nu, int nv, double r) {
    Mesh m;
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j) {
            const double u = 2 * kPi * i / nu, w = 2 * kPi * j / nv;
            m.positions.push_back(float((1 + r * std::cos(w)) * std::cos(u)));
            m.positions.push_back(float((1 + r * std::cos(w)) * std::sin(u)));
            m.positions.push_back(float(r * std::sin(w)));
        }
    auto v = [&](int i, int j) { return static_cast<uint32_t>((i % nu) * nv + (j % nv)); };
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j) {
            for (uint32_t x : {v(i, j), v(i + 1, j), v(i + 1, j + 1)}) m.triangles.push_back(x);
            for (uint32_t x : {v(i, j), v(i + 1, j + 1), v(i, j + 1)}) m.triangles.push_back(x);
        }
    orient_outward(m, [](const double* c, double o[3]) {
        const double l = std::sqrt(c[0] * c[0] + c[1] * c[1]);
        o[0] = c[0] / l;
        o[1] = c[1] / l;
        o[2] = 0;
    });
    return m;
}

// Splits triangle t 1:3 at a point close to its first corner: a valence-3 vertex and two slivers (the
// dual's worst configuration). `onto` puts the point on the surface. Returns the new vertex.
template <class F>
uint32_t insert_valence3(Mesh& m, size_t t, F&& onto) {
    const uint32_t a = m.triangles[3 * t], b = m.triangles[3 * t + 1], c = m.triangles[3 * t + 2];
    double p[3];
    for (int k = 0; k < 3; ++k)
        p[k] = 0.9 * m.positions[3ull * a + k] + 0.05 * m.positions[3ull * b + k] + 0.05 * m.positions[3ull * c + k];
    onto(p);
    const uint32_t n = static_cast<uint32_t>(m.num_vertices());
    for (int k = 0; k < 3; ++k) m.positions.push_back(float(p[k]));
    m.triangles[3 * t + 2] = n;  // (a, b, n)
    for (uint32_t x : {b, c, n, c, a, n}) m.triangles.push_back(x);
    return n;
}

uint32_t valence(const Mesh& m, uint32_t v) {
    std::vector<uint32_t> nb;
    for (size_t t = 0; t < m.num_triangles(); ++t)
        for (int k = 0; k < 3; ++k)
            if (m.triangles[3 * t + k] == v)
                for (int d = 1; d < 3; ++d) nb.push_back(m.triangles[3 * t + (k + d) % 3]);
    std::sort(nb.begin(), nb.end());
    return static_cast<uint32_t>(std::unique(nb.begin(), nb.end()) - nb.begin());
}

void expect_same_topology(const Topology& a, const Topology& b) {
    EXPECT_TRUE(b.manifold);
    EXPECT_TRUE(b.oriented);
    EXPECT_EQ(b.vertices, a.vertices);
    EXPECT_EQ(b.triangles, a.triangles);
    EXPECT_EQ(b.euler, a.euler);
    EXPECT_EQ(b.genus, a.genus);
    EXPECT_EQ(b.components, a.components);
    EXPECT_EQ(b.boundary_loops, a.boundary_loops);
    EXPECT_EQ(b.duplicate_triangles, 0u);
    EXPECT_EQ(b.degenerate_triangles, 0u);
    EXPECT_EQ(b.unreferenced_vertices, 0u);
}

void onto_sphere(double p[3]) {
    const double l = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    for (int k = 0; k < 3; ++k) p[k] /= l;
}

}  // namespace

// The valence-3 vertex of a sliver on a sphere moves into a pole's fan of valence 16: same N and
// topology, the vertex no longer has valence 3, the smallest angle rises from the sliver's.
TEST(Relocate, SphereValence3MovesToPoleFan) {
    Mesh m = make_uv_sphere(12, 16);
    const uint32_t bad = insert_valence3(m, 16 * 5 + 3, onto_sphere);
    const Mesh fine = make_sphere(40000, 0.0);
    ClosestPointIndex index(fine);
    const Topology before = check_topology(m);
    ASSERT_TRUE(before.manifold && before.oriented && before.closed);
    ASSERT_EQ(valence(m, bad), 3u);
    const double min_before = measure_quality(m).min_angle_deg;
    RelocateOptions opt;
    opt.target_angle_deg = 30.0;
    std::vector<Relocation> log;
    const RelocateStats st = relocate_vertices(m, &index, opt, &log);
    EXPECT_FALSE(st.rolled_back);
    ASSERT_GE(st.relocations, 1u);
    ASSERT_EQ(log.size(), st.relocations);
    EXPECT_EQ(log[0].vertex, bad);
    expect_same_topology(before, check_topology(m));
    EXPECT_GE(valence(m, bad), 5u);
    const double min_after = measure_quality(m).min_angle_deg;
    EXPECT_GT(min_after, min_before + 5.0) << min_before << " -> " << min_after;
    // The re-inserted vertex is on the input (the unit sphere, within the fine sphere's chord error).
    const float* p = &m.positions[3ull * bad];
    EXPECT_NEAR(std::sqrt(double(p[0]) * p[0] + double(p[1]) * p[1] + double(p[2]) * p[2]), 1.0, 2e-3);
}

// Genus 1: a valence-3 vertex on a regular torus grid (its three neighbours now of valence 7) is
// relocated; genus, Euler characteristic and orientation stay. The same input gives the same output.
TEST(Relocate, TorusKeepsGenusAndIsDeterministic) {
    Mesh m = make_grid_torus(40, 16, 0.35);
    auto onto = [](double p[3]) {
        const double l = std::sqrt(p[0] * p[0] + p[1] * p[1]);
        const double c[3] = {p[0] / l, p[1] / l, 0};
        double d[3] = {p[0] - c[0], p[1] - c[1], p[2]};
        const double dl = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int k = 0; k < 3; ++k) p[k] = c[k] + 0.35 * d[k] / dl;
    };
    const uint32_t bad = insert_valence3(m, 2 * (16 * 7 + 5), onto);
    const Mesh fine = make_torus(60000, 0.35, 0.0);
    ClosestPointIndex index(fine);
    const Topology before = check_topology(m);
    ASSERT_EQ(before.genus, 1);
    Mesh copy = m;
    RelocateOptions opt;
    opt.target_angle_deg = 30.0;
    const RelocateStats st = relocate_vertices(m, &index, opt);
    ASSERT_GE(st.relocations, 1u);
    EXPECT_FALSE(st.rolled_back);
    expect_same_topology(before, check_topology(m));
    EXPECT_NE(valence(m, bad), 3u);
    EXPECT_GT(measure_quality(m).min_angle_deg, measure_quality(copy).min_angle_deg);
    relocate_vertices(copy, &index, opt);
    EXPECT_EQ(copy.positions, m.positions);
    EXPECT_EQ(copy.triangles, m.triangles);
}

// Open mesh: boundary vertices never move and the boundary keeps its loop; a crease-free flat
// grid with a valence-3 vertex still relocates it.
TEST(Relocate, OpenGridKeepsBoundary) {
    Mesh m = make_grid(12, 12);
    // One interior vertex of high valence: a fan of 8 at the centre made by flipping diagonals is
    // hard to build by hand; a second valence-3 insertion next to a corner vertex gives valence 7+.
    const uint32_t bad = insert_valence3(m, 2 * (12 * 6 + 6), [](double*) {});
    insert_valence3(m, 2 * (12 * 6 + 6) + 1, [](double*) {});
    const Topology before = check_topology(m);
    ASSERT_EQ(before.boundary_loops, 1u);
    // Boundary vertices of the grid: x or y on the square's side.
    std::vector<uint32_t> boundary;
    for (uint32_t v = 0; v < m.num_vertices(); ++v) {
        const float x = m.positions[3 * v], y = m.positions[3 * v + 1];
        if (x == 0 || y == 0 || x == 1 || y == 1) boundary.push_back(v);
    }
    const std::vector<float> old = m.positions;
    RelocateOptions opt;
    const RelocateStats st = relocate_vertices(m, nullptr, opt);
    EXPECT_GE(st.relocations, 1u);
    expect_same_topology(before, check_topology(m));
    for (uint32_t v : boundary)
        for (int k = 0; k < 3; ++k) EXPECT_EQ(m.positions[3 * v + k], old[3 * v + k]) << v;
    (void)bad;
}

// A mesh that is not manifold is left alone.
TEST(Relocate, NonManifoldInputUntouched) {
    Mesh m = make_uv_sphere(8, 10);
    insert_valence3(m, 20, onto_sphere);
    // A third triangle on an existing edge.
    m.positions.insert(m.positions.end(), {0.f, 0.f, 2.f});
    const uint32_t extra = static_cast<uint32_t>(m.num_vertices() - 1);
    for (uint32_t x : {m.triangles[0], m.triangles[1], extra}) m.triangles.push_back(x);
    const Mesh copy = m;
    const RelocateStats st = relocate_vertices(m, nullptr, RelocateOptions());
    EXPECT_EQ(st.relocations, 0u);
    EXPECT_EQ(m.triangles, copy.triangles);
    EXPECT_EQ(m.positions, copy.positions);
}

// Items follow: the relocated vertex's items go to its collapse target; the split vertex's items
// nearer the new position go to the relocated vertex.
TEST(Relocate, ItemsFollowTheRelocation) {
    // Items: 4 vertices on a line; coarse vertices 0 (at x = 0), 1 (at x = 10), 2 (at x = 3).
    Mesh items;
    items.positions = {0, 0, 0, 2.5f, 0, 0, 3.5f, 0, 0, 9, 0, 0};
    Mesh coarse;
    coarse.positions = {0, 0, 0, 10, 0, 0, 3, 0, 0};
    std::vector<uint32_t> cluster = {2, 1, 1, 1};  // item 0 was vertex 2's; items 1-3 vertex 1's
    const std::vector<Relocation> log = {{2, 0, 1}};  // 2 collapsed into 0, re-inserted splitting 1
    reassign_relocated_items(items, ItemKind::vertices, coarse, log, cluster);
    EXPECT_EQ(cluster, (std::vector<uint32_t>{0, 2, 2, 1}));
}

// The whole job with the switch on: exactly N, manifold, same genus, every item of a live cluster.
TEST(Relocate, CoarsenWithRelocationKeepsThePromise) {
    const Mesh in = make_torus(60000, 0.35, 0.8, 3);
    Options o;
    o.num_vertices = 3000;
    o.relocate_angle_deg = 90.0;  // every valence-3/4 vertex (none left under 30 degrees here)
    const Result r = coarsen(in, o);
    EXPECT_EQ(r.mesh.num_vertices(), 3000u);
    EXPECT_GT(r.stats.relocations, 0u);
    const Topology t = check_topology(r.mesh);
    EXPECT_TRUE(t.manifold && t.oriented && t.closed);
    EXPECT_EQ(t.genus, 1);
    std::vector<uint32_t> count(3000, 0);
    for (uint32_t c : r.cluster_of_item) {
        ASSERT_LT(c, 3000u);
        ++count[c];
    }
    EXPECT_EQ(std::count(count.begin(), count.end(), 0u), 0);
}

namespace {

// A roof: two planes z = -|y| meeting at a 90-degree ridge (y = 0), rows y = -4 .. 4 of points on
// x in [0, 8], 9 per row except row y = 1 with 8 (so the ridge has more vertices than the row beside
// it, as at fandisk's creases: some ridge vertex has only two triangles on that side), rows zipped
// together. `ridge` gets the ridge row's vertices.
Mesh make_roof(std::vector<uint32_t>* ridge) {
    Mesh m;
    std::vector<std::vector<uint32_t>> rows;
    std::vector<std::vector<double>> xs;
    for (int y = -4; y <= 4; ++y) {
        const int n = y == 1 ? 8 : 9;
        rows.emplace_back();
        xs.emplace_back();
        for (int i = 0; i < n; ++i) {
            const double x = 8.0 * i / (n - 1);
            rows.back().push_back(static_cast<uint32_t>(m.num_vertices()));
            xs.back().push_back(x);
            for (double c : {x, double(y), -std::fabs(double(y))}) m.positions.push_back(float(c));
        }
    }
    *ridge = rows[4];
    for (size_t r = 0; r + 1 < rows.size(); ++r) {
        const std::vector<uint32_t>&a = rows[r], &b = rows[r + 1];
        size_t i = 0, j = 0;
        while (i + 1 < a.size() || j + 1 < b.size()) {
            const bool step_a = j + 1 == b.size() || (i + 1 < a.size() && xs[r][i + 1] <= xs[r + 1][j + 1]);
            for (uint32_t v : step_a ? std::vector<uint32_t>{a[i], a[i + 1], b[j]}
                                     : std::vector<uint32_t>{a[i], b[j + 1], b[j]})
                m.triangles.push_back(v);
            (step_a ? i : j)++;
        }
    }
    // Every normal up (+z).
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        double n[3], c[3];
        cross_of(m, t, n, c);
        if (n[2] < 0) std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
    }
    return m;
}

// Triangles of ridge vertex v on the side y > 0 (their centroid's y).
int side_count(const Mesh& m, uint32_t v) {
    int n = 0;
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        double nn[3], c[3];
        cross_of(m, t, nn, c);
        for (int k = 0; k < 3; ++k) n += m.triangles[3 * t + k] == v && c[1] > 0 ? 1 : 0;
    }
    return n;
}

}  // namespace

// A ridge vertex with two triangles on one side (two 90-degree corners) is collapsed along the ridge
// and re-inserted at an interior fan of valence 7 away from the ridge: N and topology kept, every
// remaining ridge vertex still on the ridge, fewer two-triangle sides.
TEST(Relocate, CreaseVertexWithTwoTriangleSideMovesOffTheCrease) {
    std::vector<uint32_t> ridge;
    Mesh m = make_roof(&ridge);
    // A fan of valence 7 two rows away from the ridge (y = -2), where a split may go.
    insert_valence3(m, 2 * 8 * 1 + 6, [](double*) {});
    const Topology before = check_topology(m);
    ASSERT_TRUE(before.manifold && before.oriented);
    auto two_sided = [&](const Mesh& mesh) {
        int n = 0;
        for (size_t i = 1; i + 1 < ridge.size(); ++i) n += side_count(mesh, ridge[i]) == 2 ? 1 : 0;
        return n;
    };
    const int two_before = two_sided(m);
    ASSERT_GE(two_before, 1);
    std::vector<Relocation> log;
    const RelocateStats st = relocate_crease_vertices(m, nullptr, RelocateOptions(), &log);
    EXPECT_FALSE(st.rolled_back);
    ASSERT_GE(st.relocations, 1u);
    ASSERT_EQ(log.size(), st.relocations);
    expect_same_topology(before, check_topology(m));
    std::vector<uint32_t> moved;
    for (const Relocation& r : log) moved.push_back(r.vertex);
    for (uint32_t v : ridge) {
        if (std::find(moved.begin(), moved.end(), v) != moved.end()) {
            EXPECT_GT(std::fabs(m.positions[3 * v + 1]), 0.5f) << v;  // now off the ridge
            continue;
        }
        EXPECT_EQ(m.positions[3 * v + 1], 0.f) << v;
        EXPECT_EQ(m.positions[3 * v + 2], 0.f) << v;
    }
    std::vector<uint32_t> kept;
    for (uint32_t v : ridge)
        if (std::find(moved.begin(), moved.end(), v) == moved.end()) kept.push_back(v);
    ridge = kept;
    EXPECT_LT(two_sided(m), two_before);
}

// The clean-up after the crease relocations: the smallest angle never ends below the one before,
// the vertices away from the relocations do not move, and the ridge's fans gain in smallest angles.
TEST(Relocate, CreaseRelocationCleanUpIsLocalAndNoWorse) {
    std::vector<uint32_t> ridge;
    Mesh m = make_roof(&ridge);
    insert_valence3(m, 2 * 8 * 1 + 6, [](double*) {});
    const Mesh surface = m;  // the input: the roof itself
    ClosestPointIndex index(surface);
    // Row y = 3 (three rings from the ridge and from the fan) pushed along x: a clean-up of the whole
    // mesh moves it back.
    for (uint32_t v = 0; v < m.num_vertices(); ++v)
        if (m.positions[3 * v + 1] == 3.f && m.positions[3 * v] > 0.5f && m.positions[3 * v] < 7.5f)
            m.positions[3 * v] += 0.3f;
    const Mesh start = m;
    ImproveOptions io;
    io.flip_passes = 4;
    io.smoothing_steps = 4;
    io.slide_boundaries = true;  // as coarsen() runs it: the sub-mesh's rim must still be held
    {
        Mesh whole = m;
        improve_mesh(whole, index, io, 1);
        EXPECT_NE(whole.positions, start.positions);
        bool row_moved = false;
        for (uint32_t v = 0; v < m.num_vertices(); ++v)
            row_moved |=
                start.positions[3 * v + 1] == 3.f && whole.positions[3 * v] != start.positions[3 * v];
        ASSERT_TRUE(row_moved);
    }
    const double min_before = measure_quality(m).min_angle_deg;
    std::vector<Relocation> log;
    const RelocateStats st = relocate_creases_and_clean(m, index, io, 1, &log);
    ASSERT_GE(st.relocations, 1u);
    EXPECT_GE(measure_quality(m).min_angle_deg, min_before - 1e-9);
    // Rows y >= 3, more than two rings from every relocation, did not move.
    for (uint32_t v = 0; v < m.num_vertices(); ++v) {
        if (start.positions[3 * v + 1] < 2.5f) continue;
        for (int k = 0; k < 3; ++k) EXPECT_EQ(m.positions[3 * v + k], start.positions[3 * v + k]) << v;
    }
    Mesh again = start;
    std::vector<Relocation> log2;
    relocate_creases_and_clean(again, index, io, 2, &log2);
    EXPECT_EQ(again.positions, m.positions);
    EXPECT_EQ(again.triangles, m.triangles);
}

// Crease relocations only along a sharp edge of the input: the same coarse roof over an input whose
// ridge is rounded (a fillet of radius 0.3, a fine grid: its normals turn all along the bend) is left
// as it is, while the sharp roof as input lets the relocation through (as on the organic shared
// meshes, where a coarse bend is no crease of the input: bunny_pmp_closed -> 2000).
TEST(Relocate, CreaseRelocationNeedsASharpInputEdge) {
    std::vector<uint32_t> ridge;
    Mesh m = make_roof(&ridge);
    insert_valence3(m, 2 * 8 * 1 + 6, [](double*) {});
    Mesh rounded;
    const int nx = 81, ny = 181;
    const double R = 0.3, t = R / std::sqrt(2.0);  // the fillet meets the planes at |y| = t
    for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
            const double x = -0.5 + 9.0 * i / (nx - 1), y = -4.5 + 9.0 * j / (ny - 1);
            const double z =
                std::fabs(y) >= t ? -std::fabs(y) : -R * std::sqrt(2.0) + std::sqrt(R * R - y * y);
            for (double c : {x, y, z}) rounded.positions.push_back(float(c));
        }
    for (int j = 0; j + 1 < ny; ++j)
        for (int i = 0; i + 1 < nx; ++i) {
            const uint32_t a = j * nx + i, b = a + 1, c = a + nx, d = c + 1;
            for (uint32_t v : {a, b, d, a, d, c}) rounded.triangles.push_back(v);
        }
    {
        Mesh coarse = m;
        ClosestPointIndex index(rounded);
        const RelocateStats st = relocate_crease_vertices(coarse, &index, RelocateOptions(), nullptr);
        EXPECT_EQ(st.relocations, 0u);
        EXPECT_EQ(coarse.positions, m.positions);
        EXPECT_EQ(coarse.triangles, m.triangles);
    }
    {
        Mesh coarse = m;
        const Mesh surface = m;
        ClosestPointIndex index(surface);
        EXPECT_GE(relocate_crease_vertices(coarse, &index, RelocateOptions(), nullptr).relocations, 1u);
    }
}
