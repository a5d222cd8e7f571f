// Count-preserving vertex relocation (see relocate.hpp): collapse a low-valence vertex into a neighbour,
// re-insert the same index by splitting the fan of a high-valence vertex. Both are local operations on
// a corner table (Rossignac's: triangle t has corners 3t..3t+2, opp[c] is the corner across the edge
// facing c). A collapse frees exactly the two triangle slots a split needs, so the arrays never grow.
// Every write goes through a journal, so a relocation that fails a test (or does not lower the
// valence energy) is undone exactly.

#include "relocate.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "adjacency.hpp"
#include "input_normals.hpp"
#include "meshcvd/quality.hpp"

// Eigen3 headers include each other relatively (as in improve.cpp).
#include <Eigen/Dense>

namespace meshcvd {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Triangles whose smallest angle is under 10 degrees (this is its sine) have unreliable normals: the
// coarse crease test ignores them (improve.cpp uses the same bound).
constexpr double kReliableSine = 0.17364817766693033;

struct V3 {
    double x = 0, y = 0, z = 0;
};
inline V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V3 operator*(double s, V3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline double norm(V3 a) { return std::sqrt(dot(a, a)); }
inline V3 unit(V3 a) {
    const double l = norm(a);
    return l > 0 ? (1.0 / l) * a : V3{};
}

inline uint32_t nxt(uint32_t c) { return c % 3 == 2 ? c - 2 : c + 1; }
inline uint32_t prv(uint32_t c) { return c % 3 == 0 ? c + 2 : c - 1; }

// Sine of the smallest angle of triangle (a, b, c): 2 area / (product of the two longest edges).
double min_angle_sine(V3 a, V3 b, V3 c) {
    const double l0 = dot(b - a, b - a), l1 = dot(c - b, c - b), l2 = dot(a - c, a - c);
    const double twice_area = norm(cross(b - a, c - a));
    double m = std::max(l0, std::max(l1, l2)), s;
    if (m == l0) s = std::max(l1, l2);
    else if (m == l1) s = std::max(l0, l2);
    else s = std::max(l0, l1);
    const double d = std::sqrt(m * s);
    return d > 0 ? twice_area / d : 0.0;
}

double tri_min_sine(const Mesh& m, uint32_t t) {
    auto p = [&](uint32_t v) {
        const float* q = &m.positions[3ull * v];
        return V3{q[0], q[1], q[2]};
    };
    const uint32_t* T = &m.triangles[3ull * t];
    return min_angle_sine(p(T[0]), p(T[1]), p(T[2]));
}

// Scratch of input_normal_gap() (reused: no allocation per call).
struct GapScratch {
    std::vector<uint32_t> tris;
    std::vector<double> normals, angles;  // unit normal and area per triangle (4 each); angles in degrees
};

// The widest gap (degrees) between the input's triangle normals within `radius` of p, seen as angles
// in the plane of their two main directions (the two largest eigenvectors of their area-weighted
// covariance); triangles under 1% of the area are left out (a stray triangle of noise). A sharp edge
// of the input has two flat sides and no normal between them: the gap is its dihedral angle (80-90
// degrees at fandisk's creases). A rounded part bent as much has normals all along the way: the gap
// stays small (at most 53 degrees at the coarse bends of the organic shared meshes -> 2000). Of the
// circular gaps the widest is the outside of the normals' span: the next widest is the one inside.
double input_normal_gap(const ClosestPointIndex& index, V3 p, double radius, GapScratch& s) {
    s.normals.clear();
    s.angles.clear();
    double sa = 0;
    const double pd[3] = {p.x, p.y, p.z};
    const Eigen::Matrix3d C = input_normal_covariance(index, pd, radius, s.tris, &sa, &s.normals);
    if (!(sa > 0)) return 0;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
    es.computeDirect(C / sa, Eigen::ComputeEigenvectors);
    const Eigen::Vector3d u = es.eigenvectors().col(2), w = es.eigenvectors().col(1);
    for (size_t i = 0; i < s.normals.size(); i += 4) {
        if (s.normals[i + 3] < 0.01 * sa) continue;
        const Eigen::Vector3d e(s.normals[i], s.normals[i + 1], s.normals[i + 2]);
        s.angles.push_back(std::atan2(e.dot(w), e.dot(u)) * (180.0 / kPi));
    }
    if (s.angles.size() < 2) return 0;
    std::sort(s.angles.begin(), s.angles.end());
    double g1 = s.angles.front() + 360.0 - s.angles.back(), g2 = 0;
    for (size_t i = 1; i < s.angles.size(); ++i) {
        const double g = s.angles[i] - s.angles[i - 1];
        if (g > g1)
            g2 = g1, g1 = g;
        else
            g2 = std::max(g2, g);
    }
    return g2;
}

// A coarse crease v-w0, v-w1 runs along a sharp edge of the input: the input's normals within `radius`
// leave a gap wider than the feature angle at v, or else at both crease edges' midpoints (a vertex
// just beside a crease corner of fandisk sees one side only: gap 0 at v, 90 at the midpoints; with
// the midpoints required too, fandisk -> 2000 seed 2 min angle 35.04 -> 32.90).
bool on_sharp_input_edge(const ClosestPointIndex& index, V3 v, V3 w0, V3 w1, double radius,
                         double feature_deg, GapScratch& s) {
    if (input_normal_gap(index, v, radius, s) > feature_deg) return true;
    return input_normal_gap(index, 0.5 * (v + w0), radius, s) > feature_deg &&
           input_normal_gap(index, 0.5 * (v + w1), radius, s) > feature_deg;
}

class Relocator {
public:
    Relocator(Mesh& m, const ClosestPointIndex* index, const RelocateOptions& opt)
        : m_(m), index_(index), opt_(opt) {
        cos_feature_ = std::cos(opt.feature_angle_deg * kPi / 180.0);
        const double sh = std::sin(opt.feature_angle_deg * kPi / 360.0);
        crease_lambda_ = 0.5 * sh * sh;
        cos_change_ = std::cos(opt.max_normal_change_deg * kPi / 180.0);
    }

    // Corner table of a manifold, oriented mesh; false (and nothing to do) otherwise.
    bool init(const Topology& top) {
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        const uint32_t nc = static_cast<uint32_t>(m_.triangles.size());
        if (nv < 8) return false;
        if (!top.manifold || !top.oriented || top.unreferenced_vertices > 0 || top.degenerate_triangles > 0 ||
            top.duplicate_triangles > 0)
            return false;
        const uint32_t* T = m_.triangles.data();
        // vertex -> corners (CSR), then the opposite of each corner: the corner whose triangle runs the
        // facing edge the other way.
        std::vector<uint32_t> off(nv + 1, 0), vcs(nc);
        for (uint32_t c = 0; c < nc; ++c) ++off[T[c] + 1];
        for (uint32_t v = 0; v < nv; ++v) off[v + 1] += off[v];
        {
            std::vector<uint32_t> fill(off.begin(), off.end() - 1);
            for (uint32_t c = 0; c < nc; ++c) vcs[fill[T[c]]++] = c;
        }
        opp_.assign(nc, kInvalid);
        tc_.assign(nv, 0);
        vc_.assign(nv, kInvalid);
        boundary_.assign(nv, 0);
        for (uint32_t v = 0; v < nv; ++v) {
            tc_[v] = off[v + 1] - off[v];
            if (tc_[v] > 0) vc_[v] = vcs[off[v]];
        }
        for (uint32_t c = 0; c < nc; ++c) {
            // Edge facing c runs u -> w in c's triangle; its partner runs w -> u: a corner k of w with
            // T[nxt(k)] == u, whose facing corner is prv(k).
            const uint32_t u = T[nxt(c)], w = T[prv(c)];
            for (uint32_t i = off[w]; i < off[w + 1]; ++i) {
                const uint32_t k = vcs[i];
                if (T[nxt(k)] == u) {
                    opp_[c] = prv(k);
                    break;
                }
            }
            if (opp_[c] == kInvalid) boundary_[u] = boundary_[w] = 1;
        }
        // A boundary vertex's vc_ is its fan's first corner (no opposite behind it): not needed, as
        // boundary vertices are never walked.
        in_use_.assign(nv, 0);
        held_cache_.assign(nv, 0);
        return true;
    }

    RelocateStats run(std::vector<Relocation>* log) {
        RelocateStats st;
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        std::vector<std::pair<int, uint32_t>> remove, split;
        for (uint32_t round = 0; round < opt_.max_rounds; ++round) {
            remove.clear();
            split.clear();
            std::vector<uint8_t> near_bad;
            if (opt_.target_angle_deg > 0) {
                // Only the vertices of triangles whose smallest angle is under the target are removed.
                const double sb = std::sin(opt_.target_angle_deg * kPi / 180.0);
                near_bad.assign(nv, 0);
                for (uint32_t t = 0; t < m_.num_triangles(); ++t)
                    if (m_.triangles[3 * t] != kInvalid && tri_sine(t) < sb)
                        for (int i = 0; i < 3; ++i) near_bad[m_.triangles[3 * t + i]] = 1;
            }
            for (uint32_t v = 0; v < nv; ++v) {
                if (boundary_[v] || tc_[v] == 0) continue;
                const int k = static_cast<int>(tc_[v]);
                if (k <= opt_.max_remove_valence && (near_bad.empty() || near_bad[v]))
                    remove.push_back({-energy_at(k, 6), v});
                else if (k >= opt_.min_split_valence) split.push_back({best_split_gain(k), v});
            }
            if (remove.empty() || split.empty()) break;
            std::sort(remove.begin(), remove.end());
            std::sort(split.begin(), split.end());
            ++epoch_;
            uint64_t done = 0;
            for (const auto& r : remove) {
                const uint32_t a = r.second;
                if (in_use_[a] == epoch_ || tc_[a] == 0 || static_cast<int>(tc_[a]) > opt_.max_remove_valence)
                    continue;
                if (held(a) || (opt_.hold_ring && ring_held(a))) continue;
                uint32_t tries = 0;
                for (const auto& s : split) {
                    const uint32_t c = s.second;
                    if (r.first + s.first >= 0) break;  // sorted: no later candidate gains
                    if (c == a || in_use_[c] == epoch_ || split_failed_[c] == epoch_) continue;
                    if (static_cast<int>(tc_[c]) < opt_.min_split_valence || held(c)) continue;
                    if (++tries > 8) break;
                    const int res = try_relocate(a, c);
                    if (res == 1) {
                        if (log) log->push_back(last_);
                        ++done;
                        break;
                    }
                    ++st.refused;
                    if (res == -1) break;  // a cannot be collapsed: no split will help
                }
            }
            st.relocations += done;
            ++st.rounds;
            if (done == 0) break;
        }
        return st;
    }

    // Crease relocations (relocate_crease_vertices()): a crease vertex whose fan has a side of only
    // two triangles (two 90-degree corners at it: the row beside the crease has fewer vertices than
    // the crease) is collapsed along the crease into one of its two crease neighbours, and re-inserted
    // by splitting the nearest interior, non-crease fan of valence >= min_split_valence.
    RelocateStats run_creases(std::vector<Relocation>* log) {
        RelocateStats st;
        const uint32_t nv = static_cast<uint32_t>(m_.num_vertices());
        std::vector<uint32_t> remove, hubs;
        std::vector<std::pair<double, uint32_t>> near;
        for (uint32_t round = 0; round < opt_.max_crease_rounds; ++round) {
            remove.clear();
            hubs.clear();
            // The scan reads each triangle's unit normal (zero: unreliable) from one pass; the
            // loop below computes them afresh (its collapses and splits change triangles).
            const uint32_t nf = static_cast<uint32_t>(m_.num_triangles());
            tn_.resize(nf);
            for (uint32_t t = 0; t < nf; ++t)
                tn_[t] = m_.triangles[3 * t] == kInvalid || tri_sine(t) < kReliableSine ? V3{}
                                                                                        : unit(tri_cross(t));
            tn_valid_ = true;
            for (uint32_t v = 0; v < nv; ++v) {
                if (boundary_[v] || tc_[v] == 0) continue;
                uint32_t e0, e1;
                int s0, s1;
                if (crease_sides(v, &e0, &e1, &s0, &s1)) {
                    if (std::min(s0, s1) == 2 && (!opt_.keep || !(*opt_.keep)[v]) &&
                        on_input_crease(v, e0, e1))
                        remove.push_back(v);
                } else if (static_cast<int>(tc_[v]) >= opt_.min_split_valence) {
                    hubs.push_back(v);
                }
            }
            tn_valid_ = false;
            if (remove.empty() || hubs.empty()) break;
            ++epoch_;
            uint64_t done = 0;
            for (const uint32_t a : remove) {
                if (in_use_[a] == epoch_ || tc_[a] == 0) continue;
                uint32_t e0, e1;
                int s0, s1;
                if (!crease_sides(a, &e0, &e1, &s0, &s1) || std::min(s0, s1) != 2) continue;
                // The neighbour to collapse into: one of the two crease neighbours (tried in turn);
                // the collapse is kept only if that neighbour is then a crease vertex (two crease
                // edges) with both sides at most 4 triangles (tested on the collapsed mesh).
                const V3 pa = pos(a);
                near.clear();
                for (const uint32_t c : hubs)
                    if (c != a && in_use_[c] != epoch_ && static_cast<int>(tc_[c]) >= opt_.min_split_valence)
                        near.push_back({dot(pos(c) - pa, pos(c) - pa), c});
                const size_t keep = std::min<size_t>(near.size(), 8);
                std::partial_sort(near.begin(), near.begin() + keep, near.end());
                // Collapsed once (into the first crease neighbour that passes), then re-inserted into
                // the first of the nearest hubs whose split passes (split() changes nothing when it
                // fails); undone if none does.
                journal_.clear();
                uint32_t b = kInvalid;
                bool collapsed = false;
                for (const uint32_t nb : {e0, e1}) {
                    if (boundary_[nb] || in_use_[nb] == epoch_) continue;
                    only_b_ = nb;
                    collapsed = collapse(a, b);
                    only_b_ = kInvalid;
                    if (!collapsed) continue;
                    uint32_t f0, f1;
                    int t0, t1;
                    if (crease_sides(b, &f0, &f1, &t0, &t1) && std::max(t0, t1) <= 4) break;
                    undo();
                    collapsed = false;
                }
                if (!collapsed) continue;
                uint32_t c = kInvalid;
                for (size_t i = 0; i < keep && c == kInvalid; ++i) {
                    const uint32_t h = near[i].second;
                    if (h == b || tc_[h] < 4 || held(h) || ring_held(h)) continue;
                    if (split(h, a))
                        c = h;
                    else
                        ++st.refused;
                }
                if (c == kInvalid) {
                    undo();
                    continue;
                }
                for (const Entry& en : journal_) {
                    if (en.kind != kT) continue;
                    for (uint32_t j = 0; j < 3; ++j) {
                        const uint32_t v = m_.triangles[3 * (en.index / 3) + j];
                        if (v == kInvalid) continue;
                        in_use_[v] = epoch_;
                        held_cache_[v] = 0;
                    }
                }
                in_use_[a] = in_use_[b] = in_use_[c] = epoch_;
                journal_.clear();
                if (log) log->push_back({a, b, c});
                ++done;
            }
            st.relocations += done;
            ++st.rounds;
            if (done == 0) break;
        }
        return st;
    }

private:
    // v's fan crossed by exactly two coarse crease edges (dihedral over the feature angle, between
    // reliable triangles): their far vertices e0, e1 and the triangle counts of the two sides.
    bool crease_sides(uint32_t v, uint32_t* e0, uint32_t* e1, int* s0, int* s1) {
        ring_corners(v, scratch_cc_);
        const size_t k = scratch_cc_.size();
        int idx[3], n = 0;
        for (size_t i = 0; i < k; ++i) {
            const uint32_t t0 = scratch_cc_[(i + k - 1) % k] / 3, t1 = scratch_cc_[i] / 3;
            bool bends;
            if (tn_valid_) {
                const V3 n0 = tn_[t0], n1 = tn_[t1];
                bends = dot(n0, n0) > 0 && dot(n1, n1) > 0 && dot(n0, n1) < cos_feature_;
            } else {
                bends = tri_sine(t0) >= kReliableSine && tri_sine(t1) >= kReliableSine &&
                        dot(unit(tri_cross(t0)), unit(tri_cross(t1))) < cos_feature_;
            }
            if (bends) {
                if (n == 2) return false;
                idx[n++] = static_cast<int>(i);
            }
        }
        if (n != 2) return false;
        *e0 = m_.triangles[nxt(scratch_cc_[idx[0]])];
        *e1 = m_.triangles[nxt(scratch_cc_[idx[1]])];
        *s0 = idx[1] - idx[0];
        *s1 = static_cast<int>(k) - *s0;
        return true;
    }

    // --- state and journal ---------------------------------------------------------------------
    enum Kind : uint8_t { kT, kOpp, kVc, kTc, kPos };
    struct Entry {
        Kind kind;
        uint32_t index, old;
    };
    void set_t(uint32_t c, uint32_t v) {
        journal_.push_back({kT, c, m_.triangles[c]});
        m_.triangles[c] = v;
    }
    void set_opp(uint32_t c, uint32_t o) {
        if (c == kInvalid) return;
        journal_.push_back({kOpp, c, opp_[c]});
        opp_[c] = o;
    }
    void set_vc(uint32_t v, uint32_t c) {
        journal_.push_back({kVc, v, vc_[v]});
        vc_[v] = c;
    }
    void add_tc(uint32_t v, int d) {
        journal_.push_back({kTc, v, tc_[v]});
        tc_[v] = static_cast<uint32_t>(static_cast<int>(tc_[v]) + d);
    }
    void set_pos(uint32_t v, V3 p) {
        const float f[3] = {static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.z)};
        for (int k = 0; k < 3; ++k) {
            uint32_t bits;
            std::memcpy(&bits, &m_.positions[3ull * v + k], 4);
            journal_.push_back({kPos, 3 * v + static_cast<uint32_t>(k), bits});
            m_.positions[3ull * v + k] = f[k];
        }
    }
    void undo() {
        for (size_t i = journal_.size(); i-- > 0;) {
            const Entry& e = journal_[i];
            switch (e.kind) {
                case kT: m_.triangles[e.index] = e.old; break;
                case kOpp: opp_[e.index] = e.old; break;
                case kVc: vc_[e.index] = e.old; break;
                case kTc: tc_[e.index] = e.old; break;
                case kPos: std::memcpy(&m_.positions[e.index], &e.old, 4); break;
            }
        }
        journal_.clear();
    }

    V3 pos(uint32_t v) const {
        const float* p = &m_.positions[3ull * v];
        return {p[0], p[1], p[2]};
    }
    V3 tri_cross(uint32_t t) const {
        const uint32_t* T = &m_.triangles[3ull * t];
        const V3 a = pos(T[0]);
        return cross(pos(T[1]) - a, pos(T[2]) - a);
    }
    double tri_sine(uint32_t t) const {
        const uint32_t* T = &m_.triangles[3ull * t];
        return min_angle_sine(pos(T[0]), pos(T[1]), pos(T[2]));
    }

    // Corners of interior vertex v in ring order: cc[i] in triangle (v, w_i, w_{i+1}).
    void ring_corners(uint32_t v, std::vector<uint32_t>& cc) const {
        cc.clear();
        uint32_t c = vc_[v];
        const uint32_t limit = tc_[v];
        for (uint32_t i = 0; i < limit; ++i) {
            cc.push_back(c);
            c = nxt(opp_[nxt(c)]);
        }
    }

    static int energy_at(int valence, int target) { return (valence - target) * (valence - target); }
    int energy(uint32_t v, uint32_t tc) const {
        return boundary_[v] ? energy_at(static_cast<int>(tc) + 1, 4) : energy_at(static_cast<int>(tc), 6);
    }
    // Gain of splitting a fan of valence k into two balanced halves (the ring ends' +1 left out): only
    // the sort key of the candidates; the real change is measured on the mesh.
    static int best_split_gain(int k) {
        const int j = k / 2;
        return energy_at(j + 2, 6) + energy_at(k - j + 2, 6) - energy_at(k, 6);
    }

    // Crease vertex (held): a coarse edge at it between two reliable triangles bends by more than the
    // feature angle, or the input's normals within half an edge of it spread by more than half of it
    // from their mean (a crease of the input runs there). Cached per position (cleared when moved).
    bool held(uint32_t v) {
        if (boundary_[v]) return true;
        if (held_cache_[v] != 0) return held_cache_[v] == 2;
        bool crease = false;
        ring_corners(v, scratch_cc_);
        const size_t k = scratch_cc_.size();
        double edge_sum = 0;
        for (size_t i = 0; i < k && !crease; ++i) {
            const uint32_t t0 = scratch_cc_[(i + k - 1) % k] / 3, t1 = scratch_cc_[i] / 3;
            edge_sum += norm(pos(m_.triangles[nxt(scratch_cc_[i])]) - pos(v));
            if (tri_sine(t0) < kReliableSine || tri_sine(t1) < kReliableSine) continue;
            if (dot(unit(tri_cross(t0)), unit(tri_cross(t1))) < cos_feature_) crease = true;
        }
        if (!crease && index_ != nullptr && k > 0 && opt_.input_creases)
            crease = input_crease(pos(v), edge_sum / k / 3.0);
        held_cache_[v] = crease ? 2 : 1;
        return crease;
    }

    // The crease v-e0, v-e1 found on the coarse mesh is a sharp edge of the input too
    // (on_sharp_input_edge(), within a third of the mean edge at v). held()'s covariance test cannot tell: a
    // coarse bend over the feature angle on an organic shape is a rounded part whose normals spread
    // as widely, and relocating along it moved the mesh off the input (bunny_pmp_closed -> 2000:
    // Hausdorff 0.757% -> 0.997%, horse 1.304% -> 1.486%). Without an input index: accepted.
    bool on_input_crease(uint32_t v, uint32_t e0, uint32_t e1) {
        if (index_ == nullptr || !opt_.input_creases) return true;
        ring_corners(v, scratch_cc_);
        const size_t k = scratch_cc_.size();
        if (k == 0) return false;
        double edge_sum = 0;
        for (size_t i = 0; i < k; ++i) edge_sum += norm(pos(m_.triangles[nxt(scratch_cc_[i])]) - pos(v));
        const double r = edge_sum / k / 3.0;
        const V3 p = pos(v);
        return on_sharp_input_edge(*index_, p, pos(e0), pos(e1), r, opt_.feature_angle_deg, gap_);
    }

    // As improve.cpp's input_creases(): the area-weighted covariance of the input's unit normals
    // within `radius` of p; its middle eigenvalue is large where the normals gather around two
    // directions (a crease) or more (a corner), not for scan noise or a smooth bend.
    bool input_crease(V3 p, double radius) {
        double sa = 0;
        const double pd[3] = {p.x, p.y, p.z};
        const Eigen::Matrix3d C = input_normal_covariance(*index_, pd, radius, scratch_tris_, &sa);
        if (!(sa > 0)) return false;
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
        es.computeDirect(C / sa, Eigen::EigenvaluesOnly);
        return es.eigenvalues()[1] > crease_lambda_;
    }

    // Some vertex of a's ring is held: a sits at a crease or a thin part's edge, where removing it
    // frees its neighbours' classification in the clean-up (measured on the Dragon: a neighbour then
    // slid 1.4 edges and the Hausdorff distance rose from 0.77% to 1.06%).
    bool ring_held(uint32_t a) {
        ring_corners(a, ring_cc_);
        for (uint32_t c : ring_cc_)
            if (held(m_.triangles[nxt(c)])) return true;
        return false;
    }

    // p onto the input; false where the nearest point is not on p's own sheet as seen from the fan
    // (facing away from `fan`, or farther than `radius`: a thin part's other side).
    bool project(V3& p, V3 fan, double radius) const {
        if (!index_) return true;
        const double pd[3] = {p.x, p.y, p.z};
        const ClosestPointIndex::HitD h = index_->closest_within(pd, radius);
        if (h.triangle == kInvalid) return false;
        double a[3], b[3], c[3];
        index_->triangle(h.triangle, a, b, c);
        const V3 n = cross(V3{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, V3{c[0] - a[0], c[1] - a[1], c[2] - a[2]});
        if (!(norm(n) > 0) || dot(unit(n), fan) < 0.5) return false;
        p = {h.point[0], h.point[1], h.point[2]};
        return true;
    }

    // --- the operations ----------------------------------------------------------------------------

    // Collapses interior vertex a into its best neighbour b (journaled). Tests: link condition (the
    // common neighbours of a and b are exactly the two across the edge), every valence stays >= 3, the
    // relabelled triangles turn no more than allowed from a's fan normal, and a is not a tip (its
    // height over the new fan under a fifth of its mean edge). Returns false (nothing changed) if no
    // neighbour passes.
    bool collapse(uint32_t a, uint32_t& b_out) {
        std::vector<uint32_t>& cc = col_cc_;
        ring_corners(a, cc);
        const uint32_t k = static_cast<uint32_t>(cc.size());
        if (k < 3) return false;
        std::vector<uint32_t>& w = col_w_;
        w.resize(k);
        V3 fan;
        double min_old = 1.0, edge_sum = 0;
        const V3 pa = pos(a);
        for (uint32_t i = 0; i < k; ++i) {
            w[i] = m_.triangles[nxt(cc[i])];
            const V3 n = tri_cross(cc[i] / 3);
            fan = fan + n;
            edge_sum += norm(pos(w[i]) - pa);
        }
        fan = unit(fan);
        for (uint32_t i = 0; i < k; ++i) min_old = std::min(min_old, dot(unit(tri_cross(cc[i] / 3)), fan));
        const double thr = std::max(0.1, std::min(cos_change_, min_old));
        int best_delta = 1 << 30;
        uint32_t best_i = kInvalid;
        for (uint32_t i = 0; i < k; ++i) {
            const uint32_t b = w[i], x = w[(i + 1) % k], y = w[(i + k - 1) % k];
            if (boundary_[b]) continue;
            if (only_b_ != kInvalid && b != only_b_) continue;  // run_creases(): along the crease
            const int vb = static_cast<int>(tc_[b]) + static_cast<int>(k) - 4;
            if (vb < 3) continue;
            if (static_cast<int>(tc_[x]) + boundary_[x] - 1 < 3 || static_cast<int>(tc_[y]) + boundary_[y] - 1 < 3)
                continue;
            // Link condition.
            ring_corners(b, scratch_cc_);
            bool ok = true;
            for (uint32_t c : scratch_cc_) {
                const uint32_t u = m_.triangles[nxt(c)];
                if (u == a || u == x || u == y) continue;
                if (std::find(w.begin(), w.end(), u) != w.end()) {
                    ok = false;
                    break;
                }
            }
            if (!ok) continue;
            // Geometry of the triangles that a's fan becomes (all but the two around edge a-b).
            // a's distance to the new fan (not to its planes: a sliver's plane can pass near a tip)
            // bounds what the collapse takes away from the surface.
            const V3 pb = pos(b);
            double dist2 = 1e300;
            const double pad[3] = {pa.x, pa.y, pa.z}, pbd[3] = {pb.x, pb.y, pb.z};
            for (uint32_t j = 1; j + 1 < k && ok; ++j) {
                const V3 q = pos(w[(i + j) % k]), r = pos(w[(i + j + 1) % k]);
                const V3 n = cross(q - pb, r - pb);
                if (only_b_ != kInvalid) {
                    // Along a crease (run_creases()) a's fan has two sides facing apart, so no one
                    // fan normal bounds them: each triangle may turn by at most max_normal_change
                    // from what it was.
                    if (norm(n) == 0 || dot(unit(n), unit(tri_cross(cc[(i + j) % k] / 3))) < cos_change_)
                        ok = false;
                } else if (norm(n) == 0 || dot(unit(n), fan) < thr) {
                    ok = false;
                }
                const double qd[3] = {q.x, q.y, q.z}, rd[3] = {r.x, r.y, r.z};
                double out[3];
                dist2 = std::min(dist2, closest_point_on_triangle(pad, pbd, qd, rd, out));
            }
            const double tol =
                (only_b_ != kInvalid ? opt_.max_removed_distance_crease : opt_.max_removed_distance) *
                edge_sum / k;
            if (!ok || dist2 > tol * tol) continue;
            const int delta = energy_at(vb, 6) - energy_at(static_cast<int>(tc_[b]), 6) +
                              energy(x, tc_[x] - 1) - energy(x, tc_[x]) + energy(y, tc_[y] - 1) - energy(y, tc_[y]);
            if (delta < best_delta) {
                best_delta = delta;
                best_i = i;
            }
        }
        if (best_i == kInvalid) return false;
        // Rotate so that cc[0] is triangle (a, b, x) and cc[k-1] is (a, y, b).
        std::rotate(cc.begin(), cc.begin() + best_i, cc.end());
        std::rotate(w.begin(), w.begin() + best_i, w.end());
        const uint32_t b = w[0], x = w[1], y = w[k - 1];
        const uint32_t c0 = cc[0], cl = cc[k - 1];
        // Edge b-x (facing a in t0) and edge a-x (facing b in t0) become one edge.
        const uint32_t o_bx = opp_[c0], o_ax = opp_[nxt(c0)];
        set_opp(o_bx, o_ax);
        set_opp(o_ax, o_bx);
        // Edge y-b (facing a in tl) and edge a-y (facing b in tl) become one edge.
        const uint32_t o_yb = opp_[cl], o_ay = opp_[prv(cl)];
        set_opp(o_yb, o_ay);
        set_opp(o_ay, o_yb);
        for (uint32_t i = 1; i + 1 < k; ++i) set_t(cc[i], b);
        for (uint32_t t : {c0 / 3, cl / 3}) {
            for (uint32_t j = 0; j < 3; ++j) {
                set_t(3 * t + j, kInvalid);
                set_opp(3 * t + j, kInvalid);
            }
        }
        free_[0] = c0 / 3;
        free_[1] = cl / 3;
        add_tc(b, static_cast<int>(k) - 4);
        add_tc(x, -1);
        add_tc(y, -1);
        add_tc(a, -static_cast<int>(k));
        set_vc(b, cc[1]);
        set_vc(x, nxt(cc[1]));
        set_vc(y, prv(cc[k - 2]));
        set_vc(a, kInvalid);
        b_out = b;
        return true;
    }

    // Splits interior vertex c's fan in two (journaled), giving the triangles of one half to vertex a
    // (which has none): c's ring w_s .. w_e goes to a, and triangles (a, w_e, c), (a, c, w_s) fill the
    // two free slots. The halves are as even as the valence allows; among the rotations, the one whose
    // two ring ends gain least energy, then the best smallest angle. a and c go a share of the way
    // towards their half's ring and onto the input; the positions with the best smallest angle of the
    // new fans win. Returns false (nothing changed) if no position keeps every triangle facing the
    // fan's way.
    bool split(uint32_t c, uint32_t a) {
        std::vector<uint32_t>& cc = spl_cc_;
        ring_corners(c, cc);
        const uint32_t k = static_cast<uint32_t>(cc.size());
        if (k < 4) return false;
        std::vector<uint32_t>& w = spl_w_;
        w.resize(k);
        V3 fan;
        for (uint32_t i = 0; i < k; ++i) {
            w[i] = m_.triangles[nxt(cc[i])];
            fan = fan + tri_cross(cc[i] / 3);
        }
        fan = unit(fan);
        double min_old = 1.0;
        for (uint32_t i = 0; i < k; ++i) min_old = std::min(min_old, dot(unit(tri_cross(cc[i] / 3)), fan));
        if (min_old < opt_.min_split_flatness) return false;
        const double thr = std::max(0.1, std::min(cos_change_, min_old));
        const V3 pc = pos(c);
        struct Choice {
            uint32_t s, j;
            V3 pa, pc;
            double sine;
            int delta;
        };
        Choice best{kInvalid, 0, {}, {}, -1.0, 1 << 30};
        for (uint32_t j : {k / 2, (k + 1) / 2}) {
            for (uint32_t s = 0; s < k; ++s) {
                const uint32_t e = (s + j) % k;
                const int delta = energy(w[s], tc_[w[s]] + 1) - energy(w[s], tc_[w[s]]) +
                                  energy(w[e], tc_[w[e]] + 1) - energy(w[e], tc_[w[e]]);
                if (delta > best.delta) continue;
                // Means of the two halves' rings (ends shared).
                V3 ma, mc;
                for (uint32_t i = 0; i <= j; ++i) ma = ma + pos(w[(s + i) % k]);
                for (uint32_t i = j; i <= k; ++i) mc = mc + pos(w[(s + i) % k]);
                ma = (1.0 / (j + 1)) * ma;
                mc = (1.0 / (k - j + 1)) * mc;
                for (double f : {0.5, 0.3}) {
                    V3 qa = pc + f * (ma - pc), qc = pc + f * (mc - pc);
                    if (!project(qa, fan, 0.5 * norm(qa - qc)) || !project(qc, fan, 0.5 * norm(qa - qc))) continue;
                    double sine = 1.0;
                    bool ok = true;
                    auto check = [&](V3 p0, V3 p1, V3 p2) {
                        const V3 n = cross(p1 - p0, p2 - p0);
                        if (norm(n) == 0 || dot(unit(n), fan) < thr) ok = false;
                        sine = std::min(sine, min_angle_sine(p0, p1, p2));
                    };
                    for (uint32_t i = 0; i < j && ok; ++i) check(qa, pos(w[(s + i) % k]), pos(w[(s + i + 1) % k]));
                    for (uint32_t i = j; i < k && ok; ++i) check(qc, pos(w[(s + i) % k]), pos(w[(s + i + 1) % k]));
                    if (ok) check(qa, pos(w[e]), qc);
                    if (ok) check(qa, qc, pos(w[s]));
                    if (!ok) continue;
                    if (delta < best.delta || (delta == best.delta && sine > best.sine)) best = {s, j, qa, qc, sine, delta};
                }
            }
        }
        if (best.s == kInvalid) return false;
        const uint32_t s = best.s, j = best.j, e = (s + j) % k;
        const uint32_t f1 = free_[0], f2 = free_[1];
        const uint32_t t1 = 3 * f1, t2 = 3 * f2;
        // T1 = (a, w_e, c), T2 = (a, c, w_s).
        set_t(t1, a);
        set_t(t1 + 1, w[e]);
        set_t(t1 + 2, c);
        set_t(t2, a);
        set_t(t2 + 1, c);
        set_t(t2 + 2, w[s]);
        const uint32_t ce = cc[e], ce1 = cc[(e + k - 1) % k], cs = cc[s], cs1 = cc[(s + k - 1) % k];
        set_opp(t1, prv(ce));
        set_opp(prv(ce), t1);
        set_opp(t1 + 2, nxt(ce1));
        set_opp(nxt(ce1), t1 + 2);
        set_opp(t1 + 1, t2 + 2);
        set_opp(t2 + 2, t1 + 1);
        set_opp(t2, nxt(cs1));
        set_opp(nxt(cs1), t2);
        set_opp(t2 + 1, prv(cs));
        set_opp(prv(cs), t2 + 1);
        for (uint32_t i = 0; i < j; ++i) set_t(cc[(s + i) % k], a);
        add_tc(a, static_cast<int>(j) + 2);
        add_tc(c, 2 - static_cast<int>(j));
        add_tc(w[s], 1);
        add_tc(w[e], 1);
        set_vc(a, t1);
        set_vc(c, t1 + 2);
        set_pos(a, best.pa);
        set_pos(c, best.pc);
        return true;
    }

    // One relocation of a to c's fan: 1 done, 0 refused (undone; a may still go elsewhere), -1 a
    // cannot be collapsed at all.
    int try_relocate(uint32_t a, uint32_t c) {
        journal_.clear();
        uint32_t b = kInvalid;
        if (!collapse(a, b)) return -1;
        if (tc_[c] < 4 || !split(c, a)) {
            undo();
            split_failed_[c] = epoch_;
            return 0;
        }
        // The exact change of the valence energy, from the first journal entry of each vertex's count.
        int delta = 0;
        touched_.clear();
        for (const Entry& en : journal_) {
            if (en.kind != kTc) continue;
            if (std::find(touched_.begin(), touched_.end(), en.index) != touched_.end()) continue;
            touched_.push_back(en.index);
            delta += energy(en.index, tc_[en.index]) - energy(en.index, en.old);
        }
        if (delta >= 0) {
            undo();
            return 0;
        }
        // Neighbourhoods touched are off limits for the rest of the round; moved vertices' crease
        // tests are redone when asked.
        for (const Entry& en : journal_) {
            if (en.kind != kT) continue;
            const uint32_t t = en.index / 3;
            for (uint32_t i = 0; i < 3; ++i) {
                const uint32_t v = m_.triangles[3 * t + i];
                if (v == kInvalid) continue;
                in_use_[v] = epoch_;
                held_cache_[v] = 0;  // its ring changed: the crease test is redone when asked
            }
        }
        in_use_[a] = in_use_[b] = in_use_[c] = epoch_;
        last_ = {a, b, c};
        journal_.clear();
        return 1;
    }

    Mesh& m_;
    const ClosestPointIndex* index_;
    RelocateOptions opt_;
    double cos_feature_ = 0.5, crease_lambda_ = 0.125, cos_change_ = 0.7;
    std::vector<uint32_t> opp_, vc_, tc_;
    std::vector<uint8_t> boundary_, held_cache_;
    std::vector<uint32_t> in_use_;
    std::vector<uint32_t> split_failed_;
    uint32_t epoch_ = 0;
    uint32_t free_[2] = {kInvalid, kInvalid};
    uint32_t only_b_ = kInvalid;
    std::vector<V3> tn_;     // run_creases(): unit triangle normals of the round's scan (zero: unreliable)
    bool tn_valid_ = false;  // crease_sides() reads tn_ (during the scan only)  // collapse(): the one
                             // neighbour allowed (kInvalid: any)
    std::vector<Entry> journal_;
    Relocation last_{kInvalid, kInvalid, kInvalid};
    GapScratch gap_;
    std::vector<uint32_t> ring_cc_, col_cc_, col_w_, spl_cc_, spl_w_, scratch_cc_, scratch_tris_, touched_;

public:
    void prepare_epochs() { split_failed_.assign(m_.num_vertices(), 0); }
};

bool same_topology(const Topology& a, const Topology& b) {
    return a.vertices == b.vertices && a.triangles == b.triangles && a.edges == b.edges &&
           a.components == b.components && a.boundary_loops == b.boundary_loops &&
           a.boundary_edges == b.boundary_edges && a.euler == b.euler && a.genus == b.genus &&
           b.manifold && b.oriented && b.nonmanifold_edges == 0 && b.nonmanifold_vertices == 0 &&
           b.degenerate_triangles == 0 && b.duplicate_triangles == 0 && b.unreferenced_vertices == 0;
}

// One run of relocations (creases: run_creases(), else run()) on a mesh whose topology is `before`.
// The promise is checked, not assumed: the same counts, manifold, oriented, no duplicate; else the
// mesh, the log and the count are rolled back.
RelocateStats run_checked(Mesh& coarse, const Topology& before, const ClosestPointIndex* input_index,
                          const RelocateOptions& opt, std::vector<Relocation>* log, bool creases) {
    RelocateStats st;
    Relocator r(coarse, input_index, opt);
    if (!r.init(before)) return st;
    r.prepare_epochs();
    const Mesh backup = coarse;
    const size_t log_size = log ? log->size() : 0;
    st = creases ? r.run_creases(log) : r.run(log);
    if (st.relocations == 0) return st;
    if (!same_topology(before, check_topology(coarse))) {
        coarse = backup;
        if (log) log->resize(log_size);
        st.rolled_back = true;
        st.relocations = 0;
    }
    return st;
}

}  // namespace

RelocateStats relocate_vertices(Mesh& coarse, const ClosestPointIndex* input_index, const RelocateOptions& opt,
                                std::vector<Relocation>* log) {
    RelocateStats st;
    {
        // Most meshes have no candidate at all once cleaned up (the shared cases at 30 degrees): a
        // pass over the triangles says so before the topology check and the corner table are paid.
        const uint32_t nv = static_cast<uint32_t>(coarse.num_vertices());
        std::vector<uint32_t> count(nv, 0);
        for (uint32_t v : coarse.triangles)
            if (v < nv) ++count[v];
        const double sb = opt.target_angle_deg > 0 ? std::sin(opt.target_angle_deg * kPi / 180.0) : 2.0;
        bool any = false;
        for (size_t t = 0; t < coarse.num_triangles() && !any; ++t) {
            const uint32_t* T = &coarse.triangles[3 * t];
            if (T[0] >= nv || T[1] >= nv || T[2] >= nv) return st;  // left to check_topology's callers
            bool low = false;
            for (int k = 0; k < 3; ++k) low |= static_cast<int>(count[T[k]]) <= opt.max_remove_valence;
            if (!low) continue;
            auto p = [&](uint32_t v) {
                const float* q = &coarse.positions[3ull * v];
                return V3{q[0], q[1], q[2]};
            };
            any = min_angle_sine(p(T[0]), p(T[1]), p(T[2])) < sb;
        }
        if (!any) return st;
    }
    return run_checked(coarse, check_topology(coarse), input_index, opt, log, false);
}

namespace {

// relocate_crease_vertices() given the topology of `coarse` (check_topology(): 43M instructions at
// the Dragon's 20 000 vertices, asked once for all of relocate_creases_and_clean()'s attempts).
RelocateStats relocate_creases(Mesh& coarse, const Topology& before, const ClosestPointIndex* input_index,
                               const RelocateOptions& opt, std::vector<Relocation>* log) {
    return run_checked(coarse, before, input_index, opt, log, true);
}

// run_creases()'s candidates counted before the corner table and the topology check are paid: a
// vertex whose fan two coarse crease edges v-w1, v-w2 cross (as in crease_sides()) with a side of two
// triangles, (v, w1, u) and (v, u, w2) for some u, and (with an input index) on a sharp edge of the
// input as on_input_crease() tests it. Boundary vertices are left out.
uint32_t count_two_sided_crease_fans(const Mesh& m, double cos_feature, const ClosestPointIndex* index,
                                     double feature_deg) {
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(m.num_triangles());
    std::vector<uint32_t> off, vt;
    build_vertex_triangles(m, off, vt);
    auto p = [&](uint32_t v) {
        const float* q = &m.positions[3ull * v];
        return V3{q[0], q[1], q[2]};
    };
    std::vector<V3> tn(nf);
    for (uint32_t t = 0; t < nf; ++t) {
        const uint32_t* T = &m.triangles[3ull * t];
        const V3 a = p(T[0]), b = p(T[1]), c = p(T[2]);
        tn[t] = min_angle_sine(a, b, c) < kReliableSine ? V3{} : unit(cross(b - a, c - a));
    }
    auto has = [&](uint32_t t, uint32_t w) {
        const uint32_t* T = &m.triangles[3ull * t];
        return T[0] == w || T[1] == w || T[2] == w;
    };
    uint32_t count = 0;
    GapScratch gap;
    for (uint32_t v = 0; v < nv; ++v) {
        uint32_t bend[2], nb = 0;
        bool open = false;
        for (uint32_t i = off[v]; i < off[v + 1] && !open && nb <= 2; ++i) {
            const uint32_t t = vt[i];
            for (int k = 0; k < 3; ++k) {
                const uint32_t w = m.triangles[3ull * t + k];
                if (w == v) continue;
                uint32_t other = kInvalid, n = 0;
                for (uint32_t j = off[v]; j < off[v + 1]; ++j)
                    if (vt[j] != t && has(vt[j], w)) other = vt[j], ++n;
                if (n != 1) {
                    open = true;
                    break;
                }
                if (other < t) continue;  // each edge once
                const V3 n0 = tn[t], n1 = tn[other];
                if (dot(n0, n0) > 0 && dot(n1, n1) > 0 && dot(n0, n1) < cos_feature) {
                    if (nb < 2) bend[nb] = w;
                    ++nb;
                }
            }
        }
        if (open || nb != 2) continue;
        // u: the third vertex of a triangle (v, w1, u) that also sits in a triangle with w2.
        bool two = false;
        for (uint32_t i = off[v]; i < off[v + 1] && !two; ++i) {
            const uint32_t t = vt[i];
            if (!has(t, bend[0]) || has(t, bend[1])) continue;
            const uint32_t* T = &m.triangles[3ull * t];
            const uint32_t u = T[0] != v && T[0] != bend[0]   ? T[0]
                               : T[1] != v && T[1] != bend[0] ? T[1]
                                                              : T[2];
            for (uint32_t j = off[v]; j < off[v + 1] && !two; ++j)
                two = vt[j] != t && has(vt[j], u) && has(vt[j], bend[1]);
        }
        if (two && index != nullptr) {
            // on_input_crease()'s radius: a third of the mean edge at v (each ring edge is in two
            // of v's triangles).
            double edge_sum = 0;
            for (uint32_t i = off[v]; i < off[v + 1]; ++i)
                for (int k = 0; k < 3; ++k) {
                    const uint32_t w = m.triangles[3ull * vt[i] + k];
                    if (w != v) edge_sum += norm(p(w) - p(v));
                }
            const double r = edge_sum / (2.0 * (off[v + 1] - off[v])) / 3.0;
            two = on_sharp_input_edge(*index, p(v), p(bend[0]), p(bend[1]), r, feature_deg, gap);
        }
        count += two ? 1 : 0;
    }
    return count;
}

}  // namespace

RelocateStats relocate_crease_vertices(Mesh& coarse, const ClosestPointIndex* input_index,
                                       const RelocateOptions& opt, std::vector<Relocation>* log) {
    return relocate_creases(coarse, check_topology(coarse), input_index, opt, log);
}

RelocateStats relocate_creases_and_clean(Mesh& coarse, const ClosestPointIndex& input_index,
                                         const ImproveOptions& clean, int threads,
                                         std::vector<Relocation>* log) {
    const uint32_t nv = static_cast<uint32_t>(coarse.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(coarse.num_triangles());
    auto smallest = [&](const Mesh& m) {
        double s = 2.0;
        for (uint32_t t = 0; t < nf; ++t) s = std::min(s, tri_min_sine(m, t));
        return s;
    };
    RelocateOptions ropt;
    {
        const uint32_t n =
            count_two_sided_crease_fans(coarse, std::cos(ropt.feature_angle_deg * kPi / 180.0),
                                        ropt.input_creases ? &input_index : nullptr, ropt.feature_angle_deg);
        if (n == 0 || n < ropt.min_crease_share * nv) return RelocateStats();
    }
    const Mesh before = coarse;
    const double floor = smallest(before);
    const Topology topology = check_topology(coarse);
    double mean_edge = 0;
    for (uint32_t t = 0; t < nf; ++t)
        for (int k = 0; k < 3; ++k) {
            const float* p = &coarse.positions[3 * std::size_t(coarse.triangles[3 * std::size_t(t) + k])];
            const float* q =
                &coarse.positions[3 * std::size_t(coarse.triangles[3 * std::size_t(t) + (k + 1) % 3])];
            mean_edge += std::sqrt(double(p[0] - q[0]) * (p[0] - q[0]) + double(p[1] - q[1]) * (p[1] - q[1]) +
                                   double(p[2] - q[2]) * (p[2] - q[2]));
        }
    mean_edge /= 3.0 * std::max(nf, 1u);
    std::vector<uint32_t> soff, svt;  // the sub-mesh's vertex -> triangle lists
    const double opt_cover = ropt.max_removed_distance_crease;
    std::vector<uint8_t> keep(nv, 0), held;
    std::vector<uint32_t> owner(nv), local(nv), sub_v, sub_t;
    ropt.keep = &keep;
    std::vector<Relocation> done;
    for (int attempt = 0; attempt < 3; ++attempt) {
        if (attempt > 0) coarse = before;
        done.clear();
        RelocateStats st = relocate_creases(coarse, topology, &input_index, ropt, &done);
        if (st.relocations == 0) break;
        // The neighbourhoods: each relocation's vertices, then two rings, each vertex owned by the
        // first relocation that reaches it (sweeps over the triangles: deterministic).
        std::fill(owner.begin(), owner.end(), kInvalid);
        for (uint32_t i = 0; i < done.size(); ++i)
            for (uint32_t v : {done[i].vertex, done[i].collapsed_into, done[i].split_from})
                owner[v] = std::min(owner[v], i);
        for (int ring = 0; ring < 2; ++ring) {
            std::vector<uint32_t> next = owner;
            for (uint32_t t = 0; t < nf; ++t) {
                const uint32_t* tv = &coarse.triangles[3 * std::size_t(t)];
                const uint32_t o = std::min(owner[tv[0]], std::min(owner[tv[1]], owner[tv[2]]));
                if (o == kInvalid) continue;
                for (int k = 0; k < 3; ++k)
                    if (owner[tv[k]] == kInvalid) next[tv[k]] = std::min(next[tv[k]], o);
            }
            owner.swap(next);
        }
        // The clean-up runs on the sub-mesh of the triangles at a freed vertex (their other vertices
        // held), so it costs what the neighbourhoods hold, not the whole mesh (on the whole Dragon ->
        // 20000 it cost 0.25 s, improve's set-up over all vertices, for 32 relocations). The same
        // moves and flips: a freed vertex's fan is all in it, and a flip needs four free vertices
        // (whose edges are all in it too).
        std::fill(local.begin(), local.end(), kInvalid);
        sub_v.clear(), sub_t.clear();
        for (uint32_t t = 0; t < nf; ++t) {
            const uint32_t* tv = &coarse.triangles[3 * std::size_t(t)];
            if (owner[tv[0]] == kInvalid && owner[tv[1]] == kInvalid && owner[tv[2]] == kInvalid) continue;
            sub_t.push_back(t);
            for (int k = 0; k < 3; ++k)
                if (local[tv[k]] == kInvalid)
                    local[tv[k]] = static_cast<uint32_t>(sub_v.size()), sub_v.push_back(tv[k]);
        }
        Mesh sub;
        sub.positions.resize(3 * sub_v.size());
        held.assign(sub_v.size(), 0);
        for (std::size_t i = 0; i < sub_v.size(); ++i) {
            for (int k = 0; k < 3; ++k)
                sub.positions[3 * i + k] = coarse.positions[3 * std::size_t(sub_v[i]) + k];
            held[i] = owner[sub_v[i]] == kInvalid ? 1 : 0;
        }
        sub.triangles.resize(3 * sub_t.size());
        for (std::size_t i = 0; i < sub_t.size(); ++i)
            for (int k = 0; k < 3; ++k)
                sub.triangles[3 * i + k] = local[coarse.triangles[3 * std::size_t(sub_t[i]) + k]];
        ImproveOptions io = clean;
        io.held = &held;
        improve_mesh(sub, input_index, io, threads);
        for (std::size_t i = 0; i < sub_v.size(); ++i)
            for (int k = 0; k < 3; ++k)
                coarse.positions[3 * std::size_t(sub_v[i]) + k] = sub.positions[3 * i + k];
        for (std::size_t i = 0; i < sub_t.size(); ++i)
            for (int k = 0; k < 3; ++k)
                coarse.triangles[3 * std::size_t(sub_t[i]) + k] = sub_v[sub.triangles[3 * i + k]];
        // Triangles now under the smallest angle of before: their relocations are left out.
        bool worse = false, excluded = false;
        for (uint32_t t = 0; t < nf; ++t) {
            if (!(tri_min_sine(coarse, t) < floor)) continue;
            worse = true;
            for (int k = 0; k < 3; ++k) {
                const uint32_t o = owner[coarse.triangles[3 * std::size_t(t) + k]];
                if (o != kInvalid && !keep[done[o].vertex]) keep[done[o].vertex] = 1, excluded = true;
            }
        }
        // The input where a removed vertex was stays covered: within max_removed_distance_crease
        // mean edges of the triangles at its collapse target or that target's ring, after the
        // clean-up (the collapse's own test sees the mesh before the clean-up slides the crease
        // along). Measured: fandisk -> 2000 min angle 33.84 -> 35.30 (mean min 52.23 -> 52.22, one
        // relocation left out), seeds 1 and 2 and elephant unchanged. Not what raised the Hausdorff
        // distance of bunny_pmp_closed -> 2000 (0.757% -> 0.997%) or horse -> 2000 (1.304% -> 1.486%):
        // the same with this test, and testing every freed vertex's old place too left fandisk's
        // relocations all out (on_sharp_input_edge() keeps them off those organic bends).
        const double cover = opt_cover * mean_edge;
        build_vertex_triangles(sub, soff, svt);
        // Whether the input point nearest to where v was (the first clean-up's untangle can leave a
        // vertex a quarter of an edge off the input) is within `cover` of the triangles at local
        // vertex `at` or at its ring.
        auto covered = [&](uint32_t v, uint32_t at) {
            const double p[3] = {before.positions[3 * std::size_t(v)],
                                 before.positions[3 * std::size_t(v) + 1],
                                 before.positions[3 * std::size_t(v) + 2]};
            const ClosestPointIndex::HitD h = input_index.closest_within(p, mean_edge);
            if (h.triangle == kInvalid) return true;  // not on or near the input: nothing to cover
            auto near_fan = [&](uint32_t u) {
                for (uint32_t j = soff[u]; j < soff[u + 1]; ++j) {
                    const uint32_t* tv = &sub.triangles[3 * std::size_t(svt[j])];
                    double c[3][3], out[3];
                    for (int k = 0; k < 3; ++k)
                        for (int d = 0; d < 3; ++d) c[k][d] = sub.positions[3 * std::size_t(tv[k]) + d];
                    if (closest_point_on_triangle(h.point, c[0], c[1], c[2], out) <= cover * cover)
                        return true;
                }
                return false;
            };
            if (near_fan(at)) return true;
            for (uint32_t j = soff[at]; j < soff[at + 1]; ++j)
                for (int k = 0; k < 3; ++k)
                    if (near_fan(sub.triangles[3 * std::size_t(svt[j]) + k])) return true;
            return false;
        };
        auto exclude = [&](uint32_t o) {
            worse = true;
            if (!keep[done[o].vertex]) keep[done[o].vertex] = 1, excluded = true;
        };
        for (uint32_t o = 0; o < done.size(); ++o)
            if (!covered(done[o].vertex, local[done[o].collapsed_into])) exclude(o);
        if (!worse) {
            if (log) log->insert(log->end(), done.begin(), done.end());
            return st;
        }
        if (!excluded) break;
    }
    coarse = before;
    return RelocateStats();
}

void reassign_relocated_items(const Mesh& items_mesh, ItemKind items, const Mesh& coarse,
                              const std::vector<Relocation>& log, std::vector<uint32_t>& cluster_of_item) {
    if (log.empty()) return;
    const uint32_t nv = static_cast<uint32_t>(coarse.num_vertices());
    std::vector<uint8_t> involved(nv, 0);
    for (const Relocation& r : log) involved[r.vertex] = involved[r.collapsed_into] = involved[r.split_from] = 1;
    // The items of the clusters involved, gathered once (one pass over all items).
    std::vector<uint32_t> list;
    for (size_t i = 0; i < cluster_of_item.size(); ++i) {
        const uint32_t c = cluster_of_item[i];
        if (c != kInvalid && c < nv && involved[c]) list.push_back(static_cast<uint32_t>(i));
    }
    auto item_pos = [&](uint32_t i) {
        V3 p;
        if (items == ItemKind::triangles) {
            for (int k = 0; k < 3; ++k) {
                const float* q = &items_mesh.positions[3ull * items_mesh.triangles[3ull * i + k]];
                p = p + (1.0 / 3.0) * V3{q[0], q[1], q[2]};
            }
        } else {
            const float* q = &items_mesh.positions[3ull * i];
            p = {q[0], q[1], q[2]};
        }
        return p;
    };
    auto vpos = [&](uint32_t v) {
        const float* q = &coarse.positions[3ull * v];
        return V3{q[0], q[1], q[2]};
    };
    for (const Relocation& r : log) {
        const V3 pa = vpos(r.vertex), pc = vpos(r.split_from);
        for (uint32_t i : list) {
            uint32_t& c = cluster_of_item[i];
            if (c == r.vertex) c = r.collapsed_into;
        }
        for (uint32_t i : list) {
            uint32_t& c = cluster_of_item[i];
            if (c != r.split_from) continue;
            const V3 p = item_pos(i);
            if (dot(p - pa, p - pa) < dot(p - pc, p - pc)) c = r.vertex;
        }
    }
}

}  // namespace meshcvd
