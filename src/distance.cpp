// Metro-style symmetric sampled distance between two surfaces ([CRS98], as used for the paper's Table 1).
//
// Each side is sampled with its vertices, points along its edges and area-uniform points on its faces
// (stratified along the cumulative length / area, so samples come in mesh order and are spatially
// coherent); every sample is matched with its exact closest point on the other surface.
//
// Closest points come from Embree 3's BVH point queries (rtcPointQuery with our own closest-point-on-
// triangle callback, computed in double), with a warm start: the previous sample's closest point bounds
// the search radius. Why Embree: a compact BVH of our own (LBVH over Morton-sorted centroids, 4-triangle
// leaves, outward-rounded float boxes, nearest-child-first traversal, same warm start) was written and
// compared on the Dragon (871k triangles) against a 20k-vertex mesh, 300k samples a side: bitwise the
// same figures, but its queries took ~1.5x longer and its serial build saved only ~20% of Embree's
// parallel build, so it lost overall (1.63 vs 1.54 s CPU on a loaded machine, before the box test in
// the callback, which took Embree to ~1.2 s CPU on the same loaded machine). Embree's total there is
// ~0.5 s wall on 2 idle cores (bench/bench_quality), within the one-second target. Surfaces far apart
// (no pruning) cost more: the Dragon against an unrelated 40k-triangle mesh took ~4.5 s CPU.
//
// Determinism: the sample set depends only on the mesh, `samples` and `seed` (one splitmix64 stream per
// sample index, no std:: distributions); each sample's distance is an exact minimum over triangles, so
// it does not depend on traversal order or on the warm start; sums are taken per fixed chunk of samples
// and added in chunk order. Hence identical results at any thread count.
//
// Robustness: both meshes are mapped to (p - center) / extent of their common bounding box before
// anything is computed, so coordinates near 1e30 or 1e-30 neither overflow Embree's float arithmetic
// nor underflow; distances are scaled back at the end.
#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "meshcvd/error.hpp"
#include "meshcvd/quality.hpp"

namespace meshcvd {
namespace {

constexpr uint32_t kChunk = 2048;  // samples per task; also the warm-start run length
constexpr double kInf = std::numeric_limits<double>::infinity();

struct SplitMix64 {
    uint64_t s;
    uint64_t next() {
        uint64_t z = (s += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    double uniform() { return double(next() >> 11) * (1.0 / 9007199254740992.0); }  // [0,1)
};

inline double dot3(const double* a, const double* b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline void sub3(const double* a, const double* b, double* r) {
    r[0] = a[0] - b[0];
    r[1] = a[1] - b[1];
    r[2] = a[2] - b[2];
}

void closest_on_segment(const double* p, const double* a, const double* b, double* out) {
    double ab[3], ap[3];
    sub3(b, a, ab);
    sub3(p, a, ap);
    double l2 = dot3(ab, ab), t = l2 > 0 ? std::clamp(dot3(ap, ab) / l2, 0.0, 1.0) : 0.0;
    for (int k = 0; k < 3; ++k) out[k] = a[k] + t * ab[k];
}

double dist2(const double* a, const double* b) {
    double d[3];
    sub3(a, b, d);
    return dot3(d, d);
}

// Closest point of triangle abc to p by the Voronoi regions of its vertices, edges and face.
// Degenerate (needle / cap / point) triangles fall back to the closest of their three sides.
void closest_on_triangle(const double* p, const double* a, const double* b, const double* c, double* out) {
    double ab[3], ac[3], ap[3];
    sub3(b, a, ab);
    sub3(c, a, ac);
    double n[3] = {ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2],
                   ab[0] * ac[1] - ab[1] * ac[0]};
    const double n2 = dot3(n, n), lab = dot3(ab, ab), lac = dot3(ac, ac);
    if (!(n2 > 1e-24 * lab * lac)) {
        double best = kInf, q[3];
        const double* ends[3][2] = {{a, b}, {b, c}, {c, a}};
        for (auto& s : ends) {
            closest_on_segment(p, s[0], s[1], q);
            double d = dist2(p, q);
            if (d < best) {
                best = d;
                std::copy(q, q + 3, out);
            }
        }
        return;
    }
    sub3(p, a, ap);
    const double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0 && d2 <= 0) return void(std::copy(a, a + 3, out));
    double bp[3];
    sub3(p, b, bp);
    const double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0 && d4 <= d3) return void(std::copy(b, b + 3, out));
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        const double v = d1 / (d1 - d3);
        for (int k = 0; k < 3; ++k) out[k] = a[k] + v * ab[k];
        return;
    }
    double cp[3];
    sub3(p, c, cp);
    const double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0 && d5 <= d6) return void(std::copy(c, c + 3, out));
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        const double w = d2 / (d2 - d6);
        for (int k = 0; k < 3; ++k) out[k] = a[k] + w * ac[k];
        return;
    }
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        for (int k = 0; k < 3; ++k) out[k] = b[k] + w * (c[k] - b[k]);
        return;
    }
    const double inv = 1.0 / (va + vb + vc), v = vb * inv, w = vc * inv;
    for (int k = 0; k < 3; ++k) out[k] = a[k] + v * ab[k] + w * ac[k];
}

