#include "boundary_placement.hpp"

#include <algorithm>
#include <array>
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

namespace {

// Fractions of the way towards the farthest point tried for a neighbour's move.
constexpr double kCoverSteps[] = {0.25, 0.5, 0.75, 1.0};
// A move may not leave a triangle of the moved vertex's ring under min(its ring's old smallest angle,
// this), in degrees.
constexpr double kCoverAngleDeg = 25.0;

double dist2(const double a[3], const double b[3]) {
    double d = 0;
    for (int k = 0; k < 3; ++k) d += (a[k] - b[k]) * (a[k] - b[k]);
    return d;
}

}  // namespace

uint32_t cover_boundary_clusters(const Mesh& input, ItemKind kind, const std::vector<uint32_t>& cluster_of_item,
                                 const ClosestPointIndex& input_index, Mesh& coarse) {
    const uint32_t n = coarse.num_vertices();
    const std::vector<uint8_t> on_boundary = boundary_vertices(coarse);
    if (std::find(on_boundary.begin(), on_boundary.end(), uint8_t(1)) == on_boundary.end()) return 0;
    std::vector<uint32_t> vt_off, vt;
    build_vertex_triangles(coarse, vt_off, vt);
    const uint32_t* T = coarse.triangles.data();
    float* X = coarse.positions.data();
    auto ring = [&](uint32_t v, std::vector<uint32_t>& out) {
        out.clear();
        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
            for (int k = 0; k < 3; ++k)
                if (T[3 * size_t(vt[i]) + k] != v) out.push_back(T[3 * size_t(vt[i]) + k]);
        std::sort(out.begin(), out.end());
        out.erase(std::unique(out.begin(), out.end()), out.end());
    };
    // v and its ring, sorted.
    auto star = [&](uint32_t v, std::vector<uint32_t>& out) {
        ring(v, out);
        out.insert(std::lower_bound(out.begin(), out.end(), v), v);
    };

    // The input points of every cluster (CSR): each input vertex once, in the cluster of its first
    // item (a vertex item's own; a triangle's in index order). A vertex at a cluster's border is
    // tested against its neighbours' triangles too (below), so which one it goes to matters little.
    std::vector<uint32_t> r1;
    auto label_of = [&](size_t item) { return item < cluster_of_item.size() ? cluster_of_item[item] : kInvalid; };
    std::vector<uint32_t> owner(input.num_vertices(), kInvalid);
    if (kind == ItemKind::triangles) {
        for (size_t t = 0; t < input.num_triangles(); ++t) {
            const uint32_t c = label_of(t);
            if (c >= n) continue;
            for (int k = 0; k < 3; ++k) {
                uint32_t& o = owner[input.triangles[3 * t + k]];
                if (o == kInvalid) o = c;
            }
        }
    } else {
        for (size_t v = 0; v < owner.size(); ++v) {
            const uint32_t c = label_of(v);
            if (c < n) owner[v] = c;
        }
    }
    std::vector<uint32_t> pt_off(n + 1, 0), pts;
    for (uint32_t c : owner)
        if (c != kInvalid) ++pt_off[c + 1];
    for (uint32_t c = 0; c < n; ++c) pt_off[c + 1] += pt_off[c];
    pts.resize(pt_off[n]);
    {
        std::vector<uint32_t> fill(pt_off.begin(), pt_off.end() - 1);
        for (size_t v = 0; v < owner.size(); ++v)
            if (owner[v] != kInvalid) pts[fill[owner[v]]++] = static_cast<uint32_t>(v);
    }
    std::vector<uint32_t>().swap(owner);

    auto corner = [&](uint32_t v, double out[3]) {
        for (int k = 0; k < 3; ++k) out[k] = X[3 * size_t(v) + k];
    };
    // Triangles around the vertices in `vs` (sorted, no repeats).
    auto fans = [&](const std::vector<uint32_t>& vs, std::vector<uint32_t>& out) {
        out.clear();
        for (uint32_t v : vs) out.insert(out.end(), vt.begin() + vt_off[v], vt.begin() + vt_off[v + 1]);
        std::sort(out.begin(), out.end());
        out.erase(std::unique(out.begin(), out.end()), out.end());
    };
    // Farthest point of cluster c from the triangles `tris` if farther than sqrt(floor): squared
    // distance (else floor), and the point's index. c's own triangles are tried first: a point
    // stops at the first triangle nearer than the farthest so far (most stop at the first).
    auto farthest = [&](uint32_t c, const std::vector<uint32_t>& tris, uint32_t* which, double floor) {
        double worst = floor;
        auto d2 = [&](const double p[3], uint32_t t) {
            double a[3], b[3], cc[3], q[3];
            corner(T[3 * size_t(t)], a), corner(T[3 * size_t(t) + 1], b), corner(T[3 * size_t(t) + 2], cc);
            return closest_point_on_triangle(p, a, b, cc, q);
        };
        for (uint32_t i = pt_off[c]; i < pt_off[c + 1]; ++i) {
            double p[3], best = HUGE_VAL;
            for (int k = 0; k < 3; ++k) p[k] = input.positions[3 * size_t(pts[i]) + k];
            for (uint32_t j = vt_off[c]; j < vt_off[c + 1] && best > worst; ++j) best = std::min(best, d2(p, vt[j]));
            for (size_t j = 0; j < tris.size() && best > worst; ++j) best = std::min(best, d2(p, tris[j]));
            if (best > worst) {
                worst = best;
                if (which) *which = pts[i];
            }
        }
        return worst;
    };
    auto tri_normal = [&](uint32_t t, double nn[3]) {
        double a[3], b[3], c[3];
        corner(T[3 * size_t(t)], a), corner(T[3 * size_t(t) + 1], b), corner(T[3 * size_t(t) + 2], c);
        const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        nn[0] = u[1] * w[2] - u[2] * w[1], nn[1] = u[2] * w[0] - u[0] * w[2], nn[2] = u[0] * w[1] - u[1] * w[0];
    };
    auto min_sine = [&](uint32_t t) {  // sine of the smallest angle of coarse triangle t
        double p[3][3];
        for (int k = 0; k < 3; ++k) corner(T[3 * size_t(t) + k], p[k]);
        double nn[3];
        tri_normal(t, nn);
        const double a2 = std::sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]);
        double s = 1;
        for (int k = 0; k < 3; ++k) {
            const double l1 = std::sqrt(dist2(p[k], p[(k + 1) % 3])), l2 = std::sqrt(dist2(p[k], p[(k + 2) % 3]));
            s = std::min(s, l1 > 0 && l2 > 0 ? a2 / (l1 * l2) : 0.0);
        }
        return s;
    };
    const double angle_sine = std::sin(kCoverAngleDeg * 3.14159265358979323846 / 180.0);
    std::vector<uint32_t> fc, set_u, fu;

    // The farthest distance of an interior cluster's points from the triangles around it and its
    // neighbours: the Hausdorff distance the interior already has, so the bar for the boundary ones
    // (a move that brings a rim cluster below it would gain nothing more and cost angles). Only
    // needed up to the boundary clusters' farthest: the scan stops there.
    auto around = [&](uint32_t c, std::vector<uint32_t>& tris) {
        star(c, r1);
        fans(r1, tris);
    };
    double rim = 0;
    for (uint32_t c = 0; c < n; ++c)
        if (on_boundary[c]) around(c, fc), rim = std::max(rim, farthest(c, fc, nullptr, rim));
    double interior = 0;
    for (uint32_t c = 0; c < n && interior < rim; ++c)
        if (!on_boundary[c]) around(c, fc), interior = std::max(interior, farthest(c, fc, nullptr, interior));
    if (!(rim > interior)) return 0;
    uint32_t moved = 0;
    std::vector<double> normals;
    for (uint32_t c = 0; c < n; ++c) {
        if (!on_boundary[c] || pt_off[c] == pt_off[c + 1]) continue;
        around(c, fc);  // r1: c and its ring
        if (r1.size() < 2) continue;
        uint32_t far_point = kInvalid;
        const double d_c = farthest(c, fc, &far_point, 0.0);
        if (!(d_c > interior) || far_point == kInvalid) continue;
        double f[3];
        for (int k = 0; k < 3; ++k) f[k] = input.positions[3 * size_t(far_point) + k];

        // The best move of an interior neighbour: lexicographically the farthest distance over the
        // clusters of it, its ring and c (never higher than before), then c's own.
        uint32_t best_u = kInvalid;
        double best_x[3] = {0, 0, 0}, best_max = HUGE_VAL, best_score = 0;
        for (uint32_t u : r1) {
            if (on_boundary[u]) continue;  // c among them
            star(u, set_u);
            if (!std::binary_search(set_u.begin(), set_u.end(), c)) continue;
            fans(set_u, fu);
            const double dc_before = farthest(c, fu, nullptr, 0.0);
            // The other clusters around u may not end farther than they were or than the interior.
            double before = interior;
            for (uint32_t s : set_u)
                if (s != c) before = std::max(before, farthest(s, fu, nullptr, 0.0));
            // Nor may u's triangles end farther from the input (their centroids) than they were or than
            // the interior's points are from the output: the other side of the distance.
            auto off_input = [&]() {
                double worst = 0;
                for (uint32_t i = vt_off[u]; i < vt_off[u + 1]; ++i) {
                    double g[3] = {0, 0, 0};
                    for (int k = 0; k < 3; ++k)
                        for (int d = 0; d < 3; ++d) g[d] += X[3 * size_t(T[3 * size_t(vt[i]) + k]) + d] / 3.0;
                    const ClosestPointIndex::HitD h = input_index.closest(g);
                    worst = std::max(worst, h.triangle == kInvalid ? HUGE_VAL : h.distance2);
                }
                return worst;
            };
            const double off_before = std::max(off_input(), interior);
            double floor_sine = 1;
            normals.clear();
            for (uint32_t i = vt_off[u]; i < vt_off[u + 1]; ++i) {
                floor_sine = std::min(floor_sine, min_sine(vt[i]));
                double nn[3];
                tri_normal(vt[i], nn);
                normals.insert(normals.end(), nn, nn + 3);
            }
            floor_sine = std::min(floor_sine, angle_sine);
            double pu[3];
            corner(u, pu);
            for (double step : kCoverSteps) {
                double x[3];
                for (int k = 0; k < 3; ++k) x[k] = pu[k] + step * (f[k] - pu[k]);
                const ClosestPointIndex::HitD h = input_index.closest(x);
                if (h.triangle == kInvalid) continue;
                for (int k = 0; k < 3; ++k) X[3 * size_t(u) + k] = static_cast<float>(h.point[k]);
                bool ok = true;
                double score = 0;  // the ring's summed smallest-angle sines
                for (uint32_t i = vt_off[u]; i < vt_off[u + 1] && ok; ++i) {
                    double nn[3];
                    tri_normal(vt[i], nn);
                    const double* o = &normals[3 * size_t(i - vt_off[u])];
                    const double d = nn[0] * o[0] + nn[1] * o[1] + nn[2] * o[2];
                    const double l = std::sqrt((nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]) *
                                               (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]));
                    const double sine = min_sine(vt[i]);
                    ok = d > 0.5 * l && sine >= floor_sine;
                    score += sine;
                }
                if (ok) ok = off_input() <= off_before;
                if (ok) {
                    double after = 0;
                    for (uint32_t s : set_u)
                        if (s != c) after = std::max(after, farthest(s, fu, nullptr, 0.0));
                    const double dc_after = farthest(c, fu, nullptr, 0.0);
                    // Lowest c's distance down to the interior's, then the best angles.
                    const double reach = std::max(dc_after, interior);
                    if (after <= before && dc_after < 0.96 * dc_before &&
                        (reach < best_max || (reach == best_max && score > best_score))) {
                        best_u = u, best_max = reach, best_score = score;
                        for (int k = 0; k < 3; ++k) best_x[k] = h.point[k];
                    }
                }
                for (int k = 0; k < 3; ++k) X[3 * size_t(u) + k] = static_cast<float>(pu[k]);
            }
        }
        if (best_u == kInvalid) continue;
        for (int k = 0; k < 3; ++k) X[3 * size_t(best_u) + k] = static_cast<float>(best_x[k]);
        ++moved;
    }
    return moved;
}

}  // namespace meshcvd

