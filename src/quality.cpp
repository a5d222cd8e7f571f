// Triangle quality figures of the paper's Table 1 (section 7): smallest angle, mean smallest angle,
// share of triangles with a smallest angle under 30 degrees, and the shape quality Q of [FB97].
//
// "< 30 deg": the paper's column says "percentage of angles"; we report the percentage of triangles whose
// smallest angle is below 30 degrees (the definition in quality.hpp). Degenerate triangles (zero area or
// a non-finite corner) count as smallest angle 0, largest angle 180 and Q 0.
// Everything is computed in double on positions mapped to (p - center) / extent, so coordinates near
// 1e30 or 1e-30 neither overflow nor underflow; the area is scaled back at the end.
#include "meshcvd/quality.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include "adjacency.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = 180.0 / kPi;
constexpr double kInfD = std::numeric_limits<double>::infinity();
constexpr std::size_t kValenceBins = 21;  // 0 .. 19, and 20 meaning ">= 20"
constexpr uint32_t kChunk = 1u << 15;     // fixed chunking keeps sums identical at any thread count

struct Partial {
    double min_angle = 180, max_angle = 0, sum_min_angle = 0, q_min = 1, q_sum = 0, area = 0;
    uint64_t below_30 = 0;
};

struct Frame {
    double center[3] = {0, 0, 0};
    double scale = 1;  // positions are used as (p - center) / scale: O(1), so no overflow/underflow
};

}  // namespace

Quality measure_quality(const Mesh& mesh) { return measure_quality(mesh, QualityOptions{}); }