// One surface in the common normalized frame, with what sampling it needs.
struct Surface {
    const uint32_t* T = nullptr;
    uint32_t nf = 0;
    std::vector<double> X;  // normalized positions, 3 per vertex (non-finite ones kept, never sampled)
    std::vector<uint32_t> vertices;  // referenced vertices with finite positions, ascending
    std::vector<uint32_t> edges;     // half-edges 3t+i taken as edges, one per undirected edge when oriented
    std::vector<double> edge_cum, face_cum;  // inclusive prefix sums of lengths / areas
    uint32_t finite_triangles = 0;
};

bool finite3(const double* x) {
    return std::isfinite(x[0]) && std::isfinite(x[1]) && std::isfinite(x[2]);
}

void prepare(const Mesh& m, const double* center, double scale, Surface& s) {
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices());
    s.T = m.triangles.data();
    s.nf = static_cast<uint32_t>(m.num_triangles());
    s.X.resize(3ull * nv);
    for (uint32_t v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k) s.X[3 * v + k] = (double(m.positions[3 * v + k]) - center[k]) / scale;
    std::vector<uint8_t> used(nv, 0);
    s.face_cum.resize(s.nf);
    double area = 0;
    for (uint32_t t = 0; t < s.nf; ++t) {
        const uint32_t* c = s.T + 3 * t;
        const double *a = &s.X[3 * c[0]], *b = &s.X[3 * c[1]], *d = &s.X[3 * c[2]];
        if (finite3(a) && finite3(b) && finite3(d)) {
            ++s.finite_triangles;
            used[c[0]] = used[c[1]] = used[c[2]] = 1;
            double ab[3], ad[3];
            sub3(b, a, ab);
            sub3(d, a, ad);
            double n[3] = {ab[1] * ad[2] - ab[2] * ad[1], ab[2] * ad[0] - ab[0] * ad[2],
                           ab[0] * ad[1] - ab[1] * ad[0]};
            area += 0.5 * std::sqrt(dot3(n, n));
            // Undirected edges once each on an oriented manifold: the half-edge from lower to higher
            // index (a boundary edge running the other way is still covered by its end vertices).
            for (int i = 0; i < 3; ++i) {
                uint32_t u = c[i], w = c[(i + 1) % 3];
                if (u < w) {
                    double l = std::sqrt(dist2(&s.X[3 * u], &s.X[3 * w]));
                    if (l > 0) {
                        s.edges.push_back(3 * t + i);
                        s.edge_cum.push_back((s.edge_cum.empty() ? 0.0 : s.edge_cum.back()) + l);
                    }
                }
            }
        }
        s.face_cum[t] = area;
    }
    for (uint32_t v = 0; v < nv; ++v)
        if (used[v]) s.vertices.push_back(v);
}

struct Plan {
    uint64_t n_vertex = 0, n_edge = 0, n_face = 0;
    uint64_t total() const { return n_vertex + n_edge + n_face; }
};

