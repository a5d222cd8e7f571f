// Open inputs: every boundary vertex of the coarse mesh lies on the input's boundary (issue #4: "boundary
// loops stay boundary loops, their vertices on the input boundary"), for both item kinds.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "adjacency.hpp"
#include "boundary_placement.hpp"
#include "meshcvd/coarsen.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/quality.hpp"

namespace meshcvd {
namespace {

// Boundary vertices of m (on an edge with one triangle).
std::vector<uint32_t> boundary_vertex_list(const Mesh& m) {
    const Adjacency adj = build_adjacency(m);
    std::vector<uint32_t> out;
    for (uint32_t e = 0; e < adj.num_edges; ++e)
        if (adj.edge_degree(e) == 1) out.push_back(adj.edge_verts[2 * e]), out.push_back(adj.edge_verts[2 * e + 1]);
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
    return out;
}

double point_segment(const float* p, const float* a, const float* b) {
    double ab[3], ap[3], l2 = 0, d = 0;
    for (int k = 0; k < 3; ++k) ab[k] = double(b[k]) - a[k], ap[k] = double(p[k]) - a[k], l2 += ab[k] * ab[k], d += ab[k] * ap[k];
    const double t = l2 > 0 ? std::clamp(d / l2, 0.0, 1.0) : 0.0;
    double s = 0;
    for (int k = 0; k < 3; ++k) s += (ap[k] - t * ab[k]) * (ap[k] - t * ab[k]);
    return std::sqrt(s);
}

// Largest distance from a boundary vertex of `out` to the boundary edges of `in`.
double boundary_gap(const Mesh& in, const Mesh& out) {
    const Adjacency adj = build_adjacency(in);
    double worst = 0;
    for (uint32_t v : boundary_vertex_list(out)) {
        double best = HUGE_VAL;
        for (uint32_t e = 0; e < adj.num_edges; ++e)
            if (adj.edge_degree(e) == 1)
                best = std::min(best, point_segment(&out.positions[3ull * v], &in.positions[3ull * adj.edge_verts[2 * e]],
                                                    &in.positions[3ull * adj.edge_verts[2 * e + 1]]));
        worst = std::max(worst, best);
    }
    return worst;
}

// A sphere with its cap above z = 0.5 cut off: a curved boundary loop, as a scan's hole.
Mesh open_sphere() {
    Mesh s = make_sphere(40000, 0.5, 3), m;
    m.positions = s.positions;
    for (size_t t = 0; t < s.num_triangles(); ++t) {
        bool above = true;
        for (int k = 0; k < 3; ++k) above &= s.positions[3ull * s.triangles[3 * t + k] + 2] > 0.5f;
        if (!above) m.triangles.insert(m.triangles.end(), &s.triangles[3 * t], &s.triangles[3 * t] + 3);
    }
    return m;
}

TEST(BoundaryPlacement, CoarseBoundaryVerticesLieOnTheInputBoundary) {
    const Mesh inputs[] = {make_random_square(20000, 7), open_sphere()};
    for (const Mesh& in : inputs)
        for (ItemKind items : {ItemKind::triangles, ItemKind::vertices})
            for (uint32_t n : {60u, 400u}) {
                Options o;
                o.num_vertices = n;
                o.items = items;
                const Result r = coarsen(in, o);
                ASSERT_EQ(r.mesh.num_vertices(), n);
                EXPECT_FALSE(boundary_vertex_list(r.mesh).empty());
                EXPECT_LT(boundary_gap(in, r.mesh), 1e-5) << "n " << n << " items " << int(items);
            }
}

// On the square, the output loop follows the input's: its vertices are in the loop's order (the loop
// turns by 360 degrees in the plane, no zig-zag) and include points on all four sides.
TEST(BoundaryPlacement, TheSquaresLoopKeepsItsOrderAndSides) {
    const Mesh in = make_random_square(20000, 11);
    Options o;
    o.num_vertices = 300;
    const Result r = coarsen(in, o);
    const std::vector<uint32_t> b = boundary_vertex_list(r.mesh);
    int sides[4] = {0, 0, 0, 0};
    for (uint32_t v : b) {
        const float x = r.mesh.positions[3ull * v], y = r.mesh.positions[3ull * v + 1];
        sides[0] += std::fabs(x) < 1e-6f, sides[1] += std::fabs(x - 1) < 1e-6f;
        sides[2] += std::fabs(y) < 1e-6f, sides[3] += std::fabs(y - 1) < 1e-6f;
    }
    for (int s : sides) EXPECT_GE(s, 3);
    // Its four corners are corners of the output (a run of boundary edges keeps its sharpest turn).
    for (float cx : {0.f, 1.f})
        for (float cy : {0.f, 1.f}) {
            bool found = false;
            for (uint32_t v : b)
                found |= r.mesh.positions[3ull * v] == cx && r.mesh.positions[3ull * v + 1] == cy;
            EXPECT_TRUE(found) << cx << " " << cy;
        }
    // Perimeter of the output loop: at most the square's (chords of a convex loop), and close to it.
    const Adjacency adj = build_adjacency(r.mesh);
    double perimeter = 0;
    for (uint32_t e = 0; e < adj.num_edges; ++e)
        if (adj.edge_degree(e) == 1) {
            const float* a = &r.mesh.positions[3ull * adj.edge_verts[2 * e]];
            const float* c = &r.mesh.positions[3ull * adj.edge_verts[2 * e + 1]];
            perimeter += std::hypot(double(a[0]) - c[0], double(a[1]) - c[1]);
        }
    EXPECT_LE(perimeter, 4.0 + 1e-5);
    EXPECT_GT(perimeter, 3.9);
}

// A closed can whose bottom has a round hole: the rim (the hole's edge, r = 0.6) is followed by a flat
// floor ring out to r = 1, a right-angled convex edge, a wall of height 1 and a flat top.
Mesh tray_with_hole() {
    Mesh m;
    const int segments = 160;
    std::vector<std::pair<double, double>> profile;  // (r, z), from the rim outwards and up
    for (int i = 0; i <= 16; ++i) profile.push_back({0.6 + 0.4 * i / 16.0, 0.0});
    for (int i = 1; i <= 40; ++i) profile.push_back({1.0, 1.0 * i / 40.0});
    for (int i = 1; i < 40; ++i) profile.push_back({1.0 - 1.0 * i / 40.0, 1.0});
    const double pi = 3.14159265358979323846;
    for (const auto& rz : profile)
        for (int s = 0; s < segments; ++s) {
            const double a = 2 * pi * (s + 0.5 * double((&rz - profile.data()) % 2)) / segments;
            m.positions.insert(m.positions.end(), {float(rz.first * std::cos(a)), float(rz.first * std::sin(a)), float(rz.second)});
        }
    const uint32_t centre = uint32_t(m.positions.size() / 3);
    m.positions.insert(m.positions.end(), {0.f, 0.f, 1.f});
    const uint32_t rings = uint32_t(profile.size());
    for (uint32_t r = 0; r + 1 < rings; ++r)
        for (uint32_t s = 0; s < uint32_t(segments); ++s) {
            const uint32_t s1 = (s + 1) % segments, a = r * segments + s, b = r * segments + s1,
                           c = (r + 1) * segments + s, d = (r + 1) * segments + s1;
            // outward normals: the floor faces down (-z), the wall out, the top up
            m.triangles.insert(m.triangles.end(), {a, c, b, b, c, d});
        }
    const uint32_t last = (rings - 1) * segments;
    for (uint32_t s = 0; s < uint32_t(segments); ++s)
        m.triangles.insert(m.triangles.end(), {last + s, centre, last + (s + 1) % segments});
    return m;
}

// The rim clusters of the tray reach across its floor ring to the convex edge, whose cover the rim
// vertices cannot give (cover_boundary_clusters(), as bunny_zipper -> 300's lip in front of its largest
// hole). Without the neighbour moves the input is farther than 0.295 from the output in each case below
// (seeds 0 and 1, both item kinds; with them 0.251 to 0.282; before the sector valences of improve.hpp
// 0.288 and 0.150 to 0.252).
TEST(BoundaryPlacement, RimClustersConvexEdgeIsCovered) {
    const Mesh in = tray_with_hole();
    for (ItemKind items : {ItemKind::triangles, ItemKind::vertices})
        for (uint64_t seed : {0u, 1u}) {
            Options o;
            o.num_vertices = 60;
            o.items = items;
            o.seed = seed;
            const Result r = coarsen(in, o);
            ASSERT_EQ(r.mesh.num_vertices(), 60u);
            const Topology t = check_topology(r.mesh);
            EXPECT_TRUE(t.manifold);
            EXPECT_EQ(t.boundary_loops, 1u);
            EXPECT_LT(boundary_gap(in, r.mesh), 1e-5);
            const Distance d = measure_distance(in, r.mesh);
            EXPECT_LT(d.a_to_b_max, 0.29) << "items " << int(items) << " seed " << seed;
        }
}

// Smallest angle (degrees) of any triangle of m.
double smallest_angle(const Mesh& m) {
    double worst = 180;
    for (size_t t = 0; t < m.num_triangles(); ++t)
        for (int k = 0; k < 3; ++k) {
            const float* p = &m.positions[3ull * m.triangles[3 * t + k]];
            const float* a = &m.positions[3ull * m.triangles[3 * t + (k + 1) % 3]];
            const float* b = &m.positions[3ull * m.triangles[3 * t + (k + 2) % 3]];
            double u[3], w[3], uw = 0, uu = 0, ww = 0;
            for (int d = 0; d < 3; ++d) u[d] = double(a[d]) - p[d], w[d] = double(b[d]) - p[d];
            for (int d = 0; d < 3; ++d) uw += u[d] * w[d], uu += u[d] * u[d], ww += w[d] * w[d];
            worst = std::min(worst, std::acos(std::clamp(uw / std::sqrt(uu * ww), -1.0, 1.0)) * 180 /
                                        3.14159265358979323846);
        }
    return worst;
}

// A rim vertex placed close to its neighbour on a straight stretch of the boundary (as placement
// leaves one where a cluster's run is short, and improve then holds it where the coarse rim turns by
// more than the feature angle: bunny_zipper -> 300's worst triangles, 16.5 degrees) slides along the
// input's boundary until its ring's triangles open up: the coarse square below has a fan around its
// middle with a bottom-edge vertex at x = 0.1, 6.3 degrees at the middle; after the slide 44.97 degrees
// (the vertex near x = 0.5).
// The square's corners are corners of the input's loop: held.
TEST(BoundaryPlacement, RimVertexSlidesAlongTheInputBoundary) {
    const Mesh in = make_grid(20, 20);
    const std::vector<uint32_t> boundary = boundary_half_edge_list(build_adjacency(in));
    const ClosestPointIndex index(in);
    Mesh coarse;
    coarse.positions = {0, 0, 0, 0.1f, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0.5f, 0.5f, 0};
    coarse.triangles = {0, 1, 5, 1, 2, 5, 2, 3, 5, 3, 4, 5, 4, 0, 5};
    ASSERT_LT(smallest_angle(coarse), 7.0);
    const std::vector<float> before = coarse.positions;
    EXPECT_GT(slide_rim_vertices(in, boundary, index, coarse), 0u);
    EXPECT_GT(smallest_angle(coarse), 30.0);
    // The slid vertex is still on the bottom side, between its neighbours; the rest has not moved.
    EXPECT_EQ(coarse.positions[4], 0.f);
    EXPECT_GT(coarse.positions[3], 0.2f);
    EXPECT_LT(coarse.positions[3], 0.8f);
    for (size_t i = 0; i < before.size(); ++i)
        if (i / 3 != 1) {
            EXPECT_EQ(coarse.positions[i], before[i]) << i;
        }
}

// A pair of rim triangles split along their long diagonal (two 5.7-degree slivers of a thin kite, all
// four vertices on the boundary) flips to the short one (11.4 degrees) when the new edge lies on the
// input as the old one did; improve flips pairs like these only when they are flat, which at a scan's
// holes they are not (bunny_zipper -> 300: 90-160 degrees between the normals).
TEST(BoundaryPlacement, RimPairFlipsToItsBetterDiagonal) {
    const Mesh in = make_grid(30, 10, 3.0, 1.0);
    const ClosestPointIndex index(in);
    Mesh coarse;
    coarse.positions = {0.5f, 0.5f, 0, 1.5f, 0.4f, 0, 2.5f, 0.5f, 0, 1.5f, 0.6f, 0};
    coarse.triangles = {0, 1, 2, 0, 2, 3};
    ASSERT_LT(smallest_angle(coarse), 6.0);
    EXPECT_EQ(flip_rim_edges(index, coarse), 1u);
    EXPECT_GT(smallest_angle(coarse), 11.0);
    const Topology t = check_topology(coarse);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_EQ(t.boundary_loops, 1u);
    // The new diagonal joins vertices 1 and 3, in both triangles.
    for (size_t k = 0; k < 2; ++k) {
        const uint32_t* tri = &coarse.triangles[3 * k];
        EXPECT_TRUE(std::count(tri, tri + 3, 1u) == 1 && std::count(tri, tri + 3, 3u) == 1) << k;
    }
    // Nothing left to flip.
    EXPECT_EQ(flip_rim_edges(index, coarse), 0u);
}

TEST(BoundaryPlacement, ClosedMeshesHaveNoBoundaryList) {
    const Mesh t = make_torus(2000, 0.35, 0.5, 1);
    EXPECT_TRUE(boundary_half_edge_list(build_adjacency(t)).empty());
    const Mesh g = make_grid(4, 3);
    EXPECT_EQ(boundary_half_edge_list(build_adjacency(g)).size(), 2u * (4 + 3));
}

}  // namespace
}  // namespace meshcvd
