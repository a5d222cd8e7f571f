// Metro-style symmetric sampled distance between two surfaces ([CRS98], as used for the paper's Table 1).
//
// Each side is sampled with its vertices, points along its edges and area-uniform points on its faces
// (stratified along the cumulative length / area); every sample is matched with its exact closest point on the other surface.
//
// Closest points come from Embree 3's BVH point queries (rtcPointQuery with our own closest-point-on-
// triangle callback, computed in double), with a warm start: the previous sample's closest point bounds
// the search radius. The samples are generated in index order, then visited in Morton order of their
// positions (30-bit keys, a serial radix sort), so consecutive queries are close: the warm-start radius
// is tight and the nodes and triangles a query touches are still in cache. Both BVHs are built with
// Embree's low (Morton) build quality, set on the geometry as well as on the scene (the geometry's
// setting is the one the builder uses): on the Dragon (871k triangles) against a 20k-vertex mesh that
// cut the build from ~0.33 to ~0.09 s CPU for ~5% slower queries; medium or high quality never paid
// back. The two sides run side by side (parallel_invoke), which overlaps their serial stretches.
// Tried and dropped: batching a group of nearby samples into one "collect the candidate triangles"
// query, then scanning the list per sample (no faster than the sorted single queries for 2 to 16
// samples per group, much slower for larger groups).
// Why Embree and not our own BVH: a compact LBVH of our own (Morton-sorted centroids, 4-triangle
// leaves, nearest-child-first traversal, same warm start) gave bitwise the same figures with ~1.5x
// slower queries. Surfaces far apart (no pruning) cost more: the Dragon against an unrelated
// 40k-triangle mesh took ~4.5 s CPU (before the Morton order).
//
// Determinism: the sample set depends only on the mesh, `samples` and `seed` (one splitmix64 stream per
// sample index, no std:: distributions; the stratified searches start where the chunk's previous
// sample landed, which gives the same index as a search of the whole array); the visiting order is a
// function of the sample positions; each sample's distance is an exact minimum over triangles, so it
// does not depend on traversal order or on the warm start; sums are taken per fixed chunk of the
// visiting order and added in chunk order; prefix sums of areas and lengths are taken per fixed chunk
// of triangles. Hence identical results at any thread count.
//
// Robustness: both meshes are mapped to (p - center) / extent of their common bounding box before
// anything is computed, so coordinates near 1e30 or 1e-30 neither overflow Embree's float arithmetic
// nor underflow; distances are scaled back at the end.
#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "cluster_memory.hpp"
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
    std::vector<uint32_t> edges;     // half-edges 3t+i taken as edges, one per undirected edge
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
    huge_assign(s.X, 3ull * nv, 0.0);
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nv, 1u << 14), [&](const tbb::blocked_range<uint32_t>& r) {
        for (uint32_t v = r.begin(); v != r.end(); ++v)
            for (int k = 0; k < 3; ++k) s.X[3 * v + k] = (double(m.positions[3 * v + k]) - center[k]) / scale;
    });

    // Two passes over fixed chunks of triangles: chunk-local prefix sums of areas and edge lengths (and
    // the edge count), then the chunk offsets added in chunk order. Fixed chunks: the same sums at any
    // thread count.
    constexpr uint32_t kTri = 1u << 14;
    const uint32_t nch = (s.nf + kTri - 1) / kTri;
    struct ChunkSums {
        double area = 0, length = 0;
        uint32_t edges = 0, finite = 0;
    };
    std::vector<ChunkSums> sums(nch);

    // Each undirected edge is sampled once: as its half-edge from the lower to the higher index, or, when
    // there is none (a boundary edge, or the twin's triangle is not finite), as the half-edge it has.
    // `up` lists, per vertex u, the w > u of the half-edges u -> w of finite triangles (CSR, counting
    // sort); a half-edge u -> w with u > w is taken if u is missing from w's list. Lists are a few
    // entries long, so the test is a short scan.
    std::vector<uint8_t> finite;
    huge_assign(finite, s.nf, uint8_t(0));
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, s.nf, 1u << 14), [&](const tbb::blocked_range<uint32_t>& r) {
        for (uint32_t t = r.begin(); t != r.end(); ++t) {
            const uint32_t* c = s.T + 3 * t;
            finite[t] = finite3(&s.X[3 * c[0]]) && finite3(&s.X[3 * c[1]]) && finite3(&s.X[3 * c[2]]);
        }
    });
    std::vector<uint32_t> up_offsets(size_t(nv) + 1, 0), up;
    for (uint32_t t = 0; t < s.nf; ++t) {
        if (!finite[t]) continue;
        const uint32_t* c = s.T + 3 * t;
        for (int i = 0; i < 3; ++i)
            if (c[i] < c[(i + 1) % 3]) ++up_offsets[c[i] + 1];
    }
    for (uint32_t v = 0; v < nv; ++v) up_offsets[v + 1] += up_offsets[v];
    huge_assign(up, up_offsets[nv], 0u);
    {
        std::vector<uint32_t> fill(up_offsets.begin(), up_offsets.end() - 1);
        for (uint32_t t = 0; t < s.nf; ++t) {
            if (!finite[t]) continue;
            const uint32_t* c = s.T + 3 * t;
            for (int i = 0; i < 3; ++i)
                if (c[i] < c[(i + 1) % 3]) up[fill[c[i]]++] = c[(i + 1) % 3];
        }
    }
    auto takes = [&](uint32_t u, uint32_t w) {
        if (u < w) return true;
        for (uint32_t k = up_offsets[w]; k < up_offsets[w + 1]; ++k)
            if (up[k] == u) return false;
        return true;
    };
    huge_assign(s.face_cum, s.nf, 0.0);
    auto edge_length = [&](uint32_t u, uint32_t w) { return std::sqrt(dist2(&s.X[3 * u], &s.X[3 * w])); };
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nch, 1), [&](const tbb::blocked_range<uint32_t>& r) {
        for (uint32_t ch = r.begin(); ch != r.end(); ++ch) {
            ChunkSums cs;
            for (uint32_t t = ch * kTri, end = std::min(s.nf, (ch + 1) * kTri); t < end; ++t) {
                const uint32_t* c = s.T + 3 * t;
                const double *a = &s.X[3 * c[0]], *b = &s.X[3 * c[1]], *d = &s.X[3 * c[2]];
                if (finite[t]) {
                    ++cs.finite;
                    double ab[3], ad[3];
                    sub3(b, a, ab);
                    sub3(d, a, ad);
                    double n[3] = {ab[1] * ad[2] - ab[2] * ad[1], ab[2] * ad[0] - ab[0] * ad[2],
                                   ab[0] * ad[1] - ab[1] * ad[0]};
                    cs.area += 0.5 * std::sqrt(dot3(n, n));
                    for (int i = 0; i < 3; ++i) {
                        const uint32_t u = c[i], w = c[(i + 1) % 3];
                        if (takes(u, w)) {
                            const double l = edge_length(u, w);
                            if (l > 0) {
                                ++cs.edges;
                                cs.length += l;
                            }
                        }
                    }
                }
                s.face_cum[t] = cs.area;
            }
            sums[ch] = cs;
        }
    });
    std::vector<double> area_base(nch), length_base(nch);
    std::vector<uint32_t> edge_base(nch);
    double area = 0, length = 0;
    uint32_t edges = 0;
    for (uint32_t ch = 0; ch < nch; ++ch) {
        area_base[ch] = area;
        length_base[ch] = length;
        edge_base[ch] = edges;
        area += sums[ch].area;
        length += sums[ch].length;
        edges += sums[ch].edges;
        s.finite_triangles += sums[ch].finite;
    }
    huge_assign(s.edges, edges, 0u);
    huge_assign(s.edge_cum, edges, 0.0);
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nch, 1), [&](const tbb::blocked_range<uint32_t>& r) {
        for (uint32_t ch = r.begin(); ch != r.end(); ++ch) {
            uint32_t e = edge_base[ch];
            double local = 0;
            for (uint32_t t = ch * kTri, end = std::min(s.nf, (ch + 1) * kTri); t < end; ++t) {
                s.face_cum[t] += area_base[ch];
                if (!finite[t]) continue;
                const uint32_t* c = s.T + 3 * t;
                for (int i = 0; i < 3; ++i) {
                    const uint32_t u = c[i], w = c[(i + 1) % 3];
                    if (takes(u, w)) {
                        const double l = edge_length(u, w);
                        if (l > 0) {
                            local += l;
                            s.edges[e] = 3 * t + i;
                            s.edge_cum[e] = length_base[ch] + local;
                            ++e;
                        }
                    }
                }
            }
        }
    });
    std::vector<uint8_t> used;
    huge_assign(used, nv, uint8_t(0));
    for (uint32_t t = 0; t < s.nf; ++t)
        if (finite[t]) used[s.T[3 * t]] = used[s.T[3 * t + 1]] = used[s.T[3 * t + 2]] = 1;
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

