// Cleaning real-world input before clustering (see clean.hpp). Each defect is one pass over flat
// arrays; the neighbour relation across edges comes from a vertex -> triangles CSR (detail::
// vertex_triangles), and non-manifold configurations are cut by splitting vertices into one copy per
// fan of triangles, which removes non-manifold edges and vertices alike. Fast path: a mesh that is
// manifold once welded (nearly every real one) is checked, oriented and measured on one adjacency
// (adjacency.hpp), which is then handed on to the pipeline (detail::clean) instead of being rebuilt;
// its build also tells whether every edge has at most two triangles and whether the orientation is
// consistent (AdjacencyChecks), read off the edge runs it forms anyway. Components come from a
// parallel union-find; only a mesh with neighbours running a shared edge the same way (something to
// flip) takes the serial orienting search. Arrays handed over by the caller are remapped and compacted
// in place (no fresh pages: slow to fault in on the target VM). Hot loops capture raw pointers by
// value: through captured references every store forces the compiler to reload them.
#include "meshcvd/clean.hpp"

#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <cmath>
#include <cstring>
#include <memory>
#include <string>

#include "adjacency.hpp"
#include "adjacency_components.hpp"
#include "clean_detail.hpp"
#include "cluster_memory.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {
namespace {

using detail::corner_of;
using detail::runs;

// Fixed grain: outputs are written per index, so any split of the range gives the same result.
constexpr uint32_t kGrain = 2048;
// 3 * triangles must fit a 32-bit half-edge index.
constexpr uint64_t kMaxTriangles = (0xffffffffull - 3) / 3;

// Fixed chunks [c * kGrain, (c + 1) * kGrain): f(chunk, begin, end). Per-chunk results joined in chunk
// order are the same at any thread count.
template <class F>
void for_chunks(uint32_t n, const F& f) {
    const uint32_t chunks = static_cast<uint32_t>((uint64_t(n) + kGrain - 1) / kGrain);
    tbb::parallel_for(uint32_t(0), chunks, [&](uint32_t c) {
        f(c, c * kGrain, static_cast<uint32_t>(std::min<uint64_t>(n, (uint64_t(c) + 1) * kGrain)));
    });
}

uint32_t num_chunks(uint32_t n) {
    return static_cast<uint32_t>((uint64_t(n) + kGrain - 1) / kGrain);
}

uint64_t mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

// Bits identifying a coordinate for welding: -0 and +0 are the same position.
uint32_t coord_bits(float f) {
    uint32_t u;
    std::memcpy(&u, &f, sizeof u);
    return (u << 1) == 0 ? 0 : u;  // f == 0 exactly when only the sign bit may be set
}

std::size_t table_size(std::size_t n) {
    std::size_t cap = 16;
    while (cap < 2 * n) cap <<= 1;
    return cap;
}

// rep[v] = the lowest-index vertex at exactly v's position. A flat linear-probing table filled in
// parallel: a slot, once taken, always holds a vertex of the same position, and an equal vertex
// lowers it to the smaller index (compare-and-swap), so it ends at the position's lowest index
// whatever the order of insertion. Each vertex notes its slot (in rep) and reads the result back.
std::vector<uint32_t> weld_vertices(const float* P, uint32_t nv, uint64_t& welded) {
    std::vector<uint32_t> rep, table;
    huge_assign(rep, nv, 0u);
    huge_assign(table, table_size(nv), kInvalid);
    const std::size_t mask = table.size() - 1;
    uint32_t* tab = table.data();
    uint32_t* R = rep.data();
    auto slot_of = [=](uint32_t v) {
        const uint32_t x = coord_bits(P[3 * v]), y = coord_bits(P[3 * v + 1]), z = coord_bits(P[3 * v + 2]);
        return mix64((uint64_t(x) << 32 | y) ^ mix64(z + 0x9E3779B97F4A7C15ull)) & mask;
    };
    // The table is much larger than the caches and every vertex lands at random in it: the slot of the
    // vertex kPrefetch ahead is computed early and its cache line prefetched, so the misses overlap.
    // The slots are kept in rep (the first pass's own output) to be computed once.
    constexpr uint32_t kPrefetch = 16;
    // By value: the pointers stay in registers across the stores and compare-and-swaps.
    for_chunks(nv, [=](uint32_t, uint32_t begin, uint32_t end) {
        for (uint32_t v = begin; v < std::min(end, begin + kPrefetch); ++v) R[v] = static_cast<uint32_t>(slot_of(v));
        for (uint32_t v = begin; v < end; ++v) {
            if (v + kPrefetch < end) {
                const std::size_t ahead = slot_of(v + kPrefetch);
                R[v + kPrefetch] = static_cast<uint32_t>(ahead);
                __builtin_prefetch(&tab[ahead], 1);
            }
            const uint32_t x = coord_bits(P[3 * v]), y = coord_bits(P[3 * v + 1]), z = coord_bits(P[3 * v + 2]);
            std::size_t i = R[v];
            for (;;) {
                uint32_t u = __atomic_load_n(&tab[i], __ATOMIC_RELAXED);
                if (u == kInvalid) {
                    if (__atomic_compare_exchange_n(&tab[i], &u, v, false, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) break;
                    // Taken meanwhile: u now holds the taker; look at it as at any other.
                }
                if (coord_bits(P[3ull * u]) == x && coord_bits(P[3ull * u + 1]) == y &&
                    coord_bits(P[3ull * u + 2]) == z) {
                    while (v < u &&
                           !__atomic_compare_exchange_n(&tab[i], &u, v, false, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
                    }
                    break;
                }
                i = (i + 1) & mask;
            }
            R[v] = static_cast<uint32_t>(i);
        }
    });
    // Joined in chunk order after the parallel loop: all compare-and-swaps are finished.
    std::vector<uint32_t> count(num_chunks(nv), 0);
    uint32_t* cnt = count.data();
    for_chunks(nv, [=](uint32_t chunk, uint32_t begin, uint32_t end) {
        uint32_t c = 0;
        for (uint32_t v = begin; v < end; ++v) {
            if (v + kPrefetch < end) __builtin_prefetch(&tab[R[v + kPrefetch]]);
            R[v] = tab[R[v]];
            c += R[v] != v;
        }
        cnt[chunk] = c;
    });
    for (uint32_t c : count) welded += c;
    return rep;
}

bool zero_area(const float* P, uint32_t a, uint32_t b, uint32_t c) {
    const double ux = double(P[3 * b]) - P[3 * a], uy = double(P[3 * b + 1]) - P[3 * a + 1],
                 uz = double(P[3 * b + 2]) - P[3 * a + 2];
    const double vx = double(P[3 * c]) - P[3 * a], vy = double(P[3 * c + 1]) - P[3 * a + 1],
                 vz = double(P[3 * c + 2]) - P[3 * a + 2];
    return uy * vz - uz * vy == 0 && uz * vx - ux * vz == 0 && ux * vy - uy * vx == 0;
}

// The corners of triangle t (vertex indices) as doubles: what the area and the volume term below are
// computed from, so that a pass loading them once gives the same bits as the separate calls.
inline void corners_of(const float* P, const uint32_t* t, double q[3][3]) {
    for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k) q[r][k] = P[3ull * t[r] + k];
}

inline __attribute__((always_inline)) double area_of_corners(const double q[3][3]) {
    const double ux = q[1][0] - q[0][0], uy = q[1][1] - q[0][1], uz = q[1][2] - q[0][2];
    const double vx = q[2][0] - q[0][0], vy = q[2][1] - q[0][1], vz = q[2][2] - q[0][2];
    const double cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
    return 0.5 * std::sqrt(cx * cx + cy * cy + cz * cz);
}

// det(q0 - o, q1 - o, q2 - o): six times the signed volume of the tetrahedron (o, q0, q1, q2).
inline double det_from(const double q[3][3], const double o[3]) {
    double m[3][3];
    for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k) m[r][k] = q[r][k] - o[k];
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

inline __attribute__((always_inline)) double triangle_area(const float* P, const uint32_t* t) {
    double q[3][3];
    corners_of(P, t, q);
    return area_of_corners(q);
}

uint32_t src_or(const std::vector<uint32_t>& src, uint32_t v) {
    return src.empty() ? v : src[v];
}

// Union-find over triangles for connected_components. Every link hangs the higher root under the
// lower one and path halving only lowers a parent, so parent[x] <= x throughout and each set's root is
// its lowest triangle, whatever the order in which the (parallel) unions happen. Lock-free: a link is a
// compare-and-swap on a root, retried when another link got there first.
uint32_t uf_find(uint32_t* parent, uint32_t x) {
    for (;;) {
        const uint32_t p = __atomic_load_n(&parent[x], __ATOMIC_RELAXED);
        if (p == x) return x;
        const uint32_t g = __atomic_load_n(&parent[p], __ATOMIC_RELAXED);
        if (g != p) __atomic_store_n(&parent[x], g, __ATOMIC_RELAXED);
        x = g;
    }
}

void uf_unite(uint32_t* parent, uint32_t a, uint32_t b) {
    for (;;) {
        a = uf_find(parent, a);
        b = uf_find(parent, b);
        if (a == b) return;
        if (a > b) std::swap(a, b);
        uint32_t expected = b;
        if (__atomic_compare_exchange_n(&parent[b], &expected, a, false, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) return;
    }
}

// Components through NB (3 per triangle, kInvalid for none; symmetric), triangles with skip[t] left
// out (comp kInvalid; skip may be empty): comp[t] numbered in order of each component's first
// triangle, first[c] that triangle, open[c] = 1 where the component has a half-edge without a
// neighbour. A parallel union-find; the result is the one a breadth-first search gives.
// With check_orientation, gives up (returns false, outputs unspecified) where two neighbours run their
// shared edge the same way: only a consistently oriented mesh is done here, where the orienting
// search would flip nothing and meet no conflict, so that its components are just these.
bool connected_components(const uint32_t* T, uint32_t nt, const uint32_t* NB, const std::vector<uint8_t>& skip,
                          bool check_orientation, std::vector<uint32_t>& comp, std::vector<uint32_t>& first,
                          std::vector<uint8_t>& open) {
    huge_assign(comp, nt, 0u);
    uint32_t* parent = comp.data();
    const uint8_t* sk = skip.empty() ? nullptr : skip.data();
    const uint32_t chunks = num_chunks(nt);
    std::vector<std::vector<uint32_t>> open_tris(chunks);
    std::atomic<bool> inconsistent{false};
    for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
        for (uint32_t t = begin; t < end; ++t) parent[t] = t;
    });
    // By value: the captured pointers stay in registers across the atomic stores.
    for_chunks(nt, [=, &open_tris, &inconsistent](uint32_t chunk, uint32_t begin, uint32_t end) {
        if (check_orientation && inconsistent.load(std::memory_order_relaxed)) return;  // given up already
        for (uint32_t t = begin; t < end; ++t) {
            // The neighbours kAhead triangles on: their parents (and rows, to compare) are requested
            // now, so that the misses of the finds overlap (the neighbours of a triangle of a
            // scan-ordered input lie far apart in places).
            constexpr uint32_t kAhead = 8;
            if (t + kAhead < end)
                for (uint32_t i = 0; i < 3; ++i) {
                    const uint32_t m = NB[3ull * (t + kAhead) + i];
                    if (m == kInvalid) continue;
                    __builtin_prefetch(parent + m, 1);
                    if (check_orientation) __builtin_prefetch(T + 3ull * m);
                }
            if (sk && sk[t]) continue;
            const uint32_t a = T[3 * t], b = T[3 * t + 1], c = T[3 * t + 2];
            const uint32_t m0 = NB[3 * t], m1 = NB[3 * t + 1], m2 = NB[3 * t + 2];
            if (m0 == kInvalid || m1 == kInvalid || m2 == kInvalid) open_tris[chunk].push_back(t);
            // t's root once: any member of t's set serves the unions as well as t.
            uint32_t r = kInvalid;
            // Links with a lower triangle are that one's to make (NB is symmetric); false where m runs
            // the edge p -> q the same way as t.
            auto link = [&](uint32_t m, uint32_t p, uint32_t q) {
                if (m < t || m == kInvalid) return true;
                if (check_orientation) {
                    const uint32_t* y = T + 3ull * m;
                    if ((y[0] == p && y[1] == q) || (y[1] == p && y[2] == q) || (y[2] == p && y[0] == q)) return false;
                }
                if (r == kInvalid) r = uf_find(parent, t);
                uf_unite(parent, r, m);
                return true;
            };
            if (!link(m0, a, b) || !link(m1, b, c) || !link(m2, c, a)) {
                inconsistent.store(true, std::memory_order_relaxed);
                return;
            }
        }
    });
    if (inconsistent) return false;
    // Roots (ascending) are the first triangles; every other triangle takes its root's number.
    std::vector<uint32_t> roots_in(chunks, 0);
    for_chunks(nt, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
        uint32_t r = 0;
        for (uint32_t t = begin; t < end; ++t) r += parent[t] == t && !(sk && sk[t]);
        roots_in[chunk] = r;
    });
    uint32_t ncomp = 0;
    for (uint32_t c = 0; c < chunks; ++c) {
        const uint32_t r = roots_in[c];
        roots_in[c] = ncomp;
        ncomp += r;
    }
    first.assign(ncomp, 0);
    open.assign(ncomp, 0);
    if (ncomp == 1) {
        for (uint32_t t = 0; t < nt; ++t)
            if (parent[t] == t && !(sk && sk[t])) {
                first[0] = t;
                break;
            }
        for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
            if (!sk) {
                std::fill(comp.begin() + begin, comp.begin() + end, 0u);
                return;
            }
            for (uint32_t t = begin; t < end; ++t) comp[t] = sk[t] ? kInvalid : 0;
        });
    } else if (ncomp > 1) {
        // Number the roots (in an array left uninitialized: only the roots' entries are written, so
        // only their pages are touched), flatten every triangle onto its root, then replace the root by
        // its number (comp is the parent array: each pass reads and writes triangle t's entry only,
        // besides finds through roots and entries already flattened).
        std::unique_ptr<uint32_t[]> id(new uint32_t[nt]);
        for_chunks(nt, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
            uint32_t next = roots_in[chunk];
            for (uint32_t t = begin; t < end; ++t)
                if (parent[t] == t && !(sk && sk[t])) {
                    first[next] = t;
                    id[t] = next++;
                }
        });
        for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
            for (uint32_t t = begin; t < end; ++t)
                if (!(sk && sk[t])) __atomic_store_n(&parent[t], uf_find(parent, t), __ATOMIC_RELAXED);
        });
        for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
            for (uint32_t t = begin; t < end; ++t) comp[t] = sk && sk[t] ? kInvalid : id[parent[t]];
        });
    } else {
        std::fill(comp.begin(), comp.end(), kInvalid);
    }
    for (const auto& v : open_tris)
        for (uint32_t t : v) open[comp[t]] = 1;
    return true;
}

