#include "manifold_repair.hpp"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <numeric>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "cluster_memory.hpp"

namespace meshcvd {

bool ordered_fan(const Mesh& mesh, const Adjacency& adj, uint32_t v, std::vector<uint32_t>& fan) {
    fan.clear();
    const uint32_t b = adj.vt_offsets[v], e = adj.vt_offsets[v + 1];
    if (b == e) return false;
    const auto& T = mesh.triangles;
    auto corner_of = [&](uint32_t t) { return T[3 * t] == v ? 0u : (T[3 * t + 1] == v ? 1u : 2u); };
    // Counter-clockwise neighbour: across the edge from the previous corner to v; clockwise: across the
    // edge from v to the next corner. One walk counter-clockwise from the first triangle: back at it, the
    // fan is closed (the common case, one walk); at the boundary, the rest is walked clockwise and put in
    // front, so an open fan starts at the boundary.
    const uint32_t deg = e - b, start = adj.vt_tris[b];
    uint32_t t = start;
    for (uint32_t i = 0; i < deg; ++i) {
        fan.push_back(t);
        const uint32_t ccw = adj.tri_neighbors[3 * t + (corner_of(t) + 2) % 3];
        if (ccw == start) return true;
        if (ccw == kInvalid) break;
        t = ccw;
    }
    if (fan.size() == deg && adj.tri_neighbors[3 * t + (corner_of(t) + 2) % 3] != kInvalid) {
        // Not back at the start after deg steps (a fan that is not one cycle): as before, not closed.
        return false;
    }
    const std::size_t forward = fan.size();
    t = start;
    for (uint32_t i = forward; i < deg; ++i) {
        const uint32_t cw = adj.tri_neighbors[3 * t + corner_of(t)];
        if (cw == kInvalid) break;
        t = cw;
        fan.push_back(t);
    }
    std::reverse(fan.begin() + forward, fan.end());
    std::rotate(fan.begin(), fan.begin() + forward, fan.end());
    return false;
}

namespace {

bool on_input_boundary(const Mesh& mesh, const Adjacency& adj, uint32_t x) {
    const auto& T = mesh.triangles;
    for (uint32_t i = adj.vt_offsets[x]; i < adj.vt_offsets[x + 1]; ++i) {
        const uint32_t t = adj.vt_tris[i];
        const uint32_t k = T[3 * t] == x ? 0u : (T[3 * t + 1] == x ? 1u : 2u);
        if (adj.tri_neighbors[3 * t + k] == kInvalid || adj.tri_neighbors[3 * t + (k + 2) % 3] == kInvalid)
            return true;
    }
    return false;
}

}  // namespace

bool paper_rule_at_boundary(const Mesh& mesh, const Adjacency& adj, uint32_t v, const std::vector<uint32_t>& fan) {
    const auto& T = mesh.triangles;
    for (std::size_t i = 1; i + 1 < fan.size(); ++i)
        for (uint32_t k = 0; k < 3; ++k) {
            const uint32_t x = T[3 * fan[i] + k];
            if (x != v && on_input_boundary(mesh, adj, x)) return true;
        }
    return false;
}

namespace {

/// Cluster sequence around v with consecutive repeats removed (cyclically for a closed fan); `runs`
/// receives, for each entry, the index in `fan` where its run starts.
void cluster_sequence(const std::vector<uint32_t>& fan, bool closed, const std::vector<uint32_t>& label,
                      std::vector<uint32_t>& seq, std::vector<uint32_t>& runs) {
    seq.clear();
    runs.clear();
    const std::size_t n = fan.size();
    std::size_t first = 0;
    if (closed) {
        // Start at a change so no run wraps around.
        while (first < n && label[fan[first]] == label[fan[(first + n - 1) % n]]) ++first;
        if (first == n) first = 0;
    }
    for (std::size_t i = 0; i < n; ++i) {
        std::size_t j = (first + i) % n;
        uint32_t c = label[fan[j]];
        if (seq.empty() || seq.back() != c) {
            seq.push_back(c);
            runs.push_back(static_cast<uint32_t>(j));
        }
    }
}

}  // namespace

ViolationCounts find_violations(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& label,
                                uint32_t num_clusters, bool allow_handles, std::vector<uint8_t>* bad_cluster,
                                std::vector<uint32_t>* bad_vertices, std::vector<uint32_t>* dual_triangles,
                                std::vector<uint32_t>* unite, std::vector<uint32_t>* dual_vertex) {
    ViolationCounts vc;
    const uint32_t nv = adj.num_vertices, nt = adj.num_triangles, omega = num_clusters;
    const auto& T = mesh.triangles;
    std::vector<uint8_t> local_bad;
    std::vector<uint8_t>& bad = bad_cluster ? *bad_cluster : local_bad;
    bad.assign(num_clusters, 0);
    auto flag = [&](uint32_t c, uint8_t bits = 1) {
        if (c < num_clusters) bad[c] |= bits;
    };
    if (dual_triangles) dual_triangles->clear();
    if (dual_vertex) dual_vertex->clear();
    if (unite) unite->clear();
    auto join = [&](uint32_t a, uint32_t b) {
        if (unite && a < num_clusters && b < num_clusters) unite->insert(unite->end(), {a, b});
    };
    // One sequential pass over the triangles: F and E of every closed cluster (an edge inside a cluster
    // once, an edge between two clusters once for each), the vertices on a cluster boundary, and the
    // cluster of every vertex's first triangle.
    std::vector<int64_t> chi(num_clusters, 0);
    std::vector<uint32_t> tri_count(num_clusters, 0);
    auto chi_area_rank = [&](uint32_t c) {
        return c < num_clusters ? uint64_t(tri_count[c]) << 32 | c : ~uint64_t(0);
    };
    std::vector<uint32_t> first_label(nv, kInvalid);
    std::vector<uint8_t> on_cut(nv, 0);
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t c = label[t];
        if (c >= num_clusters) continue;
        ++chi[c];
        ++tri_count[c];
        for (uint32_t i = 0; i < 3; ++i) {
            const uint32_t u = adj.tri_neighbors[3 * t + i];
            if (u == kInvalid) {
                --chi[c];  // boundary edge
            } else if (label[u] != c) {
                --chi[c];  // cut edge: met once from each side, counted once for each cluster
                on_cut[T[3 * t + i]] = on_cut[T[3 * t + (i + 1) % 3]] = 1;
            } else if (t < u) {
                --chi[c];  // inner edge, once
            }
            uint32_t& f = first_label[T[3 * t + i]];
            if (f == kInvalid) f = c;
        }
    }
    std::vector<uint32_t> fan, seq, runs, sorted;
    std::vector<std::pair<uint64_t, uint32_t>> pair_ends;  // (pair, vertex where an arc of it ends)
    std::vector<std::pair<std::array<uint32_t, 3>, uint32_t>> triples;
    std::vector<uint32_t> where;
    auto mark_vertex = [&](uint32_t v) {
        if (bad_vertices) where.push_back(v);
    };
    for (uint32_t v = 0; v < nv; ++v) {
        if (!on_cut[v]) {
            if (first_label[v] < num_clusters) ++chi[first_label[v]];
            continue;
        }
        const bool closed = ordered_fan(mesh, adj, v, fan);
        // At a boundary vertex (paper_rule_at_boundary()): with the cap as the apex of its fan, the sequence
        // starts with the cap of the loop (omega, one more cluster) and the vertex gives no triangle; with
        // the paper's rule, the open fan is read cyclically and the cap meets only the clusters of the two
        // boundary edges at v: it sits between the fan's last and first cluster (the ear omega, last,
        // first of the capped vertex's polygon), unless they are one cluster (v is then inside that
        // cluster's arc along the loop, and the cap is not at v).
        const bool paper = !closed && paper_rule_at_boundary(mesh, adj, v, fan);
        bool capped = false;
        if (closed || paper) {
            cluster_sequence(fan, true, label, seq, runs);
            capped = paper && label[fan.front()] != label[fan.back()];
            if (capped) {
                // Rotate so the sequence starts at the fan's first cluster and ends at its last.
                const auto at = std::find(seq.begin(), seq.end(), label[fan.front()]);
                std::rotate(seq.begin(), at, seq.end());
            }
        } else {
            cluster_sequence(fan, false, label, seq, runs);
            seq.insert(seq.begin(), omega);
        }
        sorted = seq;
        if (capped) sorted.push_back(omega);
        std::sort(sorted.begin(), sorted.end());
        for (std::size_t i = 0; i < sorted.size(); ++i) {
            if (i > 0 && sorted[i] == sorted[i - 1]) {
                ++vc.pinched_vertices;
                flag(sorted[i], 3);
                mark_vertex(v);
                continue;
            }
            if (sorted[i] < num_clusters) ++chi[sorted[i]];
        }
        const std::size_t n = seq.size();
        for (uint32_t c : seq) {
            // A triangle left without a cluster: not a clustering this stage can dualize as it is.
            if (c > num_clusters) ++vc.unlabelled;
        }
        if (capped) {
            // The ear omega, last, first: its two sides on the cap end an arc of the cap with each here,
            // and its third side is the diagonal last - first (one more end; the polygon below gives the
            // other, or with two clusters it is their own arc's end).
            const uint32_t first = seq.front(), last = seq.back();
            pair_ends.push_back({(uint64_t(std::min(first, omega)) << 32) | std::max(first, omega), v});
            pair_ends.push_back({(uint64_t(std::min(last, omega)) << 32) | std::max(last, omega), v});
            pair_ends.push_back({(uint64_t(std::min(first, last)) << 32) | std::max(first, last), v});
            std::array<uint32_t, 3> k{first, last, omega};
            std::sort(k.begin(), k.end());
            triples.push_back({k, v});
        }
        if (n < 3) continue;
        if (n + (capped ? 1 : 0) >= 4) ++vc.wide_corners;
        for (std::size_t i = 0; i < n; ++i) {
            uint32_t a = seq[i], b = seq[(i + 1) % n];
            pair_ends.push_back({(uint64_t(std::min(a, b)) << 32) | std::max(a, b), v});
        }
        // The paper's fan (from the smallest cluster): its diagonals are edges of the dual too, counted as
        // an arc with both ends here.
        std::size_t r = std::min_element(seq.begin(), seq.end()) - seq.begin();
        for (std::size_t i = 1; i + 1 < n; ++i) {
            std::array<uint32_t, 3> k{seq[r], seq[(r + i) % n], seq[(r + i + 1) % n]};
            const bool labelled = k[0] < num_clusters && k[1] < num_clusters && k[2] < num_clusters;
            if (dual_triangles && (closed || paper) && labelled) {
                dual_triangles->insert(dual_triangles->end(), k.begin(), k.end());
                if (dual_vertex) dual_vertex->push_back(v);
            }
            std::sort(k.begin(), k.end());
            triples.push_back({k, v});
            if (i + 2 < n) {
                uint32_t a = seq[r], b = seq[(r + i + 1) % n];
                uint64_t key = (uint64_t(std::min(a, b)) << 32) | std::max(a, b);
                pair_ends.push_back({key, v});
                pair_ends.push_back({key, v});
            }
        }
    }
    for (uint32_t c = 0; c < num_clusters; ++c) {
        bool ok = allow_handles ? (chi[c] == 1 || chi[c] < 0) : chi[c] == 1;
        if (!ok) ++vc.non_disk_clusters;
        if (chi[c] != 1) flag(c, ok ? 2 : 7);
        if (!ok) join(c, c);
    }
    std::sort(pair_ends.begin(), pair_ends.end());
    std::vector<uint32_t> neighbours(num_clusters + 1, 0);
    for (std::size_t i = 0; i < pair_ends.size();) {
        std::size_t j = i;
        while (j < pair_ends.size() && pair_ends[j].first == pair_ends[i].first) ++j;
        uint32_t a = static_cast<uint32_t>(pair_ends[i].first >> 32);
        uint32_t b = static_cast<uint32_t>(pair_ends[i].first);
        if (b > num_clusters) {  // a triangle without a cluster (only between repair steps)
            i = j;
            continue;
        }
        ++neighbours[a];
        ++neighbours[b];
        if (j - i != 2) {
            ++vc.multi_arc_pairs;
            flag(a);
            flag(b);
            if (unite && a < num_clusters && b < num_clusters)
                unite->insert(unite->end(), {chi_area_rank(a) <= chi_area_rank(b) ? a : b, num_clusters});
            else if (unite)
                unite->insert(unite->end(), {std::min(a, b), num_clusters});
            for (std::size_t k = i; k < j; ++k) mark_vertex(pair_ends[k].second);
        }
        i = j;
    }
    for (uint32_t c = 0; c < num_clusters; ++c) {
        if (neighbours[c] < 3) {
            ++vc.few_neighbours;
            flag(c);
            if (unite) unite->insert(unite->end(), {c, num_clusters});
        }
    }
    std::sort(triples.begin(), triples.end());
    for (std::size_t i = 1; i < triples.size(); ++i) {
        if (triples[i].first != triples[i - 1].first) continue;
        ++vc.repeated_triples;
        for (uint32_t c : triples[i].first) flag(c);
        if (unite) {
            // The smallest of the three is dissolved: record it against the other two.
            const auto& k = triples[i].first;
            uint32_t small = k[0] < num_clusters ? k[0] : k[1];
            for (uint32_t c : k)
                if (c < num_clusters && chi_area_rank(c) < chi_area_rank(small)) small = c;
            unite->insert(unite->end(), {small, num_clusters});
        }
        mark_vertex(triples[i].second);
        mark_vertex(triples[i - 1].second);
    }
    if (bad_vertices) {
        std::sort(where.begin(), where.end());
        where.erase(std::unique(where.begin(), where.end()), where.end());
        *bad_vertices = std::move(where);
    }
    return vc;
}

