#include "closest_point.hpp"

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <mutex>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "adjacency.hpp"
#include "cluster_memory.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {

namespace {

inline double dot3(const double* u, const double* v) {
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
}

// Closest point on segment [a, b]; returns t in [0, 1].
double closest_on_segment(const double p[3], const double a[3], const double b[3], double out[3]) {
    double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    double l2 = dot3(ab, ab);
    double t = l2 > 0 ? std::clamp(dot3(ap, ab) / l2, 0.0, 1.0) : 0.0;
    for (int k = 0; k < 3; ++k) out[k] = a[k] + t * ab[k];
    return t;
}

inline double dist2(const double* u, const double* v) {
    double d0 = u[0] - v[0], d1 = u[1] - v[1], d2 = u[2] - v[2];
    return d0 * d0 + d1 * d1 + d2 * d2;
}

}  // namespace

double closest_point_on_triangle(const double p[3], const double a[3], const double b[3], const double c[3],
                                 double out[3], double bary[3]) {
    double ab[3], ac[3], ap[3], bp[3], cp[3];
    for (int k = 0; k < 3; ++k) {
        ab[k] = b[k] - a[k];
        ac[k] = c[k] - a[k];
        ap[k] = p[k] - a[k];
        bp[k] = p[k] - b[k];
        cp[k] = p[k] - c[k];
    }
    double n[3] = {ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2],
                   ab[0] * ac[1] - ab[1] * ac[0]};
    double u = 1, v = 0, w = 0;  // barycentric weights of a, b, c
    if (dot3(n, n) == 0) {
        // Degenerate: the triangle is its edges (or a point); the region tests below would divide by 0.
        double q[3][3], t[3];
        t[0] = closest_on_segment(p, a, b, q[0]);
        t[1] = closest_on_segment(p, b, c, q[1]);
        t[2] = closest_on_segment(p, c, a, q[2]);
        int best = 0;
        double d[3] = {dist2(p, q[0]), dist2(p, q[1]), dist2(p, q[2])};
        for (int i = 1; i < 3; ++i)
            if (d[i] < d[best]) best = i;
        if (best == 0) u = 1 - t[0], v = t[0], w = 0;
        if (best == 1) u = 0, v = 1 - t[1], w = t[1];
        if (best == 2) u = t[2], v = 0, w = 1 - t[2];
    } else {
        // Ericson 5.1.5: find the Voronoi region of the triangle (3 vertices, 3 edges, face) holding p.
        double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
        double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
        double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
        double vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
        if (d1 <= 0 && d2 <= 0) {
            u = 1, v = 0, w = 0;
        } else if (d3 >= 0 && d4 <= d3) {
            u = 0, v = 1, w = 0;
        } else if (vc <= 0 && d1 >= 0 && d3 <= 0) {
            v = d1 / (d1 - d3);
            u = 1 - v, w = 0;
        } else if (d6 >= 0 && d5 <= d6) {
            u = 0, v = 0, w = 1;
        } else if (vb <= 0 && d2 >= 0 && d6 <= 0) {
            w = d2 / (d2 - d6);
            u = 1 - w, v = 0;
        } else if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            u = 0, v = 1 - w;
        } else {
            double s = va + vb + vc;  // = |n|^2 > 0 here
            v = vb / s;
            w = vc / s;
            u = 1 - v - w;
        }
    }
    for (int k = 0; k < 3; ++k) out[k] = u * a[k] + v * b[k] + w * c[k];
    if (bary) bary[0] = u, bary[1] = v, bary[2] = w;
    return dist2(p, out);
}

struct ClosestPointIndex::Impl {
    RTCDevice device = nullptr;
    RTCScene scene = nullptr;
    const float* verts = nullptr;  // Embree's own (padded) copy or the borrowed mesh's, read by the callbacks
    const uint32_t* tris = nullptr;
    std::size_t nf = 0;
    double diag = 0;
    double abs_slack = 0;     // absolute widening of the search radius, so exact ties are never culled
    double start_radius = 0;  // first radius tried by closest(): twice the mean edge length
    std::size_t nv = 0;
    // BVH primitive g holds the triangles at positions [prim_start[g], prim_start[g + 1]) of the order
    // (up to 4, see build); empty when each primitive is one triangle (Embree's triangle geometry).
    std::vector<uint32_t> prim_start;
    std::vector<float> group_box;  // 6 floats per primitive (lower, upper), only during the build
    // Triangle ids in the order of the primitives (empty: the index order), see build.
    std::vector<uint32_t> order;
    uint32_t triangle_at(std::size_t i) const { return order.empty() ? uint32_t(i) : order[i]; }
    // Positions [first, last) in `order` of the triangles of BVH primitive `prim`.
    std::pair<std::size_t, std::size_t> primitive_range(unsigned prim) const {
        if (prim_start.empty()) return {prim, std::size_t(prim) + 1};  // primitive = triangle
        return {prim_start[prim], prim_start[prim + 1]};
    }
    std::vector<float> own_verts;  // copies for a grouped index that does not borrow
    std::vector<uint32_t> own_tris;