namespace meshcvd {

namespace {

// The input's boundary loops, each as its chain of vertices in the order of its half-edges, with the
// running arc length.
struct InputLoops {
    std::vector<size_t> off{0};  // loop l: points off[l] .. off[l + 1] (the first again at the end)
    std::vector<double> p;       // 3 per point
    std::vector<double> cum;     // per point: arc length from the loop's first point

    uint32_t count() const { return static_cast<uint32_t>(off.size() - 1); }
    double length(uint32_t l) const { return cum[off[l + 1] - 1]; }
    // Arc length u of loop l taken into [0, length).
    double wrap(uint32_t l, double u) const {
        const double len = length(l);
        u = std::fmod(u, len);
        return u < 0 ? u + len : u;
    }
    void point(uint32_t l, double u, double out[3]) const {
        u = wrap(l, u);
        const double* c = cum.data() + off[l];
        const size_t m = off[l + 1] - off[l] - 1;  // segments
        size_t i = static_cast<size_t>(std::upper_bound(c, c + m + 1, u) - c);
        i = i == 0 ? 0 : std::min(m - 1, i - 1);
        const double sl = c[i + 1] - c[i];
        const double f = sl > 0 ? std::min(1.0, std::max(0.0, (u - c[i]) / sl)) : 0.0;
        const double* a = &p[3 * (off[l] + i)];
        for (int k = 0; k < 3; ++k) out[k] = a[k] + f * (a[3 + k] - a[k]);
    }
    // (input triangle, first point of a segment on one of its edges), sorted: locate()'s map.
    std::vector<std::pair<uint32_t, uint32_t>> segment_of;

