#include "improve.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <vector>

#include "adjacency.hpp"

// Eigen3 is not yet a CMake dependency (find_package(Eigen3)); its headers include each other relatively.
#include <Eigen/Dense>

namespace meshcvd {

namespace {

constexpr double kPi = 3.14159265358979323846;
// Triangles whose smallest angle is below 10 degrees (this is its sine) are slivers: their normals are
// not trusted.
constexpr double kReliableAngle = 0.17364817766693033;

struct V3 {
    double x, y, z;
};
inline V3 operator-(V3 a, V3 b) {
    return {a.x - b.x, a.y - b.y, a.z - b.z};
}
inline V3 operator+(V3 a, V3 b) {
    return {a.x + b.x, a.y + b.y, a.z + b.z};
}
inline V3 operator*(double s, V3 a) {
    return {s * a.x, s * a.y, s * a.z};
}
inline double dot(V3 a, V3 b) {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}
inline V3 cross(V3 a, V3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(V3 a) {
    return std::sqrt(dot(a, a));
}

inline uint32_t next_corner(uint32_t c) {
    return c % 3 == 2 ? c - 2 : c + 1;
}
inline uint32_t prev_corner(uint32_t c) {
    return c % 3 == 0 ? c + 2 : c - 1;
}

template <class F>
void run_in_arena(int threads, F&& f) {
    if (threads > 0) {
        tbb::task_arena arena(threads);
        arena.execute(f);
    } else {
        f();
    }
}

// A valence-driven flip may lower the sine of the pair's smallest angle to this fraction of what it was.
constexpr double kValenceCost = 0.7;

// Change of sum (valence - 6)^2 over the quad's vertices if edge a-b flips to c-d.
int valence_error(int va, int vb, int vc, int vd) {
    auto e = [](int x) { return (x - 6) * (x - 6); };
    return e(va - 1) + e(vb - 1) + e(vc + 1) + e(vd + 1) - e(va) - e(vb) - e(vc) - e(vd);
}

// Sine of the smallest angle of triangle (a, b, c); 0 when degenerate. The smallest angle is at most 60
// degrees, where the sine is increasing, so sines compare as the angles do (and asin was a third of the
// flip passes' time).
double min_angle(V3 a, V3 b, V3 c) {
    double la = norm(b - c), lb = norm(c - a), lc = norm(a - b);
    double area2 = norm(cross(b - a, c - a));
    if (!(area2 > 0) || la == 0 || lb == 0 || lc == 0) return 0;
    // The smallest angle is opposite the shortest edge; its sine is area2 / (product of the two others).
    double s;
    if (la <= lb && la <= lc)
        s = area2 / (lb * lc);
    else if (lb <= lc)
        s = area2 / (la * lc);
    else
        s = area2 / (la * lb);
    return std::min(1.0, s);
}

// Compact corner table: T[c] is the vertex of corner c = 3t + i; opp[c] is the corner across the edge
// facing c (from T[next c] to T[prev c]), kInvalid where that edge is a boundary, non-manifold, or
// traversed the same way by both triangles. Flips update it in O(1).
struct CornerTable {
    std::vector<uint32_t>& T;
    std::vector<uint32_t> opp;
    std::vector<uint32_t> valence;  // number of distinct edges at each vertex
    std::vector<uint8_t> locked;    // vertex whose triangles do not form one fan: never touched

    explicit CornerTable(std::vector<uint32_t>& tris, uint32_t nv) : T(tris) {
        Mesh tmp;
        tmp.triangles = T;
        tmp.positions.assign(3 * std::size_t(nv), 0.f);
        Adjacency adj = build_adjacency(tmp);
        const uint32_t nc = static_cast<uint32_t>(T.size());
        opp.assign(nc, kInvalid);
        valence.assign(nv, 0);
        locked.assign(nv, 0);
        for (uint32_t e = 0; e < adj.num_edges; ++e) {
            ++valence[adj.edge_verts[2 * e]];
            ++valence[adj.edge_verts[2 * e + 1]];
        }
        for (uint32_t h = 0; h < nc; ++h) {
            uint32_t e = adj.tri_edges[h];
            if (adj.edge_degree(e) > 2) {
                locked[adj.edge_verts[2 * e]] = locked[adj.edge_verts[2 * e + 1]] = 1;
                continue;
            }
            if (adj.edge_degree(e) != 2) continue;
            uint32_t t = h / 3, t0 = adj.et_tris[adj.et_offsets[e]], t1 = adj.et_tris[adj.et_offsets[e] + 1];
            if (t0 == t1) continue;
            uint32_t u = t == t0 ? t1 : t0;
            // Half-edge h goes T[h] -> T[next h]; the corner facing it is prev-next, i.e. (h + 2) % 3.
            uint32_t from = T[h], to = T[next_corner(h)];
            for (uint32_t j = 3 * u; j < 3 * u + 3; ++j)
                if (T[j] == to && T[next_corner(j)] == from)
                    opp[3 * t + (h % 3 + 2) % 3] = 3 * u + (j % 3 + 2) % 3;
        }
        // Degenerate triangles (repeated index) and non-manifold fans: lock their vertices.
        for (uint32_t t = 0; 3 * t < nc; ++t)
            if (T[3 * t] == T[3 * t + 1] || T[3 * t + 1] == T[3 * t + 2] || T[3 * t] == T[3 * t + 2])
                locked[T[3 * t]] = locked[T[3 * t + 1]] = locked[T[3 * t + 2]] = 1;
        std::vector<uint32_t> fan_count(nv, 0), seen_from(nv, kInvalid);
        for (uint32_t c = 0; c < nc; ++c) ++fan_count[T[c]];
        for (uint32_t c = 0; c < nc; ++c) {
            uint32_t v = T[c];
            if (seen_from[v] != kInvalid || locked[v]) continue;
            seen_from[v] = c;
            uint32_t n = 0;
            for_each_fan_corner(c, [&](uint32_t) { ++n; });
            if (n != fan_count[v]) locked[v] = 1;
        }
    }

    // Calls f(corner) for every corner of T[c]'s fan reachable through opp, c first.
    template <class F>
    void for_each_fan_corner(uint32_t c, F&& f) const {
        f(c);
        // Rotate one way: the edge (T[c], T[next c]) is faced by prev(c); across it T[c] sits at prev(opp).
        uint32_t x = c;
        bool closed = false;
        for (;;) {
            uint32_t o = opp[prev_corner(x)];
            if (o == kInvalid) break;
            x = prev_corner(o);
            if (x == c) {
                closed = true;
                break;
            }
            f(x);
        }
        if (closed) return;
        x = c;
        for (;;) {
            uint32_t o = opp[next_corner(x)];
            if (o == kInvalid) break;
            x = next_corner(o);
            if (x == c) break;
            f(x);
        }
    }

    bool has_edge(uint32_t c, uint32_t w) const {
        bool found = false;
        for_each_fan_corner(
            c, [&](uint32_t x) { found = found || T[next_corner(x)] == w || T[prev_corner(x)] == w; });
        return found;
    }
};

class Improver {
public:
    Improver(Mesh& m, const ClosestPointIndex& index, const ImproveOptions& opt, int threads)
        : m_(m), index_(index), opt_(opt), threads_(threads) {}

    V3 pos(uint32_t v) const {
        const float* p = m_.positions.data() + 3 * std::size_t(v);
        return {p[0], p[1], p[2]};
    }

    // Area-weighted normal (unnormalized) of the fan of corner c's vertex.
    V3 ring_normal(const CornerTable& ct, uint32_t c) const {
        V3 n{0, 0, 0};
        ct.for_each_fan_corner(c, [&](uint32_t x) {
            V3 p = pos(ct.T[x]);
            n = n + cross(pos(ct.T[next_corner(x)]) - p, pos(ct.T[prev_corner(x)]) - p);
        });
        return n;
    }

    // One sweep over all edges in corner order; returns the number of flips.
    uint64_t flip_pass(CornerTable& ct) {
        const double cos_max = std::cos(opt_.flip_max_normal_angle_deg * kPi / 180.0);
        std::vector<uint32_t>& T = ct.T;
        const uint32_t nc = static_cast<uint32_t>(T.size());
        uint64_t flips = 0;
        // Each triangle's smallest angle, kept up to date through the flips: half the min_angle calls
        // (they were the largest part of the flip passes' time).
        tmin_.resize(nc / 3);
        parallel(nc / 3, [&](uint32_t t) {
            tmin_[t] = min_angle(pos(T[3 * t]), pos(T[3 * t + 1]), pos(T[3 * t + 2]));
        });
        for (uint32_t c0 = 0; c0 < nc; ++c0) {
            uint32_t d0 = ct.opp[c0];
            if (d0 == kInvalid || d0 < c0) continue;
            uint32_t n0 = next_corner(c0), p0 = prev_corner(c0), n1 = next_corner(d0), p1 = prev_corner(d0);
            uint32_t vc = T[c0], va = T[n0], vb = T[p0], vd = T[d0];
            assert(T[n1] == vb && T[p1] == va);
            if (vc == vd || ct.locked[va] || ct.locked[vb] || ct.locked[vc] || ct.locked[vd]) continue;
            if (ct.valence[va] <= 3 || ct.valence[vb] <= 3) continue;
            V3 a = pos(va), b = pos(vb), c = pos(vc), d = pos(vd);
            // Old pair (a, b, c), (b, a, d); new pair (c, a, d), (d, b, c).
            V3 o0 = cross(b - a, c - a), o1 = cross(a - b, d - b);
            V3 w0 = cross(a - c, d - c), w1 = cross(b - d, c - d);
            double lo0 = norm(o0), lo1 = norm(o1), lw0 = norm(w0), lw1 = norm(w1);
            if (!(lw0 > 0) || !(lw1 > 0)) continue;
            const double m_old0 = tmin_[c0 / 3], m_old1 = tmin_[d0 / 3];
            const double q_old = std::min(m_old0, m_old1);
            const double m_new0 = min_angle(c, a, d), m_new1 = min_angle(d, b, c);
            const double q_new = std::min(m_new0, m_new1);
            // A margin so that near-cocircular quads do not flip back and forth between passes.
            // Min-angle flips (Delaunay-like), and, when valence_flips, flips that bring the four
            // valences closer to 6 at a bounded angle cost: irregular valences cap what smoothing can
            // reach. The two rules are made consistent so that no flip undoes another: a valence flip
            // costs at most a factor kValenceCost of the smaller minimum angle, and a min-angle flip
            // that raises the valence error must gain more than that factor.
            const int e_val = valence_error(int(ct.valence[va]), int(ct.valence[vb]), int(ct.valence[vc]),
                                            int(ct.valence[vd]));
            bool better;
            if (!opt_.valence_flips)
                better = q_new > q_old + 1e-4;
            else
                better = (e_val < 0 && q_new >= kValenceCost * q_old) ||
                         (e_val == 0 && q_new > q_old + 1e-4) || (q_new * kValenceCost > q_old + 1e-4);
            if (!better) continue;
            // Never across a crease or a fold: the old and the new pair must both be nearly flat, and the
            // new triangles must face the way the old ones did. A sliver's normal says nothing about the
            // surface (three nearly collinear points on a curve span a plane across it), so slivers are
            // left out of the old-pair test, and when both are slivers the rings of a and b decide.
            const bool ok0 = lo0 > 0 && m_old0 >= kReliableAngle, ok1 = lo1 > 0 && m_old1 >= kReliableAngle;
            if (ok0 && ok1 && dot(o0, o1) < cos_max * lo0 * lo1) continue;
            if (dot(w0, w1) < cos_max * lw0 * lw1) continue;
            V3 ref = o0 + o1;  // area-weighted
            if (!ok0 && !ok1) ref = ring_normal(ct, n0) + ring_normal(ct, p0);
            double lref = norm(ref);
            if (!(lref > 0)) continue;
            if (dot(w0, ref) < cos_max * lw0 * lref || dot(w1, ref) < cos_max * lw1 * lref) continue;
            if (ct.has_edge(c0, vd)) continue;  // would duplicate an edge: non-manifold
            // Flip: t0 = (c, a, d) keeps corners c0 n0 p0, t1 = (d, b, c) keeps d0 n1 p1.
            uint32_t x1 = ct.opp[n0], x3 = ct.opp[n1];
            T[p0] = vd;
            T[p1] = vc;
            ct.opp[c0] = x3;
            if (x3 != kInvalid) ct.opp[x3] = c0;
            ct.opp[d0] = x1;
            if (x1 != kInvalid) ct.opp[x1] = d0;
            ct.opp[n0] = n1;
            ct.opp[n1] = n0;
            --ct.valence[va];
            --ct.valence[vb];
            ++ct.valence[vc];
            ++ct.valence[vd];
            tmin_[c0 / 3] = m_new0;
            tmin_[d0 / 3] = m_new1;
            ++flips;
        }
        return flips;
    }

    // One Jacobi step of tangential smoothing followed by projection onto the input (all vertices read
    // the old positions, so the result does not depend on the order or the thread count).
    uint64_t smooth_step(const CornerTable& ct) {
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const uint32_t nf = static_cast<uint32_t>(m_.num_triangles());
        const std::vector<uint32_t>& T = m_.triangles;
        std::vector<uint32_t> vt_off, vt;
        build_vertex_triangles(m_, vt_off, vt);

        std::vector<V3> tn(nf);  // area-weighted (unnormalized) triangle normals, old positions
        std::vector<double> tarea(nf), tmin(nf);
        parallel(nf, [&](uint32_t t) {
            V3 a = pos(T[3 * t]), b = pos(T[3 * t + 1]), c = pos(T[3 * t + 2]);
            tn[t] = cross(b - a, c - a);
            tarea[t] = 0.5 * norm(tn[t]);
            tmin[t] = min_angle(a, b, c);
        });
        // Fixed vertices: locked, on a boundary, or on a crease. A crease shows in the spread of the
        // ring's unit normals weighted by area (slivers weigh little, so their odd normals do not
        // count): two sheets meeting at dihedral angle theta in equal parts give a second eigenvalue
        // of sin^2(theta / 2); half of that for the feature angle is the threshold (unequal parts).
        std::vector<uint8_t> fixed(ct.locked);
        for (uint32_t c = 0; c < 3 * nf; ++c)
            if (ct.opp[c] == kInvalid) fixed[T[next_corner(c)]] = fixed[T[prev_corner(c)]] = 1;
        const double sh = std::sin(opt_.feature_angle_deg * kPi / 360.0);
        const double crease_lambda = 0.5 * sh * sh;
        std::vector<V3> vn(nv, V3{0, 0, 0});  // unit vertex normals, old positions
        // 0: free (tangential), 1: slides along a crease line, 2: held (corner, boundary, locked).
        std::vector<uint8_t> kind(nv, 0);
        for (uint32_t v = 0; v < nv; ++v)
            if (fixed[v]) kind[v] = 2;
        parallel(nv, [&](uint32_t v) {
            Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
            V3 n{0, 0, 0};
            double sa = 0;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                uint32_t t = vt[i];
                if (!(tarea[t] > 0)) continue;
                n = n + tn[t];
                V3 u = (1.0 / (2 * tarea[t])) * tn[t];
                Eigen::Vector3d e(u.x, u.y, u.z);
                C += tarea[t] * e * e.transpose();
                sa += tarea[t];
            }
            double ln = norm(n);
            if (ln > 0) vn[v] = (1.0 / ln) * n;
            if (!(sa > 0) || kind[v] == 2) return;
            Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
            es.computeDirect(C / sa, Eigen::EigenvaluesOnly);
            // ascending: [1] is the middle one. The input must agree (see input_creases()). A crease
            // vertex that is the tip of a sliver (two vertices of a crease placed almost together) is
            // let go: holding it would keep the sliver for good.
            bool sliver = false;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                sliver = sliver || tmin[vt[i]] < kReliableAngle;
            if (es.eigenvalues()[1] > crease_lambda && input_crease_[v] && !sliver)
                kind[v] = opt_.slide_creases ? 1 : 2;
        });

        const double cos_feature = std::cos(opt_.feature_angle_deg * kPi / 180.0);
        std::vector<float> old = m_.positions;
        std::vector<float> next = m_.positions;
        const double wgt = opt_.smoothing_weight;
        std::vector<uint8_t> held(nv, 0);
        parallel(nv, [&](uint32_t v) {
            if (kind[v] == 2 || vt_off[v] == vt_off[v + 1]) {
                held[v] = 1;
                return;
            }
            V3 p = pos(v), g{0, 0, 0};
            double sa = 0, sl = 0;
            uint32_t ne = 0;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                uint32_t t = vt[i];
                V3 a = pos(T[3 * t]), b = pos(T[3 * t + 1]), c = pos(T[3 * t + 2]);
                sl += norm(a - p) + norm(b - p) + norm(c - p);  // the two edges at v (and 0)
                ne += 2;
                if (!(tarea[t] > 0)) continue;
                V3 x = (1.0 / 3.0) * (a + b + c);
                if (opt_.smoothing == Smoothing::odt) {
                    // Optimal Delaunay triangulation (Chen & Xu): the area-weighted mean of the ring's
                    // circumcentres minimizes the interpolation error of |x|^2 over the ring, which
                    // favours well-shaped triangles more directly than the centroid does. A
                    // circumcentre far outside its (obtuse) triangle is pulled back to the centroid.
                    V3 ab = b - a, ac = c - a, nn = tn[t];
                    double n2 = dot(nn, nn);
                    V3 cc = a + (1.0 / (2 * n2)) *
                                    (dot(ac, ac) * cross(nn, ab) + dot(ab, ab) * cross(ac, nn));
                    V3 d = cc - x;
                    double r2 = std::max({dot(a - x, a - x), dot(b - x, b - x), dot(c - x, c - x)});
                    if (dot(d, d) > r2) d = std::sqrt(r2 / dot(d, d)) * d;
                    x = x + d;
                }
                if (opt_.smoothing == Smoothing::laplacian) {
                    // Each neighbour is met twice around a closed ring: weight 1 per meeting.
                    g = g + 0.5 * (a + b + c - p);
                    sa += 1;
                    continue;
                }
                g = g + tarea[t] * x;
                sa += tarea[t];
            }
            V3 n = vn[v];
            if (!(sa > 0) || dot(n, n) == 0) {
                held[v] = 1;
                return;
            }
            V3 dlt = wgt * ((1.0 / sa) * g - p);
            if (kind[v] == 1) {
                // On a crease: move along it only, to the middle of its two crease neighbours (the
                // crease line is where the dihedral angle of the ring exceeds the feature angle).
                // A crease end or a junction (not exactly two such edges) is held.
                uint32_t w[2], nw = 0;
                bool many = false;
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1] && !many; ++i) {
                    uint32_t t = vt[i];
                    for (int k = 0; k < 3; ++k) {
                        uint32_t x = T[3 * t + k];
                        if (x == v) continue;
                        // The other triangle of edge (v, x) in v's ring, counted once (from t < u).
                        for (uint32_t j = vt_off[v]; j < vt_off[v + 1]; ++j) {
                            uint32_t u = vt[j];
                            if (u <= t || (T[3 * u] != x && T[3 * u + 1] != x && T[3 * u + 2] != x)) continue;
                            double l = norm(tn[t]) * norm(tn[u]);
                            if (l > 0 && dot(tn[t], tn[u]) < cos_feature * l) {
                                if (nw < 2)
                                    w[nw] = x;
                                else
                                    many = true;
                                ++nw;
                            }
                        }
                    }
                }
                if (many || nw != 2) {
                    held[v] = 1;
                    return;
                }
                V3 a = pos(w[0]), b = pos(w[1]), dir = b - a;
                double ld = norm(dir);
                if (!(ld > 0)) {
                    held[v] = 1;
                    return;
                }
                dir = (1.0 / ld) * dir;
                dlt = wgt * dot(0.5 * (a + b) - p, dir) * dir;
            } else {
                dlt = dlt - dot(dlt, n) * n;  // tangential only: the surface is kept by the projection
            }
            V3 q = p + dlt;
            // Search no farther than the local edge length: the closest point of a far sheet (thin
            // parts) must not capture the vertex.
            // p is (nearly) on the input, so the surface is within about |dlt| of q: a search that
            // small visits far fewer BVH nodes, and when it finds a point it is the same point the
            // wide search would give (the closest within any radius that holds one).
            double radius = sl / ne;
            double qd[3] = {q.x, q.y, q.z};
            double near_radius = 1.5 * norm(dlt) + 1e-3 * radius;
            ClosestPointIndex::HitD h{{0, 0, 0}, kInvalid, 0};
            if (near_radius < radius) h = index_.closest_within(qd, near_radius);
            if (h.triangle == kInvalid) h = index_.closest_within(qd, radius);
            if (h.triangle == kInvalid) return;
            for (int k = 0; k < 3; ++k) next[3 * std::size_t(v) + k] = static_cast<float>(h.point[k]);
        });
        fixed_count_ = static_cast<uint32_t>(std::count(held.begin(), held.end(), uint8_t(1)));

