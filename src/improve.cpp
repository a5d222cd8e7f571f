#include "improve.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstring>
#include <memory>
#include <vector>

#include "adjacency.hpp"
#include "input_normals.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

// Eigen3 is not yet a CMake dependency (find_package(Eigen3)); its headers include each other relatively.
#include <Eigen/Dense>

namespace meshcvd {

namespace {

constexpr double kPi = 3.14159265358979323846;
// Triangles whose smallest angle is below 10 degrees (this is its sine) are slivers: their normals are
// not trusted.
constexpr double kReliableAngle = 0.17364817766693033;

// Square root as one instruction: std::sqrt keeps errno for negative arguments, for which GCC calls
// libm (in flip_key() at every call, with the live registers spilled around it; torus 1M -> 100k:
// -3% of the clean-up's instructions). The same correctly rounded result.
inline double sqrt_nr(double x) {
#if defined(__SSE2__)
    return _mm_cvtsd_f64(_mm_sqrt_sd(_mm_set_sd(x), _mm_set_sd(x)));
#else
    return std::sqrt(x);
#endif
}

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
    return sqrt_nr(dot(a, a));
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

// f(i) for every i in [0, n), in parallel blocks of `grain` (serially when that is one block). The
// callers' iterations are independent, so the split never changes a result.
template <class F>
void parallel_range(uint32_t n, uint32_t grain, F&& f) {
    if (n <= grain) {
        for (uint32_t i = 0; i < n; ++i) f(i);
        return;
    }
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, grain), [&](const tbb::blocked_range<uint32_t>& r) {
        for (uint32_t i = r.begin(); i != r.end(); ++i) f(i);
    });
}

// ridge_axis(): a ring whose normals spread across the ridge by more than this fraction of their
// spread around the mean normal (second against largest eigenvalue) is a tip, not a ridge. Two sheets
// at dihedral angle theta give tan^2(theta / 2): 0.5 lets ridges of up to 70 degrees slide. On the
// seven shared cases the same output as 1.0 (no ridge that sharp slides), 0.25 keeps 0.03 to 0.07
// degree of the mean min angle gains.
constexpr double kRidgeSpread = 0.5;

// smooth_step(): a sliding crease vertex's target stays within this fraction of the distance between its
// two crease neighbours from each (0.5: their middle). Measured with crease_ring_pull 0.5 on the seven
// shared cases: 0.3 lets elephant's min angle drop 34.26 -> 32.41 (a shortened crease edge), 0.4
// keeps it at 35.04 and every other figure within 0.01 degree of 0.3.
constexpr double kCreaseClamp = 0.4;

// angle_polish(): the weight of Q against the smallest angle's sine in its objective; the sine under
// which a triangle may not get worse (nor another go below it); the sine under which a triangle holds
// its three vertices and their neighbours (both 40 degrees, not polish_angle_deg's 35). Measured below
// (ImproveOptions::angle_polish_rounds).
constexpr double kAnglePolishQ = 0.5;
const double kAnglePolishFloor = std::sin(40.0 * kPi / 180.0);
const double kAnglePolishNear = std::sin(40.0 * kPi / 180.0);
constexpr double kSqrt3 = 1.7320508075688772;
constexpr uint32_t kMaxRing = 24;
constexpr double kAnglePolishStep = 0.05;  // the longest step, in mean edge lengths of the ring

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
inline double min_angle(V3 a, V3 b, V3 c) {
    // Squared lengths and the squared doubled area: one square root instead of four (min_angle was
    // among the top of the profile: flips, smoothing checks and the polish all call it).
    V3 ab = b - a, ac = c - a, bc = c - b;
    const double la2 = dot(bc, bc), lb2 = dot(ac, ac), lc2 = dot(ab, ab);
    V3 n = cross(ab, ac);
    const double area2_sq = dot(n, n);
    if (!(area2_sq > 0) || la2 == 0 || lb2 == 0 || lc2 == 0) return 0;
    // The smallest angle is opposite the shortest edge; its sine is area2 / (product of the two others).
    double s2;
    if (la2 <= lb2 && la2 <= lc2)
        s2 = area2_sq / (lb2 * lc2);
    else if (lb2 <= lc2)
        s2 = area2_sq / (la2 * lc2);
    else
        s2 = area2_sq / (la2 * lb2);
    return s2 >= 1 ? 1.0 : sqrt_nr(s2);
}

// Compact corner table: T[c] is the vertex of corner c = 3t + i; opp[c] is the corner across the edge
// facing c (from T[next c] to T[prev c]), kInvalid where that edge is a boundary, non-manifold, or
// traversed the same way by both triangles. Flips update it in O(1).
struct CornerTable {
    std::vector<uint32_t>& T;
    std::vector<uint32_t> opp;
    std::vector<uint32_t> valence;  // number of distinct edges at each vertex
    std::vector<uint8_t> locked;    // vertex whose triangles do not form one fan: never touched
    bool repeated = false;          // some triangle repeats a vertex (then built by build_general())

    // vt_off, vt: the vertex -> triangle lists of tris (build_vertex_triangles).
    CornerTable(std::vector<uint32_t>& tris, uint32_t nv, const std::vector<uint32_t>& vt_off,
                const std::vector<uint32_t>& vt)
        : T(tris) {
        const uint32_t nc = static_cast<uint32_t>(T.size());
        bool repeated = false;
        for (uint32_t c = 0; c < nc && !repeated; c += 3)
            repeated = T[c] == T[c + 1] || T[c + 1] == T[c + 2] || T[c] == T[c + 2];
        if (repeated) {
            this->repeated = true;
            build_general(nv);
            return;
        }
        build_from_lists(nv, vt_off, vt);
#ifndef NDEBUG
        const std::vector<uint32_t> o = opp, val = valence;
        const std::vector<uint8_t> l = locked;
        build_general(nv);
        assert(o == opp && val == valence && l == locked);
#endif
    }

    // Without triangles of repeated vertices: the same table as build_general() (checked in debug
    // builds), from the vertex -> triangle lists the caller needs anyway, in parallel per vertex.
    // build_general() builds the whole adjacency on a copy and then scans every corner serially:
    // about the same instructions (3% of the clean-up's at torus 1M -> 100k), most of them serial.
    // The edges at v are those to its ring's distinct vertices; an edge's triangles are v's that hold
    // its other end.
    void build_from_lists(uint32_t nv, const std::vector<uint32_t>& vt_off, const std::vector<uint32_t>& vt) {
        const uint32_t nc = static_cast<uint32_t>(T.size());
        opp.assign(nc, kInvalid);
        valence.assign(nv, 0);
        locked.assign(nv, 0);
        // Per vertex v, from its ring's corners (c_i of triangle t_i holding v; its edges at v go to
        // n_i = T[next c_i] and come from p_i = T[prev c_i]): the keys (w, i, whether w is p_i) of
        // every end w, sorted (insertion sort: rings are small), give each edge v-w as a run whose
        // length is its number of triangles. Valence is the number of runs, a run over 2 locks v,
        // and a run of two keys, n_i and p_j, is an edge traversed both ways: the corner facing
        // v -> n_i (prev c_i) is across from the one facing n_j -> v (next c_j). Each corner faces one
        // half-edge, whose start alone writes it.
        parallel_range(nv, 512, [&](uint32_t v) {
            const uint32_t b = vt_off[v], k = vt_off[v + 1] - b;
            constexpr uint32_t kLocal = 32;
            uint32_t local_c[kLocal];
            uint64_t local_key[2 * kLocal];
            std::vector<uint32_t> heap_c;
            std::vector<uint64_t> heap_key;
            uint32_t* c = local_c;
            uint64_t* key = local_key;
            if (k > kLocal) {
                heap_c.resize(k), heap_key.resize(2 * std::size_t(k));
                c = heap_c.data(), key = heap_key.data();
            }
            for (uint32_t i = 0; i < k; ++i) {
                const uint32_t t = vt[b + i];
                c[i] = T[3 * t] == v ? 3 * t : T[3 * t + 1] == v ? 3 * t + 1 : 3 * t + 2;
                key[2 * i] = uint64_t(T[next_corner(c[i])]) << 32 | (2 * i);
                key[2 * i + 1] = uint64_t(T[prev_corner(c[i])]) << 32 | (2 * i + 1);
            }
            const uint32_t m = 2 * k;
            for (uint32_t i = 1; i < m; ++i) {
                const uint64_t x = key[i];
                uint32_t j = i;
                for (; j > 0 && key[j - 1] > x; --j) key[j] = key[j - 1];
                key[j] = x;
            }
            uint32_t val = 0;
            bool lock = false;
            for (uint32_t i = 0, j; i < m; i = j) {
                for (j = i + 1; j < m && key[j] >> 32 == key[i] >> 32; ++j) {
                }
                ++val;
                lock = lock || j - i > 2;
                if (j - i != 2) continue;
                const uint32_t x = uint32_t(key[i]), y = uint32_t(key[i + 1]);
                if ((x & 1) == (y & 1)) continue;  // both n or both p: traversed the same way
                const uint32_t in = (x & 1) ? y >> 1 : x >> 1, ip = (x & 1) ? x >> 1 : y >> 1;
                opp[prev_corner(c[in])] = next_corner(c[ip]);
            }
            valence[v] = val;
            locked[v] = lock ? 1 : 0;
        });
        // Non-manifold fans (not every triangle of v reached from its first corner): locked.
        parallel_range(nv, 512, [&](uint32_t v) {
            if (locked[v] || vt_off[v] == vt_off[v + 1]) return;
            const uint32_t t = vt[vt_off[v]];
            const uint32_t c = T[3 * t] == v ? 3 * t : T[3 * t + 1] == v ? 3 * t + 1 : 3 * t + 2;
            uint32_t n = 0;
            for_each_fan_corner(c, [&](uint32_t) { ++n; });
            if (n != vt_off[v + 1] - vt_off[v]) locked[v] = 1;
        });
    }

