// The ACVD clustering (Valette & Chassery 2004, sections 5.2 to 5.5): energy minimization over boundary
// edges, null-cluster initialization, connectivity, and the public cluster() built on them.

#include "clustering.hpp"
#include "cluster_memory.hpp"

#include <algorithm>
#include <cassert>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <string>

#include "meshcvd/error.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

namespace meshcvd {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// splitmix64: a fixed, portable generator (std distributions differ between standard libraries).
struct Rng {
    uint64_t s;
    uint64_t next() {
        uint64_t z = (s += 0x9e3779b97f4a7c15ull);
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
        return z ^ (z >> 31);
    }
    uint64_t below(uint64_t n) {
        return static_cast<uint64_t>((static_cast<unsigned __int128>(next()) * n) >> 64);
    }
    double unit() { return double(next() >> 11) * (1.0 / 9007199254740992.0); }
};

// Per-cluster sums of 5.3, struct of arrays: SRho (s), SGamma (gx, gy, gz), the item count (to refuse
// emptying), and the centroid SGamma / SRho kept next to SRho (one cache line per cluster for the
// eq. 10 test, which runs far more often than a move).
struct Sums {
    struct Centre {
        double x, y, z, s;
    };
    std::vector<double> gx, gy, gz;
    std::vector<Centre> centre;
    std::vector<uint32_t> count;

    void init(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters) {
        gx.assign(num_clusters, 0.0);
        gy.assign(num_clusters, 0.0);
        gz.assign(num_clusters, 0.0);
        centre.assign(num_clusters, Centre{0, 0, 0, 0});
        count.assign(num_clusters, 0);
        for (uint32_t i = 0; i < g.num_items(); ++i) {
            const uint32_t k = labels[i];
            if (k == kInvalid) continue;
            const double w = g.weight[i];
            const double* p = &g.point[3ull * i];
            centre[k].s += w;
            gx[k] += w * p[0];
            gy[k] += w * p[1];
            gz[k] += w * p[2];
            ++count[k];
        }
        for (uint32_t k = 0; k < num_clusters; ++k) update(k);
    }
    void update(uint32_t k) {
        Centre& c = centre[k];
        const double inv = c.s > 0 ? 1.0 / c.s : 0.0;
        c.x = gx[k] * inv;
        c.y = gy[k] * inv;
        c.z = gz[k] * inv;
    }
    void add(const ItemGraph& g, uint32_t i, uint32_t k) {
        const double w = g.weight[i];
        const double* p = &g.point[3ull * i];
        centre[k].s += w;
        gx[k] += w * p[0];
        gy[k] += w * p[1];
        gz[k] += w * p[2];
        ++count[k];
        update(k);
    }
    void remove(const ItemGraph& g, uint32_t i, uint32_t k) {
        assert(count[k] > 0);
        if (--count[k] == 0) {  // exact zero: no drift left behind in an empty cluster
            centre[k] = Centre{0, 0, 0, 0};
            gx[k] = gy[k] = gz[k] = 0.0;
            return;
        }
        const double w = g.weight[i];
        const double* p = &g.point[3ull * i];
        centre[k].s -= w;
        gx[k] -= w * p[0];
        gy[k] -= w * p[1];
        gz[k] -= w * p[2];
        update(k);
    }
    // Change of F (eq. 7) when item i joins cluster k, resp. leaves cluster k. This is eq. 10's
    // difference of -|SGamma|^2 / SRho terms, written around the centroid so that it does not cancel
    // catastrophically when the mesh lies far from the origin.
    double join_cost(const ItemGraph& g, uint32_t i, uint32_t k) const {
        const double w = g.weight[i];
        const Centre& c = centre[k];
        const double* p = &g.point[3ull * i];
        const double dx = p[0] - c.x, dy = p[1] - c.y, dz = p[2] - c.z;
        return w * c.s / (c.s + w) * (dx * dx + dy * dy + dz * dz);
    }
    double leave_gain(const ItemGraph& g, uint32_t i, uint32_t k) const {
        const double w = g.weight[i];
        const Centre& c = centre[k];
        const double rest = c.s - w;
        if (count[k] <= 1 || rest <= 0) return 0.0;
        const double* p = &g.point[3ull * i];
        const double dx = p[0] - c.x, dy = p[1] - c.y, dz = p[2] - c.z;
        return w * c.s / rest * (dx * dx + dy * dy + dz * dz);
    }
};

// Labels are read with relaxed atomic loads where other parts of minimize() may be writing them (see
// there): the value read never matters, only whether it is one of the reader's own clusters.
inline uint32_t label_at(const std::vector<uint32_t>& labels, uint32_t i) {
    return __atomic_load_n(labels.data() + i, __ATOMIC_RELAXED);
}

// Around corner v of triangle t, walks from the triangle across t's edge e (ending at v) to the one
// across edge e+1 (starting at v), away from t. True if every triangle passed is in cluster k.
bool fan_in_cluster(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t t, int e, uint32_t k) {
    const uint32_t* T = g.corners;
    const uint32_t a = g.across[3 * t + e], b = g.across[3 * t + (e + 1) % 3];
    uint32_t s = T[3 * t + e], v = T[3 * t + (e + 1) % 3], cur = a;
    for (int step = 0; step < 64; ++step) {
        const uint32_t* c = T + 3 * cur;
        uint32_t o = kInvalid, nxt = kInvalid;
        for (int q = 0; q < 3; ++q)
            if (c[q] != v && c[q] != s) o = c[q];
        if (o == kInvalid) return false;
        for (int q = 0; q < 3; ++q) {
            const uint32_t x = c[q], y = c[(q + 1) % 3];
            if ((x == v && y == o) || (x == o && y == v)) nxt = g.across[3 * cur + q];
        }
        if (nxt == b) return true;
        if (nxt == kInvalid || nxt == t || label_at(labels, nxt) != k) return false;
        s = o;
        cur = nxt;
    }
    return false;
}

// Local connectivity test (5.5, as ACVD): item i may leave cluster k only if its neighbours in k lie in
// one run of k-items around its ring, so k stays connected without it. Conservative: it may refuse a
// move that would in fact keep k connected, never the reverse.
bool can_leave(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t i, uint32_t k) {
    uint32_t same = 0;
    for (uint32_t a = g.nbr_offsets[i]; a < g.nbr_offsets[i + 1]; ++a)
        same += label_at(labels, g.nbrs[a]) == k;
    if (same <= 1) return true;  // a leaf (or isolated in k: then k holds other pieces anyway)
    if (g.kind == ItemKind::triangles) {
        // The k-neighbours (across t's edges) must stay linked through k around the shared corners:
        // with two of them, around their common corner; with three, around two of the corners.
        if (!g.corners || !g.across) return false;
        bool in[3];
        for (int e = 0; e < 3; ++e)
            in[e] = g.across[3 * i + e] != kInvalid && label_at(labels, g.across[3 * i + e]) == k;
        uint32_t linked = 0;
        for (int e = 0; e < 3; ++e)
            if (in[e] && in[(e + 1) % 3] && fan_in_cluster(g, labels, i, e, k)) {
                if (same == 2) return true;
                if (++linked == 2) return true;
            }
        return false;
    }
    if (g.ring_offsets.empty()) return false;
    const uint32_t b = g.ring_offsets[i], e = g.ring_offsets[i + 1], len = e - b;
    if (len == 0) return false;
    const uint32_t* r = g.ring.data() + b;
    auto in_k = [&](uint32_t x) {
        return x != kInvalid && label_at(labels, x & ~ItemGraph::kRingNeighbour) == k;
    };
    uint32_t s = len;
    for (uint32_t q = 0; q < len; ++q)
        if (!in_k(r[q])) {
            s = q;
            break;
        }
    if (s == len) return true;  // the whole closed ring is in k
    uint32_t runs = 0, seen = 0;
    bool run_has = false, in_run = false;
    for (uint32_t q = 1; q <= len; ++q) {
        const uint32_t x = r[(s + q) % len];
        if (in_k(x)) {
            in_run = true;
            if (x & ItemGraph::kRingNeighbour) {
                run_has = true;
                ++seen;
            }
        } else {
            if (in_run && run_has) ++runs;
            in_run = run_has = false;
        }
    }
    // seen < same: a neighbour in k is missing from the ring (tangled star): refuse.
    return runs <= 1 && seen >= same;
}

}  // namespace

