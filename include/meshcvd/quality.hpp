#pragma once
// Measuring meshes: topology (the checker behind the manifold promise), triangle quality as in the
// paper's Table 1, and Metro-style sampled distances between two surfaces.

#include <array>
#include <cstdint>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd {

struct Topology {
    uint64_t vertices = 0, triangles = 0, edges = 0;
    uint64_t unreferenced_vertices = 0;
    uint64_t components = 0;  ///< connected through shared vertices
    uint64_t boundary_edges = 0, boundary_loops = 0;
    uint64_t nonmanifold_edges = 0;     ///< edges with more than two triangles
    uint64_t nonmanifold_vertices = 0;  ///< vertices whose triangles form more than one fan
    uint64_t degenerate_triangles = 0;  ///< zero area (including repeated indices)
    uint64_t duplicate_triangles = 0;   ///< same three vertices as an earlier triangle, any order
    uint64_t inconsistent_edges = 0;    ///< manifold edges whose two triangles traverse it the same way
    int64_t euler = 0;                  ///< V - E + F over referenced vertices
    int64_t genus = -1;                 ///< for a closed orientable manifold: sum over components; else -1
    /// closed: triangles and no boundary edge. manifold: no non-manifold edge or vertex and no triangle
    /// with a repeated index. oriented: manifold and no inconsistent edge. orientable: manifold and
    /// could be oriented consistently (flipping triangles), so genus is defined even for a flipped one.
    bool closed = false, manifold = false, oriented = false, orientable = false;
};

/// Counts everything in Topology. O(V + F) (plus a sort of F keys). Conventions (V counts referenced
/// vertices, fans, boundary loops at pinched vertices): see src/topology.cpp. Throws InputError for an
/// index out of range.
Topology check_topology(const Mesh& mesh);
/// The same, and also fills `valence_histogram` exactly as measure_quality does (its pass over the
/// vertex stars counts the neighbours anyway); measure_mesh uses it to build those stars only once.
Topology check_topology(const Mesh& mesh, std::vector<uint64_t>* valence_histogram);

struct Quality {
    // Angles in degrees; Q = 6/sqrt(3) * area / (half-perimeter * longest edge) (Frey & Borouchaki).
    double min_angle_deg = 0, max_angle_deg = 0;
    double avg_min_angle_deg = 0;       ///< mean over triangles of each triangle's smallest angle
    double pct_min_angle_below_30 = 0;  ///< percentage of triangles whose smallest angle is < 30
    double q_min = 0, q_avg = 0;
    /// [k] = number of vertices (all, unreferenced ones at 0) with k distinct neighbours; 21 bins, the
    /// last one (20) counting valence >= 20.
    std::vector<uint64_t> valence_histogram;
    double area = 0;
    std::array<double, 3> bbox_min{}, bbox_max{};
    double bbox_diagonal = 0;
};

/// Degenerate triangles count as angle 0 and Q 0; an empty mesh gives all zeros (never NaN).
Quality measure_quality(const Mesh& mesh);

struct QualityOptions {
    bool valence = true;  ///< false: leave valence_histogram empty (for callers that get it elsewhere)
};
Quality measure_quality(const Mesh& mesh, const QualityOptions& options);

struct DistanceOptions {
    uint64_t samples = 300000;  ///< points sampled on each surface (vertices, edge points, face points)
    uint64_t seed = 1;          ///< fixed so reruns agree
    int threads = 0;            ///< 0 = all cores; result independent of it
};

struct Distance {
    double a_to_b_max = 0, b_to_a_max = 0;  ///< one-sided maxima (absolute units)
    double hausdorff = 0;                   ///< max of the two
    double mean = 0, rms = 0;               ///< over the samples of both sides
    double diagonal = 0;                    ///< bounding-box diagonal of `a`
    double hausdorff_pct_diag = 0, mean_pct_diag = 0, rms_pct_diag = 0;
};

/// Symmetric sampled distance between surfaces `a` (the reference, usually the input) and `b`.
Distance measure_distance(const Mesh& a, const Mesh& b, const DistanceOptions& options = {});

}  // namespace meshcvd