    // Any triangles: from the full adjacency.
    void build_general(uint32_t nv) {
        Adjacency adj = build_adjacency(nv, T);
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

// smooth_step()'s per-triangle data (see there). 48 bytes, not a cache line: the moves read it in ring
// order, a stream of 12.8 MB per move at 200k triangles when it was 64 (with the area, half the
// moves' time waited on these loads: torus 1M -> 100k, perf). The area is 0.5 norm(n) (area(): the
// same expression, the same bits) and area > 0 is dot(n, n) > 0 (has_area(): the square root of a
// positive double, halved, is positive), kept apart as a byte per triangle (SmoothBuffers::tok: testing
// it from n in the moves was +5% of the clean-up's instructions at torus 1M -> 100k).
struct TriData {
    V3 n;
    V3 sum;
    bool has_area() const { return dot(n, n) > 0; }
    double area() const { return 0.5 * norm(n); }
};

class Improver {
public:
    // Runs inside the caller's task arena (improve_mesh), so it needs no thread count of its own.
    Improver(Mesh& m, const ClosestPointIndex& index, const ImproveOptions& opt, const std::vector<uint32_t>* seeds)
        : m_(m), index_(index), opt_(opt), seeds_(seeds) {}

    V3 pos(uint32_t v) const {
        const float* p = m_.positions.data() + 3 * std::size_t(v);
        return {p[0], p[1], p[2]};
    }

    // Triangle t's normal times twice its area (not normalized).
    V3 tri_cross(const std::vector<uint32_t>& T, uint32_t t) const {
        const V3 a = pos(T[3 * t]);
        return cross(pos(T[3 * t + 1]) - a, pos(T[3 * t + 2]) - a);
    }

    // Sine of triangle t's smallest angle.
    double tri_min(const std::vector<uint32_t>& T, uint32_t t) const {
        return min_angle(pos(T[3 * t]), pos(T[3 * t + 1]), pos(T[3 * t + 2]));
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

    // Whether the edge of corner c0 (c0 < opp[c0]) should flip, as a key: 0 for no, else higher keys
    // are better flips (the gain in the pair's smaller minimum-angle sine, then the lower corner).
    // Reads the mesh only, so all edges can be judged at once.
    uint64_t flip_key(const CornerTable& ct, uint32_t c0, double cos_max) const {
        const std::vector<uint32_t>& T = ct.T;
        uint32_t d0 = ct.opp[c0];
        if (d0 == kInvalid || d0 < c0) return 0;
        uint32_t n0 = next_corner(c0), p0 = prev_corner(c0);
        uint32_t vc = T[c0], va = T[n0], vb = T[p0], vd = T[d0];
        assert(T[next_corner(d0)] == vb && T[prev_corner(d0)] == va);
        double* lim = fc_lim_.data() + c0;
        // Rejections by the topology alone hold until a flip near the edge (which clears lim).
        *lim = HUGE_VAL;
        if (vc == vd || ct.locked[va] || ct.locked[vb] || ct.locked[vc] || ct.locked[vd]) return 0;
        if (ct.valence[va] <= 3 || ct.valence[vb] <= 3) return 0;
        *lim = -1;
        V3 a = pos(va), b = pos(vb), c = pos(vc), d = pos(vd);
        // Old pair (a, b, c), (b, a, d); new pair (c, a, d), (d, b, c).
        V3 o0 = cross(b - a, c - a), o1 = cross(a - b, d - b);
        const bool near_sector =
            !sector_v_.empty() && (sector_v_[va] | sector_v_[vb] | sector_v_[vc] | sector_v_[vd]) != 0;
        const bool sector =
            near_sector && (sector_live_[va] | sector_live_[vb] | sector_live_[vc] | sector_live_[vd]) != 0;
        const int e_val =
            sector ? sector_valence_error(ct, c0, d0, o0, o1)
                   : valence_error(int(ct.valence[va]), int(ct.valence[vb]), int(ct.valence[vc]), int(ct.valence[vd]));
        const bool delaunay_only = !(opt_.valence_flips && e_val < 0);
        if (delaunay_only) {
            // The usual case first, without square roots: both opposite angles acute and one
            // cotangent alone over 0.05 passes the test below (was about a third of the flip time).
            const double dc = dot(a - c, b - c), dd = dot(a - d, b - d), s0 = dot(o0, o0), s1 = dot(o1, o1);
            if (dc >= 0 && dd >= 0 && s0 > 0 && s1 > 0 && (dc * dc > 0.0025 * s0 || dd * dd > 0.0025 * s1)) {
                // (A sector's valence error reads the rings' shape, which the limit does not bound.)
                if (fc_compute_ && !near_sector) *lim = rejection_limit(a, b, c, d, dc, dd, s0, s1, va, vb, vc, vd);
                return 0;
            }
        }
        return flip_key_rest(ct, c0, d0, e_val, cos_max);
    }

    // Triangles and target of the sector of corner x0's vertex v that holds x0's triangle, where v's
    // fan splits into two sectors: exactly two of its edges are crease edges of the coarse mesh (the
    // surface bends there by more than the feature angle) or boundary edges. The target is the
    // sector's angle at v over 60 degrees (at least 1): the count of equilateral triangles that fill
    // it. False (and nothing written) otherwise: a smooth ring, or a corner or the tip of a spike
    // (where every edge can be a crease: horse -> 5000's ear tip went to valence 3, 10.9 degrees).
    bool sector_of(const CornerTable& ct, uint32_t x0, int* count, int* target) const {
        const std::vector<uint32_t>& T = ct.T;
        const uint32_t v = T[x0];
        const V3 p = pos(v);
        auto tri_normal = [&](uint32_t x) { return tri_cross(T, x / 3); };
        auto corner_angle = [&](uint32_t x) {
            const V3 u = pos(T[next_corner(x)]) - p, w = pos(T[prev_corner(x)]) - p;
            return std::atan2(norm(cross(u, w)), dot(u, w));
        };
        auto crease = [&](V3 n0, V3 n1) {
            return dot(n0, n1) < cos_feature_ * norm(n0) * norm(n1);
        };
        int n = 1, stops = 0;
        double angle = corner_angle(x0);
        // One way: across the edge (v, T[next x]) (faced by prev x), v sits at prev(opp) (as in
        // for_each_fan_corner); the other way across (v, T[prev x]), v at next(opp). A closed fan is
        // walked once the first way; its triangles after the last stop belong to x0's sector too.
        for (int dir = 0; dir < 2; ++dir) {
            uint32_t x = x0;
            V3 nx = tri_normal(x);
            bool in_sector = true;
            int tail_n = 0;
            double tail_angle = 0;
            for (uint32_t guard = 0;; ++guard) {
                if (guard > 64) return false;
                const uint32_t o = ct.opp[dir == 0 ? prev_corner(x) : next_corner(x)];
                if (o == kInvalid) {
                    ++stops;
                    break;
                }
                const uint32_t y = dir == 0 ? prev_corner(o) : next_corner(o);
                const V3 ny = tri_normal(y);
                if (crease(nx, ny)) {
                    ++stops;
                    in_sector = false;
                    tail_n = 0, tail_angle = 0;
                }
                if (y == x0) {
                    if (stops < 2 || stops > 3) return false;
                    *count = n + tail_n;
                    *target = std::max(1, int(std::lround((angle + tail_angle) * (3.0 / kPi))));
                    return true;
                }
                const double ay = corner_angle(y);
                if (in_sector)
                    ++n, angle += ay;
                else
                    ++tail_n, tail_angle += ay;
                x = y, nx = ny;
            }
        }
        if (stops < 2 || stops > 3) return false;
        *count = n;
        *target = std::max(1, int(std::lround(angle * (3.0 / kPi))));
        return true;
    }

    // valence_error() where one of the quad's vertices may lie on a crease or a boundary
    // (sector_v_): there each side of the crease (each sector of its fan) should hold its own number
    // of triangles (a crease vertex of fandisk of valence 6 split 2 + 4 has a side of two 90-degree
    // triangles), so that vertex's term is its sector's triangle count against the sector's target.
    // The pair is flat (a bent pair's edge a-b may be a crease itself: then plain valences); o0, o1 are
    // its triangles' normals as flip_key() has them.
    int sector_valence_error(const CornerTable& ct, uint32_t c0, uint32_t d0, V3 o0, V3 o1) const {
        const std::vector<uint32_t>& T = ct.T;
        const uint32_t n0 = next_corner(c0), p0 = prev_corner(c0);
        const uint32_t vc = T[c0], va = T[n0], vb = T[p0], vd = T[d0];
        int val[4] = {int(ct.valence[va]), int(ct.valence[vb]), int(ct.valence[vc]), int(ct.valence[vd])};
        int tgt[4] = {6, 6, 6, 6};
        if (!(dot(o0, o1) < cos_feature_ * norm(o0) * norm(o1))) {
            const uint32_t corner[4] = {n0, p0, c0, d0};
            const uint32_t vert[4] = {va, vb, vc, vd};
            for (int i = 0; i < 4; ++i)
                if (sector_live_[vert[i]]) sector_of(ct, corner[i], &val[i], &tgt[i]);
        }
        auto e = [](int x) { return x * x; };
        return e(val[0] - 1 - tgt[0]) + e(val[1] - 1 - tgt[1]) + e(val[2] + 1 - tgt[2]) + e(val[3] + 1 - tgt[3]) -
               e(val[0] - tgt[0]) - e(val[1] - tgt[1]) - e(val[2] - tgt[2]) - e(val[3] - tgt[3]);
    }

    // How far the pre-test's rejection above holds: it stays a rejection while the sum of the four
    // vertices' displacements since now (fc_disp_, summed the same way) stays under the returned
    // value (-1: not kept). Most edges are far from flipping and the smoothing's later moves are
    // small, so most edges are not judged again at each flip call (the judging of all edges after
    // every smoothing step was a fifth of the clean-up's instructions). Conservative bound, so the
    // same flips as judging every edge: the rejection region is theta_c, theta_d in (0, 90] degrees
    // with one of them under theta0 = atan(20) (cot theta > 0.05); its margin m is bounded below with
    // x >= sin x (the sines and cosines of the two angles), and a displacement sum S turns each side
    // of an angle by at most asin(S / L) (L the shortest of the four sides), so the angles change by
    // at most 2 asin(S / L): S < L sin(m / 2) keeps them in the region. A factor 0.9 (in the 0.45)
    // and the 1e-8 absorb the rounding of the test and of these sums (the test's own rounding
    // matters only within about 1e-15 of its thresholds).
    double rejection_limit(V3 a, V3 b, V3 c, V3 d, double dc, double dd, double s0, double s1, uint32_t va,
                           uint32_t vb, uint32_t vc, uint32_t vd) const {
        const double lac = norm(a - c), lbc = norm(b - c), lad = norm(a - d), lbd = norm(b - d);
        const double pc = lac * lbc, pd = lad * lbd;
        if (!(pc > 0) || !(pd > 0)) return -1;
        const double cos_c = dc / pc, sin_c = sqrt_nr(s0) / pc, cos_d = dd / pd, sin_d = sqrt_nr(s1) / pd;
        // sin and cos of theta0 = atan(20).
        constexpr double kSin0 = 0.99875233887784, kCos0 = 0.049937616943892;
        const double below0 = std::max(kSin0 * cos_c - kCos0 * sin_c, kSin0 * cos_d - kCos0 * sin_d);
        const double m = std::min({sin_c, sin_d, cos_c, cos_d, below0}) - 1e-8;
        if (!(m > 1e-8)) return -1;
        // L sin(m / 2) >= L m (1 - m^2 / 24) / 2, m <= 1.
        const double slack = 0.45 * std::min({lac, lbc, lad, lbd}) * m * (1 - m * m * (1.0 / 24));
        const double base = disp_sum(va, vb, vc, vd);
        if (!(slack > 1e-9 * base)) return -1;
        return base + slack;
    }

    double disp_sum(uint32_t va, uint32_t vb, uint32_t vc, uint32_t vd) const {
        return ((fc_disp_[va] + fc_disp_[vb]) + fc_disp_[vc]) + fc_disp_[vd];
    }

    // The rest of flip_key, for the few edges (5% on torus 1M -> 100k) its pre-tests keep: apart, so
    // that the pre-tests run in a small frame (flip_key was a fifth of the clean-up's instructions,
    // mostly its prologue and spills around the pre-test). Recomputes the same values (same bits).
    __attribute__((noinline)) uint64_t flip_key_rest(const CornerTable& ct, uint32_t c0, uint32_t d0, int e_val,
                                                     double cos_max) const {
        const std::vector<uint32_t>& T = ct.T;
        uint32_t n0 = next_corner(c0), p0 = prev_corner(c0);
        uint32_t vc = T[c0], va = T[n0], vb = T[p0], vd = T[d0];
        V3 a = pos(va), b = pos(vb), c = pos(vc), d = pos(vd);
        V3 o0 = cross(b - a, c - a), o1 = cross(a - b, d - b);
        const bool delaunay_only = !(opt_.valence_flips && e_val < 0);
        double lo0 = 0, lo1 = 0;
        if (delaunay_only) lo0 = norm(o0), lo1 = norm(o1);
        // Unless the valences gain, only a flip of a non-Delaunay edge can raise the smaller angle
        // (Lawson: in the plane, the Delaunay diagonal of a convex quad maximizes it). An edge whose
        // opposite angles sum clearly under 180 degrees (cot c + cot d > 0.05) is skipped before the
        // two min_angle calls: most edges, and this was most of the flip time.
        if (delaunay_only && lo0 > 0 && lo1 > 0 && dot(a - c, b - c) / lo0 + dot(a - d, b - d) / lo1 > 0.05)
            return 0;
        // Every test below only rejects, so their order does not change the key: the angle test first,
        // the square roots of the normal tests only for the flips that pass it (valence candidates
        // skip the Delaunay pre-test above and were most of flip_key's time).
        // The old pair's smallest angles only now, for the few edges that get here (a pass over all
        // triangles at each of the ~20 flip calls cost more than the tests themselves).
        const double m_old0 = tri_min(T, c0 / 3), m_old1 = tri_min(T, d0 / 3);
        const double q_old = std::min(m_old0, m_old1);
        const double q_new = std::min(min_angle(c, a, d), min_angle(d, b, c));
        // A margin so that near-cocircular quads do not flip back and forth between passes.
        // Min-angle flips (Delaunay-like), and, when valence_flips, flips that bring the four
        // valences closer to 6 at a bounded angle cost: irregular valences cap what smoothing can
        // reach. The two rules are made consistent so that no flip undoes another: a valence flip
        // costs at most a factor kValenceCost of the smaller minimum angle, and a min-angle flip
        // that raises the valence error must gain more than that factor.
        bool better;
        if (!opt_.valence_flips)
            better = q_new > q_old + 1e-4;
        else
            better =
                (e_val < 0 && q_new >= kValenceCost * q_old && (q_new >= valence_floor_ || q_new >= q_old)) ||
                (e_val == 0 && q_new > q_old + 1e-4) || (q_new * kValenceCost > q_old + 1e-4);
        if (!better) return 0;
        if (!delaunay_only) lo0 = norm(o0), lo1 = norm(o1);
        V3 w0 = cross(a - c, d - c), w1 = cross(b - d, c - d);
        double lw0 = norm(w0), lw1 = norm(w1);
        if (!(lw0 > 0) || !(lw1 > 0)) return 0;
        // Never across a crease or a fold: the old and the new pair must both be nearly flat, and the
        // new triangles must face the way the old ones did. A sliver's normal says nothing about the
        // surface (three nearly collinear points on a curve span a plane across it), so slivers are
        // left out of the old-pair test, and when both are slivers the rings of a and b decide.
        const bool ok0 = lo0 > 0 && m_old0 >= kReliableAngle, ok1 = lo1 > 0 && m_old1 >= kReliableAngle;
        // A bent pair flips only on bend_flip_ok()'s terms; its input queries go last.
        const bool bent = ok0 && ok1 && dot(o0, o1) < cos_max * lo0 * lo1;
        if (bent && (!(q_old < bend_sine_) || !(q_new > q_old + 0.05))) return 0;
        if (dot(w0, w1) < cos_max * lw0 * lw1) return 0;
        V3 ref = o0 + o1;  // area-weighted
        if ((!ok0 && !ok1) || (bent && dot(o0, o1) < 0)) ref = ring_normal(ct, n0) + ring_normal(ct, p0);
        double lref = norm(ref);
        if (!(lref > 0)) return 0;
        if (dot(w0, ref) < cos_max * lw0 * lref || dot(w1, ref) < cos_max * lw1 * lref) return 0;
        if (ct.has_edge(c0, vd)) return 0;  // would duplicate an edge: non-manifold
        if (bent && !bend_flip_ok(a, b, c, d)) return 0;
        // Valence flips first (they are the ones a min-angle flip next to them could spoil), then by gain.
        float score = float(q_new - q_old + (e_val < 0 ? 4.0 : 2.0));
        uint32_t bits;
        std::memcpy(&bits, &score, sizeof bits);  // positive floats order as their bits
        return (uint64_t(bits) << 32) | uint64_t(0xffffffffu - c0);
    }

    // A flip out of a bent pair (its normals further apart than flip_max_normal_angle_deg) into a flat
    // one, after the smoothing only (bend_sine_ > 0): the pair's worse triangle is poor (under
    // bend_sine_) and gains clearly, and the new edge c-d is no farther from the input than the old
    // edge a-b (midpoints), so the flip does not cut a crease of the input (there a-b lies on the
    // input and c-d's middle is off it). Such pairs are left by the dual where held or sliding crease
    // vertices meet (horse -> 5000: 18.4 -> 35.8 degrees, the old pair bent by 46 degrees).
    // (The angle terms are tested in flip_key_rest(), before the other tests; the queries here after.)
    bool bend_flip_ok(V3 a, V3 b, V3 c, V3 d) const {
        const V3 mab = 0.5 * (a + b), mcd = 0.5 * (c + d);
        const double lab = norm(b - a), lcd = norm(d - c);
        const double pab[3] = {mab.x, mab.y, mab.z}, pcd[3] = {mcd.x, mcd.y, mcd.z};
        const ClosestPointIndex::HitD hcd = index_.closest_within(pcd, 0.5 * lcd);
        if (hcd.triangle == kInvalid) return false;
        const ClosestPointIndex::HitD hab = index_.closest_within(pab, lab);
        const double dab = hab.triangle == kInvalid ? lab : std::sqrt(hab.distance2);
        // (0.02 |c-d| of slack instead of 0.005: armadillo_43k -> 500's Hausdorff 3.49% -> 3.52%.)
        return std::sqrt(hcd.distance2) <= std::max(dab, 0.005 * lcd);
    }

    // Flips edge c0 -> (c, d). t0 = (c, a, d) keeps corners c0 n0 p0, t1 = (d, b, c) keeps d0 n1 p1.
    // Writes only the two triangles, the opp slots of their outer neighbours and the four vertices'
    // valences: flips with pairwise disjoint vertices can run at once.
    void apply_flip(CornerTable& ct, uint32_t c0) {
        std::vector<uint32_t>& T = ct.T;
        uint32_t d0 = ct.opp[c0];
        uint32_t n0 = next_corner(c0), p0 = prev_corner(c0), n1 = next_corner(d0), p1 = prev_corner(d0);
        uint32_t vc = T[c0], va = T[n0], vb = T[p0], vd = T[d0];
        uint32_t x1 = ct.opp[n0], x3 = ct.opp[n1];
        T[p0] = vd;
        T[p1] = vc;
        ct.opp[c0] = x3;
        if (x3 != kInvalid) ct.opp[x3] = c0;
        ct.opp[d0] = x1;
        if (x1 != kInvalid) ct.opp[x1] = d0;
        ct.opp[n0] = n1;
        ct.opp[n1] = n0;
        if (!tri_dirty_.empty()) tri_dirty_[c0 / 3] = tri_dirty_[d0 / 3] = 1;
        --ct.valence[va];
        --ct.valence[vb];
        ++ct.valence[vc];
        ++ct.valence[vd];
    }

    // Edge flips in parallel rounds, deterministic at any thread count: every active edge is judged
    // on the same mesh (flip_key), a candidate flips when its key is the largest of all candidates at
    // each of its four vertices (so the flips of a round share no vertex and do not interact), and the
    // next round judges only the edges near a flip and the candidates that waited. At most max_rounds
    // rounds; returns the number of flips.
    // When `moved` is given (vertices moved since the last call) and that call ran until no edge was
    // left to judge, only the edges that can have changed are judged at first: an edge's key reads
    // the positions of its quad and of its two ends' rings, so the edges at the closed 1-rings of
    // the moved vertices. Same flips as judging all edges (most of which cannot flip).
    uint64_t flip_rounds(CornerTable& ct, uint32_t max_rounds, const std::vector<uint8_t>* moved = nullptr) {
        const double cos_max = std::cos(opt_.flip_max_normal_angle_deg * kPi / 180.0);
        std::vector<uint32_t>& T = ct.T;
        const uint32_t nc = static_cast<uint32_t>(T.size());
        const uint32_t nv = static_cast<uint32_t>(ct.valence.size());
        std::vector<uint32_t>& active = fr_active_;
        active.clear();
        emark_.resize(nc, 0);  // zero between calls: every use clears its marks
        // Displacements since the last call (the triangle inequality bounds the displacement since any
        // earlier call by their sum); the 1 + 1e-9 covers their rounding.
        ++fc_calls_;
        if (fc_snap_.size() != m_.positions.size()) {
            fc_snap_ = m_.positions;
            fc_disp_.assign(nv, 0.0);
            fc_lim_.assign(nc, -1.0);
        } else {
            parallel(nv, [&](uint32_t v) {
                float* q = fc_snap_.data() + 3 * std::size_t(v);
                const V3 p = pos(v), o{q[0], q[1], q[2]};
                if (p.x == o.x && p.y == o.y && p.z == o.z) return;
                fc_disp_[v] += norm(p - o) * (1 + 1e-9);
                q[0] = float(p.x), q[1] = float(p.y), q[2] = float(p.z);
            });
        }
        // The sector vertices whose fan has two or three stop edges at the start of this call
        // (sector_of() walks only theirs: most crease candidates of a scan, as the Dragon's, have
        // none, and their walks would come to nothing at every judgement). Each interior edge at v
        // is v -> T[next c] at one corner c of v; a boundary edge is met from its one triangle at
        // either end.
        // (The corners' tests in parallel per triangle, then per vertex; serial sums per corner only
        // with triangles that repeat a vertex.)
        if (!sector_v_.empty()) {
            std::vector<uint8_t>& stop = fr_stop_;
            stop.resize(nc);
            parallel(nc / 3, [&](uint32_t t) {
                for (uint32_t c = 3 * t; c < 3 * t + 3; ++c) {
                    stop[c] = 0;
                    if (!sector_v_[T[c]]) continue;
                    const uint32_t o = ct.opp[prev_corner(c)];
                    bool s = o == kInvalid || ct.opp[next_corner(c)] == kInvalid;
                    if (o != kInvalid) {
                        const V3 n0 = tri_cross(T, t), n1 = tri_cross(T, o / 3);
                        s = s || dot(n0, n1) < cos_feature_ * norm(n0) * norm(n1);
                    }
                    stop[c] = s;
                }
            });
            const double cos_fold = std::cos(opt_.sector_fold_angle_deg * kPi / 180.0);
            if (!ct.repeated) {
                // Per vertex, in parallel, from its triangle list: ascending, so the normals are summed
                // in the corner order of the serial passes below (one corner per triangle), the same
                // bits (those passes were serial work at every flip call: Dragon -> 20000).
                sector_live_.resize(nv);
                ensure_vertex_triangles();
                const std::vector<uint32_t>& vt_off = sb_.vt_off;
                const std::vector<uint32_t>& vt = sb_.vt;
                parallel(nv, [&](uint32_t v) {
                    sector_live_[v] = 0;
                    if (!sector_v_[v]) return;
                    auto corner = [&](uint32_t t) {
                        return T[3 * t] == v ? 3 * t : T[3 * t + 1] == v ? 3 * t + 1 : 3 * t + 2;
                    };
                    uint32_t n = 0;
                    for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                        if (stop[corner(vt[i])] && n < 4) ++n;
                    if (!(n >= 2 && n <= 3)) return;
                    if (opt_.sector_fold_angle_deg < 180.0) {
                        V3 nr{0, 0, 0};
                        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) nr = nr + tri_cross(T, vt[i]);
                        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                            const V3 nt = tri_cross(T, vt[i]);
                            if (!(dot(nt, nr) > cos_fold * norm(nt) * norm(nr))) return;
                        }
                    }
                    sector_live_[v] = 1;
                });
            } else {
                sector_live_.assign(nv, 0);
                for (uint32_t c = 0; c < nc; ++c)
                    if (stop[c] && sector_live_[T[c]] < 4) ++sector_live_[T[c]];
                parallel(nv, [&](uint32_t v) { sector_live_[v] = sector_live_[v] >= 2 && sector_live_[v] <= 3; });
            }
            if (ct.repeated && opt_.sector_fold_angle_deg < 180.0) {
                // A fan folded onto itself (a tangle the manifold repair left, untangle.hpp) has no
                // sides to count: its "creases" are the fold, and the sector targets moved the
                // Dragon's tangles to where untangle_mesh() could not lift them (ImproveOptions::
                // sector_fold_angle_deg). Normals summed serially (deterministic), per corner.
                std::vector<V3>& nsum = fr_nsum_;
                nsum.assign(nv, V3{0, 0, 0});
                auto tri_n = [&](uint32_t t) { return tri_cross(T, t); };
                for (uint32_t c = 0; c < nc; ++c)
                    if (sector_live_[T[c]]) nsum[T[c]] = nsum[T[c]] + tri_n(c / 3);
                for (uint32_t c = 0; c < nc; ++c) {
                    const uint32_t v = T[c];
                    if (!sector_live_[v]) continue;
                    const V3 nt = tri_n(c / 3), nr = nsum[v];
                    if (!(dot(nt, nr) > cos_fold * norm(nt) * norm(nr))) sector_live_[v] = 0;
                }
            }
        }
        // An edge whose last rejection still holds would get key 0: left out of the rounds (key-0
        // edges take no part in them).
        auto held_back = [&](uint32_t c) {
            if (!opt_.flip_rejection_cache) return false;
            const double l = fc_lim_[c];
            if (l < 0) return false;
            return disp_sum(T[next_corner(c)], T[prev_corner(c)], T[c], T[ct.opp[c]]) < l;
        };
        if (moved && flips_converged_) {
            std::vector<uint8_t>& ring = fr_ring_;
            ring.assign(nv, 0);
            for (uint32_t c = 0; c < nc; c += 3)
                if ((*moved)[T[c]] || (*moved)[T[c + 1]] || (*moved)[T[c + 2]])
                    ring[T[c]] = ring[T[c + 1]] = ring[T[c + 2]] = 1;
            for (uint32_t c = 0; c < nc; c += 3)
                if (ring[T[c]] || ring[T[c + 1]] || ring[T[c + 2]])
                    for (uint32_t y = c; y < c + 3; ++y)
                        if (ct.opp[y] != kInvalid) emark_[std::min(y, ct.opp[y])] = 1;
            for (uint32_t c = 0; c < nc; ++c)
                if (emark_[c]) emark_[c] = 0, held_back(c) ? void() : active.push_back(c);
        }
        // Per-vertex scratch kept across calls (zero between rounds: every round clears what it set);
        // fresh arrays cost page faults at each of the ~20 calls (large N).
        if (vmax_size_ != nv) {
            vmax_.reset(new std::atomic<uint64_t>[nv]);
            for (uint32_t v = 0; v < nv; ++v) vmax_[v].store(0, std::memory_order_relaxed);
            vmax_size_ = nv;
            touched_.assign(nv, 0);
        }
        std::atomic<uint64_t>* vmax = vmax_.get();
        std::vector<uint8_t>& touched = touched_;
        std::vector<uint64_t>& key = fr_key_;
        std::vector<uint8_t>& sel = fr_sel_;
        std::vector<uint8_t>& wait = fr_wait_;
        auto quad = [&](uint32_t c0, uint32_t* v) {
            v[0] = T[c0], v[1] = T[next_corner(c0)], v[2] = T[prev_corner(c0)], v[3] = T[ct.opp[c0]];
        };
        // A candidate's key, as the largest at each of its four vertices so far.
        auto offer = [&](uint32_t c0, uint64_t k) {
            uint32_t v[4];
            quad(c0, v);
            for (uint32_t x : v) {
                uint64_t cur = vmax[x].load(std::memory_order_relaxed);
                while (cur < k && !vmax[x].compare_exchange_weak(cur, k, std::memory_order_relaxed)) {
                }
            }
        };
        // Limits only where they pay: not in the first call (the first smoothing moves are large:
        // 0.3% of its limits held) nor in the later rounds of a call (edges near flips, whose
        // limits the next flips clear); torus 1M -> 100k: -2.5% of the clean-up's instructions.
        // Without `moved`, the first round judges every edge not held back in the same pass over the
        // corners that finds them (fixed chunks, so the same list at any thread count), and keeps only
        // the candidates as its active list: the rest of a round reads the candidates alone, and a
        // list of the judged edges (a compaction, then a judging pass rereading their corners) was
        // most of the first round's memory traffic.
        bool judged_first = false;
        if (!(moved && flips_converged_)) {
            auto edge_kept = [&](uint32_t c) { return ct.opp[c] != kInvalid && c < ct.opp[c] && !held_back(c); };
            if (max_rounds == 0) {
                compact_once(nc, active, fr_scratch_, edge_kept);
            } else {
                fc_compute_ = fc_calls_ > 1;
                judged_first = true;
                const uint32_t nch = (nc + kChunk - 1) / kChunk;
                std::vector<uint32_t>& sc = fr_scratch_;
                std::vector<uint64_t>& sk = fr_scratch_key_;
                if (sc.size() < nc) sc.resize(nc);
                if (sk.size() < nc) sk.resize(nc);
                std::vector<uint32_t> start(nch + 1, 0), judged(nch, 0);
                parallel_range(nch, 1, [&](uint32_t k) {
                    uint32_t m = k * kChunk, nj = 0;
                    for (uint32_t c = k * kChunk, e = std::min(nc, c + kChunk); c < e; ++c) {
                        if (!edge_kept(c)) continue;
                        ++nj;
                        const uint64_t kk = flip_key(ct, c, cos_max);
                        if (!kk) continue;
                        offer(c, kk);
                        sc[m] = c, sk[m] = kk, ++m;
                    }
                    start[k + 1] = m - k * kChunk;
                    judged[k] = nj;
                });
                for (uint32_t k = 0; k < nch; ++k) start[k + 1] += start[k], judged_ += judged[k];
                active.resize(start[nch]);
                key.resize(start[nch]);
                parallel_range(nch, 1, [&](uint32_t k) {
                    const std::size_t from = std::size_t(k) * kChunk, n = start[k + 1] - start[k];
                    std::copy(sc.begin() + from, sc.begin() + from + n, active.begin() + start[k]);
                    std::copy(sk.begin() + from, sk.begin() + from + n, key.begin() + start[k]);
                });
            }
        }
        uint64_t flips = 0;
        for (uint32_t round = 0; round < max_rounds && !active.empty(); ++round) {
            const uint32_t na = static_cast<uint32_t>(active.size());
            if (!(judged_first && round == 0)) {
                judged_ += na;
                fc_compute_ = fc_calls_ > 1 && round == 0;
                key.assign(na, 0);
                parallel(na, [&](uint32_t i) {
                    uint64_t k = flip_key(ct, active[i], cos_max);
                    key[i] = k;
                    if (k) offer(active[i], k);
                });
            }
            sel.assign(na, 0);
            // The candidates (nonzero keys: a few percent of the judged edges), ascending: the passes
            // below skipped every other slot.
            std::vector<uint32_t>& cand = fr_cand_;
            cand.clear();
            compact(na, cand, [&](uint32_t i) { return key[i] != 0; });
            const uint32_t ncand = static_cast<uint32_t>(cand.size());
            parallel(ncand, [&](uint32_t j) {
                const uint32_t i = cand[j];
                uint32_t v[4];
                quad(active[i], v);
                bool win = true;
                for (uint32_t x : v) win = win && vmax[x].load(std::memory_order_relaxed) == key[i];
                sel[i] = win;
            });
            parallel(ncand, [&](uint32_t j) {
                const uint32_t i = cand[j];
                uint32_t v[4];
                quad(active[i], v);
                for (uint32_t x : v) vmax[x].store(0, std::memory_order_relaxed);
                if (!sel[i]) return;
                for (uint32_t x : v) touched[x] = 1;  // distinct per selected flip: no race
            });
            uint64_t round_flips = 0;
            parallel(ncand, [&](uint32_t j) {
                if (sel[cand[j]]) apply_flip(ct, active[cand[j]]);
            });
            // Next round: the waiting candidates away from this round's flips, and every edge of the
            // triangles around a flipped quad's vertices (their valences, triangles or edges changed).
            // (The test of the waiting candidates is parallel, its gathering a serial scan of bytes: the
            // first round of each call is over all edges.)
            wait.assign(na, 0);
            parallel(ncand, [&](uint32_t j) {
                const uint32_t i = cand[j];
                if (sel[i]) return;
                uint32_t v[4];
                quad(active[i], v);
                wait[i] = !touched[v[0]] && !touched[v[1]] && !touched[v[2]] && !touched[v[3]];
            });
            std::vector<uint32_t>& next = fr_next_;
            next.clear();
            std::vector<uint32_t>& flipped = fr_flipped_;
            flipped.clear();
            // Both in ascending order of the judged slot, as cand is.
            for (uint32_t i : cand)
                if (sel[i]) flipped.push_back(i);
            for (uint32_t i : cand)
                if (wait[i]) next.push_back(i);
            for (uint32_t& e : next) e = active[e], emark_[e] = 1;
            round_flips = flipped.size();
            for (uint32_t i : flipped) {
                const uint32_t c0 = active[i], n0 = next_corner(c0), p0 = prev_corner(c0);
                // After the flip, corners c0 (c), n0 (a), p0 (d) and, across, n1 (b) hold the four
                // vertices.
                const uint32_t n1 = ct.opp[n0];
                for (uint32_t start : {c0, n0, p0, n1})
                    ct.for_each_fan_corner(start, [&](uint32_t x) {
                        const uint32_t t3 = x - x % 3;
                        for (uint32_t y = t3; y < t3 + 3; ++y) {
                            uint32_t o = ct.opp[y];
                            if (o == kInvalid) continue;
                            const uint32_t e = std::min(y, o);
                            fc_lim_[y] = fc_lim_[o] = -1;  // its quad or valences changed
                            if (!emark_[e]) emark_[e] = 1, next.push_back(e);
                        }
                    });
            }
            for (uint32_t i : flipped) {
                const uint32_t c0 = active[i], n0 = next_corner(c0), p0 = prev_corner(c0), n1 = ct.opp[n0];
                touched[T[c0]] = touched[T[n0]] = touched[T[p0]] = touched[T[n1]] = 0;
                // For refresh_vertex_triangles(): t0 = (c, a, d) and t1 = (d, b, c) now, so c gained t1,
                // d gained t0, a and b each lost one.
                vt_log_.push_back(uint64_t(T[c0]) << 32 | (n1 / 3));
                vt_log_.push_back(uint64_t(T[p0]) << 32 | (c0 / 3));
                vt_log_.push_back(uint64_t(T[n0]) << 32 | kInvalid);
                vt_log_.push_back(uint64_t(T[n1]) << 32 | kInvalid);
            }
            // Distinct already (marked): in corner order by a scan of the marks when many (the first
            // round of a call can gather a million), else by a sort.
            if (next.size() > nc / 32) {
                // (In parallel fixed chunks: the same list at any thread count; keep() runs once per
                // slot, so it clears the mark it reads.)
                next.clear();
                compact_once(nc, next, fr_scratch_, [&](uint32_t c) {
                    if (!emark_[c]) return false;
                    emark_[c] = 0;
                    return true;
                });
            } else {
                std::sort(next.begin(), next.end());
                for (uint32_t e : next) emark_[e] = 0;
            }
            active.swap(next);
            flips += round_flips;
            if (round_flips) ++flip_epoch_;
        }
        flips_converged_ = active.empty();
        return flips;
    }

    // The point of v's tangent plane (normal n) that minimizes the sum over v's triangles (v, b, c) of
    // E = (|v-b|^2 + |v-c|^2 + |b-c|^2) / A, A the area projected on n: the inverse of the mean-ratio
    // quality, 1 for an equilateral triangle. E is convex in v where every A > 0 (2|v-m|^2/A plus
    // |b-c|^2/2/A with A affine: quadratic-over-linear), so damped Newton steps from the current
    // position stay inside the ring's kernel. The uniform Laplacian only evens the neighbours out;
    // this weighs each triangle by how poor it is. False if the ring has no valid start.
    bool mean_ratio_target(const std::vector<uint32_t>& T, const std::vector<uint32_t>& vt_off,
                           const std::vector<uint32_t>& vt, uint32_t v, V3 n, V3* out) const {
        V3 e1 = std::fabs(n.x) < 0.9 ? cross(n, V3{1, 0, 0}) : cross(n, V3{0, 1, 0});
        e1 = (1.0 / norm(e1)) * e1;
        const V3 e2 = cross(n, e1), p = pos(v);
        // Ring in v's tangent frame (b, c relative to p), per triangle its 2D edge b->c and depths.
        struct Edge {
            double bx, by, cx, cy, hb, hc;
        };
        Edge ring[32];
        uint32_t m = 0;
        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
            const uint32_t* tv = &T[3 * vt[i]];
            const uint32_t k = tv[0] == v ? 0 : tv[1] == v ? 1 : 2;
            V3 b = pos(tv[(k + 1) % 3]) - p, c = pos(tv[(k + 2) % 3]) - p;
            if (m == 32) return false;
            ring[m++] = {dot(b, e1), dot(b, e2), dot(c, e1), dot(c, e2), dot(b, n), dot(c, n)};
        }
        // E and its gradient and Hessian at (x, y) in the frame; false if a triangle is not positive.
        auto eval = [&](double x, double y, double* E, double* g, double* H) {
            *E = 0;
            g[0] = g[1] = H[0] = H[1] = H[2] = 0;
            for (uint32_t i = 0; i < m; ++i) {
                const Edge& r = ring[i];
                const double bx = r.bx - x, by = r.by - y, cx = r.cx - x, cy = r.cy - y;
                const double A = 0.5 * (bx * cy - by * cx);
                if (!(A > 0)) return false;
                const double dbx = r.bx - r.cx, dby = r.by - r.cy;
                const double S = bx * bx + by * by + r.hb * r.hb + cx * cx + cy * cy + r.hc * r.hc +
                                 dbx * dbx + dby * dby + (r.hb - r.hc) * (r.hb - r.hc);
                // dS/dx = -2 (b - x) - 2 (c - x); dA/dx = 0.5 (b - c) x n in the frame: (dby, -dbx) / 2.
                const double sx = -2 * (bx + cx), sy = -2 * (by + cy);
                const double ax = 0.5 * dby, ay = -0.5 * dbx;
                const double iA = 1.0 / A, iA2 = iA * iA, iA3 = iA2 * iA;
                *E += S * iA;
                g[0] += sx * iA - S * ax * iA2;
                g[1] += sy * iA - S * ay * iA2;
                H[0] += 4 * iA - 2 * sx * ax * iA2 + 2 * S * ax * ax * iA3;
                H[1] += -(sx * ay + sy * ax) * iA2 + 2 * S * ax * ay * iA3;
                H[2] += 4 * iA - 2 * sy * ay * iA2 + 2 * S * ay * ay * iA3;
            }
            return true;
        };
        double x = 0, y = 0, E, g[2], H[3];
        if (!eval(x, y, &E, g, H)) return false;
        for (int it = 0; it < 3; ++it) {
            const double det = H[0] * H[2] - H[1] * H[1];
            if (!(det > 0)) break;
            double dx = -(H[2] * g[0] - H[1] * g[1]) / det, dy = -(H[0] * g[1] - H[1] * g[0]) / det;
            double step = 1.0, E1, g1[2], H1[3];
            bool ok = false;
            for (int ls = 0; ls < 6 && !ok; ++ls, step *= 0.5)
                ok = eval(x + step * dx, y + step * dy, &E1, g1, H1) && E1 <= E;
            if (!ok) break;
            step *= 2;  // the loop halved once more after success
            x += step * dx, y += step * dy, E = E1;
            std::memcpy(g, g1, sizeof g), std::memcpy(H, H1, sizeof H);
        }
        *out = p + x * e1 + y * e2;
        return true;
    }

