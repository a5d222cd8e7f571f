// Closest point on a triangle and on a mesh (the index), and the three vertex placements.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "closest_point.hpp"
#include "improve.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/dual.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"
#include "placement.hpp"

using namespace meshcvd;

namespace {

double d2(const double* a, const double* b) {
    return (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]);
}

// Unit cube [0,1]^3, each face an n x n grid of quads split in two, vertices welded, outward CCW.
Mesh make_cube(int n) {
    Mesh m;
    std::vector<int> id((n + 1) * (n + 1) * (n + 1), -1);
    auto vid = [&](int i, int j, int k) {
        int& r = id[(i * (n + 1) + j) * (n + 1) + k];
        if (r < 0) {
            r = static_cast<int>(m.num_vertices());
            m.positions.push_back(float(i) / n);
            m.positions.push_back(float(j) / n);
            m.positions.push_back(float(k) / n);
        }
        return uint32_t(r);
    };
    // Face axis `ax` at side s (0 or n); (u, v) the other two axes in right-handed order.
    for (int ax = 0; ax < 3; ++ax)
        for (int s = 0; s <= n; s += n) {
            int u = (ax + 1) % 3, v = (ax + 2) % 3;
            for (int a = 0; a < n; ++a)
                for (int b = 0; b < n; ++b) {
                    uint32_t q[4];
                    int uv[4][2] = {{a, b}, {a + 1, b}, {a + 1, b + 1}, {a, b + 1}};
                    for (int c = 0; c < 4; ++c) {
                        int x[3];
                        x[ax] = s, x[u] = uv[c][0], x[v] = uv[c][1];
                        q[c] = vid(x[0], x[1], x[2]);
                    }
                    // (u, v) counter-clockwise seen from +ax; flip for the s = 0 side.
                    if (s == n) {
                        m.triangles.insert(m.triangles.end(), {q[0], q[1], q[2], q[0], q[2], q[3]});
                    } else {
                        m.triangles.insert(m.triangles.end(), {q[0], q[2], q[1], q[0], q[3], q[2]});
                    }
                }
        }
    return m;
}

uint32_t octant(double x, double y, double z) {
    return (x > 0.5 ? 1 : 0) | (y > 0.5 ? 2 : 0) | (z > 0.5 ? 4 : 0);
}

std::vector<uint32_t> octant_clusters(const Mesh& m, ItemKind kind) {
    std::vector<uint32_t> c;
    const float* P = m.positions.data();
    if (kind == ItemKind::vertices) {
        for (size_t v = 0; v < m.num_vertices(); ++v)
            c.push_back(octant(P[3 * v], P[3 * v + 1], P[3 * v + 2]));
    } else {
        for (size_t t = 0; t < m.num_triangles(); ++t) {
            double s[3] = {0, 0, 0};
            for (int k = 0; k < 3; ++k)
                for (int j = 0; j < 3; ++j) s[j] += P[3 * m.triangles[3 * t + k] + j] / 3.0;
            c.push_back(octant(s[0], s[1], s[2]));
        }
    }
    return c;
}

}  // namespace

TEST(ClosestPointTriangle, Regions) {
    const double a[3] = {0, 0, 0}, b[3] = {1, 0, 0}, c[3] = {0, 1, 0};
    struct Case {
        double p[3], q[3];
    } cases[] = {
        {{-1, -1, 1}, {0, 0, 0}},        // vertex a
        {{2, -0.5, -1}, {1, 0, 0}},      // vertex b
        {{-0.2, 3, 0}, {0, 1, 0}},       // vertex c
        {{0.5, -1, 2}, {0.5, 0, 0}},     // edge ab
        {{-1, 0.25, 0}, {0, 0.25, 0}},   // edge ca
        {{1, 1, -3}, {0.5, 0.5, 0}},     // edge bc
        {{0.2, 0.3, 5}, {0.2, 0.3, 0}},  // face
        {{0.2, 0.3, 0}, {0.2, 0.3, 0}},  // on the face
    };
    for (const Case& k : cases) {
        double out[3], bary[3];
        double dd = closest_point_on_triangle(k.p, a, b, c, out, bary);
        EXPECT_NEAR(out[0], k.q[0], 1e-12);
        EXPECT_NEAR(out[1], k.q[1], 1e-12);
        EXPECT_NEAR(out[2], k.q[2], 1e-12);
        EXPECT_NEAR(dd, d2(k.p, k.q), 1e-12);
        EXPECT_NEAR(bary[0] + bary[1] + bary[2], 1.0, 1e-12);
    }
}