// Area per component (comp[t] kInvalid: none), summed in a fixed order: in fixed chunks joined in
// chunk order for few components, else in triangle order. Positions of triangle t are those of
// src_or(src, T[3t + i]).
constexpr std::size_t kFewComponents = 16;

std::vector<double> component_areas(const float* P, const uint32_t* T, uint32_t nt, const std::vector<uint32_t>& src,
                                    const std::vector<uint32_t>& comp, std::size_t ncomp) {
    auto area_of = [&](uint32_t t) {
        const uint32_t x[3] = {src_or(src, T[3ull * t]), src_or(src, T[3ull * t + 1]), src_or(src, T[3ull * t + 2])};
        return triangle_area(P, x);
    };
    std::vector<double> area(ncomp, 0.0);
    if (ncomp <= kFewComponents) {
        const uint32_t chunks = num_chunks(nt);
        std::vector<double> in_chunk(std::size_t(chunks) * ncomp, 0.0);
        for_chunks(nt, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
            double* a = in_chunk.data() + std::size_t(chunk) * ncomp;
            for (uint32_t t = begin; t < end; ++t)
                if (comp[t] != kInvalid) a[comp[t]] += area_of(t);
        });
        for (uint32_t c = 0; c < chunks; ++c)
            for (std::size_t id = 0; id < ncomp; ++id) area[id] += in_chunk[std::size_t(c) * ncomp + id];
    } else {
        std::vector<double> tri;
        huge_assign(tri, nt, 0.0);
        for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
            for (uint32_t t = begin; t < end; ++t)
                if (comp[t] != kInvalid) tri[t] = area_of(t);
        });
        for (uint32_t t = 0; t < nt; ++t)
            if (comp[t] != kInvalid) area[comp[t]] += tri[t];
    }
    return area;
}

// The half-edge (3x + j) of triangle x on the edge {a, b}.
uint32_t half_edge_of(const uint32_t* T, uint32_t x, uint32_t a, uint32_t b) {
    const uint32_t ca = corner_of(T, x, a), cb = corner_of(T, x, b);
    return 3 * x + ((ca + 1) % 3 == cb ? ca : cb);
}

// Pairs up the triangles L (ascending) on a non-manifold edge {a, b}: greedily in triangle order,
// the first unpaired triangle takes the first unpaired one running the other way (so the kept pair
// is consistently oriented), else the next unpaired one. partner[i] is L[i]'s partner (kInvalid if
// none); group[i] is 0 for the first pair, else 1 + a half-edge id unique to the pair. O(|L|).
void pair_edge(const uint32_t* T, const std::vector<uint32_t>& L, uint32_t a, uint32_t b,
               std::vector<uint8_t>& dir, std::vector<uint8_t>& used, std::vector<uint32_t>& partner,
               std::vector<uint32_t>& group) {
    const std::size_t k = L.size();
    dir.resize(k);
    used.assign(k, 0);
    partner.assign(k, kInvalid);
    group.assign(k, 0);
    for (std::size_t i = 0; i < k; ++i) dir[i] = runs(T, L[i], a, b);
    std::size_t next = 0, cur[2] = {0, 0};  // cur[d]: next unpaired candidate running in direction d
    for (uint32_t pair = 0;; ++pair) {
        while (next < k && used[next]) ++next;
        if (next == k) break;
        const std::size_t i = next;
        used[i] = 1;
        std::size_t j = k;
        for (int want : {1 - dir[i], int(dir[i])}) {
            std::size_t& c = cur[want];
            while (c < k && (used[c] || dir[c] != want)) ++c;
            if (c < k) {
                j = c;
                break;
            }
        }
        const uint32_t g = pair == 0 ? 0 : 1 + half_edge_of(T, L[i], a, b);
        group[i] = g;
        if (j < k) {
            used[j] = 1;
            partner[i] = L[j];
            partner[j] = L[i];
            group[j] = g;
        }
    }
}

