#pragma once
// Internal: making the coarse mesh manifold (paper, section 6, plus the closed ball property of
// Edelsbrunner and Shah). The tools:
//  - scan_dual / find_violations: the paper's dual of a clustering and the configurations whose dual is
//    not a manifold, in one pass over the cluster-boundary vertices (scan_dual: parallel, what the
//    pipeline needs; find_violations: every kind counted, for diagnosis and the fallback);
//  - dual_fans / merge_dual: the local repair (src/dual.cpp): fans rebuilt where clusters were dissolved,
//    then merges back to N by edge collapses in the dual under the link condition (N unchanged), and,
//    unless the topology is kept, cuts of handles lighter than a cluster (the paper's filtering);
//  - contract_labels: the construction that is manifold by design, the last resort. Edges of the input are collapsed,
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

/// The boundary fan rule: which fan a boundary vertex v of the input (its open fan `fan`, as ordered_fan
/// gives it) contributes to the paper's dual. By default the cap of the loop is the apex of the fan: no
/// triangle, every cluster of the fan on the output boundary there (the output boundary loop is the link
/// of the cap). Where a triangle inside the fan (not the first or last) has another corner on the input
/// boundary (v is on a strip of the input one triangle wide, between two holes, a hole and the rim, or two
/// sides of one loop), the paper's rule instead (6.2: n - 2 triangles wherever n clusters meet, the open
/// fan read cyclically; the cap then meets only the clusters of v's two boundary edges). Why: such a strip
/// has no interior vertex, so with the cap as apex no clustering had a dual edge across it and every
/// cluster on it met the loop twice; the local repair failed on every scan with such strips
/// (dragon_vrip_res4, dragon_vrip_res2, truck, a torus with holes a cluster wide) and the whole-input
/// fallback ran. Both rules triangulate the same capped polygon (cap, fan's clusters), so mixing them per
/// vertex keeps the dual consistent. Depends on the input mesh only, not on the clustering.
bool paper_rule_at_boundary(const Mesh& mesh, const Adjacency& adj, uint32_t v, const std::vector<uint32_t>& fan);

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
/// gives the paper's dual (6.2) in dual_triangles: at each vertex where n >= 3 clusters meet, the n - 2
/// triangles fanned from its smallest cluster id in the fan's counter-clockwise order (oriented like the
/// input); a boundary vertex as paper_rule_at_boundary says (none, the cap of the loop as the apex, or
/// the paper's rule with its open fan read cyclically). One sequential pass over the triangles, then fan walks only at
/// vertices on a cluster boundary. `unite` receives pairs of clusters that would have to be repaired
/// together (a cluster against itself: not a disk; against num_clusters: to dissolve). dual_vertex
/// receives, for each dual triangle, the input vertex whose fan gave it. Every output may be null.
ViolationCounts find_violations(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& label,
                                uint32_t num_clusters, bool allow_handles, std::vector<uint8_t>* bad_cluster,
                                std::vector<uint32_t>* bad_vertices,
                                std::vector<uint32_t>* dual_triangles = nullptr,
                                std::vector<uint32_t>* unite = nullptr,
                                std::vector<uint32_t>* dual_vertex = nullptr);

struct DualScan {
    std::vector<uint32_t> triangles;        ///< the paper's dual (6.2), as find_violations builds it
    std::vector<uint32_t> triangle_vertex;  ///< the input vertex whose fan gave each triangle
    /// Clusters pinched at a vertex (twice in its fan) and, with_euler, those whose closed cluster has an
    /// Euler characteristic other than 1 (not a disk); sorted, unique.
    std::vector<uint32_t> bad;
    uint64_t pinched_vertices = 0, non_disk_clusters = 0, wide_corners = 0;
};

/// The pipeline's scan: the paper's dual of a triangle clustering and the cluster-level violations that
/// the dual's own check cannot see (a cluster with handles inside dualizes to a manifold of lower genus:
/// with_euler, for preserve_topology). Every other violation (pairs meeting in several arcs, triples at
/// several corners, annuli, clusters with fewer than three neighbours) shows as a defect of the dual, which
/// check_dual_mesh locates. Parallel over fixed chunks of vertices; the result does not depend on the
/// thread count and equals find_violations' dual.
DualScan scan_dual(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& label,
                   uint32_t num_clusters, bool with_euler);

/// The paper's fans (6.2) at the given input vertices under `label` (as find_violations builds them: n - 2
/// triangles from the smallest id where n >= 3 clusters meet, at a boundary vertex only under the paper's
/// rule (paper_rule_at_boundary); none next to an unlabelled triangle), appended to triangles, with the
/// vertex of each appended to triangle_vertex.
void dual_fans(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& vertices,
               const std::vector<uint32_t>& label, uint32_t num_clusters, std::vector<uint32_t>& triangles,
               std::vector<uint32_t>& triangle_vertex);

struct DualMerge {
    bool ok = false;                  ///< exactly `target` vertices reached
    std::vector<uint32_t> triangles;  ///< the merged dual; vertex = final cluster id in [0, target)
    std::vector<uint32_t> final_of;   ///< label -> final cluster id (kInvalid for a label the dual lacks)
    uint64_t merges = 0;
    uint64_t cuts = 0;  ///< handles closed (close_handles)
};

/// The local repair's second half: `dual` is the checked (manifold, oriented, no duplicates) dual of a
/// clustering whose labels [0, target) are sound clusters kept as they were and [target, num_labels) are
/// the triangles (atoms) of the clusters dissolved; unused labels are unreferenced. Pairs of labels whose
/// triangles share an input edge (`pairs`, a << 32 | b) are merged, lightest pair (label_weight summed)
/// first and each group once a round, by edge collapses in the dual under the link condition, so the dual
/// stays a manifold of the same topology at every step (Dey et al. 1999) and each merged cluster stays
/// connected; two sound clusters are not merged with each other. Only when every such pair is blocked,
/// any edge of the dual is considered. Stops at `target`. With close_handles (the topology need not be
/// kept), a merge the link condition refuses because a, b and a common neighbour d form a non-facial
/// cycle that does not separate (the meridian of a handle) lighter than a mean cluster is made possible
/// by cutting the dual along a b d and capping both sides (genus - 1): the copies on one side own no
/// label and are collapsed into their neighbours there, so the count is unchanged and the dual stays a
/// manifold. This is the paper's filtering of handles smaller than a cluster, which link-condition
/// merges alone can never do: tiny tubes of the input otherwise survive as slivers of tiny clusters.
DualMerge merge_dual(const std::vector<uint32_t>& dual, uint32_t num_labels, uint32_t target,
                     const std::vector<double>& label_weight, std::vector<uint64_t> pairs,
                     bool close_handles = false);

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
