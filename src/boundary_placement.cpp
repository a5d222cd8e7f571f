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
