// The topology checker behind the manifold promise (see quality.hpp for the definitions).
//
// Conventions, chosen so the counts match an independent checker on the shared meshes (MANIFEST.md):
// - V counts referenced vertices only; F counts every triangle; E counts distinct unordered vertex pairs
//   {u, v}, u != v, that are a side of some triangle (the "edge" a-a of a repeated index is not an edge).
// - The degree of an edge is the number of distinct triangles having it as a side.
// - Fans: the triangles around v are linked when they share an edge (v, w), whatever that edge's degree,
//   so a vertex that only sits on a non-manifold edge is not also counted as a non-manifold vertex.
//   Triangles with a repeated index are not 2-cells and take no part in fans.
// - manifold = no non-manifold edge, no non-manifold vertex and no triangle with a repeated index.
//   Zero-area triangles with three distinct indices and duplicate triangles are combinatorially fine
//   (duplicates usually show up as non-manifold edges anyway); they are counted but do not clear it.
// - Boundary loops: at each vertex, the boundary edges whose triangle lies in the same fan are paired
//   (a manifold boundary vertex has exactly one such pair); a loop is a connected chain of paired
//   boundary edges. So two holes touching at one vertex count as two loops, not one figure-eight. An
//   edge end left unpaired (an odd count in a fan, possible only next to non-manifold edges) ends the
//   chain there, and the open chain still counts as one loop.
// - An empty mesh (no triangles) is neither closed, manifold nor oriented; its genus is -1.
#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <numeric>
#include <string>

#include "adjacency.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/quality.hpp"