    // Boundary edges, gathered on first use, sorted by the x of their midpoint (ties by vertices): the
    // order breaks exact ties. A query asks a BVH of the edges' boxes (Embree user geometry, one
    // primitive per edge): the former scan of the slab |x - p.x| <= radius + the longest half edge read
    // a few percent of all boundary edges per query, which on a 1M-triangle torus with 208 holes -> 10k
    // was a fifth of the run's CPU samples (improve 1.4 s against 0.05 s for the closed torus).
    std::once_flag boundary_once;
    struct BoundaryEdge {
        double mid_x;
        uint32_t a, b, tri;
    };
    std::vector<BoundaryEdge> boundary;
    RTCScene boundary_scene = nullptr;

    void gather_boundary() {
        // A half-edge lies on a boundary edge if its undirected edge occurs once in the mesh: counted in
        // the triangle list of the edge's end with the shorter one (the vertex -> triangle lists the
        // walks use, usually adopted from the adjacency). Before, all 3 x nf edge keys were sorted (43 MB
        // of pairs at 1M triangles; ~4 % of the samples of a run on the 1M torus with 200 holes). Fixed
        // chunks; the order they are joined in does not matter, the edges are sorted below.
        std::call_once(vt_once, [&] { gather_vertex_triangles(); });
        constexpr std::size_t kChunk = 16384;
        const std::size_t chunks = (nf + kChunk - 1) / kChunk;
        std::vector<std::vector<BoundaryEdge>> found(chunks);
        tbb::parallel_for(std::size_t(0), chunks, [&](std::size_t c) {
            for (std::size_t t = c * kChunk, te = std::min(nf, t + kChunk); t < te; ++t)
                for (int i = 0; i < 3; ++i) {
                    // Two distinct corners of a triangle always share an edge: {a, b} occurs again
                    // exactly where another triangle holds both (or where t repeats a or b).
                    const uint32_t a = tris[3 * t + i], b = tris[3 * t + (i + 1) % 3],
                                   o = tris[3 * t + (i + 2) % 3];
                    if (a == b || o == a || o == b) continue;
                    const bool a_shorter = vt_off[a + 1] - vt_off[a] <= vt_off[b + 1] - vt_off[b];
                    const uint32_t v = a_shorter ? a : b, w = a_shorter ? b : a;
                    bool again = false;
                    for (uint32_t k = vt_off[v]; k < vt_off[v + 1] && !again; ++k) {
                        const uint32_t* s = tris + 3 * std::size_t(vt[k]);
                        again = vt[k] != t && (s[0] == w || s[1] == w || s[2] == w);
                    }
                    if (again) continue;
                    const uint32_t lo = std::min(a, b), hi = std::max(a, b);
                    const float *pa = verts + 3 * std::size_t(lo), *pb = verts + 3 * std::size_t(hi);
                    found[c].push_back({0.5 * (double(pa[0]) + pb[0]), lo, hi, uint32_t(t)});
                }
        });
        for (const auto& f : found) boundary.insert(boundary.end(), f.begin(), f.end());
        std::sort(boundary.begin(), boundary.end(), [](const BoundaryEdge& x, const BoundaryEdge& y) {
            return x.mid_x < y.mid_x || (x.mid_x == y.mid_x && (x.a < y.a || (x.a == y.a && x.b < y.b)));
        });
        if (boundary.empty()) return;
        boundary_scene = rtcNewScene(device);
        rtcSetSceneBuildQuality(boundary_scene, RTC_BUILD_QUALITY_MEDIUM);
        RTCGeometry geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_USER);
        rtcSetGeometryUserPrimitiveCount(geom, static_cast<unsigned>(boundary.size()));
        rtcSetGeometryUserData(geom, this);
        rtcSetGeometryBoundsFunction(geom, &Impl::boundary_bounds, this);
        rtcCommitGeometry(geom);
        rtcAttachGeometry(boundary_scene, geom);
        rtcReleaseGeometry(geom);
        rtcCommitScene(boundary_scene);
    }

    // The box of boundary edge primID: its end points are floats, so the box holds it exactly.
    static void boundary_bounds(const RTCBoundsFunctionArguments* args) {
        const auto* impl = static_cast<const Impl*>(args->geometryUserPtr);
        const BoundaryEdge& e = impl->boundary[args->primID];
        const float *pa = impl->verts + 3 * std::size_t(e.a), *pb = impl->verts + 3 * std::size_t(e.b);
        RTCBounds* o = args->bounds_o;
        o->lower_x = std::min(pa[0], pb[0]), o->lower_y = std::min(pa[1], pb[1]),
        o->lower_z = std::min(pa[2], pb[2]);
        o->upper_x = std::max(pa[0], pb[0]), o->upper_y = std::max(pa[1], pb[1]),
        o->upper_z = std::max(pa[2], pb[2]);
    }

    // Vertex -> triangle lists (CSR), gathered on the first walk.
    std::once_flag vt_once;
    std::vector<uint32_t> vt_off, vt;

    // The adjacency's counting sort in two fixed halves (lists ascending, the same at any thread count;
    // a triangle is listed once per distinct corner, which the walk does not tell from once per corner).
    // The former pass per vertex range read every corner once per range: twice the work at 2 threads,
    // and serial where the other threads wait on the once_flag.
    void gather_vertex_triangles() {
        build_vertex_triangles(static_cast<uint32_t>(nv), tris, static_cast<uint32_t>(nf), vt_off, vt);
    }

    double to_triangle(const double p[3], uint32_t t, double out[3], double bary[3]) const {
        const uint32_t* T = tris + 3 * std::size_t(t);
        double v[3][3];
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k) v[i][k] = verts[3 * std::size_t(T[i]) + k];
        return closest_point_on_triangle(p, v[0], v[1], v[2], out, bary);
    }

    ~Impl() {
        if (boundary_scene) rtcReleaseScene(boundary_scene);
        if (scene) rtcReleaseScene(scene);
        if (device) rtcReleaseDevice(device);
    }
};