    // One Jacobi step of tangential smoothing followed by projection onto the input (all vertices read
    // the old positions, so the result does not depend on the order or the thread count).
    // `again`: a further move of the same step (no flip since the last call): the vertex triangles,
    // the boundary and the vertices' kinds of the last call are kept (their computation was a third of
    // a move's cost), only the normals follow the new positions.
    // The check of the new positions below leaves their triangle normals, areas and corner sums for
    // the next call (the same expressions, so the same bits).
    // `check` false (a move followed by another of the same step): no fold check; the next move's
    // check covers both, against the positions, drifts and normals from before this one.
    // The axis of a ridge at v (unit): the eigenvector of the smallest eigenvalue of the area-weighted
    // spread of v's ring's unit normals, the direction they are all nearly perpendicular to. False
    // where the normals spread along two axes as much as around the mean normal (the tip of a cone
    // or a spike, where sliding would cut the tip off) or the ring has no area. td, vt_off, vt as
    // smooth_step() has them.
    bool ridge_axis(const std::vector<TriData>& td, const std::vector<uint32_t>& vt_off,
                    const std::vector<uint32_t>& vt, uint32_t v, V3* axis) const {
        Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
        double sa = 0;
        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
            const uint32_t t = vt[i];
            if (!td[t].has_area()) continue;
            const double area = td[t].area();
            const V3 u = (1.0 / (2 * area)) * td[t].n;
            const Eigen::Vector3d e(u.x, u.y, u.z);
            C += area * e * e.transpose();
            sa += area;
        }
        if (!(sa > 0)) return false;
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
        es.computeDirect(C / sa);
        const Eigen::Vector3d ev = es.eigenvalues();  // ascending
        if (!(ev[1] < kRidgeSpread * ev[2])) return false;
        const Eigen::Vector3d e0 = es.eigenvectors().col(0);
        *axis = V3{e0(0), e0(1), e0(2)};
        return true;
    }

    uint64_t smooth_step(const CornerTable& ct, bool project, bool again = false, bool check = true) {
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const uint32_t nf = static_cast<uint32_t>(m_.num_triangles());
        const std::vector<uint32_t>& T = m_.triangles;
        // Buffers kept across steps: fresh ones cost page faults at every step (large N).
        SmoothBuffers& B = sb_;
        std::vector<uint32_t>& vt_off = B.vt_off;
        std::vector<uint32_t>& vt = B.vt;
        again = again && vt_off.size() == std::size_t(nv) + 1 && B.kind.size() == nv;
        const bool after_unchecked = again && unchecked_;
        unchecked_ = !check;
        // The lists follow the triangles only: kept while no edge flipped since they were built.
        if (!again && (vt_epoch_ != flip_epoch_ || vt_off.size() != std::size_t(nv) + 1)) {
            refresh_vertex_triangles();
            vt_epoch_ = flip_epoch_;
        }

        // Per triangle: its area-weighted (unnormalized) normal, its area, and (laplacian) the sum of
        // its corners, at the old positions; in one cache line, as the moves read them together.
        std::vector<TriData>& td = B.td;
        // The uniform Laplacian's sum and the mean-ratio start from the same neighbour sums.
        const bool laplacian = opt_.smoothing == Smoothing::laplacian || opt_.smoothing == Smoothing::mean_ratio;
        // Per triangle the sum of its corners (the same a + b + c the move's loop would form, so the
        // same bits): a move without edge lengths then reads one V3 per ring triangle instead of three
        // indices and nine floats (the per-vertex move was a quarter of the clean-up's instructions).
        // The last call's check left them for the current positions (flips do not move vertices): only
        // the triangles flipped since (tri_dirty_) are computed again.
        const bool reuse_tn = tn_kept_ && td.size() == nf && tri_dirty_.size() == nf;
        tn_kept_ = false;
        td.resize(nf);
        std::vector<uint8_t>& tok = B.tok;  // td[t].has_area()
        tok.resize(nf);
        if (!reuse_tn || !again) {
            tri_dirty_.resize(nf);
            parallel(nf, [&](uint32_t t) {
                if (reuse_tn && !tri_dirty_[t]) return;
                tri_dirty_[t] = 0;
                V3 a = pos(T[3 * t]), b = pos(T[3 * t + 1]), c = pos(T[3 * t + 2]);
                td[t].n = cross(b - a, c - a);
                tok[t] = td[t].has_area();
                if (laplacian) td[t].sum = a + b + c;
            });
        }
        // Fixed vertices: locked, on a boundary, or on a crease. A crease shows in the spread of the
        // ring's unit normals weighted by area (slivers weigh little, so their odd normals do not
        // count): two sheets meeting at dihedral angle theta in equal parts give a second eigenvalue
        // of sin^2(theta / 2); half of that for the feature angle is the threshold (unequal parts).
        std::vector<uint8_t>& fixed = B.fixed;
        std::vector<uint32_t>& bnb = B.bnb;
        std::vector<uint8_t>& bcount = B.bcount;
        const double sh = std::sin(opt_.feature_angle_deg * kPi / 360.0);
        const double crease_lambda = 0.5 * sh * sh;
        std::vector<V3>& vn = B.vn;  // unit vertex normals, old positions
        std::vector<uint8_t>& kind = B.kind;
        // Each vertex's normal and kind are computed at the start of its move below (they read only
        // its own ring: one pass over the vertices and their rings per move instead of two).
        auto again_normal = [&](uint32_t v) {
            V3 n{0, 0, 0};
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                if (tok[vt[i]]) n = n + td[vt[i]].n;
            double ln = norm(n);
            vn[v] = ln > 0 ? (1.0 / ln) * n : V3{0, 0, 0};
        };
        if (!again) {
        fixed.assign(ct.locked.begin(), ct.locked.end());
        // Boundary vertices with exactly two boundary edges slide along the boundary (onto the input's
        // boundary: issue #4 keeps boundary loops on it); others on a boundary are held. Holding them
        // all kept the worst triangles of open meshes (bunny_zipper) at the holes.
        // (Closed meshes: no corner without an opposite, ever, so the arrays stay as first filled.)
        if (has_open_corners_ || bcount.size() != nv) {
            bnb.assign(2 * std::size_t(nv), kInvalid);
            bcount.assign(nv, 0);
        }
        // (A serial scan of every corner; closed meshes skip it: flips keep the number of corners
        // without an opposite, see has_open_corners_.)
        for (uint32_t c = 0; has_open_corners_ && c < 3 * nf; ++c) {
            if (ct.opp[c] != kInvalid) continue;
            const uint32_t u = T[next_corner(c)], w = T[prev_corner(c)];
            for (auto [x, y] : {std::pair<uint32_t, uint32_t>{u, w}, {w, u}}) {
                if (bcount[x] < 2) bnb[2 * std::size_t(x) + bcount[x]] = y;
                bcount[x] = uint8_t(std::min(3, bcount[x] + 1));
            }
        }
        for (uint32_t v = 0; has_open_corners_ && v < nv; ++v)
            if (bcount[v] != 0 && (bcount[v] != 2 || !opt_.slide_boundaries)) fixed[v] = 1;
        vn.resize(nv);
        kind.resize(nv);
        }
        // 0: free (tangential), 1: slides along a crease line, 2: held (corner, boundary, locked),
        // 3: slides along the boundary.
        auto classify = [&](uint32_t v) {
            kind[v] = fixed[v] ? 2 : bcount[v] == 2 ? 3 : 0;
            vn[v] = V3{0, 0, 0};
            Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
            V3 n{0, 0, 0};
            double sa = 0;
            // The spread only where it can matter (most vertices are no crease candidates).
            const bool spread = kind[v] < 2 && input_crease_[v];
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                uint32_t t = vt[i];
                if (!tok[t]) continue;
                n = n + td[t].n;
                // (sa matters only to the spread: the others return below whatever it is.)
                if (!spread) continue;
                const double area = td[t].area();
                sa += area;
                V3 u = (1.0 / (2 * area)) * td[t].n;
                Eigen::Vector3d e(u.x, u.y, u.z);
                C += area * e * e.transpose();
            }
            double ln = norm(n);
            if (ln > 0) vn[v] = (1.0 / ln) * n;
            if (!(sa > 0) || kind[v] >= 2 || !input_crease_[v]) return;
            Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
            es.computeDirect(C / sa, Eigen::EigenvaluesOnly);
            // ascending: [1] is the middle one. The input must agree (see input_creases()). A crease
            // vertex that is the tip of a sliver (two vertices of a crease placed almost together) is
            // let go: holding it would keep the sliver for good.
            bool sliver = false;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                sliver = sliver || tri_min(T, vt[i]) < kReliableAngle;
            if (es.eigenvalues()[1] > crease_lambda && input_crease_[v] && !sliver)
                kind[v] = opt_.slide_creases ? 1 : 2;
        };

        const double cos_feature = std::cos(opt_.feature_angle_deg * kPi / 180.0);
        std::vector<float>& old = B.old;
        std::vector<float>& next = B.next;
        auto old_pos = [&](uint32_t v) {
            const float* q = old.data() + 3 * std::size_t(v);
            return V3{q[0], q[1], q[2]};
        };
        std::vector<double>& old_drift = B.old_drift;
        // Filled per vertex in the move's parallel loop below (serial copies and fills of these were
        // a few percent of a move's time at 2 threads).
        old.resize(m_.positions.size()), next.resize(m_.positions.size());
        old_drift.resize(nv);
        const double wgt = opt_.smoothing_weight;
        std::vector<uint8_t>& held = B.held;
        std::vector<uint8_t>& ridge = B.ridge;
        held.resize(nv), ridge.resize(nv);
        crease_nb_.resize(2 * std::size_t(nv));
        kind_.resize(nv);
        auto move = [&](uint32_t v) {
            if (again)
                again_normal(v);
            else
                classify(v);
            const std::size_t i3 = 3 * std::size_t(v);
            if (after_unchecked) {
                for (std::size_t k = i3; k < i3 + 3; ++k) next[k] = m_.positions[k];
            } else {
                for (std::size_t k = i3; k < i3 + 3; ++k) old[k] = next[k] = m_.positions[k];
                old_drift[v] = drift_[v];
            }
            held[v] = ridge[v] = 0;
            crease_nb_[2 * std::size_t(v)] = crease_nb_[2 * std::size_t(v) + 1] = kInvalid;
            if (kind[v] == 2 || vt_off[v] == vt_off[v + 1]) {
                held[v] = 1;
                return;
            }
            V3 p = pos(v), g{0, 0, 0};
            double sa = 0, sl = 0;
            uint32_t ne = 0;
            const bool need_len = project || kind[v] == 3;
            if (laplacian) {
                // Same sums as the loop below. Of the edge lengths only the two edges at v: the third
                // term there is |p - p| = 0, and x + 0 = x, so the same bits.
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                    const uint32_t t = vt[i];
                    if (need_len) {
                        const uint32_t* tv = &T[3 * t];
                        const uint32_t k = tv[0] == v ? 0 : tv[1] == v ? 1 : 2;
                        sl += norm(pos(tv[k == 0 ? 1 : 0]) - p) + norm(pos(tv[k == 2 ? 1 : 2]) - p);
                    }
                    ne += 2;
                    if (!tok[t]) continue;
                    g = g + 0.5 * (td[t].sum - p);
                    sa += 1;
                }
            } else
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                uint32_t t = vt[i];
                V3 a = pos(T[3 * t]), b = pos(T[3 * t + 1]), c = pos(T[3 * t + 2]);
                // The two edges at v (and 0); the length only sizes the projection's search.
                if (need_len) sl += norm(a - p) + norm(b - p) + norm(c - p);
                ne += 2;
                if (!tok[t]) continue;
                if (laplacian) {
                    // Each neighbour is met twice around a closed ring: weight 1 per meeting.
                    g = g + 0.5 * (a + b + c - p);
                    sa += 1;
                    continue;
                }
                V3 x = (1.0 / 3.0) * (a + b + c);
                if (opt_.smoothing == Smoothing::odt) {
                    // Optimal Delaunay triangulation (Chen & Xu): the area-weighted mean of the ring's
                    // circumcentres minimizes the interpolation error of |x|^2 over the ring, which
                    // favours well-shaped triangles more directly than the centroid does. A
                    // circumcentre far outside its (obtuse) triangle is pulled back to the centroid.
                    V3 ab = b - a, ac = c - a, nn = td[t].n;
                    double n2 = dot(nn, nn);
                    V3 cc =
                        a + (1.0 / (2 * n2)) * (dot(ac, ac) * cross(nn, ab) + dot(ab, ab) * cross(ac, nn));
                    V3 d = cc - x;
                    double r2 = std::max({dot(a - x, a - x), dot(b - x, b - x), dot(c - x, c - x)});
                    if (dot(d, d) > r2) d = sqrt_nr(r2 / dot(d, d)) * d;
                    x = x + d;
                }
                if (opt_.smoothing == Smoothing::cvt) {
                    // Lloyd step (CVT): v's Voronoi cell within the ring, per triangle the piece
                    // v, mid(v,b), circumcentre, mid(v,c) (b, c the other two corners), the
                    // circumcentre of an obtuse triangle clamped into it along the line from the
                    // centroid. Area-weighted centroid of the pieces (two triangles each).
                    V3 nn = td[t].n;
                    double n2 = dot(nn, nn);
                    V3 ab = b - a, ac = c - a;
                    V3 cc = a + (1.0 / (2 * n2)) * (dot(ac, ac) * cross(nn, ab) + dot(ab, ab) * cross(ac, nn));
                    // Barycentric of cc; clamp into the triangle by moving towards the centroid.
                    V3 q[3] = {a, b, c};
                    double s = 1.0;
                    for (int k = 0; k < 3; ++k) {
                        V3 e = q[(k + 2) % 3] - q[(k + 1) % 3];
                        // signed doubled area of (q[k+1], q[k+2], X) along nn: >= 0 inside
                        double fx = dot(cross(e, x - q[(k + 1) % 3]), nn);
                        double fc = dot(cross(e, cc - q[(k + 1) % 3]), nn);
                        if (fc < 0 && fx > 0) s = std::min(s, fx / (fx - fc));
                    }
                    cc = x + s * (cc - x);
                    uint32_t kv = T[3 * t] == v ? 0 : T[3 * t + 1] == v ? 1 : 2;
                    V3 pb = q[(kv + 1) % 3], pc = q[(kv + 2) % 3];
                    V3 mb = 0.5 * (p + pb), mc = 0.5 * (p + pc);
                    double a1 = 0.5 * dot(cross(mb - p, cc - p), nn), a2 = 0.5 * dot(cross(cc - p, mc - p), nn);
                    double ln = sqrt_nr(n2);
                    a1 /= ln, a2 /= ln;
                    g = g + (a1 / 3.0) * (p + mb + cc) + (a2 / 3.0) * (p + cc + mc);
                    sa += a1 + a2;
                    continue;
                }
                g = g + td[t].area() * x;
                sa += td[t].area();
            }
            V3 n = vn[v];
            if (!(sa > 0) || dot(n, n) == 0) {
                held[v] = 1;
                return;
            }
            V3 dlt = wgt * ((1.0 / sa) * g - p);
            if (opt_.smoothing == Smoothing::mean_ratio && kind[v] == 0) {
                V3 x;
                if (!mean_ratio_target(T, vt_off, vt, v, n, &x)) {
                    held[v] = 1;
                    return;
                }
                dlt = wgt * (x - p);
            }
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
                            double l = norm(td[t].n) * norm(td[u].n);
                            if (l > 0 && dot(td[t].n, td[u].n) < cos_feature * l) {
                                if (nw < 2)
                                    w[nw] = x;
                                else
                                    many = true;
                                ++nw;
                            }
                        }
                    }
                }
                V3 axis;
                if (!many && nw == 0 && opt_.slide_ridges && ridge_axis(td, vt_off, vt, v, &axis)) {
                    // Bent, on no crease line, the ring's normals spread across one axis only (a ridge
                    // rounded at this resolution): the move keeps only its part along the ridge, so
                    // the vertex stays on the ridge (see ImproveOptions::slide_ridges).
                    dlt = dot(dlt, axis) * axis;
                    ridge[v] = 1;
                } else if (!many && nw == 0) {
                    // Bent, but on no crease line (a ridge rounded at this resolution): held by the
                    // smoothing (freed, such vertices slid off the ridges: Hausdorff distance of
                    // max_planck 0.94% -> 1.11%, dragon 0.65% -> 0.84%), free for the polish's small
                    // moves (held, the worst triangle of horse -> 5000 stayed at 20 degrees).
                    held[v] = 1;
                    ridge[v] = 1;
                    return;
                } else {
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
                    crease_nb_[2 * std::size_t(v)] = w[0], crease_nb_[2 * std::size_t(v) + 1] = w[1];
                    dir = (1.0 / ld) * dir;
                    // Towards the middle of the two crease neighbours, pulled along the crease towards
                    // the ring's own target (crease_ring_pull): the middle alone spaces the crease
                    // evenly whatever its sides' rows do, and the triangles on the crease edges were
                    // skewed (fandisk -> 2000: their apexes' feet at 0.28 of the edge from its middle
                    // on average). Kept within kCreaseClamp of the two neighbours (a crease edge
                    // shortened by the pull was elephant's worst triangle).
                    const double pull = opt_.crease_ring_pull;
                    const V3 tgt = (1 - pull) * (0.5 * (a + b)) + pull * ((1.0 / sa) * g);
                    const double u = std::min(1 - kCreaseClamp, std::max(kCreaseClamp, dot(tgt - a, dir) / ld));
                    dlt = wgt * dot(a + (u * ld) * dir - p, dir) * dir;
                }
            } else if (kind[v] == 3) {
                // Along the boundary, to the middle of its two boundary neighbours, then onto the
                // input's boundary (never farther than the local edge length).
                V3 a = pos(bnb[2 * std::size_t(v)]), b = pos(bnb[2 * std::size_t(v) + 1]), dir = b - a;
                double ld = norm(dir);
                // A boundary corner (the boundary turns by more than the feature angle) is held.
                V3 ea = p - a, eb = b - p;
                const bool corner = !(dot(ea, eb) > cos_feature * norm(ea) * norm(eb));
                if (!(ld > 0) || corner) {
                    held[v] = 1;
                    return;
                }
                dir = (1.0 / ld) * dir;
                V3 q = p + wgt * dot(0.5 * (a + b) - p, dir) * dir;
                double qd[3] = {q.x, q.y, q.z};
                ClosestPointIndex::HitD h = index_.closest_on_boundary(qd, sl / ne);
                if (h.triangle == kInvalid) {
                    held[v] = 1;
                    return;
                }
                for (int k = 0; k < 3; ++k) next[3 * std::size_t(v) + k] = static_cast<float>(h.point[k]);
                return;
            } else {
                dlt = dlt - dot(dlt, n) * n;  // tangential only: the surface is kept by the projection
            }
            V3 q = p + dlt;
            drift_[v] += norm(dlt);
            if (!project) {
                // A tangential step leaves the surface only to second order in the step: the
                // projection can wait for a later step (the queries were most of the smoothing time).
                next[3 * std::size_t(v)] = float(q.x), next[3 * std::size_t(v) + 1] = float(q.y),
                         next[3 * std::size_t(v) + 2] = float(q.z);
                return;
            }
            // Search no farther than the local edge length: the closest point of a far sheet (thin
            // parts) must not capture the vertex.
            // The vertex was on the input before its last drift_ of tangential moves, so the surface is
            // within about that of q: a search that small visits far fewer BVH nodes, and when it finds
            // a point it is the same point the wide search would give (the closest within any radius
            // that holds one).
            double radius = sl / ne;
            double qd[3] = {q.x, q.y, q.z};
            double near_radius = 1.5 * drift_[v] + 1e-3 * radius;
            ClosestPointIndex::HitD h{{0, 0, 0}, kInvalid, 0};
            if (last_tri_[v] != kInvalid) {
                // Warm start: a walk over the input from the triangle of the last projection (a full
                // point query per vertex and projection was most of the smoothing time).
                h = index_.closest_walk(qd, last_tri_[v], radius);
            } else {
                if (near_radius < radius) h = index_.closest_within(qd, near_radius);
                if (h.triangle == kInvalid) h = index_.closest_within(qd, radius);
            }
            if (h.triangle == kInvalid) return;
            last_tri_[v] = h.triangle;
            drift_[v] = 0;
            for (int k = 0; k < 3; ++k) next[3 * std::size_t(v) + k] = static_cast<float>(h.point[k]);
        };
        // kind_ (the polish's kinds) per vertex after its move: a serial pass was left over here.
        parallel(nv, [&](uint32_t v) {
            move(v);
            kind_[v] = held[v] || ridge[v] ? (ridge[v] ? 0 : 2) : kind[v];
        });
        fixed_count_ = static_cast<uint32_t>(std::count(held.begin(), held.end(), uint8_t(1)));

        // Undo moves that turn a triangle against the surface (over 60 degrees from its vertices' old
        // normals) or make it a sliver it was not; repeat, as undoing one move can spoil another.
        if (!check) {
            // Unchecked (see run()): only the triangle normals, areas and corner sums of the new
            // positions, for the next move, and the normals of the old ones for its check.
            m_.positions.swap(next);
            parallel(nf, [&](uint32_t t) {
                V3 a = pos(T[3 * t]), b = pos(T[3 * t + 1]), c = pos(T[3 * t + 2]);
                td[t].n = cross(b - a, c - a);
                tok[t] = td[t].has_area();
                if (laplacian) td[t].sum = a + b + c;
            });
            B.vn0 = vn;
            tn_kept_ = true;
            return 0;
        }
        const std::vector<V3>& vref = after_unchecked ? B.vn0 : vn;
        const double slim = 0.5 * kReliableAngle;
        uint64_t reverted = 0;
        std::vector<uint8_t>& bad = B.bad;
        bad.resize(nf);
        // After the first round only the triangles at a vertex the last round undid are evaluated
        // again: the others' positions did not change, so neither did their test, their td (left
        // from their last evaluation, of the same positions) nor, as their vertices are back at `old`
        // if they are bad, their undoing (a no-op). The same rounds and bits as evaluating every
        // triangle each round (the Dragon's folds took several rounds, each a pass over all).
        std::vector<uint32_t>& redo = B.redo;    // this round's triangles (after the first)
        std::vector<uint32_t>& undid = B.undid;  // vertices the last round undid
        std::vector<uint8_t>& tmark = B.tmark;   // zero between rounds
        tmark.resize(nf, 0);
        redo.clear();
        for (int round = 0; round < 20; ++round) {
            m_.positions.swap(next);  // evaluate with the new positions
            const uint32_t count = round == 0 ? nf : static_cast<uint32_t>(redo.size());
            parallel(count, [&](uint32_t it) {
                const uint32_t t = round == 0 ? it : redo[it];
                uint32_t i = T[3 * t], j = T[3 * t + 1], k = T[3 * t + 2];
                V3 a = pos(i), b = pos(j), c = pos(k);
                V3 nn = cross(b - a, c - a), ref = vref[i] + vref[j] + vref[k];
                const double lnn = norm(nn);
                double l = lnn * norm(ref);
                {
                    // td is not read again in this call: left for the next one.
                    td[t].n = nn;
                    tok[t] = td[t].has_area();
                    if (laplacian) td[t].sum = a + b + c;
                }
                double m = min_angle(a, b, c);
                // The old smallest angle (from `old`) only for the few that are slim now.
                bad[t] = !(dot(nn, ref) > 0.5 * l) ||
                         (m < slim && m < min_angle(old_pos(i), old_pos(j), old_pos(k)));
            });
            m_.positions.swap(next);
            undid.clear();
            auto undo = [&](uint32_t t) {
                if (!bad[t]) return;
                for (int k = 0; k < 3; ++k) {
                    uint32_t v = T[3 * t + k];
                    float* q = next.data() + 3 * std::size_t(v);
                    const float* p = old.data() + 3 * std::size_t(v);
                    if (q[0] != p[0] || q[1] != p[1] || q[2] != p[2]) {
                        q[0] = p[0], q[1] = p[1], q[2] = p[2];
                        drift_[v] = old_drift[v];
                        undid.push_back(v);
                    }
                }
            };
            if (round == 0)
                for (uint32_t t = 0; t < nf; ++t) undo(t);
            else
                for (uint32_t t : redo) undo(t);
            const uint64_t undone = undid.size();
            reverted += undone;
            if (undone == 0) {
                tn_kept_ = true;  // this round saw the final positions
                break;
            }
            redo.clear();
            for (uint32_t v : undid)
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                    if (!tmark[vt[i]]) tmark[vt[i]] = 1, redo.push_back(vt[i]);
            for (uint32_t t : redo) tmark[t] = 0;
            std::sort(redo.begin(), redo.end());
        }
        m_.positions.swap(next);
        return reverted;
    }

    // sb_'s vertex -> triangle lists, brought up to date with the flips since they were built.
    void ensure_vertex_triangles() {
        if (vt_epoch_ != flip_epoch_ || sb_.vt_off.size() != std::size_t(m_.num_vertices()) + 1) {
            refresh_vertex_triangles();
            vt_epoch_ = flip_epoch_;
        }
    }

    // sb_'s vertex -> triangle lists (ascending, as build_vertex_triangles gives them) for the current
    // triangles: rebuilt from the last lists and the flips since (vt_log_), only the flipped quads'
    // vertices' lists changing (their old list and gains, kept where the triangle still has the
    // vertex), the others copied. A full build after every flip call was 3% of the clean-up's
    // instructions at torus 1M -> 100k (10 builds).
    void refresh_vertex_triangles() {
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        std::vector<uint32_t>& off = sb_.vt_off;
        std::vector<uint32_t>& vt = sb_.vt;
        // A full build after many flips (the first sweeps from the placed mesh: torus 1M -> 100k,
        // 4 entries per flip, the log's sort cost twice the build).
        if (off.size() != std::size_t(nv) + 1 || vt_log_.size() > nv / 2) {
            build_vertex_triangles(m_, off, vt);
            vt_log_.clear();
            return;
        }
        const std::vector<uint32_t>& T = m_.triangles;
        std::sort(vt_log_.begin(), vt_log_.end());
        std::vector<uint32_t>& noff = vt_new_off_;
        std::vector<uint32_t>& nvt = vt_new_;
        noff.resize(std::size_t(nv) + 1);
        nvt.clear();
        nvt.reserve(vt.size());
        std::vector<uint32_t> tmp;
        std::size_t li = 0;
        uint32_t copied_from = 0;  // vertices [copied_from, v) are unchanged and not copied yet
        auto flush = [&](uint32_t v) {
            const int64_t shift = int64_t(nvt.size()) - int64_t(off[copied_from]);
            nvt.insert(nvt.end(), vt.begin() + off[copied_from], vt.begin() + off[v]);
            for (uint32_t w = copied_from; w < v; ++w) noff[w] = static_cast<uint32_t>(int64_t(off[w]) + shift);
        };
        while (li < vt_log_.size()) {
            const uint32_t v = static_cast<uint32_t>(vt_log_[li] >> 32);
            flush(v);
            tmp.assign(vt.begin() + off[v], vt.begin() + off[v + 1]);
            for (; li < vt_log_.size() && (vt_log_[li] >> 32) == v; ++li) {
                const uint32_t t = static_cast<uint32_t>(vt_log_[li]);
                if (t != kInvalid) tmp.push_back(t);
            }
            std::sort(tmp.begin(), tmp.end());
            tmp.erase(std::unique(tmp.begin(), tmp.end()), tmp.end());
            noff[v] = static_cast<uint32_t>(nvt.size());
            for (uint32_t t : tmp)
                if (T[3 * std::size_t(t)] == v || T[3 * std::size_t(t) + 1] == v || T[3 * std::size_t(t) + 2] == v)
                    nvt.push_back(t);
            copied_from = v + 1;
        }
        flush(nv);
        noff[nv] = static_cast<uint32_t>(nvt.size());
        assert(nvt.size() == vt.size());
        off.swap(noff);
        vt.swap(nvt);
        vt_log_.clear();
#ifndef NDEBUG
        std::vector<uint32_t> full_off, full_vt;
        build_vertex_triangles(m_, full_off, full_vt);
        assert(full_off == off && full_vt == vt);
#endif
    }

    // Smallest-angle polish of the worst spots (after the smoothing, which evens the triangles out on
    // average but leaves a few poor ones where valences or held vertices disagree with it): each free
    // vertex with a triangle under polish_angle_deg is moved, in its tangent plane, to the point that
    // maximizes the smallest angle of its ring (compass search), then put back on the input; the move
    // is kept only if the ring's smallest angle still grew. Vertices are moved on an independent set
    // (no two adjacent: the worst first among its neighbours), so the result does not depend on the
    // order or the thread count. Returns the number of vertices moved.
    uint64_t polish(const CornerTable& ct, bool* progress) {
        tn_kept_ = false;  // it moves vertices
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const uint32_t nf = static_cast<uint32_t>(m_.num_triangles());
        const std::vector<uint32_t>& T = m_.triangles;
        if (kind_.size() != nv) return 0;
        stuck_.resize(nv, 0);
        // The smoothing's lists, rebuilt only if an edge flipped since (the polish rounds' flips are few).
        std::vector<uint32_t>& vt_off = sb_.vt_off;
        std::vector<uint32_t>& vt = sb_.vt;
        if (vt_epoch_ != flip_epoch_ || vt_off.size() != std::size_t(nv) + 1) {
            refresh_vertex_triangles();
            vt_epoch_ = flip_epoch_;
        }
        // Buffers kept across rounds (fresh ones fault their pages in at each round), every slot
        // written below before it is read.
        std::vector<double>& tmin = pb_.tmin;
        tmin.resize(nf);
        parallel(nf, [&](uint32_t t) {
            tmin[t] = min_angle(pos(T[3 * t]), pos(T[3 * t + 1]), pos(T[3 * t + 2]));
        });
        const double thr = std::sin(opt_.polish_angle_deg * kPi / 180.0);
        std::vector<double>& worst = pb_.worst;
        std::vector<uint8_t>& bad = pb_.bad;
        worst.resize(nv), bad.resize(nv);
        parallel(nv, [&](uint32_t v) {
            worst[v] = 1.0;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) worst[v] = std::min(worst[v], tmin[vt[i]]);
            bad[v] = (kind_[v] == 0 || kind_[v] == 1 || kind_[v] == 3) && !ct.locked[v] && !stuck_[v] &&
                     vt_off[v + 1] - vt_off[v] >= 3 && worst[v] < thr;
        });
        auto before = [&](uint32_t v, uint32_t w) {
            return worst[v] < worst[w] || (worst[v] == worst[w] && v < w);
        };
        std::vector<float>& next = pb_.next;
        next = m_.positions;
        std::vector<uint8_t>& moved = polish_moved_;
        moved.assign(nv, 0);
        const auto stuck_before = std::count(stuck_.begin(), stuck_.end(), uint8_t(1));
        parallel(nv, [&](uint32_t v) {
            if (!bad[v]) return;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                for (int k = 0; k < 3; ++k) {
                    uint32_t w = T[3 * vt[i] + k];
                    if (w != v && bad[w] && before(w, v)) return;  // a worse neighbour goes first
                }
            // Selected: if it cannot improve now it is left out of later rounds, so that it does not
            // block its neighbours for good.
            stuck_[v] = 1;
            // Ring normal and edge length at the current position.
            const V3 p = pos(v);
            V3 n{0, 0, 0};
            double sl = 0;
            uint32_t ne = 0;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                const uint32_t* tv = &T[3 * vt[i]];
                V3 a = pos(tv[0]), b = pos(tv[1]), c = pos(tv[2]);
                n = n + cross(b - a, c - a);
                sl += norm(a - p) + norm(b - p) + norm(c - p);
                ne += 2;
            }
            double ln = norm(n);
            if (!(ln > 0) || ne == 0) return;
            n = (1.0 / ln) * n;
            const double edge = sl / ne;
            // Smallest-angle sine of the ring with v at x; -1 if a triangle turns over 60 degrees away
            // from the ring normal (a fold). A boundary vertex whose ring already fails that test
            // (bunny_zipper -> 300: the strips between the holes of its base fold by 145 degrees at
            // this resolution, so every such vertex was stuck and the worst triangle stayed at 12.7
            // degrees) is judged per triangle instead: none may turn over 60 degrees from where it is
            // now (a sliver, whose normal says little: none may turn over).
            thread_local std::vector<V3> now;
            bool folded = false;
            auto score = [&](V3 x) {
                double f = 1.0;
                if (folded) {
                    for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                        const uint32_t* tv = &T[3 * vt[i]];
                        V3 a = tv[0] == v ? x : pos(tv[0]), b = tv[1] == v ? x : pos(tv[1]),
                           c = tv[2] == v ? x : pos(tv[2]);
                        const V3 nn = cross(b - a, c - a), r = now[i - vt_off[v]];
                        const double m = min_angle(a, b, c);
                        if (!(dot(nn, r) > (m < kReliableAngle ? 0.0 : 0.5) * norm(nn) * norm(r))) return -1.0;
                        f = std::min(f, m);
                    }
                    return f;
                }
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                    const uint32_t* tv = &T[3 * vt[i]];
                    V3 a = tv[0] == v ? x : pos(tv[0]), b = tv[1] == v ? x : pos(tv[1]),
                       c = tv[2] == v ? x : pos(tv[2]);
                    V3 nn = cross(b - a, c - a);
                    double l = norm(nn);
                    if (!(dot(nn, n) > 0.5 * l)) return -1.0;
                    f = std::min(f, min_angle(a, b, c));
                }
                return f;
            };
            V3 e1 = std::fabs(n.x) < 0.9 ? cross(n, V3{1, 0, 0}) : cross(n, V3{0, 1, 0});
            e1 = (1.0 / norm(e1)) * e1;
            V3 e2 = cross(n, e1);
            int ndir = 8;
            if (kind_[v] == 1) {
                // A crease vertex searches along its crease line only (both ways).
                V3 dir = pos(crease_nb_[2 * std::size_t(v) + 1]) - pos(crease_nb_[2 * std::size_t(v)]);
                double ld = norm(dir);
                if (!(ld > 0)) return;
                e1 = (1.0 / ld) * dir;
                ndir = 2;
            } else if (kind_[v] == 3) {
                // A boundary vertex searches along the chord of its two boundary neighbours, and is
                // then put back on the input's boundary (below), as the smoothing does.
                V3 dir = pos(sb_.bnb[2 * std::size_t(v) + 1]) - pos(sb_.bnb[2 * std::size_t(v)]);
                double ld = norm(dir);
                if (!(ld > 0)) return;
                e1 = (1.0 / ld) * dir;
                ndir = 2;
            }
            double f0 = score(p);
            if (f0 < 0 && kind_[v] == 3) {
                // Boundary vertices only. For every vertex, on the Dragon -> 20000 (whose worst
                // triangles sit in tangles left where the manifold repair merged clusters: rings folded
                // flat onto themselves) it lifted the smallest angle 1.2 -> 3.8 degrees but the
                // Hausdorff distance 0.77% -> 1.24%; with each move capped at 0.15-0.3 mean edge
                // lengths 1.6-7.8 degrees, the distance unchanged or up to 1.1%: not robust.
                now.clear();
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
                    const uint32_t* tv = &T[3 * vt[i]];
                    const V3 a = pos(tv[0]), b = pos(tv[1]), c = pos(tv[2]);
                    now.push_back(cross(b - a, c - a));
                }
                folded = true;
                f0 = score(p);
            }
            V3 x = p;
            double fx = f0, h = 0.25 * edge;
            for (int it = 0; it < 40 && h > 1e-3 * edge; ++it) {
                V3 best = x;
                double fb = fx;
                for (int d = 0; d < ndir; ++d) {
                    const double ang = d * (2 * kPi / ndir);
                    V3 y = x + h * (std::cos(ang) * e1 + std::sin(ang) * e2);
                    double fy = score(y);
                    if (fy > fb) fb = fy, best = y;
                }
                if (fb > fx + 1e-9)
                    x = best, fx = fb;
                else
                    h *= 0.5;
            }
            if (!(fx > f0 + 1e-4)) return;
            double qd[3] = {x.x, x.y, x.z};
            ClosestPointIndex::HitD hit = kind_[v] == 3 ? index_.closest_on_boundary(qd, edge)
                                                        : index_.closest_walk(qd, last_tri_[v], edge);
            if (hit.triangle == kInvalid) return;
            V3 y{hit.point[0], hit.point[1], hit.point[2]};
            if (!(score(y) > f0 + 1e-4)) return;
            for (int k = 0; k < 3; ++k) next[3 * std::size_t(v) + k] = static_cast<float>(hit.point[k]);
            moved[v] = 1;
            stuck_[v] = 0;
            last_tri_[v] = hit.triangle;
        });
        m_.positions.swap(next);
        const auto stuck_now = std::count(stuck_.begin(), stuck_.end(), uint8_t(1));
        *progress = stuck_now != stuck_before;
        return static_cast<uint64_t>(std::count(moved.begin(), moved.end(), uint8_t(1)));
    }

    // Mean-angle polish (after the smallest-angle polish): each free vertex takes one gradient step,
    // in its tangent plane, up the sum over its ring's triangles of the sine of the smallest angle
    // plus kAnglePolishQ times Q (the table's mean min angle and Q avg, which the uniform Laplacian
    // only approaches: it evens the neighbours out, not the angles), with a backtracking line search,
    // then goes onto the input; the move is kept if the sum still grew there. No triangle under
    // kAnglePolishFloor may get worse, no other go under it, and vertices of a triangle under
    // kAnglePolishNear or next to one stay (the stages after improve, untangle and the crease
    // relocations, work from those spots: moving their neighbours changed what they made of them).
    // The classes of a greedy colouring move one after another (no two vertices of a class share a
    // triangle, so their moves do not interact): the result does not depend on the thread count.
    // Returns the number of vertices moved.
    uint64_t angle_polish(const CornerTable& ct) {
        tn_kept_ = false;  // it moves vertices
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const std::vector<uint32_t>& T = m_.triangles;
        if (kind_.size() != nv) return 0;
        std::vector<uint32_t>& vt_off = sb_.vt_off;
        std::vector<uint32_t>& vt = sb_.vt;
        if (vt_epoch_ != flip_epoch_ || vt_off.size() != std::size_t(nv) + 1) {
            refresh_vertex_triangles();
            vt_epoch_ = flip_epoch_;
        }
        std::vector<uint8_t>& col = ap_col_;
        if (ap_epoch_ != flip_epoch_ || col.size() != nv) {
            // Greedy colouring in vertex order (serial, once per topology: no flip between rounds).
            ap_epoch_ = flip_epoch_;
            col.assign(nv, 0);
            for (uint32_t v = 0; v < nv; ++v) {
                uint64_t used = 0;
                for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
                    for (int k = 0; k < 3; ++k) {
                        const uint32_t w = T[3 * vt[i] + k];
                        if (w < v) used |= uint64_t(1) << col[w];
                    }
                uint32_t c = 0;
                while (c < 63 && (used >> c & 1)) ++c;
                col[v] = uint8_t(c);  // colour 63 (never reached at valence < 63) is shared, see below
            }
        }
        // Per vertex, the sine of its ring's smallest angle; then whether it may move.
        const double near = kAnglePolishNear;
        const uint32_t nf = static_cast<uint32_t>(m_.num_triangles());
        std::vector<double>& tmin = pb_.tmin;
        std::vector<double>& worst = pb_.worst;
        std::vector<uint8_t>& ok = pb_.bad;
        tmin.resize(nf), worst.resize(nv), ok.resize(nv);
        parallel(nf, [&](uint32_t t) { tmin[t] = tri_min(T, t); });
        parallel(nv, [&](uint32_t v) {
            worst[v] = 1.0;
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) worst[v] = std::min(worst[v], tmin[vt[i]]);
        });
        parallel(nv, [&](uint32_t v) {
            // (Not ridge vertices, which the smoothing slides along their ridge's axis: freed in the
            // tangent plane they leave the ridge, as test RidgeVerticesSlideAlongTheRidge saw.)
            bool free = kind_[v] == 0 && !ct.locked[v] && vt_off[v + 1] - vt_off[v] >= 3 && col[v] < 63 &&
                        !(sb_.ridge.size() == nv && sb_.ridge[v]);
            for (uint32_t i = vt_off[v]; i < vt_off[v + 1] && free; ++i)
                for (int k = 0; k < 3; ++k) free = free && !(worst[T[3 * vt[i] + k]] < near);
            ok[v] = free;
        });
        uint32_t ncol = 0;
        for (uint32_t v = 0; v < nv; ++v)
            if (ok[v]) ncol = std::max(ncol, uint32_t(col[v]) + 1);
        std::vector<std::vector<uint32_t>> cls(ncol);
        for (uint32_t v = 0; v < nv; ++v)
            if (ok[v]) cls[col[v]].push_back(v);
        std::atomic<uint64_t> nmoved{0};
        for (uint32_t c = 0; c < ncol; ++c) {
            const std::vector<uint32_t>& L = cls[c];
            parallel(uint32_t(L.size()), [&](uint32_t li) {
                const uint32_t v = L[li];
                // The ring as (b, c) pairs, v's triangles turned to start at v, and each triangle's
                // floor: a triangle under kAnglePolishFloor may not get worse, the others not go under
                // it; the ring's normal and mean edge length at v.
                // (Local arrays, not thread_local vectors: their access and growth checks were a good
                // part of the cost; rings over kMaxRing triangles stay.)
                const V3 p = pos(v);
                const uint32_t kr = vt_off[v + 1] - vt_off[v];
                if (kr > kMaxRing) return;
                V3 ring[2 * kMaxRing];
                double old_m[kMaxRing];
                V3 n{0, 0, 0};
                double sl = 0;
                for (uint32_t j = 0; j < kr; ++j) {
                    const uint32_t t = vt[vt_off[v] + j];
                    const uint32_t* tv = &T[3 * t];
                    const int k = tv[0] == v ? 0 : tv[1] == v ? 1 : 2;
                    const V3 b = pos(tv[(k + 1) % 3]), c = pos(tv[(k + 2) % 3]);
                    ring[2 * j] = b, ring[2 * j + 1] = c;
                    old_m[j] = std::min(kAnglePolishFloor, tmin[t]);
                    n = n + cross(b - p, c - p);
                    sl += norm(b - p) + norm(c - p);
                }
                const double ln = norm(n);
                if (!(ln > 0)) return;
                n = (1.0 / ln) * n;
                const double edge = sl / (2.0 * double(kr));
                auto score = [&](V3 x) {
                    double f = 0;
                    for (uint32_t i = 0; i < kr; ++i) {
                        const V3 b = ring[2 * i], c = ring[2 * i + 1];
                        const V3 u = b - x, w = c - x, bc = c - b;
                        const V3 nn = cross(u, w);
                        const double dn = dot(nn, n), a2 = dot(nn, nn);
                        if (!(dn > 0) || !(4 * dn * dn > a2)) return -1.0;
                        const double lu = dot(u, u), lw = dot(w, w), lb = dot(bc, bc);
                        // min_angle(): the smallest angle is opposite the shortest edge.
                        const double pr = lu <= lw && lu <= lb ? lw * lb : lw <= lb ? lu * lb : lu * lw;
                        const double s2 = a2 / pr;
                        const double m = s2 >= 1 ? 1.0 : sqrt_nr(s2);
                        if (m < old_m[i]) return -1.0;
                        // Q of Frey and Borouchaki (quality.hpp): 2 sqrt(3) |n| / (perimeter * longest edge).
                        const double eu = sqrt_nr(lu), ew = sqrt_nr(lw), eb = sqrt_nr(lb);
                        f += m + kAnglePolishQ * 2 * kSqrt3 * sqrt_nr(a2) / ((eu + ew + eb) * std::max(eu, std::max(ew, eb)));
                    }
                    return f;
                };
                const double f0 = score(p);
                if (f0 < 0) return;
                V3 g{0, 0, 0};
                // The objective's gradient at p: per triangle (p, b, c) with u = b - p, w = c - p, the
                // sine of the smallest angle is |u x w| / (the product of the two longer edges) and Q
                // is 2 sqrt(3) |u x w| / (perimeter * longest edge); d|u x w|/dp = n^ x (c - b),
                // d|u|/dp = -u / |u|, d|w|/dp = -w / |w| (bc does not move).
                for (uint32_t i = 0; i < kr; ++i) {
                    const V3 b = ring[2 * i], c = ring[2 * i + 1];
                    const V3 u = b - p, w = c - p, bc = c - b;
                    const V3 nn = cross(u, w);
                    const double an = norm(nn);
                    if (!(an > 0)) continue;
                    const double eu = norm(u), ew = norm(w), eb = norm(bc);
                    if (!(eu > 0) || !(ew > 0)) continue;
                    const V3 dn = (1.0 / an) * cross(nn, bc), du = (-1.0 / eu) * u, dw = (-1.0 / ew) * w;
                    const V3 dlog_n = (1.0 / an) * dn;
                    // sine: the shortest edge is opposite the smallest angle
                    V3 ds;
                    double sv;
                    if (eb <= eu && eb <= ew) sv = an / (eu * ew), ds = dlog_n - (1.0 / eu) * du - (1.0 / ew) * dw;
                    else if (ew <= eu) sv = an / (eu * eb), ds = dlog_n - (1.0 / eu) * du;
                    else sv = an / (ew * eb), ds = dlog_n - (1.0 / ew) * dw;
                    if (sv > 1) sv = 1;
                    const double per = eu + ew + eb, lmax = std::max(eu, std::max(ew, eb));
                    const double q = 2 * kSqrt3 * an / (per * lmax);
                    V3 dq = dlog_n - (1.0 / per) * (du + dw);
                    if (lmax == eu) dq = dq - (1.0 / eu) * du;
                    else if (lmax == ew) dq = dq - (1.0 / ew) * dw;
                    g = g + sv * ds + (kAnglePolishQ * q) * dq;
                }
                g = g - dot(g, n) * n;  // in the tangent plane
                // A step of the size a quadratic of curvature (ring size) / edge^2 along the gradient
                // would take, at most kAnglePolishStep edges, halved up to twice until the sum grows.
                const double gl = norm(g);
                if (!(gl > 0)) return;
                const V3 dir = (1.0 / gl) * g;
                V3 x = p;
                double fx = f0;
                double h = std::min(0.5 * gl * edge * edge / double(kr), kAnglePolishStep * edge);
                for (int tr = 0; tr < 3; ++tr, h *= 0.5) {
                    const V3 y = p + h * dir;
                    const double fy = score(y);
                    if (fy > f0 + 1e-9) {
                        x = y, fx = fy;
                        break;
                    }
                }
                if (!(fx > f0 + 1e-5)) return;
                double qd[3] = {x.x, x.y, x.z};
                ClosestPointIndex::HitD hit = index_.closest_walk(qd, last_tri_[v], edge);
                if (hit.triangle == kInvalid) return;
                V3 y{hit.point[0], hit.point[1], hit.point[2]};
                if (!(score(y) > f0 + 1e-5)) return;
                float* q = m_.positions.data() + 3 * std::size_t(v);
                for (int k = 0; k < 3; ++k) q[k] = static_cast<float>(hit.point[k]);
                last_tri_[v] = hit.triangle;
                nmoved.fetch_add(1, std::memory_order_relaxed);
            });
        }
        return nmoved.load();
    }

    // Middle eigenvalue of the area-weighted spread of the unit normals of v's triangles (0: flat).
    double ring_spread(const std::vector<uint32_t>& T, const std::vector<uint32_t>& vt_off,
                       const std::vector<uint32_t>& vt, uint32_t v, double below = -1) const {
        Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
        double sa = 0;
        V3 sn{0, 0, 0};
        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i) {
            V3 n = tri_cross(T, vt[i]);
            double l = norm(n);
            if (!(l > 0)) continue;
            Eigen::Vector3d e(n.x / l, n.y / l, n.z / l);
            C += 0.5 * l * e * e.transpose();
            sa += 0.5 * l;
            sn = sn + n;
        }
        if (!(sa > 0)) return 0;
        if (below > 0) {
            // The eigen solver only when the answer can be over `below` (most rings are nearly flat):
            // C / sa has trace 1 and is positive semi-definite, so its middle eigenvalue is at most
            // 1 - u^T (C / sa) u for any unit u (the largest is at least that), u the mean normal. The
            // 1e-4 is far above the solver's rounding (the caller compares with `below` only).
            const double ls = norm(sn);
            if (ls > 0) {
                const Eigen::Vector3d u(sn.x / ls, sn.y / ls, sn.z / ls);
                if (1 - u.dot(C * u) / sa < below - 1e-4) return 0;
            }
        }
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
        es.computeDirect(C / sa, Eigen::EigenvaluesOnly);
        return es.eigenvalues()[1];
    }

    // Creases of the input near each coarse vertex: the same normal-spread test as on the coarse ring,
    // on the input triangles within a third of the vertex's mean edge length. The coarse ring alone
    // cannot tell a crease from a strongly curved smooth part at coarse resolution (both bend the
    // ring), and the input alone flags noise of scans at fine scale; a vertex is held only when both
    // agree. The input is only asked about vertices whose coarse ring already bends by half the
    // threshold: the others cannot become creases (flips never cross a bend, smoothing flattens), and
    // the input queries were the largest part of the clean-up's time on smooth meshes.
    // vt_off, vt: the vertex -> triangle lists of the current triangles.
    void input_creases(const std::vector<uint32_t>& vt_off, const std::vector<uint32_t>& vt) {
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const std::vector<uint32_t>& T = m_.triangles;
        const double sh = std::sin(opt_.feature_angle_deg * kPi / 360.0);
        const double crease_lambda = 0.5 * sh * sh;
        input_crease_.assign(nv, 0);
        parallel(nv, [&](uint32_t v) {
            if (vt_off[v] == vt_off[v + 1]) return;
            if (ring_spread(T, vt_off, vt, v, 0.5 * crease_lambda) <= 0.5 * crease_lambda) return;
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
            const double pd[3] = {p.x, p.y, p.z};
            double sa = 0;
            const Eigen::Matrix3d C = input_normal_covariance(index_, pd, radius, near, &sa);
            if (!(sa > 0)) return;
            Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
            es.computeDirect(C / sa, Eigen::EigenvaluesOnly);
            input_crease_[v] = es.eigenvalues()[1] > crease_lambda;
        });
    }

    // Appends to out, ascending, every i in [0, n) with keep(i): in parallel over fixed chunks (a
    // count, a prefix sum, a fill), so the result does not depend on the thread count.
    // compact() and compact_once() work in fixed chunks of this many slots (the result does not depend
    // on the thread count); inputs of one chunk are done serially.
    static constexpr uint32_t kChunk = 8192;
    template <class F>
    static void compact_serial(uint32_t n, std::vector<uint32_t>& out, F& keep) {
        for (uint32_t i = 0; i < n; ++i)
            if (keep(i)) out.push_back(i);
    }

    template <class F>
    void compact(uint32_t n, std::vector<uint32_t>& out, F&& keep) const {
        const uint32_t nch = (n + kChunk - 1) / kChunk;
        if (nch <= 1) return compact_serial(n, out, keep);
        std::vector<uint32_t> start(nch + 1, 0);
        auto chunks = [nch](auto&& body) { parallel_range(nch, 1, body); };
        chunks([&](uint32_t k) {
            uint32_t m = 0;
            for (uint32_t i = k * kChunk, e = std::min(n, i + kChunk); i < e; ++i) m += keep(i) ? 1 : 0;
            start[k + 1] = m;
        });
        for (uint32_t k = 0; k < nch; ++k) start[k + 1] += start[k];
        const std::size_t base = out.size();
        out.resize(base + start[nch]);
        chunks([&](uint32_t k) {
            std::size_t o = base + start[k];
            for (uint32_t i = k * kChunk, e = std::min(n, i + kChunk); i < e; ++i)
                if (keep(i)) out[o++] = i;
        });
    }

    // compact() for a costlier keep: tested once per slot (compact() tests each twice), each fixed
    // chunk's kept indices gathered at the chunk's own place in `scratch`, then moved together (a
    // mask and two scans of it were most of the first flip round's set-up at torus 1M -> 100k).
    template <class F>
    void compact_once(uint32_t n, std::vector<uint32_t>& out, std::vector<uint32_t>& scratch, F&& keep) const {
        const uint32_t nch = (n + kChunk - 1) / kChunk;
        if (nch <= 1) return compact_serial(n, out, keep);
        if (scratch.size() < n) scratch.resize(n);
        std::vector<uint32_t> start(nch + 1, 0);
        auto chunks = [nch](auto&& body) { parallel_range(nch, 1, body); };
        chunks([&](uint32_t k) {
            uint32_t m = k * kChunk;
            for (uint32_t i = k * kChunk, e = std::min(n, i + kChunk); i < e; ++i)
                if (keep(i)) scratch[m++] = i;
            start[k + 1] = m - k * kChunk;
        });
        for (uint32_t k = 0; k < nch; ++k) start[k + 1] += start[k];
        const std::size_t base = out.size();
        out.resize(base + start[nch]);
        chunks([&](uint32_t k) {
            std::copy(scratch.begin() + std::size_t(k) * kChunk,
                      scratch.begin() + std::size_t(k) * kChunk + (start[k + 1] - start[k]),
                      out.begin() + base + start[k]);
        });
    }

    // f(i) for i in [0, n); f must only write slot i's own data. Runs in the arena improve_mesh()
    // entered once (an arena per call cost more than the small flip rounds themselves); short ranges
    // run here.
    template <class F>
    void parallel(uint32_t n, F&& f) const {
        parallel_range(n, 512, f);
    }

    ImproveStats run() {
        ImproveStats st;
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        if (m_.triangles.empty()) return st;
        // The vertex -> triangle lists of the triangles as given: for the corner table and the
        // crease detection (both before any flip).
        std::vector<uint32_t> vt_off0, vt0;
        build_vertex_triangles(m_, vt_off0, vt0);
        CornerTable ct(m_.triangles, nv, vt_off0, vt0);
        if (opt_.held && opt_.held->size() == nv)
            for (uint32_t v = 0; v < nv; ++v) ct.locked[v] |= (*opt_.held)[v] != 0 ? 1 : 0;
        // A flip moves opposite-less slots between the quad's corners but never adds or removes one.
        has_open_corners_ = std::find(ct.opp.begin(), ct.opp.end(), kInvalid) != ct.opp.end();
        drift_.assign(nv, 0.0);
        last_tri_.assign(nv, kInvalid);
        {
            // Seeds of the warm-started projections: the placed vertices are on the input (placement
            // projects them), so a query within a tiny radius (a few BVH nodes) names their triangle;
            // the first projection was otherwise a full point query per vertex.
            // The caller's seeds (placement's feet) are checked and kept when within that radius: the
            // queries cost 2000 instructions each (a few BVH levels), the check a triangle's distance.
            const double tiny = 1e-5 * index_.diagonal();
            const bool seeded = seeds_ && seeds_->size() == nv;
            const uint32_t nt = static_cast<uint32_t>(index_.num_triangles());
            parallel(nv, [&](uint32_t v) {
                V3 p = pos(v);
                double pd[3] = {p.x, p.y, p.z};
                const uint32_t s = seeded ? (*seeds_)[v] : kInvalid;
                if (s < nt) {
                    double a[3], b[3], c[3], q[3];
                    index_.triangle(s, a, b, c);
                    if (closest_point_on_triangle(pd, a, b, c, q) <= tiny * tiny) {
                        last_tri_[v] = s;
                        return;
                    }
                }
                last_tri_[v] = index_.closest_within(pd, tiny).triangle;
            });
            index_.prepare_walks();
        }
        auto clock = [] {
            return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
        };
        double t0 = clock();
        if (opt_.smoothing_steps > 0) input_creases(vt_off0, vt0);
        st.seconds_creases = clock() - t0;
        // The lists of the triangles as given seed sb_'s (kept up to date from the flips' log).
        sb_.vt_off = std::move(vt_off0), sb_.vt = std::move(vt0);
        vt_log_.clear();
        vt_epoch_ = flip_epoch_;
        cos_feature_ = std::cos(opt_.feature_angle_deg * kPi / 180.0);
        if (opt_.sector_valences) {
            // Vertices whose fan can split into sectors (sector_valence_error): on a boundary (an
            // edge without opposite; flips never change which) or at a crease of the input.
            sector_v_.assign(nv, 0);
            const uint32_t nc = static_cast<uint32_t>(m_.triangles.size());
            for (uint32_t c = 0; has_open_corners_ && c < nc; ++c)
                if (ct.opp[c] == kInvalid)
                    sector_v_[m_.triangles[next_corner(c)]] = sector_v_[m_.triangles[prev_corner(c)]] = 1;
            for (uint32_t v = 0; v < nv && v < input_crease_.size(); ++v)
                if (input_crease_[v]) sector_v_[v] = 1;
            if (std::count(sector_v_.begin(), sector_v_.end(), uint8_t(0)) == std::ptrdiff_t(nv)) sector_v_.clear();
        }
        // After the first sweeps, one smoothing step only unsettles a few edges: on igea and fandisk,
        // 1, 2 or 10 sweeps between steps gave the same mesh. A sweep is budgeted as 10 parallel
        // rounds (a round flips the best candidate of each neighbourhood, a sweep flipped them all).
        auto flips = [&](uint32_t passes, const std::vector<uint8_t>* moved = nullptr) {
            double f0 = clock();
            st.flips += flip_rounds(ct, 10 * passes, moved);
            st.seconds_flips += clock() - f0;
        };
        const uint32_t between = std::min(opt_.flip_passes, opt_.flip_passes_between);
        for (uint32_t s = 0; s < opt_.smoothing_steps; ++s) {
            flips(s == 0 ? opt_.flip_passes : between);
            const uint32_t every = std::max(1u, opt_.project_every);
            double s0 = clock();
            const bool project = (s + 1) % every == 0 || s + 1 == opt_.smoothing_steps;
            const uint32_t moves = std::max(1u, opt_.moves_per_step);
            // One fold check per step, after its last move (undoing, where a triangle folded, all the
            // step's moves of its vertices): the check of every move was a sixth of the clean-up's
            // instructions at torus 1M -> 100k, and undoing is rare (none there).
            for (uint32_t k = 0; k < moves; ++k)
                st.reverted_moves += smooth_step(ct, project && k + 1 == moves, k > 0, k + 1 == moves);
            st.seconds_smooth += clock() - s0;
            ++st.smoothing_steps;
            st.fixed_vertices = fixed_count_;
        }
        // From here on the triangles are good: a valence flip may no longer make one poor (the valence
        // rule alone let one flip after the polish undo it: horse -> 5000, 34 -> 24 degrees). A
        // floor only forbids flips, so the two rules stay consistent (no flip cycles).
        valence_floor_ = std::sin(opt_.polish_angle_deg * kPi / 180.0);
        // Flips out of bent pairs too from here on (bend_flip_ok(); during the smoothing the pairs are
        // still moving and the triangles not yet final).
        bend_sine_ = std::sin(std::max(0.0, opt_.bend_flip_angle_deg) * kPi / 180.0);
        flips(opt_.flip_passes);
        for (uint32_t r = 0; r < opt_.polish_rounds; ++r) {
            bool more = false;
            double p0 = clock();
            uint64_t moved = polish(ct, &more);
            st.seconds_polish += clock() - p0;
            st.polished += moved;
            if (moved == 0 && !more) break;
            if (moved > 0) flips(between, &polish_moved_);
        }
        // Then the mean-angle polish (angle_polish()), which never lowers a triangle under
        // kAnglePolishFloor nor moves a vertex near one under kAnglePolishNear: the worst triangles
        // stay those the polish above left.
        for (uint32_t r = 0; r < opt_.angle_polish_rounds; ++r) {
            double p0 = clock();
            const uint64_t moved = angle_polish(ct);
            st.seconds_polish += clock() - p0;
            st.angle_polished += moved;
            if (moved == 0) break;
        }
        st.judged_edges = judged_;
        return st;
    }

