#pragma once
// Clean-up of the coarse mesh after placement: edge flips and tangential smoothing that raise triangle
// quality without changing the vertex count or the topology.

#include <cstdint>
#include <vector>

#include "closest_point.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Where a smoothing step moves a vertex (before projection back to the input).
enum class Smoothing {
    centroid,   ///< area-weighted mean of the ring's triangle centroids (Lloyd-like)
    odt,        ///< area-weighted mean of the ring's circumcentres (optimal Delaunay triangulation)
    laplacian,  ///< mean of the neighbours (uniform weights): the best angles measured
    /// Newton minimizer, in the tangent plane, of the ring's sum of inverse mean ratios (sum of squared
    /// edges / area). Measured on the seven shared cases: mean min angle within +-0.1 degree of
    /// laplacian, Q avg 0.001 lower, slower; 30 steps: +0.1 degree over laplacian's 30 steps.
    mean_ratio,
    /// Discrete Lloyd step: centroid of the vertex's Voronoi cell restricted to its ring (per triangle
    /// vertex, edge midpoints and the circumcentre, clamped into an obtuse triangle). Measured: 2.5-3
    /// degrees of mean min angle and 0.04 of Q avg below laplacian on the seven shared cases (the
    /// centroidal tessellation is not what makes the Delaunay triangles equilateral; uneven cells
    /// pull their vertices).
    cvt,
};