DualScan scan_dual(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& label,
                   uint32_t num_clusters, bool with_euler) {
    DualScan res;
    const uint32_t nv = adj.num_vertices, nt = adj.num_triangles;
    const auto& T = mesh.triangles;
    // Euler characteristic of each closed cluster, F - E in a pass over the triangles (an inner edge
    // once, a cut or boundary edge once for its side), V in the pass over the vertices. Relaxed atomic
    // adds of integers: the sums do not depend on the order.
    std::vector<int64_t> chi;
    if (with_euler) {
        chi.assign(num_clusters, 0);
        tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nt, 1u << 14), [&](const tbb::blocked_range<uint32_t>& r) {
            for (uint32_t t = r.begin(); t != r.end(); ++t) {
                const uint32_t c = label[t];
                if (c >= num_clusters) continue;
                int64_t d = 1;
                for (uint32_t i = 0; i < 3; ++i) {
                    const uint32_t u = adj.tri_neighbors[3 * t + i];
                    if (u == kInvalid || label[u] != c || t < u) --d;
                }
                __atomic_fetch_add(&chi[c], d, __ATOMIC_RELAXED);
            }
        });
    }
    // The vertices in fixed chunks, each with its own output, joined in chunk order: the result is the
    // sequential one at any thread count.
    constexpr uint32_t kChunk = 1u << 13;
    const uint32_t chunks = (nv + kChunk - 1) / kChunk;
    struct Part {
        std::vector<uint32_t> tris, where, pinched;
        uint64_t wide = 0;
    };
    std::vector<Part> parts(chunks);
    tbb::parallel_for(uint32_t(0), chunks, [&](uint32_t ch) {
        Part& part = parts[ch];
        std::vector<uint32_t> fan, seq, runs, sorted;
        const uint32_t v0 = ch * kChunk, v1 = std::min(nv, v0 + kChunk);
        for (uint32_t v = v0; v < v1; ++v) {
            const uint32_t b = adj.vt_offsets[v], e = adj.vt_offsets[v + 1];
            if (b == e) continue;
            const uint32_t c0 = label[adj.vt_tris[b]];
            bool cut = false;
            for (uint32_t i = b + 1; i < e && !cut; ++i) cut = label[adj.vt_tris[i]] != c0;
            if (!cut) {
                if (with_euler && c0 < num_clusters) __atomic_fetch_add(&chi[c0], int64_t(1), __ATOMIC_RELAXED);
                continue;
            }
            // The cyclic cluster sequence, walked counter-clockwise straight from the triangles (as
            // ordered_fan and cluster_sequence, without the fan); at a boundary, the general path.
            bool closed = false;
            {
                seq.clear();
                const uint32_t deg = e - b, start = adj.vt_tris[b];
                uint32_t t = start;
                for (uint32_t i = 0; i < deg; ++i) {
                    const uint32_t c = label[t];
                    if (seq.empty() || seq.back() != c) seq.push_back(c);
                    const uint32_t* tv = &T[3 * t];
                    const uint32_t k = tv[0] == v ? 0u : (tv[1] == v ? 1u : 2u);
                    const uint32_t ccw = adj.tri_neighbors[3 * t + (k + 2) % 3];
                    if (ccw == start) {
                        closed = true;
                        break;
                    }
                    if (ccw == kInvalid) break;
                    t = ccw;
                }
                if (closed && seq.size() > 1 && seq.front() == seq.back()) seq.pop_back();
            }
            bool paper = false;
            if (!closed) {
                // A boundary vertex (paper_rule_at_boundary()): with the paper's rule its open fan's sequence
                // is read cyclically; else from the fan's first cluster to its last, and no triangle.
                closed = ordered_fan(mesh, adj, v, fan);
                paper = !closed && paper_rule_at_boundary(mesh, adj, v, fan);
                cluster_sequence(fan, closed || paper, label, seq, runs);
            }
            // Each cluster once more in the sequence is a pinch; each once, a vertex of its closed
            // cluster. A short sequence (3 or 4 clusters, nearly always) is compared pairwise: the copy
            // and sort it had were a fifth of the scan (the pinches are sorted at the end anyway).
            if (seq.size() <= 16) {
                for (std::size_t i = 0; i < seq.size(); ++i) {
                    bool again = false;
                    for (std::size_t j = 0; j < i && !again; ++j) again = seq[j] == seq[i];
                    if (again) {
                        part.pinched.push_back(seq[i]);
                    } else if (with_euler && seq[i] < num_clusters) {
                        __atomic_fetch_add(&chi[seq[i]], int64_t(1), __ATOMIC_RELAXED);
                    }
                }
            } else {
                sorted = seq;
                std::sort(sorted.begin(), sorted.end());
                for (std::size_t i = 0; i < sorted.size(); ++i) {
                    if (i > 0 && sorted[i] == sorted[i - 1]) {
                        part.pinched.push_back(sorted[i]);
                        continue;
                    }
                    if (with_euler && sorted[i] < num_clusters)
                        __atomic_fetch_add(&chi[sorted[i]], int64_t(1), __ATOMIC_RELAXED);
                }
            }
            const std::size_t n = seq.size();
            if (!(closed || paper) || n < 3) continue;
            if (n >= 4) ++part.wide;
            bool labelled = true;
            for (uint32_t c : seq) labelled &= c < num_clusters;
            if (!labelled) continue;
            const std::size_t r = std::min_element(seq.begin(), seq.end()) - seq.begin();
            for (std::size_t i = 1; i + 1 < n; ++i) {
                part.tris.insert(part.tris.end(), {seq[r], seq[(r + i) % n], seq[(r + i + 1) % n]});
                part.where.push_back(v);
            }
        }
    });
    std::size_t total = 0;
    for (const Part& p : parts) total += p.where.size();
    res.triangles.reserve(3 * total);
    res.triangle_vertex.reserve(total);
    for (const Part& p : parts) {
        res.triangles.insert(res.triangles.end(), p.tris.begin(), p.tris.end());
        res.triangle_vertex.insert(res.triangle_vertex.end(), p.where.begin(), p.where.end());
        res.wide_corners += p.wide;
        res.pinched_vertices += p.pinched.size();
        res.bad.insert(res.bad.end(), p.pinched.begin(), p.pinched.end());
    }
    if (with_euler) {
        for (uint32_t c = 0; c < num_clusters; ++c)
            if (chi[c] != 1) {
                ++res.non_disk_clusters;
                res.bad.push_back(c);
            }
    }
    std::sort(res.bad.begin(), res.bad.end());
    res.bad.erase(std::unique(res.bad.begin(), res.bad.end()), res.bad.end());
    return res;
}