namespace {

// Embree's query sphere for a search within `radius` of p: widened a little (relative and absolute
// slack), since Embree culls boxes in float and a primitive at exactly the radius must still be seen.
RTCPointQuery point_query(const double p[3], double radius, double abs_slack) {
    RTCPointQuery query;
    query.x = static_cast<float>(p[0]);
    query.y = static_cast<float>(p[1]);
    query.z = static_cast<float>(p[2]);
    query.time = 0.f;
    query.radius = std::isfinite(radius) ? static_cast<float>(radius * (1 + 1e-5) + abs_slack)
                                         : std::numeric_limits<float>::infinity();
    return query;
}

struct QueryState {
    const ClosestPointIndex::Impl* impl;
    double p[3];
    double best_d2;
    double best[3];
    uint32_t best_tri;
};

// One triangle of a query: true if it is the new best (then q holds it).
inline bool query_triangle(QueryState* q, uint32_t t) {
    const auto* impl = q->impl;
    const uint32_t* T = impl->tris + 3 * std::size_t(t);
    const float* a = impl->verts + 3 * std::size_t(T[0]);
    const float* b = impl->verts + 3 * std::size_t(T[1]);
    const float* c = impl->verts + 3 * std::size_t(T[2]);
    // The triangle's box first: Embree hands over every triangle of a leaf that meets the query
    // sphere, and most are farther than the best so far (the exact test was most of the query time).
    double box = 0;
    for (int k = 0; k < 3; ++k) {
        double lo = std::min({a[k], b[k], c[k]}), hi = std::max({a[k], b[k], c[k]});
        double d = std::max({0.0, lo - q->p[k], q->p[k] - hi});
        box += d * d;
    }
    if (box > q->best_d2) return false;
    double v[3][3];
    for (int k = 0; k < 3; ++k) v[0][k] = a[k], v[1][k] = b[k], v[2][k] = c[k];
    double out[3];
    double d2 = closest_point_on_triangle(q->p, v[0], v[1], v[2], out);
    if (d2 < q->best_d2 || (d2 == q->best_d2 && t < q->best_tri)) {
        q->best_d2 = d2;
        q->best_tri = t;
        q->best[0] = out[0], q->best[1] = out[1], q->best[2] = out[2];
        return true;
    }
    return false;
}

// Every triangle of the primitive: the best, whatever the order, is the nearest with the lowest index
// (a triangle at the best distance is never culled, see below), so grouping changes no answer.
bool query_callback(RTCPointQueryFunctionArguments* args) {
    auto* q = static_cast<QueryState*>(args->userPtr);
    const auto* impl = q->impl;
    const auto [first, last] = impl->primitive_range(args->primID);
    bool better = false;
    for (std::size_t i = first; i < last; ++i) better |= query_triangle(q, impl->triangle_at(i));
    if (better) {
        // Embree culls boxes farther than the radius in float; widen it a little so that a triangle at
        // exactly the same distance (shared edge or vertex) is still visited and the tie rule applies.
        float r = static_cast<float>(std::sqrt(q->best_d2) * (1 + 1e-5) + impl->abs_slack);
        if (r < args->query->radius) {
            args->query->radius = r;
            return true;
        }
    }
    return false;
}

// Read by Embree during the build (several times per primitive: from the array, not recomputed).
void group_bounds(const RTCBoundsFunctionArguments* args) {
    const auto* impl = static_cast<const ClosestPointIndex::Impl*>(args->geometryUserPtr);
    const float* b = impl->group_box.data() + 6 * std::size_t(args->primID);
    RTCBounds* o = args->bounds_o;
    o->lower_x = b[0], o->lower_y = b[1], o->lower_z = b[2];
    o->upper_x = b[3], o->upper_y = b[4], o->upper_z = b[5];
}

// Triangle ids sorted by the Morton code (8 bits per axis, cubic cells over the box lo..hi: a cell is
// about an edge of the dragon's 871k triangles) of their centroids, ties by id: a stable LSD radix sort
// of (code << 32 | id), two passes of 12 bits, each over fixed parts (counted, then scattered in part
// order), so the order is the same at any thread count.
std::vector<uint32_t> morton_order(const float* P, const uint32_t* T, std::size_t nf, const double lo[3],
                                   const double hi[3]) {
    constexpr int kBits = 8;
    uint32_t spread[1 << kBits];  // the bits of x to every third bit
    for (uint32_t x = 0; x < (1u << kBits); ++x) {
        uint32_t y = 0;
        for (int i = 0; i < kBits; ++i) y |= ((x >> i) & 1u) << (3 * i);
        spread[x] = y;
    }
    const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
    // Centroid sums (3 times the centroid) to cells.
    const float scale = ext > 0 ? static_cast<float>((1 << kBits) / (3.0 * ext)) : 0.f;
    const float l3[3] = {static_cast<float>(3 * lo[0]), static_cast<float>(3 * lo[1]),
                         static_cast<float>(3 * lo[2])};
    std::vector<uint64_t> a, b;
    huge_assign(a, nf, uint64_t(0));
    huge_assign(b, nf, uint64_t(0));
    using Range = tbb::blocked_range<std::size_t>;
    tbb::parallel_for(Range(0, nf, 8192), [&](const Range& r) {
        for (std::size_t t = r.begin(); t < r.end(); ++t) {
            const float* p0 = P + 3 * std::size_t(T[3 * t]);
            const float* p1 = P + 3 * std::size_t(T[3 * t + 1]);
            const float* p2 = P + 3 * std::size_t(T[3 * t + 2]);
            uint32_t code = 0;
            for (int k = 0; k < 3; ++k) {
                // Clamped as a float (NaN goes to 0): the conversion is then defined.
                const float x =
                    std::min(float((1 << kBits) - 1), std::max(0.f, (p0[k] + p1[k] + p2[k] - l3[k]) * scale));
                code |= spread[static_cast<int>(x)] << k;
            }
            a[t] = uint64_t(code) << 32 | t;
        }
    });
    constexpr std::size_t kParts = 4, kDigits = 1 << 12;
    const std::size_t span = (nf + kParts - 1) / kParts;
    std::vector<uint32_t> cursor(kParts * kDigits);
    for (int pass = 0; pass < 2; ++pass) {
        const int shift = 32 + 12 * pass;
        std::fill(cursor.begin(), cursor.end(), 0u);
        tbb::parallel_for(std::size_t(0), kParts, [&](std::size_t p) {
            uint32_t* h = cursor.data() + p * kDigits;
            const uint64_t* x = a.data();
            const std::size_t e = std::min(nf, (p + 1) * span);
            for (std::size_t i = p * span; i < e; ++i) ++h[(x[i] >> shift) & (kDigits - 1)];
        });
        uint32_t run = 0;
        for (std::size_t d = 0; d < kDigits; ++d)
            for (std::size_t p = 0; p < kParts; ++p) {
                const uint32_t c = cursor[p * kDigits + d];
                cursor[p * kDigits + d] = run;
                run += c;
            }
        tbb::parallel_for(std::size_t(0), kParts, [&](std::size_t p) {
            uint32_t* h = cursor.data() + p * kDigits;
            const uint64_t* x = a.data();
            uint64_t* y = b.data();
            const std::size_t e = std::min(nf, (p + 1) * span);
            for (std::size_t i = p * span; i < e; ++i) y[h[(x[i] >> shift) & (kDigits - 1)]++] = x[i];
        });
        a.swap(b);
    }
    std::vector<uint64_t>().swap(b);
    std::vector<uint32_t> order;
    huge_assign(order, nf, 0u);
    tbb::parallel_for(Range(0, nf, 8192), [&](const Range& r) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) order[i] = static_cast<uint32_t>(a[i]);
    });
    return order;
}

}  // namespace