TEST(ClosestPointTriangle, DegenerateAndRandomAgainstSampling) {
    // Repeated vertex and collinear triangles behave as segments, never NaN.
    const double a[3] = {0, 0, 0}, b[3] = {2, 0, 0}, p[3] = {1, 1, 0}, p2[3] = {3, 0, 1};
    double out[3];
    EXPECT_NEAR(closest_point_on_triangle(p, a, a, b, out), 1.0, 1e-12);
    EXPECT_NEAR(out[0], 1.0, 1e-12);
    const double mid[3] = {1, 0, 0};
    EXPECT_NEAR(closest_point_on_triangle(p2, a, mid, b, out), 2.0, 1e-12);
    EXPECT_NEAR(closest_point_on_triangle(p2, a, a, a, out), 10.0, 1e-12);

    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> U(-1, 1);
    for (int it = 0; it < 200; ++it) {
        double v[3][3], q[3];
        for (auto& x : v)
            for (double& y : x) y = U(rng);
        for (double& y : q) y = 2 * U(rng);
        double best = closest_point_on_triangle(q, v[0], v[1], v[2], out);
        // No sampled point of the triangle is closer (the exact minimum is below every sample).
        const int n = 60;
        double sampled = HUGE_VAL;
        for (int i = 0; i <= n; ++i)
            for (int j = 0; i + j <= n; ++j) {
                double u = double(i) / n, w = double(j) / n, s[3];
                for (int k = 0; k < 3; ++k) s[k] = (1 - u - w) * v[0][k] + u * v[1][k] + w * v[2][k];
                sampled = std::min(sampled, d2(q, s));
            }
        EXPECT_LE(best, sampled + 1e-12);
        EXPECT_GT(best, sampled - 0.05);  // and close to the sampled minimum
    }
}

// An index that borrows the mesh's arrays answers exactly as one with its own copies, whether the
// positions can be shared (spare capacity) or must still be copied.
TEST(ClosestPoint, BorrowingIndexAnswersAsACopyingOne) {
    for (bool spare : {true, false}) {
        SCOPED_TRACE(spare);
        Mesh m = make_torus(4000, 0.35, 0.8, 5);
        if (spare) m.positions.reserve(m.positions.size() + 1);
        else m.positions.shrink_to_fit();
        const ClosestPointIndex own(m, IndexQuality::low);
        const ClosestPointIndex borrowed(m, IndexQuality::low, ClosestPointIndex::Borrow{});
        std::mt19937_64 rng(11);
        std::uniform_real_distribution<double> U(-1.6, 1.6);
        for (int i = 0; i < 200; ++i) {
            const double p[3] = {U(rng), U(rng), U(rng)};
            const ClosestPointIndex::HitD a = own.closest(p), b = borrowed.closest(p);
            ASSERT_NE(a.triangle, kInvalid);
            EXPECT_EQ(a.triangle, b.triangle);
            EXPECT_EQ(a.distance2, b.distance2);
            const ClosestPointIndex::HitD wa = own.closest_walk(p, 7, 0.5), wb = borrowed.closest_walk(p, 7, 0.5);
            EXPECT_EQ(wa.triangle, wb.triangle);
            EXPECT_EQ(wa.distance2, wb.distance2);
        }
    }
}