void dual_fans(const Mesh& mesh, const Adjacency& adj, const std::vector<uint32_t>& vertices,
               const std::vector<uint32_t>& label, uint32_t num_clusters, std::vector<uint32_t>& triangles,
               std::vector<uint32_t>& triangle_vertex) {
    std::vector<uint32_t> fan, seq, runs;
    for (uint32_t v : vertices) {
        // As find_violations: boundary vertices only under the paper's rule (their open fan read
        // cyclically); no fan with a triangle unlabelled.
        if (!ordered_fan(mesh, adj, v, fan) && !paper_rule_at_boundary(mesh, adj, v, fan)) continue;
        cluster_sequence(fan, true, label, seq, runs);
        const std::size_t n = seq.size();
        if (n < 3) continue;
        bool labelled = true;
        for (uint32_t c : seq) labelled &= c < num_clusters;
        if (!labelled) continue;
        const std::size_t r = std::min_element(seq.begin(), seq.end()) - seq.begin();
        for (std::size_t i = 1; i + 1 < n; ++i) {
            triangles.insert(triangles.end(), {seq[r], seq[(r + i) % n], seq[(r + i + 1) % n]});
            triangle_vertex.push_back(v);
        }
    }
}

// ---------------------------------------------------------------------------------------------------
// Edge contraction under the link condition (Dey, Edelsbrunner, Guha, Nekhayev 1999): collapsing edge uv
// keeps a 2-manifold (with boundary, through a virtual vertex coning each boundary loop) of the same
// topology iff the common neighbours of u and v are exactly the apexes of the triangles on uv, and the
// component keeps more than a tetrahedron (closed) or a triangle (open).

