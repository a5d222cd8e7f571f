// Items of the ACVD clustering (paper 5.1): weights rho_j, points gamma_j, neighbours, and the cyclic
// rings used by the local connectivity test (5.5).

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cassert>
#include <cmath>

#include "cluster_memory.hpp"
#include "clustering.hpp"

namespace meshcvd {
namespace {

constexpr uint32_t kRingFlag = ItemGraph::kRingNeighbour;
constexpr size_t kGrain = 8192;  // fixed chunks: per-item results never depend on scheduling

template <class F>
void parallel_items(uint32_t n, F&& f) {
    tbb::parallel_for(
        tbb::blocked_range<uint32_t>(0, n, kGrain),
        [&](const tbb::blocked_range<uint32_t>& r) {
            for (uint32_t i = r.begin(); i < r.end(); ++i) f(i);
        },
        tbb::simple_partitioner());
}

struct Tri {
    const uint32_t* T;
    const uint32_t* across;  // Adjacency::tri_neighbors
    // The triangle across the edge {v, o} of x, or kInvalid.
    uint32_t across_edge(uint32_t x, uint32_t v, uint32_t o) const {
        const uint32_t* c = T + 3 * x;
        for (int i = 0; i < 3; ++i) {
            uint32_t a = c[i], b = c[(i + 1) % 3];
            if ((a == v && b == o) || (a == o && b == v)) return across[3 * x + i];
        }
        return kInvalid;
    }
    // The corner of x that is neither v nor s (kInvalid for a degenerate triangle).
    uint32_t third(uint32_t x, uint32_t v, uint32_t s) const {
        const uint32_t* c = T + 3 * x;
        for (int i = 0; i < 3; ++i)
            if (c[i] != v && c[i] != s) return c[i];
        return kInvalid;
    }
};

// Ring of vertex v: its one-ring vertices, fan by fan, in cyclic order (consecutive entries share a mesh
// edge); fans are separated by kInvalid, a single closed fan has none. Returns false if the star is
// too tangled to walk (the item then gets an empty ring and a conservative test).
template <class Emit>
bool vertex_ring(const Tri& m, const uint32_t* vt, uint32_t nvt, uint32_t v, uint32_t* visited, Emit&& emit) {
    uint32_t num_visited = 0;
    auto is_visited = [&](uint32_t x) {
        for (uint32_t i = 0; i < num_visited; ++i)
            if (visited[i] == x) return true;
        return false;
    };
    uint32_t fans = 0;
    bool any_open = false;
    for (uint32_t k = 0; k < nvt; ++k) {
        uint32_t t0 = vt[k];
        if (is_visited(t0)) continue;
        const uint32_t* c = m.T + 3 * t0;
        int ci = c[0] == v ? 0 : c[1] == v ? 1 : 2;
        uint32_t a = c[(ci + 1) % 3], b = c[(ci + 2) % 3];
        if (a == v || b == v || a == b) {  // degenerate: no fan through it
            visited[num_visited++] = t0;
            continue;
        }
        // Walk across {v, a} to the end of the fan (or around to t0 if it is closed).
        uint32_t cur = t0, out = a, first = b;
        bool closed = false;
        for (uint32_t step = 0;; ++step) {
            if (step > nvt) return false;
            uint32_t y = m.across_edge(cur, v, out);
            if (y == kInvalid) break;
            if (y == t0) {
                closed = true;
                break;
            }
            uint32_t nv = m.third(y, v, out);
            if (nv == kInvalid) return false;
            first = out;
            out = nv;
            cur = y;
        }
        // Emit from that end back the other way: its free vertex `out` first, then across {v, first}.
        uint32_t start = cur;
        uint32_t emit_first = closed ? b : out;
        uint32_t next_v = closed ? a : first;
        if (closed) start = t0;
        if (fans > 0) emit(kInvalid);
        emit(emit_first | kRingFlag);
        emit(next_v | kRingFlag);
        visited[num_visited++] = start;
        uint32_t x = start, shared = next_v;
        for (uint32_t step = 0;; ++step) {
            if (step > nvt) return false;
            uint32_t y = m.across_edge(x, v, shared);
            if (y == kInvalid || y == start) break;
            if (is_visited(y)) return false;
            uint32_t nv = m.third(y, v, shared);
            if (nv == kInvalid) return false;
            visited[num_visited++] = y;
            if (!(closed && nv == emit_first)) emit(nv | kRingFlag);
            x = y;
            shared = nv;
        }
        ++fans;
        any_open = any_open || !closed;
    }
    // A single closed fan is cyclic; anything else must not wrap around.
    if (fans > 1 || any_open) emit(kInvalid);
    return true;
}

}  // namespace

ItemGraph build_item_graph(const Mesh& mesh, const Adjacency& adj, ItemKind kind, double gradation,
                           int threads) {
    ItemGraph g;
    g.kind = kind;
    const uint32_t nv = static_cast<uint32_t>(mesh.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(mesh.num_triangles());
    const uint32_t* T = mesh.triangles.data();
    const float* P = mesh.positions.data();
    const uint32_t n = kind == ItemKind::triangles ? nf : nv;
    assert(n < kRingFlag);
    // Twice the area and the unit normal of triangle t (recomputed where needed: cheaper than
    // storing them, since fresh memory is what costs here).
    auto cross = [&](uint32_t t, double* nrm) {
        const float* a = P + 3ull * T[3 * t];
        const float* b = P + 3ull * T[3 * t + 1];
        const float* c = P + 3ull * T[3 * t + 2];
        double u[3], w[3];
        for (int k = 0; k < 3; ++k) {
            u[k] = double(b[k]) - a[k];
            w[k] = double(c[k]) - a[k];
        }
        const double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2],
                     z = u[0] * w[1] - u[1] * w[0];
        const double len = std::sqrt(x * x + y * y + z * z);
        if (nrm) {
            const double inv = len > 0 ? 1.0 / len : 0.0;
            nrm[0] = x * inv;
            nrm[1] = y * inv;
            nrm[2] = z * inv;
        }
        return len;
    };
    tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
    arena.execute([&] {
        // Curvature per vertex (adaptive mode, like ACVD's gradation): mean angle between the incident
        // triangles' normals and the vertex normal, per unit length (the star spans ~ sqrt(its area)).
        std::vector<double> curv;
        double eps = 0;
        if (gradation > 0) {
            huge_assign(curv, nv, 0.0);
            parallel_items(nv, [&](uint32_t v) {
                const uint32_t b = adj.vt_offsets[v], e = adj.vt_offsets[v + 1];
                double s[3] = {0, 0, 0}, ar = 0, nrm[3];
                for (uint32_t i = b; i < e; ++i) {
                    const double a = cross(adj.vt_tris[i], nrm);
                    for (int k = 0; k < 3; ++k) s[k] += a * nrm[k];
                    ar += a;
                }
                const double len = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
                if (len <= 0 || ar <= 0) return;
                double ang = 0;
                for (uint32_t i = b; i < e; ++i) {
                    const double a = cross(adj.vt_tris[i], nrm);
                    const double d = (s[0] * nrm[0] + s[1] * nrm[1] + s[2] * nrm[2]) / len;
                    ang += a * std::acos(std::clamp(d, -1.0, 1.0));
                }
                curv[v] = ang / ar / std::sqrt(0.5 * ar / double(e - b));
            });
            // eps: a small fraction of the mean curvature, so flat parts keep some density.
            double mean = 0;
            for (uint32_t v = 0; v < nv; ++v) mean += curv[v];
            mean = nv ? mean / nv : 0;
            eps = 1e-2 * mean + 1e-300;
        }
        auto density_tri = [&](uint32_t t) {
            if (curv.empty()) return 1.0;
            return std::pow((curv[T[3 * t]] + curv[T[3 * t + 1]] + curv[T[3 * t + 2]]) / 3.0 + eps,
                            gradation);
        };

        huge_assign(g.item, n, ItemGraph::Item{{0.f, 0.f, 0.f}, 0.f});
        if (kind == ItemKind::triangles) {
            parallel_items(nf, [&](uint32_t t) {
                ItemGraph::Item& it = g.item[t];
                it.w = static_cast<float>(0.5 * cross(t, nullptr) * density_tri(t));
                for (int k = 0; k < 3; ++k)
                    it.p[k] = static_cast<float>((double(P[3ull * T[3 * t] + k]) + P[3ull * T[3 * t + 1] + k] +
                                                  P[3ull * T[3 * t + 2] + k]) /
                                                 3.0);
            });
            // Neighbours across manifold edges only: the triangles across t's edges (kInvalid where
            // none), read in place from the adjacency; no CSR copy (see ItemGraph::nbrs).
            size_t links = 0;
            for (size_t q = 0; q < 3ull * nf; ++q) links += adj.tri_neighbors[q] != kInvalid;
            g.num_links = links;
            g.corners = T;
            g.across = adj.tri_neighbors.data();
        } else {
            parallel_items(nv, [&](uint32_t v) {
                double a = 0;
                for (uint32_t i = adj.vt_offsets[v]; i < adj.vt_offsets[v + 1]; ++i)
                    a += 0.5 * cross(adj.vt_tris[i], nullptr);
                ItemGraph::Item& it = g.item[v];
                it.w = static_cast<float>(a / 3.0 * (curv.empty() ? 1.0 : std::pow(curv[v] + eps, gradation)));
                for (int k = 0; k < 3; ++k) it.p[k] = P[3ull * v + k];
            });
            // Neighbours along mesh edges (edges are numbered by lower vertex, so this is a counting sort).
            huge_assign(g.nbr_offsets, size_t(nv) + 1, 0u);
            for (uint32_t e = 0; e < adj.num_edges; ++e) {
                const uint32_t a = adj.edge_verts[2 * e], b = adj.edge_verts[2 * e + 1];
                if (a == b) continue;
                ++g.nbr_offsets[a + 1];
                ++g.nbr_offsets[b + 1];
            }
            for (uint32_t v = 0; v < nv; ++v) g.nbr_offsets[v + 1] += g.nbr_offsets[v];
            huge_assign(g.nbrs, g.nbr_offsets[nv], 0u);
            std::vector<uint32_t> fill(g.nbr_offsets.begin(), g.nbr_offsets.end() - 1);
            for (uint32_t e = 0; e < adj.num_edges; ++e) {
                const uint32_t a = adj.edge_verts[2 * e], b = adj.edge_verts[2 * e + 1];
                if (a == b) continue;
                g.nbrs[fill[a]++] = b;
                g.nbrs[fill[b]++] = a;
            }
            g.num_links = g.nbrs.size();
            // Rings (one-rings in fan order) for the local connectivity test, counted then filled.
            Tri m{T, adj.tri_neighbors.data()};
            uint32_t max_deg = 0;
            for (uint32_t v = 0; v < nv; ++v)
                max_deg = std::max(max_deg, adj.vt_offsets[v + 1] - adj.vt_offsets[v]);
            huge_assign(g.ring_offsets, size_t(nv) + 1, 0u);
            auto ring_pass = [&](bool fill_ring) {
                tbb::parallel_for(
                    tbb::blocked_range<uint32_t>(0, nv, kGrain),
                    [&](const tbb::blocked_range<uint32_t>& r) {
                        std::vector<uint32_t> scratch(max_deg + 1);
                        for (uint32_t v = r.begin(); v < r.end(); ++v) {
                            uint32_t* out = fill_ring ? g.ring.data() + g.ring_offsets[v] : nullptr;
                            uint32_t len = 0;
                            auto emit = [&](uint32_t x) {
                                if (out) out[len] = x;
                                ++len;
                            };
                            const uint32_t b = adj.vt_offsets[v], e = adj.vt_offsets[v + 1];
                            if (!vertex_ring(m, adj.vt_tris.data() + b, e - b, v, scratch.data(), emit))
                                len = 0;
                            if (!fill_ring) g.ring_offsets[v + 1] = len;
                        }
                    },
                    tbb::simple_partitioner());
            };
            ring_pass(false);
            for (uint32_t v = 0; v < nv; ++v) g.ring_offsets[v + 1] += g.ring_offsets[v];
            huge_assign(g.ring, g.ring_offsets[nv], 0u);
            ring_pass(true);
        }

        // Clamp weights like ACVD: zero-area items still move, huge ones cannot dominate. Items with no
        // neighbour and no weight stay at 0 and are never given a cluster.
        double total = 0;
        for (uint32_t i = 0; i < n; ++i) total += g.item[i].w;
        const double mean = n ? total / n : 0;
        if (mean > 0) {
            const double lo = mean * 1e-5, hi = mean * 1e5;
            parallel_items(n, [&](uint32_t i) {
                const double w = g.item[i].w;
                const uint32_t* ac = g.across ? g.across + 3ull * i : nullptr;
                const bool isolated = ac ? (ac[0] == kInvalid) & (ac[1] == kInvalid) & (ac[2] == kInvalid)
                                         : g.nbr_offsets[i] == g.nbr_offsets[i + 1];
                if (w == 0 && isolated) return;
                g.item[i].w = static_cast<float>(std::clamp(w, lo, hi));
            });
        }
    });
    return g;
}

void add_neighbour_lists(ItemGraph& g) {
    if (!g.nbr_offsets.empty() || !g.across) return;
    const uint32_t n = g.num_items();
    g.nbr_offsets.assign(size_t(n) + 1, 0u);
    g.nbrs.clear();
    g.nbrs.reserve(g.num_links);
    for (uint32_t t = 0; t < n; ++t) {
        for (int k = 0; k < 3; ++k)
            if (g.across[3ull * t + k] != kInvalid) g.nbrs.push_back(g.across[3ull * t + k]);
        g.nbr_offsets[t + 1] = static_cast<uint32_t>(g.nbrs.size());
    }
}

}  // namespace meshcvd
