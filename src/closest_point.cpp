#include "closest_point.hpp"

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <type_traits>
#include <cassert>
#include <cmath>
#include <mutex>
#include <string>
#include <vector>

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

    // Boundary edges, gathered on first use, sorted by the x of their midpoint (a query scans the
    // slab |x - p.x| <= radius + the longest half edge).
    std::once_flag boundary_once;
    struct BoundaryEdge {
        double mid_x;
        uint32_t a, b, tri;
    };
    std::vector<BoundaryEdge> boundary;
    double boundary_half = 0;

    void gather_boundary() {
        // Undirected edge keys with their triangle; an edge that occurs once is a boundary edge.
        std::vector<std::pair<uint64_t, uint32_t>> keys(3 * nf);
        tbb::parallel_for(std::size_t(0), nf, [&](std::size_t t) {
            for (int i = 0; i < 3; ++i) {
                uint64_t a = tris[3 * t + i], b = tris[3 * t + (i + 1) % 3];
                keys[3 * t + i] = {std::min(a, b) << 32 | std::max(a, b), uint32_t(t)};
            }
        });
        tbb::parallel_sort(keys.begin(), keys.end());
        for (std::size_t i = 0; i < keys.size();) {
            std::size_t j = i + 1;
            while (j < keys.size() && keys[j].first == keys[i].first) ++j;
            if (j == i + 1) {
                uint32_t a = uint32_t(keys[i].first >> 32), b = uint32_t(keys[i].first);
                if (a != b) {
                    const float *pa = verts + 3 * std::size_t(a), *pb = verts + 3 * std::size_t(b);
                    boundary.push_back({0.5 * (double(pa[0]) + pb[0]), a, b, keys[i].second});
                    boundary_half = std::max(boundary_half, 0.5 * std::abs(double(pa[0]) - pb[0]));
                }
            }
            i = j;
        }
        std::sort(boundary.begin(), boundary.end(), [](const BoundaryEdge& x, const BoundaryEdge& y) {
            return x.mid_x < y.mid_x || (x.mid_x == y.mid_x && (x.a < y.a || (x.a == y.a && x.b < y.b)));
        });
    }

    // Vertex -> triangle lists (CSR), gathered on the first walk.
    std::once_flag vt_once;
    std::vector<uint32_t> vt_off, vt;

    // In parallel (the other threads wait on the once_flag) over fixed vertex ranges: each range scans
    // all corners and writes only its own vertices' slots, so no two threads share a counter (atomic
    // counters were slower than a serial pass: cache lines bounced between the cores), and the lists
    // come out in triangle order whatever the thread count.
    void gather_vertex_triangles() {
        const std::size_t nc = 3 * nf;
        vt_off.assign(nv + 1, 0);
        vt.resize(nc);
        const std::size_t parts = std::max(1, std::min(8, tbb::this_task_arena::max_concurrency()));
        const std::size_t span = (nv + parts - 1) / parts;
        tbb::parallel_for(std::size_t(0), parts, [&](std::size_t k) {
            const uint32_t lo = uint32_t(k * span), hi = uint32_t(std::min(nv, (k + 1) * span));
            for (std::size_t i = 0; i < nc; ++i)
                if (tris[i] >= lo && tris[i] < hi) ++vt_off[tris[i] + 1];
        });
        for (std::size_t v = 0; v < nv; ++v) vt_off[v + 1] += vt_off[v];
        std::vector<uint32_t> fill(vt_off.begin(), vt_off.end() - 1);
        tbb::parallel_for(std::size_t(0), parts, [&](std::size_t k) {
            const uint32_t lo = uint32_t(k * span), hi = uint32_t(std::min(nv, (k + 1) * span));
            for (std::size_t i = 0; i < nc; ++i)
                if (tris[i] >= lo && tris[i] < hi) vt[fill[tris[i]]++] = uint32_t(i / 3);
        });
    }

    double to_triangle(const double p[3], uint32_t t, double out[3], double bary[3]) const {
        const uint32_t* T = tris + 3 * std::size_t(t);
        double v[3][3];
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k) v[i][k] = verts[3 * std::size_t(T[i]) + k];
        return closest_point_on_triangle(p, v[0], v[1], v[2], out, bary);
    }

    ~Impl() {
        if (scene) rtcReleaseScene(scene);
        if (device) rtcReleaseDevice(device);
    }
};

