// The coarse mesh of a clustering (paper, section 6): the dual (6.2) of a clustering made dual-friendly,
// checked, and replaced by a construction that is manifold by design when the check fails.

#include "meshcvd/dual.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cstring>
#include <numeric>
#include <cmath>
#include <string>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include "adjacency.hpp"
#include "cluster_memory.hpp"
#include "dual_check.hpp"
#include "dual_internal.hpp"
#include "manifold_repair.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

inline double triangle_area(const Mesh& m, uint32_t t) {
    const auto& P = m.positions;
    const uint32_t a = m.triangles[3 * t], b = m.triangles[3 * t + 1], c = m.triangles[3 * t + 2];
    double u[3], w[3];
    for (int k = 0; k < 3; ++k) {
        u[k] = double(P[3 * b + k]) - P[3 * a + k];
        w[k] = double(P[3 * c + k]) - P[3 * a + k];
    }
    double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2], z = u[0] * w[1] - u[1] * w[0];
    return 0.5 * std::sqrt(x * x + y * y + z * z);
}

std::vector<double> triangle_areas(const Mesh& m) {
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    std::vector<double> area;
    huge_assign(area, nt, 0.0);
    // Each area on its own (no sum): the same at any thread count.
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nt, 1u << 14), [&](const tbb::blocked_range<uint32_t>& r) {
        for (uint32_t t = r.begin(); t != r.end(); ++t) area[t] = triangle_area(m, t);
    });
    return area;
}

/// Vertex items (as ACVD): one triangle per input triangle whose corners are in three clusters.
std::vector<uint32_t> dual_of_vertex_clusters(const Mesh& mesh, const std::vector<uint32_t>& label) {
    std::vector<uint32_t> out;
    const auto& T = mesh.triangles;
    for (std::size_t t = 0; t < mesh.num_triangles(); ++t) {
        uint32_t a = label[T[3 * t]], b = label[T[3 * t + 1]], c = label[T[3 * t + 2]];
        if (a == b || b == c || a == c || a == kInvalid || b == kInvalid || c == kInvalid) continue;
        out.insert(out.end(), {a, b, c});
    }
    return out;
}

/// Paper 6.1: each output vertex at the input vertex closest to the area-weighted centroid of its
/// group; a group touching the input boundary takes a boundary vertex so the loops stay on the input's.
/// group_of_vertex[v] lists one group per input vertex (vertex groups) when tri_label is null; otherwise
/// groups are triangle clusters and each triangle offers its three corners.
std::vector<float> closest_vertex_positions(const Mesh& mesh, const Adjacency& adj, uint32_t n,
                                            const std::vector<uint32_t>* vertex_group,
                                            const std::vector<uint32_t>* tri_label,
                                            const std::vector<double>& tri_area, bool has_boundary) {
    const uint32_t nv = adj.num_vertices, nt = adj.num_triangles;
    const auto& P = mesh.positions;
    const auto& T = mesh.triangles;
    std::vector<uint8_t> on_boundary;
    std::vector<uint8_t> touches_boundary(n, 0);
    if (has_boundary) {
        on_boundary.assign(nv, 0);
        for (uint32_t e = 0; e < adj.num_edges; ++e)
            if (adj.edge_degree(e) == 1)
                on_boundary[adj.edge_verts[2 * e]] = on_boundary[adj.edge_verts[2 * e + 1]] = 1;
    }
    // Area-weighted centroid of each group (eq. 6 with uniform density).
    std::vector<double> acc(4 * std::size_t(n), 0.0);
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t* c = &T[3 * t];
        if (tri_label) {
            const uint32_t g = (*tri_label)[t];
            if (g >= n) continue;
            const double w = tri_area[t] + 1e-300;
            for (int k = 0; k < 3; ++k)
                acc[4 * g + k] += w * (double(P[3 * c[0] + k]) + P[3 * c[1] + k] + P[3 * c[2] + k]) / 3.0;
            acc[4 * g + 3] += w;
            if (has_boundary && (on_boundary[c[0]] | on_boundary[c[1]] | on_boundary[c[2]]))
                touches_boundary[g] = 1;
        } else {
            const double w = tri_area[t] / 3.0 + 1e-300;
            for (uint32_t i = 0; i < 3; ++i) {
                const uint32_t g = (*vertex_group)[c[i]];
                if (g >= n) continue;
                for (int k = 0; k < 3; ++k) acc[4 * g + k] += w * P[3 * c[i] + k];
                acc[4 * g + 3] += w;
                if (has_boundary && on_boundary[c[i]]) touches_boundary[g] = 1;
            }
        }
    }
    for (uint32_t g = 0; g < n; ++g)
        for (int k = 0; k < 3; ++k) acc[4 * g + k] /= acc[4 * g + 3] > 0 ? acc[4 * g + 3] : 1.0;
    std::vector<double> best(n, 1e300);
    std::vector<uint32_t> best_v(n, kInvalid);
    auto offer = [&](uint32_t g, uint32_t v) {
        if (g >= n || (has_boundary && touches_boundary[g] && !on_boundary[v])) return;
        double d = 0;
        for (int k = 0; k < 3; ++k) {
            const double x = P[3 * v + k] - acc[4 * g + k];
            d += x * x;
        }
        if (d < best[g] || (d == best[g] && v < best_v[g])) {
            best[g] = d;
            best_v[g] = v;
        }
    };
    if (tri_label) {
        // Each vertex offered once to each cluster around it, in parallel: the best per cluster is the
        // least (distance, vertex), kept by an atomic minimum of (distance as float bits, vertex), which
        // does not depend on the order (distances are >= 0, so their float bits order like them).
        std::vector<uint64_t> key(n, ~uint64_t(0));
        tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nv, 1u << 12), [&](const tbb::blocked_range<uint32_t>& r) {
            for (uint32_t v = r.begin(); v != r.end(); ++v) {
                uint32_t prev = kInvalid;
                for (uint32_t i = adj.vt_offsets[v]; i < adj.vt_offsets[v + 1]; ++i) {
                    const uint32_t g = (*tri_label)[adj.vt_tris[i]];
                    if (g == prev || g >= n) continue;
                    prev = g;
                    if (has_boundary && touches_boundary[g] && !on_boundary[v]) continue;
                    double d = 0;
                    for (int k = 0; k < 3; ++k) {
                        const double x = P[3 * v + k] - acc[4 * g + k];
                        d += x * x;
                    }
                    const float df = static_cast<float>(d);
                    uint32_t bits;
                    std::memcpy(&bits, &df, 4);
                    const uint64_t mine = uint64_t(bits) << 32 | v;
                    uint64_t cur = __atomic_load_n(&key[g], __ATOMIC_RELAXED);
                    while (mine < cur &&
                           !__atomic_compare_exchange_n(&key[g], &cur, mine, true, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
                    }
                }
            }
        });
        for (uint32_t g = 0; g < n; ++g)
            if (key[g] != ~uint64_t(0)) best_v[g] = static_cast<uint32_t>(key[g]);
    } else {
        for (uint32_t v = 0; v < nv; ++v) offer((*vertex_group)[v], v);
    }
    std::vector<float> pos(3 * std::size_t(n), 0.0f);
    for (uint32_t g = 0; g < n; ++g) {
        if (best_v[g] == kInvalid) continue;
        for (int k = 0; k < 3; ++k) pos[3 * g + k] = P[3 * best_v[g] + k];
    }
    return pos;
}

