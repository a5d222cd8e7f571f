#pragma once
// Small flat-array helpers shared by clean.cpp and subdivide.cpp: a vertex -> triangles CSR that can
// leave triangles out, and the triangles on one edge found by scanning the shorter of the two
// vertex lists (valences are small, so this beats sorting all half-edges by far).

#include <algorithm>
#include <cstdint>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd::detail {

/// vertex -> triangles, ascending: vt[off[v] .. off[v+1]). Triangles with skip[t] != 0 are left out
/// (skip may be empty). Counting sort; the count array doubles as the fill cursor.
inline void vertex_triangles(uint32_t nv, const std::vector<uint32_t>& tris, const std::vector<uint8_t>& skip,
                             std::vector<uint32_t>& off, std::vector<uint32_t>& vt) {
    const uint32_t nf = static_cast<uint32_t>(tris.size() / 3);
    const uint32_t* T = tris.data();
    off.assign(nv + 2, 0);
    for (uint32_t t = 0; t < nf; ++t) {
        if (!skip.empty() && skip[t]) continue;
        ++off[T[3 * t] + 2];
        ++off[T[3 * t + 1] + 2];
        ++off[T[3 * t + 2] + 2];
    }
    for (uint32_t i = 2; i < nv + 2; ++i) off[i] += off[i - 1];
    vt.resize(off[nv + 1]);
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

}  // namespace meshcvd::detail
