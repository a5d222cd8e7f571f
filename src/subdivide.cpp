// Refining coarse input (see clean.hpp): long edges are split at their midpoints, then 1:4 midpoint
// subdivision runs as often as needed. Every new vertex lies on an input triangle, so the surface is
// unchanged; every triangle on a split edge is split on it, so the mesh stays conforming.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <string>

#include "clean_detail.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {
namespace {

constexpr uint32_t kGrain = 4096;
constexpr uint64_t kMaxTriangles = (0xffffffffull - 3) / 3;  // 3 * triangles fits a 32-bit half-edge
constexpr int kMaxLongEdgePasses = 8;

template <class F>
void for_chunks(uint32_t n, const F& f) {
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, kGrain),
                      [&](const tbb::blocked_range<uint32_t>& r) { f(r.begin(), r.end()); });
}

// Undirected edges: tri_edge[3t+i] is the edge from corner i to corner i+1; edge e joins ev[2e] and
// ev[2e+1] (in no particular order).
struct Edges {
    uint32_t count = 0;
    std::vector<uint32_t> tri_edge, ev;
};

// Numbers edges in order of their first half-edge (the one of the lowest triangle on the edge), so
// the numbering is independent of the thread count. Works on non-manifold edges too.
Edges number_edges(uint32_t nv, const std::vector<uint32_t>& tris) {
    const uint32_t nt = static_cast<uint32_t>(tris.size() / 3);
    const uint32_t* T = tris.data();
    std::vector<uint32_t> off, vt;
    detail::vertex_triangles(nv, tris, {}, off, vt);
    Edges e;
    e.tri_edge.resize(3ull * nt);
    // First pass: the first half-edge of each half-edge's edge. Edges between two vertices of many
    // triangles are grouped by sorting instead (see detail::kHeavy).
    const uint32_t chunks = static_cast<uint32_t>((uint64_t(nt) + kGrain - 1) / kGrain);
    std::vector<std::vector<uint32_t>> heavy(chunks);
    tbb::parallel_for(uint32_t(0), chunks, [&](uint32_t chunk) {
        std::vector<uint32_t> L;
        const uint32_t begin = chunk * kGrain,
                       end = static_cast<uint32_t>(std::min<uint64_t>(nt, (uint64_t(chunk) + 1) * kGrain));
        for (uint32_t t = begin; t < end; ++t)
            for (uint32_t i = 0; i < 3; ++i) {
                const uint32_t a = T[3 * t + i], b = T[3 * t + (i + 1) % 3];
                if (detail::is_heavy(a, b, off.data())) {
                    heavy[chunk].push_back(3 * t + i);
                    continue;
                }
                detail::triangles_on_edge(a, b, T, off.data(), vt.data(), L);
                assert(!L.empty() && L[0] <= t);
                const uint32_t x = L[0], ca = detail::corner_of(T, x, a), cb = detail::corner_of(T, x, b);
                e.tri_edge[3 * t + i] = 3 * x + ((ca + 1) % 3 == cb ? ca : cb);
            }
    });
    std::vector<uint32_t> hv;
    for (const auto& v : heavy) hv.insert(hv.end(), v.begin(), v.end());
    detail::group_half_edges(T, hv, [&](const std::vector<uint32_t>& g) {
        for (uint32_t h : g) e.tri_edge[h] = g[0];
    });
    // Second pass, ascending: a first half-edge precedes the others of its edge, so theirs is
    // already renumbered when they are reached.
    e.ev.reserve(3ull * nt);
    for (uint32_t h = 0; h < 3 * nt; ++h) {
        const uint32_t x = e.tri_edge[h];
        if (x == h) {
            e.tri_edge[h] = e.count++;
            e.ev.push_back(T[h]);
            e.ev.push_back(T[h - h % 3 + (h % 3 + 1) % 3]);
        } else {
            e.tri_edge[h] = e.tri_edge[x];
        }
    }
    return e;
}

