#pragma once
// The stages that run before clustering: clean() repairs what real meshes get wrong (duplicate
// vertices and faces, zero-area faces, non-manifold edges and vertices, inconsistent orientation,
// floating specks), refine() adds triangles where the input is too coarse for the requested number
// of clusters (the paper's clustering needs many triangles per cluster, section 5).

#include <cstdint>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Every step can be switched off; all are on by default. Order: check, weld, degenerate, duplicates,
/// cut, orient, small components, unreferenced vertices.
struct CleanOptions {
    bool weld = true;               ///< merge vertices at exactly equal positions (-0 equals +0)
    bool drop_unreferenced = true;  ///< drop vertices no remaining triangle uses
    bool drop_degenerate = true;    ///< zero-area (cross product exactly 0) and repeated-index triangles
    /// Same vertex set as an earlier triangle: the first is kept, also when the later one has the
    /// opposite orientation (a two-sided sheet collapses to one side).
    bool drop_duplicates = true;
    /// Cut non-manifold edges and vertices apart (by giving pieces their own vertex copies) so that
    /// every edge has at most two triangles and the triangles around every vertex form one fan.
    bool split_nonmanifold = true;
    /// Consistent orientation per orientable component; closed components outward (positive
    /// signed volume), open ones with the fewest flips. Non-orientable components are left as they are.
    bool orient = true;
    bool check_finite = true;  ///< NaN/inf coordinates -> InputError
    /// Components (through shared edges) with area < share * total area are dropped; 0 keeps all.
    double min_component_share = 0;
};

/// Counts of what clean() did, for the user-facing report.
struct CleanReport {
    uint64_t welded_vertices = 0;        ///< input vertices merged into an earlier equal one
    uint64_t unreferenced_vertices = 0;  ///< vertices dropped because no kept triangle uses them
    uint64_t degenerate_triangles = 0;   ///< dropped: repeated index or exactly zero area
    uint64_t duplicate_triangles = 0;    ///< dropped: same vertex set as an earlier triangle
    uint64_t nonmanifold_edges_cut = 0;  ///< edges that had more than two triangles
    /// Vertices whose triangles formed several fans, not counting the endpoints of cut edges.
    uint64_t nonmanifold_vertices_cut = 0;
    uint64_t vertex_copies = 0;  ///< vertices added by cutting (edges and vertices together)
    uint64_t flipped_triangles = 0;
    uint64_t non_orientable_components = 0;
    uint64_t components = 0;  ///< components through shared edges, before dropping small ones
    uint64_t dropped_components = 0, dropped_triangles = 0;  ///< by min_component_share
};

struct CleanResult {
    Mesh mesh;
    /// Input vertex -> output vertex (the first copy where a vertex was cut), or kInvalid if dropped.
    std::vector<uint32_t> vertex_of_input_vertex;
    /// Output triangle -> the input triangle it came from. Output triangles keep the input order.
    std::vector<uint32_t> triangle_origin;
    CleanReport report;
};

/// Throws InputError for an index out of range, a malformed array size or (check_finite) a non-finite
/// coordinate. Output vertices keep the input order among survivors; copies made by cutting follow.
/// With drop_degenerate off, triangles with a repeated index are kept but take no part in cutting or
/// orienting (so the manifold promise excludes them). Deterministic.
CleanResult clean(const Mesh& mesh, const CleanOptions& options = {});

/// Components of a (clean, manifold) mesh through shared manifold edges: component id per triangle
/// (numbered in order of their first triangle) and the area of each.
struct Components {
    uint32_t count = 0;
    std::vector<uint32_t> of_triangle;
    std::vector<double> area;
};
Components triangle_components(const Mesh& mesh);

struct RefineOptions {
    uint64_t min_triangles = 0;  ///< 1:4 subdivide until there are at least this many triangles
    /// First split edges longer than ratio * mean edge length (of the input), a bounded number of
    /// passes; <= 0 (or not finite) switches this off.
    double max_edge_ratio = 3.0;
    uint64_t max_triangles = 200000000;  ///< memory limit: a request that needs more throws JobError
};

struct RefineResult {
    Mesh mesh;
    std::vector<uint32_t> triangle_origin;  ///< output triangle -> input triangle
    uint32_t long_edge_splits = 0;          ///< edges split at their midpoint
    uint32_t subdivisions = 0;              ///< number of 1:4 subdivision rounds
};

/// Splits long edges, then applies 1:4 midpoint subdivision as many times as min_triangles needs.
/// New vertices lie on the flat input triangles, so the geometry is unchanged. Keeps manifoldness,
/// orientation and boundaries. Throws JobError before allocating when min_triangles needs more than
/// max_triangles (long-edge splitting merely stops at the limit). Indices must be in range.
RefineResult refine(const Mesh& mesh, const RefineOptions& options);

}  // namespace meshcvd