struct ImproveOptions {
    /// Flips run in parallel rounds (the best candidate of each neighbourhood flips, deterministic at
    /// any thread count); a "sweep" below is a budget of 10 rounds, the first over all edges, later
    /// ones over the edges near the previous round's flips.
    uint32_t flip_passes = 10;  ///< at most this many flip sweeps first and after the last smoothing step
    uint32_t flip_passes_between = 2;  ///< at most this many sweeps before each later smoothing step
    /// Jacobi tangential smoothing steps, each followed by projection. Steps x weight measured on the six
    /// shared cases (bunny, max_planck, dragon, elephant, fandisk, igea): uniform weights 0.6 x 10 give
    /// 0.5-1 degree of mean min angle more than area-weighted centroids 0.8 x 10 (ODT: 0.5 less), the
    /// Hausdorff distance staying under ACVD's; 20 steps add only 0.1-0.3 degree.
    uint32_t smoothing_steps = 10;
    /// Fraction of the way to the target moved per step. 0.9 (was 0.6), measured on the seven shared
    /// cases (bench_improve replay): mean min angle +0.05 to +0.25 degree, Q avg +0.001 to +0.003, the
    /// same time; horse -> 5000 min angle 10.9 -> 18.4 degrees, elephant's 30.2 -> 29.1, igea's
    /// 34.2 -> 33.3; Hausdorff within +0.04% of the diagonal (max_planck 0.95% -> 0.99%). 1.0: fandisk's
    /// min angle 27.3 -> 26.2; 1.15: oscillation (fandisk 5.8 degrees).
    double smoothing_weight = 0.9;
    /// Project the vertices back onto the input every this many smoothing steps (and after the last);
    /// in between, steps are tangential only. The closest-point queries were most of the smoothing
    /// time; measured on the seven shared cases, every 2nd step gives the same mean min angle and Q avg
    /// (within 0.03 degree / 0.001) and the same Hausdorff distance (within 0.01% of the diagonal),
    /// torus 1M -> 10k: improve CPU 0.30 -> 0.19 s. Every 3rd: elephant's Hausdorff 0.88% -> 1.05%.
    uint32_t project_every = 2;
    /// Tangential moves per smoothing step (the projection, when the step has one, after the last; the
    /// later moves of a step keep the first one's vertex kinds). Coarsen passes its own step count
    /// (10), so this is how the moves are doubled: 20 moves, still 5 projections. Measured on the
    /// seven shared cases (bench_improve replay, weight 0.9): +0.1-0.25 degree of mean min angle and
    /// +0.002-0.003 of Q avg, elephant's min angle 29.1 -> 34.6, igea's 33.3 -> 32.9, Hausdorff within
    /// +0.04% of the diagonal except dragon (0.96% -> 1.06%, ACVD 1.80%); torus 1M -> 100k: 52.87 ->
    /// 53.42 degrees. Improve instructions (callgrind, 1 thread, against 1 move at weight 0.6): dragon
    /// -> 20000 +31%, torus 1M -> 10000 +27%, -> 100000 +26%. The fold check (moves that turn a
    /// triangle over are undone) runs once per step, after its last move, and undoes all of the step's
    /// moves of the vertices it blames: measured against a check after each move, on the seven shared
    /// cases mean min angle -0.01 to +0.07 degree (bunny), Q avg within 0.001, elephant's min angle
    /// 34.56 -> 34.44, Hausdorff no higher (+0.002% of the diagonal at most); torus 1M -> 10k and ->
    /// 100k unchanged (nothing undone there); improve -6% instructions at torus 1M -> 100k.
    uint32_t moves_per_step = 2;
    Smoothing smoothing = Smoothing::laplacian;
    /// Work on the triangles sorted by their lowest vertex (put back in their slots at the end): the
    /// passes over the vertices then read their rings' triangle data nearly in order (see
    /// improve_mesh(); torus 1M -> 100k: the moves' CPU time -40%; whole command, perf samples in
    /// Improver's code, 3 runs interleaved with a2ce6ac: torus 1M -> 100k 2261-2361 -> 1844-1862,
    /// Dragon -> 20k 1062-1137 -> 480-804; the same output bytes on the seven shared cases at seeds
    /// 0-2 but fandisk seed 1, where one vertex moved by 5e-18). Off: the triangles as given.
    bool sort_triangles = true;
    /// Crease vertices slide along their crease line (to the middle of their two crease neighbours)
    /// instead of being held; crease ends and junctions (corners) are held.
    bool slide_creases = true;
    /// A sliding crease vertex's target along the crease: this fraction of the way from the middle of
    /// its two crease neighbours to its ring's smoothing target (the mean of all its neighbours), so
    /// the crease's vertices follow the rows beside it. Measured on the seven shared cases (seed 0,
    /// after slide_ridges; mean min angle / min angle / Hausdorff %, 0 -> 0.5): fandisk -> 2000 51.00
    /// -> 51.39 / 30.97 -> 31.87 / 0.965 =, max_planck 53.28 -> 53.41 / 31.99 -> 35.21 / 0.999 ->
    /// 0.862, bunny 51.17 -> 51.32 / 16.52 = / 3.488 -> 3.394, elephant 52.29 -> 52.40 / 34.26 ->
    /// 35.04 / 0.765 -> 0.766, igea 53.94 -> 53.96 / 35.49 -> 35.33 / 0.290 -> 0.307, horse 53.37 ->
    /// 53.41 / 31.25 -> 30.58 / 0.552 -> 0.556, Dragon 53.53 -> 53.57 / 20.08 -> 20.49 / 0.771 =;
    /// torus 1M -> 10k the same bytes. 0.65: fandisk 51.45 but elephant's min angle 32.89, horse's
    /// Hausdorff 0.69%; 1 (the ring's target alone): fandisk 51.40, bunny 50.83.
    double crease_ring_pull = 0.5;
    /// A vertex whose ring bends like a crease, where the input has one too (input_creases()), but
    /// with no crease edge in its ring (a ridge rounded at the coarse resolution: an ear's rim, a
    /// finger) slides along the ridge's axis (ridge_axis()) instead of being held, so it stays on the
    /// ridge (freed in every direction, such vertices slid off: see the note at the hold in
    /// smooth_step()). Measured on the seven shared cases (seed 0, mean min angle / min angle /
    /// Hausdorff %): bunny -> 300 50.74 -> 51.17 / = / 3.530 -> 3.488, max_planck 53.24 -> 53.28 /
    /// 32.02 -> 31.99 / 1.000 -> 0.999, elephant 52.26 -> 52.29 / = / 0.762 -> 0.765, fandisk 50.98 ->
    /// 51.00 / = / =, igea 53.92 -> 53.94 / 35.64 -> 35.49 / 0.310 -> 0.290, horse 53.28 -> 53.37 /
    /// 28.07 -> 31.25 / =, Dragon 53.50 -> 53.53 / 21.20 -> 20.08 (its tangles, whose worst triangles
    /// have no ridge vertex; seed 1: 20.05 -> 20.35, seed 2: 14.78 -> 14.69) / =; torus 1M -> 10k the
    /// same bytes. Improve instructions at Dragon -> 20000 (callgrind, 1 thread) 1.387G -> 1.413G
    /// (the axes, and the projections of the vertices no longer held).
    bool slide_ridges = true;
    /// Boundary vertices (two boundary edges) slide along the boundary, kept on the input's boundary,
    /// instead of being held (and the polish moves them the same way). Off: on bunny_zipper -> 300 it
    /// lifts the smallest angle from 6.7 to 11.3 degrees but the Hausdorff distance from 3.97% to 4.23%
    /// (even snapping the held vertices onto the input boundary without sliding gives 4.24%): the
    /// worst distance is at the holes. Measured again at 7519eef: Hausdorff 3.21% -> 2.74% but min
    /// angle 17.4 -> 16.4 (17.4 with the polish), mean min angle 50.85 -> 50.5: the worst triangles
    /// have all three vertices on a hole's coarse boundary, which turns by more than the feature angle
    /// at each vertex (held corners); holding corners only above 130 degrees: min 24.1 but Hausdorff
    /// 3.95% (over ACVD's 3.80%). Those figures predate boundary placement (boundary_placement.hpp), which
    /// now puts the boundary vertices on the input's boundary before improve; coarsen() turns sliding on
    /// since then (see coarsen.cpp for the measurement). The default stays off for direct callers.
    bool slide_boundaries = false;
    /// Rounds of the final smallest-angle polish: free vertices of triangles whose smallest angle is
    /// under polish_angle_deg move (in their tangent plane, then onto the input) to where their
    /// ring's smallest angle is largest.
    uint32_t polish_rounds = 8;
    double polish_angle_deg = 35.0;
    /// Rounds of the mean-angle polish after it (improve.cpp angle_polish()): every free vertex (not
    /// crease, ridge, boundary or held) with no triangle under 40 degrees in its ring or its
    /// neighbours' takes a gradient step (at most 0.05 mean edge), in its tangent plane, up its ring's
    /// sum of smallest-angle sines plus half its Q, then goes onto the input; no triangle under 40
    /// degrees gets worse, none goes under it. Measured, whole command, seed 0 (min angle / mean min /
    /// Q avg / Hausdorff %, 0 -> 2 rounds): elephant -> 2000 35.04 / 52.40 / .911 / .766 -> 35.04 /
    /// 53.02 / .913 / .773, Dragon -> 20000 29.89 / 53.59 / .926 / .771 -> 29.88 / 54.19 / .928 /
    /// .771, bunny_zipper -> 300 mean 51.46 -> 51.80, max_planck 53.41 -> 53.96 (H .862 -> .874),
    /// fandisk 35.30 -> 35.37 / 52.22 -> 52.71 (H .956 -> .958), igea 53.96 -> 54.54 (H .307 ->
    /// .321), horse 53.41 -> 53.98; no min angle lower by more than 0.01, Q avg +0.001 to +0.002.
    /// Seeds 1 / 2: elephant mean 52.41 -> 52.92 / 52.27 -> 52.87, Dragon 53.56 -> 54.16 / 53.62 ->
    /// 54.22 (seed 2 Hausdorff .767 -> .863, the untangled tubes' output-to-input half, which the
    /// polish does not move: untangle's offsets scale with the mean edge). 1 round: elephant 52.85.
    /// Tried: the sum of the angles themselves (asin): 0.05 degree less; without the Q term: Q avg
    /// -0.003; a compass search for the best point: the same figures at 5x the cost; steps up to 0.2
    /// edge: Hausdorff up to +0.06% (fandisk), no gain; moving vertices next to poor triangles: the
    /// later stages (untangle, crease relocations) then lose up to 3 degrees of min angle (fandisk).
    /// Cost: improve stage instructions (callgrind, 1 thread, improve_mesh + untangle + crease
    /// relocations): Dragon -> 20000 1.471G -> 1.682G (+14%), torus 1M -> 10000 383M -> 501M (+31%).
    uint32_t angle_polish_rounds = 2;
    /// After the smoothing, an edge whose pair bends by more than flip_max_normal_angle_deg may still
    /// flip when the pair's worse triangle is under this angle (degrees; 0: never), the new pair is
    /// flat and gains clearly, and the new edge's middle is no farther from the input than the old
    /// edge's (so a crease of the input is never cut). Measured on the seven shared cases: horse ->
    /// 5000 min angle 18.36 -> 26.80 degrees, the others unchanged (same figures at 30 degrees); on
    /// all 25 shared meshes at N = 500 and 2000 no Hausdorff distance higher, nefertiti -> 2000 min
    /// angle 21.5 -> 27.3, dragon_vrip_res4 -> 2000 0.0 -> 3.6, mean min angles 0 to +0.26 degree.
    double bend_flip_angle_deg = 25.0;
    /// Also flip edges to bring valences towards 6 (at a bounded cost in minimum angle).
    bool valence_flips = true;
    /// Valence flips count a vertex on a crease of the input or on a boundary per sector of its fan
    /// (the triangles between its two crease or boundary edges, or three at a corner) against the
    /// sector's angle over 60 degrees, instead of its valence against 6: a fandisk crease vertex of
    /// valence 6 split 2 + 4 had a side of two 90-degree triangles (half of fandisk -> 2000's crease
    /// vertices: their rings' mean min angle 43.5 against 47.6 for the 3 + 3 ones), a boundary
    /// vertex of a straight rim was pushed towards five 36-degree triangles. Measured on the seven
    /// shared cases (mean min angle / min angle / Hausdorff %): fandisk 50.58 -> 50.92 / 28.06 ->
    /// 27.27 / 0.895 -> 0.965, bunny 50.36 -> 50.60 / = / 3.68 -> 3.46, elephant 52.21 -> 52.26 /
    /// 34.44 -> 34.26 / 0.766 -> 0.762, max_planck 53.19 -> 53.24, igea 53.91 -> 53.92 / 32.9 ->
    /// 35.6, horse 53.27 -> 53.28 / 26.8 -> 28.1 / 0.73 -> 0.55, dragon 53.45 -> 53.46; camelhead ->
    /// 2000 51.46 -> 51.61 (min 13.5 -> 18.3), face_scan -> 2000 53.23 -> 53.29; the torus (closed,
    /// no crease) byte-identical. With any number of crease edges (the tip of a spike, where every
    /// edge bends): horse's ear tip went to valence 3, min angle 10.9; counting sector vertices twice:
    /// fandisk 51.18 but bunny 50.32. Cost: improve instructions at Dragon -> 20000 (callgrind, 1
    /// thread) 1.13G -> 1.36G (the sector walks, their angles, and no rejection limits near sector
    /// vertices); torus 1M -> 100k: the same path (no sector vertex).
    bool sector_valences = true;
    /// ...but not at a vertex whose fan has a triangle turned more than this (degrees) from the fan's
    /// area-weighted normal (180: no test): a fan folded onto itself, in the tangles the manifold
    /// repair leaves (untangle.hpp), has no sides; the sector targets flipped the Dragon's tangles
    /// into shapes untangle_mesh() could not lift (Dragon -> 20000 min angle, seeds 0 / 1 / 2:
    /// untangle alone 21.18 / 20.46 / 12.79, with sector valences 15.44 / 19.62 / 14.78, with this at
    /// 120: 21.20 / 20.05 / 14.78; at 60: 21.07 / 20.86 / 13.75 but bunny -> 300 mean min angle
    /// 50.74 -> 50.54, fandisk 50.98 -> 50.69, igea min 35.6 -> 32.8 (real creases and boundary
    /// strips turn that far); 90: 17.9 / 19.2 / 18.2; 105: 21.2 / 19.1 / 12.8; 150: 15.4 / 19.6 /
    /// 14.8). At 120 the six other shared cases are unchanged (bytes).
    double sector_fold_angle_deg = 120.0;
    /// An edge flips only if its two triangles' normals are within this angle, before and after the
    /// flip, so creases (fandisk) and thin parts are never flipped across.
    double flip_max_normal_angle_deg = 30.0;
    /// Judge again, at each flip sweep, only the edges whose last rejection can have changed (their
    /// quad's vertices moved far enough for the angles to leave the rejection's region, or a flip
    /// changed their quad or valences). The same flips as judging every edge (a conservative bound);
    /// off only to check that (tests, bench_improve replay cache=0). Edge judgements: torus 1M -> 100k
    /// 3.95M -> 2.07M, -> 10k 349k -> 137k, Dragon -> 20k 727k -> 320k.
    bool flip_rejection_cache = true;
    /// Coarse edges whose triangles' normals differ by more than this are crease lines (their vertices
    /// slide along them, or are held); also the threshold of the input's normal spread. 60 (was 45):
    /// at 45 the organic cases (max_planck, elephant) hold many false creases, min angle 14-23 degrees
    /// instead of 26-28, with the Hausdorff distance unchanged.
    double feature_angle_deg = 60.0;
    /// Vertices the caller holds (per vertex, non-zero: held; null or another size: none): never moved,
    /// and no edge at them flips, like the non-manifold ones. coarsen() frees only the neighbourhoods
    /// of its crease relocations (relocate.hpp) for the clean-up after them, so that the rest of the
    /// mesh (the Dragon's untangled tubes above all) keeps what the first clean-up made of it.
    const std::vector<uint8_t>* held = nullptr;
};

