#pragma once
// Flat (CSR) adjacency of a triangle mesh: the one shared representation every stage builds on.
// 32-bit indices throughout; built in O(V + F) with counting sorts, no hashing, no per-element heap.

#include <cstdint>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd {

struct Adjacency {
    uint32_t num_vertices = 0, num_triangles = 0, num_edges = 0;

    /// vertex -> incident triangles, ascending: vt_tris[vt_offsets[v] .. vt_offsets[v+1]).
    std::vector<uint32_t> vt_offsets, vt_tris;

    /// Undirected edges: edge e joins edge_verts[2e] < edge_verts[2e+1]. Edges are numbered by
    /// (lower vertex, higher vertex), so numbering is independent of thread count.
    std::vector<uint32_t> edge_verts;
    /// tri_edges[3t+i] is the edge from corner i to corner (i+1)%3 of triangle t.
    std::vector<uint32_t> tri_edges;
    /// edge -> triangles, ascending: 1 for a boundary edge, 2 for a manifold one, more if non-manifold.
    std::vector<uint32_t> et_offsets, et_tris;
    /// tri_neighbors[3t+i]: the triangle across edge i of t, or kInvalid where that edge is a boundary
    /// or non-manifold edge (so clustering never crosses a non-manifold edge).
    std::vector<uint32_t> tri_neighbors;

    uint32_t edge_degree(uint32_t e) const { return et_offsets[e + 1] - et_offsets[e]; }
};

/// Builds the full adjacency. Indices must be < num_vertices (checked by the caller: readers and clean).
Adjacency build_adjacency(const Mesh& mesh);

/// The prefix step of a counting sort done in two halves (each half counts into its own array, in
/// parallel): on entry first[k + 1] and second[k] hold key k's counts in the first and second half; on
/// exit first[k] is where k's list starts (the first half's fill cursor) and second[k] where its
/// second-half part starts (the second half's cursor). Returns the total. Serial; the order of every
/// list is the items' order, as one pass would give.
inline uint32_t two_half_prefix(uint32_t* first, uint32_t* second, uint32_t num_keys) {
    uint32_t run = 0;
    for (uint32_t k = 0; k < num_keys; ++k) {
        const uint32_t a = first[k + 1], b = second[k];
        first[k] = run;
        second[k] = run + a;
        run += a + b;
    }
    return run;
}
/// The same for a bare triangle array over `num_vertices` vertices (no positions needed).
Adjacency build_adjacency(uint32_t num_vertices, const std::vector<uint32_t>& triangles);

/// What the adjacency build can tell about a mesh without a triangle repeating an index, read off
/// the data its passes hold anyway (clean's fast path: no second pass over the mesh's scattered
/// triangles for these).
struct AdjacencyChecks {
    bool at_most_two_per_edge = true;  ///< no edge has more than two triangles
    /// The two triangles of every two-triangle edge run it opposite ways (orientation consistent).
    bool consistent = true;
};
/// build_adjacency(num_vertices, triangles) (the same adjacency), with the checks above.
Adjacency build_adjacency(uint32_t num_vertices, const std::vector<uint32_t>& triangles, AdjacencyChecks& checks);

/// Frees tri_edges and et_tris, keeping the rest (edge_degree() too): after the boundary half-edges
/// are listed, the clustering and the dual read neither (only the dual's fallback, which rebuilds
/// them), so the pipeline drops them there: ~24 B per input triangle off both peaks (issue #6).
void drop_edge_lists(Adjacency& adj);

/// Per half-edge (3t + i): 1 where its edge has one triangle (a boundary edge), else 0; empty when
/// there is no boundary edge at all (a closed mesh).
std::vector<uint8_t> boundary_half_edges(const Adjacency& adj);

/// Only vertex -> triangles (cheaper, for stages that need nothing else).
void build_vertex_triangles(const Mesh& mesh, std::vector<uint32_t>& offsets, std::vector<uint32_t>& tris);
void build_vertex_triangles(uint32_t num_vertices, const std::vector<uint32_t>& triangles,
                            std::vector<uint32_t>& offsets, std::vector<uint32_t>& tris);
/// The same over a bare array of 3 * num_triangles indices.
void build_vertex_triangles(uint32_t num_vertices, const uint32_t* triangles, uint32_t num_triangles,
                            std::vector<uint32_t>& offsets, std::vector<uint32_t>& tris);

}  // namespace meshcvd
