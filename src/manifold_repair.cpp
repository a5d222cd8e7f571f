#include "manifold_repair.hpp"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <numeric>

#include "cluster_memory.hpp"

namespace meshcvd {

bool ordered_fan(const Mesh& mesh, const Adjacency& adj, uint32_t v, std::vector<uint32_t>& fan) {
    fan.clear();
    const uint32_t b = adj.vt_offsets[v], e = adj.vt_offsets[v + 1];
    if (b == e) return false;
    const auto& T = mesh.triangles;
    auto corner_of = [&](uint32_t t) { return T[3 * t] == v ? 0u : (T[3 * t + 1] == v ? 1u : 2u); };
    // Clockwise neighbour: across the edge from v to the next corner; counter-clockwise: across the edge
    // from the previous corner to v.
    const uint32_t deg = e - b;
    uint32_t start = adj.vt_tris[b], t = start;
    bool closed = true;
    for (uint32_t i = 0; i < deg; ++i) {
        uint32_t cw = adj.tri_neighbors[3 * t + corner_of(t)];
        if (cw == kInvalid) {
            closed = false;
            break;
        }
        t = cw;
        if (t == start) break;
    }
    start = t;
    for (uint32_t i = 0; i < deg; ++i) {
        fan.push_back(t);
        uint32_t ccw = adj.tri_neighbors[3 * t + (corner_of(t) + 2) % 3];
        if (ccw == kInvalid || ccw == start) break;
        t = ccw;
    }
    return closed;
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
                                std::vector<uint32_t>* unite) {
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
        cluster_sequence(fan, closed, label, seq, runs);
        if (!closed) seq.insert(seq.begin(), omega);  // the cap of the boundary loop, as one more cluster
        sorted = seq;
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
        if (n < 3) continue;
        if (n >= 4) ++vc.wide_corners;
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
            if (dual_triangles && closed && labelled)
                dual_triangles->insert(dual_triangles->end(), k.begin(), k.end());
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

uint64_t repair_clustering(const Mesh& mesh, const Adjacency& adj, std::vector<uint32_t>& label,
                           uint32_t num_clusters, const std::vector<uint32_t>& bad_vertices) {
    std::vector<uint32_t> size(num_clusters, 0);
    for (uint32_t c : label)
        if (c < num_clusters) ++size[c];
    uint64_t moved = 0;
    auto move = [&](uint32_t t, uint32_t to) {
        uint32_t from = label[t];
        if (from == to || to >= num_clusters || (from < num_clusters && size[from] <= 1)) return;
        if (from < num_clusters) --size[from];
        ++size[to];
        label[t] = to;
        ++moved;
    };
    std::vector<uint32_t> fan, seq, runs, count;
    for (uint32_t v : bad_vertices) {
        const bool closed = ordered_fan(mesh, adj, v, fan);
        cluster_sequence(fan, closed, label, seq, runs);
        const std::size_t n = fan.size(), m = seq.size();
        if (m < 2) continue;
        auto run_end = [&](std::size_t r) { return r + 1 < m ? runs[r + 1] : (closed ? runs[0] + n : n); };
        // Pinch: a cluster with several runs keeps its longest.
        bool pinched = false;
        for (std::size_t r = 0; r < m; ++r) {
            uint32_t c = seq[r];
            std::size_t best = r, best_len = 0, nruns = 0;
            for (std::size_t q = 0; q < m; ++q) {
                if (seq[q] != c) continue;
                ++nruns;
                std::size_t len = run_end(q) - runs[q];
                if (len > best_len) {
                    best_len = len;
                    best = q;
                }
            }
            if (nruns < 2 || best != r) continue;
            pinched = true;
            for (std::size_t q = 0; q < m; ++q) {
                if (seq[q] != c || q == best) continue;
                uint32_t to = q > 0 ? seq[q - 1] : (closed ? seq[m - 1] : seq[1]);
                for (std::size_t i = runs[q]; i < run_end(q); ++i) move(fan[i % n], to);
            }
        }
        if (pinched) continue;
        // Other bad corner: the majority of its fan takes it.
        uint32_t best = kInvalid, best_count = 0;
        for (std::size_t r = 0; r < m; ++r) {
            uint32_t c = seq[r], k = 0;
            for (uint32_t t : fan) k += label[t] == c ? 1 : 0;
            if (k > best_count || (k == best_count && c < best)) {
                best_count = k;
                best = c;
            }
        }
        for (uint32_t t : fan) move(t, best);
    }
    return moved;
}

uint64_t split_bad_regions(const Mesh& mesh, const Adjacency& adj, const std::vector<double>& tri_area,
                           std::vector<uint32_t>& label, uint32_t num_clusters,
                           const std::vector<uint8_t>& bad_cluster, const std::vector<uint32_t>& unite) {
    if (unite.empty()) return 0;
    const uint32_t nt = adj.num_triangles;
    const auto& P = mesh.positions;
    const auto& T = mesh.triangles;
    // (c, c): c is not a disk and is cut in three; (c, N): c is dissolved into its neighbours.
    std::vector<uint8_t> to_split(num_clusters, 0), to_dissolve(num_clusters, 0);
    for (std::size_t i = 0; i + 1 < unite.size(); i += 2) {
        if (unite[i] >= num_clusters) continue;
        if (unite[i + 1] == unite[i])
            to_split[unite[i]] = 1;
        else
            to_dissolve[unite[i]] = 1;
    }
    std::vector<uint32_t> tri_count(num_clusters, 0);
    for (uint32_t t = 0; t < nt; ++t)
        if (label[t] < num_clusters) ++tri_count[label[t]];
    std::vector<uint32_t> region_of(num_clusters, kInvalid), freed_by_dissolve;
    std::vector<std::vector<uint32_t>> labels_of;
    for (uint32_t c = 0; c < num_clusters; ++c) {
        if (to_split[c]) {
            region_of[c] = static_cast<uint32_t>(labels_of.size());
            labels_of.push_back({c});
        } else if (to_dissolve[c] && tri_count[c] > 0) {
            freed_by_dissolve.push_back(c);
        }
    }
    std::vector<uint8_t> in_region(num_clusters, 0);
    for (uint32_t c = 0; c < num_clusters; ++c) in_region[c] = to_split[c] | to_dissolve[c];
    std::size_t need = 2 * labels_of.size();
    std::size_t f = 0;
    for (auto& l : labels_of)
        while (l.size() < 3 && f < freed_by_dissolve.size()) l.push_back(freed_by_dissolve[f++]);
    if (f < freed_by_dissolve.size()) {
        // More labels freed than needed: halve the largest sound clusters (a disk cut once gives two disks).
        std::vector<uint32_t> order;
        for (uint32_t c = 0; c < num_clusters; ++c)
            if (!bad_cluster[c] && !in_region[c]) order.push_back(c);
        std::sort(order.begin(), order.end(), [&](uint32_t x, uint32_t y) {
            return tri_count[x] != tri_count[y] ? tri_count[x] > tri_count[y] : x < y;
        });
        for (std::size_t i = 0; i < order.size() && f < freed_by_dissolve.size(); ++i) {
            region_of[order[i]] = static_cast<uint32_t>(labels_of.size());
            labels_of.push_back({order[i], freed_by_dissolve[f++]});
            in_region[order[i]] = 1;
        }
    }
    need = 0;
    for (auto& l : labels_of) need += l.size() < 3 && to_split[l[0]] ? 3 - l.size() : 0;
    const std::size_t nreg = labels_of.size();

    auto centroid = [&](uint32_t t, double out[3]) {
        for (int k = 0; k < 3; ++k)
            out[k] = (double(P[3 * T[3 * t] + k]) + P[3 * T[3 * t + 1] + k] + P[3 * T[3 * t + 2] + k]) / 3.0;
    };
    std::vector<double> area(num_clusters, 0.0), mom(10 * nreg, 0.0);
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t c = label[t];
        if (c >= num_clusters) continue;
        const double w = tri_area[t] + 1e-300;
        area[c] += w;
        if (region_of[c] == kInvalid) continue;
        double p[3];
        centroid(t, p);
        double* m = &mom[10 * std::size_t(region_of[c])];
        m[0] += w;
        for (int k = 0; k < 3; ++k) m[1 + k] += w * p[k];
        m[4] += w * p[0] * p[0], m[5] += w * p[0] * p[1], m[6] += w * p[0] * p[2];
        m[7] += w * p[1] * p[1], m[8] += w * p[1] * p[2], m[9] += w * p[2] * p[2];
    }
    // Labels for regions of fewer than three clusters: merge the lightest sound cluster into its lightest
    // sound neighbour (two disks sharing one arc make a disk), so N stays.
    std::vector<uint32_t> remap(num_clusters);
    std::iota(remap.begin(), remap.end(), 0u);
    if (need > 0) {
        std::vector<uint64_t> pairs;
        for (uint32_t t = 0; t < nt; ++t) {
            for (uint32_t i = 0; i < 3; ++i) {
                const uint32_t u = adj.tri_neighbors[3 * t + i];
                if (u == kInvalid || label[u] == label[t] || label[t] >= num_clusters ||
                    label[u] >= num_clusters)
                    continue;
                pairs.push_back((uint64_t(label[t]) << 32) | label[u]);
            }
        }
        std::sort(pairs.begin(), pairs.end());
        pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
        std::vector<uint32_t> order(num_clusters);
        std::iota(order.begin(), order.end(), 0u);
        std::sort(order.begin(), order.end(),
                  [&](uint32_t a, uint32_t b) { return area[a] != area[b] ? area[a] < area[b] : a < b; });
        std::vector<uint8_t> used(num_clusters, 0);
        std::vector<uint32_t> freed;
        for (uint32_t a : order) {
            if (freed.size() == need) break;
            if (bad_cluster[a] || in_region[a] || used[a]) continue;
            auto it = std::lower_bound(pairs.begin(), pairs.end(), uint64_t(a) << 32);
            uint32_t best = kInvalid;
            for (; it != pairs.end() && (*it >> 32) == a; ++it) {
                const uint32_t b = static_cast<uint32_t>(*it);
                if (bad_cluster[b] || in_region[b] || used[b]) continue;
                if (best == kInvalid || area[b] < area[best]) best = b;
            }
            if (best == kInvalid) continue;
            used[a] = used[best] = 1;
            remap[a] = best;
            freed.push_back(a);
        }
        std::size_t g = 0;
        for (auto& l : labels_of)
            while (to_split[l[0]] && l.size() < 3 && g < freed.size()) l.push_back(freed[g++]);
    }
    // Each region is cut into as many sectors of equal area as it has labels, around the axis of least
    // spread (the normal of a ring): consecutive sectors meet along one arc, a ring cut in three or more
    // gives disks (a cut in two would give two pieces meeting twice).
    std::vector<double> frame(9 * nreg, 0.0);
    for (std::size_t g = 0; g < nreg; ++g) {
        const double* m = &mom[10 * g];
        double mu[3] = {m[1] / m[0], m[2] / m[0], m[3] / m[0]};
        double C[3][3] = {
            {m[4] / m[0] - mu[0] * mu[0], m[5] / m[0] - mu[0] * mu[1], m[6] / m[0] - mu[0] * mu[2]},
            {0, m[7] / m[0] - mu[1] * mu[1], m[8] / m[0] - mu[1] * mu[2]},
            {0, 0, m[9] / m[0] - mu[2] * mu[2]}};
        C[1][0] = C[0][1], C[2][0] = C[0][2], C[2][1] = C[1][2];
        double axes[2][3] = {{1.0, 0.7, 0.3}, {-0.3, 1.0, 0.5}};
        for (int a = 0; a < 2; ++a) {
            double* v = axes[a];
            for (int it = 0; it < 40; ++it) {
                double w[3];
                for (int r = 0; r < 3; ++r) w[r] = C[r][0] * v[0] + C[r][1] * v[1] + C[r][2] * v[2];
                if (a == 1) {
                    const double d = w[0] * axes[0][0] + w[1] * axes[0][1] + w[2] * axes[0][2];
                    for (int r = 0; r < 3; ++r) w[r] -= d * axes[0][r];
                }
                const double len = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
                if (!(len > 0)) break;
                for (int r = 0; r < 3; ++r) v[r] = w[r] / len;
            }
        }
        double* fr = &frame[9 * g];
        for (int r = 0; r < 3; ++r) fr[r] = mu[r], fr[3 + r] = axes[0][r], fr[6 + r] = axes[1][r];
    }
    struct Item {
        uint32_t region;
        double angle;
        uint32_t t;
    };
    std::vector<Item> items;
    std::vector<double> region_area(nreg, 0.0);
    uint64_t moved = 0;
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t c = label[t];
        if (c >= num_clusters) continue;
        if (region_of[c] == kInvalid) {
            const uint32_t to = to_dissolve[c] ? kInvalid : remap[c];
            if (to != c) {
                label[t] = to;
                ++moved;
            }
            continue;
        }
        const uint32_t g = region_of[c];
        double p[3], x = 0, y = 0;
        centroid(t, p);
        const double* fr = &frame[9 * std::size_t(g)];
        for (int r = 0; r < 3; ++r) {
            x += (p[r] - fr[r]) * fr[3 + r];
            y += (p[r] - fr[r]) * fr[6 + r];
        }
        items.push_back({g, std::atan2(y, x), t});
        region_area[g] += tri_area[t];
    }
    std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
        return a.region != b.region ? a.region < b.region
                                    : (a.angle != b.angle ? a.angle < b.angle : a.t < b.t);
    });
    double acc = 0;
    for (std::size_t i = 0; i < items.size(); ++i) {
        if (i == 0 || items[i].region != items[i - 1].region) acc = 0;
        const uint32_t g = items[i].region, t = items[i].t;
        const auto& l = labels_of[g];
        const double share = region_area[g] > 0 ? acc / region_area[g] : 0.0;
        const uint32_t sector = std::min<uint32_t>(static_cast<uint32_t>(l.size()) - 1,
                                                   static_cast<uint32_t>(share * double(l.size())));
        acc += tri_area[t];
        if (label[t] != l[sector]) {
            label[t] = l[sector];
            ++moved;
        }
    }
    return moved;
}