/// Whether the topology of a checked dual matches the input's (genus too with preserve).
bool topology_kept(const DualCheck& c, const InputTopology& in, bool preserve) {
    if (c.boundary_loops != in.boundary_loops) return false;
    if (in.boundary_loops == 0 && c.boundary_edges != 0) return false;
    if (c.components != in.components) return false;  // a component lost or split is never wanted
    if (preserve && c.genus != in.genus) return false;
    return true;
}

bool meets_promise(const DualCheck& c, const InputTopology& in, uint32_t n, bool preserve);

struct LocalRepair {
    bool ok = false;
    std::vector<uint32_t> triangles;
    uint32_t rounds = 0;
    uint64_t violations = 0;  ///< clusters at a violation or a defect of the scan's dual
    uint64_t clusters_dissolved = 0;
    uint64_t moved = 0;  ///< triangles of the dissolved clusters that end in another cluster
    uint64_t handles_cut = 0;  ///< small handles closed while merging back (merge_dual's cuts)
    DualCheck check;           ///< check_dual_mesh of `triangles`, when `checked` (not done twice)
    bool checked = false;
};

/// The local repair (Edelsbrunner and Shah's closed ball property, made to hold where it fails): every
/// cluster with a violation, or at a defect of the dual, is dissolved into its triangles ("atoms": a
/// triangle is a closed disk meeting each neighbour in one edge, so where the rest of the clustering is
/// sound the dual is the input's own dual mesh there, a manifold). The dual is rebuilt only at the input
/// vertices next to an atom (the other fans are kept from the scan) and checked; a cluster at a remaining
/// defect is dissolved too, a bounded number of rounds. Then merge_dual merges the atoms back, with each
/// other and with the clusters around, to N clusters under the link condition, so the dual stays a
/// manifold of the same topology. The paper (6.3) drops repeated triangles and flips edges instead; peers
/// split clusters and end above N. Atoms are not always single triangles: a notch of a sound cluster
/// joins it, and atoms at a defect among atoms alone join the atoms next to them. On an open input the
/// input's boundary loops are walked too (at the start and once the stars are sound): a loop met by
/// fewer than three clusters, by one twice, or by two that also meet away from it closes in the dual with
/// no defect a star shows; the clusters at fault are dissolved. A triangle with every corner on the
/// input boundary (a strip one triangle wide) has dual triangles at its corners under the boundary fan
/// rule (paper_rule_at_boundary), so it is an atom like any other; before that rule such triangles had
/// none, were joined into strands of atoms that met the loops twice, and the repair gave up after its
/// rounds on every input with such strips (dragon_vrip_res4 -> 300, truck -> 300, the holed torus ->
/// 10 000: the whole-input fallback ran). Measured on the Dragon at
/// N = 20000: 19 clusters at a defect, 6 rounds, 30 clusters dissolved of 20000; the earlier
/// repair rounds diverged there and the whole input was contracted. Atoms rebuild the input's tiny
/// handles (the cleaned Dragon has genus 55), which link-condition merges can never close: the tubes
/// survived as rings of three tiny clusters (13 of 72 merged-back clusters under a quarter of the mean
/// area, all 12 output triangles under 10 degrees on them). With cut_handles (DualOptions::
/// cut_small_handles, never with the topology kept) merge_dual cuts such handles (close_handles): Dragon
/// at N = 20000, 9 cuts, genus out 11 -> 2, min angle 1.45 -> 3.60 degrees, triangles under 10 / 20
/// degrees 13 / 49 -> 4 / 15; but the Hausdorff distance rises (see DualOptions), so it is off by default.
LocalRepair repair_locally(const Mesh& input, const Adjacency& adj,
                           std::vector<uint32_t>& label, uint32_t n, const InputTopology& topo,
                           bool preserve, bool cut_handles, const std::vector<uint8_t>& bad_cluster,
                           const std::vector<uint32_t>& defects, const std::vector<uint32_t>& dual,
                           const std::vector<uint32_t>& dual_vertex) {
    LocalRepair lr;
    const uint32_t nt = adj.num_triangles, nv = adj.num_vertices;
    const auto& T = input.triangles;
    const bool closed_input = topo.boundary_loops == 0;
    // One triangle of each cluster: a dissolved cluster is collected by a flood from it (clusters are
    // connected; a piece a flood misses keeps its label and stays a cluster of its own).
    std::vector<uint32_t> first_tri(n, kInvalid);
    for (uint32_t t = nt; t-- > 0;)
        if (label[t] < n) first_tri[label[t]] = t;
    std::vector<uint8_t> dissolve(n, 0);
    std::vector<uint32_t> pending;
    auto add = [&](uint32_t c) {
        if (c < n && !dissolve[c] && first_tri[c] != kInvalid) {
            dissolve[c] = 1;
            pending.push_back(c);
        }
    };
    for (uint32_t c = 0; c < n; ++c)
        if (bad_cluster[c]) add(c);  // pinched, or not a disk where the topology is kept
    for (uint32_t c : defects) add(c);
    {
        std::vector<uint8_t> used(n, 0);
        for (uint32_t c : dual) used[c] = 1;
        for (uint32_t c = 0; c < n; ++c)
            if (!used[c]) add(c);
    }
    // The input's boundary loops, each as its vertices walked against the loop's direction (so that the
    // open fans of consecutive vertices, which ordered_fan gives from the outgoing boundary edge to the
    // incoming one, join end to start). The output has one boundary loop per input loop only where the
    // clusters along it (the link of its cap: at each vertex, the clusters of its fan, or under the
    // paper's rule (paper_rule_at_boundary) those of its two boundary edges) are at least three, each
    // once; a loop met by one or two clusters closes in the dual without a defect the star check could see.
    uint32_t num_labels = n;  // labels in use: the clusters, then this round's atoms
    std::vector<uint32_t> loop_verts, loop_start;
    std::vector<uint8_t> loop_paper;  // per loop vertex: the paper's rule there (the mesh's, fixed)
    std::vector<uint32_t> loop_fan;
    if (!closed_input) {
        std::vector<uint32_t> prev_b(nv, kInvalid);
        bool simple = true;
        for (uint32_t t = 0; t < nt && simple; ++t)
            for (uint32_t k = 0; k < 3; ++k)
                if (adj.tri_neighbors[3 * t + k] == kInvalid) {
                    const uint32_t to = T[3 * t + (k + 1) % 3];
                    simple &= prev_b[to] == kInvalid;
                    prev_b[to] = T[3 * t + k];
                }
        std::vector<uint8_t> seen(nv, 0);
        for (uint32_t v = 0; v < nv && simple; ++v) {
            if (prev_b[v] == kInvalid || seen[v]) continue;
            loop_start.push_back(static_cast<uint32_t>(loop_verts.size()));
            for (uint32_t w = v; w != kInvalid && !seen[w]; w = prev_b[w]) {
                seen[w] = 1;
                loop_verts.push_back(w);
                ordered_fan(input, adj, w, loop_fan);
                loop_paper.push_back(paper_rule_at_boundary(input, adj, w, loop_fan) ? 1 : 0);
            }
        }
        if (!simple) loop_verts.clear(), loop_start.clear(), loop_paper.clear();  // not a clean manifold: no loop check
        loop_start.push_back(static_cast<uint32_t>(loop_verts.size()));
    }
    std::vector<uint32_t> loop_seq, loop_sorted;
    std::vector<uint64_t> loop_edges;  // the edges of loop_tris, a << 32 | b (a < b), one per triangle side
    const std::vector<uint32_t>* loop_tris = nullptr;  // the dual to check the loops against, if any
    // Appends the labels along every loop that would not give a boundary loop of the dual.
    auto check_loops = [&](std::vector<uint32_t>& out) {
        if (loop_tris) {
            loop_edges.clear();
            const auto& D = *loop_tris;
            for (std::size_t i = 0; i < D.size(); i += 3)
                for (uint32_t k = 0; k < 3; ++k) {
                    const uint32_t a = D[i + k], b = D[i + (k + 1) % 3];
                    loop_edges.push_back(uint64_t(std::min(a, b)) << 32 | std::max(a, b));
                }
            std::sort(loop_edges.begin(), loop_edges.end());
        }
        for (std::size_t l = 0; l + 1 < loop_start.size(); ++l) {
            loop_seq.clear();
            for (uint32_t i = loop_start[l]; i < loop_start[l + 1]; ++i) {
                ordered_fan(input, adj, loop_verts[i], loop_fan);
                for (std::size_t j = 0; j < loop_fan.size(); ++j) {
                    if (loop_paper[i] && j != 0 && j + 1 != loop_fan.size()) continue;
                    const uint32_t c = label[loop_fan[j]];
                    if (loop_seq.empty() || loop_seq.back() != c) loop_seq.push_back(c);
                }
            }
            while (loop_seq.size() > 1 && loop_seq.front() == loop_seq.back()) loop_seq.pop_back();
            loop_sorted = loop_seq;
            std::sort(loop_sorted.begin(), loop_sorted.end());
            // On a long loop only the clusters at fault are handed back (dissolving every cluster along
            // it for one repeat took a fifth of dragon_vrip_res4's clusters at N = 300, and merged back
            // they were the output's worst cells): a cluster met twice, the two of a pair whose dual
            // edge is not a boundary edge. A loop met by fewer than three, or at fault and met by at most
            // kShortLoop (a small hole), hands back all of them, so its whole ring is merged back
            // evenly. Measured (min angle / mean min angle / Q avg; Hausdorff unchanged): bunny_zipper
            // -> 300, culprits only 24.96 / 51.27 / .893, with short loops whole 26.28 / 51.67 / .898
            // (every cluster of every bad loop: 22.13 / 51.46 / .895); truck -> 300 38.66 -> 38.97 mean
            // (every cluster: 37.21); dragon_vrip_res4 -> 300 45.32 -> 45.73 (every cluster: 44.04).
            constexpr std::size_t kShortLoop = 8;
            const std::size_t before = out.size();
            if (loop_seq.size() < 3) {
                out.insert(out.end(), loop_sorted.begin(), loop_sorted.end());
            } else {
                for (std::size_t i = 1; i < loop_sorted.size(); ++i)
                    if (loop_sorted[i] == loop_sorted[i - 1]) out.push_back(loop_sorted[i]);
                if (out.size() == before && loop_tris) {
                    // Each pair along the loop must be a boundary edge of the dual (one triangle): where
                    // two clusters along it meet in a second arc as well, the edge has two and the loop
                    // closes; with none, the loop is cut there.
                    for (std::size_t i = 0; i < loop_seq.size(); ++i) {
                        const uint32_t a = loop_seq[i], b = loop_seq[(i + 1) % loop_seq.size()];
                        const uint64_t key = uint64_t(std::min(a, b)) << 32 | std::max(a, b);
                        const auto r = std::equal_range(loop_edges.begin(), loop_edges.end(), key);
                        if (r.second - r.first != 1) out.insert(out.end(), {a, b});
                    }
                }
                if (out.size() > before && loop_seq.size() <= kShortLoop) {
                    out.resize(before);
                    out.insert(out.end(), loop_sorted.begin(), loop_sorted.end());
                }
            }
            std::size_t kept = before;
            for (std::size_t i = before; i < out.size(); ++i)
                if (out[i] < num_labels) out[kept++] = out[i];  // not an unlabelled triangle
            out.resize(kept);
        }
    };
    {
        std::vector<uint32_t> bad_loop_labels;
        check_loops(bad_loop_labels);
        for (uint32_t c : bad_loop_labels) add(c);
    }
    lr.violations = pending.size();
    const uint32_t kMaxRounds = 8;
    // The labels are changed in place: the region's triangles (t << 32 | original label, sorted) are
    // reset at each round, and put back if the repair fails (the caller's fallback starts from them).
    std::vector<uint64_t> region;
    std::vector<uint32_t> atoms, verts, tris, tri_vertex, found, queue, root;
    std::vector<uint8_t> vmark(nv, 0), focus, used;
    auto& tl = label;
    auto is_atom = [&](uint32_t t) { return label[t] < n && dissolve[label[t]]; };
    const uint32_t kMark = kInvalid - 1;
    bool sound = false;
    std::vector<uint32_t> sticky;  // atom triangles that join their atom neighbours (sorted)
    bool pending_rounds_only = false;
    for (uint32_t round = 0; round < kMaxRounds && (!pending.empty() || pending_rounds_only); ++round) {
        pending_rounds_only = false;
        lr.rounds = round + 1;
        std::sort(pending.begin(), pending.end());
        for (uint64_t x : region) label[x >> 32] = static_cast<uint32_t>(x);  // back to the clustering
        for (uint32_t c : pending) {
            queue.assign(1, first_tri[c]);
            label[first_tri[c]] = kMark;
            for (std::size_t q = 0; q < queue.size(); ++q) {
                const uint32_t t = queue[q];
                for (uint32_t k = 0; k < 3; ++k) {
                    const uint32_t u = adj.tri_neighbors[3 * t + k];
                    if (u != kInvalid && label[u] == c) label[u] = kMark, queue.push_back(u);
                }
            }
            for (uint32_t t : queue) {
                label[t] = c;
                region.push_back(uint64_t(t) << 32 | c);
                for (uint32_t k = 0; k < 3; ++k) {
                    const uint32_t v = T[3 * t + k];
                    if (!vmark[v]) vmark[v] = 1, verts.push_back(v);
                }
            }
        }
        lr.clusters_dissolved += pending.size();
        pending.clear();
        std::sort(region.begin(), region.end());
        std::sort(verts.begin(), verts.end());
        // A triangle with two edges on one sound cluster (a notch of its boundary) joins it: alone it
        // would meet that cluster in two edges and, at the far ends of its third edge, in two more points
        // (pieces apart), while the cluster with it stays a disk (the notch's apex becomes interior).
        // Repeated, FIFO in triangle order (deterministic). Longer notches were tried: taking them
        // leaves thinner strands of atoms that fail more (measured on the Dragon).
        queue.clear();
        for (uint64_t x : region) queue.push_back(static_cast<uint32_t>(x >> 32));
        for (std::size_t q = 0; q < queue.size(); ++q) {
            const uint32_t t = queue[q];
            if (!is_atom(t)) continue;
            uint32_t g[3];
            for (uint32_t k = 0; k < 3; ++k) {
                const uint32_t u = adj.tri_neighbors[3 * t + k];
                g[k] = u != kInvalid && !is_atom(u) && tl[u] < n ? tl[u] : kInvalid;
            }
            uint32_t to = kInvalid;
            for (uint32_t k = 0; k < 3 && to == kInvalid; ++k)
                if (g[k] != kInvalid && (g[k] == g[(k + 1) % 3] || g[k] == g[(k + 2) % 3])) to = g[k];
            if (to == kInvalid) continue;
            tl[t] = to;
            for (uint32_t k = 0; k < 3; ++k) {
                const uint32_t u = adj.tri_neighbors[3 * t + k];
                if (u != kInvalid && is_atom(u)) queue.push_back(u);
            }
        }
        atoms.clear();
        for (uint64_t x : region)
            if (is_atom(static_cast<uint32_t>(x >> 32))) atoms.push_back(static_cast<uint32_t>(x >> 32));
        // Atoms numbered from n in triangle order; a sticky one joins its atom neighbours (union-find,
        // smallest index as root).
        const uint32_t na = static_cast<uint32_t>(atoms.size());
        root.resize(na);
        std::iota(root.begin(), root.end(), 0u);
        auto find = [&](uint32_t x) {
            while (root[x] != x) x = root[x] = root[root[x]];
            return x;
        };
        {
            for (uint32_t i = 0; i < na; ++i) {
                const uint32_t t = atoms[i];
                if (!std::binary_search(sticky.begin(), sticky.end(), t)) continue;
                for (uint32_t k = 0; k < 3; ++k) {
                    const uint32_t u = adj.tri_neighbors[3 * t + k];
                    if (u == kInvalid || !is_atom(u)) continue;
                    const uint32_t j = static_cast<uint32_t>(std::lower_bound(atoms.begin(), atoms.end(), u) -
                                                             atoms.begin());
                    // An atom outside this round's region (left by an earlier round) is not joined.
                    if (j == na || atoms[j] != u) continue;
                    const uint32_t a = find(i), b = find(j);
                    if (a != b) root[std::max(a, b)] = std::min(a, b);
                }
            }
        }
        num_labels = n;
        for (uint32_t i = 0; i < na; ++i) {
            const uint32_t r = find(i);
            tl[atoms[i]] = r == i ? num_labels++ : tl[atoms[r]];
        }
        // The dual: the scan's fans away from the region, fresh fans at its vertices. Only the stars of
        // the labels whose fans changed (focus) need checking: every other star is the scan's, which
        // had no defect (each cluster at one was dissolved).
        focus.assign(num_labels, 0);
        tris.clear();
        tri_vertex.clear();
        for (std::size_t i = 0; i < dual_vertex.size(); ++i) {
            if (vmark[dual_vertex[i]]) {
                for (uint32_t k = 0; k < 3; ++k) focus[dual[3 * i + k]] = 1;
                continue;
            }
            tris.insert(tris.end(), &dual[3 * i], &dual[3 * i + 3]);
            tri_vertex.push_back(dual_vertex[i]);
        }
        const std::size_t kept = tris.size();
        dual_fans(input, adj, verts, tl, num_labels, tris, tri_vertex);
        for (std::size_t i = kept; i < tris.size(); ++i) focus[tris[i]] = 1;
        for (uint32_t c = n; c < num_labels; ++c) focus[c] = 1;
        Mesh dm;
        for (std::size_t i = 0; i < tris.size(); i += 3)
            if (focus[tris[i]] | focus[tris[i + 1]] | focus[tris[i + 2]])
                dm.triangles.insert(dm.triangles.end(), &tris[i], &tris[i + 3]);
        dm.positions.assign(3 * std::size_t(num_labels), 0.0f);
        check_dual_mesh(dm, &found, closed_input);
        std::size_t nf = 0;
        for (uint32_t c : found)
            if (focus[c]) found[nf++] = c;
        found.resize(nf);
        // Every live focus label must be used: the dissolved clusters are the only unused labels.
        used.assign(num_labels, 0);
        for (uint32_t c : dm.triangles) used[c] = 1;
        bool atom_unused = false;
        for (uint32_t c = 0; c < num_labels; ++c) {
            if (!focus[c] || used[c]) continue;
            if (c >= n) atom_unused = true;
            else if (!dissolve[c]) found.push_back(c);
        }
        if (found.empty() && !atom_unused) {
            // Locally sound; what the stars cannot show is checked along the input's boundary loops: a
            // loop met by fewer than three clusters (or one cluster twice), or two clusters along it that
            // meet in a second arc too (their dual edge is then inside, not on the loop).
            loop_tris = &tris;
            check_loops(found);
            loop_tris = nullptr;
            std::sort(found.begin(), found.end());
            found.erase(std::unique(found.begin(), found.end()), found.end());
            if (found.empty()) {
                sound = true;
                break;
            }
        }
        for (uint32_t c : found) add(c);
        // A defect among atoms alone (no sound cluster left to dissolve there): its atoms join their atom
        // neighbours next round (coarser atoms there).
        if (pending.empty()) {
            std::vector<uint8_t> bad_atom(num_labels - n, 0);
            for (uint32_t c : found)
                if (c >= n) bad_atom[c - n] = 1;
            for (uint32_t c = n; c < num_labels; ++c)
                if (focus[c] && !used[c]) bad_atom[c - n] = 1;
            const std::size_t before = sticky.size();
            for (uint32_t t : atoms)
                if (bad_atom[tl[t] - n] && !std::binary_search(sticky.begin(), sticky.begin() + before, t))
                    sticky.push_back(t);
            std::sort(sticky.begin(), sticky.end());
            pending_rounds_only = sticky.size() > before;
        }
    }
    // A repair that fails puts the clustering back as it was (the fallback starts from it): only the
    // region's triangles were relabelled. Cheaper than a copy of every label kept for the fallback.
    auto restore = [&] {
        for (uint64_t x : region) label[x >> 32] = static_cast<uint32_t>(x);
    };
    if (!sound) {
        restore();
        return lr;
    }
    // Merge back to n: candidate pairs from the input edges of the atoms.
    std::vector<double> w(num_labels, 0.0);
    std::vector<uint64_t> pairs;
    for (uint32_t c = 0; c < n; ++c) w[c] = 0;
    for (uint32_t t = 0; t < nt; ++t)
        if (tl[t] < num_labels) w[tl[t]] += triangle_area(input, t);  // as triangle_areas, not stored
    for (uint32_t t : atoms) {
        for (uint32_t k = 0; k < 3; ++k) {
            const uint32_t u = adj.tri_neighbors[3 * t + k];
            if (u == kInvalid || tl[u] >= num_labels || tl[u] == tl[t]) continue;
            const uint32_t a = std::min(tl[t], tl[u]), b = std::max(tl[t], tl[u]);
            pairs.push_back(uint64_t(a) << 32 | b);
        }
    }
    std::sort(pairs.begin(), pairs.end());
    pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
    // Where the topology need not be kept, handles lighter than a cluster are closed while merging
    // (the paper's filtering); should that run fail or its dual not keep the promise (checked here, so
    // the fallback is this merge without cuts, not the whole contraction), the merge is run again
    // without (and the result's check is handed to the caller, not done twice).
    DualMerge m;
    if (!preserve && cut_handles) {
        m = merge_dual(tris, num_labels, n, w, pairs, true);
        if (m.ok && m.cuts > 0) {
            Mesh dm;
            dm.triangles = m.triangles;
            dm.positions.assign(3 * std::size_t(n), 0.0f);
            lr.check = check_dual_mesh(dm);
            lr.checked = true;
            if (!meets_promise(lr.check, topo, n, false)) m.ok = false, lr.checked = false;
        }
        lr.handles_cut = m.ok ? m.cuts : 0;
    }
    if (!m.ok) m = merge_dual(tris, num_labels, n, w, std::move(pairs));
    if (!m.ok) {
        restore();
        return lr;
    }
    // Sound clusters keep their ids (merge_dual keeps the lower id of two sound ones, and a sound one
    // over an atom); only if one was renumbered is every triangle relabelled.
    bool identity = true;
    for (uint32_t c = 0; c < n && identity; ++c)
        identity = dissolve[c] || first_tri[c] == kInvalid || m.final_of[c] == c;
    for (uint64_t x : region) {
        const uint32_t t = static_cast<uint32_t>(x >> 32);
        if (label[t] < num_labels) label[t] = m.final_of[label[t]] + num_labels;  // marked as done
        lr.moved += label[t] - num_labels != static_cast<uint32_t>(x) ? 1 : 0;
    }
    if (!identity) {
        for (uint32_t t = 0; t < nt; ++t) {
            if (label[t] >= num_labels) continue;  // unlabelled, or in the region (done)
            const uint32_t f = m.final_of[label[t]];
            lr.moved += f != label[t] ? 1 : 0;
            label[t] = f;
        }
    }
    for (uint64_t x : region) label[x >> 32] -= num_labels;
    lr.triangles = std::move(m.triangles);
    lr.ok = true;
    return lr;
}