// Where the previous sample of the same chunk landed. Within a chunk the stratified targets ascend, so
// each search starts there; galloping forward then gives the same index as a search of the whole array.
struct SampleCursor {
    std::size_t edge = 0, face = 0;
};

// First k >= from with cum[k] > target, given cum[i] <= target for all i < from.
std::size_t upper_from(const std::vector<double>& cum, std::size_t from, double target) {
    const std::size_t n = cum.size();
    std::size_t lo = from, hi = from, step = 1;
    while (hi < n && !(cum[hi] > target)) {
        lo = hi + 1;
        hi += step;
        step *= 2;
    }
    hi = std::min(hi, n);
    return std::upper_bound(cum.begin() + lo, cum.begin() + hi, target) - cum.begin();
}

void sample_point(const Surface& s, const Plan& plan, uint64_t i, uint64_t seed, SampleCursor& cursor,
                  double* out) {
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
        std::size_t k = cursor.edge = upper_from(s.edge_cum, cursor.edge, target);
        k = std::min(k, s.edge_cum.size() - 1);
        const double before = k ? s.edge_cum[k - 1] : 0.0, len = s.edge_cum[k] - before;
        // len > 0 but for rounding at the very end of the array; never divide by zero (no NaN sample).
        const double t = len > 0 ? std::clamp((target - before) / len, 0.0, 1.0) : 0.0;
        const uint32_t h = s.edges[k], u = s.T[h], w = s.T[3 * (h / 3) + (h % 3 + 1) % 3];
        for (int c = 0; c < 3; ++c) out[c] = s.X[3 * u + c] + t * (s.X[3 * w + c] - s.X[3 * u + c]);
        return;
    }
    const uint64_t j = i - plan.n_vertex - plan.n_edge;
    const double total = s.face_cum.back();
    const double target = (double(j) + rng.uniform()) / double(plan.n_face) * total;
    std::size_t t = cursor.face = upper_from(s.face_cum, cursor.face, target);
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
        // Compact leaves hold indices, not vertex copies: the callback reads the vertices itself anyway,
        // and the Dragon's BVH takes ~48 MB instead of ~86 MB (fresh pages are slow on the target VM).
        rtcSetSceneFlags(scene_, RTC_SCENE_FLAG_COMPACT);
        RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
        const std::size_t nv = s.X.size() / 3;
        float* v = static_cast<float*>(
            rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv));
        if (!v) {
            rtcReleaseGeometry(g);
            rtcReleaseScene(scene_);
            throw JobError("", "out of memory building the distance BVH");
        }
        // Embree drops triangles with non-finite corners itself, so they are never queried.
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, 3 * nv, 1u << 16),
                          [&](const tbb::blocked_range<std::size_t>& r) {
                              for (std::size_t i = r.begin(); i != r.end(); ++i) v[i] = static_cast<float>(s.X[i]);
                          });
        // The mesh's own index array, shared (no copy; only vertex buffers need padding).
        rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, s.T, 0, 3 * sizeof(uint32_t),
                                   s.nf);
        rtcSetGeometryBuildQuality(g, RTC_BUILD_QUALITY_LOW);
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

