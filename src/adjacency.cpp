#include "adjacency.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>

#include "cluster_memory.hpp"

namespace meshcvd {

namespace {
// Vertices per chunk of the parallel passes: fixed, so the result is the same at any thread count.
constexpr uint32_t kAdjGrain = 8192;
}  // namespace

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
    // Then the edges: numbered by (lower vertex, higher vertex), so a vertex's first edge id is the
    // count of edges of the vertices before it. Two passes over fixed vertex chunks (count, prefix
    // sum, write): every write depends only on the mesh, never on the thread count or scheduling.
    // et_tris is the bucket order itself (bucket v starts at off[v]), so it needs no cursor.
    const uint32_t chunks = static_cast<uint32_t>((uint64_t(nv) + kAdjGrain - 1) / kAdjGrain);
    std::vector<uint32_t> first_edge(size_t(chunks) + 1, 0);
    tbb::parallel_for(uint32_t(0), chunks, [&](uint32_t c) {
        const uint32_t v0 = c * kAdjGrain;
        const uint32_t v1 = static_cast<uint32_t>(std::min<uint64_t>(nv, uint64_t(v0) + kAdjGrain));
        uint32_t count = 0;
        for (uint32_t v = v0; v < v1; ++v) {
            const uint32_t b = off[v], e = off[v + 1];
            for (uint32_t i = b + 1; i < e; ++i) {
                uint32_t x = bucket[i], hx = hi_of(x), j = i;
                while (j > b && hi_of(bucket[j - 1]) > hx) {
                    bucket[j] = bucket[j - 1];
                    --j;
                }
                bucket[j] = x;
            }
            for (uint32_t i = b; i < e; ++i) count += i == b || hi_of(bucket[i]) != hi_of(bucket[i - 1]);
        }
        first_edge[c + 1] = count;
    });
    for (uint32_t c = 0; c < chunks; ++c) first_edge[c + 1] += first_edge[c];
    const uint32_t ne = first_edge[chunks];
    huge_assign(a.tri_edges, nh, 0u);
    huge_assign(a.edge_verts, 2ull * ne, 0u);
    huge_assign(a.et_offsets, size_t(ne) + 1, 0u);
    huge_assign(a.et_tris, nh, 0u);
    tbb::parallel_for(uint32_t(0), chunks, [&](uint32_t c) {
        const uint32_t v0 = c * kAdjGrain;
        const uint32_t v1 = static_cast<uint32_t>(std::min<uint64_t>(nv, uint64_t(v0) + kAdjGrain));
        uint32_t edge = first_edge[c];
        for (uint32_t v = v0; v < v1; ++v) {
            const uint32_t b = off[v], e = off[v + 1];
            for (uint32_t i = b; i < e; ++i) {
                const uint32_t h = bucket[i], hv = hi_of(h);
                if (i == b || hv != hi_of(bucket[i - 1])) {
                    a.edge_verts[2ull * edge] = v;
                    a.edge_verts[2ull * edge + 1] = hv;
                    a.et_offsets[edge] = i;
                    ++edge;
                }
                a.tri_edges[h] = edge - 1;
                a.et_tris[i] = h / 3;
            }
        }
    });
    a.et_offsets[ne] = nh;
    a.num_edges = ne;

    huge_assign(a.tri_neighbors, nh, kInvalid);
    using Range = tbb::blocked_range<uint32_t>;
    tbb::parallel_for(Range(0, nh, 3 * kAdjGrain), [&](const Range& r) {
        for (uint32_t h = r.begin(); h < r.end(); ++h) {
            const uint32_t e = a.tri_edges[h];
            if (a.edge_degree(e) != 2) continue;
            const uint32_t t = h / 3, t0 = a.et_tris[a.et_offsets[e]], t1 = a.et_tris[a.et_offsets[e] + 1];
            // Degenerate edges (a == b) inside one triangle have degree 1 per triangle; two half-edges
            // of the same triangle on one edge are not a neighbour relation.
            if (t0 == t1) continue;
            a.tri_neighbors[h] = t == t0 ? t1 : t0;
        }
    });
    return a;
}

}  // namespace meshcvd