double dist2(const std::vector<float>& P, uint32_t a, uint32_t b) {
    const double dx = double(P[3ull * a]) - P[3ull * b], dy = double(P[3ull * a + 1]) - P[3ull * b + 1],
                 dz = double(P[3ull * a + 2]) - P[3ull * b + 2];
    return dx * dx + dy * dy + dz * dz;
}

void add_midpoints(std::vector<float>& P, uint32_t nv, const Edges& e, const std::vector<uint32_t>& which) {
    // which[k] = the edge whose midpoint becomes vertex nv + k.
    const uint32_t n = static_cast<uint32_t>(which.size());
    P.resize(3ull * (nv + uint64_t(n)));
    for_chunks(n, [&](uint32_t begin, uint32_t end) {
        for (uint32_t k = begin; k < end; ++k) {
            const uint32_t a = e.ev[2ull * which[k]], b = e.ev[2ull * which[k] + 1];
            for (int c = 0; c < 3; ++c)
                P[3ull * (nv + k) + c] =
                    static_cast<float>(0.5 * (double(P[3ull * a + c]) + P[3ull * b + c]));
        }
    });
}

// One pass of long-edge splitting; returns the number of edges split (0: nothing to do or limit).
// `e` are the edges of `m`.
uint32_t split_long_edges(Mesh& m, std::vector<uint32_t>& origin, const Edges& e, double limit2,
                          uint64_t max_triangles) {
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices()),
                   nt = static_cast<uint32_t>(m.num_triangles());
    std::vector<uint32_t> mid(e.count, kInvalid), which;
    for (uint32_t k = 0; k < e.count; ++k)
        if (dist2(m.positions, e.ev[2ull * k], e.ev[2ull * k + 1]) > limit2) {
            mid[k] = nv + static_cast<uint32_t>(which.size());
            which.push_back(k);
        }
    if (which.empty()) return 0;
    // A triangle with k split edges becomes k + 1 triangles.
    std::vector<uint32_t> first(nt + 1);
    uint64_t total = 0;
    for (uint32_t t = 0; t < nt; ++t) {
        first[t] = static_cast<uint32_t>(std::min<uint64_t>(total, kInvalid));
        total += 1;
        for (int i = 0; i < 3; ++i) total += mid[e.tri_edge[3ull * t + i]] != kInvalid;
    }
    if (total > max_triangles || total > kMaxTriangles || nv + uint64_t(which.size()) >= kInvalid) return 0;
    first[nt] = static_cast<uint32_t>(total);
    add_midpoints(m.positions, nv, e, which);
    std::vector<uint32_t> out(3 * total), out_origin(total);
    const std::vector<float>& P = m.positions;
    const uint32_t* T = m.triangles.data();
    for_chunks(nt, [&](uint32_t begin, uint32_t end) {
        for (uint32_t t = begin; t < end; ++t) {
            uint32_t* o = &out[3ull * first[t]];
            auto emit = [&](uint32_t a, uint32_t b, uint32_t c) {
                o[0] = a, o[1] = b, o[2] = c;
                o += 3;
            };
            const uint32_t v[3] = {T[3 * t], T[3 * t + 1], T[3 * t + 2]};
            const uint32_t s[3] = {mid[e.tri_edge[3 * t]], mid[e.tri_edge[3 * t + 1]],
                                   mid[e.tri_edge[3 * t + 2]]};
            const int k = (s[0] != kInvalid) + (s[1] != kInvalid) + (s[2] != kInvalid);
            // Rotations keep the corner order, hence the orientation.
            if (k == 0) {
                emit(v[0], v[1], v[2]);
            } else if (k == 1) {
                const int r = s[0] != kInvalid ? 0 : s[1] != kInvalid ? 1 : 2;
                const uint32_t a = v[r], b = v[(r + 1) % 3], c = v[(r + 2) % 3], m0 = s[r];
                emit(a, m0, c);
                emit(m0, b, c);
            } else if (k == 2) {
                const int j = s[0] == kInvalid ? 0 : s[1] == kInvalid ? 1 : 2;  // the unsplit edge
                const int r = (j + 1) % 3;  // rotate so that the unsplit edge runs from c to a
                const uint32_t a = v[r], b = v[(r + 1) % 3], c = v[(r + 2) % 3], m0 = s[r],
                               m1 = s[(r + 1) % 3];
                emit(m0, b, m1);
                // The quad a m0 m1 c is cut along its shorter diagonal.
                if (dist2(P, a, m1) <= dist2(P, m0, c)) {
                    emit(a, m0, m1);
                    emit(a, m1, c);
                } else {
                    emit(a, m0, c);
                    emit(m0, m1, c);
                }
            } else {
                emit(v[0], s[0], s[2]);
                emit(s[0], v[1], s[1]);
                emit(s[2], s[1], v[2]);
                emit(s[0], s[1], s[2]);
            }
            assert(o == &out[3ull * first[t + 1]]);
            std::fill(&out_origin[first[t]], &out_origin[first[t + 1]], origin[t]);
        }
    });
    m.triangles.swap(out);
    origin.swap(out_origin);
    return static_cast<uint32_t>(which.size());
}