// Spatial sort key: 10 bits per axis of the normalized position (which lies in [-0.5, 0.5]: common box,
// largest extent 1), interleaved along a Morton curve. 1024 cells a side is finer than the spacing of a
// few hundred thousand samples on a surface, so consecutive samples in key order are near each other.
uint32_t spread_bits(uint32_t x) {
    x &= 0x3FF;
    x = (x | x << 16) & 0x030000FF;
    x = (x | x << 8) & 0x0300F00F;
    x = (x | x << 4) & 0x030C30C3;
    x = (x | x << 2) & 0x09249249;
    return x;
}
uint32_t morton_key(const double* p) {
    auto q = [](double x) { return uint32_t(std::clamp(x + 0.5, 0.0, 1.0) * 1023.0); };
    return spread_bits(q(p[0])) | spread_bits(q(p[1])) << 1 | spread_bits(q(p[2])) << 2;
}

// Sample indices ordered by (key, index): stable LSD radix sort of the 30-bit keys, 3 passes of 10 bits.
// Serial and a few milliseconds for a few hundred thousand samples; the order is a function of the keys.
std::vector<uint32_t> sort_by_key(const std::vector<uint32_t>& keys) {
    const std::size_t n = keys.size();
    std::vector<uint64_t> a, b;
    huge_assign(a, n, uint64_t(0));
    huge_assign(b, n, uint64_t(0));
    for (std::size_t i = 0; i < n; ++i) a[i] = uint64_t(keys[i]) << 32 | i;
    for (int shift = 32; shift < 62; shift += 10) {
        std::size_t count[1025] = {};
        for (uint64_t x : a) ++count[((x >> shift) & 0x3FF) + 1];
        for (int d = 0; d < 1024; ++d) count[d + 1] += count[d];
        for (uint64_t x : a) b[count[(x >> shift) & 0x3FF]++] = x;
        a.swap(b);
    }
    std::vector<uint32_t> order;
    huge_assign(order, n, 0u);
    for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<uint32_t>(a[i]);
    return order;
}