namespace {

double item_distance(const ItemGraph& g, uint32_t a, uint32_t b) {
    const double* p = &g.point[3ull * a];
    const double* q = &g.point[3ull * b];
    return std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                     (p[2] - q[2]) * (p[2] - q[2]));
}

// Gives every null item reachable from a cluster (and not frozen) to the nearest cluster along the item
// graph (shortest path over centroid-to-centroid distances, ties to the lower label). Returns the number
// of items given. Frontier-based Bellman-Ford with an atomic minimum on (distance, label) packed in 64
// bits: the fixpoint is unique, so the result depends on neither the order nor the thread count, and
// each item's label is that of a closer neighbour on its path, so every cluster stays connected.
uint64_t grow_null(const ItemGraph& g, std::vector<uint32_t>& labels, const uint8_t* frozen, int threads) {
    const uint32_t n = g.num_items();
    constexpr uint64_t kNone = ~0ull;
    std::vector<uint64_t> key;  // float distance bits (non-negative: they order as integers), label
    huge_assign(key, n, kNone);
    std::vector<uint8_t> queued;
    huge_assign(queued, n, uint8_t(0));
    std::vector<uint32_t> frontier;
    for (uint32_t i = 0; i < n; ++i) {
        if (labels[i] == kInvalid) continue;
        key[i] = labels[i];  // distance 0
        for (uint32_t a = g.nbr_offsets[i]; a < g.nbr_offsets[i + 1]; ++a)
            if (labels[g.nbrs[a]] == kInvalid) {
                frontier.push_back(i);
                break;
            }
    }
    auto relax = [&](uint32_t x, std::vector<uint32_t>& out) {
        __atomic_store_n(&queued[x], uint8_t(0), __ATOMIC_RELAXED);
        const uint64_t kx = __atomic_load_n(&key[x], __ATOMIC_RELAXED);
        float dx;
        const uint32_t bits = static_cast<uint32_t>(kx >> 32);
        std::memcpy(&dx, &bits, 4);
        for (uint32_t a = g.nbr_offsets[x]; a < g.nbr_offsets[x + 1]; ++a) {
            const uint32_t y = g.nbrs[a];
            if (labels[y] != kInvalid || (frozen && frozen[y])) continue;  // labels: only seeds so far
            const float d = static_cast<float>(double(dx) + item_distance(g, x, y));
            uint32_t db;
            std::memcpy(&db, &d, 4);
            const uint64_t cand = (uint64_t(db) << 32) | (kx & 0xffffffffu);
            uint64_t cur = __atomic_load_n(&key[y], __ATOMIC_RELAXED);
            bool improved = false;
            while (cand < cur) {
                if (__atomic_compare_exchange_n(&key[y], &cur, cand, true, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
                    improved = true;
                    break;
                }
            }
            if (improved && !__atomic_exchange_n(&queued[y], uint8_t(1), __ATOMIC_RELAXED)) out.push_back(y);
        }
    };
    constexpr uint32_t kChunk = 4096;
    std::vector<std::vector<uint32_t>> outs;
    std::vector<uint32_t> next;
    tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
    while (!frontier.empty()) {
        next.clear();
        if (frontier.size() <= kChunk) {
            for (uint32_t x : frontier) relax(x, next);
        } else {
            const size_t chunks = (frontier.size() + kChunk - 1) / kChunk;
            outs.resize(chunks);
            arena.execute([&] {
                tbb::parallel_for(
                    tbb::blocked_range<size_t>(0, chunks, 1),
                    [&](const tbb::blocked_range<size_t>& r) {
                        for (size_t c = r.begin(); c < r.end(); ++c) {
                            outs[c].clear();
                            const size_t e = std::min(frontier.size(), (c + 1) * kChunk);
                            for (size_t q = c * kChunk; q < e; ++q) relax(frontier[q], outs[c]);
                        }
                    },
                    tbb::simple_partitioner());
            });
            for (size_t c = 0; c < chunks; ++c) next.insert(next.end(), outs[c].begin(), outs[c].end());
        }
        frontier.swap(next);
    }
    uint64_t given = 0;
    for (uint32_t i = 0; i < n; ++i)
        if (labels[i] == kInvalid && key[i] != kNone) {
            labels[i] = static_cast<uint32_t>(key[i]);
            ++given;
        }
    return given;
}

}  // namespace

