#include "dual_check.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <vector>

#include "cluster_memory.hpp"

namespace meshcvd {

namespace {

struct UnionFind {
    std::vector<uint32_t> parent;
    explicit UnionFind(std::size_t n) {
        huge_assign(parent, n, 0u);
        std::iota(parent.begin(), parent.end(), 0u);
    }
    uint32_t find(uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    }
    void unite(uint32_t a, uint32_t b) {
        a = find(a);
        b = find(b);
        if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
};

uint64_t min_vertices_of_component(int64_t genus, uint64_t loops) {
    if (genus < 0) genus = 0;
    if (loops > 0) return 3 * loops + 6 * static_cast<uint64_t>(genus);
    if (genus == 0) return 4;
    if (genus == 2) return 10;
    return static_cast<uint64_t>(std::ceil((7.0 + std::sqrt(1.0 + 48.0 * static_cast<double>(genus))) / 2.0));
}

}  // namespace

DualCheck check_dual_mesh(const Mesh& mesh, std::vector<uint32_t>* defect_vertices, bool boundary_is_defect) {
    DualCheck c;
    std::vector<uint32_t> where;
    auto mark = [&](uint32_t v) {
        if (defect_vertices) where.push_back(v);
    };
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nt = static_cast<uint32_t>(mesh.num_triangles());
    const auto& T = mesh.triangles;
    c.vertices = nv;
    c.triangles = nt;

    std::vector<uint8_t> used(nv, 0);
    for (uint32_t x : T) used[x] = 1;
    for (uint32_t v = 0; v < nv; ++v) c.unreferenced_vertices += used[v] ? 0 : 1;

    // Sorted in buckets of the smallest vertex (a counting sort, then tiny sorts): the same order as one
    // sort of the whole array, in linear time.
    std::vector<uint32_t> start(nv + 1, 0);
    std::vector<std::array<uint32_t, 3>> keys(nt);
    for (uint32_t t = 0; t < nt; ++t) {
        std::array<uint32_t, 3> k{T[3 * t], T[3 * t + 1], T[3 * t + 2]};
        if (k[0] == k[1] || k[1] == k[2] || k[0] == k[2]) {
            ++c.degenerate_triangles;
            mark(k[0]), mark(k[1]), mark(k[2]);
        }
        std::sort(k.begin(), k.end());
        keys[t] = k;
        ++start[k[0] + 1];
    }
    for (uint32_t v = 0; v < nv; ++v) start[v + 1] += start[v];
    {
        std::vector<std::array<uint32_t, 3>> sorted(nt);
        std::vector<uint32_t> at(start.begin(), start.end() - 1);
        for (uint32_t t = 0; t < nt; ++t) sorted[at[keys[t][0]]++] = keys[t];
        for (uint32_t v = 0; v < nv; ++v) {
            if (start[v + 1] - start[v] > 1) std::sort(sorted.begin() + start[v], sorted.begin() + start[v + 1]);
        }
        for (uint32_t t = 1; t < nt; ++t) {
            if (sorted[t] != sorted[t - 1]) continue;
            ++c.duplicate_triangles;
            mark(sorted[t][0]), mark(sorted[t][1]), mark(sorted[t][2]);
        }
    }

    // Half-edges sorted by undirected edge; corner union-find counts fans per vertex.
    struct Half {
        uint64_t key;
        uint32_t h;  // 3t + i: from corner i to corner (i+1)%3
    };
    std::vector<Half> hs(3 * static_cast<std::size_t>(nt));
    {
        // Bucketed by the lower end (counting sort, stable so h ascends), then by key inside a bucket.
        std::fill(start.begin(), start.end(), 0u);
        for (uint32_t h = 0; h < 3 * nt; ++h) {
            const uint32_t a = T[h], b = T[h - h % 3 + (h % 3 + 1) % 3];
            if (a != b) ++start[std::min(a, b) + 1];
        }
        for (uint32_t v = 0; v < nv; ++v) start[v + 1] += start[v];
        hs.resize(start[nv]);
        std::vector<uint32_t> at(start.begin(), start.end() - 1);
        for (uint32_t h = 0; h < 3 * nt; ++h) {
            const uint32_t a = T[h], b = T[h - h % 3 + (h % 3 + 1) % 3];
            if (a == b) continue;
            hs[at[std::min(a, b)]++] = {(uint64_t(std::min(a, b)) << 32) | std::max(a, b), h};
        }
        auto less = [](const Half& x, const Half& y) { return x.key != y.key ? x.key < y.key : x.h < y.h; };
        for (uint32_t v = 0; v < nv; ++v) {
            Half* lo = hs.data() + start[v];
            Half* hi = hs.data() + start[v + 1];
            if (hi - lo < 2) continue;  // also keeps lo + 1 off a null data() when there are no edges
            for (Half* p = lo + 1; p < hi; ++p) {  // insertion sort: buckets hold a vertex's few edges
                const Half x = *p;
                Half* q = p;
                for (; q > lo && less(x, *(q - 1)); --q) *q = *(q - 1);
                *q = x;
            }
        }
    }
    UnionFind corners(3 * static_cast<std::size_t>(nt));
    UnionFind verts(nv);
    UnionFind bverts(nv);
    std::vector<uint8_t> on_boundary(nv, 0);
    auto next = [](uint32_t h) { return h - h % 3 + (h % 3 + 1) % 3; };
    for (std::size_t i = 0; i < hs.size();) {
        std::size_t j = i;
        while (j < hs.size() && hs[j].key == hs[i].key) ++j;
        ++c.edges;
        const std::size_t n = j - i;
        uint32_t a = static_cast<uint32_t>(hs[i].key >> 32), b = static_cast<uint32_t>(hs[i].key);
        verts.unite(a, b);
        if (n == 1) {
            ++c.boundary_edges;
            if (boundary_is_defect) mark(a), mark(b);
            bverts.unite(a, b);
            on_boundary[a] = on_boundary[b] = 1;
        } else if (n == 2) {
            uint32_t h0 = hs[i].h, h1 = hs[i + 1].h;
            if (T[h0] == T[h1]) {
                ++c.inconsistent_edges;
                mark(a), mark(b);
            } else {
                // h0 goes p->q, h1 goes q->p: the corners at p are h0 and next(h1).
                corners.unite(h0, next(h1));
                corners.unite(next(h0), h1);
            }
        } else {
            ++c.nonmanifold_edges;
            mark(a), mark(b);
        }
        i = j;
    }
    // Fans per vertex: distinct corner sets; boundary vertices must also have exactly two boundary edges.
    std::vector<uint32_t> fan_root(nv, kInvalid);
    std::vector<uint8_t> bad(nv, 0);
    for (uint32_t h = 0; h < 3 * nt; ++h) {
        uint32_t v = T[h], r = corners.find(h);
        if (fan_root[v] == kInvalid)
            fan_root[v] = r;
        else if (fan_root[v] != r)
            bad[v] = 1;
    }
    std::vector<uint32_t> bdeg(nv, 0);
    for (std::size_t i = 0; i < hs.size();) {
        std::size_t j = i;
        while (j < hs.size() && hs[j].key == hs[i].key) ++j;
        if (j - i == 1) {
            ++bdeg[hs[i].key >> 32];
            ++bdeg[static_cast<uint32_t>(hs[i].key)];
        }
        i = j;
    }
    for (uint32_t v = 0; v < nv; ++v) {
        if (bdeg[v] != 0 && bdeg[v] != 2) bad[v] = 1;
        c.nonmanifold_vertices += bad[v];
        if (bad[v]) mark(v);
    }
    if (defect_vertices) {
        std::sort(where.begin(), where.end());
        where.erase(std::unique(where.begin(), where.end()), where.end());
        *defect_vertices = std::move(where);
    }
    std::vector<uint8_t> seen(nv, 0);
    for (uint32_t v = 0; v < nv; ++v) {
        if (!used[v]) continue;
        uint32_t r = verts.find(v);
        if (!seen[r]) {
            seen[r] = 1;
            ++c.components;
        }
    }
    std::fill(seen.begin(), seen.end(), 0);
    for (uint32_t v = 0; v < nv; ++v) {
        if (!on_boundary[v]) continue;
        uint32_t r = bverts.find(v);
        if (!seen[r]) {
            seen[r] = 1;
            ++c.boundary_loops;
        }
    }
    c.manifold = c.nonmanifold_edges == 0 && c.nonmanifold_vertices == 0 && c.degenerate_triangles == 0;
    c.oriented = c.inconsistent_edges == 0;
    if (c.manifold && c.oriented) {
        int64_t euler = int64_t(nv - c.unreferenced_vertices) - int64_t(c.edges) + int64_t(nt);
        int64_t g2 = 2 * int64_t(c.components) - euler - int64_t(c.boundary_loops);
        c.genus = g2 >= 0 && g2 % 2 == 0 ? g2 / 2 : -1;
    }
    return c;
}

bool is_oriented_manifold(const Mesh& mesh, const Adjacency& adj) {
    const auto& T = mesh.triangles;
    for (uint32_t e = 0; e < adj.num_edges; ++e) {
        const uint32_t d = adj.edge_degree(e);
        if (d > 2) return false;
        if (d < 2) continue;
        // The lower vertex must come first in exactly one of the two triangles.
        const uint32_t a = adj.edge_verts[2 * e];
        int forward = 0;
        for (uint32_t k = 0; k < 2; ++k) {
            const uint32_t t = adj.et_tris[adj.et_offsets[e] + k];
            for (uint32_t i = 0; i < 3; ++i)
                if (adj.tri_edges[3 * t + i] == e && T[3 * t + i] == a) ++forward;
        }
        if (forward != 1) return false;
    }
    // One fan per vertex: walking across manifold edges from one incident triangle reaches all of them.
    for (uint32_t v = 0; v < adj.num_vertices; ++v) {
        const uint32_t b = adj.vt_offsets[v], deg = adj.vt_offsets[v + 1] - b;
        if (deg == 0) continue;
        auto corner_of = [&](uint32_t t) { return T[3 * t] == v ? 0u : (T[3 * t + 1] == v ? 1u : 2u); };
        uint32_t start = adj.vt_tris[b], t = start, seen = 1;
        // Clockwise to the boundary (or all the way round), then counter-clockwise counting.
        for (uint32_t i = 0; i < deg; ++i) {
            uint32_t cw = adj.tri_neighbors[3 * t + corner_of(t)];
            if (cw == kInvalid || cw == start) break;
            t = cw;
        }
        start = t;
        for (seen = 1; seen <= deg; ++seen) {
            uint32_t ccw = adj.tri_neighbors[3 * t + (corner_of(t) + 2) % 3];
            if (ccw == kInvalid || ccw == start) break;
            t = ccw;
        }
        if (seen != deg) return false;
    }
    return true;
}

InputTopology input_topology(const Mesh& mesh, const Adjacency& adj) {
    (void)mesh;  // the adjacency has all it needs
    InputTopology topo;
    const uint32_t nv = adj.num_vertices;
    UnionFind verts(nv), bverts(nv);
    // 6 (V - E + F) of a component summed over its vertices: 6 per vertex, -3 per edge end, +2 per
    // triangle corner. One find per vertex instead of one per edge and per triangle (half the time of
    // this pass on a 1M-triangle input).
    std::vector<int32_t> six_chi(nv, 0);
    std::vector<uint8_t> on_boundary(nv, 0);
    // Edges come grouped by their lower vertex: its root is found once per group and kept a root.
    uint32_t last_a = kInvalid, ra = kInvalid;
    for (uint32_t e = 0; e < adj.num_edges; ++e) {
        uint32_t a = adj.edge_verts[2 * e], b = adj.edge_verts[2 * e + 1];
        if (a != last_a) last_a = a, ra = verts.find(a);
        const uint32_t rb = verts.find(b);
        if (ra != rb) {
            verts.parent[std::max(ra, rb)] = std::min(ra, rb);
            ra = std::min(ra, rb);
        }
        six_chi[a] -= 3;
        six_chi[b] -= 3;
        if (adj.edge_degree(e) == 1) {
            bverts.unite(a, b);
            on_boundary[a] = on_boundary[b] = 1;
        }
    }
    // Per component: chi and loops, indexed by the root vertex.
    std::vector<int64_t> chi;
    std::vector<uint64_t> loops;
    huge_assign(chi, nv, int64_t(0));
    huge_assign(loops, nv, uint64_t(0));
    std::vector<uint8_t> is_root(nv, 0), loop_seen(nv, 0);
    for (uint32_t v = 0; v < nv; ++v) {
        const uint32_t deg_t = adj.vt_offsets[v + 1] - adj.vt_offsets[v];
        if (deg_t == 0) continue;  // unreferenced (has no edge either)
        uint32_t r = verts.find(v);
        is_root[r] = 1;
        chi[r] += 6 + six_chi[v] + 2 * int64_t(deg_t);
        if (on_boundary[v]) {
            uint32_t b = bverts.find(v);
            if (!loop_seen[b]) {
                loop_seen[b] = 1;
                ++loops[r];
            }
        }
    }
    for (uint32_t r = 0; r < nv; ++r)
        if (is_root[r]) chi[r] /= 6;
    for (uint32_t r = 0; r < nv; ++r) {
        if (!is_root[r]) continue;
        ++topo.components;
        topo.boundary_loops += loops[r];
        topo.euler += chi[r];
        int64_t g = (2 - chi[r] - int64_t(loops[r])) / 2;
        topo.genus += g;
        topo.min_vertices += min_vertices_of_component(g, loops[r]);
    }
    return topo;
}

}  // namespace meshcvd