// A half-edge on an edge of more than two triangles.
struct NonManifoldHalfEdge {
    uint32_t h;
    uint32_t group;  // as in pair_edge
    bool first;      // of the lowest triangle on the edge (counts the edge once)
};

// Neighbour across every half-edge (kInvalid at boundaries and for the triangles cut off a
// non-manifold edge), and the non-manifold half-edges, ascending.
struct Neighbours {
    std::vector<uint32_t> off, vt, nb;
    std::vector<NonManifoldHalfEdge> nm;
};

void build_neighbours(uint32_t nv, const std::vector<uint32_t>& tris, const std::vector<uint8_t>& inert,
                      Neighbours& n, bool have_vt = false) {
    const uint32_t nt = static_cast<uint32_t>(tris.size() / 3);
    if (!have_vt) detail::vertex_triangles(nv, tris, inert, n.off, n.vt);
    huge_assign(n.nb, 3ull * nt, kInvalid);
    n.nm.clear();
    const uint32_t* T = tris.data();
    std::vector<std::vector<NonManifoldHalfEdge>> nm(num_chunks(nt));
    std::vector<std::vector<uint32_t>> heavy(num_chunks(nt));
    for_chunks(nt, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
        std::vector<uint32_t> L, partner, group;
        std::vector<uint8_t> dir, used;
        for (uint32_t t = begin; t < end; ++t) {
            if (!inert.empty() && inert[t]) continue;
            for (uint32_t i = 0; i < 3; ++i) {
                const uint32_t a = T[3 * t + i], b = T[3 * t + (i + 1) % 3];
                if (detail::is_heavy(a, b, n.off.data())) {
                    heavy[chunk].push_back(3 * t + i);
                    continue;
                }
                detail::triangles_on_edge(a, b, T, n.off.data(), n.vt.data(), L);
                if (L.size() == 2) {
                    n.nb[3 * t + i] = L[0] == t ? L[1] : L[0];
                } else if (L.size() > 2) {
                    pair_edge(T, L, a, b, dir, used, partner, group);
                    const std::size_t p = std::lower_bound(L.begin(), L.end(), t) - L.begin();
                    n.nb[3 * t + i] = partner[p];
                    nm[chunk].push_back({3 * t + i, group[p], p == 0});
                }
            }
        }
    });
    for (const auto& v : nm) n.nm.insert(n.nm.end(), v.begin(), v.end());
    std::vector<uint32_t> hv;
    for (const auto& v : heavy) hv.insert(hv.end(), v.begin(), v.end());
    if (hv.empty()) return;
    std::vector<uint32_t> L, partner, group;
    std::vector<uint8_t> dir, used;
    detail::group_half_edges(T, hv, [&](const std::vector<uint32_t>& g) {
        L.clear();
        for (uint32_t h : g) L.push_back(h / 3);
        if (g.size() == 2) {
            n.nb[g[0]] = L[1];
            n.nb[g[1]] = L[0];
        } else if (g.size() > 2) {
            pair_edge(T, L, T[g[0]], T[g[0] - g[0] % 3 + (g[0] % 3 + 1) % 3], dir, used, partner, group);
            for (std::size_t p = 0; p < g.size(); ++p) {
                n.nb[g[p]] = partner[p];
                n.nm.push_back({g[p], group[p], p == 0});
            }
        }
    });
    std::sort(n.nm.begin(), n.nm.end(),
              [](const NonManifoldHalfEdge& x, const NonManifoldHalfEdge& y) { return x.h < y.h; });
}

// Triangles with the vertex set of an earlier triangle, ascending. Each triangle scans the shortest
// list of its three vertices for an earlier triangle holding all three (vertices are distinct).
std::vector<uint32_t> find_duplicates(const std::vector<uint32_t>& tris, const std::vector<uint8_t>& inert,
                                      const Neighbours& n) {
    const uint32_t nt = static_cast<uint32_t>(tris.size() / 3);
    const uint32_t* T = tris.data();
    std::vector<std::vector<uint32_t>> found(num_chunks(nt));
    for_chunks(nt, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
        for (uint32_t t = begin; t < end; ++t) {
            if (!inert.empty() && inert[t]) continue;
            const uint32_t a = T[3 * t], b = T[3 * t + 1], c = T[3 * t + 2];
            uint32_t v = a;
            for (uint32_t w : {b, c})
                if (n.off[w + 1] - n.off[w] < n.off[v + 1] - n.off[v]) v = w;
            for (uint32_t k = n.off[v]; k < n.off[v + 1]; ++k) {
                const uint32_t u = n.vt[k];
                if (u >= t) break;
                if (corner_of(T, u, a) < 3 && corner_of(T, u, b) < 3 && corner_of(T, u, c) < 3) {
                    found[chunk].push_back(t);
                    break;
                }
            }
        }
    });
    std::vector<uint32_t> all;
    for (const auto& f : found) all.insert(all.end(), f.begin(), f.end());
    return all;
}

// Fans of triangles around vertex v: triangles joined through the edges at v that the neighbour
// relation keeps. Corners with a group (iso) only join corners of the same group. Writes the fan
// index (0 = the fan holding v's first triangle) of each corner into fan_of_corner when given.
uint32_t vertex_fans(uint32_t v, const uint32_t* T, const Neighbours& n, const std::vector<uint32_t>& iso,
                     std::vector<uint32_t>& parent, uint32_t* fan_of_corner) {
    const uint32_t* L = n.vt.data() + n.off[v];
    const uint32_t d = n.off[v + 1] - n.off[v];
    if (d <= 1) {
        if (d == 1 && fan_of_corner) fan_of_corner[3 * L[0] + corner_of(T, L[0], v)] = 0;
        return d;
    }
    parent.resize(d);
    for (uint32_t p = 0; p < d; ++p) parent[p] = p;
    auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    };
    uint32_t fans = d;
    for (uint32_t p = 0; p < d; ++p) {
        const uint32_t t = L[p], c = corner_of(T, t, v);
        for (uint32_t h : {3 * t + c, 3 * t + (c + 2) % 3}) {
            const uint32_t m = n.nb[h];
            if (m == kInvalid || m < t) continue;
            if (!iso.empty() && iso[3 * t + c] != iso[3 * m + corner_of(T, m, v)]) continue;
            const uint32_t q = static_cast<uint32_t>(std::lower_bound(L, L + d, m) - L);
            assert(q < d && L[q] == m);
            uint32_t rp = find(p), rq = find(q);
            if (rp == rq) continue;
            // Smaller root wins, so roots are the first position of each fan.
            if (rp < rq) std::swap(rp, rq);
            parent[rp] = rq;
            --fans;
        }
    }
    if (fan_of_corner) {
        // Number fans in order of their first triangle; parent[root] is rewritten as the fan index.
        uint32_t next = 0;
        for (uint32_t p = 0; p < d; ++p) {
            const uint32_t r = find(p);
            uint32_t fan;
            if (r == p) {
                fan = next++;
                parent[p] = p;  // keep root
            } else {
                fan = fan_of_corner[3 * L[r] + corner_of(T, L[r], v)];
            }
            fan_of_corner[3 * L[p] + corner_of(T, L[p], v)] = fan;
        }
    }
    return fans;
}

// The triangles around v form one fan (or there are none): walk from v's first triangle across the
// edges at v both ways and count. Needs every edge at v on at most two triangles and no repeated
// index (then the neighbour links at v form paths and cycles, and one fan means one of them).
bool single_fan(uint32_t v, const uint32_t* T, const uint32_t* off, const uint32_t* vt, const uint32_t* nb) {
    const uint32_t d = off[v + 1] - off[v];
    if (d <= 1) return true;
    const uint32_t t0 = vt[off[v]], c0 = corner_of(T, t0, v);
    uint32_t count = 1;
    // side 0 leaves a triangle across the edge after corner c (v -> next), side 1 across the one before.
    for (uint32_t side = 0; side < 2; ++side) {
        uint32_t t = t0, c = c0, h = side == 0 ? 3 * t0 + c0 : 3 * t0 + (c0 + 2) % 3;
        for (;;) {
            const uint32_t m = nb[h];
            if (m == kInvalid) break;
            if (m == t0) return count == d;  // around a closed fan (seen from side 0 only)
            if (++count > d) return false;
            // The vertex of the shared edge other than v, then leave m across its other edge at v.
            const uint32_t x = h % 3 == c ? T[3 * t + (c + 1) % 3] : T[3 * t + (c + 2) % 3];
            const uint32_t cm = corner_of(T, m, v);
            h = T[3 * m + (cm + 1) % 3] == x ? 3 * m + (cm + 2) % 3 : 3 * m + cm;
            t = m;
            c = cm;
        }
    }
    return count == d;
}