namespace {

inline uint32_t nxt(uint32_t h) {
    return h - h % 3 + (h % 3 == 2 ? 0 : h % 3 + 1);
}
inline uint32_t prv(uint32_t h) {
    return h - h % 3 + (h % 3 == 0 ? 2 : h % 3 - 1);
}

class Contractor {
public:
    Contractor(const Mesh& mesh, const Adjacency& adj) : nv_(adj.num_vertices), nt_(adj.num_triangles) {
        corner_ = mesh.triangles;
        opp_.assign(3 * std::size_t(nt_), kInvalid);
        for (uint32_t h = 0; h < 3 * nt_; ++h) {
            uint32_t t2 = adj.tri_neighbors[h];
            if (t2 == kInvalid) continue;
            uint32_t a = corner_[h], b = corner_[nxt(h)];
            for (uint32_t j = 0; j < 3; ++j) {
                uint32_t g = 3 * t2 + j;
                if (corner_[g] == b && corner_[nxt(g)] == a) opp_[h] = g;
            }
        }
        init();
    }

    /// From a triangle list that is an oriented manifold (checked by the caller): twins found by
    /// bucketing the half-edges by their lower end, no adjacency needed.
    Contractor(std::vector<uint32_t> triangles, uint32_t nv)
        : nv_(nv), nt_(static_cast<uint32_t>(triangles.size() / 3)) {
        corner_ = std::move(triangles);
        opp_.assign(3 * std::size_t(nt_), kInvalid);
        std::vector<uint32_t> start(nv_ + 1, 0), hs(3 * std::size_t(nt_));
        for (uint32_t h = 0; h < 3 * nt_; ++h) ++start[std::min(corner_[h], corner_[nxt(h)]) + 1];
        for (uint32_t v = 0; v < nv_; ++v) start[v + 1] += start[v];
        {
            std::vector<uint32_t> at(start.begin(), start.end() - 1);
            for (uint32_t h = 0; h < 3 * nt_; ++h) hs[at[std::min(corner_[h], corner_[nxt(h)])]++] = h;
        }
        for (uint32_t v = 0; v < nv_; ++v) {
            for (uint32_t i = start[v]; i < start[v + 1]; ++i) {
                const uint32_t h = hs[i], a = corner_[h], b = corner_[nxt(h)];
                if (opp_[h] != kInvalid) continue;
                for (uint32_t j = i + 1; j < start[v + 1]; ++j) {
                    const uint32_t g = hs[j];
                    if (opp_[g] == kInvalid && corner_[g] == b && corner_[nxt(g)] == a) {
                        opp_[h] = g;
                        opp_[g] = h;
                        break;
                    }
                }
            }
        }
        init();
    }

private:
    void init() {
        tri_alive_.assign(nt_, 1);
        alive_.assign(nv_, 0);
        vh_.assign(nv_, kInvalid);
        boundary_.assign(nv_, 0);
        parent_.resize(nv_);
        std::iota(parent_.begin(), parent_.end(), 0u);
        mark_.assign(nv_, 0);
        for (uint32_t h = 0; h < 3 * nt_; ++h) {
            uint32_t v = corner_[h];
            if (!alive_[v]) {
                alive_[v] = 1;
                vh_[v] = h;
                ++count_;
            }
            if (opp_[h] == kInvalid) {
                boundary_[v] = 1;
                vh_[v] = h;
            }
        }
        // Components (through triangles) and whether each is closed.
        comp_.resize(nv_);
        std::iota(comp_.begin(), comp_.end(), 0u);
        auto find = [&](uint32_t x) {
            while (comp_[x] != x) x = comp_[x] = comp_[comp_[x]];
            return x;
        };
        for (uint32_t h = 0; h < 3 * nt_; ++h) {
            uint32_t a = find(corner_[h]), b = find(corner_[nxt(h)]);
            if (a != b) comp_[std::max(a, b)] = std::min(a, b);
        }
        comp_size_.assign(nv_, 0);
        comp_open_.assign(nv_, 0);
        for (uint32_t v = 0; v < nv_; ++v) {
            comp_[v] = find(v);
            if (!alive_[v]) continue;
            ++comp_size_[comp_[v]];
            if (boundary_[v]) comp_open_[comp_[v]] = 1;
        }
    }

public:

    uint32_t count() const { return count_; }
    uint32_t num_triangles() const { return nt_; }
    bool tri_alive(uint32_t t) const { return tri_alive_[t] != 0; }
    uint32_t corner(uint32_t h) const { return corner_[h]; }
    uint32_t opp(uint32_t h) const { return opp_[h]; }
    bool on_boundary(uint32_t v) const { return boundary_[v] != 0; }
    bool alive(uint32_t v) const { return alive_[v] != 0; }
    uint32_t root(uint32_t v) {
        while (parent_[v] != v) v = parent_[v] = parent_[parent_[v]];
        return v;
    }

    /// Calls f(w) for every neighbour of v (each once on a manifold).
    template <class F>
    void for_each_neighbor(uint32_t v, F&& f) const {
        uint32_t start = vh_[v], h = start;
        for (;;) {
            f(corner_[nxt(h)]);
            uint32_t p = prv(h), o = opp_[p];
            if (o == kInvalid) {
                f(corner_[p]);
                return;
            }
            h = o;
            if (h == start) return;
        }
    }