MinimizeResult minimize(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters,
                        const MinimizeOptions& opt) {
    MinimizeResult res;
    const uint32_t n = g.num_items();
    assert(labels.size() == n);
    const uint8_t* frozen = opt.frozen && !opt.frozen->empty() ? opt.frozen->data() : nullptr;
    auto movable = [&](uint32_t i) { return !frozen || !frozen[i]; };

    // 5.4: items of the null cluster are given to a neighbour's cluster without an energy test. Done
    // first, from all clusters at once by distance travelled over the surface (shortest paths), so
    // every cluster grows at the same geometric pace whatever the local triangle size: the start is a
    // geodesic Voronoi diagram of the seeds, not a flood in item order or in hops.
    {
        uint32_t nulls = 0;
        for (uint32_t i = 0; i < n; ++i) nulls += labels[i] == kInvalid;
        if (nulls > 0) res.moves += grow_null(g, labels, frozen, opt.threads);
    }

    Sums sums;
    sums.init(g, labels, num_clusters);

    // Passes over boundary edges (5.3), as ACVD's FIFO with an end-of-pass marker: a pass visits the
    // flagged items, each once, in ascending order (memory locality; bitmaps, so flagging twice is
    // free and the order is fixed). An edge is tested only if one of its clusters changed since the
    // previous pass (ACVD's rule). Items still on a boundary, moved items and their neighbours are
    // flagged for the next pass; items after the current one are also visited in this pass
    // (Gauss-Seidel), so a boundary can travel more than one item per pass.
    //
    // Deterministic parallelism: clusters are cut into kParts fixed parts by label (labels follow a
    // Morton order of the seeds, so a part is a patch of surface). Phase A handles the edges between
    // two clusters of the same part, all parts at once: a part only moves its own items between its
    // own clusters, and what it reads of other parts (is this label mine? which part is it in?) never
    // changes during phase A. Phase B then handles the edges between parts, serially, in item order.
    // The outcome depends on neither the thread count nor the scheduling.
    //
    // Stop: a pass that moves at most n/1000 items (ACVD's early stop), or that lowers F by less than
    // 1e-4 of F (the tail of slow drift: measured on 1M-triangle tori and spheres, the F still to gain
    // is then below 0.06 %, for twice the passes), or max_passes.
    constexpr uint32_t kParts = 8;
    const uint64_t tolerance = n / 1000;
    constexpr double rel_tolerance = 1e-4;
    double f = energy(g, labels, num_clusters);
    const uint32_t words = (n + 63) / 64;
    std::vector<uint8_t> part_table(num_clusters);
    for (uint32_t k = 0; k < num_clusters; ++k)
        part_table[k] = static_cast<uint8_t>(uint64_t(k) * kParts / num_clusters);
    const uint8_t* part_tab = part_table.data();
    auto part_of = [part_tab](uint32_t k) { return uint32_t(part_tab[k]); };
    uint32_t* L = labels.data();
    auto load = [&](uint32_t i) { return __atomic_load_n(L + i, __ATOMIC_RELAXED); };
    // cur: to visit this pass; own: flagged by the part itself; foreign: flagged by other parts.
    std::vector<uint64_t> cur(size_t(kParts) * words, 0), own(size_t(kParts) * words, 0),
        foreign(size_t(kParts) * words, 0);
    for (uint32_t i = 0; i < n; ++i)
        if (L[i] != kInvalid) cur[size_t(part_of(L[i])) * words + (i >> 6)] |= 1ull << (i & 63);
    std::vector<uint8_t> changed_prev(num_clusters, 1), changed_now(num_clusters, 0);
    std::vector<uint32_t> prev_list;
    struct PartState {
        std::vector<uint32_t> changed, iface;
        uint64_t moves = 0;
        double gain = 0;  // F lost by this part's moves in this pass
    };
    std::vector<PartState> parts(kParts + 1);  // the last one is phase B's

    // Tests the edges of item i (in part p, or, with p == kParts, only its edges between parts).
    auto visit = [&](uint32_t p, uint32_t i, uint32_t at, bool phase_b) {
        PartState& ps = parts[p];
        uint64_t* my_cur = phase_b ? nullptr : &cur[size_t(p) * words];
        auto enqueue = [&](uint32_t x) {
            const uint32_t lx = load(x);
            if (lx == kInvalid) return;
            const uint32_t q = part_of(lx);
            const uint64_t bit = 1ull << (x & 63);
            if (q == p) {
                own[size_t(q) * words + (x >> 6)] |= bit;
                if (my_cur && x > at) my_cur[x >> 6] |= bit;
            } else if (phase_b) {
                own[size_t(q) * words + (x >> 6)] |= bit;
            } else {
                __atomic_fetch_or(&foreign[size_t(q) * words + (x >> 6)], bit, __ATOMIC_RELAXED);
            }
        };
        auto mark = [&](uint32_t k) {
            if (!changed_now[k]) {
                changed_now[k] = 1;
                ps.changed.push_back(k);
            }
        };
        bool boundary = false, iface = false;
        for (uint32_t a = g.nbr_offsets[i]; a < g.nbr_offsets[i + 1]; ++a) {
            const uint32_t j = g.nbrs[a];
            const uint32_t li = load(i), lj = load(j);
            if (li == lj || li == kInvalid || lj == kInvalid) continue;
            boundary = true;
            if ((part_of(li) != part_of(lj)) != phase_b) {
                iface = true;
                continue;
            }
            if (!(changed_prev[li] | changed_prev[lj] | changed_now[li] | changed_now[lj])) continue;
            // 5.2: F_init vs F_1 (j joins li) vs F_2 (i joins lj), compared as changes of F.
            double d1 = 0, d2 = 0, s1 = 0, s2 = 0;
            const bool m1 = movable(j) && sums.count[lj] > 1, m2 = movable(i) && sums.count[li] > 1;
            if (m1) {
                const double c = sums.join_cost(g, j, li), r = sums.leave_gain(g, j, lj);
                d1 = c - r;
                s1 = c + r;
            }
            if (m2) {
                const double c = sums.join_cost(g, i, lj), r = sums.leave_gain(g, i, li);
                d2 = c - r;
                s2 = c + r;
            }
            // A move must lower F by more than rounding, or two items could trade places forever.
            const bool ok1 = m1 && d1 < -1e-12 * s1;
            const bool ok2 = m2 && d2 < -1e-12 * s2;
            if (!ok1 && !ok2) continue;
            const bool first1 = ok1 && (!ok2 || d1 <= d2);
            for (int attempt = 0; attempt < 2; ++attempt) {
                const bool try1 = attempt == 0 ? first1 : !first1;
                if (try1 ? !ok1 : !ok2) continue;
                const uint32_t x = try1 ? j : i, from = try1 ? lj : li, to = try1 ? li : lj;
                if (opt.keep_connected && !can_leave(g, labels, x, from)) continue;
                sums.remove(g, x, from);
                sums.add(g, x, to);
                mark(from);
                mark(to);
                __atomic_store_n(L + x, to, __ATOMIC_RELAXED);
                enqueue(x);
                for (uint32_t b = g.nbr_offsets[x]; b < g.nbr_offsets[x + 1]; ++b) enqueue(g.nbrs[b]);
                ++ps.moves;
                ps.gain -= try1 ? d1 : d2;
                break;
            }
        }
        if (boundary) enqueue(i);
        if (iface && !phase_b) ps.iface.push_back(i);
    };
    auto run_part = [&](uint32_t p) {
        uint64_t* bits_of = &cur[size_t(p) * words];
        for (uint32_t w = 0; w < words; ++w) {
            for (;;) {
                const uint64_t bits = bits_of[w];
                if (!bits) break;
                const uint32_t i = w * 64 + static_cast<uint32_t>(__builtin_ctzll(bits));
                bits_of[w] = bits & (bits - 1);
                const uint32_t li = load(i);
                // Moved to another part by phase B since it was flagged: that part has it too.
                if (li == kInvalid || part_of(li) != p) continue;
                visit(p, i, i, false);
            }
        }
    };

    tbb::task_arena arena(opt.threads > 0 ? opt.threads : tbb::task_arena::automatic);
    for (uint32_t pass = 1; pass <= opt.max_passes; ++pass) {
        for (PartState& ps : parts) {
            ps.moves = 0;
            ps.gain = 0;
            ps.iface.clear();
        }
        arena.execute([&] {
            tbb::parallel_for(
                tbb::blocked_range<uint32_t>(0, kParts, 1),
                [&](const tbb::blocked_range<uint32_t>& r) {
                    for (uint32_t p = r.begin(); p < r.end(); ++p) run_part(p);
                },
                tbb::simple_partitioner());
        });
        // Phase B: edges between parts, in ascending item order.
        std::vector<uint32_t>& iface = parts[kParts].iface;
        for (uint32_t p = 0; p < kParts; ++p)
            iface.insert(iface.end(), parts[p].iface.begin(), parts[p].iface.end());
        std::sort(iface.begin(), iface.end());
        for (uint32_t i : iface) visit(kParts, i, i, true);
        uint64_t moves = 0;
        double gain = 0;
        for (const PartState& ps : parts) {
            moves += ps.moves;
            gain += ps.gain;
        }
        f -= gain;
        res.passes = pass;
        res.moves += moves;
        // Clusters changed in this pass become the "changed in the previous pass" set.
        if (pass == 1) std::fill(changed_prev.begin(), changed_prev.end(), 0);
        for (uint32_t k : prev_list) changed_prev[k] = 0;
        prev_list.clear();
        for (PartState& ps : parts) {
            for (uint32_t k : ps.changed) {
                changed_prev[k] = 1;
                changed_now[k] = 0;
                prev_list.push_back(k);
            }
            ps.changed.clear();
        }
        // Next pass: own | foreign flags; `cur` is all zero now (every flag was cleared when visited).
        for (size_t w = 0; w < cur.size(); ++w) {
            cur[w] = own[w] | foreign[w];
            own[w] = foreign[w] = 0;
        }
        if (moves <= tolerance || gain < rel_tolerance * f) break;
    }
    return res;
}