ClosestPointIndex::ClosestPointIndex(const Mesh& mesh, IndexQuality quality)
    : impl_(std::make_unique<Impl>()) {
    build(mesh, quality, false);
}

ClosestPointIndex::ClosestPointIndex(const Mesh& mesh, IndexQuality quality, Borrow)
    : impl_(std::make_unique<Impl>()) {
    build(mesh, quality, true);
}

void ClosestPointIndex::build(const Mesh& mesh, IndexQuality quality, bool borrow) {
    Impl& m = *impl_;
    const std::size_t nv = mesh.num_vertices(), nf = mesh.num_triangles();
    m.nf = nf;
    m.nv = nv;
    double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    for (std::size_t i = 0; i < nv; ++i)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], double(mesh.positions[3 * i + k]));
            hi[k] = std::max(hi[k], double(mesh.positions[3 * i + k]));
        }
    if (nv > 0)
        m.diag = std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                           (hi[2] - lo[2]) * (hi[2] - lo[2]));
    m.abs_slack = 1e-7 * m.diag;
    if (nf == 0) return;
    double mean_edge = 0;
    {
        // Mean edge length from a sample of triangles (a fixed stride: deterministic, O(1000)).
        const std::size_t stride = std::max<std::size_t>(1, nf / 1024);
        double sum = 0;
        std::size_t n = 0;
        for (std::size_t t = 0; t < nf; t += stride)
            for (int i = 0; i < 3; ++i) {
                const float* a = mesh.positions.data() + 3 * std::size_t(mesh.triangles[3 * t + i]);
                const float* b = mesh.positions.data() + 3 * std::size_t(mesh.triangles[3 * t + (i + 1) % 3]);
                double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
                sum += std::sqrt(d0 * d0 + d1 * d1 + d2 * d2);
                ++n;
            }
        m.start_radius = std::max(2 * sum / double(n), 1e-6 * m.diag);
        mean_edge = sum / double(n);
    }

    // Huge pages: fresh 4 KiB pages are slow to fault in on the target VM (see cluster_memory.hpp).
    m.device = rtcNewDevice("hugepages=1");
    if (!m.device) throw JobError("", "cannot create the Embree device for closest-point queries");
    m.scene = rtcNewScene(m.device);
    // Embree rather than a hand-written BVH, measured (bench_improve, make_torus(1M), 1M queries within
    // 0.5% of the diagonal of the surface, 2 threads on a loaded 2-core machine, CPU time per query):
    // Embree medium 5.6 us, high 5.4 us, low 5.7 us; a median-split binary BVH with nearest-child-first
    // traversal 8.2 us (and 62 vs 51 us for far points). Medium is the default: its build took 0.36 s
    // of CPU against 1.2 s for high, for the same queries within noise.
    const RTCBuildQuality bq = quality == IndexQuality::low    ? RTC_BUILD_QUALITY_LOW
                               : quality == IndexQuality::high ? RTC_BUILD_QUALITY_HIGH
                                                               : RTC_BUILD_QUALITY_MEDIUM;
    rtcSetSceneBuildQuality(m.scene, bq);
    // Compact leaves hold indices, not vertex copies: the callbacks read the vertices themselves, and
    // the BVH takes about half the memory (it is built on top of the pipeline's arrays, at the peak).
    rtcSetSceneFlags(m.scene, RTC_SCENE_FLAG_COMPACT);
    // Primitives of up to kGroup triangles near each other (user geometry, boxes computed here): the
    // BVH has a quarter of the primitives. Measured (callgrind, whole command at --threads 1, low
    // quality): Embree's instructions 572M -> 232M on the 1M-triangle torus (file order), 566M -> 283M
    // on the dragon (Morton order, which costs ~90M itself), queries a little dearer (+20M / +70M:
    // improve mostly walks the surface from its last triangle). The answers are the same (see
    // query_callback). Groups are consecutive triangles where the file's order is spatially coherent
    // (generated meshes), else consecutive along a Morton curve of the centroids (scans: the zippered
    // dragon's file order gives groups of 70 edges). Small meshes keep Embree's triangles.
    constexpr uint32_t kGroup = 4;
    const std::size_t ng = (nf + kGroup - 1) / kGroup;
    const float* P = mesh.positions.data();
    const uint32_t* T = mesh.triangles.data();
    // The box of the triangles at positions [first, last) of the order.
    auto range_box = [&](std::size_t first, std::size_t last, float* b) {
        float lo[3] = {HUGE_VALF, HUGE_VALF, HUGE_VALF}, hi[3] = {-HUGE_VALF, -HUGE_VALF, -HUGE_VALF};
        const uint32_t* order = m.order.empty() ? nullptr : m.order.data();
        for (std::size_t i = first; i < last; ++i) {
            const uint32_t* tv = T + 3 * std::size_t(order ? order[i] : i);
            const float* c0 = P + 3 * std::size_t(tv[0]);
            const float* c1 = P + 3 * std::size_t(tv[1]);
            const float* c2 = P + 3 * std::size_t(tv[2]);
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], std::min(c0[k], std::min(c1[k], c2[k])));
                hi[k] = std::max(hi[k], std::max(c0[k], std::max(c1[k], c2[k])));
            }
        }
        double d2 = 0;
        for (int k = 0; k < 3; ++k) {
            b[k] = lo[k], b[3 + k] = hi[k];
            d2 += double(hi[k] - lo[k]) * (hi[k] - lo[k]);
        }
        return d2;
    };
    bool grouped = false;
    std::size_t np = 0;  // primitives
    if (nf >= 64 * kGroup) {
        // Coherent: the groups' boxes span a few edges (4 triangles of a strip or a fan: about 2.3;
        // the dragon's file order gives 70). A fixed sample of groups: the test decides the speed only.
        const std::size_t stride = std::max<std::size_t>(1, ng / 4096);
        double sum = 0;
        std::size_t n = 0;
        for (std::size_t g = 0; g < ng; g += stride, ++n) {
            float b[6];
            sum += std::sqrt(range_box(g * kGroup, std::min(nf, (g + 1) * kGroup), b));
        }
        if (sum > 4 * mean_edge * double(n)) m.order = morton_order(P, T, nf, lo, hi);
        grouped = true;
        // Groups of up to kGroup consecutive triangles of the order, formed per fixed chunk (the same at
        // any thread count); a group whose box is far larger than an edge (a jump of the Morton curve,
        // a seam of the file's order) would be visited by every query near it: its first triangle goes
        // alone instead (on the dragon, the 1% of groups past 15 edges cost as much as the rest).
        const double limit2 = 36 * mean_edge * mean_edge;
        constexpr std::size_t kFormChunk = 4096;
        const std::size_t nchunks = (nf + kFormChunk - 1) / kFormChunk;
        std::vector<std::vector<uint32_t>> starts(nchunks);
        std::vector<std::vector<float>> boxes(nchunks);
        tbb::parallel_for(std::size_t(0), nchunks, [&](std::size_t c) {
            const std::size_t end = std::min(nf, (c + 1) * kFormChunk);
            starts[c].reserve(kFormChunk / kGroup + 16);
            boxes[c].reserve(6 * (kFormChunk / kGroup + 16));
            for (std::size_t i = c * kFormChunk; i < end;) {
                std::size_t n = std::min<std::size_t>(kGroup, end - i);
                float b[6];
                if (range_box(i, i + n, b) > limit2 && n > 1) {
                    n = 1;
                    range_box(i, i + 1, b);
                }
                starts[c].push_back(static_cast<uint32_t>(i));
                boxes[c].insert(boxes[c].end(), b, b + 6);
                i += n;
            }
        });
        for (const auto& v : starts) np += v.size();
        m.prim_start.reserve(np + 1);
        m.group_box.reserve(6 * np);
        for (std::size_t c = 0; c < nchunks; ++c) {
            m.prim_start.insert(m.prim_start.end(), starts[c].begin(), starts[c].end());
            m.group_box.insert(m.group_box.end(), boxes[c].begin(), boxes[c].end());
        }
        m.prim_start.push_back(static_cast<uint32_t>(nf));
    }
    RTCGeometry geom = nullptr;
    if (grouped) {
        if (borrow) {
            m.verts = mesh.positions.data();
            m.tris = mesh.triangles.data();
        } else {
            m.own_verts = mesh.positions;
            m.own_tris = mesh.triangles;
            m.verts = m.own_verts.data();
            m.tris = m.own_tris.data();
        }
        geom = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_USER);
        rtcSetGeometryUserPrimitiveCount(geom, static_cast<unsigned>(np));
        rtcSetGeometryUserData(geom, &m);
        rtcSetGeometryBoundsFunction(geom, group_bounds, &m);
    } else {
        geom = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_TRIANGLE);
        // Borrowed arrays are handed to Embree as shared buffers (read in place); the vertex buffer only
        // when one more float is readable past the last vertex (Embree loads 16 bytes per vertex).
        const bool share_verts = borrow && mesh.positions.capacity() >= 3 * nv + 1;
        // `count` triples from `src`, shared (read in place) or copied into a buffer Embree owns.
        auto set_buffer = [&](RTCBufferType type, RTCFormat format, auto* src, size_t count, bool share) {
            using T = std::remove_const_t<std::remove_pointer_t<decltype(src)>>;
            if (share) {
                rtcSetSharedGeometryBuffer(geom, type, 0, format, src, 0, 3 * sizeof(T), count);
                return static_cast<const T*>(src);
            }
            auto* dst = static_cast<T*>(rtcSetNewGeometryBuffer(geom, type, 0, format, 3 * sizeof(T), count));
            if (dst) std::copy(src, src + 3 * count, dst);
            return static_cast<const T*>(dst);
        };
        const float* vb =
            set_buffer(RTC_BUFFER_TYPE_VERTEX, RTC_FORMAT_FLOAT3, mesh.positions.data(), nv, share_verts);
        const uint32_t* ib =
            set_buffer(RTC_BUFFER_TYPE_INDEX, RTC_FORMAT_UINT3, mesh.triangles.data(), nf, borrow);
        if (!vb || !ib) {
            rtcReleaseGeometry(geom);
            throw JobError(
                "", "out of memory building the closest-point index (" + std::to_string(nf) + " triangles)");
        }
        assert(
            std::all_of(mesh.triangles.begin(), mesh.triangles.end(), [nv](uint32_t x) { return x < nv; }));
        m.verts = vb;
        m.tris = ib;
    }
    rtcSetGeometryBuildQuality(geom, bq);
    rtcCommitGeometry(geom);
    rtcAttachGeometry(m.scene, geom);
    rtcReleaseGeometry(geom);
    rtcCommitScene(m.scene);
    std::vector<float>().swap(m.group_box);
    RTCError err = rtcGetDeviceError(m.device);
    if (err != RTC_ERROR_NONE)
        throw JobError("", "Embree failed to build the closest-point index (error " +
                               std::to_string(static_cast<int>(err)) + ")");
}