private:
    Mesh& m_;
    const ClosestPointIndex& index_;
    ImproveOptions opt_;
    const std::vector<uint32_t>* seeds_;
    uint32_t fixed_count_ = 0;
    // Count of flip rounds that flipped, and its value when sb_'s vertex -> triangle lists were built.
    uint64_t flip_epoch_ = 0, vt_epoch_ = ~uint64_t(0);
    bool has_open_corners_ = true;  // some corner has no opposite (boundary, non-manifold, misoriented)
    bool unchecked_ = false;  // the last smooth_step() left its fold check to the next one
    bool tn_kept_ = false;  // sb_.td is that of the current positions (but tri_dirty_)
    std::vector<uint8_t> tri_dirty_;  // triangles flipped since sb_.td was computed
    std::vector<uint8_t> input_crease_;
    std::vector<uint8_t> sector_v_;  // sector_valence_error(): boundary and crease vertices (empty: none)
    std::vector<uint8_t> sector_live_;  // flip_rounds(): the sector_v_ with 2 or 3 stop edges at its start
    double cos_feature_ = 0.5;
    double valence_floor_ = 0;         // sine under which a valence flip may not lower the smaller angle
    double bend_sine_ = 0;             // bend_flip_ok(): poor triangles (sine), 0 while smoothing
    std::vector<uint8_t> kind_;        // last smoothing step: 0 free, 1 crease, 2 held, 3 boundary
    std::vector<uint8_t> stuck_;       // polish: vertices that could not improve when their turn came
    std::vector<uint32_t> crease_nb_;  // last smoothing step: the two crease neighbours of a kind-1 vertex
    struct SmoothBuffers {
        std::vector<uint32_t> vt_off, vt, bnb;
        std::vector<TriData> td;
        std::vector<V3> vn, vn0;
        std::vector<double> old_drift;
        std::vector<uint8_t> fixed, bcount, kind, held, ridge, bad, tmark, tok;
        std::vector<uint32_t> redo, undid;
        std::vector<float> old, next;
    } sb_;
    struct PolishBuffers {
        std::vector<double> tmin, worst;
        std::vector<uint8_t> bad;
        std::vector<float> next;
    } pb_;
    std::vector<uint8_t> ap_col_;  // angle_polish(): greedy colours of the vertices, at flip epoch ap_epoch_
    uint64_t ap_epoch_ = ~uint64_t(0);
    std::vector<uint32_t> last_tri_;  // input triangle of each vertex's last projection (warm start)
    // Flips since sb_'s vertex -> triangle lists were built: (vertex << 32 | triangle it gained, or
    // kInvalid for one that lost a triangle); and the refresh's output buffers.
    std::vector<uint64_t> vt_log_;
    std::vector<uint32_t> vt_new_off_, vt_new_;
    std::vector<double> drift_;  // length of the tangential moves of each vertex since its last projection
    // flip_rounds() scratch, kept across calls.
    std::unique_ptr<std::atomic<uint64_t>[]> vmax_;
    uint32_t vmax_size_ = 0;
    std::vector<uint8_t> touched_, fr_sel_, fr_wait_, emark_, fr_ring_, polish_moved_, fr_stop_;
    std::vector<V3> fr_nsum_;  // flip_rounds(): area-weighted normals of the sector vertices
    bool flips_converged_ = false;  // the last flip_rounds() call left no edge to judge
    // Judging edges again only where they can have changed (flip_key's rejection_limit): per vertex
    // the sum of its displacements between flip_rounds() calls (from the positions of the last call,
    // fc_snap_), per corner of an edge the limit under which its rejection holds (-1: judge it).
    std::vector<double> fc_disp_;
    std::vector<float> fc_snap_;
    mutable std::vector<double> fc_lim_;
    uint64_t judged_ = 0;
    bool fc_compute_ = true;  // this round's rejections record their limits
    uint32_t fc_calls_ = 0;   // flip_rounds() calls so far  // flip_key() calls of flip_rounds()
    std::vector<uint64_t> fr_key_, fr_scratch_key_;
    std::vector<uint32_t> fr_next_, fr_flipped_, fr_active_, fr_cand_, fr_scratch_;
};

}  // namespace