// single_fan where, besides, no two triangles share all three vertices: then two neighbours share
// exactly one edge, so the edge a walk enters m by is the one whose neighbour is the triangle it comes
// from, and the way on is m's other edge at v (no vertex of the shared edge needs comparing). The
// same walk, fewer loads and branches.
bool single_fan_no_duplicates(uint32_t v, const uint32_t* T, const uint32_t* off, const uint32_t* vt,
                              const uint32_t* nb) {
    const uint32_t d = off[v + 1] - off[v];
    if (d <= 1) return true;
    const uint32_t t0 = vt[off[v]];
    const uint32_t c0 = T[3 * t0] == v ? 0 : T[3 * t0 + 1] == v ? 1 : 2;
    uint32_t count = 1;
    for (uint32_t side = 0; side < 2; ++side) {
        uint32_t t = t0, h = side == 0 ? 3 * t0 + c0 : 3 * t0 + (c0 == 0 ? 2 : c0 - 1);
        for (;;) {
            const uint32_t m = nb[h];
            if (m == kInvalid) break;
            if (m == t0) return count == d;
            if (++count > d) return false;
            const uint32_t* M = T + 3ull * m;
            const uint32_t cm = M[0] == v ? 0 : M[1] == v ? 1 : 2;
            h = nb[3 * m + cm] == t ? 3 * m + (cm == 0 ? 2 : cm - 1) : 3 * m + cm;
            t = m;
        }
    }
    return count == d;
}

// With at most two triangles per edge: some later triangle has an earlier one's vertex set (it then
// has that triangle across all three of its edges).
bool has_duplicates(const Adjacency& a) {
    const uint32_t* nb = a.tri_neighbors.data();
    std::atomic<bool> dup{false};
    for_chunks(a.num_triangles, [=, &dup](uint32_t, uint32_t begin, uint32_t end) {
        bool d = false;
        for (uint32_t t = begin; t < end; ++t)
            d |= nb[3 * t] != kInvalid && nb[3 * t] == nb[3 * t + 1] && nb[3 * t] == nb[3 * t + 2];
        if (d) dup = true;
    });
    return dup;
}

// The fast path of clean(): the mesh (welded, without degenerate triangles) already is manifold with
// no duplicate, which is what nearly every real mesh is. Then the neighbour relation build_neighbours
// would give is the adjacency's own (every edge with at most two triangles, paired as they are), and
// nothing is to be cut. Deterministic: the answer is a yes/no over fixed chunks.
// Given at most two triangles per edge (AdjacencyChecks).
bool manifold_without_duplicates(const Adjacency& a, const std::vector<uint32_t>& tris, bool check_duplicates) {
    if (check_duplicates && has_duplicates(a)) return false;
    const uint32_t* T = tris.data();
    const uint32_t* nb = a.tri_neighbors.data();
    std::atomic<bool> ok{true};
    const uint32_t* off = a.vt_offsets.data();
    const uint32_t* vt = a.vt_tris.data();
    const uint32_t nv = a.num_vertices;
    constexpr uint32_t kFanAhead = 2;
    for_chunks(a.num_vertices, [=, &ok](uint32_t, uint32_t begin, uint32_t end) {
        // A vertex's triangles lie anywhere in T on scan-ordered inputs (the Dragon): the walk's rows
        // (of T and nb) for the vertex kFanAhead on are requested first, so that the misses overlap.
        for (uint32_t v = begin; v < end; v += 64) {
            if (!ok.load(std::memory_order_relaxed)) return;
            bool fine = true;
            for (uint32_t w = v; w < std::min(end, v + 64); ++w) {
                if (w + kFanAhead < nv)
                    for (uint32_t k = off[w + kFanAhead]; k < off[w + kFanAhead + 1]; ++k) {
                        __builtin_prefetch(T + 3ull * vt[k]);
                        __builtin_prefetch(nb + 3ull * vt[k]);
                    }
                fine &= check_duplicates ? single_fan_no_duplicates(w, T, off, vt, nb) : single_fan(w, T, off, vt, nb);
            }
            if (!fine) ok = false;
        }
    });
    return ok;
}

// The vertices with more than one fan (ascending) and their fan counts, through n's neighbours, corners
// grouped by iso (as vertex_fans). `screened`: no triangle with a repeated index, no duplicate, at most
// two triangles per edge (the fast path's case), where single_fan_no_duplicates screens the vertices
// and vertex_fans counts only the few it rejects.
void multi_fan_vertices(const std::vector<uint32_t>& tris, const Neighbours& n, const std::vector<uint32_t>& iso,
                        bool screened, std::vector<uint32_t>& split, std::vector<uint32_t>& fans) {
    const uint32_t nv = static_cast<uint32_t>(n.off.size() - 1);
    std::vector<std::vector<uint32_t>> found(num_chunks(nv));
    for_chunks(nv, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
        std::vector<uint32_t> parent;
        for (uint32_t v = begin; v < end; ++v) {
            if (screened && single_fan_no_duplicates(v, tris.data(), n.off.data(), n.vt.data(), n.nb.data()))
                continue;
            const uint32_t f = vertex_fans(v, tris.data(), n, iso, parent, nullptr);
            if (f > 1) found[chunk].insert(found[chunk].end(), {v, f});
        }
    });
    split.clear();
    fans.clear();
    for (const auto& f : found)
        for (std::size_t i = 0; i < f.size(); i += 2) {
            split.push_back(f[i]);
            fans.push_back(f[i + 1]);
        }
}

[[noreturn]] void input_error(const std::string& what, const std::string& where) {
    throw InputError("", what, where);
}

void validate(const Mesh& mesh, bool check_finite) {
    if (mesh.positions.size() % 3 != 0) input_error("positions array size is not a multiple of 3", "");
    if (mesh.triangles.size() % 3 != 0) input_error("triangles array size is not a multiple of 3", "");
    if (mesh.num_vertices() >= kInvalid) input_error("too many vertices (limit 4294967294)", "");
    if (mesh.num_triangles() > kMaxTriangles)
        input_error("too many triangles (limit " + std::to_string(kMaxTriangles) + ")", "");
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const std::size_t ni = mesh.triangles.size();
    // A parallel look first; the serial loops below find the first culprit for the message.
    // Reductions the compiler vectorizes: any index out of range, and the smallest exponent field of the
    // complemented bits (0 exactly where a coordinate is inf or NaN, whose exponent bits are all set).
    std::atomic<bool> bad{false};
    const uint32_t* I = mesh.triangles.data();
    for_chunks(static_cast<uint32_t>(mesh.num_triangles()), [I, nv, &bad](uint32_t, uint32_t begin, uint32_t end) {
        uint32_t out_of_range = 0;
        for (std::size_t i = 3ull * begin; i < 3ull * end; ++i) out_of_range |= I[i] >= nv;
        if (out_of_range) bad = true;
    });
    if (check_finite) {
        const float* P = mesh.positions.data();
        for_chunks(nv, [P, &bad](uint32_t, uint32_t begin, uint32_t end) {
            uint32_t low = 0x7f800000u;
            for (std::size_t i = 3ull * begin; i < 3ull * end; ++i) {
                uint32_t u;
                std::memcpy(&u, P + i, sizeof u);
                low = std::min(low, ~u & 0x7f800000u);
            }
            if (low == 0) bad = true;
        });
    }
    if (!bad) return;
    for (std::size_t i = 0; i < ni; ++i)
        if (mesh.triangles[i] >= nv)
            input_error("vertex index " + std::to_string(mesh.triangles[i]) + " out of range (" +
                            std::to_string(nv) + " vertices)",
                        "triangle " + std::to_string(i / 3));
    if (check_finite)
        for (std::size_t i = 0; i < mesh.positions.size(); ++i)
            if (!std::isfinite(mesh.positions[i]))
                input_error("non-finite coordinate", "vertex " + std::to_string(i / 3));
}

}  // namespace

CleanResult clean(const Mesh& mesh, const CleanOptions& o) { return detail::clean(mesh, o, nullptr, nullptr); }