        // Undo moves that turn a triangle against the surface (over 60 degrees from its vertices' old
        // normals) or make it a sliver it was not; repeat, as undoing one move can spoil another.
        const double slim = 0.5 * kReliableAngle;
        uint64_t reverted = 0;
        std::vector<uint8_t> bad(nf);
        for (int round = 0; round < 20; ++round) {
            m_.positions.swap(next);  // evaluate with the new positions
            parallel(nf, [&](uint32_t t) {
                uint32_t i = T[3 * t], j = T[3 * t + 1], k = T[3 * t + 2];
                V3 a = pos(i), b = pos(j), c = pos(k);
                V3 nn = cross(b - a, c - a), ref = vn[i] + vn[j] + vn[k];
                double l = norm(nn) * norm(ref);
                double m = min_angle(a, b, c);
                bad[t] = !(dot(nn, ref) > 0.5 * l) || (m < slim && m < tmin[t]);
            });
            m_.positions.swap(next);
            uint64_t undone = 0;
            for (uint32_t t = 0; t < nf; ++t) {
                if (!bad[t]) continue;
                for (int k = 0; k < 3; ++k) {
                    uint32_t v = T[3 * t + k];
                    float* q = next.data() + 3 * std::size_t(v);
                    const float* p = old.data() + 3 * std::size_t(v);
                    if (q[0] != p[0] || q[1] != p[1] || q[2] != p[2]) {
                        q[0] = p[0], q[1] = p[1], q[2] = p[2];
                        ++undone;
                    }
                }
            }
            reverted += undone;
            if (undone == 0) break;
        }
        m_.positions.swap(next);
        return reverted;
    }

    // Creases of the input near each coarse vertex: the same normal-spread test as on the coarse ring,
    // on the input triangles within a third of the vertex's mean edge length. The coarse ring alone
    // cannot tell a crease from a strongly curved smooth part at coarse resolution (both bend the
    // ring), and the input alone flags noise of scans at fine scale; a vertex is held only when both
    // agree.
    void input_creases() {
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const std::vector<uint32_t>& T = m_.triangles;
        std::vector<uint32_t> vt_off, vt;
        build_vertex_triangles(m_, vt_off, vt);
        const double sh = std::sin(opt_.feature_angle_deg * kPi / 360.0);
        const double crease_lambda = 0.5 * sh * sh;
        input_crease_.assign(nv, 0);
        parallel(nv, [&](uint32_t v) {
            if (vt_off[v] == vt_off[v + 1]) return;
            V3 p = pos(v);
            double sl = 0;
            uint32_t ne = 0;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                for (int k = 0; k < 3; ++k) {
                    sl += norm(pos(T[3 * vt[i] + k]) - p);
                    ++ne;
                }
            ne = ne * 2 / 3;  // each triangle has two edges at v (and v itself, at distance 0)
            double radius = sl / std::max(ne, 1u) / 3.0;
            thread_local std::vector<uint32_t> near;
            near.clear();
            double pd[3] = {p.x, p.y, p.z};
            index_.triangles_within(pd, radius, near);
            Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
            double sa = 0;
            for (uint32_t t : near) {
                double a[3], b[3], c[3];
                index_.triangle(t, a, b, c);
                V3 n = cross(V3{b[0] - a[0], b[1] - a[1], b[2] - a[2]},
                             V3{c[0] - a[0], c[1] - a[1], c[2] - a[2]});
                double l = norm(n);
                if (!(l > 0)) continue;
                Eigen::Vector3d e(n.x / l, n.y / l, n.z / l);
                C += 0.5 * l * e * e.transpose();
                sa += 0.5 * l;
            }
            if (!(sa > 0)) return;
            Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
            es.computeDirect(C / sa, Eigen::EigenvaluesOnly);
            input_crease_[v] = es.eigenvalues()[1] > crease_lambda;
        });
    }

    // f(i) for i in [0, n) over the arena; f must only write slot i's own data.
    template <class F>
    void parallel(uint32_t n, F&& f) const {
        run_in_arena(threads_, [&] {
            tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 512),
                              [&](const tbb::blocked_range<uint32_t>& r) {
                                  for (uint32_t i = r.begin(); i != r.end(); ++i) f(i);
                              });
        });
    }

    ImproveStats run() {
        ImproveStats st;
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        if (m_.triangles.empty()) return st;
        CornerTable ct(m_.triangles, nv);
        if (opt_.smoothing_steps > 0) input_creases();
        // After the first sweeps, one smoothing step only unsettles a few edges: on igea and fandisk,
        // 1, 2 or 10 sweeps between steps gave the same mesh.
        auto flips = [&](uint32_t passes) {
            for (uint32_t p = 0; p < passes; ++p) {
                uint64_t f = flip_pass(ct);
                st.flips += f;
                if (f == 0) break;
            }
        };
        const uint32_t between = std::min(opt_.flip_passes, opt_.flip_passes_between);
        for (uint32_t s = 0; s < opt_.smoothing_steps; ++s) {
            flips(s == 0 ? opt_.flip_passes : between);
            st.reverted_moves += smooth_step(ct);
            ++st.smoothing_steps;
            st.fixed_vertices = fixed_count_;
        }
        flips(opt_.flip_passes);
        return st;
    }

private:
    Mesh& m_;
    const ClosestPointIndex& index_;
    const ImproveOptions& opt_;
    int threads_;
    uint32_t fixed_count_ = 0;
    std::vector<uint8_t> input_crease_;
    std::vector<double> tmin_;  // flip passes: sine of each triangle's smallest angle
};

}  // namespace

ImproveStats improve_mesh(Mesh& coarse, const ClosestPointIndex& input_index, const ImproveOptions& opt,
                          int threads) {
    Improver imp(coarse, input_index, opt, threads);
    return imp.run();
}

}  // namespace meshcvd
