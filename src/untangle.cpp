// Untangling of the folded rings the manifold repair leaves (untangle.hpp, issue #4).

#include "untangle.hpp"

#include "adjacency.hpp"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

namespace meshcvd {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct P3 {
    double x, y, z;
};
P3 operator+(P3 a, P3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
P3 operator-(P3 a, P3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
P3 operator*(double s, P3 a) { return {s * a.x, s * a.y, s * a.z}; }
double dot(P3 a, P3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
P3 cross(P3 a, P3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
double norm(P3 a) { return std::sqrt(dot(a, a)); }

// Smallest corner angle of triangle abc (radians; 0 for a degenerate one): the corner facing the
// shortest side.
double min_angle(P3 a, P3 b, P3 c) {
    const P3 ab = b - a, bc = c - b, ca = a - c;
    const double lab = dot(ab, ab), lbc = dot(bc, bc), lca = dot(ca, ca);
    P3 e, f;  // the two sides at the corner facing the shortest one, from that corner
    if (lbc <= lab && lbc <= lca) e = ab, f = ca;       // corner a (sides a->b, a->c reversed)
    else if (lca <= lab) e = bc, f = ab;                // corner b
    else e = ca, f = bc;                                // corner c
    // The angle between -f and e (both leave the corner).
    return std::atan2(norm(cross(e, f)), -dot(e, f));
}

}  // namespace

UntangleStats untangle_mesh(Mesh& m, const ClosestPointIndex& input, const UntangleOptions& opt) {
    UntangleStats st;
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(m.num_triangles());
    if (nv == 0 || nf == 0 || input.num_triangles() == 0) return st;
    const std::vector<uint32_t>& T = m.triangles;
    auto pos = [&](uint32_t v) {
        return P3{m.positions[3 * std::size_t(v)], m.positions[3 * std::size_t(v) + 1],
                  m.positions[3 * std::size_t(v) + 2]};
    };
    const double thr = opt.angle_deg * kPi / 180.0;
    {
        // Most meshes have no triangle under the threshold: a cheap test first (the smallest angle is
        // the one facing the shortest side; half a degree of margin for the rounding).
        const double cos_thr = std::cos(thr + 0.5 * kPi / 180.0);
        bool any = false;
        for (uint32_t t = 0; t < nf && !any; ++t) {
            const P3 a = pos(T[3 * t]), b = pos(T[3 * t + 1]), c = pos(T[3 * t + 2]);
            double l[3] = {dot(b - c, b - c), dot(c - a, c - a), dot(a - b, a - b)};
            std::sort(l, l + 3);
            any = !(l[1] > 0) || (l[1] + l[2] - l[0]) > 2.0 * cos_thr * std::sqrt(l[1] * l[2]);
        }
        if (!any) return st;
    }
    // Vertex -> triangles and the edges (adjacency.hpp: the lists ascending, the edges by (lower,
    // higher) vertex, so the mean edge length sums them in a fixed order); vertices on an edge used
    // other than twice (a boundary, or not manifold) are held.
    const Adjacency adj = build_adjacency(m);
    const std::vector<uint32_t>& off = adj.vt_offsets;
    const std::vector<uint32_t>& vt = adj.vt_tris;
    std::vector<uint8_t> held(nv, 0);
    double sum_len = 0;
    const uint32_t num_edges = adj.num_edges;
    for (uint32_t e = 0; e < num_edges; ++e) {
        const uint32_t a = adj.edge_verts[2 * e], b = adj.edge_verts[2 * e + 1];
        if (adj.edge_degree(e) != 2) held[a] = held[b] = 1;
        sum_len += norm(pos(a) - pos(b));
    }
    const double h = sum_len / double(num_edges);
    const double cap_flat = opt.max_offset * h;
    // Set per searched vertex (below): max_offset, or wrapped_offset where its ring wraps round a tube,
    // the latter no more than wrapped_max_diag of the bounding box's diagonal (coarse meshes: long edges).
    double cap = cap_flat;
    double cap_wrapped = cap_flat;
    {
        P3 lo = pos(0), hi = lo;
        for (uint32_t v = 1; v < nv; ++v) {
            const P3 p = pos(v);
            lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
            hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
        }
        cap_wrapped =
            std::max(cap_flat, std::min(opt.wrapped_offset * h, opt.wrapped_max_diag * norm(hi - lo)));
    }
    const double cover = opt.max_uncover * h;
    const std::vector<float> orig = m.positions;
    // The distance tests below ask only whether some input point lies within a radius: a walk over the
    // input from the triangle under the candidate's first position (`start`) answers yes as surely as
    // the radius search, and closest_walk() falls back to that search whenever its own point is
    // farther, so the answers are the same, at a fraction of the cost (the radius searches were
    // about half of this stage's time on the Dragon).
    uint32_t start = kInvalid;
    // Only whether some input point lies within a radius matters below (cap_at: max(cap, distance)
    // is cap exactly when one does), so an input triangle found near the same point before (`hint`,
    // kInvalid: none; per coarse vertex and per coarse triangle's centre, kept across candidates and
    // rounds) answers yes when it is within the radius itself: closest_walk() says no only when the
    // radius search finds nothing within it, so it would have said yes too. The compass search moves
    // the points by a fraction of an edge per try, so the hint mostly still is near enough (the walks
    // and their fallbacks were most of this stage's time on the Dragon: 29k walks of ~8k instructions).
    auto hint_within = [&](const double q[3], double limit, uint32_t hint) {
        if (hint == kInvalid) return false;
        double a[3], b[3], c[3], o[3];
        input.triangle(hint, a, b, c);
        return closest_point_on_triangle(q, a, b, c, o) <= limit * limit;
    };
    // max(cap, distance from p to the input): the radius search answers it unless p is farther.
    auto cap_at = [&](P3 p, uint32_t& hint) {
        const double q[3] = {p.x, p.y, p.z};
        if (hint_within(q, cap, hint)) {
            if (start == kInvalid) start = hint;  // (where later walks start: their cost only)
            return cap;
        }
        const uint32_t hit = input.closest_walk(q, start, cap).triangle;
        if (hit != kInvalid) {
            if (start == kInvalid) start = hit;
            hint = hit;
            return cap;
        }
        return std::max(cap, std::sqrt(input.closest(q).distance2));
    };
    // Within `limit` of the input.
    auto near = [&](P3 p, double limit, uint32_t& hint) {
        const double q[3] = {p.x, p.y, p.z};
        if (hint_within(q, limit, hint)) return true;
        const uint32_t hit = input.closest_walk(q, start, limit).triangle;
        if (hit != kInvalid) hint = hit;
        return hit != kInvalid;
    };
    std::vector<uint32_t> vert_hint(nv, kInvalid), tri_hint(nf, kInvalid);
    std::vector<double> tmin(nf);
    std::vector<std::pair<double, uint32_t>> cand;
    std::vector<double> tri_cap;
    // 14 search directions: the cube's 6 faces and 8 corners.
    std::vector<P3> dirs;
    for (int a = -1; a <= 1; ++a)
        for (int b = -1; b <= 1; ++b)
            for (int c = -1; c <= 1; ++c) {
                const int nz = (a != 0) + (b != 0) + (c != 0);
                if (nz == 1 || nz == 3) dirs.push_back((1.0 / std::sqrt(double(nz))) * P3{double(a), double(b), double(c)});
            }
    // A folded ring: one of its triangles turned more than fold_angle_deg away from the ring's
    // area-weighted normal (where improve's fold test refuses every move).
    const double fold_cos = std::cos(opt.fold_angle_deg * kPi / 180.0);
    // The cosine of the largest angle between a triangle of v's ring and the ring's area-weighted
    // normal (-1: no normal).
    auto fold_cos_of = [&](uint32_t v) {
        P3 n{0, 0, 0};
        for (uint32_t i = off[v]; i < off[v + 1]; ++i) {
            const uint32_t* tv = &T[3 * vt[i]];
            n = n + cross(pos(tv[1]) - pos(tv[0]), pos(tv[2]) - pos(tv[0]));
        }
        const double ln = norm(n);
        if (!(ln > 0)) return -1.0;
        double worst = 1.0;
        for (uint32_t i = off[v]; i < off[v + 1]; ++i) {
            const uint32_t* tv = &T[3 * vt[i]];
            const P3 nn = cross(pos(tv[1]) - pos(tv[0]), pos(tv[2]) - pos(tv[0]));
            const double d = norm(nn) * ln;
            worst = std::min(worst, d > 0 ? dot(nn, n) / d : -1.0);
        }
        return worst;
    };
    auto folded = [&](uint32_t v) { return !(fold_cos_of(v) > fold_cos); };
    const double wrap_cos = std::cos(opt.wrapped_fold_deg * kPi / 180.0);
    std::vector<uint8_t> touched(nv, 0);
    std::vector<uint32_t> moved_at(nv, 0), failed_at(nv, 0);  // event counts (0: never)
    uint32_t clock = 0;
    for (uint32_t round = 0, phase_end = opt.rounds; round < 2 * opt.rounds; ++round) {
        const bool second = round >= opt.rounds;
        if (!second && round >= phase_end) continue;  // the first phase ended early
        const double mw = second ? opt.mean_weight : 0.0;
        const double clamp = second ? thr : kPi;
        if (second && mw <= 0) break;
        if (round == 0)  // later kept up to date by each move
            for (uint32_t t = 0; t < nf; ++t) tmin[t] = min_angle(pos(T[3 * t]), pos(T[3 * t + 1]), pos(T[3 * t + 2]));
        cand.clear();
        for (uint32_t v = 0; v < nv; ++v) {
            if (held[v] || off[v + 1] - off[v] < 3) continue;
            double w = kPi;
            for (uint32_t i = off[v]; i < off[v + 1]; ++i) w = std::min(w, tmin[vt[i]]);
            if (second ? touched[v] != 0 : w < thr && folded(v)) cand.push_back({w, v});
        }
        if (round == 0) st.candidates = static_cast<uint32_t>(cand.size());
        if (cand.empty()) {
            if (second) break;
            phase_end = round;
            continue;
        }
        std::sort(cand.begin(), cand.end());
        uint64_t moved = 0;
        if (round == opt.rounds) std::fill(failed_at.begin(), failed_at.end(), 0u);  // a new score
        for (const auto& cv : cand) {
            const uint32_t v = cv.second;
            // A vertex that could not improve is searched again only once it or a ring vertex moved
            // (the search is deterministic: it would fail again).
            if (failed_at[v] != 0) {
                bool changed = false;
                for (uint32_t i = off[v]; i < off[v + 1] && !changed; ++i)
                    for (int k = 0; k < 3; ++k) changed |= moved_at[T[3 * vt[i] + k]] >= failed_at[v];
                if (!changed) continue;
            }
            auto score = [&](P3 x) {
                double f = kPi, sum = 0;
                for (uint32_t i = off[v]; i < off[v + 1]; ++i) {
                    const uint32_t* tv = &T[3 * vt[i]];
                    const P3 a = tv[0] == v ? x : pos(tv[0]), b = tv[1] == v ? x : pos(tv[1]),
                             c = tv[2] == v ? x : pos(tv[2]);
                    const double q = min_angle(a, b, c);
                    f = std::min(f, q);
                    sum += q;
                }
                const double lo = std::min(f, clamp);
                return std::make_pair(lo, lo + mw * sum / double(off[v + 1] - off[v]));
            };
            auto centre = [&](uint32_t i, P3 x) {
                const uint32_t* tv = &T[3 * vt[i]];
                const P3 a = tv[0] == v ? x : pos(tv[0]), b = tv[1] == v ? x : pos(tv[1]),
                         c = tv[2] == v ? x : pos(tv[2]);
                return (1.0 / 3.0) * (a + b + c);
            };
            const P3 p0 = pos(v);
            const std::pair<double, double> f0 = score(p0);
            start = kInvalid;  // set by the first hit near p0
            cap = fold_cos_of(v) < wrap_cos ? cap_wrapped : cap_flat;
            const double cap_v = cap_at(p0, vert_hint[v]);
            tri_cap.clear();
            double edge = 0;
            for (uint32_t i = off[v]; i < off[v + 1]; ++i) {
                tri_cap.push_back(cap_at(centre(i, p0), tri_hint[vt[i]]));
                const uint32_t* tv = &T[3 * vt[i]];
                for (int k = 0; k < 3; ++k) edge += norm(pos(tv[k]) - p0);
            }
            edge /= 2.0 * (off[v + 1] - off[v]);
            // The input near the old position stays covered: p0 (on or near the input) within cap
            // of the new star.
            auto covers = [&](P3 x) {
                const double q[3] = {orig[3 * std::size_t(v)], orig[3 * std::size_t(v) + 1],
                                     orig[3 * std::size_t(v) + 2]};
                double best = 1e300;
                for (uint32_t i = off[v]; i < off[v + 1]; ++i) {
                    const uint32_t* tv = &T[3 * vt[i]];
                    P3 c3[3];
                    for (int k = 0; k < 3; ++k) c3[k] = tv[k] == v ? x : pos(tv[k]);
                    const double a[3] = {c3[0].x, c3[0].y, c3[0].z}, b[3] = {c3[1].x, c3[1].y, c3[1].z},
                                 c[3] = {c3[2].x, c3[2].y, c3[2].z};
                    double o[3];
                    best = std::min(best, closest_point_on_triangle(q, a, b, c, o));
                }
                return best <= cover * cover;
            };
            auto feasible = [&](P3 x) {
                if (!covers(x)) return false;
                if (!near(x, cap_v, vert_hint[v])) return false;
                for (uint32_t i = off[v]; i < off[v + 1]; ++i)
                    if (!near(centre(i, x), tri_cap[i - off[v]], tri_hint[vt[i]])) return false;
                return true;
            };
            P3 x = p0;
            std::pair<double, double> fx = f0;
            double step = 0.25 * edge;
            std::vector<std::pair<double, int>> tries;
            for (int it = 0; it < 60 && step > 1e-2 * edge; ++it) {
                tries.clear();
                for (int d = 0; d < static_cast<int>(dirs.size()); ++d) {
                    const std::pair<double, double> fy = score(x + step * dirs[d]);
                    if (fy.first >= fx.first && fy.second > fx.second + 1e-9) tries.push_back({-fy.second, d});
                }
                std::sort(tries.begin(), tries.end());
                bool took = false;
                for (const auto& tr : tries) {
                    const P3 y = x + step * dirs[tr.second];
                    if (!feasible(y)) continue;
                    x = y, fx = score(y), took = true;
                    break;
                }
                if (!took) step *= 0.5;
            }
            if (!(fx.second > f0.second + 1e-4)) {
                failed_at[v] = ++clock;
                continue;
            }
            moved_at[v] = ++clock;
            m.positions[3 * std::size_t(v)] = static_cast<float>(x.x);
            m.positions[3 * std::size_t(v) + 1] = static_cast<float>(x.y);
            m.positions[3 * std::size_t(v) + 2] = static_cast<float>(x.z);
            ++moved;
            if (!second) touched[v] = 1;
            for (uint32_t i = off[v]; i < off[v + 1]; ++i) {
                const uint32_t t = vt[i];
                tmin[t] = min_angle(pos(T[3 * t]), pos(T[3 * t + 1]), pos(T[3 * t + 2]));
            }
        }
        st.moves += moved;
        if (moved == 0) {
            if (second) break;
            phase_end = round;
        }
    }
    return st;
}

}  // namespace meshcvd