ImproveStats improve_mesh(Mesh& coarse, const ClosestPointIndex& input_index, const ImproveOptions& opt,
                          int threads, const std::vector<uint32_t>* seeds) {
    // The triangles in the order of their lowest vertex while improve runs (a stable counting sort),
    // and back in their slots at the end. The passes go over the vertices in order and read their
    // rings' per-triangle data (smooth_step()'s td, 48 B per triangle): in the dual's order a ring's
    // triangles lay hundreds of slots apart (torus 1M -> 100k: median span 441), so nearly every
    // triangle was a cache miss at each move, a third of the move's time (perf); in this order the
    // rings of consecutive vertices share and follow each other's cache lines (the prefetcher sees a
    // stream). The sums over a ring and the flips' corner order (ties) follow the order, so the output
    // could differ at the rounding level; measured: the same bytes on the md5 cases (torus 1M -> 1k,
    // 10k, 100k, Dragon -> 20k, bunny -> 300, fandisk -> 2000, horse -> 5000, threads 1 and 2).
    // Torus 1M -> 100k (bench_improve replay, perf samples over 3 runs, interleaved): the moves
    // 3288-3493 -> 1738-2080 samples; the simulated D1 misses of the moves only 6.2M -> 5.7M (the
    // gain is the hardware prefetch, which callgrind does not model).
    const uint32_t nf = static_cast<uint32_t>(coarse.num_triangles());
    const uint32_t nv = static_cast<uint32_t>(coarse.num_vertices());
    std::vector<uint32_t> slot;  // slot[i]: where the i-th triangle of the sorted order came from
    if (opt.sort_triangles && nf > 1) {
        std::vector<uint32_t>& T = coarse.triangles;
        std::vector<uint32_t> start(std::size_t(nv) + 1, 0);
        auto low = [&](uint32_t t) { return std::min({T[3 * t], T[3 * t + 1], T[3 * t + 2]}); };
        bool valid = true;
        for (uint32_t t = 0; t < nf && valid; ++t) {
            const uint32_t l = low(t);
            valid = l < nv;
            if (valid) ++start[l + 1];
        }
        if (valid) {
            for (uint32_t v = 0; v < nv; ++v) start[v + 1] += start[v];
            slot.resize(nf);
            for (uint32_t t = 0; t < nf; ++t) slot[start[low(t)]++] = t;
            std::vector<uint32_t> sorted(T.size());
            for (uint32_t i = 0; i < nf; ++i)
                for (int k = 0; k < 3; ++k) sorted[3 * std::size_t(i) + k] = T[3 * std::size_t(slot[i]) + k];
            T.swap(sorted);
        }
    }
    Improver imp(coarse, input_index, opt, seeds);
    ImproveStats st;
    run_in_arena(threads, [&] { st = imp.run(); });
    if (!slot.empty()) {
        std::vector<uint32_t>& T = coarse.triangles;
        std::vector<uint32_t> back(T.size());
        for (uint32_t i = 0; i < nf; ++i)
            for (int k = 0; k < 3; ++k) back[3 * std::size_t(slot[i]) + k] = T[3 * std::size_t(i) + k];
        T.swap(back);
    }
    return st;
}

}  // namespace meshcvd