namespace {
void check_index_against_brute_force(const Mesh& m, uint64_t seed) {
    ClosestPointIndex index(m);
    ASSERT_EQ(index.num_triangles(), m.num_triangles());
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1.6, 1.6);
    std::vector<float> pts;
    for (int i = 0; i < 300; ++i) pts.push_back(static_cast<float>(U(rng)));
    const size_t n = pts.size() / 3;
    std::vector<ClosestPointIndex::Hit> batch(n);
    index.closest_batch(pts.data(), n, batch.data(), 2);
    const float* P = m.positions.data();
    for (size_t i = 0; i < n; ++i) {
        double p[3] = {pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
        double best = HUGE_VAL;
        for (size_t t = 0; t < m.num_triangles(); ++t) {
            double v[3][3], out[3];
            for (int c = 0; c < 3; ++c)
                for (int k = 0; k < 3; ++k) v[c][k] = P[3 * m.triangles[3 * t + c] + k];
            best = std::min(best, closest_point_on_triangle(p, v[0], v[1], v[2], out));
        }
        ClosestPointIndex::HitD h = index.closest(p);
        ASSERT_NE(h.triangle, kInvalid);
        EXPECT_NEAR(h.distance2, best, 1e-9 * (1 + best));
        EXPECT_NEAR(d2(p, h.point), h.distance2, 1e-9 * (1 + best));
        EXPECT_NEAR(batch[i].distance2, best, 1e-5 * (1 + best));
        EXPECT_EQ(batch[i].triangle, h.triangle);
        // Within a radius: the same answer when the radius covers it, nothing when it does not.
        ClosestPointIndex::HitD w = index.closest_within(p, std::sqrt(best) * 1.01 + 1e-9);
        EXPECT_EQ(w.triangle, h.triangle);
        if (best > 1e-6) {
            EXPECT_EQ(index.closest_within(p, std::sqrt(best) * 0.99).triangle, kInvalid);
        }
    }
}
}  // namespace

TEST(ClosestPointIndex, SphereMatchesBruteForce) {
    check_index_against_brute_force(make_sphere(4000, 0.5, 3), 11);
}

TEST(ClosestPointIndex, TorusMatchesBruteForce) {
    check_index_against_brute_force(make_torus(4000, 0.35, 0.5, 2), 12);
}

TEST(ClosestPointIndex, TrianglesWithinMatchesBruteForce) {
    Mesh m = make_torus(3000, 0.35, 0.5, 5);
    ClosestPointIndex index(m);
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> U(-1.4, 1.4);
    const float* P = m.positions.data();
    for (int it = 0; it < 40; ++it) {
        double p[3] = {U(rng), U(rng), 0.3 * U(rng)}, r = 0.05 + 0.2 * (it % 4);
        std::vector<uint32_t> got, want;
        index.triangles_within(p, r, got);
        for (uint32_t t = 0; t < m.num_triangles(); ++t) {
            double v[3][3], out[3];
            for (int c = 0; c < 3; ++c)
                for (int k = 0; k < 3; ++k) v[c][k] = P[3 * m.triangles[3 * t + c] + k];
            if (closest_point_on_triangle(p, v[0], v[1], v[2], out) <= r * r) want.push_back(t);
        }
        EXPECT_EQ(got, want) << it;
        double a[3], b[3], c[3];
        index.triangle(7, a, b, c);
        EXPECT_EQ(a[0], P[3 * m.triangles[21]]);
        EXPECT_EQ(c[2], P[3 * m.triangles[23] + 2]);
    }
}

