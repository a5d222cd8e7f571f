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
// - Boundary loops: the connected pieces of the graph formed by the boundary edges (degree 1), joined at
//   shared vertices. On a manifold boundary each piece is one simple loop. At a pinched (non-manifold)
//   boundary vertex, holes touching there count as one loop (a figure-eight is one loop), and open
//   chains of boundary edges ending at non-manifold edges count as one loop each. This needs no
//   orientation (flipped triangles do not break loops) and matches the independent checker that
//   produced MANIFEST.md (ogre 12, truck 144); pairing boundary edges per fan gave 13 and 153.
// - Inconsistent edge: a manifold edge (two distinct triangles, neither with a repeated index) both of
//   whose triangles run it the same way. Orientability: a parity union-find over the triangles (equal
//   orientation across a consistent edge, opposite across an inconsistent one) finds no contradiction.
// - genus = sum over components of (2 - chi_c) / 2 when closed, manifold and orientable (so a torus with
//   one flipped triangle still has genus 1, though it is not oriented); otherwise -1.
// - An empty mesh (no triangles) is neither closed, manifold nor oriented; its genus is -1.
// Edges, fans, duplicates and valences come from one parallel pass over the vertex stars (fixed
// chunks, results merged in chunk order), without building the full edge adjacency. Duplicates are
// found at each triangle's smallest corner, whose star holds every triangle with the same three
// vertices (no global sort). Orientability needs the parity union-find only when some manifold edge is
// inconsistent (otherwise the mesh is oriented, hence orientable); the stars are then visited again to
// list the relations. The component union-find (serial) runs beside the two parallel passes. The
// Dragon (871k triangles) takes ~0.16 s CPU (was ~0.26 s with the sort and the parity pass).
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <numeric>
#include <string>

#include "adjacency.hpp"
#include "cluster_memory.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/quality.hpp"

