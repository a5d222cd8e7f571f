#include "adjacency.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <atomic>
#include <cassert>

#include "cluster_memory.hpp"

namespace meshcvd {

namespace {
// Vertices per chunk of the parallel passes: fixed, so the result is the same at any thread count.
constexpr uint32_t kAdjGrain = 8192;

// False for a corner repeating an earlier corner's index: a triangle enters a vertex's list once.
inline bool first_of_its_index(const uint32_t* T, uint32_t t, uint32_t c) {
    return c == 0 || (T[3 * t + c] != T[3 * t] && (c == 1 || T[3 * t + 2] != T[3 * t + 1]));
}

// vertex -> triangles (each triangle once per distinct corner, ascending), and, when lo_count is
// given, the number of half-edges whose lower vertex is v, in lo_count[v + 1] (prefix-summed, so
// lo_count[v] is where v's half-edges start). The triangles are split into two fixed halves, each
// counted and filled into its own part of every vertex's list: the lists come out ascending and the
// same at any thread count, with both halves running at once.
void vertex_triangles_two_halves(uint32_t nv, const uint32_t* T, uint32_t nf, std::vector<uint32_t>& offsets,
                                 std::vector<uint32_t>& tris, std::vector<uint32_t>* lo_count) {
    const uint32_t mid = nf / 2;
    // Scratch per vertex, in one block (one large allocation takes huge pages, see cluster_memory.hpp):
    // the second half's corner counts (later its fill cursors), and its lower-vertex half-edge counts.
    std::vector<uint32_t> scratch;
    huge_assign(scratch, size_t(nv) * (lo_count ? 2 : 1), 0u);
    uint32_t* second = scratch.data();
    uint32_t* lo_second = lo_count ? scratch.data() + nv : nullptr;
    huge_assign(offsets, size_t(nv) + 1, 0u);
    if (lo_count) huge_assign(*lo_count, size_t(nv) + 1, 0u);
    auto count = [&](uint32_t b, uint32_t e, uint32_t* cnt, uint32_t* lo) {
        for (uint32_t t = b; t < e; ++t)
            for (uint32_t c = 0; c < 3; ++c) {
                if (first_of_its_index(T, t, c)) ++cnt[T[3 * t + c]];
                if (lo) ++lo[std::min(T[3 * t + c], T[3 * t + (c + 1) % 3])];
            }
    };
    tbb::parallel_invoke([&] { count(0, mid, offsets.data() + 1, lo_count ? lo_count->data() + 1 : nullptr); },
                         [&] { count(mid, nf, second, lo_second); });
    const uint32_t run = two_half_prefix(offsets.data(), second, nv);
    if (lo_count) {
        uint32_t lo_run = 0;
        for (uint32_t v = 0; v < nv; ++v) {
            const uint32_t l = (*lo_count)[v + 1] + lo_second[v];
            (*lo_count)[v] = lo_run;
            lo_run += l;
        }
        (*lo_count)[nv] = lo_run;
    }
    huge_assign(tris, size_t(run), 0u);
    auto fill = [&](uint32_t b, uint32_t e, uint32_t* cur) {
        for (uint32_t t = b; t < e; ++t)
            for (uint32_t c = 0; c < 3; ++c)
                if (first_of_its_index(T, t, c)) tris[cur[T[3 * t + c]]++] = t;
    };
    tbb::parallel_invoke([&] { fill(0, mid, offsets.data()); }, [&] { fill(mid, nf, second); });
    // Now second[v] is the end of v's list, the start of the next one's.
    offsets[0] = 0;
    for (uint32_t v = 0; v < nv; ++v) offsets[v + 1] = second[v];
}

}  // namespace

void build_vertex_triangles(const Mesh& mesh, std::vector<uint32_t>& offsets, std::vector<uint32_t>& tris) {
    build_vertex_triangles(static_cast<uint32_t>(mesh.num_vertices()), mesh.triangles, offsets, tris);
}

void build_vertex_triangles(uint32_t nv, const std::vector<uint32_t>& triangles, std::vector<uint32_t>& offsets,
                            std::vector<uint32_t>& tris) {
    vertex_triangles_two_halves(nv, triangles.data(), static_cast<uint32_t>(triangles.size() / 3), offsets,
                                tris, nullptr);
}

void build_vertex_triangles(uint32_t num_vertices, const uint32_t* triangles, uint32_t num_triangles,
                            std::vector<uint32_t>& offsets, std::vector<uint32_t>& tris) {
    vertex_triangles_two_halves(num_vertices, triangles, num_triangles, offsets, tris, nullptr);
}

Adjacency build_adjacency(const Mesh& mesh) {
    return build_adjacency(static_cast<uint32_t>(mesh.num_vertices()), mesh.triangles);
}

namespace {

template <bool kCheck>
Adjacency build_adjacency_impl(uint32_t num_vertices, const std::vector<uint32_t>& triangles,
                               AdjacencyChecks* checks) {
    Adjacency a;
    const uint32_t nv = a.num_vertices = num_vertices;
    const uint32_t nf = a.num_triangles = static_cast<uint32_t>(triangles.size() / 3);
    const uint32_t* T = triangles.data();
    // Half-edge h = 3t + i goes from corner i to corner i+1. Its bucket is its lower vertex; off[v] is
    // where v's bucket starts (counted with the vertex -> triangles lists).
    std::vector<uint32_t> off;
    const uint32_t nh = 3 * nf;
    // The arrays sized by the triangle count alone are allocated while passes that do not use them run:
    // an assign touches its fresh pages serially (slow to fault in on a VM, see cluster_memory.hpp), and
    // so, given a second thread, it no longer holds up the parallel passes. The arrays are the same.
    tbb::parallel_invoke([&] { vertex_triangles_two_halves(nv, T, nf, a.vt_offsets, a.vt_tris, &off); },
                         [&] { huge_assign(a.et_tris, nh, 0u); });

    // Each bucket, gathered from the vertex's triangles as keys (higher vertex, half-edge) and sorted:
    // that is the order of edges by (lower vertex, higher vertex) and, within an edge, of triangles.
    // Edges are numbered in that order, so a vertex's first edge id is the count of edges of the
    // vertices before it. Two passes over fixed vertex chunks (sort and count, prefix sum, write): every
    // write depends only on the mesh, never on the thread count or scheduling. et_tris is the bucket
    // order itself (bucket v starts at off[v]), so the sorted half-edges wait in et_tris between the
    // passes (the second turns them into triangles): no array of keys (8 B per half-edge, 384 MB of
    // fresh pages for 16M triangles, at the clean-up's peak).
    const uint32_t chunks = static_cast<uint32_t>((uint64_t(nv) + kAdjGrain - 1) / kAdjGrain);
    std::vector<uint32_t> first_edge(size_t(chunks) + 1, 0);
    auto higher = [T](uint32_t h) {
        const uint32_t t3 = h / 3 * 3;  // the half-edge's triangle's first corner
        return std::max(T[h], T[h - t3 == 2 ? t3 : h + 1]);
    };
    // Raw pointers captured by value: through captured references every store made the compiler reload
    // the vectors' data pointers in the inner loops (clean, which builds this, -8% instructions on the
    // 1M torus; the adjacency is identical).
    const uint32_t* VO = a.vt_offsets.data();
    const uint32_t* VT = a.vt_tris.data();
    uint32_t* ET = a.et_tris.data();
    const uint32_t* OFF = off.data();
    uint32_t* FE = first_edge.data();
    // As above: tri_edges and tri_neighbors are allocated while the buckets are sorted.
    auto sort_buckets = [=](uint32_t c) {
        const uint32_t v0 = c * kAdjGrain;
        const uint32_t v1 = static_cast<uint32_t>(std::min<uint64_t>(nv, uint64_t(v0) + kAdjGrain));
        // Keys on the stack for the usual bucket (a vertex of valence up to ~40), else on the heap.
        constexpr std::size_t kLocal = 128;
        uint64_t local[kLocal];
        std::vector<uint64_t> big;
        uint32_t count = 0;
        for (uint32_t v = v0; v < v1; ++v) {
            const uint32_t kb = VO[v], ke = VO[v + 1];
            uint64_t* keys = local;
            if (3 * std::size_t(ke - kb) > kLocal) {
                big.resize(3 * std::size_t(ke - kb));
                keys = big.data();
            }
            std::size_t n = 0;
            auto insert = [&](uint32_t p, uint32_t q, uint32_t h) {
                if (std::min(p, q) != v) return;
                const uint64_t key = uint64_t(std::max(p, q)) << 32 | h;
                // Insertion sort: buckets hold ~6 entries, arriving in half-edge order.
                std::size_t j = n++;
                while (j > 0 && keys[j - 1] > key) {
                    keys[j] = keys[j - 1];
                    --j;
                }
                keys[j] = key;
            };
            for (uint32_t k = kb; k < ke; ++k) {
                const uint32_t t = VT[k];
                const uint32_t x0 = T[3 * t], x1 = T[3 * t + 1], x2 = T[3 * t + 2];
                insert(x0, x1, 3 * t);
                insert(x1, x2, 3 * t + 1);
                insert(x2, x0, 3 * t + 2);
            }
            const uint32_t b = OFF[v];
            assert(b + n == OFF[v + 1]);
            for (std::size_t i = 0; i < n; ++i) {
                ET[b + i] = static_cast<uint32_t>(keys[i]);
                count += i == 0 || (keys[i] >> 32) != (keys[i - 1] >> 32);
            }
        }
        FE[c + 1] = count;
    };
    // Every half-edge is in one bucket: the neighbour across it is written with its edge, in the same
    // pass (a separate pass over the half-edges, reading each edge's triangles back, was a fifth of
    // the build).
    tbb::parallel_invoke([&] { tbb::parallel_for(uint32_t(0), chunks, sort_buckets); },
                         [&] {
                             huge_assign(a.tri_edges, nh, 0u);
                             huge_assign(a.tri_neighbors, nh, kInvalid);
                         });
    for (uint32_t c = 0; c < chunks; ++c) first_edge[c + 1] += first_edge[c];
    const uint32_t ne = first_edge[chunks];
    huge_assign(a.edge_verts, 2ull * ne, 0u);
    huge_assign(a.et_offsets, size_t(ne) + 1, 0u);
    uint32_t* EV = a.edge_verts.data();
    uint32_t* EO = a.et_offsets.data();
    uint32_t* TE = a.tri_edges.data();
    uint32_t* TN = a.tri_neighbors.data();
    // kCheck: per chunk, bit 0 an edge with more than two triangles, bit 1 a two-triangle edge run the
    // same way by both (read off the runs this pass finds anyway).
    std::vector<uint8_t> flags(kCheck ? chunks : 0, 0);
    uint8_t* FL = flags.data();
    tbb::parallel_for(uint32_t(0), chunks, [=](uint32_t c) {
        const uint32_t v0 = c * kAdjGrain;
        const uint32_t v1 = static_cast<uint32_t>(std::min<uint64_t>(nv, uint64_t(v0) + kAdjGrain));
        uint32_t edge = FE[c];
        // kCheck: an edge with more than two triangles; a two-triangle edge whose half-edges start at
        // the same vertex (run the same way).
        bool too_many = false, same_way = false;
        for (uint32_t v = v0; v < v1; ++v) {
            const uint32_t b = OFF[v], e = OFF[v + 1];
            uint32_t next_hv = b < e ? higher(ET[b]) : 0;
            for (uint32_t i = b; i < e;) {
                // One edge: the run of equal higher vertices, its half-edges ascending.
                const uint32_t h0 = ET[i], hv = next_hv;
                uint32_t j = i + 1;
                while (j < e && (next_hv = higher(ET[j])) == hv) ++j;
                EV[2ull * edge] = v;
                EV[2ull * edge + 1] = hv;
                EO[edge] = i;
                // Neighbours across a manifold edge of two distinct triangles; degenerate edges (a == b)
                // inside one triangle have degree 1 per triangle, and two half-edges of the same triangle
                // on one edge are not a neighbour relation.
                const uint32_t t0 = h0 / 3, t1 = j == i + 2 ? ET[i + 1] / 3 : t0;
                if constexpr (kCheck) {
                    too_many |= j > i + 2;
                    same_way |= j == i + 2 && T[h0] == T[ET[i + 1]];
                }
                for (uint32_t k = i; k < j; ++k) {
                    const uint32_t h = ET[k];
                    TE[h] = edge;
                    TN[h] = t0 == t1 ? kInvalid : h / 3 == t0 ? t1 : t0;
                    ET[k] = h / 3;
                }
                ++edge;
                i = j;
            }
        }
        if constexpr (kCheck) FL[c] = uint8_t(too_many | same_way << 1);
    });
    a.et_offsets[ne] = nh;
    a.num_edges = ne;
    if constexpr (kCheck) {
        uint8_t all = 0;
        for (uint8_t f : flags) all |= f;
        checks->at_most_two_per_edge = (all & 1) == 0;
        checks->consistent = (all & 2) == 0;
    }
    return a;
}

}  // namespace

Adjacency build_adjacency(uint32_t num_vertices, const std::vector<uint32_t>& triangles) {
    return build_adjacency_impl<false>(num_vertices, triangles, nullptr);
}

Adjacency build_adjacency(uint32_t num_vertices, const std::vector<uint32_t>& triangles, AdjacencyChecks& checks) {
    return build_adjacency_impl<true>(num_vertices, triangles, &checks);
}

void drop_edge_lists(Adjacency& a) {
    std::vector<uint32_t>().swap(a.tri_edges);
    std::vector<uint32_t>().swap(a.et_tris);
}

std::vector<uint8_t> boundary_half_edges(const Adjacency& a) {
    // Any boundary edge: a parallel scan (closed meshes, the usual case, read every edge) whose blocks
    // reduce with an OR the compiler vectorizes.
    using Range = tbb::blocked_range<uint32_t>;
    std::atomic<bool> any{false};
    const uint32_t* off = a.et_offsets.data();
    tbb::parallel_for(Range(0, a.num_edges, 8 * kAdjGrain), [off, &any](const Range& r) {
        if (any.load(std::memory_order_relaxed)) return;
        uint32_t one = 0;
        for (uint32_t e = r.begin(); e < r.end(); ++e) one |= off[e + 1] - off[e] == 1;
        if (one) any = true;
    });
    if (!any) return {};
    std::vector<uint8_t> b(3ull * a.num_triangles);
    tbb::parallel_for(Range(0, 3 * a.num_triangles, 3 * kAdjGrain), [&](const Range& r) {
        for (uint32_t h = r.begin(); h < r.end(); ++h) b[h] = a.edge_degree(a.tri_edges[h]) == 1;
    });
    return b;
}

}  // namespace meshcvd
