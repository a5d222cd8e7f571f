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

/// The check of a mesh with no defect, read off each vertex's link: the corner of triangle (v, x, y) at
/// v is the directed link edge x -> y, so v's corners (a counting sort of the 3F corners by vertex, 8 B
/// each) hold its whole star. True, with `c` filled as check_dual_mesh_full would fill it, when the
/// mesh is clean (no degenerate, duplicate, non-manifold or inconsistent element; with
/// boundary_is_defect, no boundary edge either), that is when the full check would find no defect;
/// false as soon as anything is off (the caller then runs the full check, which locates the defects).
/// Why: the pipeline's dual is clean almost always (torus 1M -> 100 000: 200 000 triangles) and the
/// full check's sorts and three union-finds (20 MB of fresh pages there) were the dual stage's cost.
bool check_clean_mesh(const Mesh& mesh, bool boundary_is_defect, DualCheck& c) {
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nt = static_cast<uint32_t>(mesh.num_triangles());
    const uint32_t* T = mesh.triangles.data();
    c = DualCheck();
    c.vertices = nv;
    c.triangles = nt;
    // Corners by vertex (link edges x -> y), counted then placed.
    std::vector<uint32_t> start(std::size_t(nv) + 1, 0);
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t a = T[3 * t], b = T[3 * t + 1], d = T[3 * t + 2];
        if (a == b || b == d || a == d || a >= nv || b >= nv || d >= nv) return false;  // degenerate
        ++start[a + 1], ++start[b + 1], ++start[d + 1];
    }
    for (uint32_t v = 0; v < nv; ++v) {
        c.unreferenced_vertices += start[v + 1] == 0 ? 1 : 0;
        start[v + 1] += start[v];
    }
    struct LinkEdge {
        uint32_t x, y;
    };
    std::vector<LinkEdge> link(3 * std::size_t(nt));
    {
        std::vector<uint32_t> at(start.begin(), start.end() - 1);
        for (uint32_t t = 0; t < nt; ++t) {
            const uint32_t a = T[3 * t], b = T[3 * t + 1], d = T[3 * t + 2];
            link[at[a]++] = {b, d};
            link[at[b]++] = {d, a};
            link[at[d]++] = {a, b};
        }
    }
    // Per vertex: link edges with distinct tails and distinct heads (every directed edge of the mesh
    // once: no non-manifold or inconsistent edge, no same-way duplicate), forming one path or one cycle
    // (one fan) other than a 2-cycle (a triangle and its reverse: a duplicate). A path runs from the
    // outgoing boundary edge v -> x (x no head) to the incoming one y -> v (y no tail).
    std::vector<uint32_t> bnext;  // boundary vertex -> the head of its outgoing boundary edge
    constexpr uint32_t kSmall = 64;
    for (uint32_t v = 0; v < nv; ++v) {
        const LinkEdge* L = link.data() + start[v];
        const uint32_t deg = start[v + 1] - start[v];
        if (deg == 0) continue;
        if (deg > kSmall) return false;  // not the dual of a fine clustering: the full check decides
        // An interior vertex first (the common case): the walk from edge 0, each next edge the first
        // whose tail is the head, comes back to edge 0 after exactly deg edges. That is one cycle, and
        // then tails and heads are distinct too (an edge with the tail of an earlier one is never next).
        uint32_t walked = 0, cur = 0, nxt = 0;
        bool open = false;
        while (true) {
            nxt = deg;
            for (uint32_t j = 0; j < deg; ++j)
                if (L[j].x == L[cur].y) {
                    nxt = j;
                    break;
                }
            ++walked;
            if (nxt == deg) {
                open = true;  // a path, or a defect: checked below
                break;
            }
            if (nxt == 0 || walked >= deg) break;
            cur = nxt;
        }
        uint32_t first = 0;
        if (!open) {
            // Back at edge 0 after deg edges, none twice (a repeat would cycle without edge 0).
            if (nxt != 0 || walked != deg || deg == 2) return false;  // several fans, or a duplicate pair
        } else {
            // A boundary vertex: distinct tails and heads, and one path from the edge whose tail is no
            // head (v -> x is then a boundary edge) through all of them.
            for (uint32_t i = 0; i < deg; ++i)
                for (uint32_t j = i + 1; j < deg; ++j)
                    if (L[i].x == L[j].x || L[i].y == L[j].y) return false;
            bool found = false;
            for (uint32_t i = 0; i < deg && !found; ++i) {
                bool is_head = false;
                for (uint32_t j = 0; j < deg && !is_head; ++j) is_head = L[j].y == L[i].x;
                if (!is_head) first = i, found = true;
            }
            if (!found) return false;
            walked = 0, cur = first;
            while (true) {
                ++walked;
                uint32_t after = deg;
                for (uint32_t j = 0; j < deg; ++j)
                    if (L[j].x == L[cur].y) {
                        after = j;
                        break;
                    }
                if (after == deg || walked > deg) break;
                cur = after;
            }
            if (walked != deg) return false;  // several fans
            // The last edge's head y: y -> v is a boundary edge, counted as an edge at min(v, y).
            if (L[cur].y > v) ++c.edges;
        }
        for (uint32_t i = 0; i < deg; ++i) c.edges += L[i].x > v ? 1 : 0;
        if (open) {
            if (boundary_is_defect) return false;
            ++c.boundary_edges;  // v -> L[first].x, counted at its tail
            if (bnext.empty()) bnext.assign(nv, kInvalid);
            bnext[v] = L[first].x;
        }
    }
    // Components: a flood over the vertices along the links (one fan each, so vertex and edge
    // connectivity agree); boundary loops: the cycles of bnext.
    {
        std::vector<uint8_t> mark(nv, 0);
        std::vector<uint32_t> stack;
        for (uint32_t s = 0; s < nv; ++s) {
            if (mark[s] || start[s + 1] == start[s]) continue;
            ++c.components;
            mark[s] = 1;
            stack.assign(1, s);
            while (!stack.empty()) {
                const uint32_t v = stack.back();
                stack.pop_back();
                for (uint32_t i = start[v]; i < start[v + 1]; ++i) {
                    const uint32_t w[2] = {link[i].x, link[i].y};
                    for (uint32_t u : w)
                        if (!mark[u]) mark[u] = 1, stack.push_back(u);
                }
            }
        }
        if (!bnext.empty()) {
            std::fill(mark.begin(), mark.end(), uint8_t(0));
            for (uint32_t s = 0; s < nv; ++s) {
                if (bnext[s] == kInvalid || mark[s]) continue;
                ++c.boundary_loops;
                for (uint32_t v = s; v != kInvalid && !mark[v]; v = bnext[v]) mark[v] = 1;
            }
        }
    }
    c.manifold = c.oriented = true;
    const int64_t euler = int64_t(nv - c.unreferenced_vertices) - int64_t(c.edges) + int64_t(nt);
    const int64_t g2 = 2 * int64_t(c.components) - euler - int64_t(c.boundary_loops);
    c.genus = g2 >= 0 && g2 % 2 == 0 ? g2 / 2 : -1;
    return true;
}

