#include "placement.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/task_arena.h>

// Eigen3 is not yet a CMake dependency (find_package(Eigen3)); its headers include each other relatively.
#include <Eigen/Dense>
#include <algorithm>
#include <cassert>
#include <cmath>
#include <memory>

#include "adjacency.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {

namespace {

// Eigenvalues of the cluster quadric below this fraction of the largest are treated as zero, so a
// direction along which the planes hardly vary (flat or gently curved cluster, along a crease) keeps the
// centroid. A crease of dihedral theta split evenly gives a ratio of about (1 - cos theta) / 2: 0.07 at
// 30 degrees, 1 at 90; a smooth cap of half-angle alpha about sin^2(alpha) / 4: 0.045 at 25 degrees.
// Measured (cluster + dual + qem + improve): 1e-2 let curved clusters of coarse outputs drift sideways
// (bunny_zipper -> 300: mean min angle 47.6 against 48.7 with 5e-2; max_planck -> 1500: 48.5 / 48.8) while
// fandisk's mean distance is the same (0.0156% / 0.0157% of the diagonal).
constexpr double kQemCutoff = 5e-2;

// Clusters of up to this many codes (triangles or corners) are projected by a walk from their own
// triangles (see place_vertices), larger ones by a point query.
constexpr uint32_t kWalkCodes = 96;

template <class F>
void run_in_arena(int threads, F&& f) {
    if (threads > 0) {
        tbb::task_arena arena(threads);
        arena.execute(f);
    } else {
        f();
    }
}

struct TriGeom {
    double area;
    double normal[3];  // unit (0 if degenerate)
};

TriGeom tri_geom(const Mesh& m, uint32_t t) {
    const float* P = m.positions.data();
    const uint32_t* T = m.triangles.data() + 3 * std::size_t(t);
    double a[3], b[3], c[3];
    for (int k = 0; k < 3; ++k) {
        a[k] = P[3 * std::size_t(T[0]) + k];
        b[k] = P[3 * std::size_t(T[1]) + k];
        c[k] = P[3 * std::size_t(T[2]) + k];
    }
    double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    TriGeom g{0.5 * l, {0, 0, 0}};
    if (l > 0)
        for (int k = 0; k < 3; ++k) g.normal[k] = n[k] / l;
    return g;
}

}  // namespace