namespace {

struct QueryState {
    const ClosestPointIndex::Impl* impl;
    double p[3];
    double best_d2;
    double best[3];
    uint32_t best_tri;
};

bool query_callback(RTCPointQueryFunctionArguments* args) {
    auto* q = static_cast<QueryState*>(args->userPtr);
    const auto* impl = q->impl;
    uint32_t t = args->primID;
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
        // Embree culls boxes farther than the radius in float; widen it a little so that a triangle at
        // exactly the same distance (shared edge or vertex) is still visited and the tie rule applies.
        float r = static_cast<float>(std::sqrt(d2) * (1 + 1e-5) + impl->abs_slack);
        if (r < args->query->radius) {
            args->query->radius = r;
            return true;
        }
    }
    return false;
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
    RTCGeometry geom = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_TRIANGLE);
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
    const float* vb = set_buffer(RTC_BUFFER_TYPE_VERTEX, RTC_FORMAT_FLOAT3, mesh.positions.data(), nv, share_verts);
    const uint32_t* ib = set_buffer(RTC_BUFFER_TYPE_INDEX, RTC_FORMAT_UINT3, mesh.triangles.data(), nf, borrow);
    if (!vb || !ib) {
        rtcReleaseGeometry(geom);
        throw JobError(
            "", "out of memory building the closest-point index (" + std::to_string(nf) + " triangles)");
    }
    assert(std::all_of(mesh.triangles.begin(), mesh.triangles.end(), [nv](uint32_t x) { return x < nv; }));
    m.verts = vb;
    m.tris = ib;
    rtcSetGeometryBuildQuality(geom, bq);
    rtcCommitGeometry(geom);
    rtcAttachGeometry(m.scene, geom);
    rtcReleaseGeometry(geom);
    rtcCommitScene(m.scene);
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
    const uint32_t* T = q->impl->tris + 3 * std::size_t(args->primID);
    double v[3][3], out[3];
    for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 3; ++k) v[i][k] = q->impl->verts[3 * std::size_t(T[i]) + k];
    if (closest_point_on_triangle(q->p, v[0], v[1], v[2], out) <= q->r2) q->out->push_back(args->primID);
    return false;  // the radius never shrinks: all triangles within it are wanted
}

}  // namespace

void ClosestPointIndex::triangles_within(const double p[3], double radius, std::vector<uint32_t>& out) const {
    if (impl_->nf == 0 || !(radius >= 0) || !std::isfinite(radius)) return;
    const std::size_t first = out.size();
    GatherState q{impl_.get(), {p[0], p[1], p[2]}, radius * radius, &out};
    RTCPointQuery query;
    query.x = static_cast<float>(p[0]);
    query.y = static_cast<float>(p[1]);
    query.z = static_cast<float>(p[2]);
    query.time = 0.f;
    query.radius = static_cast<float>(radius * (1 + 1e-5) + impl_->abs_slack);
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
    RTCPointQuery query;
    query.x = static_cast<float>(p[0]);
    query.y = static_cast<float>(p[1]);
    query.z = static_cast<float>(p[2]);
    query.time = 0.f;
    query.radius = std::isfinite(radius) ? static_cast<float>(radius * (1 + 1e-5) + impl_->abs_slack)
                                         : std::numeric_limits<float>::infinity();
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(impl_->scene, &query, &ctx, query_callback, &q);
    if (q.best_tri == kInvalid) return hit;
    hit.point[0] = q.best[0], hit.point[1] = q.best[1], hit.point[2] = q.best[2];
    hit.triangle = q.best_tri;
    hit.distance2 = q.best_d2;
    return hit;
}

ClosestPointIndex::HitD ClosestPointIndex::closest_walk(const double p[3], uint32_t start,
                                                        double radius) const {
    Impl& m = *impl_;
    if (start >= m.nf || !(radius >= 0)) return closest_within(p, radius);
    std::call_once(m.vt_once, [&] { m.gather_vertex_triangles(); });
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

ClosestPointIndex::HitD ClosestPointIndex::closest_on_boundary(const double p[3], double radius) const {
    HitD hit{{p[0], p[1], p[2]}, kInvalid, HUGE_VAL};
    Impl& m = *impl_;
    if (m.nf == 0 || !(radius >= 0)) return hit;
    std::call_once(m.boundary_once, [&] { m.gather_boundary(); });
    const double reach = radius + m.boundary_half;
    auto lo = std::lower_bound(m.boundary.begin(), m.boundary.end(), p[0] - reach,
                               [](const Impl::BoundaryEdge& e, double x) { return e.mid_x < x; });
    double best = radius * radius;
    for (auto it = lo; it != m.boundary.end() && it->mid_x <= p[0] + reach; ++it) {
        double a[3], b[3], q[3];
        for (int k = 0; k < 3; ++k) {
            a[k] = m.verts[3 * std::size_t(it->a) + k];
            b[k] = m.verts[3 * std::size_t(it->b) + k];
        }
        closest_on_segment(p, a, b, q);
        double d2 = dist2(p, q);
        if (d2 < best || (d2 == best && hit.triangle != kInvalid && it->tri < hit.triangle)) {
            best = d2;
            hit.point[0] = q[0], hit.point[1] = q[1], hit.point[2] = q[2];
            hit.triangle = it->tri;
            hit.distance2 = d2;
        }
    }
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
