#include "adjacency.hpp"

#include <algorithm>
#include <cassert>

#include "cluster_memory.hpp"

namespace meshcvd {

void build_vertex_triangles(const Mesh& mesh, std::vector<uint32_t>& offsets, std::vector<uint32_t>& tris) {
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(mesh.num_triangles());
    const uint32_t* T = mesh.triangles.data();
    huge_assign(offsets, size_t(nv) + 1, 0u);
    for (uint32_t i = 0; i < 3 * nf; ++i) ++offsets[T[i] + 1];
    for (uint32_t v = 0; v < nv; ++v) offsets[v + 1] += offsets[v];
    huge_assign(tris, 3ull * nf, 0u);
    std::vector<uint32_t> fill(offsets.begin(), offsets.end() - 1);
    // Triangles in ascending order per vertex because t ascends.
    for (uint32_t t = 0; t < nf; ++t)
        for (int c = 0; c < 3; ++c) {
            uint32_t v = T[3 * t + c];
            // A triangle with a repeated index would appear twice; keep it once.
            if (c > 0 && (T[3 * t] == v || (c == 2 && T[3 * t + 1] == v))) continue;
            tris[fill[v]++] = t;
        }
    // Compact away the slots left by repeated indices (rare: only dirty, uncleaned input).
    bool gaps = false;
    for (uint32_t v = 0; v < nv && !gaps; ++v) gaps = fill[v] != offsets[v + 1];
    if (gaps) {
        uint32_t w = 0;
        for (uint32_t v = 0; v < nv; ++v) {
            uint32_t b = offsets[v], e = fill[v];
            offsets[v] = w;
            for (uint32_t i = b; i < e; ++i) tris[w++] = tris[i];
        }
        offsets[nv] = w;
        tris.resize(w);
    }
}

Adjacency build_adjacency(const Mesh& mesh) {
    Adjacency a;
    const uint32_t nv = a.num_vertices = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nf = a.num_triangles = static_cast<uint32_t>(mesh.num_triangles());
    const uint32_t* T = mesh.triangles.data();
    build_vertex_triangles(mesh, a.vt_offsets, a.vt_tris);

    // Half-edge h = 3t + i goes from corner i to corner i+1. Bucket half-edges by their lower vertex
    // (counting sort), then within a bucket group equal higher vertices: buckets hold ~3 entries.
    const uint32_t nh = 3 * nf;
    std::vector<uint32_t> off;
    huge_assign(off, size_t(nv) + 1, 0u);
    auto lo_of = [&](uint32_t h) {
        uint32_t t = h / 3, i = h % 3;
        return std::min(T[3 * t + i], T[3 * t + (i + 1) % 3]);
    };
    auto hi_of = [&](uint32_t h) {
        uint32_t t = h / 3, i = h % 3;
        return std::max(T[3 * t + i], T[3 * t + (i + 1) % 3]);
    };
    for (uint32_t h = 0; h < nh; ++h) ++off[lo_of(h) + 1];
    for (uint32_t v = 0; v < nv; ++v) off[v + 1] += off[v];
    std::vector<uint32_t> bucket;
    huge_assign(bucket, nh, 0u);
    {
        std::vector<uint32_t> fill(off.begin(), off.end() - 1);
        for (uint32_t h = 0; h < nh; ++h) bucket[fill[lo_of(h)]++] = h;
    }
    // Sort each bucket by (hi, h); h ascending already, so a stable insertion sort on hi suffices.
    // Room for the worst case (every half-edge its own edge); only what is used gets touched.
    huge_assign(a.tri_edges, nh, 0u);
    huge_reserve(a.edge_verts, 2ull * nh);
    huge_reserve(a.et_offsets, size_t(nh) + 1);
    a.et_offsets.push_back(0);
    huge_assign(a.et_tris, nh, 0u);
    uint32_t ne = 0, w = 0;
    for (uint32_t v = 0; v < nv; ++v) {
        uint32_t b = off[v], e = off[v + 1];
        for (uint32_t i = b + 1; i < e; ++i) {
            uint32_t x = bucket[i], hx = hi_of(x), j = i;
            while (j > b && hi_of(bucket[j - 1]) > hx) {
                bucket[j] = bucket[j - 1];
                --j;
            }
            bucket[j] = x;
        }
        for (uint32_t i = b; i < e;) {
            uint32_t hv = hi_of(bucket[i]), j = i;
            a.edge_verts.push_back(v);
            a.edge_verts.push_back(hv);
            for (; j < e && hi_of(bucket[j]) == hv; ++j) {
                a.tri_edges[bucket[j]] = ne;
                a.et_tris[w++] = bucket[j] / 3;
            }
            a.et_offsets.push_back(w);
            ++ne;
            i = j;
        }
    }
    a.num_edges = ne;  // no shrink_to_fit: it would copy into fresh memory; unused capacity is untouched

    huge_assign(a.tri_neighbors, nh, kInvalid);
    for (uint32_t h = 0; h < nh; ++h) {
        uint32_t e = a.tri_edges[h];
        if (a.edge_degree(e) != 2) continue;
        uint32_t t = h / 3, t0 = a.et_tris[a.et_offsets[e]], t1 = a.et_tris[a.et_offsets[e] + 1];
        // Degenerate edges (a == b) inside one triangle have degree 1 per triangle; two half-edges
        // of the same triangle on one edge are not a neighbour relation.
        if (t0 == t1) continue;
        a.tri_neighbors[h] = t == t0 ? t1 : t0;
    }
    return a;
}

}  // namespace meshcvd
