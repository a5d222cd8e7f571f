// The ACVD clustering (Valette & Chassery 2004, sections 5.2 to 5.5): energy minimization over boundary
// edges, null-cluster initialization, the multilevel start (coarse graphs of aggregates), connectivity,
// and the public cluster() built on them.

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
#include <type_traits>

#include "meshcvd/error.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

namespace meshcvd {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// f(i) for every i in [0, count) inside `arena`, one task per index (grain 1, simple partitioner): the
// split of the work is fixed, so what a task computes never depends on the thread count.
template <class F>
void for_each_index(tbb::task_arena& arena, uint32_t count, F&& f) {
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<uint32_t>(0, count, 1),
            [&](const tbb::blocked_range<uint32_t>& r) {
                for (uint32_t i = r.begin(); i < r.end(); ++i) f(i);
            },
            tbb::simple_partitioner());
    });
}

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

// Per-cluster sums of 5.3: SRho (s), SGamma (gx, gy, gz), the centroid SGamma / SRho (x, y, z), the item
// count (to refuse emptying), all in one cache line per cluster: the eq. 10 test reads one line per
// cluster, and a move writes the two it touches. (minimize()'s change flags are a separate byte array:
// they are read for every boundary edge, tested or not, and stay in L1 that way.)
struct Sums {
    struct alignas(64) Centre {
        double x = 0, y = 0, z = 0, s = 0;
        double gx = 0, gy = 0, gz = 0;
        uint32_t count = 0;
    };
    std::vector<Centre> centre;

    // With an arena, the clusters are cut into one label range per thread, each range summed by one
    // task over all items in ascending order: every cluster's sums are made in item order, as
    // serially, so the result (to the bit) does not depend on the split.
    void init(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters,
              tbb::task_arena* arena = nullptr) {
        centre.assign(num_clusters, Centre{});
        const uint32_t n = g.num_items();
        const uint32_t ranges =
            arena && n >= 65536 ? static_cast<uint32_t>(std::max(1, arena->max_concurrency())) : 1;
        auto sum_range = [&](uint32_t r) {
            const uint32_t lo = static_cast<uint32_t>(uint64_t(num_clusters) * r / ranges);
            const uint32_t hi = static_cast<uint32_t>(uint64_t(num_clusters) * (r + 1) / ranges);
            const uint32_t* L = labels.data();
            for (uint32_t i = 0; i < n; ++i) {
                const uint32_t k = L[i];
                if (k >= lo && k < hi) accumulate(g, i, centre[k]);  // kInvalid is never < hi
            }
            for (uint32_t k = lo; k < hi; ++k) update(centre[k]);
        };
        if (ranges == 1) {
            sum_range(0);
            return;
        }
        arena->execute([&] {
            tbb::parallel_for(
                tbb::blocked_range<uint32_t>(0, ranges, 1),
                [&](const tbb::blocked_range<uint32_t>& b) {
                    for (uint32_t r = b.begin(); r < b.end(); ++r) sum_range(r);
                },
                tbb::simple_partitioner());
        });
    }
    uint32_t count(uint32_t k) const { return centre[k].count; }
    static void update(Centre& c) {
        const double inv = c.s > 0 ? 1.0 / c.s : 0.0;
        c.x = c.gx * inv;
        c.y = c.gy * inv;
        c.z = c.gz * inv;
    }
    static void accumulate(const ItemGraph& g, uint32_t i, Centre& c) {
        const double w = g.weight(i);
        const float* p = g.point(i);
        c.s += w;
        c.gx += w * p[0];
        c.gy += w * p[1];
        c.gz += w * p[2];
        ++c.count;
    }
    void add(const ItemGraph& g, uint32_t i, uint32_t k) {
        accumulate(g, i, centre[k]);
        update(centre[k]);
    }
    void remove(const ItemGraph& g, uint32_t i, uint32_t k) {
        Centre& c = centre[k];
        assert(c.count > 0);
        if (--c.count == 0) {  // exact zero: no drift left behind in an empty cluster
            c.x = c.y = c.z = c.s = c.gx = c.gy = c.gz = 0.0;
            return;
        }
        const double w = g.weight(i);
        const float* p = g.point(i);
        c.s -= w;
        c.gx -= w * p[0];
        c.gy -= w * p[1];
        c.gz -= w * p[2];
        update(c);
    }
    // Change of F (eq. 7) when item i joins cluster k, resp. leaves cluster k. This is eq. 10's
    // difference of -|SGamma|^2 / SRho terms, written around the centroid so that it does not cancel
    // catastrophically when the mesh lies far from the origin.
    double join_cost(const ItemGraph& g, uint32_t i, uint32_t k) const {
        const double w = g.weight(i);
        const Centre& c = centre[k];
        const float* p = g.point(i);
        const double dx = p[0] - c.x, dy = p[1] - c.y, dz = p[2] - c.z;
        return w * c.s / (c.s + w) * (dx * dx + dy * dy + dz * dz);
    }
    double leave_gain(const ItemGraph& g, uint32_t i, uint32_t k) const {
        const double w = g.weight(i);
        const Centre& c = centre[k];
        const double rest = c.s - w;
        if (c.count <= 1 || rest <= 0) return 0.0;
        const float* p = g.point(i);
        const double dx = p[0] - c.x, dy = p[1] - c.y, dz = p[2] - c.z;
        return w * c.s / rest * (dx * dx + dy * dy + dz * dz);
    }
};

// Item i's term of F (eq. 7) in the cluster of centroid c.
inline double item_energy(const ItemGraph& g, uint32_t i, const Sums::Centre& c) {
    const float* p = g.point(i);
    const double dx = p[0] - c.x, dy = p[1] - c.y, dz = p[2] - c.z;
    return g.weight(i) * (dx * dx + dy * dy + dz * dz);
}

