#pragma once
// Small flat-array helpers shared by clean.cpp and subdivide.cpp: a vertex -> triangles CSR that can
// leave triangles out, and the triangles on one edge found by scanning the shorter of the two
// vertex lists (valences are small, so this beats sorting all half-edges by far). Also clean() for
// the pipeline (coarsen.cpp), which hands on the adjacency and components it built anyway.

#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include "cluster_memory.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {
struct Adjacency;
}

namespace meshcvd::detail {

/// As meshcvd::clean(); when `adj` is given, it is set to build_adjacency(result.mesh) where that
/// comes for free (a manifold input, nothing dropped by min_component_share), else emptied
/// (num_triangles == 0). Likewise `comps` (when given) to triangle_components(result.mesh, *adj) where
/// that comes for free too (besides, no triangle flipped), else emptied (count == 0). fast_path = false
/// takes the general way even for a manifold mesh (for tests: both ways give the same result).
/// `owned`, when given, is `mesh` itself handed over by the caller: clean may take its arrays instead
/// of copying them (they are then left empty), and leaves result.triangle_origin empty where it is
/// the identity (every triangle kept, in order) and result.vertex_of_input_vertex empty where that is.
CleanResult clean(const Mesh& mesh, const CleanOptions& options, Adjacency* adj, Components* comps,
                  bool fast_path = true, Mesh* owned = nullptr);

/// vertex -> triangles, ascending: vt[off[v] .. off[v+1]). Triangles with skip[t] != 0 are left out
/// (skip may be empty). Counting sort; the count array doubles as the fill cursor.
inline void vertex_triangles(uint32_t nv, const std::vector<uint32_t>& tris, const std::vector<uint8_t>& skip,
                             std::vector<uint32_t>& off, std::vector<uint32_t>& vt) {
    const uint32_t nf = static_cast<uint32_t>(tris.size() / 3);
    const uint32_t* T = tris.data();
    huge_assign(off, size_t(nv) + 2, 0u);
    for (uint32_t t = 0; t < nf; ++t) {
        if (!skip.empty() && skip[t]) continue;
        ++off[T[3 * t] + 2];
        ++off[T[3 * t + 1] + 2];
        ++off[T[3 * t + 2] + 2];
    }
    for (uint32_t i = 2; i < nv + 2; ++i) off[i] += off[i - 1];
    huge_assign(vt, off[nv + 1], 0u);
    for (uint32_t t = 0; t < nf; ++t) {
        if (!skip.empty() && skip[t]) continue;
        vt[off[T[3 * t] + 1]++] = t;
        vt[off[T[3 * t + 1] + 1]++] = t;
        vt[off[T[3 * t + 2] + 1]++] = t;
    }
    off.resize(nv + 1);
}

/// Corner (0..2) of triangle t at vertex v; 3 if v is not a corner.
inline uint32_t corner_of(const uint32_t* T, uint32_t t, uint32_t v) {
    return T[3 * t] == v ? 0 : T[3 * t + 1] == v ? 1 : T[3 * t + 2] == v ? 2 : 3;
}

/// True if triangle t (which has both a and b as corners) runs from a to b.
inline bool runs(const uint32_t* T, uint32_t t, uint32_t a, uint32_t b) {
    uint32_t c = corner_of(T, t, a);
    return T[3 * t + (c + 1) % 3] == b;
}

/// The triangles (of the CSR) on the undirected edge {a, b}, ascending, into `out`.
inline void triangles_on_edge(uint32_t a, uint32_t b, const uint32_t* T, const uint32_t* off,
                              const uint32_t* vt, std::vector<uint32_t>& out) {
    out.clear();
    if (off[a + 1] - off[a] > off[b + 1] - off[b]) std::swap(a, b);
    for (uint32_t k = off[a]; k < off[a + 1]; ++k) {
        uint32_t t = vt[k];
        if (T[3 * t] == b || T[3 * t + 1] == b || T[3 * t + 2] == b) out.push_back(t);
    }
}

/// Scanning a vertex list per half-edge costs O(k^2) on an edge with k triangles (a "book" of k
/// pages); half-edges between two vertices of more than kHeavy triangles each are grouped by sorting.
inline constexpr uint32_t kHeavy = 64;

inline bool is_heavy(uint32_t a, uint32_t b, const uint32_t* off) {
    return off[a + 1] - off[a] > kHeavy && off[b + 1] - off[b] > kHeavy;
}

/// Groups half-edges (3t + i) by undirected edge and calls f(group) with each group's half-edges
/// ascending (hence in triangle order); groups come in order of their (lower, higher) vertex.
template <class F>
void group_half_edges(const uint32_t* T, const std::vector<uint32_t>& half_edges, const F& f) {
    std::vector<std::pair<uint64_t, uint32_t>> keyed;
    keyed.reserve(half_edges.size());
    for (uint32_t h : half_edges) {
        const uint32_t a = T[h], b = T[h - h % 3 + (h % 3 + 1) % 3];
        keyed.emplace_back(uint64_t(std::min(a, b)) << 32 | std::max(a, b), h);
    }
    std::sort(keyed.begin(), keyed.end());
    std::vector<uint32_t> group;
    for (std::size_t i = 0; i < keyed.size();) {
        std::size_t j = i;
        group.clear();
        for (; j < keyed.size() && keyed[j].first == keyed[i].first; ++j) group.push_back(keyed[j].second);
        f(group);
        i = j;
    }
}

}  // namespace meshcvd::detail