bool meets_promise(const DualCheck& c, const InputTopology& in, uint32_t n, bool preserve) {
    return c.clean() && c.vertices == n && topology_kept(c, in, preserve);
}

std::string smallest_n_message(uint64_t n_min, uint32_t n) {
    return "cannot keep the topology with " + std::to_string(n) + " vertices: the smallest N that works is " +
           std::to_string(n_min);
}

}  // namespace

DualResult build_dual(const Mesh& input, const Clustering& clustering, const DualOptions& options) {
    const auto t0 = Clock::now();
    const Adjacency adj = build_adjacency(input);
    const double seconds_adjacency = seconds_since(t0);
    DualResult res = build_dual(input, adj, clustering, options);
    res.stats.seconds_repair += seconds_adjacency;
    return res;
}

DualResult build_dual(const Mesh& input, const Adjacency& adj, const Clustering& clustering,
                      const DualOptions& options) {
    return build_dual(input, adj, clustering.items, clustering.num_clusters, clustering.cluster_of_item, options);
}

DualResult build_dual(const Mesh& input, const Adjacency& adj, ItemKind items, uint32_t n,
                      std::vector<uint32_t> label, const DualOptions& options) {
    const bool tri_items = items == ItemKind::triangles;
    const std::size_t n_items = tri_items ? input.num_triangles() : input.num_vertices();
    if (n == 0) throw JobError("", "the clustering has no clusters");
    if (label.size() != n_items)
        throw JobError("", "the clustering does not match the mesh (" + std::to_string(label.size()) +
                               " labels for " + std::to_string(n_items) + " items)");
    for (std::size_t i = 0; i < n_items; ++i)
        if (label[i] >= n && label[i] != kInvalid)
            throw JobError("", "cluster id out of range",
                           (tri_items ? "triangle " : "vertex ") + std::to_string(i));

    DualResult res;
    DualStats& st = res.stats;
    const auto t_repair = Clock::now();
    // Step 1: one parallel scan builds the paper's dual (6.2) and finds the violations its check cannot
    // see (pinches; with preserve_topology, clusters that are not disks); the input's topology and the
    // triangle areas (sequential passes) alongside.
    InputTopology topo_in;
    std::vector<double> tri_area;
    DualScan scan;
    // The areas serve the placement (6.1) and the repair's weights: without placement, only if a repair
    // runs.
    auto need_areas = [&] {
        if (tri_area.empty() && input.num_triangles() > 0) tri_area = triangle_areas(input);
    };
    tbb::parallel_invoke([&] { topo_in = input_topology(input, adj); },
                         [&] {
                             if (options.place_vertices) need_areas();
                         },
                         [&] {
                             if (tri_items) scan = scan_dual(input, adj, label, n, options.preserve_topology);
                         });
    st.genus_in = topo_in.genus;
    st.components_in = topo_in.components;
    if (options.preserve_topology && n < topo_in.min_vertices)
        throw JobError("", smallest_n_message(topo_in.min_vertices, n));
    std::vector<uint32_t> dual_triangles = std::move(scan.triangles), dual_vertex = std::move(scan.triangle_vertex);
    std::vector<uint8_t> bad_cluster;
    if (tri_items) {
        bad_cluster.assign(n, 0);
        for (uint32_t c : scan.bad) bad_cluster[c] = 1;
    }
    st.seconds_repair = seconds_since(t_repair);

    const auto t_dual = Clock::now();
    double seconds_local = 0;
    Mesh& out = res.mesh;
    // The scan's dual is handed over, not copied: the local repair reads it as out.triangles, which
    // only its result replaces.
    out.triangles = tri_items ? std::move(dual_triangles) : dual_of_vertex_clusters(input, label);
    out.positions.assign(3 * std::size_t(n), 0.0f);
    std::vector<uint32_t> defects;
    const bool closed_input = topo_in.boundary_loops == 0;
    DualCheck chk = check_dual_mesh(out, &defects, closed_input);
    if (tri_items && options.manifold && !meets_promise(chk, topo_in, n, options.preserve_topology)) {
        // Step 2: the local repair, where the violations and the dual's defects are.
        const auto t_local = Clock::now();
        LocalRepair lr = repair_locally(input, adj, label, n, topo_in, options.preserve_topology,
                                        options.cut_small_handles,
                                        bad_cluster, defects, out.triangles, dual_vertex);
        st.repair_rounds = lr.rounds;
        st.violations_found = lr.violations;
        st.clusters_dissolved = lr.clusters_dissolved;
        st.handles_cut = lr.ok ? lr.handles_cut : 0;  // the fallback keeps none of them
        seconds_local = seconds_since(t_local);
        st.seconds_repair += seconds_local;
        if (lr.ok) {
            st.cells_moved = lr.moved;
            out.triangles = std::move(lr.triangles);
            chk = lr.checked ? lr.check : check_dual_mesh(out);
            st.local_fixes = meets_promise(chk, topo_in, n, options.preserve_topology) ? 1 : 0;
        }
    }
    bool from_groups = false;
    std::vector<uint32_t> group;
    if (options.manifold && !meets_promise(chk, topo_in, n, options.preserve_topology)) {
        // Step 3: the construction that is manifold by design (link-condition contraction), from vertex
        // labels.
        // The pipeline drops the edge -> triangle lists the test reads (drop_edge_lists): rebuilt then.
        if (!(adj.et_tris.empty() ? is_oriented_manifold(input, build_adjacency(input))
                                  : is_oriented_manifold(input, adj)))
            throw InputError(
                "",
                "the mesh is not an oriented manifold (clean it first): its coarse mesh cannot be "
                "made manifold");
        const uint32_t nv = adj.num_vertices;
        need_areas();
        // From the clustering as given: a local repair that failed has put its labels back (one whose
        // merged dual missed the promise, rare, leaves its own clustering, as good a start).
        std::vector<uint8_t> first_bad;
        if (tri_items)
            find_violations(input, adj, label, n, !options.preserve_topology, &first_bad, nullptr);
        std::vector<uint32_t> vlabel(nv, kInvalid);
        std::vector<double> vweight(nv, 0.0);
        for (uint32_t v = 0; v < nv; ++v) {
            double best = -1;
            for (uint32_t i = adj.vt_offsets[v]; i < adj.vt_offsets[v + 1]; ++i) {
                const uint32_t t = adj.vt_tris[i];
                vweight[v] += tri_area[t] / 3.0;
                if (tri_items && tri_area[t] > best) {
                    best = tri_area[t];
                    vlabel[v] = label[t];
                }
            }
            // A cluster that is not a disk would contract to a ring: its vertices merge agglomeratively.
            if (tri_items && vlabel[v] < n && !first_bad.empty() && (first_bad[vlabel[v]] & 2))
                vlabel[v] = kInvalid;
            if (!tri_items) vlabel[v] = label[v];
        }
        ContractResult cr = contract_labels(input, adj, vlabel, n, vweight, n);
        if (cr.num_vertices != n) {
            if (cr.num_vertices < n)
                throw JobError("", "N = " + std::to_string(n) + " exceeds the " +
                                       std::to_string(cr.num_vertices) + " vertices of the input");
            throw JobError("", smallest_n_message(cr.num_vertices, n));
        }
        ++st.fallback_fixes;
        out.triangles = std::move(cr.mesh.triangles);
        group = std::move(cr.group);
        from_groups = true;
        chk = check_dual_mesh(out);
        // The contraction keeps the input's topology, so this holds by construction; checked anyway.
        if (!meets_promise(chk, topo_in, n, true))
            throw JobError("", "internal error: the coarse mesh failed its manifold check");
        // The clustering that goes with it.
        if (tri_items) {
            std::vector<uint32_t> count(n, 0);
            for (uint32_t t = 0; t < adj.num_triangles; ++t) {
                uint32_t g = group[input.triangles[3 * t]];
                for (uint32_t i = 0; i < 3; ++i)
                    if (group[input.triangles[3 * t + i]] == label[t]) g = label[t];
                label[t] = g;
                if (g < n) ++count[g];
            }
            for (uint32_t v = 0; v < nv; ++v) {  // a group with no triangle takes one at its vertices
                uint32_t g = group[v];
                if (g >= n || count[g] != 0 || adj.vt_offsets[v] == adj.vt_offsets[v + 1]) continue;
                uint32_t t = adj.vt_tris[adj.vt_offsets[v]];
                if (label[t] < n && count[label[t]] > 1) {
                    --count[label[t]];
                    label[t] = g;
                    ++count[g];
                }
            }
        } else {
            label = group;
        }
    }
    const bool has_boundary = topo_in.boundary_loops > 0;
    // Without place_vertices, every cluster of the dual has items (each vertex of a dual that keeps the
    // promise comes from a fan of its triangles) and the caller places them: nothing to do here.
    if (!options.place_vertices && !from_groups) {
        out.positions.assign(3 * std::size_t(n), 0.0f);
    } else {
        need_areas();
        out.positions = from_groups
                            ? closest_vertex_positions(input, adj, n, &group, nullptr, tri_area, has_boundary)
                            : closest_vertex_positions(input, adj, n, tri_items ? nullptr : &label,
                                                       tri_items ? &label : nullptr, tri_area, has_boundary);
    }
    st.genus_out = chk.genus;
    st.components_out = chk.components;
    if (st.genus_in >= 0 && st.genus_out >= 0 && st.genus_out < st.genus_in)
        st.handles_closed = uint64_t(st.genus_in - st.genus_out);
    st.seconds_dual = seconds_since(t_dual) - seconds_local;
    res.cluster_of_item = std::move(label);
    return res;
}

}  // namespace meshcvd