    // The loop, arc length and squared distance of the boundary point nearest to x, if one is within
    // radius (else d2 = HUGE_VAL), found with the index (built over the same input).
    void locate(const ClosestPointIndex& index, const double x[3], double radius, uint32_t* loop, double* arc,
                double* d2) const {
        *d2 = HUGE_VAL;
        const ClosestPointIndex::HitD h = index.closest_on_boundary(x, radius);
        if (h.triangle == kInvalid) return;
        auto it = std::lower_bound(segment_of.begin(), segment_of.end(), std::make_pair(h.triangle, 0u));
        for (; it != segment_of.end() && it->first == h.triangle; ++it) {
            const size_t i = it->second;
            const double* a = &p[3 * i];
            double d[3], e[3], dd = 0, de = 0;
            for (int k = 0; k < 3; ++k) d[k] = a[3 + k] - a[k], e[k] = x[k] - a[k];
            for (int k = 0; k < 3; ++k) dd += d[k] * d[k], de += d[k] * e[k];
            const double f = dd > 0 ? std::min(1.0, std::max(0.0, de / dd)) : 0.0;
            double r = 0;
            for (int k = 0; k < 3; ++k) r += (e[k] - f * d[k]) * (e[k] - f * d[k]);
            if (r < *d2) {
                *d2 = r;
                *loop = static_cast<uint32_t>(std::upper_bound(off.begin(), off.end(), i) - off.begin() - 1);
                *arc = cum[i] + f * (cum[i + 1] - cum[i]);
            }
        }
    }
    // Largest distance from the loop's points strictly between arc lengths u0 < u1 (unwrapped, u1 - u0
    // under the length) to the chord from x0 to x1: how far the coarse edge cuts the input's boundary.
    double deviation(uint32_t l, double u0, double u1, const double x0[3], const double x1[3]) const {
        const double len = length(l);
        const size_t first = off[l], m = off[l + 1] - off[l] - 1;
        double d[3], dd = 0;
        for (int k = 0; k < 3; ++k) d[k] = x1[k] - x0[k], dd += d[k] * d[k];
        double worst = 0;
        // Points i with arc in (u0, u1) (u0 may be below 0 and u1 over the length, by less than a turn):
        // for each turn, the run of arcs in (u0 - turn, u1 - turn), found by bisection.
        const double* c = cum.data() + first;
        for (int turn = -1; turn < 2; ++turn)
            for (size_t i = static_cast<size_t>(std::upper_bound(c, c + m, u0 - turn * len) - c);
                 i < m && c[i] + turn * len < u1; ++i) {
                const double* q = &p[3 * (first + i)];
                double e[3], de = 0;
                for (int k = 0; k < 3; ++k) e[k] = q[k] - x0[k], de += d[k] * e[k];
                const double f = dd > 0 ? std::min(1.0, std::max(0.0, de / dd)) : 0.0;
                double r = 0;
                for (int k = 0; k < 3; ++k) r += (e[k] - f * d[k]) * (e[k] - f * d[k]);
                worst = std::max(worst, r);
            }
        return std::sqrt(worst);
    }
};

InputLoops input_loops(const Mesh& input, const std::vector<uint32_t>& boundary) {
    const uint32_t* T = input.triangles.data();
    auto from = [&](uint32_t h) { return T[h]; };
    auto to = [&](uint32_t h) { return T[h - h % 3 + (h % 3 + 1) % 3]; };
    std::vector<std::pair<uint32_t, uint32_t>> by_start;
    by_start.reserve(boundary.size());
    for (uint32_t h : boundary) by_start.emplace_back(from(h), h);
    std::sort(by_start.begin(), by_start.end());
    std::vector<uint8_t> used(boundary.size(), 0);
    InputLoops out;
    auto push = [&](uint32_t v) {
        for (int k = 0; k < 3; ++k) out.p.push_back(input.positions[3 * size_t(v) + k]);
        double step = 0;
        if (out.cum.size() > out.off.back()) {
            const double* a = &out.p[out.p.size() - 6];
            for (int k = 0; k < 3; ++k) step += (a[3 + k] - a[k]) * (a[3 + k] - a[k]);
            step = std::sqrt(step);
        }
        out.cum.push_back(out.cum.size() > out.off.back() ? out.cum.back() + step : 0.0);
    };
    for (size_t s = 0; s < boundary.size(); ++s) {
        if (used[s]) continue;
        const size_t mark = out.cum.size(), mark_segments = out.segment_of.size();
        push(from(boundary[s]));
        bool closed = false;
        for (uint32_t h = boundary[s];;) {
            const size_t q =
                static_cast<size_t>(std::lower_bound(boundary.begin(), boundary.end(), h) - boundary.begin());
            if (q >= boundary.size() || boundary[q] != h || used[q]) break;
            used[q] = 1;
            out.segment_of.emplace_back(h / 3, static_cast<uint32_t>(out.cum.size() - 1));
            push(to(h));
            auto it = std::lower_bound(by_start.begin(), by_start.end(), std::make_pair(to(h), 0u));
            if (it == by_start.end() || it->first != to(h)) break;
            if (it->second == boundary[s]) {
                closed = true;
                break;
            }
            h = it->second;
        }
        // Only closed simple loops of 3 edges or more (the manifold meshes clean makes have no other).
        if (!closed || out.cum.size() - mark < 4 || !(out.cum.back() > 0)) {
            out.p.resize(3 * mark);
            out.cum.resize(mark);
            out.segment_of.resize(mark_segments);
            continue;
        }
        out.off.push_back(out.cum.size());
    }
    std::sort(out.segment_of.begin(), out.segment_of.end());
    return out;
}

}  // namespace

uint32_t slide_rim_vertices(const Mesh& input, const std::vector<uint32_t>& boundary,
                            const ClosestPointIndex& input_index, Mesh& coarse, const RimSlideOptions& opt) {
    if (boundary.empty() || opt.rounds == 0) return 0;
    const uint32_t nv = coarse.num_vertices();
    const uint32_t* T = coarse.triangles.data();
    float* X = coarse.positions.data();
    // Each coarse boundary vertex's boundary neighbours: `prev` ends the boundary half-edge into it,
    // `next` the one out of it (kInvalid where a vertex has not exactly one of each).
    const Adjacency adj = build_adjacency(coarse);
    const std::vector<uint32_t> half = boundary_half_edge_list(adj);
    if (half.empty()) return 0;
    std::vector<uint32_t> prev(nv, kInvalid), next(nv, kInvalid);
    std::vector<uint8_t> outs(nv, 0), ins(nv, 0);
    for (uint32_t h : half) {
        const uint32_t a = T[h], b = T[h - h % 3 + (h % 3 + 1) % 3];
        next[a] = b, prev[b] = a;
        ++outs[a], ++ins[b];
    }
    const InputLoops loops = input_loops(input, boundary);
    if (loops.count() == 0) return 0;
    std::vector<uint32_t> vt_off, vt;
    build_vertex_triangles(coarse, vt_off, vt);
    auto corner = [&](uint32_t v, double out[3]) {
        for (int k = 0; k < 3; ++k) out[k] = X[3 * size_t(v) + k];
    };
    // Sine of the smallest angle of triangle t with vertex v at x; its (unnormalized) normal in nn.
    auto tri_sine = [&](uint32_t t, uint32_t v, const double x[3], double nn[3]) {
        double p[3][3];
        for (int k = 0; k < 3; ++k) {
            const uint32_t w = T[3 * size_t(t) + k];
            if (w == v)
                for (int d = 0; d < 3; ++d) p[k][d] = x[d];
            else
                corner(w, p[k]);
        }
        double u[3], w[3];
        for (int d = 0; d < 3; ++d) u[d] = p[1][d] - p[0][d], w[d] = p[2][d] - p[0][d];
        nn[0] = u[1] * w[2] - u[2] * w[1], nn[1] = u[2] * w[0] - u[0] * w[2],
        nn[2] = u[0] * w[1] - u[1] * w[0];
        const double a2 = std::sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]);
        double s = 1;
        for (int k = 0; k < 3; ++k) {
            double l1 = 0, l2 = 0;
            for (int d = 0; d < 3; ++d) {
                l1 += (p[(k + 1) % 3][d] - p[k][d]) * (p[(k + 1) % 3][d] - p[k][d]);
                l2 += (p[(k + 2) % 3][d] - p[k][d]) * (p[(k + 2) % 3][d] - p[k][d]);
            }
            s = std::min(s, l1 > 0 && l2 > 0 ? a2 / std::sqrt(l1 * l2) : 0.0);
        }
        return s;
    };
    const double thr = std::sin(opt.angle_deg * 3.14159265358979323846 / 180.0);
    const double reliable = std::sin(10.0 * 3.14159265358979323846 / 180.0);
    std::vector<double> n0;  // the ring's normals before a move
    std::vector<double> s0;  // and their smallest-angle sines
    std::vector<std::pair<double, uint32_t>> order;
    uint32_t moved = 0;
    for (uint32_t round = 0; round < opt.rounds; ++round) {
        // The rim vertices at a poor triangle, worst first (ties: lower index): one fixed order.
        order.clear();
        for (uint32_t v = 0; v < nv; ++v) {
            if (outs[v] != 1 || ins[v] != 1 || prev[v] == next[v]) continue;
            double worst = 1, x[3], nn[3];
            corner(v, x);
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                worst = std::min(worst, tri_sine(vt[i], v, x, nn));
            if (worst < thr) order.emplace_back(worst, v);
        }
        std::sort(order.begin(), order.end());
        uint32_t moved_now = 0;
        for (const auto& entry : order) {
            // Plain locals, not a structured binding: C++17 lambdas below cannot capture one (clang).
            const double worst0 = entry.first;
            const uint32_t v = entry.second;
            double xv[3], xp[3], xn[3];
            corner(v, xv), corner(prev[v], xp), corner(next[v], xn);
            double lp2 = 0, ln2 = 0;
            for (int k = 0; k < 3; ++k)
                lp2 += (xv[k] - xp[k]) * (xv[k] - xp[k]), ln2 += (xn[k] - xv[k]) * (xn[k] - xv[k]);
            const double edge = 0.5 * (std::sqrt(lp2) + std::sqrt(ln2));
            if (!(edge > 0)) continue;
            uint32_t lv = 0, lp = 0, ln = 0;
            double av = 0, ap = 0, an = 0, dv = HUGE_VAL, dp = HUGE_VAL, dn = HUGE_VAL;
            loops.locate(input_index, xv, 1e-2 * edge, &lv, &av, &dv);
            loops.locate(input_index, xp, 1e-2 * edge, &lp, &ap, &dp);
            loops.locate(input_index, xn, 1e-2 * edge, &ln, &an, &dn);
            // All three on one loop, on it (improve put them there), in the loop's direction.
            const double on = 1e-6 * edge * edge;
            if (lv != lp || lv != ln || !(dv <= on) || !(dp <= on) || !(dn <= on) || !(edge > 0)) continue;
            const double len = loops.length(lv);
            const double gp = loops.wrap(lv, av - ap), gn = loops.wrap(lv, an - av);
            if (!(gp > 0) || !(gn > 0) || !(gp + gn < len)) continue;
            // A corner of the input's loop (it turns by more than 60 degrees, kCornerCos, between the
            // points a quarter of a rim edge before and after) is a feature: held, as
            // placement and improve hold it. A scan's ragged hole turns that much only from one input
            // edge to the next, far below this scale.
            {
                const double q = std::min(0.25 * edge, 0.45 * std::min(gp, gn));
                double c0[3], c1[3], c2[3], dot = 0, l0 = 0, l1 = 0;
                loops.point(lv, av - q, c0), loops.point(lv, av, c1), loops.point(lv, av + q, c2);
                for (int k = 0; k < 3; ++k) {
                    const double e0 = c1[k] - c0[k], e1 = c2[k] - c1[k];
                    dot += e0 * e1, l0 += e0 * e0, l1 += e1 * e1;
                }
                if (!(dot > kCornerCos * std::sqrt(l0 * l1))) continue;
            }
            // The window: short of each neighbour, and at most a fraction of the local edge length.
            const double lo = -std::min(opt.reach * edge, 0.45 * gp),
                         hi = std::min(opt.reach * edge, 0.45 * gn);
            n0.clear(), s0.clear();
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                double nn[3];
                s0.push_back(tri_sine(vt[i], v, xv, nn));
                n0.insert(n0.end(), nn, nn + 3);
            }
            // The cut the two rim edges make into the input's boundary may grow only up to this.
            const double dev_before =
                std::max(loops.deviation(lv, av - gp, av, xp, xv), loops.deviation(lv, av, av + gn, xv, xn));
            const double dev_cap = std::max(dev_before, opt.max_cut * edge);
            auto score = [&](double d, double x[3]) {
                loops.point(lv, av + d, x);
                double f = 1;
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                    double nn[3];
                    const double s = tri_sine(vt[i], v, x, nn);
                    const double* o = &n0[3 * size_t(i - vt_off[v])];
                    const double dot = nn[0] * o[0] + nn[1] * o[1] + nn[2] * o[2];
                    const double l = std::sqrt((nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]) *
                                               (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]));
                    // No triangle turns by 60 degrees or more (a sliver's normal says little: it may
                    // only not turn over).
                    if (!(dot > (s0[i - vt_off[v]] < reliable ? 0.0 : 0.5) * l)) return -1.0;
                    f = std::min(f, s);
                }
                const double dev = std::max(loops.deviation(lv, av - gp, av + d, xp, x),
                                            loops.deviation(lv, av + d, av + gn, x, xn));
                return dev <= dev_cap ? f : -1.0;
            };
            double x[3];
            const double f0 = worst0;
            double best_d = 0, best_f = f0;
            constexpr int kSamples = 16;
            for (int i = 0; i <= kSamples; ++i) {
                const double d = lo + (hi - lo) * i / kSamples;
                const double f = score(d, x);
                if (f > best_f) best_f = f, best_d = d;
            }
            for (double h = (hi - lo) / kSamples / 2; h > 1e-3 * edge; h *= 0.5)
                for (double d : {best_d - h, best_d + h}) {
                    if (d < lo || d > hi) continue;
                    const double f = score(d, x);
                    if (f > best_f) best_f = f, best_d = d;
                }
            if (!(best_f > f0 + 1e-4)) continue;
            score(best_d, x);
            for (int k = 0; k < 3; ++k) X[3 * size_t(v) + k] = static_cast<float>(x[k]);
            ++moved_now;
        }
        moved += moved_now;
        if (moved_now == 0) break;
    }
    return moved;
}

}  // namespace meshcvd