// The index groups triangles into BVH primitives: consecutive ones when the file's order is coherent,
// along a Morton curve when it is not (a shuffled mesh), none for small meshes; a group far larger
// than an edge is split. Whatever the grouping, the answer is the brute-force one exactly, ties
// (points at shared vertices and edges) included: the nearest triangle with the lowest index.
TEST(ClosestPointIndex, EveryGroupingMatchesBruteForceWithTies) {
    Mesh coherent = make_torus(4000, 0.35, 0.5, 4);
    Mesh shuffled = coherent;
    {
        std::vector<uint32_t> perm(shuffled.num_triangles());
        for (uint32_t t = 0; t < perm.size(); ++t) perm[t] = t;
        std::shuffle(perm.begin(), perm.end(), std::mt19937_64(9));
        for (uint32_t t = 0; t < perm.size(); ++t)
            for (int c = 0; c < 3; ++c) shuffled.triangles[3 * t + c] = coherent.triangles[3 * perm[t] + c];
    }
    Mesh with_sliver = coherent;  // one long triangle across the hole: its group is split
    with_sliver.triangles.insert(with_sliver.triangles.begin() + 3 * 1000, {0u, 1000u, 1500u});
    Mesh small = make_torus(120, 0.35, 0.5, 4);
    for (const Mesh* m : {&coherent, &shuffled, &with_sliver, &small}) {
        SCOPED_TRACE(m->num_triangles());
        for (bool borrow : {false, true}) {
            std::unique_ptr<ClosestPointIndex> own;
            if (borrow)
                own = std::make_unique<ClosestPointIndex>(*m, IndexQuality::low, ClosestPointIndex::Borrow{});
            else
                own = std::make_unique<ClosestPointIndex>(*m, IndexQuality::low);
            const ClosestPointIndex& index = *own;
            const float* P = m->positions.data();
            std::mt19937_64 rng(5);
            std::uniform_real_distribution<double> U(-1.5, 1.5);
            for (int i = 0; i < 160; ++i) {
                double p[3];
                const uint32_t v = m->triangles[(37 * i) % m->triangles.size()];
                for (int k = 0; k < 3; ++k) p[k] = i % 2 ? U(rng) : double(P[3 * v + k]);  // vertices: ties
                double best = HUGE_VAL;
                uint32_t best_t = kInvalid;
                std::vector<uint32_t> want;
                const double r = 0.1;
                for (uint32_t t = 0; t < m->num_triangles(); ++t) {
                    double q[3][3], out[3];
                    for (int c = 0; c < 3; ++c)
                        for (int k = 0; k < 3; ++k) q[c][k] = P[3 * m->triangles[3 * t + c] + k];
                    const double d = closest_point_on_triangle(p, q[0], q[1], q[2], out);
                    if (d < best) best = d, best_t = t;
                    if (d <= r * r) want.push_back(t);
                }
                const ClosestPointIndex::HitD h = index.closest(p);
                EXPECT_EQ(h.triangle, best_t) << i;
                EXPECT_EQ(h.distance2, best) << i;
                std::vector<uint32_t> got;
                index.triangles_within(p, r, got);
                EXPECT_EQ(got, want) << i;
            }
        }
    }
}

TEST(ClosestPointIndex, EmptyMesh) {
    Mesh m;
    ClosestPointIndex index(m);
    float p[3] = {0, 0, 0};
    EXPECT_EQ(index.closest(p).triangle, kInvalid);
}

TEST(Placement, CubeCornersQemExact) {
    Mesh cube = make_cube(5);
    ClosestPointIndex index(cube);
    for (ItemKind kind : {ItemKind::triangles, ItemKind::vertices}) {
        std::vector<uint32_t> cl = octant_clusters(cube, kind);
        std::vector<float> q = place_vertices(cube, kind, cl, 8, Placement::qem, &index, 2);
        ASSERT_EQ(q.size(), 24u);
        for (uint32_t c = 0; c < 8; ++c) {
            double corner[3] = {double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)};
            double p[3] = {q[3 * c], q[3 * c + 1], q[3 * c + 2]};
            EXPECT_LT(std::sqrt(d2(p, corner)), 1e-5) << "cluster " << c;
        }
    }
}