// Distances from the samples of `from` to the surface `to`. The samples are generated in index order
// (each one a function of its index alone), then visited along the Morton curve, so that the warm start
// (the previous sample's closest point) is tight and the BVH nodes and triangles a query touches are
// mostly still in cache from the previous one.
Side one_side(const Surface& from, const Surface& to, RTCScene scene, uint64_t samples, uint64_t seed) {
    const Plan plan = plan_samples(from, samples);
    const uint64_t n = plan.total();
    if (n == 0) return {};
    if (n >= kInvalid) throw JobError("", "too many distance samples");
    const uint64_t nchunks = (n + kChunk - 1) / kChunk;

    std::vector<double> points;
    std::vector<uint32_t> keys;
    huge_assign(points, 3 * n, 0.0);
    huge_assign(keys, n, 0u);
    tbb::parallel_for(
        tbb::blocked_range<uint64_t>(0, nchunks, 1),
        [&](const tbb::blocked_range<uint64_t>& range) {
            for (uint64_t chunk = range.begin(); chunk != range.end(); ++chunk) {
                SampleCursor cursor;
                const uint64_t end = std::min(n, (chunk + 1) * kChunk);
                for (uint64_t i = chunk * kChunk; i < end; ++i) {
                    sample_point(from, plan, i, seed, cursor, &points[3 * i]);
                    keys[i] = morton_key(&points[3 * i]);
                }
            }
        },
        tbb::simple_partitioner());
    const std::vector<uint32_t> order = sort_by_key(keys);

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
                    std::copy(&points[3ull * order[i]], &points[3ull * order[i]] + 3, q.p);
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
        RTCDevice device = rtcNewDevice("hugepages=1");
        if (!device) throw JobError("", "cannot start Embree for the distance measure");
        try {
            // The two sides are independent: side by side, one's serial stretches (Embree's setup,
            // the radix sort) overlap the other's parallel queries.
            tbb::parallel_invoke(
                [&] {
                    const Scene scene_b(device, sb);
                    ab = one_side(sa, sb, scene_b.get(), options.samples, options.seed);
                },
                [&] {
                    const Scene scene_a(device, sa);
                    ba = one_side(sb, sa, scene_a.get(), options.samples, options.seed ^ 0x5851F42D4C957F2Dull);
                });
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