struct ImproveStats {
    uint64_t flips = 0;
    uint32_t smoothing_steps = 0;
    uint64_t reverted_moves = 0;  ///< smoothing moves undone because a triangle would fold
    uint64_t polished = 0;        ///< vertex moves of the smallest-angle polish
    uint64_t angle_polished = 0;  ///< vertex moves of the mean-angle polish
    uint64_t judged_edges = 0;    ///< edge flip judgements, over all flip rounds (flip_rejection_cache)
    /// Vertices held in place in the last smoothing step: boundary, locked, crease ends and junctions
    /// (every crease vertex when !slide_creases).
    uint32_t fixed_vertices = 0;
    /// Wall seconds per phase (for bench/: where the time goes).
    double seconds_creases = 0, seconds_flips = 0, seconds_smooth = 0, seconds_polish = 0;
};

/// Raises triangle quality; keeps the vertex count, manifoldness, orientation and topology. Edges that
/// are boundary or non-manifold never flip and vertices on them never move; crease vertices slide
/// along the crease (slide_creases) or are held, crease ends and junctions are held; a flip
/// never creates an existing edge nor a vertex of valence < 3. Smoothed vertices are put back on the
/// input surface with `input_index`. Deterministic at any thread count (0 = all cores).
/// `seeds`, when given (one per vertex, kInvalid: unknown), name the input triangle each vertex lies on
/// (place_vertices()' feet): the warm starts of the first projection, checked (a seed farther than a
/// tiny distance from its vertex is looked up again), so a stale one costs a query, not a wrong answer.
/// The output can differ from the seedless one where a vertex lies within that distance of two
/// triangles (torus 1M -> 100k: the same bytes; Dragon -> 20000: 93 vertices moved by at most 6e-8,
/// the spacing of floats there).
ImproveStats improve_mesh(Mesh& coarse, const ClosestPointIndex& input_index, const ImproveOptions& opt,
                          int threads, const std::vector<uint32_t>* seeds = nullptr);

}  // namespace meshcvd
