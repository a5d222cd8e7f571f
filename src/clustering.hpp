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
    std::vector<double> weight;                  ///< rho_j, one per item
    std::vector<double> point;                   ///< gamma_j, 3 per item
    std::vector<uint32_t> nbr_offsets, nbrs;     ///< item -> neighbour items
    /// For the local connectivity test (5.5), vertex items: the one-ring of each vertex in fan order
    /// (consecutive entries share a mesh edge), kInvalid separating fans / closing open fans.
    std::vector<uint32_t> ring_offsets, ring;
    /// For the same test, triangle items: the mesh's corners (Mesh::triangles) and triangles across each
    /// edge (Adjacency::tri_neighbors), walked around the triangle's corners. Not owned: they point into
    /// the mesh and adjacency given to build_item_graph, which must outlive the graph.
    const uint32_t* corners = nullptr;
    const uint32_t* across = nullptr;
    /// Without that data (empty ring, null pointers) an item only leaves its cluster when it has at most
    /// one neighbour there (a leaf: leaving cannot split it).

    /// Ring entries with this bit set are also graph neighbours of the item (kInvalid has it too: test
    /// for kInvalid first).
    static constexpr uint32_t kRingNeighbour = 0x80000000u;

    uint32_t num_items() const { return static_cast<uint32_t>(weight.size()); }
};

/// gradation > 0: rho = area * (curvature + eps)^gradation (curvature from normal variation over the
/// vertex ring, averaged onto triangles). threads: 0 = default, the result never depends on it.
ItemGraph build_item_graph(const Mesh& mesh, const Adjacency& adj, ItemKind kind, double gradation, int threads);

struct MinimizeOptions {
    uint32_t max_passes = 1000;
    const std::vector<uint8_t>* frozen = nullptr;  ///< items with frozen[i] != 0 never move (may be null)
    bool keep_connected = true;                    ///< refuse moves that split or empty a cluster
    int threads = 0;                               ///< 0 = default; the result never depends on it
};
struct MinimizeResult {
    uint32_t passes = 0;
    uint64_t moves = 0;
};

/// Minimizes eq. 7 from the labels given (labels[i] == kInvalid means null cluster: grows in, 5.4).
/// Each pass visits boundary edges whose clusters changed in the previous pass; a pass never raises F.
/// Stops when a pass moves nothing, or moves at most num_items/2000 items after the null cluster is
/// empty (the tail of such passes changes F by far less than 1e-4 relative), or after max_passes.
MinimizeResult minimize(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters,
                        const MinimizeOptions& opt);

/// Largest piece (by weight) of each cluster stays, other pieces become kInvalid (5.5). Returns pieces removed.
uint64_t split_disconnected(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters);

/// F of eq. 7 (items with kInvalid labels are ignored).
double energy(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters);

}  // namespace meshcvd