TEST(Placement, CubeClosestAndProject) {
    Mesh cube = make_cube(5);
    ClosestPointIndex index(cube);
    for (ItemKind kind : {ItemKind::triangles, ItemKind::vertices}) {
        std::vector<uint32_t> cl = octant_clusters(cube, kind);
        std::vector<float> cv = place_vertices(cube, kind, cl, 8, Placement::closest, nullptr, 1);
        std::vector<float> pr = place_vertices(cube, kind, cl, 8, Placement::project, &index, 1);
        for (uint32_t c = 0; c < 8; ++c) {
            // closest: exactly an input vertex, in the cluster's octant.
            bool is_vertex = false;
            for (size_t v = 0; v < cube.num_vertices() && !is_vertex; ++v)
                is_vertex = cube.positions[3 * v] == cv[3 * c] &&
                            cube.positions[3 * v + 1] == cv[3 * c + 1] &&
                            cube.positions[3 * v + 2] == cv[3 * c + 2];
            EXPECT_TRUE(is_vertex) << c;
            // project: on the surface (one coordinate 0 or 1), in the octant, not at the corner.
            double p[3] = {pr[3 * c], pr[3 * c + 1], pr[3 * c + 2]};
            double on = HUGE_VAL;
            for (int k = 0; k < 3; ++k) on = std::min({on, std::fabs(p[k]), std::fabs(p[k] - 1)});
            EXPECT_LT(on, 1e-6) << c;
            EXPECT_EQ(octant(p[0], p[1], p[2]), c);
            double corner[3] = {double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)};
            EXPECT_GT(std::sqrt(d2(p, corner)), 0.1) << c;  // only qem finds the corner
            EXPECT_EQ(octant(cv[3 * c], cv[3 * c + 1], cv[3 * c + 2]), c);
        }
    }
}

TEST(Placement, FlatClusterQemStaysAtCentroid) {
    // A flat grid in quadrants: the quadric is rank 1, so qem must equal the projected centroid.
    Mesh g = make_grid(8, 8, 2.0, 2.0);
    std::vector<uint32_t> cl;
    for (size_t t = 0; t < g.num_triangles(); ++t) {
        double x = 0, y = 0;
        for (int k = 0; k < 3; ++k) {
            x += g.positions[3 * g.triangles[3 * t + k]] / 3.0;
            y += g.positions[3 * g.triangles[3 * t + k] + 1] / 3.0;
        }
        cl.push_back((x > 1 ? 1 : 0) + (y > 1 ? 2 : 0));
    }
    std::vector<float> q = place_vertices(g, ItemKind::triangles, cl, 4, Placement::qem, nullptr, 2);
    std::vector<float> p = place_vertices(g, ItemKind::triangles, cl, 4, Placement::project, nullptr, 2);
    for (int c = 0; c < 4; ++c) {
        EXPECT_NEAR(q[3 * c], 0.5 + (c & 1), 1e-5);
        EXPECT_NEAR(q[3 * c + 1], 0.5 + (c >> 1), 1e-5);
        for (int k = 0; k < 3; ++k) EXPECT_NEAR(q[3 * c + k], p[3 * c + k], 1e-6);
    }
}

TEST(Placement, DeterministicAcrossThreadsAndEmptyCluster) {
    Mesh s = make_sphere(6000, 0.5, 4);
    // Clusters by a coarse 3D grid of cells, plus one cluster id that no item uses.
    std::vector<uint32_t> cl;
    for (size_t t = 0; t < s.num_triangles(); ++t) {
        double c[3] = {0, 0, 0};
        for (int k = 0; k < 3; ++k)
            for (int j = 0; j < 3; ++j) c[j] += s.positions[3 * s.triangles[3 * t + k] + j] / 3.0;
        int ix = int((c[0] + 1.01) * 2), iy = int((c[1] + 1.01) * 2), iz = int((c[2] + 1.01) * 2);
        cl.push_back(uint32_t((ix * 5 + iy) * 5 + iz));
    }
    const uint32_t n = 126;
    ClosestPointIndex index(s);
    for (Placement pl : {Placement::closest, Placement::project, Placement::qem}) {
        std::vector<float> a = place_vertices(s, ItemKind::triangles, cl, n, pl, &index, 1);
        std::vector<float> b = place_vertices(s, ItemKind::triangles, cl, n, pl, &index, 2);
        EXPECT_EQ(a, b);
        EXPECT_EQ(a[3 * 125], 0.f);  // the unused cluster
        // Used clusters sit on the unit sphere (within the mesh's chordal error).
        std::vector<bool> used(n, false);
        for (uint32_t c : cl) used[c] = true;
        for (uint32_t c = 0; c < n; ++c) {
            if (!used[c]) continue;
            double r =
                std::sqrt(a[3 * c] * a[3 * c] + a[3 * c + 1] * a[3 * c + 1] + a[3 * c + 2] * a[3 * c + 2]);
            EXPECT_NEAR(r, 1.0, 0.02) << c;
        }
    }
}

