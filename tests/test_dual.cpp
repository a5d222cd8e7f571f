// The paper's dual (6.2) on hand-made clusterings, and the coarse mesh of generated closed surfaces.
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "dual_check.hpp"
#include "dual_test_util.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"

using namespace meshcvd;
using dualtest::bfs_clustering;
using dualtest::expect_promise;

namespace {

/// Six triangles around vertex 0 (counter-clockwise seen from +z), rim vertices 1..6.
Mesh hexagon() {
    Mesh m;
    m.positions = {0, 0, 0};
    for (int i = 0; i < 6; ++i) {
        double a = i * 3.14159265358979 / 3;
        m.positions.insert(m.positions.end(), {float(std::cos(a)), float(std::sin(a)), 0.0f});
    }
    for (uint32_t i = 0; i < 6; ++i) m.triangles.insert(m.triangles.end(), {0u, 1 + i, 1 + (i + 1) % 6});
    return m;
}

std::set<std::array<uint32_t, 3>> rotated_triangles(const Mesh& m) {
    // Each triangle rotated so its smallest index comes first (orientation kept).
    std::set<std::array<uint32_t, 3>> s;
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        std::array<uint32_t, 3> k{m.triangles[3 * t], m.triangles[3 * t + 1], m.triangles[3 * t + 2]};
        while (k[0] > k[1] || k[0] > k[2]) k = {k[1], k[2], k[0]};
        s.insert(k);
    }
    return s;
}

}  // namespace

TEST(PaperDual, ThreeClustersAtAVertexGiveOneTriangle) {
    Mesh m = hexagon();
    Clustering c;
    c.num_clusters = 3;
    c.cluster_of_item = {0, 0, 1, 1, 2, 2};
    DualOptions opt;
    opt.manifold = false;
    DualResult r = build_dual(m, c, opt);
    ASSERT_EQ(r.mesh.num_triangles(), 1u);
    EXPECT_EQ(rotated_triangles(r.mesh),
              (std::set<std::array<uint32_t, 3>>{{0, 1, 2}}));  // CCW like the input
    EXPECT_EQ(r.mesh.num_vertices(), 3u);
}

TEST(PaperDual, FourClustersAtAVertexGiveTwoTriangles) {
    Mesh m = hexagon();
    Clustering c;
    c.num_clusters = 4;
    c.cluster_of_item = {0, 0, 1, 2, 2, 3};
    DualOptions opt;
    opt.manifold = false;
    DualResult r = build_dual(m, c, opt);
    ASSERT_EQ(r.mesh.num_triangles(), 2u);
    // Fanned from the smallest cluster, in the fan's order.
    EXPECT_EQ(rotated_triangles(r.mesh), (std::set<std::array<uint32_t, 3>>{{0, 1, 2}, {0, 2, 3}}));
}

TEST(PaperDual, FiveClustersGiveThreeTrianglesAndClusterVerticesAreInputVertices) {
    Mesh m = hexagon();
    Clustering c;
    c.num_clusters = 5;
    c.cluster_of_item = {3, 3, 4, 0, 1, 2};
    DualOptions opt;
    opt.manifold = false;
    DualResult r = build_dual(m, c, opt);
    ASSERT_EQ(r.mesh.num_triangles(), 3u);
    EXPECT_EQ(rotated_triangles(r.mesh),
              (std::set<std::array<uint32_t, 3>>{{0, 1, 2}, {0, 2, 3}, {0, 3, 4}}));
    // 6.1: every output vertex is one of the input's (here boundary clusters take rim vertices).
    for (uint32_t v = 0; v < 5; ++v) {
        bool found = false;
        for (uint32_t w = 1; w < 7; ++w)
            found |= r.mesh.positions[3 * v] == m.positions[3 * w] &&
                     r.mesh.positions[3 * v + 1] == m.positions[3 * w + 1];
        EXPECT_TRUE(found) << "vertex " << v;
    }
}

TEST(PaperDual, VertexItemsGiveOneTrianglePerThreeClusterTriangle) {
    Mesh m = hexagon();
    Clustering c;
    c.items = ItemKind::vertices;
    c.num_clusters = 3;
    c.cluster_of_item = {0, 1, 1, 2, 2, 0, 0};  // center in 0; triangles (0,1,2),(0,2,3): 3 clusters
    DualOptions opt;
    opt.manifold = false;
    DualResult r = build_dual(m, c, opt);
    // Triangles: (0,1,2)->(0,1,1) no; (0,2,3)->(0,1,2) yes; (0,3,4)->(0,2,2) no; (0,4,5)->(0,2,0) no ...
    EXPECT_EQ(rotated_triangles(r.mesh), (std::set<std::array<uint32_t, 3>>{{0, 1, 2}}));
}

