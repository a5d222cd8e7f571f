#pragma once
// Shared by test_dual.cpp and test_manifold.cpp: test clusterings and the promise check.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "adjacency.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/dual.hpp"
#include "meshcvd/mesh.hpp"
#include "meshcvd/quality.hpp"

namespace dualtest {

using namespace meshcvd;

/// Graph Voronoi of n seeds spread by a fixed LCG over the items (triangles or vertices): connected,
/// non-empty clusters, deliberately rougher than ACVD's so the repair has work to do.
inline Clustering bfs_clustering(const Mesh& m, uint32_t n, uint64_t seed,
                                 ItemKind kind = ItemKind::triangles) {
    Adjacency adj = build_adjacency(m);
    const uint32_t items = kind == ItemKind::triangles ? adj.num_triangles : adj.num_vertices;
    std::vector<std::vector<uint32_t>> nbr(items);
    if (kind == ItemKind::triangles) {
        for (uint32_t t = 0; t < items; ++t)
            for (uint32_t i = 0; i < 3; ++i)
                if (adj.tri_neighbors[3 * t + i] != kInvalid) nbr[t].push_back(adj.tri_neighbors[3 * t + i]);
    } else {
        for (uint32_t e = 0; e < adj.num_edges; ++e) {
            nbr[adj.edge_verts[2 * e]].push_back(adj.edge_verts[2 * e + 1]);
            nbr[adj.edge_verts[2 * e + 1]].push_back(adj.edge_verts[2 * e]);
        }
    }
    Clustering c;
    c.items = kind;
    c.num_clusters = n;
    c.cluster_of_item.assign(items, kInvalid);
    std::vector<uint32_t> queue;
    uint64_t s = seed * 6364136223846793005ull + 1442695040888963407ull;
    for (uint32_t k = 0; k < n;) {
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        uint32_t i = static_cast<uint32_t>((s >> 33) % items);
        if (c.cluster_of_item[i] != kInvalid) continue;
        c.cluster_of_item[i] = k++;
        queue.push_back(i);
    }
    for (std::size_t q = 0; q < queue.size(); ++q)
        for (uint32_t j : nbr[queue[q]])
            if (c.cluster_of_item[j] == kInvalid) {
                c.cluster_of_item[j] = c.cluster_of_item[queue[q]];
                queue.push_back(j);
            }
    return c;
}

inline double signed_volume(const Mesh& m) {
    double vol = 0;
    const auto& P = m.positions;
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        const float* a = &P[3 * m.triangles[3 * t]];
        const float* b = &P[3 * m.triangles[3 * t + 1]];
        const float* c = &P[3 * m.triangles[3 * t + 2]];
        vol += (double(a[0]) * (double(b[1]) * c[2] - double(b[2]) * c[1]) -
                double(a[1]) * (double(b[0]) * c[2] - double(b[2]) * c[0]) +
                double(a[2]) * (double(b[0]) * c[1] - double(b[1]) * c[0])) /
               6.0;
    }
    return vol;
}

/// The signed area of a flat mesh's projection onto the xy plane (counter-clockwise > 0).
inline double signed_area_z(const Mesh& m) {
    double area = 0;
    const auto& P = m.positions;
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        const float* a = &P[3 * m.triangles[3 * t]];
        const float* b = &P[3 * m.triangles[3 * t + 1]];
        const float* c = &P[3 * m.triangles[3 * t + 2]];
        area += 0.5 * ((double(b[0]) - a[0]) * (double(c[1]) - a[1]) - (double(b[1]) - a[1]) * (double(c[0]) - a[0]));
    }
    return area;
}

/// Duplicate triangles by index (any order), counted here independently of check_topology.
inline uint64_t duplicates_by_index(const Mesh& m) {
    std::vector<std::array<uint32_t, 3>> k(m.num_triangles());
    for (std::size_t t = 0; t < k.size(); ++t) {
        k[t] = {m.triangles[3 * t], m.triangles[3 * t + 1], m.triangles[3 * t + 2]};
        std::sort(k[t].begin(), k[t].end());
    }
    std::sort(k.begin(), k.end());
    uint64_t d = 0;
    for (std::size_t t = 1; t < k.size(); ++t) d += k[t] == k[t - 1] ? 1 : 0;
    return d;
}

/// The promise for a closed manifold input: closed, manifold, oriented outward, no degenerate or duplicate
/// triangles, exactly n vertices all used; with genus >= 0 also that genus. `outward` checks the signed
/// volume, a geometric proxy of the orientation (off for minimal triangulations, which closest-vertex
/// placement cannot embed).
inline void expect_promise(const Mesh& out, uint32_t n, const std::string& what, int64_t genus = -1,
                           uint64_t components = 0, bool outward = true) {
    SCOPED_TRACE(what);
    Topology t = check_topology(out);
    EXPECT_EQ(out.num_vertices(), n);
    EXPECT_EQ(t.unreferenced_vertices, 0u);
    EXPECT_TRUE(t.closed);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_EQ(t.nonmanifold_edges, 0u);
    EXPECT_EQ(t.nonmanifold_vertices, 0u);
    EXPECT_EQ(t.boundary_edges, 0u);
    EXPECT_EQ(t.inconsistent_edges, 0u);
    EXPECT_EQ(duplicates_by_index(out), 0u);
    for (std::size_t i = 0; i < out.num_triangles(); ++i) {
        uint32_t a = out.triangles[3 * i], b = out.triangles[3 * i + 1], c = out.triangles[3 * i + 2];
        ASSERT_TRUE(a != b && b != c && a != c) << "triangle " << i << " repeats a vertex";
    }
    if (outward) {
        EXPECT_GT(signed_volume(out), 0.0) << "not oriented outward";
    }
    if (genus >= 0) {
        EXPECT_EQ(t.genus, genus);
    }
    if (components > 0) {
        EXPECT_EQ(t.components, components);
    }
}

}  // namespace dualtest