CleanResult detail::clean(const Mesh& mesh, const CleanOptions& o, Adjacency* adj_out, Components* comps_out,
                          bool fast_path, Mesh* owned) {
    assert(!owned || owned == &mesh);
    if (adj_out) *adj_out = Adjacency();
    validate(mesh, o.check_finite);
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(mesh.num_triangles());
    const float* P = mesh.positions.data();
    CleanResult res;
    CleanReport& rep = res.report;

    std::vector<uint32_t> rep_of;
    if (o.weld) {
        rep_of = weld_vertices(P, nv, rep.welded_vertices);
    } else {
        huge_assign(rep_of, nv, 0u);
        for (uint32_t v = 0; v < nv; ++v) rep_of[v] = v;
    }

    // Remap triangles to representatives; drop degenerate ones. Two passes over fixed chunks (classify
    // and count, then write at the chunk's offset) give the serial order at any thread count.
    std::vector<uint32_t> T, origin;
    // origin is the identity and left empty when nothing is dropped (the usual case); written out only
    // where a triangle goes (origin_array) or for a caller that wants it whole.
    bool origin_identity = false;
    auto origin_array = [&]() -> std::vector<uint32_t>& {
        if (origin_identity) {
            huge_assign(origin, T.size() / 3, 0u);
            for_chunks(static_cast<uint32_t>(origin.size()), [&](uint32_t, uint32_t begin, uint32_t end) {
                for (uint32_t t = begin; t < end; ++t) origin[t] = t;
            });
            origin_identity = false;
        }
        return origin;
    };
    std::vector<uint8_t> inert;  // kept triangles with a repeated index (drop_degenerate off), or empty
    {
        const uint32_t* I = mesh.triangles.data();
        const uint32_t chunks = num_chunks(nf);
        std::vector<uint8_t> status;  // bit 0: kept, bit 1: repeated index
        huge_assign(status, nf, uint8_t(0));
        std::vector<uint32_t> kept(size_t(chunks) + 1, 0), repeated_kept(chunks, 0);
        // Raw pointers by value (kept in registers across the stores); no lookup where nothing was welded.
        const uint32_t* R = rep.welded_vertices == 0 ? nullptr : rep_of.data();
        const bool drop_degenerate = o.drop_degenerate;
        uint8_t* st = status.data();
        uint32_t* kp = kept.data();
        uint32_t* rk = repeated_kept.data();
        for_chunks(nf, [=](uint32_t chunk, uint32_t begin, uint32_t end) {
            uint32_t k = 0, r = 0;
            for (uint32_t t = begin; t < end; ++t) {
                uint32_t a = I[3 * t], b = I[3 * t + 1], c = I[3 * t + 2];
                if (R) {
                    a = R[a];
                    b = R[b];
                    c = R[c];
                }
                const bool repeated = (a == b) | (b == c) | (a == c);
                if (drop_degenerate && (repeated || zero_area(P, a, b, c))) continue;
                st[t] = uint8_t(1 | (repeated << 1));
                ++k;
                r += repeated;
            }
            kp[chunk + 1] = k;
            rk[chunk] = r;
        });
        bool any_inert = false;
        for (uint32_t c = 0; c < chunks; ++c) {
            kept[c + 1] += kept[c];
            any_inert |= repeated_kept[c] > 0;
        }
        const uint32_t nk = kept[chunks];
        rep.degenerate_triangles = nf - nk;
        origin_identity = nk == nf;
        if (any_inert) inert.assign(nk, 0);
        if (owned && nk == nf && rep.welded_vertices == 0) {
            // Every triangle stays as it is (no vertex welded): the caller's array is T, no copy (192 MB
            // of fresh pages for 16M triangles).
            T = std::move(owned->triangles);
            if (any_inert)
                for_chunks(nf, [&](uint32_t, uint32_t begin, uint32_t end) {
                    for (uint32_t t = begin; t < end; ++t) inert[t] = status[t] >> 1;
                });
        } else if (owned) {
            // The caller's array, remapped and compacted in place (no fresh copy: 10 MB at the Dragon,
            // with its welded vertices and degenerate triangles). Each chunk moves its kept triangles to
            // the front of its own range (in parallel: a triangle only moves down, within its chunk),
            // then the blocks move down to their offsets in chunk order (serial: a block's target may
            // hold the previous chunk's block until that one has moved).
            T = std::move(owned->triangles);  // the storage moves along: I still points at it
            if (!origin_identity) huge_assign(origin, nk, 0u);
            const uint32_t* R = rep.welded_vertices == 0 ? nullptr : rep_of.data();
            uint32_t* X = T.data();
            uint32_t* OR = origin_identity ? nullptr : origin.data();
            uint8_t* IN = any_inert ? inert.data() : nullptr;
            for_chunks(nf, [=](uint32_t chunk, uint32_t begin, uint32_t end) {
                uint32_t w = begin, o = kp[chunk];
                for (uint32_t t = begin; t < end; ++t) {
                    if (!st[t]) continue;
                    for (int c = 0; c < 3; ++c) X[3ull * w + c] = R ? R[X[3ull * t + c]] : X[3ull * t + c];
                    if (OR) OR[o] = t;
                    if (IN) IN[o] = st[t] >> 1;
                    ++w;
                    ++o;
                }
            });
            if (nk < nf)
                for (uint32_t c = 0; c < chunks; ++c) {
                    const uint32_t begin = c * kGrain;
                    if (kp[c] != begin)
                        std::memmove(X + 3ull * kp[c], X + 3ull * begin, 3ull * (kp[c + 1] - kp[c]) * sizeof(uint32_t));
                }
            T.resize(3ull * nk);
        } else {
        huge_assign(T, 3ull * nk, 0u);
        if (!origin_identity) huge_assign(origin, nk, 0u);
        const uint32_t* RO = rep_of.data();
        uint32_t* TO = T.data();
        uint32_t* OR = origin_identity ? nullptr : origin.data();
        uint8_t* IN = any_inert ? inert.data() : nullptr;
        for_chunks(nf, [=](uint32_t chunk, uint32_t begin, uint32_t end) {
            uint32_t w = kp[chunk];
            for (uint32_t t = begin; t < end; ++t) {
                if (!st[t]) continue;
                for (int c = 0; c < 3; ++c) TO[3ull * w + c] = RO[I[3 * t + c]];
                if (OR) OR[w] = t;
                if (IN) IN[w] = st[t] >> 1;
                ++w;
            }
        });
        }
    }
    // Fast path (see manifold_without_duplicates): one adjacency serves the checks, the orientation and,
    // handed out, the caller's later stages. Otherwise the general neighbour relation and the cuts.
    Adjacency adj;
    bool fast = false, searched = false;
    std::vector<uint32_t> src;  // current vertex -> input vertex (copies point at their original)
    uint32_t ncur = nv;
    uint32_t nt = static_cast<uint32_t>(T.size() / 3);
    // Orientation and components through the kept neighbours (search below: a union-find, or the
    // orienting breadth-first search where something is to be flipped).
    std::vector<uint32_t> comp;
    std::vector<uint8_t> flip, comp_state;  // per component: bit 0 conflict, bit 1 open
    std::vector<uint32_t> comp_origin;      // a vertex of each component, origin for its volume
    // With comps_out on the fast path, the component areas for the caller, summed as
    // triangle_components(output, its adjacency) sums them (component_areas; the positions are the
    // input's, src is empty).
    std::vector<double> caller_area;
    // consistent: 1 where every two neighbours are known to run their shared edge opposite ways, 0
    // where some are known not to, -1 where unknown (the union-find then checks as it goes).
    auto search = [&](const uint32_t* NB, int consistent) {
        comp_state.clear();
        comp_origin.clear();
        caller_area.clear();
        std::vector<uint32_t> first;
        std::vector<uint8_t> open;
        if (consistent != 0 && connected_components(T.data(), nt, NB, inert, consistent < 0, comp, first, open)) {
            // Consistently oriented already (the usual case): nothing to flip, no conflict, and the
            // components come from a parallel union-find instead of the serial search.
            huge_assign(flip, nt, uint8_t(0));
            comp_state.resize(first.size());
            comp_origin.resize(first.size());
            for (std::size_t c = 0; c < first.size(); ++c) {
                comp_state[c] = uint8_t(open[c] << 1);
                comp_origin[c] = src_or(src, T[3ull * first[c]]);
            }
            return;
        }
        huge_assign(comp, nt, kInvalid);
        huge_assign(flip, nt, uint8_t(0));
        // Bit 1 + i of flip[t]: the neighbour across edge i runs that edge the same way as t (found in
        // parallel, so that the serial search below reads no neighbour's corners); bit 0 is the flip.
        for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
            const uint32_t* TT = T.data();
            for (uint32_t t = begin; t < end; ++t) {
                uint8_t bits = 0;
                for (uint32_t i = 0; i < 3; ++i) {
                    const uint32_t m = NB[3 * t + i];
                    if (m != kInvalid && runs(TT, m, TT[3 * t + i], TT[3 * t + (i + 1) % 3])) bits |= uint8_t(2u << i);
                }
                flip[t] = bits;
            }
        });
        std::vector<uint32_t> queue;
        huge_reserve(queue, nt);
        for (uint32_t s = 0; s < nt; ++s) {
            if (comp[s] != kInvalid || (!inert.empty() && inert[s])) continue;
            const uint32_t id = static_cast<uint32_t>(comp_state.size());
            queue.clear();
            queue.push_back(s);
            comp[s] = id;
            uint8_t state = 0;
            for (std::size_t qi = 0; qi < queue.size(); ++qi) {
                const uint32_t t = queue[qi];
                for (uint32_t i = 0; i < 3; ++i) {
                    const uint32_t m = NB[3 * t + i];
                    if (m == kInvalid) {
                        state |= 2;
                        continue;
                    }
                    // A consistently oriented neighbour runs the shared edge the other way.
                    const uint8_t want = (flip[t] ^ (flip[t] >> (1 + i))) & 1;
                    if (comp[m] == kInvalid) {
                        comp[m] = id;
                        flip[m] |= want;
                        queue.push_back(m);
                    } else if ((flip[m] & 1) != want) {
                        state |= 1;
                    }
                }
            }
            comp_state.push_back(state);
            comp_origin.push_back(src_or(src, T[3ull * s]));
        }
        for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
            for (uint32_t t = begin; t < end; ++t) flip[t] &= 1;
        });
    };
    // Gives each vertex of `split` (ascending; fans[s] fans each, through nbr's neighbours, corners
    // grouped by iso) one copy per fan past the first: fan 0 keeps the vertex id, the other fans get
    // new ids from ncur on, in order of (vertex, fan); src maps every copy to its input vertex.
    auto cut_fans = [&](const std::vector<uint32_t>& split, const std::vector<uint32_t>& fans,
                        const std::vector<uint32_t>& iso, const Neighbours& nbr) {
        if (src.empty()) {
            src.resize(nv);
            for (uint32_t v = 0; v < nv; ++v) src[v] = v;
        }
        std::vector<uint32_t> fan_of_corner(3ull * nt, 0), base(split.size());
        uint32_t next = ncur;
        for (std::size_t s = 0; s < split.size(); ++s) {
            base[s] = next;
            next += fans[s] - 1;
        }
        src.resize(next);
        const uint32_t ns = static_cast<uint32_t>(split.size());
        for_chunks(ns, [&](uint32_t, uint32_t begin, uint32_t end) {
            std::vector<uint32_t> parent;
            for (uint32_t s = begin; s < end; ++s) {
                const uint32_t v = split[s];
                vertex_fans(v, T.data(), nbr, iso, parent, fan_of_corner.data());
                for (uint32_t f = 1; f < fans[s]; ++f) src[base[s] + f - 1] = src[v];
            }
        });
        // Rewrite corners of split vertices (reads of T above are finished).
        for (uint32_t s = 0; s < ns; ++s) {
            const uint32_t v = split[s];
            for (uint32_t k = nbr.off[v]; k < nbr.off[v + 1]; ++k) {
                const uint32_t t = nbr.vt[k], c = corner_of(T.data(), t, v), f = fan_of_corner[3 * t + c];
                if (f > 0) T[3 * t + c] = base[s] + f - 1;
            }
        }
        ncur = next;
    };
    Neighbours nbr;
    if (inert.empty() && fast_path) {
        AdjacencyChecks checks;
        adj = build_adjacency(nv, T, checks);
        if (checks.at_most_two_per_edge) {
            // The (parallel) checks and the search at once; the search counts if they pass.
            tbb::parallel_invoke([&] { fast = manifold_without_duplicates(adj, T, o.drop_duplicates); },
                                 [&] { search(adj.tri_neighbors.data(), checks.consistent ? 1 : 0); });
        }
        // Every edge manifold, no duplicate, but vertices where several fans meet (two sheets touching
        // at a point; a scan's holes meeting at a corner: the 1M torus with 200 holes has 21): those
        // are cut on the adjacency's own neighbours, and the cut mesh takes the fast path after all,
        // its adjacency built again. The same cuts as the general path below (the same fans, from the
        // same neighbour relation: with at most two triangles per edge it pairs them as the adjacency
        // does), the same output; on that torus 0.95 G instructions less (-8 % of the run, callgrind).
        if (!fast && checks.at_most_two_per_edge && o.split_nonmanifold &&
            !(o.drop_duplicates && has_duplicates(adj))) {
            std::vector<uint32_t> split, fans;
            nbr.off = std::move(adj.vt_offsets);
            nbr.vt = std::move(adj.vt_tris);
            nbr.nb = std::move(adj.tri_neighbors);
            adj = Adjacency();
            multi_fan_vertices(T, nbr, {}, true, split, fans);
            uint64_t extra = 0;
            for (uint32_t f : fans) extra += f - 1;
            if (uint64_t(ncur) + extra >= kInvalid) throw JobError("", "too many vertices after cutting");
            rep.nonmanifold_vertices_cut = split.size();
            rep.vertex_copies += extra;
            cut_fans(split, fans, {}, nbr);
            nbr = Neighbours();
            adj = build_adjacency(ncur, T, checks);
            assert(checks.at_most_two_per_edge);
            tbb::parallel_invoke([&] { fast = manifold_without_duplicates(adj, T, o.drop_duplicates); },
                                 [&] { search(adj.tri_neighbors.data(), checks.consistent ? 1 : 0); });
            assert(fast);
        }
        searched = fast;
        if (!fast) adj = Adjacency();
    }
    if (!fast) {
    detail::vertex_triangles(ncur, T, inert, nbr.off, nbr.vt);
    if (o.drop_duplicates) {
        // The first of each vertex set stays, whatever the orientation of the later ones.
        const std::vector<uint32_t> dups = find_duplicates(T, inert, nbr);
        rep.duplicate_triangles = dups.size();
        if (!dups.empty()) {
            origin_array();
            std::size_t w = 0, d = 0;
            for (std::size_t t = 0; t < origin.size(); ++t) {
                if (d < dups.size() && dups[d] == t) {
                    ++d;
                    continue;
                }
                std::copy(&T[3 * t], &T[3 * t] + 3, &T[3 * w]);
                origin[w] = origin[t];
                if (!inert.empty()) inert[w] = inert[t];
                ++w;
            }
            T.resize(3 * w);
            origin.resize(w);
            if (!inert.empty()) inert.resize(w);
            detail::vertex_triangles(ncur, T, inert, nbr.off, nbr.vt);
        }
    }
    nt = static_cast<uint32_t>(T.size() / 3);

    // Cut non-manifold edges and vertices: one vertex copy per fan. Round 0 pairs the triangles of
    // each non-manifold edge; when a cut-off triangle still reaches its edge's kept pair around both
    // ends, later rounds isolate it (by pair, then corner by corner) at the edge's lower vertex.
    {
        std::vector<uint32_t> iso;
        for (int round = 0;; ++round) {
            build_neighbours(ncur, T, inert, nbr, round == 0);
            if (!o.split_nonmanifold) break;
            assert(round < 8);
            // Non-manifold half-edges are rare: handle them serially.
            uint64_t nm_edges = 0;
            std::vector<uint8_t> on_nm;
            if (round == 0) on_nm.assign(ncur, 0);
            for (const NonManifoldHalfEdge& e : nbr.nm) {
                const uint32_t h = e.h, t = h / 3, a = T[h], b = T[3 * t + (h % 3 + 1) % 3];
                nm_edges += e.first;
                if (round == 0) on_nm[a] = on_nm[b] = 1;
                if (round > 0) {
                    if (iso.empty()) iso.assign(3ull * nt, 0);
                    const uint32_t c = corner_of(T.data(), t, std::min(a, b));
                    const uint32_t g = round < 3 ? e.group : (e.group != 0 ? 3 * t + c + 1 : 0);
                    iso[3 * t + c] = std::max(iso[3 * t + c], g);
                }
            }
            if (round == 0) rep.nonmanifold_edges_cut = nm_edges;
            // Vertices with several fans (rare).
            std::vector<uint32_t> split, fans;
            multi_fan_vertices(T, nbr, iso, false, split, fans);
            uint64_t extra = 0;
            for (std::size_t i = 0; i < split.size(); ++i) {
                extra += fans[i] - 1;
                if (round == 0 && !on_nm[split[i]]) ++rep.nonmanifold_vertices_cut;
            }
            if (extra == 0 && nm_edges == 0) break;
            if (uint64_t(ncur) + extra >= kInvalid) throw JobError("", "too many vertices after cutting");
            cut_fans(split, fans, iso, nbr);
            rep.vertex_copies += extra;
            iso.clear();
        }
    }
    }  // !fast
    const uint32_t* NB = fast ? adj.tri_neighbors.data() : nbr.nb.data();

    if (!searched) search(NB, -1);
    // The caller's component areas (fast path only, see detail::clean): in the pass below where it runs
    // over fixed chunks, else by component_areas.
    const bool want_areas = fast && comps_out != nullptr;
    bool areas_done = false;
    std::vector<double> area_c;
    // Areas, signed volumes (closed components) and flip counts, in triangle order.
    const std::size_t ncomp = comp_state.size();
    std::vector<double> comp_area(ncomp, 0), comp_volume(ncomp, 0);
    std::vector<uint32_t> comp_size(ncomp, 0), comp_flips(ncomp, 0);
    double total_area = 0;
    // 6 times the signed volume of the tetrahedron (origin of t's component, t), flipped with t.
    auto signed_det = [&](uint32_t t, uint32_t id, const uint32_t* x) {
        const float* o3 = P + 3ull * comp_origin[id];
        const double o[3] = {o3[0], o3[1], o3[2]};
        double q[3][3];
        corners_of(P, x, q);
        const double det = det_from(q, o);
        return flip[t] ? -det : det;
    };
    auto stats_in_order = [&] {
        std::fill(comp_size.begin(), comp_size.end(), 0u);
        std::fill(comp_flips.begin(), comp_flips.end(), 0u);
        std::fill(comp_volume.begin(), comp_volume.end(), 0.0);
        for (uint32_t t = 0; t < nt; ++t) {
            const uint32_t id = comp[t];
            if (id == kInvalid) continue;
            const uint32_t* tv = &T[3ull * t];
            const uint32_t x[3] = {src_or(src, tv[0]), src_or(src, tv[1]), src_or(src, tv[2])};
            if (o.min_component_share > 0) comp_area[id] += triangle_area(P, x);  // only for dropping
            ++comp_size[id];
            comp_flips[id] += flip[t];
            if (comp_state[id] == 0) comp_volume[id] += signed_det(t, id, x);
        }
    };
    // Few components (the usual case): the same counts from fixed chunks in
    // parallel, the volumes summed per chunk. Only the sign of a closed component's volume is used, and
    // any order of summation is within gamma_n * sum |det| of the exact sum (Higham, Accuracy and
    // Stability, 4.2): a chunked sum beyond twice that (with a margin) has the sign the in-order sum
    // has, else the in-order loop decides after all.
    if (o.min_component_share > 0 || ncomp > kFewComponents || !o.orient) {
        stats_in_order();
    } else {
        const uint32_t chunks = num_chunks(nt);
        std::vector<uint32_t> size_c(std::size_t(chunks) * ncomp, 0), flips_c(std::size_t(chunks) * ncomp, 0);
        std::vector<double> vol_c(std::size_t(chunks) * ncomp, 0.0), abs_c(std::size_t(chunks) * ncomp, 0.0);
        // The caller's component areas in the same pass, summed as component_areas sums them.
        if (want_areas) area_c.assign(std::size_t(chunks) * ncomp, 0.0);
        const uint32_t* C = comp.data();
        const uint8_t* F = flip.data();
        const uint8_t* S = comp_state.data();
        const uint32_t* X = T.data();
        const uint32_t* src_map = src.empty() ? nullptr : src.data();
        // The components' origins as doubles, converted once (the same values signed_det subtracts).
        std::vector<double> origin_d(3 * ncomp);
        for (std::size_t id = 0; id < ncomp; ++id)
            for (int k = 0; k < 3; ++k) origin_d[3 * id + k] = P[3ull * comp_origin[id] + k];
        const double* OD = origin_d.data();
        for_chunks(nt, [=, &size_c, &flips_c, &vol_c, &abs_c, &area_c](uint32_t chunk, uint32_t begin, uint32_t end) {
            const std::size_t base = std::size_t(chunk) * ncomp;
            uint32_t* sz = size_c.data() + base;
            uint32_t* fl = flips_c.data() + base;
            double* vol = vol_c.data() + base;
            double* ab = abs_c.data() + base;
            double* ar = want_areas ? area_c.data() + base : nullptr;
            for (uint32_t t = begin; t < end; ++t) {
                const uint32_t id = C[t];
                if (id == kInvalid) continue;
                ++sz[id];
                fl[id] += F[t];
                const bool closed = S[id] == 0;
                if (!ar && !closed) continue;
                const uint32_t* tv = X + 3ull * t;
                const uint32_t x[3] = {src_map ? src_map[tv[0]] : tv[0], src_map ? src_map[tv[1]] : tv[1],
                                       src_map ? src_map[tv[2]] : tv[2]};
                // The corners as doubles once, for both the area and the volume term.
                double q[3][3];
                corners_of(P, x, q);
                if (ar) ar[id] += area_of_corners(q);
                if (closed) {
                    double d = det_from(q, OD + 3 * id);
                    if (F[t]) d = -d;
                    vol[id] += d;
                    ab[id] += std::abs(d);
                }
            }
        });
        if (want_areas) {
            caller_area.assign(ncomp, 0.0);
            for (uint32_t c = 0; c < chunks; ++c)
                for (std::size_t id = 0; id < ncomp; ++id) caller_area[id] += area_c[std::size_t(c) * ncomp + id];
            areas_done = true;
        }
        std::vector<double> abs_sum(ncomp, 0.0);
        for (uint32_t c = 0; c < chunks; ++c)
            for (std::size_t id = 0; id < ncomp; ++id) {
                const std::size_t i = std::size_t(c) * ncomp + id;
                comp_size[id] += size_c[i];
                comp_flips[id] += flips_c[i];
                comp_volume[id] += vol_c[i];
                abs_sum[id] += abs_c[i];
            }
        bool certain = true;
        for (std::size_t id = 0; id < ncomp; ++id) {
            if (comp_state[id] != 0) continue;
            const double nu = double(comp_size[id]) * std::ldexp(1.0, -53);
            const double gamma = nu / (1 - nu);
            certain &= nu < 0.5 && std::abs(comp_volume[id]) > 4 * gamma * abs_sum[id];
        }
        if (!certain) stats_in_order();
    }
    if (want_areas && !areas_done) caller_area = component_areas(P, T.data(), nt, src, comp, ncomp);
    // Per component: 0 keep the search's orientation, 1 invert it, 2 leave the input as it is.
    std::vector<uint8_t> action(ncomp, 0);
    for (std::size_t c = 0; c < ncomp; ++c) {
        total_area += comp_area[c];
        if (comp_state[c] & 1) {
            ++rep.non_orientable_components;
            action[c] = 2;
        } else if (!o.orient) {
            action[c] = 2;
        } else if (comp_state[c] == 0 && comp_volume[c] != 0) {
            action[c] = comp_volume[c] < 0;  // closed: outward normals give a positive signed volume
        } else {
            action[c] = 2ull * comp_flips[c] > comp_size[c];  // open (or flat): fewest flips
        }
    }
    // Nothing flipped by the search and no component inverted (the usual case): flip stays all 0.
    bool none_flipped = true;
    for (std::size_t c = 0; c < ncomp; ++c) none_flipped &= action[c] != 1 && comp_flips[c] == 0;
    uint64_t flipped = 0;
    if (!none_flipped) {
        std::vector<uint32_t> flipped_in_chunk(num_chunks(nt), 0);
        for_chunks(nt, [&](uint32_t chunk, uint32_t begin, uint32_t end) {
            uint32_t n = 0;
            for (uint32_t t = begin; t < end; ++t) {
                if (comp[t] != kInvalid) flip[t] = action[comp[t]] == 2 ? 0 : flip[t] ^ action[comp[t]];
                n += flip[t];
            }
            flipped_in_chunk[chunk] = n;
        });
        for (uint32_t n : flipped_in_chunk) flipped += n;
    }
    rep.components = comp_area.size();

    // Small components go; everything else keeps its order.
    std::vector<uint8_t> drop_comp(comp_area.size(), 0);
    if (o.min_component_share > 0)
        for (std::size_t c = 0; c < comp_area.size(); ++c)
            if (comp_area[c] < o.min_component_share * total_area) {
                drop_comp[c] = 1;
                ++rep.dropped_components;
            }

    bool any_drop = false;
    for (uint8_t d : drop_comp) any_drop |= d != 0;
    std::vector<uint32_t> new_id;  // (unless the identity)
    Mesh& out = res.mesh;
    if (!any_drop) {
        // Every triangle stays (the usual case): T itself, flipped in place.
        rep.flipped_triangles = flipped;
        if (rep.flipped_triangles > 0)
            for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
                for (uint32_t t = begin; t < end; ++t)
                    if (flip[t]) std::swap(T[3 * t + 1], T[3 * t + 2]);
            });
        if (!owned) origin_array();  // else left empty for the identity (see clean_detail.hpp)
        out.triangles = std::move(T);
        res.triangle_origin = std::move(origin);
    } else {
        huge_reserve(out.triangles, 3ull * nt);
        huge_reserve(res.triangle_origin, nt);
        for (uint32_t t = 0; t < nt; ++t) {
            if (comp[t] != kInvalid && drop_comp[comp[t]]) {
                ++rep.dropped_triangles;
                continue;
            }
            uint32_t a = T[3 * t], b = T[3 * t + 1], c = T[3 * t + 2];
            if (flip[t]) {
                std::swap(b, c);
                ++rep.flipped_triangles;
            }
            out.triangles.push_back(a);
            out.triangles.push_back(b);
            out.triangles.push_back(c);
            res.triangle_origin.push_back(origin_identity ? t : origin[t]);
        }
    }
    // A vertex stays if it survived welding and a triangle uses it (or unreferenced ones are kept).
    // On the fast path with every triangle kept, the adjacency's vertex lists say which are used, and
    // usually all stay: then the numbering is the identity and nothing needs renumbering.
    const bool lists = fast && !any_drop;
    const uint32_t* vo = lists ? adj.vt_offsets.data() : nullptr;
    bool identity = false;
    if (lists && src.empty()) {
        std::atomic<bool> all{true};
        const uint32_t* R = rep_of.data();
        const bool keep_unreferenced = !o.drop_unreferenced;
        for_chunks(ncur, [=, &all](uint32_t, uint32_t begin, uint32_t end) {
            bool fine = true;
            for (uint32_t v = begin; v < end; ++v) fine &= R[v] == v && (vo[v + 1] > vo[v] || keep_unreferenced);
            if (!fine) all = false;
        });
        identity = all;
    }
    uint32_t nout = 0;
    if (identity) {
        nout = ncur;
        if (owned) {
            // The caller's positions, unchanged: no copy (96 MB of fresh pages for 8M vertices). The
            // vertex map is the identity, left empty (see clean_detail.hpp).
            out.positions = std::move(owned->positions);
        } else {
            huge_reserve(out.positions, 3ull * nv);
            out.positions.assign(P, P + 3ull * nv);
            res.vertex_of_input_vertex = std::move(rep_of);  // the identity, as new_id is
        }
    } else {
        huge_assign(new_id, ncur, kInvalid);
        std::vector<uint8_t> used;
        if (!lists) {
            huge_assign(used, ncur, uint8_t(0));
            for (uint32_t x : out.triangles) used[x] = 1;
        }
        // Numbered in fixed chunks (count, prefix, number): the serial order at any thread count.
        const uint32_t vchunks = num_chunks(ncur);
        std::vector<uint32_t> kept_in(size_t(vchunks) + 1, 0), unreferenced_in(vchunks, 0);
        const uint32_t* R = rep_of.data();
        const uint8_t* U = used.data();
        const bool keep_unreferenced = !o.drop_unreferenced;
        // 1 keep, 0 a survivor no triangle uses (dropped), 2 not a survivor (welded duplicates never are).
        auto fate = [=](uint32_t v) -> uint32_t {
            if (v < nv && R[v] != v) return 2;
            return (lists ? vo[v + 1] > vo[v] : U[v] != 0) || (keep_unreferenced && v < nv) ? 1 : 0;
        };
        for_chunks(ncur, [=, &kept_in, &unreferenced_in](uint32_t chunk, uint32_t begin, uint32_t end) {
            uint32_t k = 0, u = 0;
            for (uint32_t v = begin; v < end; ++v) {
                const uint32_t f = fate(v);
                k += f == 1;
                u += f == 0;
            }
            kept_in[chunk + 1] = k;
            unreferenced_in[chunk] = u;
        });
        for (uint32_t c = 0; c < vchunks; ++c) {
            kept_in[c + 1] += kept_in[c];
            rep.unreferenced_vertices += unreferenced_in[c];
        }
        nout = kept_in[vchunks];
        uint32_t* N = new_id.data();
        const uint32_t* KI = kept_in.data();
        for_chunks(ncur, [=](uint32_t chunk, uint32_t begin, uint32_t end) {
            uint32_t next = KI[chunk];
            for (uint32_t v = begin; v < end; ++v)
                if (fate(v) == 1) N[v] = next++;
        });
        if (owned && src.empty()) {
            // The caller's positions, compacted in place (no fresh copy) as the triangles above: new_id
            // only numbers down (no copies were made, so ncur == nv), chunk blocks then move down in order.
            out.positions = std::move(owned->positions);  // the storage moves along: P still points at it
            float* Q = out.positions.data();
            for_chunks(ncur, [=](uint32_t, uint32_t begin, uint32_t end) {
                uint32_t w = begin;
                for (uint32_t v = begin; v < end; ++v)
                    if (N[v] != kInvalid) {
                        if (w != v) std::copy(Q + 3ull * v, Q + 3ull * v + 3, Q + 3ull * w);
                        ++w;
                    }
            });
            for (uint32_t c = 0; c < vchunks; ++c) {
                const uint32_t begin = c * kGrain;
                if (KI[c] != begin)
                    std::memmove(Q + 3ull * KI[c], Q + 3ull * begin, 3ull * (KI[c + 1] - KI[c]) * sizeof(float));
            }
            out.positions.resize(3ull * nout);
        } else {
            huge_assign(out.positions, 3ull * nout, 0.0f);
            for_chunks(ncur, [&](uint32_t, uint32_t begin, uint32_t end) {
                for (uint32_t v = begin; v < end; ++v)
                    if (new_id[v] != kInvalid) {
                        const uint32_t s = src_or(src, v);
                        std::copy(P + 3ull * s, P + 3ull * s + 3, &out.positions[3ull * new_id[v]]);
                    }
            });
        }
        uint32_t* X = out.triangles.data();
        for_chunks(static_cast<uint32_t>(out.triangles.size() / 3), [&](uint32_t, uint32_t begin, uint32_t end) {
            for (uint32_t i = 3 * begin; i < 3 * end; ++i) X[i] = new_id[X[i]];
        });
        // In place of rep_of (each entry read, then written; new_id alone is looked up).
        uint32_t* RW = rep_of.data();
        for_chunks(nv, [=](uint32_t, uint32_t begin, uint32_t end) {
            for (uint32_t v = begin; v < end; ++v) RW[v] = N[RW[v]];
        });
        res.vertex_of_input_vertex = std::move(rep_of);
    }
    if (adj_out && fast && !any_drop) {
        // The output is T with some triangles flipped and the vertices renumbered in order (the ones
        // dropped have no triangles), so T's adjacency carries over: edges keep their numbers.
        if (rep.flipped_triangles > 0)
            for_chunks(nt, [&](uint32_t, uint32_t begin, uint32_t end) {
                for (uint32_t t = begin; t < end; ++t)
                    if (flip[t]) {
                        // (a, b, c) -> (a, c, b): the new edge 0 is the old edge 2 and vice versa.
                        std::swap(adj.tri_edges[3 * t], adj.tri_edges[3 * t + 2]);
                        std::swap(adj.tri_neighbors[3 * t], adj.tri_neighbors[3 * t + 2]);
                    }
            });
        if (nout != ncur) {
            // In place and in order: new_id[v] <= v, so no entry is overwritten before it is read.
            for (uint32_t v = 0; v < ncur; ++v)
                if (new_id[v] != kInvalid) adj.vt_offsets[new_id[v]] = adj.vt_offsets[v];
            adj.vt_offsets[nout] = adj.vt_offsets[ncur];
            adj.vt_offsets.resize(size_t(nout) + 1);
            uint32_t* E = adj.edge_verts.data();
            const uint32_t* N = new_id.data();
            for_chunks(adj.num_edges, [E, N](uint32_t, uint32_t begin, uint32_t end) {
                for (std::size_t i = 2ull * begin; i < 2ull * end; ++i) E[i] = N[E[i]];
            });
            adj.num_vertices = nout;
        }
        *adj_out = std::move(adj);
    }
    if (comps_out) {
        *comps_out = Components();
        if (fast && !any_drop && rep.flipped_triangles == 0) {
            comps_out->count = static_cast<uint32_t>(ncomp);
            comps_out->of_triangle = std::move(comp);
            comps_out->area = std::move(caller_area);
        }
    }
    return res;
}