/// The full check: every defect counted and located.
DualCheck check_dual_mesh_full(const Mesh& mesh, std::vector<uint32_t>* defect_vertices, bool boundary_is_defect) {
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

}  // namespace

DualCheck check_dual_mesh(const Mesh& mesh, std::vector<uint32_t>* defect_vertices, bool boundary_is_defect) {
    DualCheck c;
    if (check_clean_mesh(mesh, boundary_is_defect, c)) {
        if (defect_vertices) defect_vertices->clear();
        return c;
    }
    return check_dual_mesh_full(mesh, defect_vertices, boundary_is_defect);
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
    // Unions keep the lower root, so each component's root is its lowest vertex: met first in a pass
    // in vertex order. The per-component sums then live in arrays per component, not per vertex (the
    // two 8-byte arrays per vertex were fresh pages, 8 MB at 1M triangles).
    UnionFind verts(nv), bverts(0);  // bverts only on an open input
    // 6 (V - E + F) of a component summed over its vertices: 6 per vertex, -3 per edge end, +2 per
    // triangle corner. One find per vertex instead of one per edge and per triangle (half the time of
    // this pass on a 1M-triangle input).
    std::vector<int32_t> six_chi(nv, 0);
    std::vector<uint8_t> on_boundary(nv, 0);  // 1 on the boundary; 2 also: a boundary loop's root, counted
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
            if (bverts.parent.empty()) bverts = UnionFind(nv);
            bverts.unite(a, b);
            on_boundary[a] = on_boundary[b] = 1;
        }
    }
    // Per component (numbered in the order of their roots): 6 chi and loops. A root's six_chi entry,
    // once added, holds its component's number for the vertices after it.
    std::vector<int64_t> chi;
    std::vector<uint64_t> loops;
    for (uint32_t v = 0; v < nv; ++v) {
        const uint32_t deg_t = adj.vt_offsets[v + 1] - adj.vt_offsets[v];
        if (deg_t == 0) continue;  // unreferenced (has no edge either)
        const uint32_t r = verts.find(v);
        const int64_t add = 6 + int64_t(six_chi[v]) + 2 * int64_t(deg_t);
        uint32_t id;
        if (r == v) {
            id = static_cast<uint32_t>(chi.size());
            chi.push_back(0);
            loops.push_back(0);
            six_chi[v] = static_cast<int32_t>(id);
        } else {
            id = static_cast<uint32_t>(six_chi[r]);
        }
        chi[id] += add;
        if (on_boundary[v]) {
            const uint32_t b = bverts.find(v);
            if (on_boundary[b] != 2) {
                on_boundary[b] = 2;
                ++loops[id];
            }
        }
    }
    for (std::size_t i = 0; i < chi.size(); ++i) {
        chi[i] /= 6;
        ++topo.components;
        topo.boundary_loops += loops[i];
        topo.euler += chi[i];
        int64_t g = (2 - chi[i] - int64_t(loops[i])) / 2;
        topo.genus += g;
        topo.min_vertices += min_vertices_of_component(g, loops[i]);
    }
    return topo;
}

}  // namespace meshcvd
