#pragma once
// Internal entry of build_dual for the coarsening pipeline, which has the input's adjacency already
// (building it is the largest cost of build_dual on big meshes).

#include "adjacency.hpp"
#include "meshcvd/dual.hpp"

namespace meshcvd {

/// As build_dual(input, clustering, options), with `adj` == build_adjacency(input).
DualResult build_dual(const Mesh& input, const Adjacency& adj, const Clustering& clustering,
                      const DualOptions& options);

}  // namespace meshcvd
