#pragma once
// From a clustering to the coarse mesh (paper, section 6): one vertex per cluster, triangles where
// clusters meet, made manifold by first making the clustering dual-friendly.

#include <cstdint>
#include <vector>

#include "meshcvd/cluster.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Where the vertex of a cluster goes.
enum class Placement {
    closest,  ///< the input vertex closest to the cluster centroid (paper, 6.1)
    project,  ///< the centroid moved to the closest point of the input surface
    qem,      ///< the minimizer of the quadric of the cluster's planes, kept inside the cluster
};

struct DualOptions {
    bool manifold = true;            ///< repair the clustering so the dual is a manifold (N unchanged)
    /// keep genus and components (JobError naming the smallest N that works if impossible)
    bool preserve_topology = false;
    /// build_dual itself always places at the closest input vertex (6.1); the coarsening pipeline applies
    /// the other placements afterwards (src/placement.cpp).
    Placement placement = Placement::closest;
    /// false: build_dual leaves at the origin the vertex of every cluster that has items, for a caller
    /// that places them itself (the coarsening pipeline, src/placement.cpp); only the vertices of clusters
    /// left without items (possible after the whole-input contraction) are placed (6.1).
    bool place_vertices = true;
    /// Without preserve_topology: also close the small handles the local repair's merge-back meets, by
    /// cutting the dual along a 3-cycle around the handle and capping both sides (N unchanged). Off by
    /// default: measured on dragon_vrip -> 20000, seeds 0 to 2, it lifts the smallest angle from
    /// 1.2 / 0.65 / 1.2 to 1.3 / 8.2 / 4.6 degrees but the Hausdorff distance from 0.77 / 0.83 / 0.68 to
    /// 1.52 / 1.70 / 1.42 % of the diagonal (genus out 11-13 -> 2).
    bool cut_small_handles = false;
};

struct DualStats {
    uint64_t cells_moved = 0;        ///< items moved between clusters by the dual-friendly repair
    uint32_t repair_rounds = 0;      ///< rounds of the local repair (dissolve, rebuild the fans, check)
    /// clusters at a closed-ball violation (pinched; with preserve_topology, not a disk) or at a defect of
    /// the paper's dual of the clustering as given, before repair
    uint64_t violations_found = 0;
    /// 1 when the repaired clustering's dual still failed its check and the coarse mesh was built by the
    /// link-condition contraction instead (manifold, same topology as the input, by construction)
    uint64_t fallback_fixes = 0;
    /// 1 when the local repair made the coarse mesh: the clusters where the closed ball property fails (and
    /// where the dual shows a defect) are dissolved into their triangles, which are merged back to N
    /// clusters by edge collapses in the dual under the link condition (manifold at every step)
    uint64_t local_fixes = 0;
    uint64_t clusters_dissolved = 0;  ///< clusters the local repair dissolved
    /// small handles the local repair's merge-back cut along a 3-cycle and capped (never with
    /// preserve_topology): part of handles_closed
    uint64_t handles_cut = 0;
    int64_t genus_in = -1, genus_out = -1;
    uint64_t components_in = 0, components_out = 0;
    uint64_t handles_closed = 0;     ///< genus_in - genus_out when both are known
    double seconds_repair = 0, seconds_dual = 0;
};

struct DualResult {
    Mesh mesh;                              ///< vertex i is cluster i; oriented like the input
    std::vector<uint32_t> cluster_of_item;  ///< the clustering after repair (same N)
    DualStats stats;
};

/// Builds the coarse mesh of a clustering of `input` (triangle or vertex items). With
/// options.manifold, the result for a closed manifold input is closed, manifold, consistently oriented,
/// free of degenerate and duplicate triangles, with exactly clustering.num_clusters vertices.
DualResult build_dual(const Mesh& input, const Clustering& clustering, const DualOptions& options = {});

}  // namespace meshcvd
