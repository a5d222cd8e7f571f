#pragma once
// Count-preserving vertex relocation on the coarse mesh (issue #4): a vertex at a bad place (an
// interior vertex of low valence, 3 or 4, squeezed between its neighbours) is removed by an edge
// collapse and the same vertex index is re-inserted elsewhere by splitting the fan of a high-valence
// vertex (a vertex split, the inverse of a collapse). Edge flips and smoothing (improve.cpp) cannot
// do either: a flip never removes a vertex, and the worst triangles of the dual (paper, 6.2) sit at
// valence-3 vertices next to vertices of valence 8 to 17. N, manifoldness, orientation and topology
// stay as they were (the link condition, no fold-over, and a whole-mesh check with roll-back).

#include <cstdint>
#include <vector>

#include "closest_point.hpp"
#include "improve.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

struct RelocateOptions {
    /// Rounds of relocations (each round picks disjoint neighbourhoods; later rounds see the result).
    uint32_t max_rounds = 8;
    /// The same for relocate_crease_vertices(): fandisk -> 2000 relocates 61 + 11 + 0, Dragon ->
    /// 20000 21 + 2 + 1 + 0 (each round's scan of every fan costs about 5 ms there).
    uint32_t max_crease_rounds = 2;
    /// Interior vertices of at most this valence may be removed.
    int max_remove_valence = 4;
    /// Interior vertices of at least this valence may be split.
    int min_split_valence = 7;
    /// Coarse edges whose triangles' normals differ by more than this, or input normals spreading more
    /// than this around a vertex, mark a crease: such vertices are never removed nor split (fandisk).
    double feature_angle_deg = 60.0;
    /// A new or changed triangle's normal may turn at most this far from the normal of the fan it
    /// replaces (no fold-over; a tip of the surface is not flattened away).
    double max_normal_change_deg = 45.0;
    /// A vertex is removed only if it is within this share of its mean edge length of the fan that
    /// replaces it (what the collapse takes off the surface: a needle's tip stays).
    double max_removed_distance = 0.2;
    /// The same for a crease vertex collapsed along its crease (relocate_crease_vertices()), where the
    /// collapse cuts the crease's chord: elephant_pmp -> 2000 at seed 1 (its thin parts' rims count as
    /// creases) with 0.2: Hausdorff 0.673% -> 0.884%; 0.15: 0.685%; 0.1: 0.679% but fandisk -> 2000
    /// min angle 33.84 -> 33.83 (seed 0), 35.06 -> 31.78 (seed 2).
    double max_removed_distance_crease = 0.15;
    /// A fan is split only if each of its triangles' normals is within acos(this) of the fan's mean
    /// normal: the hubs where the dual closed a small handle are not surface discs.
    double min_split_flatness = 0.5;
    /// > 0: only vertices of triangles whose smallest angle is under this (degrees) are removed.
    double target_angle_deg = 0.0;
    /// Hold a vertex also when one of its ring's vertices is held (see relocate.cpp ring_held()).
    bool hold_ring = true;
    /// Use the input's normals in the crease test (else only the coarse mesh's dihedral angles).
    bool input_creases = true;
    /// relocate_creases_and_clean() does nothing unless at least this share of the vertices are
    /// candidates (crease fans with a two-triangle side): where they are few, the relocations move no
    /// figure and the stage's fixed costs stay (Dragon -> 20000: 142 of 20 000, mean and smallest
    /// angle unchanged, +240M instructions; fandisk -> 2000: 125 of 2000, elephant -> 2000: 68).
    double min_crease_share = 0.01;
    /// relocate_crease_vertices(): vertices never removed (per vertex, non-zero; null: none).
    const std::vector<uint8_t>* keep = nullptr;
};

/// One relocation: `vertex` was collapsed into `collapsed_into`, then re-inserted by splitting the fan
/// of `split_from` (which keeps its index).
struct Relocation {
    uint32_t vertex, collapsed_into, split_from;
};

struct RelocateStats {
    uint64_t relocations = 0;
    uint64_t refused = 0;      ///< candidate pairs refused by the topological or geometric tests
    uint32_t rounds = 0;
    bool rolled_back = false;  ///< the whole-mesh check after the stage failed: the input was restored
};

/// Relocates vertices of `coarse` (closed or open, manifold and oriented; otherwise nothing is done)
/// while the sum over vertices of (valence - 6)^2 (boundary vertices: - 4) strictly decreases. Boundary
/// vertices and edges are never changed; crease vertices are held. Moved and new positions are
/// projected onto the input with `input_index` (null: not projected). Deterministic (serial).
/// Appends the relocations done, in order, to `log` if given.
RelocateStats relocate_vertices(Mesh& coarse, const ClosestPointIndex* input_index, const RelocateOptions& opt,
                                std::vector<Relocation>* log = nullptr);

/// Crease relocations: a crease vertex (two coarse crease edges, held() by the crease tests) whose
/// fan has a side of two triangles is collapsed along the crease into a crease neighbour and re-inserted
/// by splitting the nearest interior non-crease fan of valence >= opt.min_split_valence. N and topology
/// kept (checked, rolled back otherwise). Serial, deterministic. Appends to `log` as relocate_vertices().
RelocateStats relocate_crease_vertices(Mesh& coarse, const ClosestPointIndex* input_index,
                                       const RelocateOptions& opt, std::vector<Relocation>* log = nullptr);

/// relocate_crease_vertices() and a clean-up (improve_mesh() with `clean`) of the relocations'
/// neighbourhoods only (the vertices within two rings of each relocation's three vertices; the rest is
/// held), so that what the first clean-up made of the rest stays. No triangle may end with a smaller
/// angle than the mesh's smallest before: the relocations whose neighbourhoods hold such a triangle are
/// left out and the rest done again from the start (at most three times; then nothing is changed); so
/// are those whose removed vertex's place on the input ends farther than max_removed_distance_crease
/// mean edges from the triangles around its collapse target.
/// Returns the relocations kept (appended to `log`).
RelocateStats relocate_creases_and_clean(Mesh& coarse, const ClosestPointIndex& input_index,
                                         const ImproveOptions& clean, int threads,
                                         std::vector<Relocation>* log);

/// Keeps cluster_of_item meaningful after relocations (`log` in order): for each relocation, the items
/// of `vertex` go to `collapsed_into` (its collapse target took its triangles), then the items of
/// `split_from` whose position (triangle centroid or vertex of `items_mesh`) is nearer to `vertex`'s
/// position in `coarse` than to `split_from`'s go to `vertex` (the fan half it took). Positions are
/// those of `coarse` as given (the final ones). Items with kInvalid are left alone.
void reassign_relocated_items(const Mesh& items_mesh, ItemKind items, const Mesh& coarse,
                              const std::vector<Relocation>& log, std::vector<uint32_t>& cluster_of_item);

}  // namespace meshcvd