TEST(Placement, RejectsBadInput) {
    Mesh cube = make_cube(2);
    std::vector<uint32_t> cl(cube.num_triangles(), 0);
    cl[3] = 5;
    EXPECT_THROW(place_vertices(cube, ItemKind::triangles, cl, 2, Placement::closest, nullptr, 1), JobError);
    cl.pop_back();
    EXPECT_THROW(place_vertices(cube, ItemKind::triangles, cl, 8, Placement::closest, nullptr, 1), JobError);
}

TEST(Placement, FandiskCreasesSurviveQemAndImprove) {
    const std::string path = MESHCVD_SHARED_DIR "/meshes/fandisk_hoppe.ply";
    if (!std::ifstream(path).good()) GTEST_SKIP() << "shared meshes not found: " << path;
    Mesh in = read_mesh(path);
    ClusterOptions co;
    co.num_clusters = 1500;
    Clustering cl = cluster(in, co);
    DualResult dual = build_dual(in, cl, DualOptions{});
    ClosestPointIndex index(in);
    DistanceOptions dop;
    dop.samples = 50000;
    auto mean_distance = [&](Placement pl, bool improve) {
        Mesh m = dual.mesh;
        m.positions =
            place_vertices(in, ItemKind::triangles, dual.cluster_of_item, co.num_clusters, pl, &index, 2);
        if (improve) improve_mesh(m, index, ImproveOptions{}, 2);
        return measure_distance(in, m, dop).mean;
    };
    const double closest = mean_distance(Placement::closest, false);
    const double qem = mean_distance(Placement::qem, false);
    const double qem_improved = mean_distance(Placement::qem, true);
    // Vertices on the creases (qem) cut the corners far less than vertices at input vertices near the
    // centroid (measured: about half), and the clean-up must not undo that. The clean-up trades a little
    // mean distance for angles (flips, smoothing and the smallest-angle polish move vertices along the
    // surface): measured 1.15x qem's mean, still far under the closest placement.
    EXPECT_LT(qem, 0.75 * closest);
    EXPECT_LT(qem_improved, 0.75 * closest);
    EXPECT_LT(qem_improved, 1.25 * qem);
    std::printf("fandisk 1500 mean distance: closest %.6g, qem %.6g, qem + improve %.6g\n", closest, qem,
                qem_improved);
}

TEST(ClosestPointIndex, ClosestOnBoundary) {
    // Unit grid in z = 0: the boundary is the square's outline; a closed torus has none.
    Mesh grid = make_grid(8, 8);
    ClosestPointIndex index(grid);
    const double p[3] = {0.3, 0.1, 0.2};
    ClosestPointIndex::HitD h = index.closest_on_boundary(p, 1.0);
    ASSERT_NE(h.triangle, kInvalid);
    EXPECT_NEAR(h.point[0], 0.3, 1e-6);
    EXPECT_NEAR(h.point[1], 0.0, 1e-6);
    EXPECT_NEAR(h.point[2], 0.0, 1e-6);
    EXPECT_NEAR(h.distance2, 0.01 + 0.04, 1e-9);
    EXPECT_EQ(index.closest_on_boundary(p, 0.1).triangle, kInvalid);  // farther than the radius
    const double q[3] = {1.2, 0.5, 0.0};
    h = index.closest_on_boundary(q, 1.0);
    EXPECT_NEAR(h.point[0], 1.0, 1e-6);
    EXPECT_NEAR(h.point[1], 0.5, 1e-6);
    Mesh torus = make_torus(2000);
    ClosestPointIndex closed(torus);
    EXPECT_EQ(closed.closest_on_boundary(p, 10.0).triangle, kInvalid);
}