// `samples` split as: vertices (all, or an even subset of at most half the budget), then a quarter of
// the rest on edges, the remainder on faces; a part with nothing to sample passes its share on.
Plan plan_samples(const Surface& s, uint64_t samples) {
    Plan p;
    const uint64_t nv = s.vertices.size();
    const bool has_edges = !s.edge_cum.empty() && s.edge_cum.back() > 0;
    const bool has_area = s.nf > 0 && s.face_cum.back() > 0;
    p.n_vertex = std::min<uint64_t>(nv, has_edges || has_area ? samples / 2 : samples);
    if (p.n_vertex == 0 && nv > 0 && samples > 0) p.n_vertex = 1;
    const uint64_t rest = samples > p.n_vertex ? samples - p.n_vertex : 0;
    if (has_area) {
        p.n_edge = has_edges ? rest / 4 : 0;
        p.n_face = rest - p.n_edge;
    } else if (has_edges) {
        p.n_edge = rest;
    }
    return p;
}

void sample_point(const Surface& s, const Plan& plan, uint64_t i, uint64_t seed, double* out) {
    if (i < plan.n_vertex) {
        const uint64_t nv = s.vertices.size();
        const uint32_t v = s.vertices[static_cast<std::size_t>(i * nv / plan.n_vertex)];
        std::copy(&s.X[3 * v], &s.X[3 * v] + 3, out);
        return;
    }
    SplitMix64 rng{seed ^ (i * 0xD1B54A32D192ED03ull)};
    rng.next();
    if (i < plan.n_vertex + plan.n_edge) {
        const uint64_t j = i - plan.n_vertex;
        const double total = s.edge_cum.back();
        const double target = (double(j) + rng.uniform()) / double(plan.n_edge) * total;
        std::size_t k = std::upper_bound(s.edge_cum.begin(), s.edge_cum.end(), target) - s.edge_cum.begin();
        k = std::min(k, s.edge_cum.size() - 1);
        const double before = k ? s.edge_cum[k - 1] : 0.0, len = s.edge_cum[k] - before;
        const double t = std::clamp((target - before) / len, 0.0, 1.0);
        const uint32_t h = s.edges[k], u = s.T[h], w = s.T[3 * (h / 3) + (h % 3 + 1) % 3];
        for (int c = 0; c < 3; ++c) out[c] = s.X[3 * u + c] + t * (s.X[3 * w + c] - s.X[3 * u + c]);
        return;
    }
    const uint64_t j = i - plan.n_vertex - plan.n_edge;
    const double total = s.face_cum.back();
    const double target = (double(j) + rng.uniform()) / double(plan.n_face) * total;
    std::size_t t = std::upper_bound(s.face_cum.begin(), s.face_cum.end(), target) - s.face_cum.begin();
    t = std::min<std::size_t>(t, s.nf - 1);
    // Skip back over zero-area triangles the clamp may have landed on.
    while (t > 0 && s.face_cum[t] == s.face_cum[t - 1]) --t;
    // Uniform on the triangle: sqrt of one variate for the radial coordinate.
    const double r1 = std::sqrt(rng.uniform()), r2 = rng.uniform();
    const double wa = 1 - r1, wb = r1 * (1 - r2), wc = r1 * r2;
    const uint32_t* c = s.T + 3 * t;
    for (int k = 0; k < 3; ++k)
        out[k] = wa * s.X[3 * c[0] + k] + wb * s.X[3 * c[1] + k] + wc * s.X[3 * c[2] + k];
}

struct Query {
    const Surface* target;
    double p[3];
    double best_d2;
    double best[3];
};

// Embree's culling works on float boxes of float vertices while our distances are exact in double:
// keep the query radius a little larger than the best distance so the true minimum is never culled.
float padded_radius(double d2) {
    return static_cast<float>(std::sqrt(d2) * (1 + 1e-5) + 1e-6);
}

