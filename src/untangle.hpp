#pragma once
// Untangling of the coarse mesh where the manifold repair left folded rings (issue #4). Where the
// local repair (manifold_repair.hpp, dual.cpp) dissolved clusters and merged their triangles back
// under the link condition, the input's tiny handles survive as tubes of a few small clusters: the
// rings of those vertices are folded flat onto themselves, so every move of improve (judged against
// the ring normal, on the input surface) fails its fold test and the slivers stay. Here the vertices
// of the worst triangles move freely in space, kept within a share of the mean edge length of the
// input (and their triangles' centres too), to where the smallest angle of their triangles is largest.

#include <cstdint>

#include "closest_point.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

struct UntangleOptions {
    /// Vertices of triangles whose smallest angle is under this (degrees) move, if their ring is folded.
    /// Measured (coarsen(), seven shared cases + dragon_vrip_res2 -> 1000, _res4 -> 5000): 20: Dragon
    /// -> 20000 min angle 18.96, only the three Dragons change; 25: 18.46; 30: 21.2, and fandisk ->
    /// 2000 28.06 -> 30.10, horse -> 5000 26.80 -> 28.07 (folded at their creases), Hausdorff no higher.
    double angle_deg = 30.0;
    /// Only vertices whose ring is folded move: a triangle of the ring turned more than this (degrees)
    /// from the ring's area-weighted normal (improve's fold test: 60). 90: Dragon min angle 15.9 (the
    /// tangles' rims stay); every vertex (no test) at 35 degrees: +0.05 to +0.5 of mean min angle on
    /// all cases but the mean distance to the input up to 1.8 times (fandisk), vertices off flat parts.
    double fold_angle_deg = 60.0;
    /// How far (in mean edge lengths of the coarse mesh) a moved vertex, and the centre of each of its
    /// triangles, may end from the input surface (or no farther than it was, if it already was).
    /// Dragon -> 20000 (with max_uncover 0.15, angle 20): 0.25: min angle 17.2, Hausdorff 0.770%;
    /// 0.4: the same angle, 0.770%; 0.1 (max_uncover 0.25): 10.4.
    double max_offset = 0.25;
    /// max_offset for a vertex whose ring wraps round a tube: a triangle of the ring turned more than
    /// wrapped_fold_deg from the ring's normal, as around the Dragon's surviving tiny handles, where
    /// the input is a thin handle the tube's vertices must stand off to give its triangles room.
    /// Crease and ridge folds of the other cases stay under 90 degrees at their bad triangles
    /// (fandisk, max_planck, elephant, igea, horse: none over 100), so they keep max_offset: giving
    /// every folded vertex 0.6 (with angle 40) lifted fandisk's Hausdorff 0.965% -> 1.477% and
    /// max_planck's 0.862% -> 1.075%, both over ACVD's. Dragon -> 20000, min angle, seeds 0 / 1 / 2 /
    /// 3 / 4 (Hausdorff %): 0.25 (as max_offset): 20.49 / 15.65 / 13.42 / 13.48 / 22.69 (0.771 / 0.807
    /// / 0.636 / 1.616 / 0.885); 0.6 at 90 degrees: 29.89 / 23.40 / 28.92 / 30.00 / 28.77 (0.771 /
    /// 0.807 / 0.767 / 1.660 / 0.796; seed 3's is the input-to-output half, as before); at 110 degrees
    /// 29.96 / 23.40 / 27.92; 0.7 at 90: 30.00 / 26.47 / 22.82; 0.6 at 75: 29.92 / 23.36 / 28.92.
    /// The six other shared cases: bytes unchanged (with wrapped_max_diag; bunny_zipper -> 300 without
    /// it: mean min 51.32 -> 51.33).
    /// Tried and left out: angle_deg 40 for wrapped rings only (candidates and the second phase's
    /// cap): Dragon 30.29 / 26.50 / 28.89, but horse -> 5000 min angle 30.58 -> 30.03 (35: 30.08);
    /// angle_deg 40 for every vertex: mean min +0.05 Dragon, +0.8 fandisk, but Hausdorff max_planck
    /// 0.862 -> 0.978% (seed 2 0.772 -> 0.958%), fandisk seed 2 1.039 -> 1.084%, over ACVD's 1.05%.
    double wrapped_offset = 0.6;
    double wrapped_fold_deg = 90.0;
    /// ... but no more than this share of the coarse mesh's bounding-box diagonal: at N = 1000 the
    /// edges are long, and 0.6 of one put vertices 2.0% (dragon_vrip, _res4) and 4.8% (truck) of the
    /// diagonal off the input (test_shared_meshes allows 2%). Dragon -> 20000: 0.6 edge is 0.46%, so
    /// unchanged.
    double wrapped_max_diag = 0.005;
    /// How far (in mean edge lengths) a moved vertex's first position (on or near the input, where
    /// placement and improve put it) may end from its new triangles: the input there stays covered
    /// (the input-to-output half of the Hausdorff distance). Without this test, Dragon -> 20000 at
    /// max_offset 0.25: Hausdorff 0.770% -> 1.815% (a tangle's tip cut off); 0.25: 0.878%; 0.15: 0.770%.
    double max_uncover = 0.15;
    /// Second phase, over the vertices the first moved: the score of a position is the smallest angle
    /// of the vertex's triangles (capped at angle_deg, never lowered below it) plus this times their
    /// mean smallest angle. Measured at angle 20: 0: dragon_vrip_res4 -> 5000 mean min angle 46.74 ->
    /// 46.70 (the max-min moves cost the others), 0.5: 46.80, res2 -> 1000 44.14 -> 45.27.
    double mean_weight = 0.5;
    /// Gauss-Seidel rounds of each phase (each round recomputes its candidates).
    uint32_t rounds = 8;
};

struct UntangleStats {
    uint64_t moves = 0;       ///< vertex moves kept, both phases
    uint32_t candidates = 0;  ///< vertices considered in the first round
};

/// Moves vertices of `coarse` (connectivity unchanged: N, manifoldness, orientation and topology kept)
/// so that the smallest angle of the triangles around each vertex of a bad triangle, in a folded ring,
/// grows (compass search in space, 14 directions, under the distance tests of UntangleOptions).
/// Vertices on a boundary edge or a non-manifold edge are held. Sequential, so the result does not
/// depend on the thread count (a few dozen vertices). Tried and left out (Dragon -> 20000, seeds 0 / 1
/// / 2, min angle; as kept then: 21.2 / 23.2 / 13.0): also moving flat-ringed vertices next to a folded ring
/// 21.2 / 21.1 / 16.8; edge flips of bad triangles in the tangles as well (7-11 flips) 20.8 / 19.7 /
/// 16.9, Hausdorff up to 0.80%.
UntangleStats untangle_mesh(Mesh& coarse, const ClosestPointIndex& input, const UntangleOptions& opt);

}  // namespace meshcvd