TEST(PaperDual, RejectsMismatchedClustering) {
    Mesh m = hexagon();
    Clustering c;
    c.num_clusters = 3;
    c.cluster_of_item = {0, 1, 2};
    EXPECT_THROW(build_dual(m, c), JobError);
    c.cluster_of_item = {0, 1, 2, 0, 1, 7};
    EXPECT_THROW(build_dual(m, c), JobError);
}

TEST(DualCheck, CountsTheDefectsItIsMeantToCatch) {
    Mesh m = make_sphere(2000, 0.0, 3);
    DualCheck ok = check_dual_mesh(m);
    EXPECT_TRUE(ok.clean());
    EXPECT_EQ(ok.genus, 0);
    Mesh dup = m;
    dup.triangles.insert(dup.triangles.end(), {m.triangles[2], m.triangles[0], m.triangles[1]});
    DualCheck d = check_dual_mesh(dup);
    EXPECT_EQ(d.duplicate_triangles, 1u);
    EXPECT_FALSE(d.clean());
    Mesh flip = m;
    std::swap(flip.triangles[0], flip.triangles[1]);
    EXPECT_FALSE(check_dual_mesh(flip).oriented);
}

TEST(CoarseMesh, SpheresAtSeveralNAndSeeds) {
    for (uint64_t seed : {1u, 2u, 3u}) {
        Mesh m = make_sphere(20000, 0.5, seed);
        for (uint32_t n : {8u, 30u, 100u, 500u, 2000u}) {
            Clustering c = bfs_clustering(m, n, seed + n);
            DualResult r = build_dual(m, c);
            expect_promise(r.mesh, n, "sphere seed " + std::to_string(seed) + " N " + std::to_string(n), 0,
                           1);
            EXPECT_EQ(r.cluster_of_item.size(), m.num_triangles());
        }
    }
}

TEST(CoarseMesh, SpheresWithVertexItems) {
    Mesh m = make_sphere(20000, 0.5, 4);
    for (uint32_t n : {10u, 100u, 1000u}) {
        Clustering c = bfs_clustering(m, n, n, ItemKind::vertices);
        DualResult r = build_dual(m, c);
        expect_promise(r.mesh, n, "vertex items N " + std::to_string(n), 0, 1);
        EXPECT_EQ(r.cluster_of_item.size(), m.num_vertices());
    }
}

TEST(CoarseMesh, WithTheLibraryClustering) {
    Mesh m = make_torus(30000, 0.35, 0.5, 2);
    for (uint32_t n : {50u, 300u, 2000u}) {
        ClusterOptions co;
        co.num_clusters = n;
        co.threads = 2;
        Clustering c = cluster(m, co);
        DualResult r = build_dual(m, c);
        expect_promise(r.mesh, n, "torus cluster() N " + std::to_string(n), -1, 1);
        EXPECT_EQ(r.stats.genus_in, 1);
    }
}

TEST(CoarseMesh, OpenGridKeepsOneBoundaryLoopOnTheInputBoundary) {
    Mesh m = make_grid(60, 60);
    for (uint32_t n : {20u, 100u, 400u}) {
        Clustering c = bfs_clustering(m, n, 7 + n);
        DualResult r = build_dual(m, c);
        Topology t = check_topology(r.mesh);
        SCOPED_TRACE(n);
        EXPECT_EQ(r.mesh.num_vertices(), n);
        EXPECT_TRUE(t.manifold);
        EXPECT_TRUE(t.oriented);
        EXPECT_EQ(t.boundary_loops, 1u);
        EXPECT_EQ(t.unreferenced_vertices, 0u);
        EXPECT_EQ(t.euler, 1);  // a disk
        // Every output boundary vertex sits on the square's border.
        std::vector<uint32_t> bdeg(n, 0);
        std::vector<std::pair<uint32_t, uint32_t>> es;
        for (std::size_t i = 0; i < r.mesh.num_triangles(); ++i)
            for (int k = 0; k < 3; ++k) {
                uint32_t a = r.mesh.triangles[3 * i + k], b = r.mesh.triangles[3 * i + (k + 1) % 3];
                es.push_back({std::min(a, b), std::max(a, b)});
            }
        std::sort(es.begin(), es.end());
        for (std::size_t i = 0; i < es.size();) {
            std::size_t j = i;
            while (j < es.size() && es[j] == es[i]) ++j;
            if (j - i == 1) {
                for (uint32_t v : {es[i].first, es[i].second}) {
                    float x = r.mesh.positions[3 * v], y = r.mesh.positions[3 * v + 1];
                    EXPECT_TRUE(x == 0.0f || y == 0.0f || std::abs(x - 1.0f) < 1e-6f ||
                                std::abs(y - 1.0f) < 1e-6f)
                        << "boundary vertex " << v << " at " << x << ", " << y;
                }
            }
            i = j;
        }
    }
}