// 1:4 midpoint subdivision. When `next` is given, the edges of the result are derived from `e`
// without a search: parent edge k gives edges 2k (from ev[2k] to the midpoint) and 2k+1, and
// triangle t adds the inner edges 2E + 3t + {0, 1, 2} = (m0 m1), (m1 m2), (m2 m0).
void subdivide_once(Mesh& m, std::vector<uint32_t>& origin, const Edges& e, Edges* next) {
    const uint32_t nv = static_cast<uint32_t>(m.num_vertices()),
                   nt = static_cast<uint32_t>(m.num_triangles());
    {
        std::vector<uint32_t> all(e.count);
        for (uint32_t k = 0; k < e.count; ++k) all[k] = k;
        add_midpoints(m.positions, nv, e, all);
    }
    std::vector<uint32_t> out(12ull * nt), out_origin(4ull * nt);
    const uint32_t E = e.count;
    if (next) {
        next->count = 2 * E + 3 * nt;
        next->tri_edge.resize(12ull * nt);
        next->ev.resize(2ull * next->count);
        for_chunks(E, [&](uint32_t begin, uint32_t end) {
            for (uint32_t k = begin; k < end; ++k) {
                next->ev[4ull * k] = e.ev[2ull * k];
                next->ev[4ull * k + 1] = nv + k;
                next->ev[4ull * k + 2] = e.ev[2ull * k + 1];
                next->ev[4ull * k + 3] = nv + k;
            }
        });
    }
    const uint32_t* T = m.triangles.data();
    for_chunks(nt, [&](uint32_t begin, uint32_t end) {
        for (uint32_t t = begin; t < end; ++t) {
            const uint32_t a = T[3 * t], b = T[3 * t + 1], c = T[3 * t + 2];
            const uint32_t e0 = e.tri_edge[3 * t], e1 = e.tri_edge[3 * t + 1], e2 = e.tri_edge[3 * t + 2];
            const uint32_t m0 = nv + e0, m1 = nv + e1, m2 = nv + e2;
            const uint32_t child[12] = {a, m0, m2, m0, b, m1, m2, m1, c, m0, m1, m2};
            std::copy(child, child + 12, &out[12ull * t]);
            std::fill(&out_origin[4ull * t], &out_origin[4ull * t + 4], origin[t]);
            if (next) {
                // Half of parent edge k at vertex x.
                auto half = [&](uint32_t k, uint32_t x) { return 2 * k + (e.ev[2ull * k] == x ? 0 : 1); };
                const uint32_t in = 2 * E + 3 * t;  // (m0 m1), (m1 m2), (m2 m0)
                const uint32_t ce[12] = {half(e0, a), in + 2, half(e2, a), half(e0, b),
                                         half(e1, b), in,     in + 1,      half(e1, c),
                                         half(e2, c), in,     in + 1,      in + 2};
                std::copy(ce, ce + 12, &next->tri_edge[12ull * t]);
                next->ev[2ull * (in)] = m0, next->ev[2ull * in + 1] = m1;
                next->ev[2ull * (in + 1)] = m1, next->ev[2ull * (in + 1) + 1] = m2;
                next->ev[2ull * (in + 2)] = m2, next->ev[2ull * (in + 2) + 1] = m0;
            }
        }
    });
    m.triangles.swap(out);
    origin.swap(out_origin);
}

}  // namespace