namespace {

// Components through nb (3 per triangle, kInvalid for none): component id per triangle in order of
// first triangles, and each component's area.
Components components_from_neighbours(const Mesh& mesh, const uint32_t* nb) {
    const uint32_t nt = static_cast<uint32_t>(mesh.num_triangles());
    Components c;
    std::vector<uint32_t> first;
    std::vector<uint8_t> open;
    connected_components(mesh.triangles.data(), nt, nb, {}, false, c.of_triangle, first, open);
    c.count = static_cast<uint32_t>(first.size());
    c.area = component_areas(mesh.positions.data(), mesh.triangles.data(), nt, {}, c.of_triangle, c.count);
    return c;
}

}  // namespace

Components triangle_components(const Mesh& mesh) {
    validate(mesh, false);
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nt = static_cast<uint32_t>(mesh.num_triangles());
    const uint32_t* T = mesh.triangles.data();
    std::vector<uint8_t> inert;
    huge_assign(inert, nt, uint8_t(0));
    for (uint32_t t = 0; t < nt; ++t)
        inert[t] = T[3 * t] == T[3 * t + 1] || T[3 * t + 1] == T[3 * t + 2] || T[3 * t] == T[3 * t + 2];
    Neighbours nbr;
    build_neighbours(nv, mesh.triangles, inert, nbr);
    return components_from_neighbours(mesh, nbr.nb.data());
}

Components triangle_components(const Mesh& mesh, const Adjacency& adj) {
    const uint32_t nt = adj.num_triangles;
    const uint32_t* T = mesh.triangles.data();
    assert(nt == mesh.num_triangles());
    // build_neighbours pairs the triangles of a non-manifold edge and leaves out triangles with a
    // repeated index; the adjacency does neither. Without both, their relations are the same.
    for (uint32_t e = 0; e < adj.num_edges; ++e)
        if (adj.edge_degree(e) > 2) return triangle_components(mesh);
    for (uint32_t t = 0; t < nt; ++t)
        if (T[3 * t] == T[3 * t + 1] || T[3 * t + 1] == T[3 * t + 2] || T[3 * t] == T[3 * t + 2])
            return triangle_components(mesh);
    return components_from_neighbours(mesh, adj.tri_neighbors.data());
}

}  // namespace meshcvd