Quality measure_quality(const Mesh& mesh, const QualityOptions& options) {
    Quality q;
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(mesh.num_triangles());
    const float* P = mesh.positions.data();
    const uint32_t* T = mesh.triangles.data();
    q.valence_histogram.assign(kValenceBins, 0);
    for (uint32_t i = 0; i < 3 * nf; ++i)
        if (T[i] >= nv)
            throw InputError("", "vertex index " + std::to_string(T[i]) + " out of range",
                             "triangle " + std::to_string(i / 3));

    // Bounding box over all finite vertices (the convention of Metro and most tools).
    double lo[3] = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                    std::numeric_limits<double>::infinity()};
    double hi[3] = {-lo[0], -lo[1], -lo[2]};
    bool any = false;
    for (uint32_t v = 0; v < nv; ++v) {
        const float* p = P + 3 * v;
        if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))) continue;
        any = true;
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], double(p[k]));
            hi[k] = std::max(hi[k], double(p[k]));
        }
    }
    Frame f;
    if (any) {
        double ext = 0;
        for (int k = 0; k < 3; ++k) {
            q.bbox_min[k] = lo[k];
            q.bbox_max[k] = hi[k];
            f.center[k] = 0.5 * lo[k] + 0.5 * hi[k];
            ext = std::max(ext, hi[k] - lo[k]);
        }
        if (ext > 0) f.scale = ext;
        double d2 = 0;
        for (int k = 0; k < 3; ++k) d2 += ((hi[k] - lo[k]) / f.scale) * ((hi[k] - lo[k]) / f.scale);
        q.bbox_diagonal = f.scale * std::sqrt(d2);
    }
    if (nf == 0) {
        if (options.valence)
            q.valence_histogram[0] = nv;
        else
            q.valence_histogram.clear();
        return q;
    }

    const uint32_t nchunks = (nf + kChunk - 1) / kChunk;
    std::vector<Partial> parts(nchunks);
    const double kQ = 6.0 / std::sqrt(3.0);
    tbb::parallel_for(
        tbb::blocked_range<uint32_t>(0, nchunks, 1),
        [&](const tbb::blocked_range<uint32_t>& range) {
            for (uint32_t c = range.begin(); c != range.end(); ++c) {
                Partial s;
                const uint32_t t_end = std::min<uint32_t>(nf, (c + 1) * kChunk);
                for (uint32_t t = c * kChunk; t < t_end; ++t) {
                    double x[3][3];
                    bool finite = true;
                    for (int i = 0; i < 3; ++i)
                        for (int k = 0; k < 3; ++k) {
                            float pk = P[3 * T[3 * t + i] + k];
                            finite = finite && std::isfinite(pk);
                            x[i][k] = (double(pk) - f.center[k]) / f.scale;
                        }
                    double e[3][3], len[3];  // e[i]: from corner i to corner i+1
                    for (int i = 0; i < 3; ++i) {
                        for (int k = 0; k < 3; ++k) e[i][k] = x[(i + 1) % 3][k] - x[i][k];
                        len[i] = std::sqrt(e[i][0] * e[i][0] + e[i][1] * e[i][1] + e[i][2] * e[i][2]);
                    }
                    const double cx = e[0][1] * e[2][2] - e[0][2] * e[2][1];
                    const double cy = e[0][2] * e[2][0] - e[0][0] * e[2][2];
                    const double cz = e[0][0] * e[2][1] - e[0][1] * e[2][0];
                    const double area2 = std::sqrt(cx * cx + cy * cy + cz * cz);  // twice the area
                    double amin = 0, amax = 180, qt = 0;
                    if (finite && area2 > 0) {
                        // Corner i lies between e[i] (outgoing) and -e[i-1] (incoming, reversed). The
                        // cross product of the two sides at any corner has the same length, area2, so
                        // the angle there is atan2(area2, dot) and falls as the dot product grows: the
                        // smallest angle is at the largest dot, the largest at the smallest one. (Two
                        // atan2 instead of three, and the one robust formula for thin triangles.)
                        double dmin = kInfD, dmax = -kInfD;
                        for (int i = 0; i < 3; ++i) {
                            const double* prev = e[(i + 2) % 3];
                            const double d = -(e[i][0] * prev[0] + e[i][1] * prev[1] + e[i][2] * prev[2]);
                            dmin = std::min(dmin, d);
                            dmax = std::max(dmax, d);
                        }
                        amin = std::atan2(area2, dmax) * kDeg;
                        amax = std::atan2(area2, dmin) * kDeg;
                        const double half_perimeter = 0.5 * (len[0] + len[1] + len[2]);
                        const double longest = std::max({len[0], len[1], len[2]});
                        const double denom = half_perimeter * longest;
                        if (denom > 0) qt = std::min(1.0, kQ * 0.5 * area2 / denom);
                        s.area += 0.5 * area2;
                    }
                    s.min_angle = std::min(s.min_angle, amin);
                    s.max_angle = std::max(s.max_angle, amax);
                    s.sum_min_angle += amin;
                    s.below_30 += amin < 30.0;
                    s.q_min = std::min(s.q_min, qt);
                    s.q_sum += qt;
                }
                parts[c] = s;
            }
        },
        tbb::simple_partitioner());

    Partial all;
    double sum_min = 0, q_sum = 0, area = 0;
    uint64_t below = 0;
    for (const Partial& s : parts) {  // ordered reduction
        all.min_angle = std::min(all.min_angle, s.min_angle);
        all.max_angle = std::max(all.max_angle, s.max_angle);
        all.q_min = std::min(all.q_min, s.q_min);
        sum_min += s.sum_min_angle;
        q_sum += s.q_sum;
        area += s.area;
        below += s.below_30;
    }
    q.min_angle_deg = all.min_angle;
    q.max_angle_deg = all.max_angle;
    q.avg_min_angle_deg = sum_min / nf;
    q.pct_min_angle_below_30 = 100.0 * double(below) / nf;
    q.q_min = all.q_min;
    q.q_avg = q_sum / nf;
    // Area in the original units; scale^2 cannot overflow a double for float coordinates.
    q.area = area * f.scale * f.scale;
    if (!std::isfinite(q.area)) q.area = std::numeric_limits<double>::max();

    if (!options.valence) {
        q.valence_histogram.clear();
        return q;
    }
    // Valence = number of distinct neighbours, from the vertex -> triangles lists, in fixed chunks.
    std::vector<uint32_t> vt_off, vt_tris;
    build_vertex_triangles(mesh, vt_off, vt_tris);
    constexpr uint32_t kVertexChunk = 1u << 13;
    const uint32_t nvc = (nv + kVertexChunk - 1) / kVertexChunk;
    std::vector<std::array<uint64_t, kValenceBins>> hist(nvc);
    tbb::parallel_for(
        tbb::blocked_range<uint32_t>(0, nvc, 1),
        [&](const tbb::blocked_range<uint32_t>& range) {
            std::vector<uint32_t> nb;
            for (uint32_t c = range.begin(); c != range.end(); ++c) {
                hist[c].fill(0);
                const uint32_t v_end = std::min(nv, (c + 1) * kVertexChunk);
                for (uint32_t v = c * kVertexChunk; v < v_end; ++v) {
                    nb.clear();
                    for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                        for (int k = 0; k < 3; ++k) {
                            const uint32_t w = T[3ull * vt_tris[i] + k];
                            if (w != v) nb.push_back(w);
                        }
                    std::sort(nb.begin(), nb.end());
                    const std::size_t valence = std::unique(nb.begin(), nb.end()) - nb.begin();
                    ++hist[c][std::min(valence, kValenceBins - 1)];
                }
            }
        },
        tbb::simple_partitioner());
    for (const auto& h : hist)
        for (std::size_t k = 0; k < kValenceBins; ++k) q.valence_histogram[k] += h[k];
    return q;
}

}  // namespace meshcvd
