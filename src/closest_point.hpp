#pragma once
// Closest point on a triangle mesh: an exact point-triangle routine and an index over a whole mesh
// (Embree 3 BVH point queries). Used to put coarse vertices back on the input surface (placement,
// tangential smoothing) and shareable with the distance measurements.

#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// Closest point to p on triangle (a, b, c) by Voronoi regions of the triangle (Ericson, Real-Time
/// Collision Detection, 5.1.5), in double. Degenerate triangles (zero area, repeated vertices) are
/// handled as their longest edge / a point. Writes the point to out and returns the squared distance.
/// If bary is given, writes the barycentric weights of out (sum 1).
double closest_point_on_triangle(const double p[3], const double a[3], const double b[3], const double c[3],
                                 double out[3], double bary[3] = nullptr);

/// Embree BVH build quality (RTC_BUILD_QUALITY_*): a trade between build time and query time.
enum class IndexQuality { low, medium, high };

class ClosestPointIndex {
public:
    /// Builds the BVH over all triangles of `mesh` (indices must be valid; copies what it needs, so
    /// `mesh` may go away afterwards). Throws JobError if Embree cannot build.
    explicit ClosestPointIndex(const Mesh& mesh, IndexQuality quality = IndexQuality::medium);
    /// Tag for the constructor below.
    struct Borrow {};
    /// The same, but the index reads `mesh`'s arrays in place instead of copying them (the triangles
    /// always, the positions when their vector has room for one more float: Embree reads 16 bytes per
    /// vertex). `mesh` must then outlive the index, unchanged. For the pipeline, where the mesh stays
    /// anyway: no copy and no fresh pages (12 to 18 B per triangle).
    ClosestPointIndex(const Mesh& mesh, IndexQuality quality, Borrow);
    ~ClosestPointIndex();
    ClosestPointIndex(const ClosestPointIndex&) = delete;
    ClosestPointIndex& operator=(const ClosestPointIndex&) = delete;

    struct Hit {
        float point[3];
        uint32_t triangle;  ///< kInvalid when nothing was found (empty mesh, or nothing within radius)
        float distance2;
    };
    struct HitD {
        double point[3];
        uint32_t triangle;
        double distance2;
    };

    /// Nearest point on the surface. Thread-safe. Ties (a point equally close to two triangles, as
    /// at a shared edge) go to the lower triangle index, so the answer does not depend on the BVH.
    Hit closest(const float p[3]) const;
    HitD closest(const double p[3]) const;
    /// Nearest point within distance `radius` of p; triangle == kInvalid if there is none. Much faster
    /// than closest() when p is known to be near the surface.
    HitD closest_within(const double p[3], double radius) const;
    /// closest() for n points (3 floats each) in parallel; hits[i] for points[3i..3i+2]. threads: 0 =
    /// all cores. Each result is independent of the thread count.
    void closest_batch(const float* points, std::size_t n, Hit* hits, int threads = 0) const;

    /// Nearest point found by a walk over the indexed mesh from triangle `start` (a warm start: the
    /// triangle p was last projected onto): while the nearest point of the current triangle is on
    /// one of its edges or vertices, move to the nearest triangle around those vertices if it is
    /// strictly nearer. The answer is a local minimum of the distance along the surface (the global
    /// one when p moved little, and the one on p's own sheet in thin parts); the walk is deterministic
    /// (ties: lower triangle index). Falls back to closest_within(p, radius) when start is kInvalid,
    /// the walk is long, or its point is farther than radius. Thread-safe; the vertex -> triangle
    /// lists are built on the first call.
    HitD closest_walk(const double p[3], uint32_t start, double radius) const;
    /// Builds the vertex -> triangle lists closest_walk() needs now (else its first call does): call it
    /// before a parallel loop of walks, so that the other threads do not wait on the build.
    void prepare_walks() const;
    /// Hands over the vertex -> triangle lists closest_walk() needs, as build_vertex_triangles() gives
    /// them for the indexed mesh (the pipeline's adjacency has them: Adjacency::vt_offsets, vt_tris), so
    /// that they are not built again (at 1M triangles 14 MB of fresh pages and ~70M instructions). Does
    /// nothing if the lists are there already or do not fit the mesh (sizes checked).
    void adopt_walk_lists(std::vector<uint32_t>&& offsets, std::vector<uint32_t>&& tris);

    /// Nearest point within `radius` of p on the boundary of the indexed mesh (its edges with one
    /// triangle); triangle == kInvalid if there is none, else the boundary edge's triangle. Thread-safe;
    /// the boundary is gathered on the first call (a sort of the edges), so closed meshes never pay.
    HitD closest_on_boundary(const double p[3], double radius) const;

    /// Appends to `out` every triangle within distance `radius` of p, ascending. Thread-safe.
    void triangles_within(const double p[3], double radius, std::vector<uint32_t>& out) const;
    /// The corners of triangle t of the indexed mesh.
    void triangle(uint32_t t, double a[3], double b[3], double c[3]) const;

    std::size_t num_triangles() const;
    /// Bounding-box diagonal of the indexed mesh (0 if empty).
    double diagonal() const;

    struct Impl;

private:
    void build(const Mesh& mesh, IndexQuality quality, bool borrow);
    std::unique_ptr<Impl> impl_;
};

}  // namespace meshcvd