RefineResult refine(const Mesh& mesh, const RefineOptions& o) {
    if (mesh.positions.size() % 3 != 0 || mesh.triangles.size() % 3 != 0)
        throw InputError("", "array size is not a multiple of 3");
    if (mesh.num_vertices() >= kInvalid || mesh.num_triangles() > kMaxTriangles)
        throw InputError("", "mesh too large to refine");
    const uint32_t nv0 = static_cast<uint32_t>(mesh.num_vertices());
    for (std::size_t i = 0; i < mesh.triangles.size(); i += 3) {
        const uint32_t a = mesh.triangles[i], b = mesh.triangles[i + 1], c = mesh.triangles[i + 2];
        if (a >= nv0 || b >= nv0 || c >= nv0)
            throw InputError("", "vertex index out of range", "triangle " + std::to_string(i / 3));
        if (a == b || b == c || a == c)
            throw InputError("", "repeated vertex index (clean the mesh first)",
                             "triangle " + std::to_string(i / 3));
    }
    RefineResult r;
    r.mesh = mesh;
    r.triangle_origin.resize(mesh.num_triangles());
    for (uint32_t t = 0; t < r.triangle_origin.size(); ++t) r.triangle_origin[t] = t;
    const uint64_t limit = std::min<uint64_t>(o.max_triangles, kMaxTriangles);

    Edges e;  // of r.mesh whenever `have_edges`
    bool have_edges = false;
    if (o.max_edge_ratio > 0 && std::isfinite(o.max_edge_ratio) && mesh.num_triangles() > 0) {
        e = number_edges(nv0, mesh.triangles);
        have_edges = true;
        double sum = 0;
        for (uint32_t k = 0; k < e.count; ++k)
            sum += std::sqrt(dist2(mesh.positions, e.ev[2ull * k], e.ev[2ull * k + 1]));
        const double limit_len = o.max_edge_ratio * sum / e.count;
        for (int pass = 0; pass < kMaxLongEdgePasses; ++pass) {
            const uint32_t n = split_long_edges(r.mesh, r.triangle_origin, e, limit_len * limit_len, limit);
            if (n == 0) break;
            r.long_edge_splits += n;
            e = number_edges(static_cast<uint32_t>(r.mesh.num_vertices()), r.mesh.triangles);
        }
    }

    uint64_t nt = r.mesh.num_triangles();
    if (o.min_triangles > nt) {
        if (nt == 0) throw JobError("", "cannot refine a mesh without triangles");
        uint32_t levels = 0;
        for (uint64_t n = nt; n < o.min_triangles; n *= 4, ++levels)
            if (n > limit / 4)
                throw JobError("", "N too large: would need " + std::to_string(4 * n) + " triangles, limit " +
                                       std::to_string(limit));
        if (!have_edges) e = number_edges(static_cast<uint32_t>(r.mesh.num_vertices()), r.mesh.triangles);
        for (uint32_t l = 0; l < levels; ++l) {
            // Vertices grow by the edge count, at most 1.5 triangles: bounded by the triangle limit.
            if (r.mesh.num_vertices() + uint64_t(e.count) >= kInvalid)
                throw JobError("", "too many vertices");
            Edges next;
            subdivide_once(r.mesh, r.triangle_origin, e, l + 1 < levels ? &next : nullptr);
            e = std::move(next);
            ++r.subdivisions;
        }
    }
    return r;
}

}  // namespace meshcvd