namespace meshcvd {
namespace {

// Union-find with path halving; deterministic (the smaller index becomes the root).
struct DisjointSets {
    std::vector<uint32_t> parent;
    explicit DisjointSets(uint32_t n) {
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
        if (a == b) return;
        if (a < b)
            parent[b] = a;
        else
            parent[a] = b;
    }
};

// Union-find carrying the parity "flip relative to the root", for orientability: a closed component
// is orientable iff the relations "t and u must have equal / opposite orientation" never conflict.
struct ParitySets {
    std::vector<uint32_t> parent;
    std::vector<uint8_t> parity;  // orientation of x relative to parent[x]
    explicit ParitySets(uint32_t n) : parent(n), parity(n, 0) { std::iota(parent.begin(), parent.end(), 0u); }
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

constexpr std::size_t kValenceBins = 21;  // as Quality::valence_histogram

bool has_repeated_index(const uint32_t* t) {
    return t[0] == t[1] || t[1] == t[2] || t[0] == t[2];
}

}  // namespace

namespace {

// One pass over the vertex stars: edges, fans, duplicates, valences (see the header comment).
struct VertexChunk {
    uint64_t edges = 0, boundary = 0, nonmanifold_edges = 0, nonmanifold_vertices = 0, inconsistent = 0;
    uint64_t duplicates = 0;
    std::array<uint64_t, kValenceBins> valence{};
    std::vector<uint32_t> boundary_edges;  // pairs (v, w)
    std::vector<uint32_t> relations;       // pairs (t0, t1 | kSameWay), only when asked for
};
constexpr uint32_t kSameWay = 1u << 31;  // triangle indices are < 2^31 (checked by the caller)
constexpr uint32_t kVertexChunk = 1u << 13;

void vertex_pass(const uint32_t* T, uint32_t nv, const std::vector<uint32_t>& vt_off,
                 const std::vector<uint32_t>& vt_tris, bool collect_relations, std::vector<uint32_t>& edges_at,
                 std::vector<VertexChunk>& chunks) {
    const uint32_t nvc = (nv + kVertexChunk - 1) / kVertexChunk;
    chunks.assign(nvc, VertexChunk{});
    tbb::parallel_for(
        tbb::blocked_range<uint32_t>(0, nvc, 1),
        [&](const tbb::blocked_range<uint32_t>& range) {
            // A spoke (w, t) of v: w << 32 | local << 1 | forward, where local is t's position in v's
            // star and forward says t runs v -> w. Sorting the packed words groups the spokes by w.
            std::vector<uint64_t> spokes, keys;
            std::vector<uint32_t> local;
            std::vector<uint8_t> repeated;  // per local triangle, only filled when the star has one
            for (uint32_t chunk = range.begin(); chunk != range.end(); ++chunk) {
                VertexChunk& out = chunks[chunk];
                const uint32_t v_end = std::min(nv, (chunk + 1) * kVertexChunk);
                for (uint32_t v = chunk * kVertexChunk; v < v_end; ++v) {
                    const uint32_t b = vt_off[v], k = vt_off[v + 1] - b;
                    if (k == 0) {
                        ++out.valence[0];
                        continue;
                    }
                    spokes.clear();
                    keys.clear();
                    local.resize(k);
                    std::iota(local.begin(), local.end(), 0u);
                    bool any_repeated = false;
                    for (uint32_t i = 0; i < k; ++i) {
                        const uint32_t* c = T + 3ull * vt_tris[b + i];
                        // Duplicates are found at the smallest corner, whose star holds them all.
                        const uint32_t lo = std::min({c[0], c[1], c[2]});
                        if (lo == v) {
                            const uint32_t hi = std::max({c[0], c[1], c[2]});
                            const uint32_t mid = c[0] ^ c[1] ^ c[2] ^ lo ^ hi;
                            keys.push_back(uint64_t(mid) << 32 | hi);
                        }
                        if (has_repeated_index(c)) {
                            if (!any_repeated) repeated.assign(k, 0);
                            any_repeated = true;
                            repeated[i] = 1;
                            // The distinct other corners, once each.
                            for (int j = 0; j < 3; ++j) {
                                bool seen = c[j] == v;
                                for (int q = 0; q < j && !seen; ++q) seen = c[q] == c[j];
                                if (!seen) spokes.push_back(uint64_t(c[j]) << 32 | uint64_t(i) << 1);
                            }
                            continue;
                        }
                        const int j = c[0] == v ? 0 : c[1] == v ? 1 : 2;
                        spokes.push_back(uint64_t(c[(j + 1) % 3]) << 32 | uint64_t(i) << 1 | 1u);
                        spokes.push_back(uint64_t(c[(j + 2) % 3]) << 32 | uint64_t(i) << 1);
                    }
                    if (keys.size() > 1) {
                        std::sort(keys.begin(), keys.end());
                        for (std::size_t q = 1; q < keys.size(); ++q) out.duplicates += keys[q] == keys[q - 1];
                    }
                    std::sort(spokes.begin(), spokes.end());
                    auto root = [&](uint32_t x) {
                        while (local[x] != x) x = local[x] = local[local[x]];
                        return x;
                    };
                    auto tri_of = [](uint64_t sp) { return static_cast<uint32_t>(sp) >> 1; };
                    auto is_repeated = [&](uint64_t sp) { return any_repeated && repeated[tri_of(sp)]; };
                    uint32_t groups = 0;
                    for (std::size_t g = 0; g < spokes.size();) {
                        const uint32_t w = static_cast<uint32_t>(spokes[g] >> 32);
                        std::size_t h = g + 1;
                        while (h < spokes.size() && static_cast<uint32_t>(spokes[h] >> 32) == w) ++h;
                        const uint32_t degree = static_cast<uint32_t>(h - g);
                        ++groups;
                        // Fan links through this spoke (triangles with a repeated index take no part).
                        uint32_t first = kInvalid;
                        for (std::size_t q = g; q < h; ++q) {
                            if (is_repeated(spokes[q])) continue;
                            if (first == kInvalid) {
                                first = tri_of(spokes[q]);
                                continue;
                            }
                            uint32_t x = root(first), y = root(tri_of(spokes[q]));
                            if (x != y) local[std::max(x, y)] = std::min(x, y);
                        }
                        if (w > v) {
                            ++out.edges;
                            ++edges_at[v];
                            if (degree == 1) {
                                ++out.boundary;
                                out.boundary_edges.push_back(v);
                                out.boundary_edges.push_back(w);
                            } else if (degree > 2) {
                                ++out.nonmanifold_edges;
                            } else if (!is_repeated(spokes[g]) && !is_repeated(spokes[g + 1])) {
                                const bool same = (spokes[g] & 1) == (spokes[g + 1] & 1);
                                out.inconsistent += same;
                                if (collect_relations) {
                                    out.relations.push_back(vt_tris[b + tri_of(spokes[g])]);
                                    out.relations.push_back(vt_tris[b + tri_of(spokes[g + 1])] |
                                                            (same ? kSameWay : 0u));
                                }
                            }
                        }
                        g = h;
                    }
                    ++out.valence[std::min<std::size_t>(groups, kValenceBins - 1)];
                    uint32_t fans = 0;
                    for (uint32_t i = 0; i < k; ++i) {
                        if (any_repeated && repeated[i]) continue;
                        fans += root(i) == i;
                    }
                    if (fans > 1) ++out.nonmanifold_vertices;
                }
            }
        },
        tbb::simple_partitioner());
}

}  // namespace

Topology check_topology(const Mesh& mesh) { return check_topology(mesh, nullptr); }

Topology check_topology(const Mesh& mesh, std::vector<uint64_t>* valence_histogram) {
    Topology r;
    const uint64_t nv64 = mesh.num_vertices(), nf64 = mesh.num_triangles();
    if (nv64 >= kInvalid || nf64 >= kInvalid / 3) throw InputError("", "mesh too large for 32-bit indices");
    const uint32_t nv = static_cast<uint32_t>(nv64), nf = static_cast<uint32_t>(nf64);
    const uint32_t* T = mesh.triangles.data();
    const float* P = mesh.positions.data();
    for (uint32_t i = 0; i < 3 * nf; ++i)
        if (T[i] >= nv)
            throw InputError("", "vertex index " + std::to_string(T[i]) + " out of range",
                             "triangle " + std::to_string(i / 3));
    r.vertices = nv;
    r.triangles = nf;

    // Three independent jobs at once: components (a serial union-find over the vertices), the triangle
    // checks, and the pass over the vertex stars.
    std::vector<uint8_t> referenced;
    std::vector<uint32_t> comp;
    huge_assign(referenced, nv, uint8_t(0));
    huge_assign(comp, nv, 0u);
    uint64_t nref = 0;
    auto components = [&] {
        DisjointSets vsets(nv);
        for (uint32_t t = 0; t < nf; ++t) {
            referenced[T[3 * t]] = referenced[T[3 * t + 1]] = referenced[T[3 * t + 2]] = 1;
            vsets.unite(T[3 * t], T[3 * t + 1]);
            vsets.unite(T[3 * t], T[3 * t + 2]);
        }
        for (uint32_t v = 0; v < nv; ++v) {
            comp[v] = vsets.find(v);
            nref += referenced[v];
            if (referenced[v] && comp[v] == v) ++r.components;
        }
    };

    // Triangle checks in fixed chunks: repeated indices, zero area (exact test in double; float
    // differences are exact in double, so collinear float corners give an exact zero).
    constexpr uint32_t kTriChunk = 1u << 14;
    const uint32_t ntc = (nf + kTriChunk - 1) / kTriChunk;
    std::vector<uint64_t> repeated_in(ntc, 0), degenerate_in(ntc, 0);
    auto triangle_checks = [&] {
        tbb::parallel_for(
            tbb::blocked_range<uint32_t>(0, ntc, 1),
            [&](const tbb::blocked_range<uint32_t>& range) {
                for (uint32_t chunk = range.begin(); chunk != range.end(); ++chunk) {
                    const uint32_t end = std::min(nf, (chunk + 1) * kTriChunk);
                    for (uint32_t t = chunk * kTriChunk; t < end; ++t) {
                        const uint32_t* c = T + 3 * t;
                        if (has_repeated_index(c)) {
                            ++repeated_in[chunk];
                            ++degenerate_in[chunk];
                            continue;
                        }
                        double e1[3], e2[3];
                        for (int k = 0; k < 3; ++k) {
                            e1[k] = double(P[3 * c[1] + k]) - double(P[3 * c[0] + k]);
                            e2[k] = double(P[3 * c[2] + k]) - double(P[3 * c[0] + k]);
                        }
                        double nx = e1[1] * e2[2] - e1[2] * e2[1];
                        double ny = e1[2] * e2[0] - e1[0] * e2[2];
                        double nz = e1[0] * e2[1] - e1[1] * e2[0];
                        if (!(nx != 0 || ny != 0 || nz != 0)) ++degenerate_in[chunk];
                    }
                }
            },
            tbb::simple_partitioner());
    };

    // Everything about edges and fans from one pass over the vertices. At vertex v, every triangle t
    // around it gives "spokes" (w, t) to its other corners w; the spokes to one w are the triangles of
    // edge (v, w). The edge is counted at its lower end; fans link triangles with a common spoke.
    std::vector<uint32_t> vt_off, vt_tris;
    std::vector<uint32_t> edges_at;
    huge_assign(edges_at, nv, 0u);  // edges counted at their lower end, for chi per component
    std::vector<VertexChunk> chunks;
    auto stars = [&] {
        build_vertex_triangles(mesh, vt_off, vt_tris);
        vertex_pass(T, nv, vt_off, vt_tris, false, edges_at, chunks);
    };
    tbb::parallel_invoke(components, triangle_checks, stars);

    uint64_t repeated = 0;
    for (uint32_t c = 0; c < ntc; ++c) {
        repeated += repeated_in[c];
        r.degenerate_triangles += degenerate_in[c];
    }
    r.unreferenced_vertices = nv - nref;

    // Ordered reduction; boundary loops by a serial union-find over the chunk lists.
    DisjointSets bsets(nv);
    std::vector<uint8_t> on_boundary;
    huge_assign(on_boundary, nv, uint8_t(0));
    uint64_t num_edges = 0;
    if (valence_histogram) valence_histogram->assign(kValenceBins, 0);
    for (VertexChunk& c : chunks) {
        num_edges += c.edges;
        r.boundary_edges += c.boundary;
        r.nonmanifold_edges += c.nonmanifold_edges;
        r.nonmanifold_vertices += c.nonmanifold_vertices;
        r.inconsistent_edges += c.inconsistent;
        r.duplicate_triangles += c.duplicates;
        if (valence_histogram)
            for (std::size_t k = 0; k < kValenceBins; ++k) (*valence_histogram)[k] += c.valence[k];
        // Boundary loops: connected pieces of the graph of boundary edges.
        for (std::size_t i = 0; i < c.boundary_edges.size(); i += 2) {
            const uint32_t u = c.boundary_edges[i], w = c.boundary_edges[i + 1];
            on_boundary[u] = on_boundary[w] = 1;
            bsets.unite(u, w);
        }
        c.boundary_edges = {};
    }
    for (uint32_t v = 0; v < nv; ++v) r.boundary_loops += on_boundary[v] && bsets.find(v) == v;
    r.edges = num_edges;

    r.euler = int64_t(nref) - int64_t(num_edges) + int64_t(nf);
    r.closed = nf > 0 && r.boundary_edges == 0;
    r.manifold = nf > 0 && r.nonmanifold_edges == 0 && r.nonmanifold_vertices == 0 && repeated == 0;
    r.oriented = r.manifold && r.inconsistent_edges == 0;
    // A manifold without inconsistent edges is oriented, hence orientable. Otherwise the stars are
    // visited again for the relations between neighbouring triangles (rare: dirty input only).
    bool orientable = true;
    if (r.manifold && r.inconsistent_edges > 0) {
        std::vector<uint32_t> unused(nv, 0);
        vertex_pass(T, nv, vt_off, vt_tris, true, unused, chunks);
        ParitySets tsets(nf);
        // Consistent neighbours keep equal orientation; a same-way edge asks for a flip of one of them.
        for (const VertexChunk& c : chunks)
            for (std::size_t i = 0; i < c.relations.size() && orientable; i += 2) {
                const uint32_t t1 = c.relations[i + 1] & ~kSameWay;
                const uint8_t same = (c.relations[i + 1] & kSameWay) != 0;
                if (!tsets.relate(c.relations[i], t1, same)) orientable = false;
            }
    }
    r.orientable = r.manifold && orientable;

    // Genus: per component chi_c = V_c - E_c + F_c, genus_c = (2 - chi_c) / 2.
    r.genus = -1;
    if (r.closed && r.manifold && r.orientable) {
        std::vector<int64_t> chi(nv, 0);
        for (uint32_t v = 0; v < nv; ++v)
            if (referenced[v]) chi[comp[v]] += 1 - int64_t(edges_at[v]);
        for (uint32_t t = 0; t < nf; ++t) ++chi[comp[T[3 * t]]];
        int64_t genus = 0;
        for (uint32_t v = 0; v < nv; ++v) {
            if (!referenced[v] || comp[v] != v) continue;
            assert(chi[v] <= 2 && (2 - chi[v]) % 2 == 0);
            genus += (2 - chi[v]) / 2;
        }
        r.genus = genus;
    }
    return r;
}

}  // namespace meshcvd
