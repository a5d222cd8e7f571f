#pragma once
// The ACVD clustering (paper, sections 5.1 to 5.5) on its own.

#include <cstdint>
#include <vector>

#include "meshcvd/mesh.hpp"
#include "meshcvd/progress.hpp"

namespace meshcvd {

/// What is clustered: the paper's triangles (default), or vertices as ACVD and pyacvd do.
enum class ItemKind { triangles, vertices };

struct ClusterOptions {
    uint32_t num_clusters = 1000;           ///< N: exactly this many non-empty connected clusters
    ItemKind items = ItemKind::triangles;
    uint64_t seed = 0;                      ///< random seed of the initial cells (5.4)
    int threads = 0;                        ///< 0 = all cores; the result never depends on it
    double gradation = 0.0;                 ///< rho = curvature^gradation (0: uniform density)
    uint32_t max_passes = 1000;             ///< safety cap on minimization passes
    ProgressFn progress;                    ///< optional
    /// Initial cells (5.4), then null-cluster growth. spread_seeds: one seed in each of N strata of equal
    /// weight along a Morton curve (evenly spread); weighted_seeds: drawn with probability proportional to
    /// weight (area x density); random_seeds: the paper's uniform pick over items.
    enum class Init { spread_seeds, weighted_seeds, random_seeds } init = Init::spread_seeds;
};

struct ClusterStats {
    uint32_t passes = 0;                  ///< minimization passes, all rounds
    uint64_t moves = 0;                   ///< items moved between clusters
    uint32_t connectivity_rounds = 0;     ///< 5.5 repair rounds needed
    double energy = 0.0;                  ///< final F (eq. 7)
    double seconds_adjacency = 0, seconds_init = 0, seconds_minimize = 0, seconds_connectivity = 0;
    double seconds_item_graph = 0;        ///< weights, points, neighbours, rings (after adjacency)
    uint32_t components = 0;              ///< connected components of the item graph with nonzero weight
    /// When N < components, the smallest components get no cluster: their items stay kInvalid.
    uint32_t components_without_cluster = 0;
    uint64_t items_without_cluster = 0;   ///< items left kInvalid (those, plus isolated zero-area items)
};

struct Clustering {
    ItemKind items = ItemKind::triangles;
    uint32_t num_clusters = 0;
    /// Cluster id of every item (triangle or vertex of the mesh given), in [0, num_clusters), or
    /// kInvalid for an item that carries no weight and touches nothing (isolated zero-area triangle,
    /// unreferenced vertex), or that lies in a component given no cluster because N < components
    /// (see ClusterStats::components_without_cluster).
    std::vector<uint32_t> cluster_of_item;
    ClusterStats stats;
};

/// Clusters `mesh` into options.num_clusters connected clusters that approximate a centroidal Voronoi
/// diagram. N is spread over connected components by area. Throws JobError when N is impossible
/// (0, or more clusters than items).
Clustering cluster(const Mesh& mesh, const ClusterOptions& options);

}  // namespace meshcvd