// Against a brute-force scan of every boundary edge, on a torus with many holes punched out (the BVH
// of the boundary edges must find the same point, distance and triangle, ties included: query points
// at the edges' vertices and midpoints, and random ones at several radii).
TEST(ClosestPointIndex, ClosestOnBoundaryMatchesBruteForce) {
    Mesh torus = make_torus(20000, 0.35, 0.5, 3);
    std::mt19937_64 rng(7);
    std::vector<std::array<double, 3>> holes;
    for (int h = 0; h < 40; ++h) {
        const uint32_t v = static_cast<uint32_t>(rng() % torus.num_vertices());
        holes.push_back({torus.positions[3 * v], torus.positions[3 * v + 1], torus.positions[3 * v + 2]});
    }
    Mesh m;
    m.positions = torus.positions;
    for (size_t t = 0; t < torus.num_triangles(); ++t) {
        double c[3] = {0, 0, 0};
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k)
                c[k] += torus.positions[3 * size_t(torus.triangles[3 * t + i]) + k] / 3;
        bool cut = false;
        for (const auto& h : holes)
            cut = cut || (c[0] - h[0]) * (c[0] - h[0]) + (c[1] - h[1]) * (c[1] - h[1]) +
                                 (c[2] - h[2]) * (c[2] - h[2]) <
                             0.06 * 0.06;
        if (!cut) m.triangles.insert(m.triangles.end(), &torus.triangles[3 * t], &torus.triangles[3 * t + 3]);
    }
    // The boundary edges, by brute force.
    std::vector<std::array<uint32_t, 3>> edges;  // a, b, triangle
    {
        std::vector<std::pair<uint64_t, uint32_t>> keys;
        for (uint32_t t = 0; t < m.num_triangles(); ++t)
            for (int i = 0; i < 3; ++i) {
                uint64_t a = m.triangles[3 * t + i], b = m.triangles[3 * t + (i + 1) % 3];
                keys.push_back({std::min(a, b) << 32 | std::max(a, b), t});
            }
        std::sort(keys.begin(), keys.end());
        for (size_t i = 0; i < keys.size();) {
            size_t j = i + 1;
            while (j < keys.size() && keys[j].first == keys[i].first) ++j;
            if (j == i + 1)
                edges.push_back({uint32_t(keys[i].first >> 32), uint32_t(keys[i].first), keys[i].second});
            i = j;
        }
    }
    ASSERT_GT(edges.size(), 500u);
    ClosestPointIndex index(m);
    auto brute = [&](const double p[3], double radius, double* d2_out, uint32_t* tri_out) {
        double best = radius * radius;
        uint32_t tri = kInvalid;
        for (const auto& e : edges) {
            double a[3], b[3], ab[3], ap[3];
            for (int k = 0; k < 3; ++k) {
                a[k] = m.positions[3 * size_t(e[0]) + k];
                b[k] = m.positions[3 * size_t(e[1]) + k];
                ab[k] = b[k] - a[k];
                ap[k] = p[k] - a[k];
            }
            const double l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
            const double t =
                l2 > 0 ? std::clamp((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2, 0.0, 1.0) : 0.0;
            double d2 = 0;
            for (int k = 0; k < 3; ++k) d2 += (p[k] - (a[k] + t * ab[k])) * (p[k] - (a[k] + t * ab[k]));
            if (d2 < best || (d2 == best && tri != kInvalid && e[2] < tri)) {
                best = d2;
                tri = e[2];
            }
        }
        *d2_out = best;
        *tri_out = tri;
    };
    std::uniform_real_distribution<double> u(-1.3, 1.3);
    int found = 0;
    for (int q = 0; q < 600; ++q) {
        double p[3];
        const auto& e = edges[rng() % edges.size()];
        if (q % 3 == 0) {  // a vertex of the boundary: ties between its two edges
            for (int k = 0; k < 3; ++k) p[k] = m.positions[3 * size_t(e[0]) + k];
        } else if (q % 3 == 1) {  // near an edge's midpoint
            for (int k = 0; k < 3; ++k)
                p[k] = 0.5 * (m.positions[3 * size_t(e[0]) + k] + m.positions[3 * size_t(e[1]) + k]) +
                       0.01 * u(rng);
        } else {
            p[0] = u(rng), p[1] = u(rng), p[2] = 0.3 * u(rng);
        }
        for (double radius : {0.005, 0.03, 0.2, 5.0}) {
            double d2;
            uint32_t tri;
            brute(p, radius, &d2, &tri);
            const ClosestPointIndex::HitD h = index.closest_on_boundary(p, radius);
            ASSERT_EQ(h.triangle, tri) << "query " << q << " radius " << radius;
            if (tri == kInvalid) continue;
            ++found;
            EXPECT_EQ(h.distance2, d2) << "query " << q << " radius " << radius;
        }
    }
    EXPECT_GT(found, 1000);
}