// Reads an item's neighbours. Triangle items of the input graph take them from `across` (the triangles
// across edges 0, 1, 2, kInvalid skipped; build_item_graph builds no CSR lists for them): one array
// and no offsets to read per item, and the lines the connectivity test reads anyway (the passes and
// the growth are bound by memory latency). Other graphs read their CSR lists.
struct NeighbourReader {
    const uint32_t* off;
    const uint32_t* nb;
    const uint32_t* across;  // null: CSR
    explicit NeighbourReader(const ItemGraph& g)
        : off(g.nbr_offsets.data()),
          nb(g.nbrs.data()),
          across(g.kind == ItemKind::triangles && !g.local_search ? g.across : nullptr) {}
    // x's neighbours and their count; `buf` holds them when they come from `across`.
    const uint32_t* operator()(uint32_t x, uint32_t* buf, uint32_t& count) const {
        if (across) {
            const uint32_t* ac = across + 3ull * x;
            if ((ac[0] != kInvalid) & (ac[1] != kInvalid) & (ac[2] != kInvalid)) {  // the common case
                count = 3;
                return ac;
            }
            uint32_t c = 0;
            for (int e = 0; e < 3; ++e) {
                buf[c] = ac[e];
                c += ac[e] != kInvalid;
            }
            count = c;
            return buf;
        }
        count = off[x + 1] - off[x];
        return nb + off[x];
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

// Local connectivity test for graphs without ring data (ItemGraph::local_search, the coarse graphs of
// aggregates): i may leave k if its neighbours in k are linked to each other, avoiding i, by paths of
// one or two edges through k. Sufficient (every path of k through i can then be rerouted around it),
// so it never lets a cluster split; it may refuse a move whose detour is longer. Around a mesh vertex
// meet two to four aggregates, so the detour around the corner of an aggregate is short.
bool can_leave_local(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t i, uint32_t k) {
    constexpr uint32_t kMaxSame = 16, kMaxHop = 64;
    uint32_t same[kMaxSame], ns = 0;
    for (uint32_t a = g.nbr_offsets[i]; a < g.nbr_offsets[i + 1]; ++a) {
        const uint32_t y = g.nbrs[a];
        if (label_at(labels, y) != k) continue;
        if (ns == kMaxSame) return false;
        same[ns++] = y;
    }
    if (ns <= 1) return true;  // a leaf (or isolated in k: then k holds other pieces anyway)
    // Union-find over the k-neighbours; `hop` holds the k-items met at two edges, each with the
    // k-neighbour it was first reached from.
    uint8_t root[kMaxSame];
    for (uint32_t q = 0; q < ns; ++q) root[q] = static_cast<uint8_t>(q);
    auto find = [&](uint32_t q) {
        while (root[q] != q) q = root[q] = root[root[q]];
        return q;
    };
    uint32_t sets = ns;
    auto unite = [&](uint32_t a, uint32_t b) {
        a = find(a);
        b = find(b);
        if (a == b) return;
        root[std::max(a, b)] = static_cast<uint8_t>(std::min(a, b));
        --sets;
    };
    uint32_t hop[kMaxHop];
    uint8_t hop_from[kMaxHop];
    uint32_t nh = 0;
    for (uint32_t q = 0; q < ns; ++q) {
        const uint32_t x = same[q];
        for (uint32_t a = g.nbr_offsets[x]; a < g.nbr_offsets[x + 1]; ++a) {
            const uint32_t y = g.nbrs[a];
            if (y == i || label_at(labels, y) != k) continue;
            uint32_t r = 0;
            while (r < ns && same[r] != y) ++r;
            if (r < ns) {
                unite(q, r);
            } else {
                uint32_t h = 0;
                while (h < nh && hop[h] != y) ++h;
                if (h < nh) {
                    unite(q, hop_from[h]);
                } else if (nh < kMaxHop) {
                    hop[nh] = y;
                    hop_from[nh++] = static_cast<uint8_t>(q);
                }
            }
            if (sets == 1) return true;
        }
    }
    return false;
}

// Local connectivity test (5.5, as ACVD): item i may leave cluster k only if its neighbours in k lie in
// one run of k-items around its ring, so k stays connected without it. Conservative: it may refuse a
// move that would in fact keep k connected, never the reverse.
bool can_leave(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t i, uint32_t k) {
    if (g.local_search) return can_leave_local(g, labels, i, k);
    if (g.kind == ItemKind::triangles && g.corners && g.across) {
        // The k-neighbours (across t's edges, the same as its graph neighbours) must stay linked
        // through k around the shared corners: with two of them, around their common corner; with
        // three, around two of the corners.
        bool in[3];
        uint32_t same = 0;
        for (int e = 0; e < 3; ++e) {
            in[e] = g.across[3 * i + e] != kInvalid && label_at(labels, g.across[3 * i + e]) == k;
            same += in[e];
        }
        if (same <= 1) return true;  // a leaf (or isolated in k: then k holds other pieces anyway)
        uint32_t linked = 0;
        for (int e = 0; e < 3; ++e)
            if (in[e] && in[(e + 1) % 3] && fan_in_cluster(g, labels, i, e, k)) {
                if (same == 2) return true;
                if (++linked == 2) return true;
            }
        return false;
    }
    uint32_t same = 0, buf[3], cnt;
    const uint32_t* ns = NeighbourReader(g)(i, buf, cnt);
    for (uint32_t a = 0; a < cnt; ++a) same += label_at(labels, ns[a]) == k;
    if (same <= 1) return true;  // a leaf (or isolated in k: then k holds other pieces anyway)
    if (g.kind == ItemKind::triangles) return false;  // no corner data: leaves only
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


// Gives every null item reachable from a cluster (and not frozen) to the nearest cluster along the item
// graph (shortest path over centroid-to-centroid distances, ties to the lower label). Returns the number
// of items given. The result is the unique fixpoint of key(y) = min over neighbours x of
// (float(dist(x) + |x y|), label(x)), compared as (distance, label): it depends on no order, and each
// item's label is that of a closer neighbour on its path, so every cluster stays connected. It is
// reached by sweeps over a bitmap of items to relax, alternately in ascending and descending item
// order (as a chamfer distance transform): items are met in memory order, which on this memory-bound
// loop beats a priority or bucket queue (those jump over the whole mesh) by far. Serial: a relaxation
// costs a few nanoseconds, less than the atomics a parallel version needs.
uint64_t grow_null(const ItemGraph& g, std::vector<uint32_t>& labels, const uint8_t* frozen) {
    const uint32_t n = g.num_items();
    const float kInf = std::numeric_limits<float>::infinity();
    std::vector<float> dist;  // -1: labelled from the start (never changes); +inf: not reached yet
    huge_assign(dist, n, kInf);
    uint32_t* L = labels.data();
    const uint32_t words = (n + 63) / 64;
    std::vector<uint64_t> dirty(words, 0);
    const NeighbourReader nbrs_of(g);
    for (uint32_t i = 0; i < n; ++i) {
        if (L[i] == kInvalid) continue;
        dist[i] = -1.0f;
        uint32_t buf[3], cnt;
        const uint32_t* ns = nbrs_of(i, buf, cnt);
        for (uint32_t a = 0; a < cnt; ++a)
            if (L[ns[a]] == kInvalid) {
                dirty[i >> 6] |= 1ull << (i & 63);
                break;
            }
    }
    uint64_t given = 0;
    // Relaxes the neighbours of x; improved ones are flagged (met later in this sweep if they come after
    // x in its direction, else in the next sweep).
    auto relax = [&](uint32_t x) {
        const float fx = dist[x];
        const double dx = fx < 0 ? 0.0 : double(fx);
        const uint32_t kx = L[x];
        const float* px = g.point(x);
        uint32_t buf[3], cnt;
        const uint32_t* ns = nbrs_of(x, buf, cnt);
        for (uint32_t a = 0; a < cnt; ++a) {
            const uint32_t y = ns[a];
            const float fy = dist[y];
            // fy < fx: d (fx plus a length >= 0, rounded to float: never below fx) can neither beat
            // nor tie fy, so skip the distance (about a third of all relaxations).
            if (fy < 0 || fy < fx || (frozen && frozen[y])) continue;
            const float* py = g.point(y);
            const double ex = double(px[0]) - py[0], ey = double(px[1]) - py[1], ez = double(px[2]) - py[2];
            const float d = static_cast<float>(dx + std::sqrt(ex * ex + ey * ey + ez * ez));
            if (d < fy || (d == fy && kx < L[y])) {
                given += fy == kInf;
                dist[y] = d;
                L[y] = kx;
                dirty[y >> 6] |= 1ull << (y & 63);
            }
        }
    };
    auto prefetch_nbrs = [&](uint32_t x) {
        uint32_t buf[3], cnt;
        const uint32_t* ns = nbrs_of(x, buf, cnt);
        for (uint32_t a = 0; a < cnt; ++a) {
            __builtin_prefetch(dist.data() + ns[a]);
            __builtin_prefetch(g.item.data() + ns[a]);
        }
    };
    for (bool any = true, forward = true; any; forward = !forward) {
        any = false;
        // Bound by memory latency, like minimize()'s passes: the neighbours of the next flagged item
        // (in this word or the next one) are prefetched while this one is relaxed. Only a hint.
        if (forward) {
            for (uint32_t w = 0; w < words; ++w)
                while (dirty[w]) {
                    const uint64_t bits = dirty[w];
                    dirty[w] = bits & (bits - 1);
                    any = true;
                    const uint64_t ahead = dirty[w] ? dirty[w] : w + 1 < words ? dirty[w + 1] : 0;
                    if (ahead)
                        prefetch_nbrs((dirty[w] ? w : w + 1) * 64 + static_cast<uint32_t>(__builtin_ctzll(ahead)));
                    relax(w * 64 + static_cast<uint32_t>(__builtin_ctzll(bits)));
                }
        } else {
            for (uint32_t w = words; w-- > 0;)
                while (dirty[w]) {
                    const uint64_t bits = dirty[w];
                    const int top = 63 - __builtin_clzll(bits);
                    dirty[w] = bits & ~(1ull << top);
                    any = true;
                    const uint64_t ahead = dirty[w] ? dirty[w] : w > 0 ? dirty[w - 1] : 0;
                    if (ahead)
                        prefetch_nbrs((dirty[w] ? w : w - 1) * 64 + static_cast<uint32_t>(63 - __builtin_clzll(ahead)));
                    relax(w * 64 + static_cast<uint32_t>(top));
                }
        }
    }
    return given;
}

}  // namespace

namespace {
double energy_of(const ItemGraph& g, const std::vector<uint32_t>& labels, const Sums& sums);
}  // namespace

MinimizeResult minimize(const ItemGraph& g, std::vector<uint32_t>& labels, uint32_t num_clusters,
                        const MinimizeOptions& opt) {
    MinimizeResult res;
    const uint32_t n = g.num_items();
    assert(labels.size() == n);
    const uint8_t* frozen = opt.frozen && !opt.frozen->empty() ? opt.frozen->data() : nullptr;
    auto movable = [&](uint32_t i) { return !frozen || !frozen[i]; };
    tbb::task_arena arena(opt.threads > 0 ? opt.threads : tbb::task_arena::automatic);

    // 5.4: items of the null cluster are given to a neighbour's cluster without an energy test. Done
    // first, from all clusters at once by distance travelled over the surface (shortest paths), so
    // every cluster grows at the same geometric pace whatever the local triangle size: the start is a
    // geodesic Voronoi diagram of the seeds, not a flood in item order or in hops.
    {
        uint32_t nulls = 0;
        for (uint32_t i = 0; i < n; ++i) nulls += labels[i] == kInvalid;
        if (nulls > 0) res.moves += grow_null(g, labels, frozen);
    }

    Sums sums;
    sums.init(g, labels, num_clusters, &arena);

    // Passes over boundary edges (5.3), as ACVD's FIFO with an end-of-pass marker: a pass visits the
    // flagged items, each once, in ascending order (memory locality; bitmaps, so flagging twice is
    // free and the order is fixed). An edge is tested only if one of its clusters changed since the
    // previous pass (ACVD's rule). Boundary items with an edge tested, moved items and their
    // neighbours are flagged for the next pass, boundary items with none are filed as dormant (below);
    // items after the current one are also visited in this pass (Gauss-Seidel), so a boundary can
    // travel more than one item per pass.
    //
    // Deterministic parallelism: clusters are cut into kParts fixed parts by label (labels follow a
    // Morton order of the seeds, so a part is a patch of surface). Phase A handles the edges between
    // two clusters of the same part, all parts at once: a part only moves its own items between its
    // own clusters, and what it reads of other parts (is this label mine? which part is it in?) never
    // changes during phase A. Phase B then handles the edges between parts, serially, in item order.
    // The outcome depends on neither the thread count nor the scheduling.
    //
    // Stop: a pass that moves at most n/1000 items (ACVD's early stop), or that lowers F by less than
    // 8e-5 of F (the tail of slow drift: measured on 1M-triangle tori and spheres, the F still to gain
    // is then below 0.06 %, for twice the passes; 8e-5 rather than the earlier 1e-4: with single-
    // precision items and dormant items the path differs slightly, and 8e-5 keeps the final F within
    // +-0.01 % of the earlier code's, measured on the 1M torus at N = 1k, 10k, 100k and the Dragon at
    // 20k, seeds 0 to 2), or max_passes.
    constexpr uint32_t kParts = 8;
    const uint64_t tolerance = static_cast<uint64_t>(opt.move_tolerance * n);
    const double rel_tolerance = opt.rel_tolerance;
    const uint32_t words = (n + 63) / 64;
    std::vector<uint8_t> part_table(num_clusters);
    for (uint32_t k = 0; k < num_clusters; ++k)
        part_table[k] = static_cast<uint8_t>(uint64_t(k) * kParts / num_clusters);
    const uint8_t* part_tab = part_table.data();
    auto part_of = [part_tab](uint32_t k) { return uint32_t(part_tab[k]); };
    uint32_t* L = labels.data();
    auto load = [&](uint32_t i) { return __atomic_load_n(L + i, __ATOMIC_RELAXED); };
    // cur: to visit this pass; own: flagged for the next pass. Items of other parts flagged in phase A
    // go to the flagging part's `foreign` list instead (no atomics, no third bitmap: they are few, at
    // the parts' interfaces) and into `own` at the end of the pass.
    std::vector<uint64_t> cur(size_t(kParts) * words, 0), own(size_t(kParts) * words, 0);
    const uint32_t* nb_off = g.nbr_offsets.data();
    const uint32_t* nb = g.nbrs.data();
    const NeighbourReader nbrs_of(g);
    const uint32_t* across = nbrs_of.across;
    // The first pass visits the boundary items only: visiting an interior item (every neighbour in its
    // cluster or null) does nothing, and one that becomes a boundary item during the pass is flagged
    // by the move that made it one, as before. In the same sweep, F (eq. 7) from the sums just made.
    // Fixed blocks of 64-item words in parallel: each block writes its own words and its own share of
    // F, and the shares are added in block order, so F does not depend on the thread count.
    constexpr uint32_t kBlockWords = 256;
    const uint32_t blocks = (words + kBlockWords - 1) / kBlockWords;
    std::vector<double> f_block(blocks, 0.0);
    for_each_index(arena, blocks, [&](uint32_t bl) {
        double fb = 0;
        for (uint32_t w = bl * kBlockWords, we = std::min(words, w + kBlockWords); w < we; ++w) {
            const uint32_t e = std::min(n, (w + 1) * 64);
            for (uint32_t i = w * 64; i < e; ++i) {
                const uint32_t li = L[i];
                if (li == kInvalid) continue;
                fb += item_energy(g, i, sums.centre[li]);
                bool boundary = false;
                uint32_t buf[3], cnt;
                const uint32_t* ns = nbrs_of(i, buf, cnt);
                for (uint32_t a = 0; a < cnt && !boundary; ++a) {
                    const uint32_t lj = L[ns[a]];
                    boundary = lj != li && lj != kInvalid;
                }
                if (boundary) cur[size_t(part_of(li)) * words + w] |= 1ull << (i & 63);
            }
        }
        f_block[bl] = fb;
    });
    double f = 0;
    for (double fb : f_block) f += fb;
    // Per cluster: kPrev = changed in the previous pass, kNow = changed in this one.
    constexpr uint8_t kPrev = 1, kNow = 2;
    std::vector<uint8_t> changed_flags(num_clusters, kPrev);
    uint8_t* changed = changed_flags.data();
    std::vector<uint32_t> prev_list;
    // Dormant boundary items (ACVD's rule at item level): an item whose edges were all skipped because
    // none of their clusters changed is not flagged for the next pass but filed under each of those
    // clusters, in a flat list per part (head per cluster, `next` links), and flagged again when one of
    // them changes. In the long tail most boundary items lie between quiet clusters: they cost
    // nothing then, where they cost a visit per pass before.
    struct Dormant {
        uint32_t item, next;
    };
    std::vector<uint32_t> dormant_head(num_clusters, kInvalid);
    // One cache line (or more) per part: the counters and list ends are written at every move, by
    // parts that run at the same time on other threads.
    struct alignas(64) PartState {
        std::vector<uint32_t> changed, iface, foreign;
        std::vector<Dormant> dormant;  // filed under this part's clusters
        uint64_t moves = 0;
        double gain = 0;  // F lost by this part's moves in this pass
    };
    std::vector<PartState> parts(kParts + 1);  // the last one is phase B's

    // Tests the edges of item i, labelled li (in part p, or, with p == kParts, only its edges between
    // parts). Phase B is a template argument (std::bool_constant), so that each phase gets its own
    // loop without the other's branches. li is kept locally: during phase A only part p moves the
    // items of its clusters, and during phase B nothing else runs, so L[i] changes only when i moves.
    auto visit = [&](uint32_t p, uint32_t i, uint32_t li, auto phase_b_tag) {
        constexpr bool phase_b = decltype(phase_b_tag)::value;
        PartState& ps = parts[p];
        uint64_t* my_cur = phase_b ? nullptr : &cur[size_t(p) * words];
        // Flags x (labelled lx, not kInvalid) for the next pass; in phase A also for this pass when x
        // comes after i (Gauss-Seidel).
        auto flag = [&](uint32_t x, uint32_t lx) {
            const uint32_t q = part_of(lx);
            const uint64_t bit = 1ull << (x & 63);
            if (phase_b) {
                own[size_t(q) * words + (x >> 6)] |= bit;
            } else if (q == p) {
                own[size_t(q) * words + (x >> 6)] |= bit;
                if (x > i) my_cur[x >> 6] |= bit;
            } else {
                ps.foreign.push_back(x);
            }
        };
        auto enqueue = [&](uint32_t x) {
            const uint32_t lx = load(x);
            if (lx != kInvalid) flag(x, lx);
        };
        auto mark = [&](uint32_t k) {
            if (!(changed[k] & kNow)) {
                changed[k] |= kNow;
                ps.changed.push_back(k);
                // Wake the items filed under k (phase A: k is in part p, so the list is p's own).
                const std::vector<Dormant>& list = parts[part_of(k)].dormant;
                for (uint32_t e = dormant_head[k]; e != kInvalid; e = list[e].next) enqueue(list[e].item);
                dormant_head[k] = kInvalid;
            }
        };
        auto file_under = [&](uint32_t k) {
            std::vector<Dormant>& list = parts[part_of(k)].dormant;
            list.push_back(Dormant{i, dormant_head[k]});
            dormant_head[k] = static_cast<uint32_t>(list.size() - 1);
        };
        // 5.2 for each boundary edge (i, j) whose clusters changed: F_init against F_1 (j joins i's
        // cluster) against F_2 (i joins j's), compared as changes of F; the better move that the
        // connectivity test allows is made. (Testing only i's own moves reads fewer points but, measured
        // on the 1M torus and the cleaned Dragon, needs 15-30 % more passes and ends at a higher F.)
        bool iface = false, tested = false;
        uint32_t phase_edges = 0, pi = part_of(li);
        uint32_t nbuf[3], nb_end;
        const uint32_t* const nbv = nbrs_of(i, nbuf, nb_end);  // read once: stores below may alias
        // The arrays read per edge, as locals of their own: reached through the lambdas' captures, each
        // was loaded again (two dependent loads) at every edge, since the stores below may alias.
        const uint32_t* const Lv = L;
        const uint8_t* const ptv = part_tab;
        const uint8_t* const chv = changed;
        for (uint32_t a = 0; a < nb_end; ++a) {
            const uint32_t j = nbv[a];
            const uint32_t lj = __atomic_load_n(Lv + j, __ATOMIC_RELAXED);
            if (lj == li || lj == kInvalid) continue;
            if ((uint32_t(ptv[lj]) != pi) != phase_b) {
                iface = true;
                continue;
            }
            ++phase_edges;
            if (!(chv[li] | chv[lj])) continue;
            tested = true;
            double d1 = 0, d2 = 0, s1 = 0, s2 = 0;
            const bool m1 = movable(j) && sums.count(lj) > 1, m2 = movable(i) && sums.count(li) > 1;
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
                __atomic_store_n(L + x, to, __ATOMIC_RELAXED);
                mark(from);
                mark(to);
                flag(x, to);
                uint32_t xbuf[3], xcount;
                const uint32_t* xs = nbrs_of(x, xbuf, xcount);
                for (uint32_t b = 0; b < xcount; ++b) enqueue(xs[b]);
                ++ps.moves;
                ps.gain -= try1 ? d1 : d2;
                if (!try1) {
                    li = to;
                    pi = part_of(li);
                }
                break;
            }
        }
        if (phase_edges > 0) {
            if (tested) {
                flag(i, li);  // its clusters are changing: test again next pass
            } else {
                file_under(li);
                uint32_t last = li;
                for (uint32_t a = 0; a < nb_end; ++a) {
                    const uint32_t lj = load(nbv[a]);
                    if (lj == li || lj == kInvalid || lj == last || (part_of(lj) != pi) != phase_b) continue;
                    file_under(lj);
                    last = lj;
                }
            }
        }
        if (iface && !phase_b) ps.iface.push_back(i);
    };
    // The pass is bound by memory latency (the labels and points of a visited item's neighbours are
    // cache misses): while item i is visited, the lines the next items will read are prefetched, two
    // stages deep (the item after next: its offsets, label and point; the next one: its neighbours'
    // labels and points, whose indices the previous stage brought in). Only a hint: items flagged
    // during the visit may come first, which changes nothing but the hit rate.
    const ItemGraph::Item* items = g.item.data();
    const double mean_degree = n > 0 ? double(g.num_links) / n : 0.0;  // where an item's list starts, about
    // The nearer stage: x's neighbours' labels and points (x's list was brought in by the farther one).
    auto prefetch_neighbours = [&](uint32_t x) {
        uint32_t buf[3], cnt;
        const uint32_t* xs = nbrs_of(x, buf, cnt);
        for (uint32_t a = 0; a < cnt; ++a) {
            __builtin_prefetch(L + xs[a]);
            __builtin_prefetch(items + xs[a]);
        }
    };
    // The farther stage: x's neighbour list (from `across`, or its offsets and the start of its CSR list,
    // a guess), its label and point.
    auto prefetch_item = [&](uint32_t x) {
        if (across) {
            __builtin_prefetch(across + 3ull * x);
        } else {
            __builtin_prefetch(nb_off + x);
            __builtin_prefetch(nb + static_cast<size_t>(x * mean_degree));
        }
        __builtin_prefetch(L + x);
        __builtin_prefetch(items + x);
    };
    auto run_part = [&](uint32_t p) {
        uint64_t* bits_of = &cur[size_t(p) * words];
        for (uint32_t w = 0; w < words; ++w)
            while (bits_of[w]) {
                const uint64_t bits = bits_of[w];
                bits_of[w] = bits & (bits - 1);
                const uint32_t i = w * 64 + static_cast<uint32_t>(__builtin_ctzll(bits));
                // The next two flagged items of this word (at a word's end the prefetch is skipped).
                if (const uint64_t rest = bits_of[w]) {
                    const uint32_t n1 = w * 64 + static_cast<uint32_t>(__builtin_ctzll(rest));
                    prefetch_neighbours(n1);
                    // What can_leave() reads first for a triangle that moves (its `across` entries
                    // are n1's neighbour list, just read).
                    if (across) __builtin_prefetch(g.corners + 3ull * n1);
                    if (const uint64_t rest2 = rest & (rest - 1))
                        prefetch_item(w * 64 + static_cast<uint32_t>(__builtin_ctzll(rest2)));
                }
                const uint32_t li = load(i);
                // Moved to another part by phase B since it was flagged: that part has it too.
                if (li == kInvalid || part_of(li) != p) continue;
                visit(p, i, li, std::false_type{});
            }
    };

    for (uint32_t pass = 1; pass <= opt.max_passes; ++pass) {
        for (PartState& ps : parts) {
            ps.moves = 0;
            ps.gain = 0;
            ps.iface.clear();
        }
        for_each_index(arena, kParts, run_part);
        // Phase B: edges between parts, in ascending item order.
        // Each part's list is ascending (it visits its items in order) and the parts' items are
        // distinct, so merging the lists gives the sorted union.
        std::vector<uint32_t>& iface = parts[kParts].iface;
        for (uint32_t p = 0; p < kParts; ++p) {
            const std::vector<uint32_t>& add = parts[p].iface;
            const size_t mid = iface.size();
            iface.insert(iface.end(), add.begin(), add.end());
            std::inplace_merge(iface.begin(), iface.begin() + static_cast<std::ptrdiff_t>(mid), iface.end());
        }
        // Serial and bound by memory latency: the list is known, so the lines of the items a few
        // places ahead are prefetched (their neighbours' labels and points two places ahead, the
        // items' own offsets, labels and points four ahead).
        for (size_t q = 0; q < iface.size(); ++q) {
            if (q + 2 < iface.size()) prefetch_neighbours(iface[q + 2]);
            if (q + 4 < iface.size()) prefetch_item(iface[q + 4]);
            const uint32_t i = iface[q];
            visit(kParts, i, load(i), std::true_type{});
        }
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
        if (pass == 1) std::fill(changed_flags.begin(), changed_flags.end(), uint8_t(0));
        for (uint32_t k : prev_list) changed[k] = 0;
        prev_list.clear();
        for (PartState& ps : parts) {
            for (uint32_t k : ps.changed) {
                changed[k] = kPrev;
                prev_list.push_back(k);
            }
            ps.changed.clear();
        }
        // Bound the dormant lists: past one entry per edge (stale ones pile up as items wake), wake
        // everyone. (A bound of n entries was too tight with many clusters or many neighbours per
        // item: with an item filed under two or three clusters it overflowed every pass and woke every
        // boundary item, measured at 100k clusters on the 1M torus and on coarse graphs.)
        size_t filed = 0;
        for (const PartState& ps : parts) filed += ps.dormant.size();
        if (filed > std::max<size_t>(n, g.num_links / 2)) {
            for (PartState& ps : parts) {
                for (const Dormant& d : ps.dormant) {
                    const uint32_t ld = L[d.item];
                    if (ld != kInvalid) own[size_t(part_of(ld)) * words + (d.item >> 6)] |= 1ull << (d.item & 63);
                }
                ps.dormant.clear();
            }
            std::fill(dormant_head.begin(), dormant_head.end(), kInvalid);
        }
        // Next pass: own plus the foreign lists, filed by the item's label now (phase B may have moved
        // it to another part since: then it flagged it there too, and the part it left would skip it).
        // `cur` is all zero now (every flag was cleared when visited): it becomes the next `own`.
        for (PartState& ps : parts) {
            for (uint32_t x : ps.foreign) {
                const uint32_t lx = L[x];
                if (lx != kInvalid) own[size_t(part_of(lx)) * words + (x >> 6)] |= 1ull << (x & 63);
            }
            ps.foreign.clear();
        }
        cur.swap(own);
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
    const NeighbourReader nbrs_of(g);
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
            w += g.weight(x);
            uint32_t buf[3], cnt;
            const uint32_t* ns = nbrs_of(x, buf, cnt);
            for (uint32_t a = 0; a < cnt; ++a) {
                const uint32_t y = ns[a];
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

namespace {
// F of eq. 7 from sums already made for `labels`.
double energy_of(const ItemGraph& g, const std::vector<uint32_t>& labels, const Sums& sums) {
    // Two passes (centroids, then squared distances): no cancellation far from the origin.
    double f = 0;
    for (uint32_t i = 0; i < g.num_items(); ++i) {
        const uint32_t k = labels[i];
        if (k == kInvalid) continue;
        f += item_energy(g, i, sums.centre[k]);
    }
    return f;
}

// F of eq. 7 from scratch; the sums in parallel in `arena` when given (the same bits either way).
double energy(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters,
              tbb::task_arena* arena) {
    Sums sums;
    sums.init(g, labels, num_clusters, arena);
    return energy_of(g, labels, sums);
}
}  // namespace

double energy(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters) {
    return energy(g, labels, num_clusters, nullptr);
}

namespace {

struct Components {
    uint32_t count = 0;
    std::vector<uint32_t> of_item;         // kInvalid for items that can carry no cluster
    std::vector<uint32_t> offsets, items;  // component -> its items, ascending
    std::vector<double> weight;
    /// Input items per component when the graph is a coarse one (empty: one per item). allocate()
    /// caps a component's clusters at this.
    std::vector<uint32_t> fine_size;
};

Components find_components(const ItemGraph& g) {
    Components c;
    const uint32_t n = g.num_items();
    huge_assign(c.of_item, n, kInvalid);
    // Breadth-first; the queue of one component is its item list, which is concatenated in `items`
    // and then sorted per component (ascending: the seeding below depends on a fixed order).
    huge_assign(c.items, n, 0u);
    const NeighbourReader nbrs_of(g);
    uint32_t tail = 0;
    c.offsets.push_back(0);
    for (uint32_t i = 0; i < n; ++i) {
        if (c.of_item[i] != kInvalid || g.weight(i) <= 0) continue;
        const uint32_t id = c.count++, start = tail;
        double w = 0;
        c.of_item[i] = id;
        c.items[tail++] = i;
        for (uint32_t head = start; head < tail; ++head) {
            const uint32_t x = c.items[head];
            w += g.weight(x);
            uint32_t buf[3], cnt;
            const uint32_t* ns = nbrs_of(x, buf, cnt);
            for (uint32_t a = 0; a < cnt; ++a) {
                const uint32_t y = ns[a];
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
    auto size = [&](uint32_t k) { return c.fine_size.empty() ? c.offsets[k + 1] - c.offsets[k] : c.fine_size[k]; };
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
            // Weights that overflowed (coordinates near the float limit) give inf / inf: no quota, the
            // largest-remainder pass below still hands out exactly num_clusters.
            if (!std::isfinite(quota[k]) || quota[k] < 0) quota[k] = 0.0;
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
    for (uint32_t q = 0; q < size; ++q) cum[q] = (acc += g.weight(items[q]));
    for (uint32_t s = 0; s < count; ++s) {
        const double u = rng.unit() * acc;
        uint32_t q = static_cast<uint32_t>(std::upper_bound(cum.begin(), cum.end(), u) - cum.begin());
        if (q >= size) q = size - 1;
        while (labels[items[q]] != kInvalid) q = q + 1 == size ? 0 : q + 1;
        labels[items[q]] = next_label++;
    }
}

// Bit b of a 10-bit x moved to bit 3b, for every x (a table: a third of morton30's work before).
struct Spread10 {
    uint32_t v[1024];
    constexpr Spread10() : v() {
        for (uint32_t x = 0; x < 1024; ++x)
            for (uint32_t b = 0; b < 10; ++b) v[x] |= ((x >> b) & 1u) << (3 * b);
    }
};
constexpr Spread10 kSpread10{};

// Morton code of a point quantized to 10 bits per axis inside the box [lo, lo + 1023/scale]: bit b of
// axis k at position 3b + 2 - k (x highest).
inline uint64_t morton30(const float* p, const double* lo, double scale) {
    uint64_t q[3];
    for (int k = 0; k < 3; ++k) {
        // Written so that a NaN (a non-finite point or box) lands in cell 0 instead of an undefined cast.
        const double x = (p[k] - lo[k]) * scale;
        q[k] = kSpread10.v[x > 0 ? static_cast<uint32_t>(x < 1023.0 ? x : 1023.0) : 0u];
    }
    return (q[0] << 2) | (q[1] << 1) | q[2];
}

// Seeds spread evenly (5.4, improved): the component's items in Morton order, cut into `count` strata
// of equal weight, one seed at a random point of each stratum. Consecutive strata are nearby pieces of
// surface, so seeds end up about one cluster diameter apart, each amid about its share of weight.
void spread_seeds(const ItemGraph& g, const uint32_t* items, uint32_t size, uint32_t count, Rng& rng,
                  std::vector<uint32_t>& labels, uint32_t& next_label, std::vector<uint64_t>& keys,
                  std::vector<uint64_t>& tmp, tbb::task_arena& arena) {
    if (count == 0) return;
    if (count >= size) {
        for (uint32_t q = 0; q < size; ++q) labels[items[q]] = next_label++;
        return;
    }
    // Bounding box and keys in fixed chunks on the arena (min / max are exact: any split gives the
    // same box).
    constexpr uint32_t kChunk = 65536;
    const uint32_t chunks = (size + kChunk - 1) / kChunk;
    std::vector<double> box(6ull * chunks);
    auto for_chunks = [&](auto&& f) {
        if (chunks == 1) return f(0u, 0u, size);
        for_each_index(arena, chunks, [&](uint32_t c) { f(c, c * kChunk, std::min(size, (c + 1) * kChunk)); });
    };
    for_chunks([&](uint32_t c, uint32_t b, uint32_t e) {
        double* bx = &box[6ull * c];
        for (int k = 0; k < 3; ++k) bx[k] = 1e300, bx[3 + k] = -1e300;
        for (uint32_t q = b; q < e; ++q)
            for (int k = 0; k < 3; ++k) {
                bx[k] = std::min(bx[k], double(g.point(items[q])[k]));
                bx[3 + k] = std::max(bx[3 + k], double(g.point(items[q])[k]));
            }
    });
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (uint32_t c = 0; c < chunks; ++c)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], box[6ull * c + k]);
            hi[k] = std::max(hi[k], box[6ull * c + 3 + k]);
        }
    const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
    const double scale = ext > 0 ? 1023.0 / ext : 0.0;
    // Key: 30-bit Morton code above the position in `items`; LSD radix sort on the code (3 x 10 bits),
    // stable, so equal codes keep ascending positions: one fixed order. The three histograms are
    // counted in one read.
    huge_assign(keys, size, uint64_t(0));
    huge_assign(tmp, size, uint64_t(0));
    for_chunks([&](uint32_t, uint32_t b, uint32_t e) {
        for (uint32_t q = b; q < e; ++q) keys[q] = (morton30(g.point(items[q]), lo, scale) << 32) | q;
    });
    std::vector<uint32_t> bucket(3 * 1025, 0);
    for (uint32_t q = 0; q < size; ++q) {
        const uint64_t key = keys[q];
        ++bucket[((key >> 32) & 1023u) + 1];
        ++bucket[1025 + ((key >> 42) & 1023u) + 1];
        ++bucket[2050 + ((key >> 52) & 1023u) + 1];
    }
    for (int pass = 0; pass < 3; ++pass) {
        uint32_t* bk = &bucket[1025 * pass];
        const int shift = 32 + 10 * pass;
        for (int d = 0; d < 1024; ++d) bk[d + 1] += bk[d];
        for (uint32_t q = 0; q < size; ++q) tmp[bk[(keys[q] >> shift) & 1023u]++] = keys[q];
        keys.swap(tmp);
    }
    auto item_at = [&](uint32_t r) { return items[static_cast<uint32_t>(keys[r])]; };
    double total = 0;
    for (uint32_t q = 0; q < size; ++q) total += g.weight(items[q]);
    const double step = total / count;
    double acc = 0, target = rng.unit() * step;
    uint32_t made = 0;
    for (uint32_t q = 0; q < size && made < count; ++q) {
        acc += g.weight(item_at(q));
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

// Multilevel start (an addition to 5.4, not in the paper): the item graph is coarsened into aggregates
// of a few adjacent items; the clustering is initialized and minimized on the coarse graph, where a
// pass costs a fraction of a fine one and moves a boundary further, then projected to the finer graph,
// whose minimization starts close to convergence. The energy terms of an aggregate A are exact: for a
// cluster centroid c, sum_{j in A} rho_j |gamma_j - c|^2 = W |P - c|^2 + const with W = sum rho_j and
// P = sum rho_j gamma_j / W, and the constant does not depend on the labels; so eq. 10 on the coarse
// graph is eq. 10 on the fine items moved together. A connected coarse cluster projects to a connected
// fine one (each aggregate is connected, and coarse edges are fine edges).
struct Level {
    ItemGraph g;                       ///< the aggregates (local_search connectivity test)
    std::vector<uint32_t> up;          ///< item of the next finer graph -> its aggregate
    std::vector<uint32_t> fine_count;  ///< input items per aggregate
};

// One greedy sweep in item order: an item whose neighbours are all free takes them (a star: connected);
// the items left over, each next to a star, join the smallest adjacent aggregate (ties: the lower id).
// Items of the input graph: stars of 4 triangles, or 7 vertices, ~5 and ~9 with the joiners.
// fine_below: input items per item of g (null: one each). Fewer than min_aggregates stars: the level
// would not be used (cluster() drops it), so it is not built; out.g is left empty.
void aggregate(const ItemGraph& g, const uint32_t* fine_below, uint32_t min_aggregates, Level& out,
               tbb::task_arena& arena) {
    const uint32_t n = g.num_items();
    const uint32_t* off = g.nbr_offsets.data();
    const NeighbourReader nbrs_of(g);
    // Stars are disjoint and a star holds its root and the root's neighbours, so there are at most
    // n / (1 + the least degree) of them (on coarse graphs, whose neighbour lists are distinct; the
    // input graph's may repeat a neighbour). Below min_aggregates, not even the sweep is needed.
    if (g.local_search && n > 0) {
        uint32_t least = std::numeric_limits<uint32_t>::max();
        for (uint32_t i = 0; i < n; ++i) least = std::min(least, off[i + 1] - off[i]);
        if (n / (uint64_t(least) + 1) < min_aggregates) return;
    }
    std::vector<uint32_t>& up = out.up;
    huge_assign(up, n, kInvalid);
    // Members are found from the star's centre (root) and a short list of joiners, not a full member
    // array: fresh memory is what costs most on the target machine.
    std::vector<uint32_t> root;
    root.reserve(n / 4 + 1);
    for (uint32_t i = 0; i < n; ++i) {
        if (up[i] != kInvalid) continue;
        bool free = true;
        uint32_t buf[3], cnt;
        const uint32_t* ns = nbrs_of(i, buf, cnt);
        for (uint32_t a = 0; a < cnt && free; ++a) free = up[ns[a]] == kInvalid;
        if (!free) continue;
        const uint32_t id = static_cast<uint32_t>(root.size());
        up[i] = id;
        for (uint32_t a = 0; a < cnt; ++a) up[ns[a]] = id;
        root.push_back(i);
    }
    const uint32_t m = static_cast<uint32_t>(root.size());
    // The joiners below only join stars: m is the final number of aggregates.
    if (m < min_aggregates) return;
    std::vector<uint32_t> size(m, 1);
    for (uint32_t a = 0; a < m; ++a) {  // a star's leaves (a repeated neighbour counts once)
        uint32_t buf[3], cnt;
        const uint32_t* ns = nbrs_of(root[a], buf, cnt);
        for (uint32_t e = 0; e < cnt; ++e) {
            bool first = ns[e] != root[a];
            for (uint32_t q = 0; q < e && first; ++q) first = ns[q] != ns[e];
            size[a] += first;
        }
    }
    std::vector<uint32_t> joiner, joiner_of;  // in item order
    for (uint32_t i = 0; i < n; ++i) {
        if (up[i] != kInvalid) continue;
        // Not free when its turn came: some neighbour was already in an aggregate, and still is.
        uint32_t best = kInvalid;
        uint32_t buf[3], cnt;
        const uint32_t* ns = nbrs_of(i, buf, cnt);
        for (uint32_t a = 0; a < cnt; ++a) {
            const uint32_t b = up[ns[a]];
            if (b != kInvalid && (best == kInvalid || size[b] < size[best] || (size[b] == size[best] && b < best)))
                best = b;
        }
        assert(best != kInvalid);
        up[i] = best;
        ++size[best];
        joiner.push_back(i);
        joiner_of.push_back(best);
    }
    // Joiners grouped by aggregate (counting sort; stable, so in item order).
    std::vector<uint32_t> joff(size_t(m) + 1, 0), jmem(joiner.size());
    for (uint32_t b : joiner_of) ++joff[b + 1];
    for (uint32_t a = 0; a < m; ++a) joff[a + 1] += joff[a];
    {
        std::vector<uint32_t> fill(joff.begin(), joff.end() - 1);
        for (size_t q = 0; q < joiner.size(); ++q) jmem[fill[joiner_of[q]]++] = joiner[q];
    }
    ItemGraph& cg = out.g;
    cg.kind = g.kind;
    cg.local_search = true;
    huge_assign(cg.item, m, ItemGraph::Item{{0.f, 0.f, 0.f}, 0.f});
    out.fine_count.assign(m, 0);
    huge_assign(cg.nbr_offsets, size_t(m) + 1, 0u);
    // The aggregates' points, weights and neighbour lists in fixed chunks in parallel (each chunk lists
    // its neighbours apart, then the lists are joined in chunk order): the same graph for any thread
    // count.
    constexpr uint32_t kChunk = 4096;
    const uint32_t chunks = (m + kChunk - 1) / kChunk;
    std::vector<std::vector<uint32_t>> chunk_nbrs(chunks);
    auto build = [&](uint32_t c) {
        std::vector<uint32_t>& list = chunk_nbrs[c];
        list.reserve(size_t(kChunk) * 8);
        for (uint32_t a = c * kChunk, a_end = std::min(m, a + kChunk); a < a_end; ++a) {
            double w = 0, s[3] = {0, 0, 0}, u[3] = {0, 0, 0};
            uint32_t count = 0, members = 0;
            const size_t start = list.size();
            auto take = [&](uint32_t x) {
                const double wx = g.weight(x);
                const float* p = g.point(x);
                w += wx;
                for (int k = 0; k < 3; ++k) {
                    s[k] += wx * p[k];
                    u[k] += p[k];
                }
                count += fine_below ? fine_below[x] : 1u;
                ++members;
                uint32_t buf[3], cnt;
                const uint32_t* ns = nbrs_of(x, buf, cnt);
                for (uint32_t e = 0; e < cnt; ++e) {
                    const uint32_t b = up[ns[e]];
                    if (b == a) continue;
                    bool seen = false;
                    for (size_t r = start; r < list.size() && !seen; ++r) seen = list[r] == b;
                    if (!seen) list.push_back(b);
                }
            };
            const uint32_t r = root[a];
            take(r);
            uint32_t rbuf[3], rcnt;
            const uint32_t* rs = nbrs_of(r, rbuf, rcnt);
            for (uint32_t e = 0; e < rcnt; ++e) {
                bool first = rs[e] != r;
                for (uint32_t q = 0; q < e && first; ++q) first = rs[q] != rs[e];
                if (first) take(rs[e]);
            }
            for (uint32_t q = joff[a]; q < joff[a + 1]; ++q) take(jmem[q]);
            assert(members == size[a]);
            ItemGraph::Item& it = cg.item[a];
            // Weights that overflowed (coordinates near the float limit) would make the weighted mean
            // NaN; the plain mean of the members stays finite.
            const bool weighted = w > 0 && std::isfinite(w) && std::isfinite(s[0] + s[1] + s[2]);
            const double inv = 1.0 / (weighted ? w : double(members));
            for (int k = 0; k < 3; ++k) it.p[k] = static_cast<float>((weighted ? s[k] : u[k]) * inv);
            it.w = static_cast<float>(w);
            out.fine_count[a] = count;
            cg.nbr_offsets[a + 1] = static_cast<uint32_t>(list.size() - start);  // a count, summed below
        }
    };
    for_each_index(arena, chunks, build);
    for (uint32_t a = 0; a < m; ++a) cg.nbr_offsets[a + 1] += cg.nbr_offsets[a];
    huge_assign(cg.nbrs, cg.nbr_offsets[m], 0u);
    for_each_index(arena, chunks, [&](uint32_t c) {
        std::copy(chunk_nbrs[c].begin(), chunk_nbrs[c].end(), cg.nbrs.begin() + cg.nbr_offsets[c * kChunk]);
        std::vector<uint32_t>().swap(chunk_nbrs[c]);
    });
    cg.num_links = cg.nbrs.size();
}

// True if every non-empty cluster is one connected piece (5.5's check, the common case: the local test
// keeps clusters connected). One breadth-first search per cluster from its first item, clusters in
// parallel: each search only marks items of its own cluster, so they never write the same byte.
// Also tells whether some cluster is empty and how many items carry a label (the counts it makes
// anyway), so that cluster() need not scan the labels again for those.
struct ConnectedCheck {
    bool connected = true, any_empty = false;
    uint64_t labelled = 0;
};
ConnectedCheck all_connected(const ItemGraph& g, const std::vector<uint32_t>& labels, uint32_t num_clusters,
                             int threads) {
    const uint32_t n = g.num_items();
    std::vector<uint32_t> first(num_clusters, kInvalid), size(num_clusters, 0);
    ConnectedCheck res;
    for (uint32_t i = 0; i < n; ++i) {
        const uint32_t k = labels[i];
        if (k == kInvalid) continue;
        if (first[k] == kInvalid) first[k] = i;
        ++size[k];
    }
    for (uint32_t k = 0; k < num_clusters; ++k) {
        res.labelled += size[k];
        res.any_empty = res.any_empty || size[k] == 0;
    }
    std::vector<uint8_t> seen;
    huge_assign(seen, n, uint8_t(0));
    constexpr uint32_t kChunk = 256;
    const uint32_t chunks = (num_clusters + kChunk - 1) / kChunk;
    std::vector<uint8_t> ok(chunks, 1);
    const NeighbourReader nbrs_of(g);
    tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<uint32_t>(0, chunks, 1),
            [&](const tbb::blocked_range<uint32_t>& r) {
                std::vector<uint32_t> queue;
                for (uint32_t c = r.begin(); c < r.end(); ++c) {
                    const uint32_t end = std::min(num_clusters, (c + 1) * kChunk);
                    for (uint32_t k = c * kChunk; k < end && ok[c]; ++k) {
                        if (first[k] == kInvalid) continue;
                        queue.clear();
                        queue.push_back(first[k]);
                        seen[first[k]] = 1;
                        for (size_t h = 0; h < queue.size(); ++h) {
                            const uint32_t x = queue[h];
                            uint32_t buf[3], cnt;
                            const uint32_t* ns = nbrs_of(x, buf, cnt);
                            for (uint32_t a = 0; a < cnt; ++a) {
                                const uint32_t y = ns[a];
                                if (labels[y] == k && !seen[y]) {
                                    seen[y] = 1;
                                    queue.push_back(y);
                                }
                            }
                        }
                        if (queue.size() != size[k]) ok[c] = 0;
                    }
                }
            },
            tbb::simple_partitioner());
    });
    res.connected = std::find(ok.begin(), ok.end(), 0) == ok.end();
    return res;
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
        if (sums.count(e) != 0) continue;
        uint32_t big = kInvalid;
        for (uint32_t k = 0; k < num_clusters; ++k)
            if (sums.count(k) > 1 && (big == kInvalid || sums.centre[k].s > sums.centre[big].s)) big = k;
        if (big == kInvalid) break;
        const double cx = sums.centre[big].x, cy = sums.centre[big].y, cz = sums.centre[big].z;
        uint32_t far = kInvalid;
        double best = -1;
        for (uint32_t i = 0; i < g.num_items(); ++i) {
            if (labels[i] != big) continue;
            const float* p = g.point(i);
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
    // Multilevel start: levels[0] coarsens g, levels[l] coarsens levels[l - 1]; a level is kept while
    // it leaves at least kItemsPerCluster aggregates per cluster (fewer: the coarse clusters would be
    // too rough to start from; 8 against 6 and 12, measured on the 1M torus at N = 1k and 10k and on
    // the Dragon at 20k). With too few items per cluster, g alone is used, as before.
    //
    // Only on surfaces with no more handles and holes than pieces (Euler characteristic V - E + F >= 0):
    // on the Dragon (genus 55) the start from coarse clusters left more small handles inside clusters'
    // reach but not swallowed (genus out 20 against 12 at seeds 1 and 2), and the Hausdorff distance
    // went from 0.68-0.83 % to 1.05-1.91 % of the diagonal (seeds 0 to 2, N = 20000).
    // Holes lower chi too (chi = 2c - 2g - b), so scans of genus 0 or 1 with holes get no levels. A gate
    // on the genus instead (levels at g <= 1, b counted from the boundary edges) was measured and not
    // kept: same bytes on face_scan, camelhead, lion, ogre, truck, dragon_vrip_res2 (their gate did not
    // change), but bunny_zipper -> 300 went from 22.13 / 51.46 / .895 / H 3.394 % to 20.80 / 51.15 /
    // .891 / 3.778 % (seeds 0-5: mean H 3.46 -> 3.66 %, one seed 5.17 %) and -> 1000 from H 1.406 to
    // 1.665 %, with the same F (within 0.06 %): the boundary placement and repair downstream, not the
    // clustering, are what moved. On the 1M torus with 208 holes, genus 1: -> 1k minimize 2.43 -> 1.43
    // G instructions (callgrind, 1 thread) but H 1.51 -> 5.04 % at seed 0 (both runs through the dual's
    // fallback; seeds 1-3 better, 2.08 / 2.13 / 1.51 -> 1.63 / 1.94 / 1.68 %), -> 10k minimize 2.29 ->
    // 2.01 G with H within +0.7 / -6 / -5 % (seeds 0-2).
    int64_t referenced = 0;
    for (uint32_t v = 0; v < adj.num_vertices; ++v) referenced += adj.vt_offsets[v + 1] > adj.vt_offsets[v];
    const int64_t euler = referenced - int64_t(adj.num_edges) + int64_t(adj.num_triangles);
    const size_t kMaxLevels = euler >= 0 ? 4 : 0;
    constexpr uint64_t kItemsPerCluster = 8, kCoarsenIf = 2 * kItemsPerCluster;
    std::vector<Level> levels;
    levels.reserve(kMaxLevels);
    tbb::task_arena arena(options.threads > 0 ? options.threads : tbb::task_arena::automatic);
    auto graph_at = [&](size_t l) -> const ItemGraph& { return l == 0 ? g : levels[l - 1].g; };
    while (levels.size() < kMaxLevels && graph_at(levels.size()).num_items() >= kCoarsenIf * num_clusters) {
        const uint32_t* below = levels.empty() ? nullptr : levels.back().fine_count.data();
        levels.emplace_back();
        const auto keep_at = static_cast<uint32_t>(std::min<uint64_t>(kItemsPerCluster * num_clusters, UINT32_MAX));
        aggregate(graph_at(levels.size() - 1), below, keep_at, levels.back(), arena);
        if (levels.back().g.num_items() < kItemsPerCluster * num_clusters) {
            levels.pop_back();
            break;
        }
    }
    Components comps;
    std::vector<uint32_t> alloc;
    for (;;) {
        const ItemGraph& cg = graph_at(levels.size());
        comps = find_components(cg);
        uint64_t eligible = comps.items.size();
        if (!levels.empty()) {
            const std::vector<uint32_t>& fc = levels.back().fine_count;
            comps.fine_size.assign(comps.count, 0);
            eligible = 0;
            for (uint32_t c = 0; c < comps.count; ++c) {
                for (uint32_t q = comps.offsets[c]; q < comps.offsets[c + 1]; ++q)
                    comps.fine_size[c] += fc[comps.items[q]];
                eligible += comps.fine_size[c];
            }
        }
        if (num_clusters > eligible)
            throw JobError("", "cannot make " + std::to_string(num_clusters) + " clusters from " +
                                   std::to_string(eligible) +
                                   (options.items == ItemKind::triangles ? " triangles" : " vertices") +
                                   " with nonzero area");
        alloc = allocate(comps, num_clusters);
        // A component given more clusters than it has aggregates (few large triangles): start one
        // level finer, down to g itself.
        bool fits = true;
        for (uint32_t c = 0; c < comps.count && !levels.empty(); ++c)
            fits = fits && alloc[c] <= comps.offsets[c + 1] - comps.offsets[c];
        if (fits) break;
        levels.pop_back();
    }
    const ItemGraph& top = graph_at(levels.size());
    st.components = comps.count;
    std::vector<uint32_t>& labels = out.cluster_of_item;
    std::vector<uint32_t> coarse_labels;
    std::vector<uint32_t>& top_labels = levels.empty() ? labels : coarse_labels;
    huge_assign(top_labels, top.num_items(), kInvalid);
    Rng rng{options.seed};
    uint32_t next_label = 0;
    std::vector<uint32_t> scratch;
    std::vector<uint64_t> keys, tmp;
    for (uint32_t c = 0; c < comps.count; ++c) {
        if (alloc[c] == 0) ++st.components_without_cluster;
        if (options.init == ClusterOptions::Init::spread_seeds) {
            spread_seeds(top, comps.items.data() + comps.offsets[c], comps.offsets[c + 1] - comps.offsets[c],
                         alloc[c], rng, top_labels, next_label, keys, tmp, arena);
            continue;
        }
        pick_seeds(top, comps.items.data() + comps.offsets[c], comps.offsets[c + 1] - comps.offsets[c],
                   alloc[c], options.init == ClusterOptions::Init::weighted_seeds, rng, top_labels, next_label,
                   scratch);
    }
    assert(next_label == num_clusters);
    if (options.init != ClusterOptions::Init::spread_seeds) {
        // Number the clusters in Morton order of their seeds, so that minimize()'s parts (ranges of
        // labels) are patches of surface and run in parallel with few edges between them.
        double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
        std::vector<uint64_t> key;
        for (uint32_t i = 0; i < top.num_items(); ++i)
            if (top_labels[i] != kInvalid)
                for (int k = 0; k < 3; ++k) {
                    lo[k] = std::min(lo[k], double(top.point(i)[k]));
                    hi[k] = std::max(hi[k], double(top.point(i)[k]));
                }
        const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
        for (uint32_t i = 0; i < top.num_items(); ++i)
            if (top_labels[i] != kInvalid)
                key.push_back((morton30(top.point(i), lo, ext > 0 ? 1023.0 / ext : 0.0) << 32) |
                              top_labels[i]);
        std::sort(key.begin(), key.end());
        std::vector<uint32_t> relabel(num_clusters);
        for (uint32_t q = 0; q < num_clusters; ++q) relabel[static_cast<uint32_t>(key[q])] = q;
        for (uint32_t& l : top_labels)
            if (l != kInvalid) l = relabel[l];
    }
    st.seconds_init = seconds_since(t);

    t = Clock::now();
    MinimizeOptions mo;
    mo.max_passes = options.max_passes;
    mo.threads = options.threads;
    mo.keep_connected = true;
    // Stop rules. Coarse levels (passes are cheap there) run to F changes below 5e-5 of F. The input
    // graph stops below 1.5e-4 rather than minimize()'s 8e-5: from the multilevel start it then ends
    // within -0.3 % to +0.16 % of the F the single level reached with 8e-5, in fewer passes (1M torus
    // at N = 1k and 10k, Dragon at 20k, seeds 0 to 2; 2e-4 gave up to +0.23 % at N = 1k). Without levels
    // (N = 100k on 1M items, or a negative Euler characteristic) minimize()'s 8e-5 stays: 1.5e-4 saved
    // one or two of 11 passes at 100k for +0.02 % of F, but changed the Dragon's clustering. (The tail
    // is a slow drift of all clusters at once: ~0.01 % of F per pass.)
    MinimizeOptions mc = mo;
    mc.rel_tolerance = 5e-5;
    if (!levels.empty()) mo.rel_tolerance = 1.5e-4;  // else minimize()'s own 8e-5, as before the levels
    MinimizeResult r = minimize(top, top_labels, num_clusters, levels.empty() ? mo : mc);
    st.passes += r.passes;
    st.moves += r.moves;
    // Down the levels: each item takes its aggregate's label, then the finer graph is minimized.
    std::vector<uint32_t> finer;
    for (size_t l = levels.size(); l-- > 0;) {
        std::vector<uint32_t>& dst = l == 0 ? labels : finer;
        const std::vector<uint32_t>& up = levels[l].up;
        std::vector<uint32_t> src;
        src.swap(coarse_labels);
        huge_assign(dst, up.size(), kInvalid);
        const uint32_t fine_n = static_cast<uint32_t>(up.size());
        arena.execute([&] {
            tbb::parallel_for(tbb::blocked_range<uint32_t>(0, fine_n, 16384),
                              [&](const tbb::blocked_range<uint32_t>& r) {
                                  for (uint32_t i = r.begin(); i < r.end(); ++i) dst[i] = src[up[i]];
                              });
        });
        r = minimize(graph_at(l), dst, num_clusters, l == 0 ? mo : mc);
        st.passes += r.passes;
        st.moves += r.moves;
        if (l > 0) coarse_labels.swap(finer);
    }
    levels.clear();
    st.seconds_minimize = seconds_since(t);
    progress(0.8);

    // 5.5 safety net: the local test keeps clusters connected, but repair anyway if one is not (largest
    // piece stays, the rest regrows), and re-seed any empty cluster so exactly N remain.
    t = Clock::now();
    bool settled = false;  // labels unchanged since the last check (then `check` counts them)
    ConnectedCheck check;
    for (uint32_t round = 0; round < 32; ++round) {
        check = all_connected(g, labels, num_clusters, options.threads);
        const uint64_t removed = check.connected ? 0 : split_disconnected(g, labels, num_clusters);
        // A split keeps each cluster's largest piece: it never empties one, so the check's count holds.
        const uint32_t reseeded = check.any_empty ? reseed_empty(g, labels, num_clusters) : 0;
        if (removed == 0 && reseeded == 0) {
            settled = true;
            break;
        }
        ++st.connectivity_rounds;
        r = minimize(g, labels, num_clusters, mo);
        st.passes += r.passes;
        st.moves += r.moves;
    }
    st.seconds_connectivity = seconds_since(t);
    if (settled)
        st.items_without_cluster = g.num_items() - check.labelled;
    else
        for (uint32_t i = 0; i < g.num_items(); ++i) st.items_without_cluster += labels[i] == kInvalid;
    st.energy = energy(g, labels, num_clusters, &arena);
    progress(1.0);
    return out;
}

}  // namespace meshcvd