bool closest_callback(RTCPointQueryFunctionArguments* args) {
    Query* q = static_cast<Query*>(args->userPtr);
    const Surface& s = *q->target;
    const uint32_t* c = s.T + 3ull * args->primID;
    const double *a = &s.X[3ull * c[0]], *b = &s.X[3ull * c[1]], *d = &s.X[3ull * c[2]];
    // Embree hands over every triangle of a visited leaf; most lie outside the current sphere, and
    // their box says so for a fraction of the full closest-point cost.
    double box_d2 = 0;
    for (int k = 0; k < 3; ++k) {
        const double lo = std::min({a[k], b[k], d[k]}), hi = std::max({a[k], b[k], d[k]});
        const double gap = q->p[k] < lo ? lo - q->p[k] : (q->p[k] > hi ? q->p[k] - hi : 0.0);
        box_d2 += gap * gap;
    }
    if (!(box_d2 < q->best_d2)) return false;
    double x[3];
    closest_on_triangle(q->p, a, b, d, x);
    const double d2 = dist2(q->p, x);
    if (!(d2 < q->best_d2)) return false;
    q->best_d2 = d2;
    std::copy(x, x + 3, q->best);
    args->query->radius = padded_radius(d2);
    return true;
}

class Scene {
public:
    Scene(RTCDevice device, const Surface& s) {
        scene_ = rtcNewScene(device);
        rtcSetSceneBuildQuality(scene_, RTC_BUILD_QUALITY_LOW);
        RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
        const std::size_t nv = s.X.size() / 3;
        float* v = static_cast<float*>(
            rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv));
        unsigned* t = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), s.nf));
        if (!v || !t) {
            rtcReleaseGeometry(g);
            rtcReleaseScene(scene_);
            throw JobError("", "out of memory building the distance BVH");
        }
        // Embree drops triangles with non-finite corners itself, so they are never queried.
        for (std::size_t i = 0; i < 3 * nv; ++i) v[i] = static_cast<float>(s.X[i]);
        std::copy(s.T, s.T + 3ull * s.nf, t);  // a copy: Embree may pad or reorder its own buffer
        rtcCommitGeometry(g);
        rtcAttachGeometry(scene_, g);
        rtcReleaseGeometry(g);
        rtcCommitScene(scene_);
    }
    ~Scene() { rtcReleaseScene(scene_); }
    Scene(const Scene&) = delete;
    Scene& operator=(const Scene&) = delete;
    RTCScene get() const { return scene_; }

private:
    RTCScene scene_;
};

struct Side {
    double max = 0, sum = 0, sum2 = 0;
    uint64_t count = 0;
};

// Distances from the samples of `from` to the surface `to`.
Side one_side(const Surface& from, const Surface& to, RTCScene scene, uint64_t samples, uint64_t seed) {
    const Plan plan = plan_samples(from, samples);
    const uint64_t n = plan.total();
    const uint64_t nchunks = (n + kChunk - 1) / kChunk;
    std::vector<Side> parts(nchunks);
    tbb::parallel_for(
        tbb::blocked_range<uint64_t>(0, nchunks, 1),
        [&](const tbb::blocked_range<uint64_t>& range) {
            for (uint64_t chunk = range.begin(); chunk != range.end(); ++chunk) {
                Side part;
                Query q;
                q.target = &to;
                bool warm = false;
                double prev[3] = {0, 0, 0};
                const uint64_t end = std::min(n, (chunk + 1) * kChunk);
                for (uint64_t i = chunk * kChunk; i < end; ++i) {
                    sample_point(from, plan, i, seed, q.p);
                    RTCPointQuery pq;
                    pq.x = static_cast<float>(q.p[0]);
                    pq.y = static_cast<float>(q.p[1]);
                    pq.z = static_cast<float>(q.p[2]);
                    pq.time = 0;
                    if (warm) {
                        // The previous sample's closest point lies on the surface: an upper bound.
                        q.best_d2 = dist2(q.p, prev);
                        std::copy(prev, prev + 3, q.best);
                        pq.radius = padded_radius(q.best_d2);
                    } else {
                        q.best_d2 = kInf;
                        pq.radius = std::numeric_limits<float>::infinity();
                    }
                    RTCPointQueryContext context;
                    rtcInitPointQueryContext(&context);
                    rtcPointQuery(scene, &pq, &context, closest_callback, &q);
                    if (!(q.best_d2 < kInf)) continue;  // `to` has no finite triangle: caught earlier
                    std::copy(q.best, q.best + 3, prev);
                    warm = true;
                    const double d = std::sqrt(q.best_d2);
                    part.max = std::max(part.max, d);
                    part.sum += d;
                    part.sum2 += q.best_d2;
                    ++part.count;
                }
                parts[chunk] = part;
            }
        },
        tbb::simple_partitioner());
    Side all;
    for (const Side& s : parts) {
        all.max = std::max(all.max, s.max);
        all.sum += s.sum;
        all.sum2 += s.sum2;
        all.count += s.count;
    }
    return all;
}

