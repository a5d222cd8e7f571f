#pragma once
// Internal entry of build_dual for the coarsening pipeline, which has the input's adjacency already
// (building it is the largest cost of build_dual on big meshes).

#include "adjacency.hpp"
#include "meshcvd/dual.hpp"

namespace meshcvd {

/// As build_dual(input, clustering, options), with `adj` == build_adjacency(input).
DualResult build_dual(const Mesh& input, const Adjacency& adj, const Clustering& clustering,
                      const DualOptions& options);

/// The same from the clustering's parts, its labels taken by value: the pipeline moves them in (no
/// copy of 4 B per item; torus 1M: 4 MB of fresh pages).
DualResult build_dual(const Mesh& input, const Adjacency& adj, ItemKind items, uint32_t num_clusters,
                      std::vector<uint32_t> cluster_of_item, const DualOptions& options);

}  // namespace meshcvd