// The feet (improve's warm starts): for project and qem, the triangle each placed point lies on
// (placement walks from the cluster's triangles, then asks within the walk's distance); kInvalid for
// closest placement and for empty clusters. Both item kinds.
TEST(Placement, FeetAreTheProjectionTriangles) {
    Mesh s = make_torus(8000, 0.35, 0.5, 2);
    for (ItemKind kind : {ItemKind::triangles, ItemKind::vertices}) {
        const size_t items = kind == ItemKind::triangles ? s.num_triangles() : s.num_vertices();
        // Clusters by a 3D grid of cells of the items' first vertex, plus an unused id.
        std::vector<uint32_t> cl(items);
        for (size_t i = 0; i < items; ++i) {
            const float* p = &s.positions[3 * (kind == ItemKind::triangles ? s.triangles[3 * i] : uint32_t(i))];
            int ix = int((p[0] + 1.6) * 3), iy = int((p[1] + 1.6) * 3), iz = int((p[2] + 0.6) * 3);
            cl[i] = uint32_t((ix * 10 + iy) * 4 + iz);
        }
        const uint32_t n = 401;
        std::vector<bool> used(n, false);
        for (uint32_t c : cl) used[c] = true;
        ASSERT_FALSE(used[400]);
        ClosestPointIndex index(s);
        for (Placement pl : {Placement::closest, Placement::project, Placement::qem}) {
            std::vector<uint32_t> feet;
            std::vector<float> a = place_vertices(s, kind, cl, n, pl, &index, 2, &feet);
            ASSERT_EQ(feet.size(), size_t(n));
            EXPECT_EQ(a, place_vertices(s, kind, cl, n, pl, &index, 1));  // feet or not, the same
            for (uint32_t c = 0; c < n; ++c) {
                if (pl == Placement::closest || !used[c]) {
                    EXPECT_EQ(feet[c], kInvalid) << c;
                    continue;
                }
                // On it, up to the rounding of the point to floats (which can move a point on an edge
                // nearer to the neighbour across: the foot is not always a new query's answer).
                ASSERT_LT(feet[c], s.num_triangles()) << c;
                const double p[3] = {a[3 * c], a[3 * c + 1], a[3 * c + 2]};
                double ta[3], tb[3], tc[3], q[3];
                index.triangle(feet[c], ta, tb, tc);
                EXPECT_LT(closest_point_on_triangle(p, ta, tb, tc, q), 1e-12) << c;
            }
        }
    }
}