    /// Calls f(h) for every live half-edge leaving v.
    template <class F>
    void for_each_outgoing(uint32_t v, F&& f) const {
        uint32_t start = vh_[v], h = start;
        for (;;) {
            f(h);
            uint32_t o = opp_[prv(h)];
            if (o == kInvalid || o == start) return;
            h = o;
        }
    }

    /// A live half-edge from u to v, or kInvalid (also when uv is a boundary edge traversed v -> u only).
    uint32_t find_halfedge(uint32_t u, uint32_t v) const {
        if (!alive_[u]) return kInvalid;
        uint32_t start = vh_[u], h = start;
        for (;;) {
            if (corner_[nxt(h)] == v) return h;
            uint32_t o = opp_[prv(h)];
            if (o == kInvalid || o == start) return kInvalid;
            h = o;
        }
    }

    /// The link condition for collapsing half-edge h (u -> v), with the component size guard.
    bool can_collapse(uint32_t h) {
        const uint32_t t0 = h / 3;
        if (!tri_alive_[t0]) return false;
        const uint32_t u = corner_[h], v = corner_[nxt(h)];
        if (u == v) return false;
        const uint32_t c = comp_[u];
        if (comp_size_[c] <= (comp_open_[c] ? 3u : 4u)) return false;
        const uint32_t ho = opp_[h];
        if (ho == kInvalid ? false : (boundary_[u] && boundary_[v])) return false;  // virtual vertex shared
        const uint32_t x = corner_[prv(h)], y = ho == kInvalid ? kInvalid : corner_[prv(ho)];
        next_stamp();
        for_each_neighbor(u, [&](uint32_t w) { mark_[w] = stamp_; });
        bool ok = true;
        for_each_neighbor(v, [&](uint32_t w) {
            if (mark_[w] == stamp_ && w != x && w != y) ok = false;
        });
        return ok;
    }

    /// Collapses half-edge h (u -> v, u removed) if the link condition allows it.
    bool try_collapse(uint32_t h) {
        if (!can_collapse(h)) return false;
        const uint32_t u = corner_[h], v = corner_[nxt(h)], ho = opp_[h], c = comp_[u];
        const uint32_t x = corner_[prv(h)], y = ho == kInvalid ? kInvalid : corner_[prv(ho)];
        const uint32_t t0 = h / 3;
        // Relabel the corners of u, walking its fan before anything changes.
        {
            uint32_t start = vh_[u], g = start;
            for (;;) {
                corner_[g] = v;
                uint32_t o = opp_[prv(g)];
                if (o == kInvalid || o == start) break;
                g = o;
            }
        }
        const uint32_t h1 = nxt(h), h2 = prv(h);
        const uint32_t a = opp_[h1], b = opp_[h2];
        glue(a, b);
        tri_alive_[t0] = 0;
        uint32_t a2 = kInvalid, b2 = kInvalid;
        if (ho != kInvalid) {
            const uint32_t g1 = nxt(ho), g2 = prv(ho);
            a2 = opp_[g1];
            b2 = opp_[g2];
            glue(a2, b2);
            tri_alive_[ho / 3] = 0;
        }
        boundary_[v] = boundary_[v] | boundary_[u];
        alive_[u] = 0;
        parent_[u] = v;
        --count_;
        --comp_size_[c];
        // New outgoing half-edges of the vertices whose old one may have died (boundary one first).
        set_vh(x, a != kInvalid ? a : nxt(b));
        set_vh(v, b != kInvalid ? b : nxt(a));
        if (ho != kInvalid) set_vh(y, a2 != kInvalid ? a2 : nxt(b2));
        return true;
    }

    /// Flips the interior edge of half-edge h (u -> v; triangles u v x and v u y become u y x and y v x)
    /// when x y is not an edge already. Returns the half-edge x -> y, or kInvalid.
    uint32_t try_flip(uint32_t h) {
        const uint32_t ho = opp_[h];
        if (!tri_alive_[h / 3] || ho == kInvalid) return kInvalid;
        const uint32_t u = corner_[h], v = corner_[nxt(h)], x = corner_[prv(h)], y = corner_[prv(ho)];
        if (x == y) return kInvalid;
        bool exists = false;
        for_each_neighbor(x, [&](uint32_t w) { exists |= w == y; });
        if (exists) return kInvalid;
        const uint32_t t0 = h / 3, t1 = ho / 3;
        const uint32_t a = opp_[nxt(h)], b = opp_[prv(h)], c = opp_[nxt(ho)], d = opp_[prv(ho)];
        const uint32_t p = 3 * t0, q = 3 * t1;
        corner_[p] = u, corner_[p + 1] = y, corner_[p + 2] = x;
        corner_[q] = y, corner_[q + 1] = v, corner_[q + 2] = x;
        auto link = [&](uint32_t e, uint32_t f) {
            opp_[e] = f;
            if (f != kInvalid) opp_[f] = e;
        };
        link(p, c);           // u -> y
        link(p + 2, b);       // x -> u
        link(q, d);           // y -> v
        link(q + 1, a);       // v -> x
        opp_[p + 1] = q + 2;  // y -> x and x -> y
        opp_[q + 2] = p + 1;
        set_vh(u, p);
        set_vh(v, q + 1);
        set_vh(x, p + 2);
        set_vh(y, q);
        return q + 2;
    }