ClosestPointIndex::~ClosestPointIndex() = default;

namespace {

struct GatherState {
    const ClosestPointIndex::Impl* impl;
    double p[3];
    double r2;
    std::vector<uint32_t>* out;
};

bool gather_callback(RTCPointQueryFunctionArguments* args) {
    auto* q = static_cast<GatherState*>(args->userPtr);
    const auto* impl = q->impl;
    const auto [first, last] = impl->primitive_range(args->primID);
    for (std::size_t i = first; i < last; ++i) {
        const uint32_t t = impl->triangle_at(i);
        const uint32_t* T = impl->tris + 3 * std::size_t(t);
        double v[3][3], out[3];
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k) v[i][k] = impl->verts[3 * std::size_t(T[i]) + k];
        if (closest_point_on_triangle(q->p, v[0], v[1], v[2], out) <= q->r2) q->out->push_back(t);
    }
    return false;  // the radius never shrinks: all triangles within it are wanted
}

}  // namespace

void ClosestPointIndex::triangles_within(const double p[3], double radius, std::vector<uint32_t>& out) const {
    if (impl_->nf == 0 || !(radius >= 0) || !std::isfinite(radius)) return;
    const std::size_t first = out.size();
    GatherState q{impl_.get(), {p[0], p[1], p[2]}, radius * radius, &out};
    RTCPointQuery query = point_query(p, radius, impl_->abs_slack);
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(impl_->scene, &query, &ctx, gather_callback, &q);
    std::sort(out.begin() + first, out.end());  // BVH order is not the caller's business
}