uint64_t split_disconnected(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters) {
    const uint32_t n = g.num_items();
    std::vector<uint32_t> piece, stack;
    huge_assign(piece, n, kInvalid);
    std::vector<double> piece_weight;
    std::vector<uint32_t> best(num_clusters, kInvalid);
    uint32_t pieces = 0;
    for (uint32_t i = 0; i < n; ++i) {
        const uint32_t k = labels[i];
        if (k == kInvalid || piece[i] != kInvalid) continue;
        const uint32_t p = pieces++;
        double w = 0;
        piece[i] = p;
        stack.push_back(i);
        while (!stack.empty()) {
            const uint32_t x = stack.back();
            stack.pop_back();
            w += g.weight[x];
            for (uint32_t a = g.nbr_offsets[x]; a < g.nbr_offsets[x + 1]; ++a) {
                const uint32_t y = g.nbrs[a];
                if (labels[y] == k && piece[y] == kInvalid) {
                    piece[y] = p;
                    stack.push_back(y);
                }
            }
        }
        piece_weight.push_back(w);
        // Largest piece by weight stays (5.5); ties: the first found.
        if (best[k] == kInvalid || w > piece_weight[best[k]]) best[k] = p;
    }
    uint64_t kept = 0;
    for (uint32_t k = 0; k < num_clusters; ++k) kept += best[k] != kInvalid;
    if (kept == pieces) return 0;
    for (uint32_t i = 0; i < n; ++i)
        if (labels[i] != kInvalid && piece[i] != best[labels[i]]) labels[i] = kInvalid;
    return pieces - kept;
}