void finite_box(const Mesh& m, double* lo, double* hi) {
    for (std::size_t v = 0; v < m.num_vertices(); ++v) {
        const float* p = &m.positions[3 * v];
        if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))) continue;
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], double(p[k]));
            hi[k] = std::max(hi[k], double(p[k]));
        }
    }
}

void check_indices(const Mesh& m, const char* which) {
    const std::size_t nv = m.num_vertices();
    for (std::size_t i = 0; i < m.triangles.size(); ++i)
        if (m.triangles[i] >= nv)
            throw InputError("",
                             std::string("mesh ") + which + ": vertex index " +
                                 std::to_string(m.triangles[i]) + " out of range",
                             "triangle " + std::to_string(i / 3));
}

}  // namespace

Distance measure_distance(const Mesh& a, const Mesh& b, const DistanceOptions& options) {
    check_indices(a, "a");
    check_indices(b, "b");
    Distance r;

    double alo[3] = {kInf, kInf, kInf}, ahi[3] = {-kInf, -kInf, -kInf};
    finite_box(a, alo, ahi);
    double lo[3] = {alo[0], alo[1], alo[2]}, hi[3] = {ahi[0], ahi[1], ahi[2]};
    finite_box(b, lo, hi);
    double center[3] = {0, 0, 0}, scale = 0;
    for (int k = 0; k < 3; ++k)
        if (lo[k] <= hi[k]) {
            center[k] = 0.5 * lo[k] + 0.5 * hi[k];
            scale = std::max(scale, hi[k] - lo[k]);
        }
    if (!(scale > 0)) scale = 1;
    double diag2 = 0;
    for (int k = 0; k < 3; ++k)
        if (alo[k] <= ahi[k]) diag2 += ((ahi[k] - alo[k]) / scale) * ((ahi[k] - alo[k]) / scale);

    Surface sa, sb;
    prepare(a, center, scale, sa);
    prepare(b, center, scale, sb);
    if (sa.finite_triangles == 0 || sb.finite_triangles == 0)
        throw InputError("", std::string("distance needs triangles on both surfaces; mesh ") +
                                 (sa.finite_triangles == 0 ? "a" : "b") + " has none with finite corners");

    Side ab, ba;
    auto run = [&] {
        // No "threads=" config: this Embree runs on TBB, so the arena below bounds its threads too,
        // without the process-wide global_control that config would install.
        RTCDevice device = rtcNewDevice(nullptr);
        if (!device) throw JobError("", "cannot start Embree for the distance measure");
        try {
            Scene scene_a(device, sa), scene_b(device, sb);
            ab = one_side(sa, sb, scene_b.get(), options.samples, options.seed);
            ba = one_side(sb, sa, scene_a.get(), options.samples, options.seed ^ 0x5851F42D4C957F2Dull);
        } catch (...) {
            rtcReleaseDevice(device);
            throw;
        }
        rtcReleaseDevice(device);
    };
    if (options.threads > 0) {
        tbb::task_arena arena(options.threads);
        arena.execute(run);
    } else {
        run();
    }

    r.a_to_b_max = ab.max * scale;
    r.b_to_a_max = ba.max * scale;
    r.hausdorff = std::max(r.a_to_b_max, r.b_to_a_max);
    const uint64_t count = ab.count + ba.count;
    if (count > 0) {
        r.mean = (ab.sum + ba.sum) / double(count) * scale;
        r.rms = std::sqrt((ab.sum2 + ba.sum2) / double(count)) * scale;
    }
    r.diagonal = std::sqrt(diag2) * scale;
    if (r.diagonal > 0) {
        r.hausdorff_pct_diag = 100.0 * r.hausdorff / r.diagonal;
        r.mean_pct_diag = 100.0 * r.mean / r.diagonal;
        r.rms_pct_diag = 100.0 * r.rms / r.diagonal;
    }
    return r;
}

}  // namespace meshcvd
