#pragma once
// Coarse vertices of clusters on an open input's boundary go onto that boundary (issue #4: "boundary
// loops stay boundary loops, their vertices on the input boundary").

#include <cstdint>
#include <vector>

#include "adjacency.hpp"
#include "closest_point.hpp"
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

/// After improve: a boundary cluster's vertex sits on the rim, so the rest of its items (up to a
/// cluster's width from the rim: a lip or a foot in front of a hole) is covered only by the fans that
/// reach from the rim to the next ring, and can lie far from the output (bunny_zipper -> 300: a lip
/// 1 cm in front of the largest hole, 0.5 mean edge lengths, the worst distance of the whole mesh).
/// The bar is the interior: the farthest any interior cluster's input point lies from the triangles
/// around it and its neighbours. For each coarse boundary vertex whose cluster's farthest point is
/// over that bar, one interior neighbour moves part of the way towards that point (1/4 to all of it,
/// then onto the input with `input_index`): the move that brings the cluster's farthest distance
/// lowest (down to the bar; then the best angles), if it lowers it by 4% at least, leaves the other
/// clusters around the neighbour no farther than before or than the bar, its triangles' centroids no
/// farther from the input, and no triangle of its ring turned over by 60 degrees or under its ring's
/// old smallest angle (or 25 degrees, if that is lower). Serial, in vertex order: one fixed result.
/// Inputs without boundary clusters over the bar (scanned up to the boundary's farthest) pay one
/// pass over the input's vertices. Returns the number of vertices moved.
uint32_t cover_boundary_clusters(const Mesh& input, ItemKind kind, const std::vector<uint32_t>& cluster_of_item,
                                 const ClosestPointIndex& input_index, Mesh& coarse);

struct RimSlideOptions {
    uint32_t rounds = 4;      ///< passes over the rim vertices (0: off)
    double angle_deg = 35.0;  ///< a rim vertex with a triangle under this smallest angle slides
    double reach = 0.5;       ///< at most this many of its two rim edges' mean length along the loop
    double max_cut = 0.1;     ///< its rim edges may cut the input's boundary by this much of that length
};

/// After improve: a coarse boundary vertex (one boundary edge in, one out) with a triangle under
/// opt.angle_deg slides along the input's boundary loop (1D, by arc length, between its two rim
/// neighbours) to where its ring's smallest angle is largest, if no triangle of its ring turns by 60
/// degrees and its two rim edges cut into the input's boundary no deeper than they did or than
/// opt.max_cut of their length. Corners of the input's loop are held. `input_index` is over `input`
/// (it finds where on the loops a vertex lies). Serial, worst first: one fixed result. Returns the
/// moves.
uint32_t slide_rim_vertices(const Mesh& input, const std::vector<uint32_t>& boundary,
                            const ClosestPointIndex& input_index, Mesh& coarse,
                            const RimSlideOptions& opt = RimSlideOptions());

struct RimFlipOptions {
    uint32_t passes = 4;
    double min_gain = 0.05;      ///< in the sine of the pair's smallest angle
    double max_bend_deg = 30.0;  ///< the new pair may bend this much, or as much as the old one did
};

/// Edge flips at the rim: an edge whose quad has a boundary vertex flips when the pair's smallest
/// angle (sine) gains opt.min_gain, the new pair bends no more than the old one did (or than
/// opt.max_bend_deg), each new triangle faces within 60 degrees of an old one, and the new edge's
/// middle is no farther from the input than the old edge's. Serial, best gain first. Returns the flips.
uint32_t flip_rim_edges(const ClosestPointIndex& input_index, Mesh& coarse,
                        const RimFlipOptions& opt = RimFlipOptions());

}  // namespace meshcvd
