// build_adjacency against a plain sort-based reference, at 1 and 2 threads (its passes run in parallel
// over fixed vertex chunks; the result must not depend on the thread count).
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <array>
#include <vector>

#include "adjacency.hpp"
#include "adjacency_components.hpp"
#include "meshcvd/generate.hpp"

namespace meshcvd {
namespace {

// Reference: half-edges sorted by (lower vertex, higher vertex, half-edge id).
void expect_matches_reference(const Mesh& m, const Adjacency& a) {
    const uint32_t nf = static_cast<uint32_t>(m.num_triangles());
    std::vector<std::array<uint32_t, 3>> keys;
    for (uint32_t h = 0; h < 3 * nf; ++h) {
        const uint32_t x = m.triangles[h], y = m.triangles[h - h % 3 + (h % 3 + 1) % 3];
        keys.push_back({std::min(x, y), std::max(x, y), h});
    }
    std::sort(keys.begin(), keys.end());
    std::vector<uint32_t> edge_verts, et_offsets{0}, et_tris, tri_edges(3 * nf);
    for (size_t i = 0; i < keys.size(); ++i) {
        if (i == 0 || keys[i][0] != keys[i - 1][0] || keys[i][1] != keys[i - 1][1]) {
            if (i > 0) et_offsets.push_back(static_cast<uint32_t>(i));
            edge_verts.push_back(keys[i][0]);
            edge_verts.push_back(keys[i][1]);
        }
        tri_edges[keys[i][2]] = static_cast<uint32_t>(edge_verts.size() / 2 - 1);
        et_tris.push_back(keys[i][2] / 3);
    }
    et_offsets.push_back(static_cast<uint32_t>(keys.size()));
    ASSERT_EQ(a.num_edges, edge_verts.size() / 2);
    EXPECT_EQ(a.edge_verts, edge_verts);
    EXPECT_EQ(a.et_offsets, et_offsets);
    EXPECT_EQ(a.et_tris, et_tris);
    EXPECT_EQ(a.tri_edges, tri_edges);
    for (uint32_t h = 0; h < 3 * nf; ++h) {
        const uint32_t e = tri_edges[h], b = et_offsets[e], d = et_offsets[e + 1] - b;
        uint32_t want = kInvalid;
        if (d == 2 && et_tris[b] != et_tris[b + 1]) want = et_tris[b] == h / 3 ? et_tris[b + 1] : et_tris[b];
        EXPECT_EQ(a.tri_neighbors[h], want) << "half-edge " << h;
    }
}

TEST(PerfAdjacency, MatchesReferenceAtAnyThreadCount) {
    Mesh m = make_torus(60000, 0.35, 0.8, 3);
    // A non-manifold fin, a degenerate triangle and an isolated vertex, so every edge degree occurs.
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices());
    m.positions.insert(m.positions.end(), {5, 5, 5, 6, 6, 6});
    m.triangles.insert(m.triangles.end(), {m.triangles[0], m.triangles[1], nv});
    m.triangles.insert(m.triangles.end(), {nv, nv, m.triangles[2]});
    for (int threads : {1, 2}) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
        const Adjacency a = build_adjacency(m);
        EXPECT_EQ(a.num_vertices, m.num_vertices());
        expect_matches_reference(m, a);
    }
}

void expect_same_components(const Mesh& m) {
    const Components want = triangle_components(m);
    const Components got = triangle_components(m, build_adjacency(m));
    EXPECT_EQ(got.count, want.count);
    EXPECT_EQ(got.of_triangle, want.of_triangle);
    EXPECT_EQ(got.area, want.area);  // same order of summation, so exactly equal
}

TEST(PerfAdjacency, ComponentsFromAdjacencyMatch) {
    // Two tori and a lone triangle: three components, all manifold.
    Mesh m = make_torus(20000, 0.35, 0.8, 5);
    const Mesh b = make_torus(8000, 0.2, 0.5, 6);
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices());
    for (size_t i = 0; i < b.positions.size(); ++i)
        m.positions.push_back(b.positions[i] + (i % 3 == 0 ? 3.f : 0.f));
    for (uint32_t x : b.triangles) m.triangles.push_back(x + nv);
    const uint32_t nv2 = static_cast<uint32_t>(m.num_vertices());
    m.positions.insert(m.positions.end(), {9, 0, 0, 10, 0, 0, 9, 1, 0});
    m.triangles.insert(m.triangles.end(), {nv2, nv2 + 1, nv2 + 2});
    EXPECT_EQ(triangle_components(m, build_adjacency(m)).count, 3u);
    expect_same_components(m);
    // A non-manifold fin and a degenerate triangle: the fallback.
    Mesh f = m;
    f.positions.insert(f.positions.end(), {5, 5, 5});
    f.triangles.insert(f.triangles.end(), {f.triangles[0], f.triangles[1], nv2 + 3});
    expect_same_components(f);
    Mesh d = m;
    d.triangles.insert(d.triangles.end(), {nv2, nv2, nv2 + 1});
    expect_same_components(d);
}

TEST(PerfAdjacency, EmptyMesh) {
    Mesh m;
    const Adjacency a = build_adjacency(m);
    EXPECT_EQ(a.num_edges, 0u);
    ASSERT_EQ(a.et_offsets.size(), 1u);
    EXPECT_EQ(a.et_offsets[0], 0u);
}

}  // namespace
}  // namespace meshcvd
