#pragma once
// Internal API of the ACVD clustering (paper, sections 5.1 to 5.5), shared with the manifold repair.
// The public entry point is meshcvd::cluster() (include/meshcvd/cluster.hpp), built on these.

#include <cstdint>
#include <vector>

#include "adjacency.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Items with weights, points and neighbours (CSR). Triangles: rho_j = area * density, gamma_j = centroid,
/// neighbours across manifold edges only. Vertices: rho_j = a third of the incident area * density,
/// gamma_j = the vertex, neighbours along mesh edges. Weights are clamped to [mean*1e-5, mean*1e5] (as
/// ACVD) so zero-area items still move without dominating; an item with no neighbour and no area keeps
/// weight 0 and is never given a cluster (kInvalid).
struct ItemGraph {
    ItemKind kind = ItemKind::triangles;
    /// rho_j and gamma_j of one item, interleaved in 16 bytes so that one cache line serves the eq. 10
    /// test of four items (the minimization is bound by memory, not arithmetic). Single precision is
    /// what the input positions carry; every sum over items is kept in double.
    struct Item {
        float p[3];  ///< gamma_j
        float w;     ///< rho_j
    };
    std::vector<Item> item;                   ///< one per item
    /// item -> neighbour items. Left empty for the input graph of triangle items, which reads its
    /// neighbours from `across` (below): 8 bytes per triangle of fresh memory saved (issue #6);
    /// add_neighbour_lists() builds them where wanted.
    std::vector<uint32_t> nbr_offsets, nbrs;
    /// Entries in all neighbour lists (the sum of the degrees), whichever way they are stored.
    size_t num_links = 0;
    /// For the local connectivity test (5.5), vertex items: the one-ring of each vertex in fan order
    /// (consecutive entries share a mesh edge), kInvalid separating fans / closing open fans.
    std::vector<uint32_t> ring_offsets, ring;
    /// For the same test, triangle items: the mesh's corners (Mesh::triangles) and triangles across each
    /// edge (Adjacency::tri_neighbors), walked around the triangle's corners. Not owned: they point into
    /// the mesh and adjacency given to build_item_graph, which must outlive the graph. A triangle's
    /// entries of `across` other than kInvalid are its neighbours, in edge order: the clustering reads
    /// them there (one array, no offsets) and build_item_graph builds no CSR lists for them.
    const uint32_t* corners = nullptr;
    const uint32_t* across = nullptr;
    /// Without that data (empty ring, null pointers) an item only leaves its cluster when it has at most
    /// one neighbour there (a leaf: leaving cannot split it), unless local_search is set.
    /// local_search: the graph carries no ring data by design (the coarse graphs of aggregates that
    /// cluster() starts from); an item may leave its cluster when its neighbours there are linked to
    /// each other by paths of at most two edges through the cluster, avoiding the item.
    bool local_search = false;

    /// Ring entries with this bit set are also graph neighbours of the item (kInvalid has it too: test
    /// for kInvalid first).
    static constexpr uint32_t kRingNeighbour = 0x80000000u;

    uint32_t num_items() const { return static_cast<uint32_t>(item.size()); }
    double weight(uint32_t i) const { return item[i].w; }
    const float* point(uint32_t i) const { return item[i].p; }
};

/// Fills nbr_offsets / nbrs of a triangle graph from `across` (kInvalid skipped, edge order), for
/// callers that read CSR lists or drop `across` (tests); a no-op if the lists are there already.
void add_neighbour_lists(ItemGraph& g);

/// gradation > 0: rho = area * (curvature + eps)^gradation (curvature from normal variation over the
/// vertex ring, averaged onto triangles). threads: 0 = default, the result never depends on it.
ItemGraph build_item_graph(const Mesh& mesh, const Adjacency& adj, ItemKind kind, double gradation,
                           int threads);

struct MinimizeOptions {
    uint32_t max_passes = 1000;
    const std::vector<uint8_t>* frozen = nullptr;  ///< items with frozen[i] != 0 never move (may be null)
    bool keep_connected = true;                    ///< refuse moves that split or empty a cluster
    int threads = 0;                               ///< 0 = default; the result never depends on it
    /// Stop after a pass that moves at most move_tolerance * num_items items or lowers F by less than
    /// rel_tolerance * F (see minimize()).
    double move_tolerance = 1e-3;
    double rel_tolerance = 8e-5;
};
struct MinimizeResult {
    uint32_t passes = 0;  ///< energy passes run (growth of the null cluster is not a pass)
    uint64_t moves = 0;   ///< items given out of the null cluster plus items moved between clusters
};

/// Minimizes eq. 7 from the labels given (labels[i] == kInvalid means null cluster, 5.4). First, every
/// null item that is reachable and not frozen is given to the nearest cluster along the item graph
/// (Dijkstra-like growth from all clusters at once; this never splits a cluster); with max_passes = 0
/// that is all it does. Then passes over the boundary edges (eq. 10 test, 5.2/5.3); each move lowers F,
/// so a pass never raises F. With keep_connected, a move is refused if it would empty its cluster or
/// if the local test cannot prove the cluster stays connected (so connected clusters stay connected).
/// Stops after a pass that moves at most opt.move_tolerance * num_items items or lowers F by less
/// than opt.rel_tolerance * F (defaults 1e-3 and 8e-5), or after max_passes. Labels must be
/// < num_clusters or kInvalid; items kInvalid that no cluster can reach (or frozen) stay kInvalid. Deterministic; identical for any opt.threads. Clusters are split
/// into 8 parts by label range for the parallel phase: labels numbered along the surface (as
/// cluster() does) make it efficient, any numbering gives the same kind of result, only slower.
MinimizeResult minimize(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters,
                        const MinimizeOptions& opt);

/// Largest piece (by weight) of each cluster stays, other pieces become kInvalid (5.5). Returns pieces
/// removed.
uint64_t split_disconnected(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters);

/// F of eq. 7 (items with kInvalid labels are ignored).
double energy(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters);

/// cluster() (include/meshcvd/cluster.hpp) on an adjacency the caller already has, so the pipeline
/// builds it once for clustering and dual. stats.seconds_adjacency is left 0.
Clustering cluster(const Mesh& mesh, const Adjacency& adj, const ClusterOptions& options);

}  // namespace meshcvd