    /// Cuts along the non-facial cycle a -> b -> c (interior vertices; `right` lists the live triangles
    /// at a, b, c on its right, the others there being on its left) and caps both holes: the corners of
    /// a, b, c in `right` become the unused vertices a2, b2, c2, then triangles a c b and a2 b2 c2 are
    /// added, glued to the cycle's half-edges. The mesh stays an oriented manifold; the genus drops by
    /// one when the cycle does not separate (the caller's test). False (nothing changed) when the sides
    /// given do not match the cycle.
    bool cut_cycle(uint32_t a, uint32_t b, uint32_t c, uint32_t a2, uint32_t b2, uint32_t c2,
                   const std::vector<uint32_t>& right, std::vector<uint8_t>& is_right) {
        const uint32_t v[3] = {a, b, c}, cp[3] = {a2, b2, c2};
        uint32_t fwd[3], bwd[3];  // fwd[i]: v[i] -> v[i+1] (left side); bwd[i]: v[i+1] -> v[i] (right)
        if (is_right.size() < nt_) is_right.resize(nt_, 0);
        for (uint32_t t : right) is_right[t] = 1;
        bool ok = true;
        for (uint32_t i = 0; i < 3 && ok; ++i) {
            fwd[i] = find_halfedge(v[i], v[(i + 1) % 3]);
            bwd[i] = find_halfedge(v[(i + 1) % 3], v[i]);
            ok = fwd[i] != kInvalid && bwd[i] != kInvalid && !is_right[fwd[i] / 3] && is_right[bwd[i] / 3];
        }
        ok = ok && !alive_[a2] && !alive_[b2] && !alive_[c2];
        for (uint32_t t : right) is_right[t] = 0;
        if (!ok) return false;
        for (uint32_t t : right)
            for (uint32_t i = 0; i < 3; ++i) {
                uint32_t& u = corner_[3 * t + i];
                u = u == a ? a2 : (u == b ? b2 : (u == c ? c2 : u));
            }
        const uint32_t base = 3 * nt_;
        // Left cap a c b: half-edges a -> c, c -> b, b -> a; right cap a2 b2 c2.
        corner_.insert(corner_.end(), {a, c, b, a2, b2, c2});
        opp_.insert(opp_.end(), {fwd[2], fwd[1], fwd[0], bwd[0], bwd[1], bwd[2]});
        for (uint32_t j = 0; j < 6; ++j) opp_[opp_[base + j]] = base + j;
        tri_alive_.insert(tri_alive_.end(), {1, 1});
        nt_ += 2;
        const uint32_t comp = comp_[a];
        for (uint32_t i = 0; i < 3; ++i) {
            alive_[cp[i]] = 1;
            boundary_[cp[i]] = 0;
            parent_[cp[i]] = cp[i];
            comp_[cp[i]] = comp;
        }
        count_ += 3;
        comp_size_[comp] += 3;
        set_vh(a, base);
        set_vh(c, base + 1);
        set_vh(b, base + 2);
        set_vh(a2, base + 3);
        set_vh(b2, base + 4);
        set_vh(c2, base + 5);
        return true;
    }

private:
    void next_stamp() {
        ++stamp_;
        if (stamp_ == 0) {
            std::fill(mark_.begin(), mark_.end(), 0);
            stamp_ = 1;
        }
    }
    void glue(uint32_t a, uint32_t b) {
        if (a != kInvalid) opp_[a] = b;
        if (b != kInvalid) opp_[b] = a;
    }
    void set_vh(uint32_t w, uint32_t h) {
        assert(h != kInvalid && corner_[h] == w && tri_alive_[h / 3]);
        uint32_t start = h;
        for (;;) {
            uint32_t o = opp_[h];
            if (o == kInvalid) break;
            h = nxt(o);
            if (h == start) break;
        }
        vh_[w] = h;
        if (opp_[h] == kInvalid) boundary_[w] = 1;
    }

    uint32_t nv_, nt_, count_ = 0, stamp_ = 0;
    std::vector<uint32_t> corner_, opp_, vh_, parent_, mark_, comp_, comp_size_;
    std::vector<uint8_t> tri_alive_, alive_, boundary_, comp_open_;
};

}  // namespace

ContractResult contract_labels(const Mesh& mesh, const Adjacency& adj,
                               const std::vector<uint32_t>& vertex_label, uint32_t num_labels,
                               const std::vector<double>& vertex_weight, uint32_t target) {
    Contractor k(mesh, adj);
    ContractResult res;
    const uint32_t nv = adj.num_vertices, nt = adj.num_triangles;
    std::vector<uint32_t> label(vertex_label);
    std::vector<double> weight(vertex_weight);
    // Stage 1: inside labels, sweeping until nothing more collapses.
    for (bool progress = true; progress && k.count() > target;) {
        progress = false;
        for (uint32_t h = 0; h < 3 * nt && k.count() > target; ++h) {
            if (!k.tri_alive(h / 3)) continue;
            uint32_t u = k.corner(h), v = k.corner(nxt(h));
            if (u == v || label[u] != label[v] || label[u] == kInvalid) continue;
            if (k.try_collapse(h)) {
                weight[v] += weight[u];
                progress = true;
            }
        }
    }
    // Stage 2: lightest pairs of neighbouring groups first, each group in at most one merge a round.
    struct Cand {
        double w;
        uint32_t h;
    };
    std::vector<Cand> cands;
    std::vector<uint32_t> touched(nv, 0);
    auto merge = [&](uint32_t h) {
        const uint32_t u = k.corner(h), v = k.corner(nxt(h));
        if (!k.try_collapse(h)) return false;
        if (label[u] != label[v]) ++res.merges;
        if (label[v] == kInvalid || (label[u] != kInvalid && weight[u] > weight[v])) label[v] = label[u];
        weight[v] += weight[u];
        return true;
    };
    for (uint32_t round = 1; k.count() > target; ++round) {
        res.rounds = round;
        cands.clear();
        for (uint32_t h = 0; h < 3 * nt; ++h) {
            if (!k.tri_alive(h / 3)) continue;
            uint32_t u = k.corner(h), v = k.corner(nxt(h));
            if (u < v)
                cands.push_back({weight[u] + weight[v], h});
            else if (u > v && (label[u] != label[v] || label[u] == kInvalid))
                cands.push_back({weight[u] + weight[v], h});
        }
        std::sort(cands.begin(), cands.end(),
                  [](const Cand& a, const Cand& b) { return a.w != b.w ? a.w < b.w : a.h < b.h; });
        bool progress = false;
        for (const Cand& c : cands) {
            if (k.count() <= target) break;
            if (!k.tri_alive(c.h / 3)) continue;
            uint32_t u = k.corner(c.h), v = k.corner(nxt(c.h));
            if (u == v || touched[u] == round || touched[v] == round) continue;
            if (!merge(c.h)) continue;
            touched[v] = round;
            progress = true;
        }
        if (progress) continue;
        // Every edge is blocked (an irreducible triangulation: tiny, O(genus) vertices). One edge flip
        // that unblocks some collapse is searched by brute force.
        std::vector<uint32_t> alive_h;
        for (uint32_t t = 0; t < nt; ++t)
            if (k.tri_alive(t)) alive_h.insert(alive_h.end(), {3 * t, 3 * t + 1, 3 * t + 2});
        for (std::size_t i = 0; i < alive_h.size() && !progress; ++i) {
            const uint32_t f = k.try_flip(alive_h[i]);
            if (f == kInvalid) continue;
            for (uint32_t h : alive_h) {
                if (k.can_collapse(h)) {
                    progress = merge(h);
                    res.flips += progress ? 1 : 0;
                    break;
                }
            }
            if (!progress) k.try_flip(f);
        }
        if (!progress) {
            res.stalled = true;
            break;
        }
    }

    // Output numbering: a label that ends as exactly one group keeps its number.
    std::vector<uint32_t> reps_of_label(num_labels, 0), index(nv, kInvalid);
    for (uint32_t v = 0; v < nv; ++v)
        if (k.alive(v) && label[v] < num_labels) ++reps_of_label[label[v]];
    const uint32_t n_out = k.count();
    std::vector<uint8_t> taken(std::max(n_out, num_labels), 0);
    for (uint32_t v = 0; v < nv; ++v) {
        if (!k.alive(v) || label[v] >= n_out || reps_of_label[label[v]] != 1) continue;
        index[v] = label[v];
        taken[label[v]] = 1;
    }
    uint32_t next_free = 0;
    for (uint32_t v = 0; v < nv; ++v) {
        if (!k.alive(v) || index[v] != kInvalid) continue;
        while (taken[next_free]) ++next_free;
        index[v] = next_free;
        taken[next_free] = 1;
    }
    res.num_vertices = n_out;
    res.group.assign(nv, kInvalid);
    for (uint32_t v = 0; v < nv; ++v) {
        uint32_t r = k.root(v);
        if (k.alive(r)) res.group[v] = index[r];
    }
    for (uint32_t t = 0; t < nt; ++t) {
        if (!k.tri_alive(t)) continue;
        for (uint32_t i = 0; i < 3; ++i) res.mesh.triangles.push_back(index[k.corner(3 * t + i)]);
    }
    return res;
}

