#include "boundary_placement.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <utility>

namespace meshcvd {

std::vector<uint32_t> boundary_half_edge_list(const Adjacency& adj) {
    std::vector<uint32_t> out;
    for (uint32_t e = 0; e < adj.num_edges; ++e) {
        if (adj.edge_degree(e) != 1) continue;
        const uint32_t t = adj.et_tris[adj.et_offsets[e]];
        for (uint32_t i = 0; i < 3; ++i)
            if (adj.tri_edges[3 * t + i] == e) {
                out.push_back(3 * t + i);
                break;
            }
    }
    std::sort(out.begin(), out.end());
    return out;
}

namespace {

// A boundary turn sharper than 60 degrees (the feature angle improve uses for creases) is a corner.
constexpr double kCornerCos = 0.5;
// Smallest angle (degrees) a boundary move may leave in a triangle at the moved vertex.
constexpr double kFlatDeg = 3.0;

// Vertices of the coarse mesh on an edge of one triangle.
std::vector<uint8_t> boundary_vertices(const Mesh& m) {
    const Adjacency adj = build_adjacency(m);
    std::vector<uint8_t> on(m.num_vertices(), 0);
    for (uint32_t e = 0; e < adj.num_edges; ++e)
        if (adj.edge_degree(e) == 1) on[adj.edge_verts[2 * e]] = on[adj.edge_verts[2 * e + 1]] = 1;
    return on;
}

}  // namespace

uint32_t place_boundary_vertices(const Mesh& input, ItemKind kind, const std::vector<uint32_t>& cluster_of_item,
                                 const std::vector<uint32_t>& boundary, const Mesh& coarse,
                                 std::vector<float>& positions) {
    if (boundary.empty()) return 0;
    const uint32_t num_clusters = coarse.num_vertices();
    assert(positions.size() == 3 * size_t(num_clusters));
    const std::vector<uint8_t> on_boundary = boundary_vertices(coarse);
    const std::vector<float> before = positions;
    const uint32_t* T = input.triangles.data();
    const float* P = input.positions.data();
    auto from = [&](uint32_t h) { return T[h]; };
    auto to = [&](uint32_t h) { return T[h - h % 3 + (h % 3 + 1) % 3]; };
    auto label_of = [&](uint32_t item) { return item < cluster_of_item.size() ? cluster_of_item[item] : kInvalid; };

    // Outgoing boundary half-edge of each boundary vertex (one on the manifold meshes clean makes; if a
    // vertex had more, the walk below just takes the first and every half-edge still joins one loop).
    std::vector<std::pair<uint32_t, uint32_t>> by_start;
    by_start.reserve(boundary.size());
    for (uint32_t h : boundary) by_start.emplace_back(from(h), h);
    std::sort(by_start.begin(), by_start.end());
    auto next_of = [&](uint32_t h) -> uint32_t {
        auto it = std::lower_bound(by_start.begin(), by_start.end(), std::make_pair(to(h), 0u));
        return it != by_start.end() && it->first == to(h) ? it->second : kInvalid;
    };

    // One boundary loop as segments: a whole edge (triangle items) or each half of one (vertex items),
    // with the cluster it belongs to.
    struct Segment {
        double a[3], b[3], length;
        uint32_t label;
    };
    std::vector<Segment> loop;
    std::vector<double> best_length(num_clusters, 0.0);
    std::vector<uint8_t> used(boundary.size(), 0);
    auto index_of = [&](uint32_t h) {
        return static_cast<size_t>(std::lower_bound(boundary.begin(), boundary.end(), h) - boundary.begin());
    };
    uint32_t moved = 0;
    std::vector<uint8_t> placed(num_clusters, 0);
    for (size_t s = 0; s < boundary.size(); ++s) {
        if (used[s]) continue;
        loop.clear();
        for (uint32_t h = boundary[s]; h != kInvalid;) {
            const size_t q = index_of(h);
            if (q >= boundary.size() || boundary[q] != h || used[q]) break;
            used[q] = 1;
            const float* pa = P + 3 * size_t(from(h));
            const float* pb = P + 3 * size_t(to(h));
            Segment g;
            for (int k = 0; k < 3; ++k) g.a[k] = pa[k], g.b[k] = pb[k];
            if (kind == ItemKind::triangles) {
                g.label = label_of(h / 3);
                loop.push_back(g);
            } else {
                Segment g2 = g;
                for (int k = 0; k < 3; ++k) g.b[k] = g2.a[k] = 0.5 * (double(pa[k]) + pb[k]);
                g.label = label_of(from(h));
                g2.label = label_of(to(h));
                loop.push_back(g);
                loop.push_back(g2);
            }
            h = next_of(h);
        }
        for (Segment& g : loop)
            g.length = std::sqrt((g.b[0] - g.a[0]) * (g.b[0] - g.a[0]) + (g.b[1] - g.a[1]) * (g.b[1] - g.a[1]) +
                                 (g.b[2] - g.a[2]) * (g.b[2] - g.a[2]));
        const size_t m = loop.size();
        // Runs of one label, cyclically: start at a label change (a loop of one cluster has no place that
        // is better than another: left as placed).
        size_t start = m;
        for (size_t i = 0; i < m && start == m; ++i)
            if (loop[i].label != loop[(i + m - 1) % m].label) start = i;
        if (start == m) continue;
        for (size_t i = 0; i < m;) {
            const uint32_t c = loop[(start + i) % m].label;
            size_t j = i;
            double len = 0;
            while (j < m && loop[(start + j) % m].label == c) len += loop[(start + j++) % m].length;
            if (c != kInvalid && c < num_clusters && on_boundary[c] && (!placed[c] || len > best_length[c])) {
                // A corner of the loop inside the run (the sharpest turn by more than kCornerCos) keeps
                // its vertex, as the quadric keeps creases inside; else the point half-way along.
                size_t corner = m;
                double corner_cos = kCornerCos;
                for (size_t q = i; q + 1 < j; ++q) {
                    const Segment& g = loop[(start + q) % m];
                    const Segment& h = loop[(start + q + 1) % m];
                    if (g.length <= 0 || h.length <= 0) continue;
                    double dot = 0;
                    for (int k = 0; k < 3; ++k) dot += (g.b[k] - g.a[k]) * (h.b[k] - h.a[k]);
                    const double cosine = dot / (g.length * h.length);
                    if (cosine < corner_cos) corner_cos = cosine, corner = q;
                }
                double rest = 0.5 * len;
                size_t q = i;
                while (q + 1 < j && rest > loop[(start + q) % m].length) rest -= loop[(start + q++) % m].length;
                const Segment& g = loop[(start + (corner < m ? corner : q)) % m];
                const double f = corner < m ? 1.0 : g.length > 0 ? std::min(1.0, rest / g.length) : 0.0;
                for (int k = 0; k < 3; ++k)
                    positions[3 * size_t(c) + k] = static_cast<float>(g.a[k] + f * (g.b[k] - g.a[k]));
                moved += !placed[c];
                placed[c] = 1;
                best_length[c] = len;
            }
            i = j;
        }
    }
    // Coarse boundary vertices with no run: to the nearest input boundary vertex among their items'.
    bool any = false;
    for (uint32_t c = 0; c < num_clusters && !any; ++c) any = on_boundary[c] && !placed[c];
    if (any) {
        std::vector<double> best(num_clusters, HUGE_VAL);
        std::vector<uint32_t> best_vertex(num_clusters, kInvalid);
        auto consider = [&](uint32_t c, uint32_t v) {
            if (c >= num_clusters || !on_boundary[c] || placed[c]) return;
            auto it = std::lower_bound(by_start.begin(), by_start.end(), std::make_pair(v, 0u));
            if (it == by_start.end() || it->first != v) return;
            double d = 0;
            for (int k = 0; k < 3; ++k) {
                const double x = double(P[3 * size_t(v) + k]) - positions[3 * size_t(c) + k];
                d += x * x;
            }
            if (d < best[c] || (d == best[c] && v < best_vertex[c])) best[c] = d, best_vertex[c] = v;
        };
        if (kind == ItemKind::triangles) {
            for (size_t t = 0; t < input.num_triangles(); ++t) {
                const uint32_t c = label_of(static_cast<uint32_t>(t));
                for (int k = 0; k < 3; ++k) consider(c, T[3 * t + k]);
            }
        } else {
            for (const auto& sv : by_start) consider(label_of(sv.first), sv.first);
        }
        for (uint32_t c = 0; c < num_clusters; ++c)
            if (best_vertex[c] != kInvalid) {
                for (int k = 0; k < 3; ++k) positions[3 * size_t(c) + k] = P[3 * size_t(best_vertex[c]) + k];
                placed[c] = 1;
                ++moved;
            }
    }

    // A moved vertex that leaves one of its triangles flatter than kFlatDeg (three vertices on one
    // straight stretch of boundary: an ear of a small component, or a vertex between two runs) goes back
    // where placement put it: a near-degenerate triangle is worse than a vertex off the boundary, and
    // improve's smoothing cannot open it (boundary vertices stay or slide along the boundary). In
    // cluster order, each test against the positions as they are then: one fixed result.
    std::vector<uint32_t> vt_off, vt;
    build_vertex_triangles(coarse, vt_off, vt);
    auto min_angle_cos = [&](uint32_t t) {  // cosine of the smallest angle of coarse triangle t
        const float* p[3];
        for (int k = 0; k < 3; ++k) p[k] = &positions[3 * size_t(coarse.triangles[3 * size_t(t) + k])];
        double worst = -1;
        for (int k = 0; k < 3; ++k) {
            double u[3], w[3], uu = 0, ww = 0, uw = 0;
            for (int d = 0; d < 3; ++d) {
                u[d] = double(p[(k + 1) % 3][d]) - p[k][d], w[d] = double(p[(k + 2) % 3][d]) - p[k][d];
                uu += u[d] * u[d], ww += w[d] * w[d], uw += u[d] * w[d];
            }
            worst = std::max(worst, uu > 0 && ww > 0 ? uw / std::sqrt(uu * ww) : 1.0);
        }
        return worst;
    };
    const double flat_cos = std::cos(kFlatDeg * 3.14159265358979323846 / 180.0);
    for (uint32_t c = 0; c < num_clusters; ++c) {
        if (!placed[c]) continue;
        bool flat = false;
        for (uint32_t i = vt_off[c]; i < vt_off[c + 1] && !flat; ++i) flat = min_angle_cos(vt[i]) > flat_cos;
        if (!flat) continue;
        for (int k = 0; k < 3; ++k) positions[3 * size_t(c) + k] = before[3 * size_t(c) + k];
        --moved;
    }
    return moved;
}

}  // namespace meshcvd
