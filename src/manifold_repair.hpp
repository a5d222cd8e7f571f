#pragma once
// Internal: making the coarse mesh manifold (paper, section 6, plus the closed ball property of
// Edelsbrunner and Shah). Two tools:
//  - find_violations / repair_clustering: detect, in one pass over the cluster-boundary vertices, the
//    configurations whose paper dual is not a manifold, and move cells between clusters (N unchanged);
//  - contract_labels: the construction that is manifold by design. Edges of the input are collapsed,
//    each collapse only when the link condition holds, so every intermediate mesh is a manifold of the
//    input's topology; first inside clusters, then (if some cluster cannot shrink to one vertex) between
//    the lightest neighbouring groups, until exactly `target` vertices remain.

#include <cstdint>
#include <vector>

#include "adjacency.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Triangles around input vertex v in counter-clockwise order seen from outside (each next triangle is
/// across the edge from the previous one's third corner to v). An open fan starts at the boundary and the
/// function returns false; a closed fan returns true.
bool ordered_fan(const Mesh& mesh, const Adjacency& adj, uint32_t v, std::vector<uint32_t>& fan);

struct ViolationCounts {
    uint64_t pinched_vertices = 0;   ///< a cluster appears twice in the cyclic cluster sequence of a vertex
    uint64_t non_disk_clusters = 0;  ///< Euler characteristic of the closed cluster != 1
    uint64_t multi_arc_pairs = 0;    ///< two clusters whose common boundary is not exactly one arc
    uint64_t repeated_triples = 0;   ///< three clusters meeting at more than one corner
    uint64_t wide_corners = 0;       ///< corners where 4+ clusters meet (fanned, ambiguous)
    uint64_t few_neighbours = 0;     ///< interior cluster with fewer than 3 neighbours
    uint64_t unlabelled = 0;         ///< cluster-boundary vertices next to a triangle without a cluster
    uint64_t total() const {
        return pinched_vertices + non_disk_clusters + multi_arc_pairs + repeated_triples + few_neighbours +
               unlabelled;
    }
};

/// Counts closed-ball violations of a triangle clustering and flags the clusters involved
/// (bad_cluster[c] bit 1; bit 2: the cluster is not a disk, Euler characteristic != 1 or pinched; bit 4:
/// not a disk and not accepted, to be split) and the input vertices where they show (pinches, ends of extra
/// arcs, repeated corners; sorted, unique). With allow_handles, a cluster of negative Euler characteristic is
/// accepted (most often a disk with handles inside: its dual closes them, the paper's filtering; if it is
/// not, the output check catches it). Boundary loops count as one more cluster (their cap). The same pass
/// gives the paper's dual (6.2) in dual_triangles: at each interior vertex where n >= 3 clusters meet, the n
/// - 2 triangles fanned from its smallest cluster id in the fan's counter-clockwise order (oriented like the
/// input); boundary vertices give none (the cap of the loop would be the apex of their fan, and the output
/// boundary is the link of that cap). One sequential pass over the triangles, then fan walks only at
/// vertices on a cluster boundary. `unite` receives pairs of clusters to repair together (see
/// split_bad_regions). Every output may be null.
ViolationCounts find_violations(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& label,
                                uint32_t num_clusters, bool allow_handles, std::vector<uint8_t>* bad_cluster,
                                std::vector<uint32_t>* bad_vertices,
                                std::vector<uint32_t>* dual_triangles = nullptr,
                                std::vector<uint32_t>* unite = nullptr);

/// One round of local repair of a triangle clustering at the vertices find_violations reported: the runs
/// of a pinched cluster other than its longest go to the cluster before them in the fan; any other bad
/// corner is absorbed by the cluster holding most of its fan (so the corner disappears). Never empties a
/// cluster; may disconnect one (the caller restores connectivity). Returns the number of triangles moved.
uint64_t repair_clustering(const Mesh& mesh, const Adjacency& adj, std::vector<uint32_t>& label,
                           uint32_t num_clusters, const std::vector<uint32_t>& bad_vertices);

/// Repairs the regions where violations are: clusters that are not disks (annuli around thin parts), pairs
/// meeting along several arcs and triples meeting at several corners are joined (`unite` from
/// find_violations), and each joined region is cut again into as many sectors of equal area as it has
/// clusters, at least three, around its axis of least spread (consecutive sectors meet along one arc; a
/// ring cut in three or more gives disks). Missing labels come from merging the lightest sound cluster into
/// its lightest sound neighbour, so N stays. Returns the triangles relabelled; the caller restores
/// connectivity.
uint64_t split_bad_regions(const Mesh& mesh, const Adjacency& adj, const std::vector<double>& tri_area,
                           std::vector<uint32_t>& label, uint32_t num_clusters,
                           const std::vector<uint8_t>& bad_cluster, const std::vector<uint32_t>& unite);

/// Relabels pieces of disconnected clusters (over triangle neighbours) with the label of an adjacent
/// cluster and re-seeds clusters left empty so that there are exactly N connected non-empty clusters.
void restore_connected(const Adjacency& adj, const std::vector<double>& tri_area,
                       std::vector<uint32_t>& label, uint32_t num_clusters);

struct ContractResult {
    Mesh mesh;                    ///< triangles only (positions empty); vertex i = group i
    std::vector<uint32_t> group;  ///< input vertex -> output vertex
    uint32_t num_vertices = 0;    ///< output vertices (== target unless stalled)
    bool stalled = false;         ///< the link condition blocked every edge above `target`
    uint64_t merges = 0;          ///< collapses between groups of different labels
    uint32_t rounds = 0;          ///< rounds of the second stage
    uint32_t flips = 0;           ///< edge flips that unblocked a collapse
};

/// Contracts the input (a clean oriented manifold, open or closed) towards one vertex per label. Output
/// vertex l is label l whenever label l ends as one group. vertex_weight orders the merges between
/// groups (lightest first). Vertices labelled kInvalid (e.g. those of clusters that are not disks, which
/// would shrink to rings) are only merged in the second stage, agglomeratively.
ContractResult contract_labels(const Mesh& mesh, const Adjacency& adj,
                               const std::vector<uint32_t>& vertex_label, uint32_t num_labels,
                               const std::vector<double>& vertex_weight, uint32_t target);

}  // namespace meshcvd