namespace {

/// Cuts the dual along the non-facial 3-cycle a b c (none on the boundary) and caps both sides, when
/// the cycle does not separate (a handle's meridian: genus - 1, components unchanged): the corners of
/// a, b, c on the right of a -> b -> c take the unused ids a2, b2, c2, then cap triangles a c b and
/// a2 b2 c2 close the two holes (Contractor::cut_cycle). Manifold by construction (each of a, b, c keeps
/// one arc of its star, now closed by a cap). False, nothing changed, when the cycle separates.
bool cut_along_cycle(Contractor& k, uint32_t a, uint32_t b, uint32_t c, uint32_t a2, uint32_t b2,
                     uint32_t c2, std::vector<uint32_t>& stamp, uint32_t& now, std::vector<uint32_t>& queue,
                     std::vector<uint32_t>& qb, std::vector<uint8_t>& is_right, const std::vector<double>& w,
                     double budget) {
    const uint32_t hl = k.find_halfedge(a, b), hr = k.find_halfedge(b, a);
    if (hl == kInvalid || hr == kInvalid) return false;
    const uint32_t tl = hl / 3, tr = hr / 3;
    auto in_cycle = [&](uint32_t u) { return u == a || u == b || u == c; };
    auto cycle_edge = [&](uint32_t h) { return in_cycle(k.corner(h)) && in_cycle(k.corner(nxt(h))); };
    // Separating? Breadth first from both sides at once, not across the cycle: they meet (a handle: a
    // small one in a small ball) or the smaller side runs out first (a neck or a bubble), so the cost is
    // bounded by the smaller of the two.
    now += 2;
    const uint32_t sa = now - 1, sb = now;
    std::vector<uint32_t>& qa = queue;
    qa.assign(1, tl);
    qb.assign(1, tr);
    stamp[tl] = sa;
    stamp[tr] = sb;
    bool joined = false;
    std::size_t ia = 0, ib = 0;
    double explored = 0;
    auto step = [&](std::vector<uint32_t>& q, std::size_t& iq, uint32_t mine, uint32_t theirs) {
        const uint32_t t = q[iq++];
        explored += w[k.corner(3 * t)] + w[k.corner(3 * t + 1)] + w[k.corner(3 * t + 2)];
        for (uint32_t i = 0; i < 3; ++i) {
            const uint32_t h = 3 * t + i, o = k.opp(h);
            if (o == kInvalid || cycle_edge(h) || stamp[o / 3] == mine) continue;
            if (stamp[o / 3] == theirs) return true;
            stamp[o / 3] = mine;
            q.push_back(o / 3);
        }
        return false;
    };
    while (!joined && ia < qa.size() && ib < qb.size() && explored <= budget)  // too far: not small
        joined = step(qa, ia, sa, sb) || step(qb, ib, sb, sa);
    if (!joined) return false;
    // The left side at the cycle: a flood from tl through the stars of a, b, c, not across the cycle.
    ++now;
    const uint32_t left = now;
    queue.assign(1, tl);
    stamp[tl] = left;
    for (std::size_t q = 0; q < queue.size(); ++q) {
        const uint32_t t = queue[q];
        for (uint32_t i = 0; i < 3; ++i) {
            const uint32_t h = 3 * t + i, o = k.opp(h);
            if (o == kInvalid || cycle_edge(h) || stamp[o / 3] == left) continue;
            if (!in_cycle(k.corner(h)) && !in_cycle(k.corner(nxt(h)))) continue;
            if (o / 3 == tr) return false;  // one-sided (cannot happen on an oriented manifold)
            stamp[o / 3] = left;
            queue.push_back(o / 3);
        }
    }
    // The right side: the other live triangles at a, b, c (each star walked once).
    std::vector<uint32_t>& right = qb;
    right.clear();
    for (uint32_t u : {a, b, c})
        k.for_each_outgoing(u, [&](uint32_t h) {
            const uint32_t t = h / 3;
            if (stamp[t] != left && stamp[t] != left + 1) stamp[t] = left + 1, right.push_back(t);
        });
    ++now;
    return k.cut_cycle(a, b, c, a2, b2, c2, right, is_right);
}

}  // namespace