double energy(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters) {
    Sums sums;
    sums.init(g, labels, num_clusters);
    // Two passes (centroids, then squared distances): no cancellation far from the origin.
    double f = 0;
    for (uint32_t i = 0; i < g.num_items(); ++i) {
        const uint32_t k = labels[i];
        if (k == kInvalid) continue;
        const Sums::Centre& c = sums.centre[k];
        const double* p = &g.point[3ull * i];
        const double dx = p[0] - c.x, dy = p[1] - c.y, dz = p[2] - c.z;
        f += g.weight[i] * (dx * dx + dy * dy + dz * dz);
    }
    return f;
}

namespace {

struct Components {
    uint32_t count = 0;
    std::vector<uint32_t> of_item;         // kInvalid for items that can carry no cluster
    std::vector<uint32_t> offsets, items;  // component -> its items, ascending
    std::vector<double> weight;
};

Components find_components(const ItemGraph& g) {
    Components c;
    const uint32_t n = g.num_items();
    huge_assign(c.of_item, n, kInvalid);
    // Breadth-first; the queue of one component is its item list, which is concatenated in `items`
    // and then sorted per component (ascending: the seeding below depends on a fixed order).
    huge_assign(c.items, n, 0u);
    uint32_t tail = 0;
    c.offsets.push_back(0);
    for (uint32_t i = 0; i < n; ++i) {
        if (c.of_item[i] != kInvalid || g.weight[i] <= 0) continue;
        const uint32_t id = c.count++, start = tail;
        double w = 0;
        c.of_item[i] = id;
        c.items[tail++] = i;
        for (uint32_t head = start; head < tail; ++head) {
            const uint32_t x = c.items[head];
            w += g.weight[x];
            for (uint32_t a = g.nbr_offsets[x]; a < g.nbr_offsets[x + 1]; ++a) {
                const uint32_t y = g.nbrs[a];
                if (c.of_item[y] == kInvalid) {
                    c.of_item[y] = id;
                    c.items[tail++] = y;
                }
            }
        }
        c.weight.push_back(w);
        c.offsets.push_back(tail);
    }
    c.items.resize(tail);
    // Rewrite each component's list in ascending item order (a counting sort by component).
    std::vector<uint32_t> fill(c.offsets.begin(), c.offsets.end() - 1);
    for (uint32_t i = 0; i < n; ++i)
        if (c.of_item[i] != kInvalid) c.items[fill[c.of_item[i]]++] = i;
    return c;
}

// Spreads N over the components by weight (largest remainder), at least one each while N allows, at most
// one per item. When N < components, the largest N components get one cluster each, the rest none.
std::vector<uint32_t> allocate(const Components& c, uint32_t num_clusters) {
    const uint32_t nc = c.count;
    std::vector<uint32_t> alloc(nc, 0);
    std::vector<uint32_t> order(nc);
    std::iota(order.begin(), order.end(), 0u);
    auto size = [&](uint32_t k) { return c.offsets[k + 1] - c.offsets[k]; };
    if (num_clusters < nc) {
        std::stable_sort(order.begin(), order.end(),
                         [&](uint32_t a, uint32_t b) { return c.weight[a] > c.weight[b]; });
        for (uint32_t q = 0; q < num_clusters; ++q) alloc[order[q]] = 1;
        return alloc;
    }
    std::vector<uint8_t> fixed(nc, 0);
    std::vector<double> quota(nc, 0.0);
    for (;;) {
        uint64_t left = num_clusters;
        double wfree = 0;
        for (uint32_t k = 0; k < nc; ++k) {
            if (fixed[k])
                left -= alloc[k];
            else
                wfree += c.weight[k];
        }
        uint64_t given = 0;
        std::vector<uint32_t> open;
        for (uint32_t k = 0; k < nc; ++k) {
            if (fixed[k]) continue;
            quota[k] = wfree > 0 ? double(left) * c.weight[k] / wfree : 0.0;
            alloc[k] = static_cast<uint32_t>(std::floor(quota[k]));
            given += alloc[k];
            open.push_back(k);
        }
        // Largest remainder; ties by component index.
        std::stable_sort(open.begin(), open.end(),
                         [&](uint32_t a, uint32_t b) { return quota[a] - alloc[a] > quota[b] - alloc[b]; });
        for (size_t q = 0; given < left && !open.empty(); q = (q + 1) % open.size(), ++given)
            ++alloc[open[q]];
        // At least one per component: take from those furthest above their quota.
        std::vector<uint32_t> donors;
        uint64_t deficit = 0;
        for (uint32_t k : open) {
            if (alloc[k] == 0) {
                alloc[k] = 1;
                ++deficit;
            }
        }
        while (deficit > 0) {
            donors.clear();
            for (uint32_t k : open)
                if (alloc[k] > 1) donors.push_back(k);
            assert(!donors.empty());
            std::stable_sort(donors.begin(), donors.end(), [&](uint32_t a, uint32_t b) {
                return alloc[a] - quota[a] > alloc[b] - quota[b];
            });
            for (size_t q = 0; q < donors.size() && deficit > 0; ++q, --deficit) --alloc[donors[q]];
        }
        // At most one cluster per item: cap, fix, and spread the rest again.
        bool capped = false;
        for (uint32_t k : open)
            if (alloc[k] >= size(k)) {
                alloc[k] = size(k);
                fixed[k] = 1;
                capped = true;
            }
        if (!capped) break;
    }
    return alloc;
}

// Picks `count` distinct seed items among `items` (5.4), uniformly or with probability ~ weight.
void pick_seeds(const ItemGraph& g, const uint32_t* items, uint32_t size, uint32_t count, bool weighted,
                Rng& rng, std::vector<uint32_t>& labels, uint32_t& next_label,
                std::vector<uint32_t>& scratch) {
    if (count == 0) return;
    if (count >= size) {
        for (uint32_t q = 0; q < size; ++q) labels[items[q]] = next_label++;
        return;
    }
    if (!weighted || 2ull * count > size) {
        // Partial Fisher-Yates over the component's items.
        scratch.assign(items, items + size);
        for (uint32_t q = 0; q < count; ++q) {
            const uint32_t r = q + static_cast<uint32_t>(rng.below(size - q));
            std::swap(scratch[q], scratch[r]);
            labels[scratch[q]] = next_label++;
        }
        return;
    }
    // Inverse transform sampling on the cumulative weight; a taken item passes to the next free one.
    std::vector<double> cum(size);
    double acc = 0;
    for (uint32_t q = 0; q < size; ++q) cum[q] = (acc += g.weight[items[q]]);
    for (uint32_t s = 0; s < count; ++s) {
        const double u = rng.unit() * acc;
        uint32_t q = static_cast<uint32_t>(std::upper_bound(cum.begin(), cum.end(), u) - cum.begin());
        if (q >= size) q = size - 1;
        while (labels[items[q]] != kInvalid) q = q + 1 == size ? 0 : q + 1;
        labels[items[q]] = next_label++;
    }
}

// Morton code of a point quantized to 10 bits per axis inside the box [lo, lo + 1023/scale].
uint64_t morton30(const double* p, const double* lo, double scale) {
    uint64_t code = 0;
    uint32_t q[3];
    for (int k = 0; k < 3; ++k) q[k] = static_cast<uint32_t>(std::clamp((p[k] - lo[k]) * scale, 0.0, 1023.0));
    for (int b = 9; b >= 0; --b)
        for (int k = 0; k < 3; ++k) code = (code << 1) | ((q[k] >> b) & 1u);
    return code;
}

// Seeds spread evenly (5.4, improved): the component's items in Morton order, cut into `count` strata
// of equal weight, one seed at a random point of each stratum. Consecutive strata are nearby pieces of
// surface, so seeds end up about one cluster diameter apart, each amid about its share of weight.
void spread_seeds(const ItemGraph& g, const uint32_t* items, uint32_t size, uint32_t count, Rng& rng,
                  std::vector<uint32_t>& labels, uint32_t& next_label, std::vector<uint64_t>& keys,
                  std::vector<uint64_t>& tmp) {
    if (count == 0) return;
    if (count >= size) {
        for (uint32_t q = 0; q < size; ++q) labels[items[q]] = next_label++;
        return;
    }
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (uint32_t q = 0; q < size; ++q)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], g.point[3ull * items[q] + k]);
            hi[k] = std::max(hi[k], g.point[3ull * items[q] + k]);
        }
    const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
    const double scale = ext > 0 ? 1023.0 / ext : 0.0;
    // Key: 30-bit Morton code above the position in `items`; LSD radix sort on the code (3 x 10 bits),
    // stable, so equal codes keep ascending positions: one fixed order.
    huge_assign(keys, size, uint64_t(0));
    huge_assign(tmp, size, uint64_t(0));
    for (uint32_t q = 0; q < size; ++q) keys[q] = (morton30(&g.point[3ull * items[q]], lo, scale) << 32) | q;
    for (int shift = 32; shift < 62; shift += 10) {
        uint32_t bucket[1025] = {0};
        for (uint32_t q = 0; q < size; ++q) ++bucket[((keys[q] >> shift) & 1023u) + 1];
        for (int d = 0; d < 1024; ++d) bucket[d + 1] += bucket[d];
        for (uint32_t q = 0; q < size; ++q) tmp[bucket[(keys[q] >> shift) & 1023u]++] = keys[q];
        keys.swap(tmp);
    }
    auto item_at = [&](uint32_t r) { return items[static_cast<uint32_t>(keys[r])]; };
    double total = 0;
    for (uint32_t q = 0; q < size; ++q) total += g.weight[items[q]];
    const double step = total / count;
    double acc = 0, target = rng.unit() * step;
    uint32_t made = 0;
    for (uint32_t q = 0; q < size && made < count; ++q) {
        acc += g.weight[item_at(q)];
        if (acc <= target) continue;
        // This item's weight covers the stratum's random point: take it (or the next free one).
        uint32_t r = q;
        while (labels[item_at(r)] != kInvalid) r = r + 1 == size ? 0 : r + 1;
        labels[item_at(r)] = next_label++;
        ++made;
        target = (made + rng.unit()) * step;
    }
    // Rounding may leave the last stratum unfilled: take free items from the end.
    for (uint32_t q = size; made < count && q-- > 0;)
        if (labels[item_at(q)] == kInvalid) {
            labels[item_at(q)] = next_label++;
            ++made;
        }
}