namespace meshcvd {
namespace {

// Union-find with path halving; deterministic (the smaller index becomes the root).
struct DisjointSets {
    std::vector<uint32_t> parent;
    explicit DisjointSets(uint32_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
    uint32_t find(uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    }
    void unite(uint32_t a, uint32_t b) {
        a = find(a);
        b = find(b);
        if (a == b) return;
        if (a < b) parent[b] = a;
        else parent[a] = b;
    }
};

// Union-find carrying the parity "flip relative to the root", for orientability: a closed component
// is orientable iff the relations "t and u must have equal / opposite orientation" never conflict.
struct ParitySets {
    std::vector<uint32_t> parent;
    std::vector<uint8_t> parity;  // orientation of x relative to parent[x]
    explicit ParitySets(uint32_t n) : parent(n), parity(n, 0) {
        std::iota(parent.begin(), parent.end(), 0u);
    }
    std::pair<uint32_t, uint8_t> find(uint32_t x) {
        uint8_t p = 0;
        uint32_t r = x;
        while (parent[r] != r) {
            p ^= parity[r];
            r = parent[r];
        }
        // Compress: point every node on the path straight at the root with its accumulated parity.
        uint8_t q = p;
        while (parent[x] != r && parent[x] != x) {
            uint32_t next = parent[x];
            uint8_t px = parity[x];
            parent[x] = r;
            parity[x] = q;
            q ^= px;
            x = next;
        }
        return {r, p};
    }
    /// Requires parity(a) ^ parity(b) == rel; returns false on a contradiction.
    bool relate(uint32_t a, uint32_t b, uint8_t rel) {
        auto [ra, pa] = find(a);
        auto [rb, pb] = find(b);
        if (ra == rb) return (pa ^ pb) == rel;
        if (ra < rb) {
            parent[rb] = ra;
            parity[rb] = pa ^ pb ^ rel;
        } else {
            parent[ra] = rb;
            parity[ra] = pa ^ pb ^ rel;
        }
        return true;
    }
};

bool has_repeated_index(const uint32_t* t) { return t[0] == t[1] || t[1] == t[2] || t[0] == t[2]; }

}  // namespace

Topology check_topology(const Mesh& mesh) {
    Topology r;
    const uint64_t nv64 = mesh.num_vertices(), nf64 = mesh.num_triangles();
    if (nv64 >= kInvalid || nf64 >= kInvalid / 3)
        throw InputError("", "mesh too large for 32-bit indices");
    const uint32_t nv = static_cast<uint32_t>(nv64), nf = static_cast<uint32_t>(nf64);
    const uint32_t* T = mesh.triangles.data();
    const float* P = mesh.positions.data();
    for (uint32_t i = 0; i < 3 * nf; ++i)
        if (T[i] >= nv)
            throw InputError("", "vertex index " + std::to_string(T[i]) + " out of range",
                             "triangle " + std::to_string(i / 3));
    r.vertices = nv;
    r.triangles = nf;

    const Adjacency adj = build_adjacency(mesh);

    // Referenced vertices and components through shared vertices.
    std::vector<uint8_t> referenced(nv, 0);
    DisjointSets vsets(nv);
    for (uint32_t t = 0; t < nf; ++t) {
        referenced[T[3 * t]] = referenced[T[3 * t + 1]] = referenced[T[3 * t + 2]] = 1;
        vsets.unite(T[3 * t], T[3 * t + 1]);
        vsets.unite(T[3 * t], T[3 * t + 2]);
    }
    uint64_t nref = 0;
    for (uint32_t v = 0; v < nv; ++v) {
        nref += referenced[v];
        if (referenced[v] && vsets.find(v) == v) ++r.components;
    }
    r.unreferenced_vertices = nv - nref;

    // Triangle checks: repeated indices, zero area (exact, in double: float differences are exact in
    // double, so a collinear triple of floats gives an exact zero far more often than in float), and
    // duplicates (sorted index triples, sorted; no hashing).
    uint64_t repeated = 0;
    std::vector<std::array<uint32_t, 4>> keys(nf);
    for (uint32_t t = 0; t < nf; ++t) {
        const uint32_t* c = T + 3 * t;
        if (has_repeated_index(c)) {
            ++repeated;
            ++r.degenerate_triangles;
        } else {
            double e1[3], e2[3];
            for (int k = 0; k < 3; ++k) {
                e1[k] = double(P[3 * c[1] + k]) - double(P[3 * c[0] + k]);
                e2[k] = double(P[3 * c[2] + k]) - double(P[3 * c[0] + k]);
            }
            double nx = e1[1] * e2[2] - e1[2] * e2[1];
            double ny = e1[2] * e2[0] - e1[0] * e2[2];
            double nz = e1[0] * e2[1] - e1[1] * e2[0];
            if (!(nx != 0 || ny != 0 || nz != 0)) ++r.degenerate_triangles;
        }
        std::array<uint32_t, 4> k{c[0], c[1], c[2], t};
        std::sort(k.begin(), k.begin() + 3);
        keys[t] = k;
    }
    std::sort(keys.begin(), keys.end());
    for (uint32_t i = 1; i < nf; ++i)
        if (keys[i][0] == keys[i - 1][0] && keys[i][1] == keys[i - 1][1] && keys[i][2] == keys[i - 1][2])
            ++r.duplicate_triangles;
    keys.clear();
    keys.shrink_to_fit();

    // Edges: distinct-triangle degree and traversal directions (a half-edge is "forward" when it goes
    // from the lower to the higher vertex). Self-loop edges (a, a) are skipped.
    const uint32_t ne = adj.num_edges;
    std::vector<uint32_t> degree(ne, 0);
    std::vector<uint8_t> is_edge(ne, 0);
    uint64_t num_edges = 0;
    for (uint32_t e = 0; e < ne; ++e) {
        if (adj.edge_verts[2 * e] == adj.edge_verts[2 * e + 1]) continue;
        is_edge[e] = 1;
        ++num_edges;
        uint32_t d = 0;
        for (uint32_t i = adj.et_offsets[e]; i < adj.et_offsets[e + 1]; ++i)
            d += (i == adj.et_offsets[e] || adj.et_tris[i] != adj.et_tris[i - 1]);
        degree[e] = d;
        if (d == 1) ++r.boundary_edges;
        if (d > 2) ++r.nonmanifold_edges;
    }
    r.edges = num_edges;

    // Consistency of manifold edges, and orientability through them.
    std::vector<uint8_t> fwd(ne, 0), bwd(ne, 0);
    for (uint32_t h = 0; h < 3 * nf; ++h) {
        uint32_t e = adj.tri_edges[h];
        if (!is_edge[e] || degree[e] != 2) continue;
        uint32_t a = T[h], b = T[3 * (h / 3) + (h % 3 + 1) % 3];
        if (a < b) ++fwd[e];
        else ++bwd[e];
    }
    ParitySets tsets(nf);
    bool orientable = true;
    for (uint32_t e = 0; e < ne; ++e) {
        if (!is_edge[e] || degree[e] != 2) continue;
        uint32_t b = adj.et_offsets[e], t0 = adj.et_tris[b], t1 = adj.et_tris[b + adj.edge_degree(e) - 1];
        // An edge of degree 2 with more than two half-edges means one triangle uses it twice
        // (a repeated index); such triangles already make the mesh non-manifold.
        if (fwd[e] + bwd[e] != 2) continue;
        uint8_t same = (fwd[e] == 2 || bwd[e] == 2);
        if (same) ++r.inconsistent_edges;
        // Consistent neighbours keep equal orientation; a same-way edge asks for a flip of one of them.
        if (!tsets.relate(t0, t1, same)) orientable = false;
    }

    // Fans around each vertex, non-manifold vertices, and pairing of boundary edge ends.
    // fan_of[i] for slot i of vt_tris: the fan (local index of its first triangle) at that vertex.
    std::vector<uint32_t> fan_of(adj.vt_tris.size(), kInvalid);
    {
        std::vector<std::pair<uint32_t, uint32_t>> spokes;  // (other vertex, local triangle index)
        std::vector<uint32_t> local;
        for (uint32_t v = 0; v < nv; ++v) {
            const uint32_t b = adj.vt_offsets[v], k = adj.vt_offsets[v + 1] - b;
            if (k == 0) continue;
            spokes.clear();
            local.resize(k);
            std::iota(local.begin(), local.end(), 0u);
            for (uint32_t i = 0; i < k; ++i) {
                const uint32_t* c = T + 3 * adj.vt_tris[b + i];
                if (has_repeated_index(c)) continue;
                int j = c[0] == v ? 0 : c[1] == v ? 1 : 2;
                spokes.push_back({c[(j + 1) % 3], i});
                spokes.push_back({c[(j + 2) % 3], i});
            }
            std::sort(spokes.begin(), spokes.end());
            auto root = [&](uint32_t x) {
                while (local[x] != x) x = local[x] = local[local[x]];
                return x;
            };
            for (std::size_t i = 1; i < spokes.size(); ++i)
                if (spokes[i].first == spokes[i - 1].first) {
                    uint32_t x = root(spokes[i].second), y = root(spokes[i - 1].second);
                    if (x != y) local[std::max(x, y)] = std::min(x, y);
                }
            uint32_t fans = 0;
            for (uint32_t i = 0; i < k; ++i) {
                const uint32_t* c = T + 3 * adj.vt_tris[b + i];
                if (has_repeated_index(c)) continue;
                uint32_t x = root(i);
                fan_of[b + i] = x;
                fans += (x == i);
            }
            if (fans > 1) ++r.nonmanifold_vertices;
        }
    }

    // Boundary loops: union boundary edges paired at a shared vertex within one fan.
    if (r.boundary_edges > 0) {
        // Compact ids for boundary edges.
        std::vector<uint32_t> bid(ne, kInvalid);
        uint32_t nb = 0;
        for (uint32_t e = 0; e < ne; ++e)
            if (is_edge[e] && degree[e] == 1) bid[e] = nb++;
        // Boundary edge ends at each vertex: (vertex, fan, boundary id), via the triangle's half-edges.
        std::vector<std::array<uint32_t, 3>> ends;
        ends.reserve(2ull * nb);
        auto fan_at = [&](uint32_t v, uint32_t t) {
            const uint32_t* first = adj.vt_tris.data() + adj.vt_offsets[v];
            const uint32_t* last = adj.vt_tris.data() + adj.vt_offsets[v + 1];
            const uint32_t* it = std::lower_bound(first, last, t);
            assert(it != last && *it == t);
            return fan_of[it - adj.vt_tris.data()];
        };
        for (uint32_t h = 0; h < 3 * nf; ++h) {
            uint32_t e = adj.tri_edges[h];
            if (bid[e] == kInvalid) continue;
            uint32_t t = h / 3, a = T[h], c = T[3 * t + (h % 3 + 1) % 3];
            // kInvalid fan (repeated-index triangle): its own group, never paired.
            uint32_t fa = fan_at(a, t), fc = fan_at(c, t);
            ends.push_back({a, fa == kInvalid ? kInvalid - bid[e] : fa, bid[e]});
            ends.push_back({c, fc == kInvalid ? kInvalid - bid[e] : fc, bid[e]});
        }
        std::sort(ends.begin(), ends.end());
        DisjointSets bsets(nb);
        for (std::size_t i = 0; i + 1 < ends.size();) {
            if (ends[i][0] == ends[i + 1][0] && ends[i][1] == ends[i + 1][1]) {
                bsets.unite(ends[i][2], ends[i + 1][2]);
                i += 2;
            } else {
                i += 1;
            }
        }
        for (uint32_t i = 0; i < nb; ++i) r.boundary_loops += (bsets.find(i) == i);
    }

    r.euler = int64_t(nref) - int64_t(num_edges) + int64_t(nf);
    r.closed = nf > 0 && r.boundary_edges == 0;
    r.manifold = nf > 0 && r.nonmanifold_edges == 0 && r.nonmanifold_vertices == 0 && repeated == 0;
    r.oriented = r.manifold && r.inconsistent_edges == 0;
    r.orientable = r.manifold && orientable;

    // Genus: per component chi_c = V_c - E_c + F_c, genus_c = (2 - chi_c) / 2.
    r.genus = -1;
    if (r.closed && r.manifold && r.orientable) {
        std::vector<int64_t> chi(nv, 0);
        for (uint32_t v = 0; v < nv; ++v)
            if (referenced[v]) ++chi[vsets.find(v)];
        for (uint32_t e = 0; e < ne; ++e)
            if (is_edge[e]) --chi[vsets.find(adj.edge_verts[2 * e])];
        for (uint32_t t = 0; t < nf; ++t) ++chi[vsets.find(T[3 * t])];
        int64_t genus = 0;
        for (uint32_t v = 0; v < nv; ++v) {
            if (!referenced[v] || vsets.find(v) != v) continue;
            assert(chi[v] <= 2 && (2 - chi[v]) % 2 == 0);
            genus += (2 - chi[v]) / 2;
        }
        r.genus = genus;
    }
    return r;
}

}  // namespace meshcvd