DualMerge merge_dual(const std::vector<uint32_t>& dual, uint32_t num_labels, uint32_t target,
                     const std::vector<double>& label_weight, std::vector<uint64_t> pairs,
                     bool close_handles) {
    DualMerge res;
    // Handle closing (close_handles): a few spare ids for the copies a cut makes.
    const uint32_t kMaxCuts = close_handles ? 64 : 0;
    const uint32_t nv = num_labels + 3 * kMaxCuts;
    Contractor k(dual, nv);
    std::vector<double> w(label_weight);
    w.resize(nv, 0.0);
    std::vector<uint32_t> touched(nv, 0);
    auto root = [&](uint32_t l) { return k.root(l); };
    double total = 0;
    for (uint32_t l = 0; l < num_labels; ++l) total += w[l];
    // A handle whose meridian (three clusters) weighs less than a mean cluster is closed, as a cluster
    // holding a handle closes it in the paper's dual (6.2, its filtering of small handles).
    const double small_handle = target > 0 ? total / target : 0;
    // ... and whose other way around is short too: the searches from the two sides of the cut must meet
    // within about 16 mean clusters (each triangle counts its corners' weights, about 6 per vertex) and
    // a quarter of the surface. A thin ring (a torus thinner than a cluster) is a handle as long as the
    // surface and is kept (paper: only a cluster holding the whole handle closes it). Measured on the
    // Dragon at N = 20000: the nine handles cut meet within 2 to 87 such units.
    const double handle_reach = std::min(100.0 * small_handle, 1.5 * total);
    std::vector<uint32_t> stamp, queue, queue2, mark(nv, 0);
    std::vector<uint8_t> is_right;
    uint32_t now = 0, mark_now = 0;
    uint32_t next_copy = num_labels;
    struct Cand {
        double w;
        uint32_t a, b;
    };
    std::vector<Cand> cands;
    bool widened = false;
    // Tries to close the handle through the blocked edge a b: a common neighbour d of a and b off the two
    // triangles at a b makes the non-facial cycle a b d; cut along it, then the three copies (no
    // triangles of the input: weight 0) are collapsed into their neighbours across the cut.
    auto try_close = [&](uint32_t a, uint32_t b) {
        if (next_copy + 3 > nv || k.on_boundary(a) || k.on_boundary(b)) return false;
        const uint32_t h = k.find_halfedge(a, b), ho = h == kInvalid ? kInvalid : k.opp(h);
        if (h == kInvalid || ho == kInvalid) return false;
        const uint32_t x = k.corner(prv(h)), y = k.corner(prv(ho));
        if (++mark_now == 0) std::fill(mark.begin(), mark.end(), 0), mark_now = 1;
        k.for_each_neighbor(a, [&](uint32_t v) { mark[v] = mark_now; });
        uint32_t d = kInvalid;
        double best = 0;
        k.for_each_neighbor(b, [&](uint32_t v) {
            if (mark[v] != mark_now || v == x || v == y || k.on_boundary(v)) return;
            if (d == kInvalid || w[v] < best || (w[v] == best && v < d)) d = v, best = w[v];
        });
        if (d == kInvalid || w[a] + w[b] + w[d] >= small_handle) return false;
        if (stamp.size() < k.num_triangles()) stamp.resize(k.num_triangles() + 64, 0);
        const uint32_t a2 = next_copy, b2 = next_copy + 1, c2 = next_copy + 2;
        if (!cut_along_cycle(k, a, b, d, a2, b2, c2, stamp, now, queue, queue2, is_right, w, handle_reach))
            return false;
        next_copy += 3;
        ++res.cuts;
        for (uint32_t cp : {a2, b2, c2}) {
            // Into the lightest neighbour that is not a copy (the copy owns nothing; its neighbour keeps
            // its label and weight).
            std::vector<std::pair<double, uint32_t>> nb;
            k.for_each_neighbor(cp, [&](uint32_t v) {
                if (v < num_labels) nb.push_back({w[v], v});
            });
            std::sort(nb.begin(), nb.end());
            bool done = false;
            for (const auto& e : nb) {
                const uint32_t g = k.find_halfedge(cp, e.second);
                if (g != kInvalid && k.try_collapse(g)) {
                    done = true;
                    break;
                }
            }
            if (!done) return true;  // left alive: the run fails at the end (the caller retries)
        }
        return true;
    };
    for (uint32_t round = 1; k.count() > target; ++round) {
        cands.clear();
        if (!widened) {
            std::size_t kept = 0;
            for (uint64_t p : pairs) {
                uint32_t a = root(static_cast<uint32_t>(p >> 32)), b = root(static_cast<uint32_t>(p));
                if (a == b) continue;  // merged already: never a candidate again
                pairs[kept++] = p;
                // Two sound clusters are not merged (a cluster of twice the size) until nothing else goes.
                if (a < target && b < target) continue;
                if (a > b) std::swap(a, b);
                cands.push_back({w[a] + w[b], a, b});
            }
            pairs.resize(kept);
        } else {
            // Every edge of the dual (the region's own merges are all blocked): lightest first anywhere.
            for (uint32_t t = 0; t < k.num_triangles(); ++t) {
                if (!k.tri_alive(t)) continue;
                for (uint32_t i = 0; i < 3; ++i) {
                    uint32_t a = k.corner(3 * t + i), b = k.corner(3 * t + (i + 1) % 3);
                    if (a > b) std::swap(a, b);
                    cands.push_back({w[a] + w[b], a, b});
                }
            }
        }
        std::sort(cands.begin(), cands.end(), [](const Cand& x, const Cand& y) {
            return x.w != y.w ? x.w < y.w : (x.a != y.a ? x.a < y.a : x.b < y.b);
        });
        bool progress = false;
        // With close_handles, a round makes at most half the merges still needed, so the last merges
        // go to the lightest pairs of the end state (a cut unblocks tiny clusters late; in one greedy
        // round they were passed over and stayed tiny: measured on the Dragon, 13 -> 1 cluster under a
        // quarter of the mean). Without, as before (one greedy matching a round).
        const uint32_t still = k.count() - target;
        const uint32_t stop = close_handles ? k.count() - std::max(1u, still / 2) : target;
        for (std::size_t i = 0; i < cands.size() && k.count() > stop; ++i) {
            const Cand& c = cands[i];
            if (i > 0 && c.a == cands[i - 1].a && c.b == cands[i - 1].b) continue;
            if (touched[c.a] == round || touched[c.b] == round) continue;
            // The survivor keeps its label: a sound cluster (< target) before an atom, else the lower id.
            uint32_t keep = c.a, gone = c.b;
            if (keep >= target && gone < target) std::swap(keep, gone);
            uint32_t h = k.find_halfedge(gone, keep);
            if (h == kInvalid || !k.try_collapse(h)) {
                h = k.find_halfedge(keep, gone);  // a boundary edge is traversed one way only
                if (h == kInvalid || !k.try_collapse(h)) {
                    if (close_handles && !widened && k.alive(keep) && k.alive(gone) && try_close(keep, gone)) {
                        progress = true;
                        touched[c.a] = touched[c.b] = round;
                    }
                    continue;
                }
                std::swap(keep, gone);
            }
            w[keep] += w[gone];
            touched[keep] = round;
            ++res.merges;
            progress = true;
        }
        if (!progress) {
            if (widened) break;
            widened = true;
        }
    }
    for (uint32_t v = num_labels; v < nv; ++v)
        if (k.alive(v)) return res;  // a copy left: not a clustering's dual
    if (k.count() != target) return res;
    // Output numbering: surviving labels below target keep theirs; the others take the free ids in order.
    std::vector<uint32_t> final_id(num_labels, kInvalid);
    std::vector<uint8_t> taken(target, 0);
    for (uint32_t v = 0; v < num_labels && v < target; ++v)
        if (k.alive(v)) final_id[v] = v, taken[v] = 1;
    uint32_t next_free = 0;
    for (uint32_t v = target; v < num_labels; ++v) {
        if (!k.alive(v)) continue;
        while (next_free < target && taken[next_free]) ++next_free;
        if (next_free == target) return res;
        final_id[v] = next_free;
        taken[next_free] = 1;
    }
    res.final_of.assign(num_labels, kInvalid);
    for (uint32_t l = 0; l < num_labels; ++l) {
        const uint32_t r = k.root(l);
        if (k.alive(r)) res.final_of[l] = final_id[r];
    }
    for (uint32_t t = 0; t < k.num_triangles(); ++t) {
        if (!k.tri_alive(t)) continue;
        for (uint32_t i = 0; i < 3; ++i) res.triangles.push_back(final_id[k.corner(3 * t + i)]);
    }
    res.ok = true;
    return res;
}

}  // namespace meshcvd
