#pragma once
// The whole job: clean -> refine (if coarse) -> cluster -> make dual-friendly -> dual -> place -> improve.
// Each stage is also reachable on its own (clean.hpp, cluster.hpp, dual.hpp, quality.hpp).

#include <cstdint>
#include <vector>

#include "meshcvd/clean.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/dual.hpp"
#include "meshcvd/mesh.hpp"
#include "meshcvd/progress.hpp"

namespace meshcvd {

struct Options {
    uint32_t num_vertices = 0;             ///< N: the output has exactly N vertices (JobError if impossible)
    ItemKind items = ItemKind::triangles;  ///< what is clustered (paper: triangles)
    uint64_t seed = 0;                     ///< seed of the random initial cells; same seed, same output
    int threads = 0;                       ///< 0 = all cores; the output never depends on it
    double gradation = 0.0;                ///< > 0: smaller triangles where curvature is high (rho = curv^G)
    Placement placement = Placement::qem;  ///< where each cluster's vertex goes (README table)
    bool manifold = true;                  ///< make the clustering dual-friendly (manifold output)
    bool preserve_topology = false;        ///< keep genus and component count (JobError if N too small)
    bool cut_small_handles = false;        ///< DualOptions::cut_small_handles (fewer slivers, more distance)
    bool clean = true;                     ///< run the clean-up stage (clean_options) first
    CleanOptions clean_options;
    /// Components too small to carry `min_component_vertices` output vertices (by their area share
    /// of N) are dropped and counted, unless keep_small_components.
    bool keep_small_components = false;
    uint32_t min_component_vertices = 4;
    /// Close boundary loops shorter than three output edge lengths (not with preserve_topology):
    /// such holes cannot stay holes at this N (each output loop needs three vertices).
    bool fill_small_holes = true;
    /// Refine the input first, up to this many items per requested vertex, when it has fewer than 98%
    /// of that (a shortfall of a few percent does not change the result measurably; refining costs a pass).
    double min_items_per_vertex = 10.0;
    uint64_t max_triangles = 200000000;  ///< memory limit for refinement (JobError beyond)
    uint32_t flip_passes = 10;           ///< edge-flip passes of the clean-up (0: none)
    uint32_t smoothing_steps = 10;       ///< tangential smoothing steps projected to the input (0: none)
    uint32_t max_passes = 1000;          ///< safety cap on minimization passes
    /// > 0: after the clean-up, move vertices of valence 3-4 at triangles under this angle (degrees)
    /// into the fans of vertices of valence >= 7 (an edge collapse and a vertex split: N and topology
    /// kept; the items follow, see src/relocate.hpp), then a shorter clean-up (4 flip sweeps, 4
    /// smoothing steps). 0 (off): measured no gain of its own on the shared cases (src/coarsen.cpp).
    double relocate_angle_deg = 0.0;
    /// Hand malloc's free heap pages back to the system after the dual (glibc's malloc_trim), so
    /// the closest-point index and the clean-up do not sit on top of the clustering's freed arrays
    /// (with glibc's default arenas: torus 1M -> 100 000, peak 250 -> 184 MB). The command turns it
    /// off: its heap is one arena advised for huge pages (tools/meshcvd.cpp), where the later stages
    /// reuse the freed pages instead, and trimming made them fault in fresh 4 KiB pages (torus 1M ->
    /// 10 000: 3 000 page faults against 740, 0.636 -> 0.596 s). The peak then holds the freed
    /// clustering under the index: +2 MB at 1M triangles, 444 -> 521 MB at 4M, 1.70 -> 2.04 GB at 16M
    /// (134 B per triangle). Releasing the pages but keeping the heap mapped (madvise) gave 1.81 GB
    /// there but the faults back (4 000 at 1M), the freed ranges refaulting on 4 KiB pages.
    bool trim_heap = true;
    ProgressFn progress;                 ///< optional; the library never prints
};

/// What was done, with timings: the "clear account" the CLI prints.
struct Stats {
    CleanReport clean;
    uint64_t input_vertices = 0, input_triangles = 0;
    uint64_t cleaned_vertices = 0, cleaned_triangles = 0;
    uint64_t refined_triangles = 0;     ///< triangles clustered (after refinement)
    uint32_t long_edge_splits = 0, subdivisions = 0;
    /// Triangles dropped to cut non-orientable bands open along a seam (they cannot be oriented).
    uint64_t non_orientable_triangles_cut = 0;
    uint64_t holes_filled = 0;  ///< boundary loops closed by fill_small_holes
    uint64_t small_components_dropped = 0, small_component_triangles_dropped = 0;
    ClusterStats cluster;
    DualStats dual;
    uint64_t flips = 0;
    uint64_t degenerate_fixes = 0;  ///< vertices moved off zero-area output triangles
    uint32_t boundary_vertices_placed = 0;  ///< coarse boundary vertices put onto the input's boundary
    /// Vertices removed and re-inserted elsewhere (N kept): low-valence ones at a high-valence fan
    /// (--relocate), and crease vertices with a two-triangle side, along sharp input edges (on by default)
    uint64_t relocations = 0;
    /// Vertex moves of the untangling after improve (vertices of folded rings, left where the manifold
    /// repair merged clusters back, moved in space near the input to lift their smallest angle).
    uint64_t untangle_moves = 0;
    uint32_t smoothing_steps = 0;
    /// seconds_relocate: the relocation and its shorter clean-up (0 when off; not in seconds_improve).
    double seconds_clean = 0, seconds_refine = 0, seconds_cluster = 0, seconds_dual = 0,
           seconds_placement = 0, seconds_relocate = 0, seconds_improve = 0,
           seconds_total = 0;
};

struct Result {
    Mesh mesh;                              ///< exactly options.num_vertices vertices
    ItemKind items = ItemKind::triangles;
    /// Output vertex (= cluster) of every item of the mesh given to coarsen() (its triangles or its
    /// vertices, as options.items), or kInvalid for an item the clean-up dropped. With
    /// relocate_angle_deg, a relocated vertex's items go to the vertex it was collapsed into, and the
    /// items of the vertex whose fan it split that are nearer to it (final positions) go to it.
    std::vector<uint32_t> cluster_of_item;
    Stats stats;
};

/// Coarsens `mesh` to options.num_vertices vertices. Throws InputError for an unusable mesh
/// (non-finite coordinates, bad indices, no triangles) and JobError for an impossible request.
Result coarsen(const Mesh& mesh, const Options& options);
/// The same result, for a mesh the caller no longer needs: its memory is released as soon as the
/// clean-up has copied what it needs, which lowers the peak by about 20 bytes per input triangle.
Result coarsen(Mesh&& mesh, const Options& options);

}  // namespace meshcvd