void ClosestPointIndex::triangle(uint32_t t, double a[3], double b[3], double c[3]) const {
    assert(t < impl_->nf);
    const uint32_t* T = impl_->tris + 3 * std::size_t(t);
    for (int k = 0; k < 3; ++k) {
        a[k] = impl_->verts[3 * std::size_t(T[0]) + k];
        b[k] = impl_->verts[3 * std::size_t(T[1]) + k];
        c[k] = impl_->verts[3 * std::size_t(T[2]) + k];
    }
}

std::size_t ClosestPointIndex::num_triangles() const {
    return impl_->nf;
}
double ClosestPointIndex::diagonal() const {
    return impl_->diag;
}

ClosestPointIndex::HitD ClosestPointIndex::closest_within(const double p[3], double radius) const {
    HitD hit{{p[0], p[1], p[2]}, kInvalid, HUGE_VAL};
    if (impl_->nf == 0 || !(radius >= 0)) return hit;
    QueryState q{impl_.get(), {p[0], p[1], p[2]}, HUGE_VAL, {p[0], p[1], p[2]}, kInvalid};
    if (std::isfinite(radius)) q.best_d2 = radius * radius;
    RTCPointQuery query = point_query(p, radius, impl_->abs_slack);
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(impl_->scene, &query, &ctx, query_callback, &q);
    if (q.best_tri == kInvalid) return hit;
    hit.point[0] = q.best[0], hit.point[1] = q.best[1], hit.point[2] = q.best[2];
    hit.triangle = q.best_tri;
    hit.distance2 = q.best_d2;
    return hit;
}