std::vector<float> place_vertices(const Mesh& input, ItemKind kind,
                                  const std::vector<uint32_t>& cluster_of_item, uint32_t num_clusters,
                                  Placement placement, const ClosestPointIndex* index, int threads,
                                  std::vector<uint32_t>* feet) {
    const uint32_t nv = static_cast<uint32_t>(input.num_vertices());
    const uint32_t nf = static_cast<uint32_t>(input.num_triangles());
    const bool tri_items = kind == ItemKind::triangles;
    const uint32_t num_items = tri_items ? nf : nv;
    if (cluster_of_item.size() != num_items)
        throw JobError("", "placement: clustering has " + std::to_string(cluster_of_item.size()) +
                               " items, the mesh " + std::to_string(num_items));
    const float* P = input.positions.data();
    const uint32_t* T = input.triangles.data();

    // Contributions per cluster (CSR, ascending code, so every sum runs in a fixed order). A code is a
    // triangle (triangle items) or a corner 3t+i (vertex items: the triangle's area and plane count a
    // third for the cluster of each of its vertices).
    std::vector<uint32_t> off(std::size_t(num_clusters) + 1, 0), codes;
    auto cluster_of_code = [&](uint32_t code) {
        return tri_items ? cluster_of_item[code] : cluster_of_item[T[code]];
    };
    const uint32_t num_codes = tri_items ? nf : 3 * nf;
    // Counted and filled in two fixed halves at once, each into its own part of every cluster's list
    // (first half's codes first): the lists come out ascending whatever the thread count.
    const uint32_t mid = num_codes / 2;
    std::vector<uint32_t> second(num_clusters, 0);
    uint32_t bad_code[2] = {kInvalid, kInvalid};
    auto count = [&](uint32_t b, uint32_t e, uint32_t* cnt, uint32_t& bad) {
        for (uint32_t code = b; code < e; ++code) {
            const uint32_t c = cluster_of_code(code);
            if (c == kInvalid) continue;
            if (c >= num_clusters) {
                bad = code;
                return;
            }
            ++cnt[c];
        }
    };
    run_in_arena(threads, [&] {
        tbb::parallel_invoke([&] { count(0, mid, off.data() + 1, bad_code[0]); },
                             [&] { count(mid, num_codes, second.data(), bad_code[1]); });
    });
    for (uint32_t bad : bad_code)
        if (bad != kInvalid)
            throw JobError("", "placement: cluster id out of range", "item " + std::to_string(bad));
    const uint32_t run = two_half_prefix(off.data(), second.data(), num_clusters);
    codes.resize(run);
    {
        std::vector<uint32_t> fill(off.begin(), off.end() - 1);
        auto fill_half = [&](uint32_t b, uint32_t e, uint32_t* cur) {
            for (uint32_t code = b; code < e; ++code) {
                const uint32_t c = cluster_of_code(code);
                if (c != kInvalid) codes[cur[c]++] = code;
            }
        };
        run_in_arena(threads, [&] {
            tbb::parallel_invoke([&] { fill_half(0, mid, fill.data()); },
                                 [&] { fill_half(mid, num_codes, second.data()); });
        });
    }
    // Now second[c] is the end of c's list.
    off[0] = 0;
    for (uint32_t c = 0; c < num_clusters; ++c) off[c + 1] = second[c];
    // Vertex items: also each cluster's own vertices (a vertex may have no triangle yet a cluster).
    std::vector<uint32_t> voff, vlist;
    if (!tri_items) {
        voff.assign(std::size_t(num_clusters) + 1, 0);
        for (uint32_t v = 0; v < nv; ++v) {
            uint32_t c = cluster_of_item[v];
            if (c == kInvalid) continue;
            if (c >= num_clusters)
                throw JobError("", "placement: cluster id out of range", "vertex " + std::to_string(v));
            ++voff[c + 1];
        }
        for (uint32_t c = 0; c < num_clusters; ++c) voff[c + 1] += voff[c];
        vlist.resize(voff[num_clusters]);
        std::vector<uint32_t> fill(voff.begin(), voff.end() - 1);
        for (uint32_t v = 0; v < nv; ++v)
            if (cluster_of_item[v] != kInvalid) vlist[fill[cluster_of_item[v]]++] = v;
    }

    // Triangle items, closest placement: is every triangle at v in cluster c?
    std::vector<uint32_t> vt_off, vt;
    if (tri_items && placement == Placement::closest) build_vertex_triangles(input, vt_off, vt);
    auto inside_only = [&](uint32_t v, uint32_t c) {
        for (uint32_t i = vt_off[v]; i < vt_off[v + 1]; ++i)
            if (cluster_of_item[vt[i]] != c) return false;
        return true;
    };

    std::unique_ptr<ClosestPointIndex> own_index;
    if (placement != Placement::closest && !index) {
        own_index = std::make_unique<ClosestPointIndex>(input);
        index = own_index.get();
    }

    std::vector<float> out(3 * std::size_t(num_clusters), 0.f);
    if (feet) feet->assign(num_clusters, kInvalid);
    auto place_one = [&](uint32_t c) {
        const uint32_t b = off[c], e = off[c + 1];
        // Candidate points of the cluster: vertices of its triangles, or its own vertices.
        auto for_each_point = [&](auto&& f) {
            if (tri_items) {
                for (uint32_t i = b; i < e; ++i)
                    for (int k = 0; k < 3; ++k) f(T[3 * std::size_t(codes[i]) + k]);
            } else {
                for (uint32_t i = voff[c]; i < voff[c + 1]; ++i) f(vlist[i]);
            }
        };
        // Area-weighted centroid (eq. 6 with uniform density) and, in the same pass over the triangles
        // (one cross product each: the second pass was a third of the placement's time), the quadric of
        // their planes: sum w (n.x - n.p0)^2 = x^T A x - 2 b.x + c, A = sum w n n^T, b = sum w n (n.p0).
        double sw = 0, s[3] = {0, 0, 0};
        Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
        Eigen::Vector3d bq = Eigen::Vector3d::Zero();
        for (uint32_t i = b; i < e; ++i) {
            uint32_t code = codes[i];
            uint32_t t = tri_items ? code : code / 3;
            TriGeom g = tri_geom(input, t);
            double w = g.area;
            const uint32_t* tv = T + 3 * std::size_t(t);
            if (tri_items) {
                for (int k = 0; k < 3; ++k)
                    s[k] += w *
                            (double(P[3 * std::size_t(tv[0]) + k]) + P[3 * std::size_t(tv[1]) + k] +
                             P[3 * std::size_t(tv[2]) + k]) /
                            3.0;
            } else {
                w /= 3.0;
                for (int k = 0; k < 3; ++k) s[k] += w * P[3 * std::size_t(T[code]) + k];
            }
            sw += w;
            if (placement == Placement::qem) {
                Eigen::Vector3d n(g.normal[0], g.normal[1], g.normal[2]);
                const float* p0 = P + 3 * std::size_t(tv[0]);
                A += w * n * n.transpose();
                bq += (w * (n[0] * p0[0] + n[1] * p0[1] + n[2] * p0[2])) * n;
            }
        }
        double cen[3] = {0, 0, 0};
        if (sw > 0) {
            for (int k = 0; k < 3; ++k) cen[k] = s[k] / sw;
        } else {
            // No area at all: plain mean of the cluster's points.
            uint64_t n = 0;
            for_each_point([&](uint32_t v) {
                for (int k = 0; k < 3; ++k) cen[k] += P[3 * std::size_t(v) + k];
                ++n;
            });
            if (n == 0) return;  // empty cluster: stays at the origin
            for (int k = 0; k < 3; ++k) cen[k] /= double(n);
        }
        auto d2_to = [&](uint32_t v, const double* q) {
            double d = 0;
            for (int k = 0; k < 3; ++k) {
                double x = P[3 * std::size_t(v) + k] - q[k];
                d += x * x;
            }
            return d;
        };
        double pos[3] = {cen[0], cen[1], cen[2]};
        if (placement == Placement::closest) {
            // Paper 6.1: the input vertex nearest the centroid (ties: lowest index).
            // Triangle items: a vertex on the cluster's border is shared with a neighbour, which may pick
            // it too (two coarse vertices at one point: zero-area triangles); vertices inside the cluster
            // come first, the border only for a cluster without any.
            uint32_t best = kInvalid;
            double bd = HUGE_VAL;
            for (int pass = tri_items ? 0 : 1; pass < 2 && best == kInvalid; ++pass)
                for_each_point([&](uint32_t v) {
                    if (pass == 0 && !inside_only(v, c)) return;
                    double d = d2_to(v, cen);
                    if (d < bd || (d == bd && v < best)) bd = d, best = v;
                });
            if (best != kInvalid)
                for (int k = 0; k < 3; ++k) pos[k] = P[3 * std::size_t(best) + k];
        } else {
            if (placement == Placement::qem && sw > 0) {
                // About the centroid, x = cen + y: A y = r with r = b - A cen.
                const Eigen::Vector3d r = bq - A * Eigen::Vector3d(cen[0], cen[1], cen[2]);
                Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(A);
                const Eigen::Vector3d& lam = es.eigenvalues();  // ascending
                const double lmax = lam[2];
                Eigen::Vector3d y = Eigen::Vector3d::Zero();
                if (es.info() == Eigen::Success && lmax > 0)
                    for (int i = 0; i < 3; ++i)
                        if (lam[i] > kQemCutoff * lmax) {
                            Eigen::Vector3d vi = es.eigenvectors().col(i);
                            y += vi * (vi.dot(r) / lam[i]);
                        }
                // Kept inside the cluster: a minimizer beyond the cluster's radius is the quadric being
                // ill-conditioned, not a feature of this cluster. |y|^2 <= max_v |v - cen|^2 holds as soon
                // as one point is that far: the scan stops there (usually within a few points) instead of
                // measuring the radius (a fifth of the placement's instructions).
                const double y2 = y.squaredNorm();
                bool inside = y2 <= 0;
                if (!inside && std::isfinite(y2)) {
                    if (tri_items) {
                        for (uint32_t i = b; i < e && !inside; ++i)
                            for (int k = 0; k < 3 && !inside; ++k)
                                inside = d2_to(T[3 * std::size_t(codes[i]) + k], cen) >= y2;
                    } else {
                        for (uint32_t i = voff[c]; i < voff[c + 1] && !inside; ++i)
                            inside = d2_to(vlist[i], cen) >= y2;
                    }
                }
                if (inside && std::isfinite(y2))
                    for (int k = 0; k < 3; ++k) pos[k] = cen[k] + y[k];
            }
            // The point is near the cluster's own triangles: a walk over the input from the one whose
            // centroid is nearest (closest_walk) bounds its distance to the surface, and a point query
            // within that radius (a few BVH levels) finds the nearest point, the same one as a query
            // that starts at twice the mean edge length (closest()) but a third cheaper. The walk's
            // point alone (a local minimum of the distance) differs where the surface is noisy:
            // igea -> 10000 min angle 32.9 -> 31.3 degrees, max_planck -> 1500 mean min angle -0.03.
            // Large clusters (small N) go to closest() directly: the search for the start triangle
            // reads all of their triangles, more than the query costs (torus 1M -> 1000: +50M).
            uint32_t start = kInvalid;
            double sd = HUGE_VAL;
            for (uint32_t i = b; i < e && e - b <= kWalkCodes; ++i) {
                const uint32_t t = tri_items ? codes[i] : codes[i] / 3;
                const uint32_t* tv = T + 3 * std::size_t(t);
                double d = 0;
                for (int k = 0; k < 3; ++k) {
                    const double x = (double(P[3 * std::size_t(tv[0]) + k]) + P[3 * std::size_t(tv[1]) + k] +
                                      P[3 * std::size_t(tv[2]) + k]) * (1.0 / 3.0) - pos[k];
                    d += x * x;
                }
                if (d < sd) sd = d, start = t;
            }
            ClosestPointIndex::HitD h{{pos[0], pos[1], pos[2]}, kInvalid, HUGE_VAL};
            if (start != kInvalid) {
                double ta[3], tb[3], tc[3], q[3];
                index->triangle(start, ta, tb, tc);
                const double slack = 1e-9 * index->diagonal();
                const double r = std::sqrt(closest_point_on_triangle(pos, ta, tb, tc, q));
                const ClosestPointIndex::HitD w = index->closest_walk(pos, start, r * (1 + 1e-6) + slack);
                if (w.triangle != kInvalid) h = index->closest_within(pos, std::sqrt(w.distance2) * (1 + 1e-6) + slack);
            }
            if (h.triangle == kInvalid) h = index->closest(pos);
            if (h.triangle != kInvalid)
                for (int k = 0; k < 3; ++k) pos[k] = h.point[k];
            if (feet) (*feet)[c] = h.triangle;
        }
        for (int k = 0; k < 3; ++k) out[3 * std::size_t(c) + k] = static_cast<float>(pos[k]);
    };

    run_in_arena(threads, [&] {
        if (placement != Placement::closest) index->prepare_walks();
        tbb::parallel_for(tbb::blocked_range<uint32_t>(0, num_clusters, 64),
                          [&](const tbb::blocked_range<uint32_t>& rg) {
                              for (uint32_t c = rg.begin(); c != rg.end(); ++c) place_one(c);
                          });
    });
    return out;
}

}  // namespace meshcvd