namespace meshcvd {

uint32_t flip_rim_edges(const ClosestPointIndex& input_index, Mesh& coarse, const RimFlipOptions& opt) {
    const uint32_t nv = coarse.num_vertices();
    std::vector<uint32_t>& T = coarse.triangles;
    const float* X = coarse.positions.data();
    uint32_t flipped = 0;
    const double cos_bend = std::cos(opt.max_bend_deg * 3.14159265358979323846 / 180.0);
    for (uint32_t pass = 0; pass < opt.passes; ++pass) {
        const Adjacency adj = build_adjacency(coarse);
        std::vector<uint8_t> rim(nv, 0);
        for (uint32_t e = 0; e < adj.num_edges; ++e)
            if (adj.edge_degree(e) == 1) rim[adj.edge_verts[2 * e]] = rim[adj.edge_verts[2 * e + 1]] = 1;
        auto p = [&](uint32_t v) {
            return std::array<double, 3>{X[3 * size_t(v)], X[3 * size_t(v) + 1], X[3 * size_t(v) + 2]};
        };
        auto normal = [&](uint32_t a, uint32_t b, uint32_t c) {
            const auto pa = p(a), pb = p(b), pc = p(c);
            const double u[3] = {pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]};
            const double w[3] = {pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]};
            return std::array<double, 3>{u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2],
                                         u[0] * w[1] - u[1] * w[0]};
        };
        auto sine = [&](uint32_t a, uint32_t b, uint32_t c) {  // of the smallest angle
            const auto n = normal(a, b, c);
            const double a2 = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            const uint32_t v[3] = {a, b, c};
            double s = 1;
            for (int k = 0; k < 3; ++k) {
                const auto x = p(v[k]), y = p(v[(k + 1) % 3]), z = p(v[(k + 2) % 3]);
                double l1 = 0, l2 = 0;
                for (int d = 0; d < 3; ++d)
                    l1 += (y[d] - x[d]) * (y[d] - x[d]), l2 += (z[d] - x[d]) * (z[d] - x[d]);
                s = std::min(s, l1 > 0 && l2 > 0 ? a2 / std::sqrt(l1 * l2) : 0.0);
            }
            return s;
        };
        auto cosang = [](const std::array<double, 3>& m, const std::array<double, 3>& n) {
            const double l = std::sqrt((m[0] * m[0] + m[1] * m[1] + m[2] * m[2]) *
                                       (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]));
            return l > 0 ? (m[0] * n[0] + m[1] * n[1] + m[2] * n[2]) / l : -1.0;
        };
        auto off_input = [&](uint32_t a, uint32_t b) {
            const auto pa = p(a), pb = p(b);
            const double m[3] = {0.5 * (pa[0] + pb[0]), 0.5 * (pa[1] + pb[1]), 0.5 * (pa[2] + pb[2])};
            const ClosestPointIndex::HitD h = input_index.closest(m);
            return h.triangle == kInvalid ? HUGE_VAL : std::sqrt(h.distance2);
        };
        // Valences (edges at each vertex) and the candidates, best gain first.
        std::vector<uint32_t> valence(nv, 0);
        for (uint32_t e = 0; e < adj.num_edges; ++e)
            ++valence[adj.edge_verts[2 * e]], ++valence[adj.edge_verts[2 * e + 1]];
        struct Candidate {
            double gain;
            uint32_t e;
        };
        std::vector<Candidate> cand;
        auto judge = [&](uint32_t e, uint32_t* out) -> double {
            if (adj.edge_degree(e) != 2) return 0;
            const uint32_t t0 = adj.et_tris[adj.et_offsets[e]], t1 = adj.et_tris[adj.et_offsets[e] + 1];
            // t0 = (c, a, b) with a -> b its half-edge on e; t1 then holds b -> a and d.
            int k0 = 0;
            while (k0 < 3 && adj.tri_edges[3 * size_t(t0) + k0] != e) ++k0;
            if (k0 == 3) return 0;
            const uint32_t a = T[3 * size_t(t0) + k0], b = T[3 * size_t(t0) + (k0 + 1) % 3],
                           c = T[3 * size_t(t0) + (k0 + 2) % 3];
            uint32_t d = kInvalid;
            bool opposite = false;
            for (int k = 0; k < 3; ++k) {
                const uint32_t x = T[3 * size_t(t1) + k], y = T[3 * size_t(t1) + (k + 1) % 3];
                if (x == b && y == a) opposite = true, d = T[3 * size_t(t1) + (k + 2) % 3];
            }
            if (!opposite || d == kInvalid || c == d) return 0;
            if (!rim[a] && !rim[b] && !rim[c] && !rim[d]) return 0;
            // a and b each lose an edge: an interior one keeps 3 at least, a rim one 2.
            if (valence[a] <= (rim[a] ? 2u : 3u) || valence[b] <= (rim[b] ? 2u : 3u)) return 0;
            // c-d must not be an edge already.
            for (uint32_t i = adj.vt_offsets[c]; i < adj.vt_offsets[c + 1]; ++i)
                for (int k = 0; k < 3; ++k)
                    if (T[3 * size_t(adj.vt_tris[i]) + k] == d) return 0;
            const double q_old = std::min(sine(c, a, b), sine(d, b, a));
            const double q_new = std::min(sine(c, a, d), sine(d, b, c));
            if (!(q_new > q_old + opt.min_gain)) return 0;
            // No sharper bend than the old pair had (or than max_bend), and each new triangle facing
            // the way one of the old ones did.
            const auto o0 = normal(c, a, b), o1 = normal(d, b, a), n0 = normal(c, a, d), n1 = normal(d, b, c);
            const double bend_old = cosang(o0, o1), bend_new = cosang(n0, n1);
            if (!(bend_new >= std::min(bend_old, cos_bend))) return 0;
            if (!(std::max(cosang(n0, o0), cosang(n0, o1)) > 0.5) ||
                !(std::max(cosang(n1, o0), cosang(n1, o1)) > 0.5))
                return 0;
            // The new edge no farther from the input than the old one (a crease of the input is not cut).
            double lcd = 0;
            {
                const auto pc = p(c), pd = p(d);
                for (int k = 0; k < 3; ++k) lcd += (pd[k] - pc[k]) * (pd[k] - pc[k]);
                lcd = std::sqrt(lcd);
            }
            if (!(off_input(c, d) <= std::max(off_input(a, b), 0.005 * lcd))) return 0;
            out[0] = t0, out[1] = k0, out[2] = d;
            return q_new - q_old;
        };
        for (uint32_t e = 0; e < adj.num_edges; ++e) {
            uint32_t info[3];
            const double g = judge(e, info);
            if (g > 0) cand.push_back({g, e});
        }
        if (cand.empty()) break;
        std::sort(cand.begin(), cand.end(), [](const Candidate& x, const Candidate& y) {
            return x.gain > y.gain || (x.gain == y.gain && x.e < y.e);
        });
        // The best one per pass around any vertex: flips sharing a vertex are judged again next pass.
        std::vector<uint8_t> touched(nv, 0);
        uint32_t now = 0;
        for (const Candidate& cd : cand) {
            const uint32_t t0 = adj.et_tris[adj.et_offsets[cd.e]], t1 = adj.et_tris[adj.et_offsets[cd.e] + 1];
            bool busy = false;
            for (int k = 0; k < 3; ++k)
                busy = busy || touched[T[3 * size_t(t0) + k]] || touched[T[3 * size_t(t1) + k]];
            if (busy) continue;
            uint32_t info[3];
            if (!(judge(cd.e, info) > 0)) continue;
            const uint32_t k0 = info[1], d = info[2];
            const uint32_t a = T[3 * size_t(t0) + k0], b = T[3 * size_t(t0) + (k0 + 1) % 3],
                           c = T[3 * size_t(t0) + (k0 + 2) % 3];
            for (int k = 0; k < 3; ++k) touched[T[3 * size_t(t0) + k]] = touched[T[3 * size_t(t1) + k]] = 1;
            // (c, a, d) and (d, b, c): the orientation of (c, a, b) and (d, b, a).
            T[3 * size_t(t0)] = c, T[3 * size_t(t0) + 1] = a, T[3 * size_t(t0) + 2] = d;
            T[3 * size_t(t1)] = d, T[3 * size_t(t1) + 1] = b, T[3 * size_t(t1) + 2] = c;
            ++now;
        }
        flipped += now;
        if (now == 0) break;
    }
    return flipped;
}

}  // namespace meshcvd
