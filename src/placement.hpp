#pragma once
// Where each coarse vertex goes (paper, 6.1, and the ACVD quadric post-step).

#include <cstdint>
#include <vector>

#include "closest_point.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/dual.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Positions (3 per cluster) of the coarse vertices. cluster_of_item has one entry per triangle
/// (ItemKind::triangles) or per vertex (ItemKind::vertices) of `input`, kInvalid for items in no cluster.
///  - closest: the input vertex (of the cluster's items) closest to the area-weighted centroid (6.1);
///  - project: the centroid moved to the closest point of the input surface;
///  - qem: the minimizer of the area-weighted quadric of the cluster's triangle planes (Garland-Heckbert),
///    pseudo-inverse with a relative cutoff so flat directions stay at the centroid; falls back to the
///    centroid when it lands farther than the cluster's radius; then projected onto the surface.
/// `index` (built on `input`) is used by project and qem; when null, one is built here.
/// A cluster with no item keeps (0, 0, 0). Deterministic at any thread count (0 = all cores).
/// `feet`, when given, receives per cluster the input triangle its point was projected onto (kInvalid
/// for closest placement and empty clusters): improve_mesh()'s seeds, which then need no point query.
std::vector<float> place_vertices(const Mesh& input, ItemKind kind,
                                  const std::vector<uint32_t>& cluster_of_item, uint32_t num_clusters,
                                  Placement placement, const ClosestPointIndex* index, int threads,
                                  std::vector<uint32_t>* feet = nullptr);

}  // namespace meshcvd