void ClosestPointIndex::prepare_walks() const {
    Impl& m = *impl_;
    // Isolated: the build runs parallel tasks, and a thread waiting for them must not pick up another
    // walk of the caller's loop (a second call_once on the same flag from the same thread).
    std::call_once(m.vt_once, [&] { tbb::this_task_arena::isolate([&] { m.gather_vertex_triangles(); }); });
}

void ClosestPointIndex::adopt_walk_lists(std::vector<uint32_t>&& offsets, std::vector<uint32_t>&& tris) {
    Impl& m = *impl_;
    if (offsets.size() != m.nv + 1 || offsets.back() != tris.size()) return;
    std::call_once(m.vt_once, [&] {
        m.vt_off = std::move(offsets);
        m.vt = std::move(tris);
    });
}

ClosestPointIndex::HitD ClosestPointIndex::closest_walk(const double p[3], uint32_t start,
                                                        double radius) const {
    Impl& m = *impl_;
    if (start >= m.nf || !(radius >= 0)) return closest_within(p, radius);
    prepare_walks();
    double best[3], bary[3];
    uint32_t cur = start;
    double d2 = m.to_triangle(p, cur, best, bary);
    // A step moves to a strictly nearer triangle, so the walk ends; 64 steps is far more than a vertex
    // moves between two projections (a few input triangles), a longer walk goes to Embree.
    int step = 0;
    for (; step < 64; ++step) {
        if (bary[0] > 0 && bary[1] > 0 && bary[2] > 0) break;  // inside the face: a local minimum
        const uint32_t* T = m.tris + 3 * std::size_t(cur);
        uint32_t next = kInvalid;
        double nd2 = d2, nb[3] = {0, 0, 0}, nbary[3] = {0, 0, 0};
        // On an edge, only the triangles across it (usually one) are candidates: on this side the
        // distance grows away from the edge. At a vertex: its whole fan.
        const int on = (bary[0] > 0) + (bary[1] > 0) + (bary[2] > 0);
        // On an edge (on == 2), the fan of its first vertex holds the triangles across it: those that
        // also have the edge's second vertex ("other").
        uint32_t other = kInvalid;
        if (on == 2) other = bary[2] > 0 ? T[2] : T[1];
        for (int i = 0; i < 3; ++i) {
            if (!(bary[i] > 0)) continue;  // the nearest point is on the edge or vertex of the others
            const uint32_t v = T[i];
            if (v == other) break;
            for (uint32_t j = m.vt_off[v]; j < m.vt_off[v + 1]; ++j) {
                const uint32_t u = m.vt[j];
                if (u == cur) continue;
                if (other != kInvalid) {
                    const uint32_t* U = m.tris + 3 * std::size_t(u);
                    if (U[0] != other && U[1] != other && U[2] != other) continue;
                }
                double q[3], qb[3];
                double e2 = m.to_triangle(p, u, q, qb);
                if (e2 < nd2 || (e2 == nd2 && next != kInvalid && u < next)) {
                    nd2 = e2, next = u;
                    for (int k = 0; k < 3; ++k) nb[k] = q[k], nbary[k] = qb[k];
                }
            }
        }
        if (next == kInvalid) break;
        cur = next, d2 = nd2;
        for (int k = 0; k < 3; ++k) best[k] = nb[k], bary[k] = nbary[k];
    }
    if (step == 64 || d2 > radius * radius) return closest_within(p, radius);
    return HitD{{best[0], best[1], best[2]}, cur, d2};
}