// Gives each empty cluster one item of the heaviest cluster (the one farthest from its centroid), so N
// stays exact; the following minimization lets it grow.
uint32_t reseed_empty(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters) {
    {
        std::vector<uint8_t> used(num_clusters, 0);
        for (uint32_t l : labels)
            if (l != kInvalid) used[l] = 1;
        if (std::find(used.begin(), used.end(), 0) == used.end()) return 0;
    }
    Sums sums;
    sums.init(g, labels, num_clusters);
    uint32_t reseeded = 0;
    for (uint32_t e = 0; e < num_clusters; ++e) {
        if (sums.count[e] != 0) continue;
        uint32_t big = kInvalid;
        for (uint32_t k = 0; k < num_clusters; ++k)
            if (sums.count[k] > 1 && (big == kInvalid || sums.centre[k].s > sums.centre[big].s)) big = k;
        if (big == kInvalid) break;
        const double cx = sums.centre[big].x, cy = sums.centre[big].y, cz = sums.centre[big].z;
        uint32_t far = kInvalid;
        double best = -1;
        for (uint32_t i = 0; i < g.num_items(); ++i) {
            if (labels[i] != big) continue;
            const double* p = &g.point[3ull * i];
            const double d =
                (p[0] - cx) * (p[0] - cx) + (p[1] - cy) * (p[1] - cy) + (p[2] - cz) * (p[2] - cz);
            if (d > best) {
                best = d;
                far = i;
            }
        }
        sums.remove(g, far, big);
        sums.add(g, far, e);
        labels[far] = e;
        ++reseeded;
    }
    return reseeded;
}

}  // namespace