void restore_connected(const Adjacency& adj, const std::vector<double>& tri_area,
                       std::vector<uint32_t>& label, uint32_t num_clusters) {
    const uint32_t nt = adj.num_triangles;
    // Pieces of each cluster over triangle neighbours; the heaviest piece keeps the label.
    std::vector<uint32_t> piece, stack;
    huge_assign(piece, nt, kInvalid);
    std::vector<double> piece_w;
    std::vector<uint32_t> piece_label;
    for (uint32_t s = 0; s < nt; ++s) {
        if (piece[s] != kInvalid || label[s] >= num_clusters) continue;
        uint32_t p = static_cast<uint32_t>(piece_w.size());
        piece_w.push_back(0);
        piece_label.push_back(label[s]);
        piece[s] = p;
        stack.assign(1, s);
        while (!stack.empty()) {
            uint32_t t = stack.back();
            stack.pop_back();
            piece_w[p] += tri_area[t];
            for (uint32_t i = 0; i < 3; ++i) {
                uint32_t u = adj.tri_neighbors[3 * t + i];
                if (u != kInvalid && piece[u] == kInvalid && label[u] == label[s]) {
                    piece[u] = p;
                    stack.push_back(u);
                }
            }
        }
    }
    std::vector<uint32_t> keep(num_clusters, kInvalid);
    for (uint32_t p = 0; p < piece_w.size(); ++p) {
        uint32_t c = piece_label[p];
        if (keep[c] == kInvalid || piece_w[p] > piece_w[keep[c]]) keep[c] = p;
    }
    std::vector<uint32_t> queue;
    for (uint32_t t = 0; t < nt; ++t) {
        if (label[t] < num_clusters && keep[label[t]] != piece[t]) label[t] = kInvalid;
    }
    // Regrow the freed triangles from their labelled neighbours, breadth first (deterministic).
    for (uint32_t t = 0; t < nt; ++t)
        if (label[t] != kInvalid) queue.push_back(t);
    for (std::size_t q = 0; q < queue.size(); ++q) {
        uint32_t t = queue[q];
        for (uint32_t i = 0; i < 3; ++i) {
            uint32_t u = adj.tri_neighbors[3 * t + i];
            if (u != kInvalid && label[u] == kInvalid) {
                label[u] = label[t];
                queue.push_back(u);
            }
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

    uint32_t count() const { return count_; }
    uint32_t num_triangles() const { return nt_; }
    bool tri_alive(uint32_t t) const { return tri_alive_[t] != 0; }
    uint32_t corner(uint32_t h) const { return corner_[h]; }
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

}  // namespace meshcvd