namespace {

struct BoundaryQuery {
    const ClosestPointIndex::Impl* impl;
    double p[3];
    double best_d2;
    double best[3];
    uint32_t best_tri, best_edge;
};

// One boundary edge: the nearest wins, ties by the lower triangle and then the lower edge (its place in
// the sorted list), so the answer does not depend on the order Embree visits the edges in; a point at
// exactly the radius is taken only as a tie with one already found (as the former slab scan did).
bool boundary_callback(RTCPointQueryFunctionArguments* args) {
    auto* q = static_cast<BoundaryQuery*>(args->userPtr);
    const auto* impl = q->impl;
    const uint32_t e = args->primID;
    const auto& edge = impl->boundary[e];
    double a[3], b[3], c[3];
    for (int k = 0; k < 3; ++k) {
        a[k] = impl->verts[3 * std::size_t(edge.a) + k];
        b[k] = impl->verts[3 * std::size_t(edge.b) + k];
    }
    closest_on_segment(q->p, a, b, c);
    const double d2 = dist2(q->p, c);
    const bool have = q->best_tri != kInvalid;
    if (!(d2 < q->best_d2 || (d2 == q->best_d2 && have &&
                              (edge.tri < q->best_tri || (edge.tri == q->best_tri && e < q->best_edge)))))
        return false;
    q->best_d2 = d2;
    q->best_tri = edge.tri;
    q->best_edge = e;
    q->best[0] = c[0], q->best[1] = c[1], q->best[2] = c[2];
    // Widened as in query_callback, so that an edge at the same distance is still visited.
    const float r = static_cast<float>(std::sqrt(d2) * (1 + 1e-5) + impl->abs_slack);
    if (r < args->query->radius) {
        args->query->radius = r;
        return true;
    }
    return false;
}

}  // namespace

ClosestPointIndex::HitD ClosestPointIndex::closest_on_boundary(const double p[3], double radius) const {
    HitD hit{{p[0], p[1], p[2]}, kInvalid, HUGE_VAL};
    Impl& m = *impl_;
    if (m.nf == 0 || !(radius >= 0)) return hit;
    // Isolated: the gathering and the BVH build run parallel tasks, and a thread waiting for them must
    // not pick up another query of the caller's loop (a second call_once on the same flag).
    std::call_once(m.boundary_once, [&] { tbb::this_task_arena::isolate([&] { m.gather_boundary(); }); });
    if (!m.boundary_scene) return hit;
    BoundaryQuery q{&m, {p[0], p[1], p[2]}, HUGE_VAL, {p[0], p[1], p[2]}, kInvalid, kInvalid};
    if (std::isfinite(radius)) q.best_d2 = radius * radius;
    RTCPointQuery query = point_query(p, radius, m.abs_slack);
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(m.boundary_scene, &query, &ctx, boundary_callback, &q);
    if (q.best_tri == kInvalid) return hit;
    hit.point[0] = q.best[0], hit.point[1] = q.best[1], hit.point[2] = q.best[2];
    hit.triangle = q.best_tri;
    hit.distance2 = q.best_d2;
    return hit;
}

ClosestPointIndex::HitD ClosestPointIndex::closest(const double p[3]) const {
    // Embree visits boxes in tree order, not nearest first, so a query that starts with an infinite
    // radius reads many leaves before the radius shrinks. Growing a small radius instead costs a few
    // cheap misses for far points and makes near ones (the usual case) several times faster; the
    // answer is the same since closest_within returns the true nearest whenever it is within reach.
    double r = impl_->start_radius;
    for (int i = 0; i < 12 && r > 0 && r < impl_->diag; ++i, r *= 4) {
        HitD h = closest_within(p, r);
        if (h.triangle != kInvalid) return h;
    }
    return closest_within(p, HUGE_VAL);
}

ClosestPointIndex::Hit ClosestPointIndex::closest(const float p[3]) const {
    double pd[3] = {p[0], p[1], p[2]};
    HitD h = closest(pd);
    Hit r;
    for (int k = 0; k < 3; ++k) r.point[k] = static_cast<float>(h.point[k]);
    r.triangle = h.triangle;
    r.distance2 = static_cast<float>(h.distance2);
    return r;
}

void ClosestPointIndex::closest_batch(const float* points, std::size_t n, Hit* hits, int threads) const {
    auto body = [&] {
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024),
                          [&](const tbb::blocked_range<std::size_t>& r) {
                              for (std::size_t i = r.begin(); i != r.end(); ++i)
                                  hits[i] = closest(points + 3 * i);
                          });
    };
    if (threads > 0) {
        tbb::task_arena arena(threads);
        arena.execute(body);
    } else {
        body();
    }
}

}  // namespace meshcvd
