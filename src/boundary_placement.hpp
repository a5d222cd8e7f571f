#pragma once
// Coarse vertices of clusters on an open input's boundary go onto that boundary (issue #4: "boundary
// loops stay boundary loops, their vertices on the input boundary").

#include <cstdint>
#include <vector>

#include "adjacency.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// The half-edges (3t + i: from corner i to corner (i + 1) % 3 of triangle t) of the edges with one
/// triangle, ascending; empty for a closed mesh. Small next to the adjacency it comes from, so it can
/// outlive it.
std::vector<uint32_t> boundary_half_edge_list(const Adjacency& adj);

/// Puts the boundary vertices of `coarse` (the dual: vertex c = cluster c) onto the input's boundary.
/// A cluster that owns boundary edges goes to the middle (by arc length) of its longest run of them
/// along a loop: the output loop then follows the input loop with vertices spread as the clusters
/// are. A boundary edge belongs to its triangle's cluster (triangle items) or half to each end vertex's
/// cluster (vertex items). A coarse boundary vertex whose cluster only touches the boundary at a vertex
/// (the dual can put one between two runs) goes to the nearest such input boundary vertex.
/// `boundary` is boundary_half_edge_list() of `input`; kind and cluster_of_item as for
/// place_vertices(). Returns the number of vertices moved. Serial: the boundary is a small part of the
/// input, and the one pass over all triangles runs only for the rare vertex-touching clusters.
uint32_t place_boundary_vertices(const Mesh& input, ItemKind kind, const std::vector<uint32_t>& cluster_of_item,
                                 const std::vector<uint32_t>& boundary, const Mesh& coarse,
                                 std::vector<float>& positions);

}  // namespace meshcvd