Clustering cluster(const Mesh& mesh, const ClusterOptions& options) {
    auto t = Clock::now();
    const Adjacency adj = build_adjacency(mesh);
    const double seconds_adjacency = seconds_since(t);
    Clustering out = cluster(mesh, adj, options);
    out.stats.seconds_adjacency = seconds_adjacency;
    return out;
}

Clustering cluster(const Mesh& mesh, const Adjacency& adj, const ClusterOptions& options) {
    const uint32_t num_clusters = options.num_clusters;
    if (num_clusters == 0) throw JobError("", "the number of clusters must be at least 1");
    auto progress = [&](double f) {
        if (options.progress) options.progress("cluster", f);
    };
    Clustering out;
    out.items = options.items;
    out.num_clusters = num_clusters;
    ClusterStats& st = out.stats;

    auto t = Clock::now();
    const ItemGraph g = build_item_graph(mesh, adj, options.items, options.gradation, options.threads);
    st.seconds_item_graph = seconds_since(t);
    progress(0.1);

    t = Clock::now();
    const Components comps = find_components(g);
    const uint32_t eligible = static_cast<uint32_t>(comps.items.size());
    if (num_clusters > eligible)
        throw JobError("", "cannot make " + std::to_string(num_clusters) + " clusters from " +
                               std::to_string(eligible) +
                               (options.items == ItemKind::triangles ? " triangles" : " vertices") +
                               " with nonzero area");
    const std::vector<uint32_t> alloc = allocate(comps, num_clusters);
    st.components = comps.count;
    std::vector<uint32_t>& labels = out.cluster_of_item;
    huge_assign(labels, g.num_items(), kInvalid);
    Rng rng{options.seed};
    uint32_t next_label = 0;
    std::vector<uint32_t> scratch;
    std::vector<uint64_t> keys, tmp;
    for (uint32_t c = 0; c < comps.count; ++c) {
        if (alloc[c] == 0) ++st.components_without_cluster;
        if (options.init == ClusterOptions::Init::spread_seeds) {
            spread_seeds(g, comps.items.data() + comps.offsets[c], comps.offsets[c + 1] - comps.offsets[c],
                         alloc[c], rng, labels, next_label, keys, tmp);
            continue;
        }
        pick_seeds(g, comps.items.data() + comps.offsets[c], comps.offsets[c + 1] - comps.offsets[c],
                   alloc[c], options.init == ClusterOptions::Init::weighted_seeds, rng, labels, next_label,
                   scratch);
    }
    assert(next_label == num_clusters);
    if (options.init != ClusterOptions::Init::spread_seeds) {
        // Number the clusters in Morton order of their seeds, so that minimize()'s parts (ranges of
        // labels) are patches of surface and run in parallel with few edges between them.
        double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
        std::vector<uint64_t> key;
        for (uint32_t i = 0; i < g.num_items(); ++i)
            if (labels[i] != kInvalid)
                for (int k = 0; k < 3; ++k) {
                    lo[k] = std::min(lo[k], g.point[3ull * i + k]);
                    hi[k] = std::max(hi[k], g.point[3ull * i + k]);
                }
        const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
        for (uint32_t i = 0; i < g.num_items(); ++i)
            if (labels[i] != kInvalid)
                key.push_back((morton30(&g.point[3ull * i], lo, ext > 0 ? 1023.0 / ext : 0.0) << 32) |
                              labels[i]);
        std::sort(key.begin(), key.end());
        std::vector<uint32_t> relabel(num_clusters);
        for (uint32_t q = 0; q < num_clusters; ++q) relabel[static_cast<uint32_t>(key[q])] = q;
        for (uint32_t& l : labels)
            if (l != kInvalid) l = relabel[l];
    }
    st.seconds_init = seconds_since(t);

    t = Clock::now();
    MinimizeOptions mo;
    mo.max_passes = options.max_passes;
    mo.threads = options.threads;
    mo.keep_connected = true;
    MinimizeResult r = minimize(g, labels, num_clusters, mo);
    st.passes += r.passes;
    st.moves += r.moves;
    st.seconds_minimize = seconds_since(t);
    progress(0.8);

    // 5.5 safety net: the local test keeps clusters connected, but repair anyway if one is not (largest
    // piece stays, the rest regrows), and re-seed any empty cluster so exactly N remain.
    t = Clock::now();
    for (uint32_t round = 0; round < 32; ++round) {
        const uint64_t removed = split_disconnected(g, labels, num_clusters);
        const uint32_t reseeded = reseed_empty(g, labels, num_clusters);
        if (removed == 0 && reseeded == 0) break;
        ++st.connectivity_rounds;
        r = minimize(g, labels, num_clusters, mo);
        st.passes += r.passes;
        st.moves += r.moves;
    }
    st.seconds_connectivity = seconds_since(t);
    for (uint32_t i = 0; i < g.num_items(); ++i) st.items_without_cluster += labels[i] == kInvalid;
    st.energy = energy(g, labels, num_clusters);
    progress(1.0);
    return out;
}

}  // namespace meshcvd
