// The quality report: topology checker, Table 1 quality figures, Metro-style distance, JSON / text.
// Expected values are computed by hand (comments show how) or come from MANIFEST.md (independent).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <numeric>
#include <set>
#include <string>

#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/quality.hpp"
#include "meshcvd/report.hpp"
#include "quality_test_ply.hpp"
#include "report_json.hpp"

using namespace meshcvd;

namespace {

Mesh make(std::vector<float> p, std::vector<uint32_t> t) {
    Mesh m;
    m.positions = std::move(p);
    m.triangles = std::move(t);
    return m;
}

// Unit cube [0,1]^3, outward counter-clockwise.
Mesh cube() {
    return make({0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1},
                {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7});
}

Mesh tetra(float dx) {
    return make({dx, 0, 0, dx + 1, 0, 0, dx, 1, 0, dx, 0, 1}, {0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3});
}

// 1:4 subdivision with new vertices on edge midpoints (one per undirected edge, found by a linear scan:
// fixtures are tiny). The surface is unchanged, so its distance to the original must be ~0.
Mesh subdivide(const Mesh& m) {
    Mesh r = m;
    std::vector<std::array<uint32_t, 3>> mids;  // (lo, hi, index)
    auto mid = [&](uint32_t a, uint32_t b) {
        uint32_t lo = std::min(a, b), hi = std::max(a, b);
        for (auto& x : mids)
            if (x[0] == lo && x[1] == hi) return x[2];
        uint32_t id = static_cast<uint32_t>(r.positions.size() / 3);
        for (int k = 0; k < 3; ++k)
            r.positions.push_back(0.5f * (m.positions[3 * a + k] + m.positions[3 * b + k]));
        mids.push_back({lo, hi, id});
        return id;
    };
    r.triangles.clear();
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        uint32_t a = m.triangles[3 * t], b = m.triangles[3 * t + 1], c = m.triangles[3 * t + 2];
        uint32_t ab = mid(a, b), bc = mid(b, c), ca = mid(c, a);
        r.triangles.insert(r.triangles.end(), {a, ab, ca, ab, b, bc, ca, bc, c, ab, bc, ca});
    }
    return r;
}

Mesh append(const Mesh& a, const Mesh& b) {
    Mesh r = a;
    uint32_t off = static_cast<uint32_t>(a.num_vertices());
    r.positions.insert(r.positions.end(), b.positions.begin(), b.positions.end());
    for (uint32_t v : b.triangles) r.triangles.push_back(v + off);
    return r;
}

Mesh square(float z, float x0 = 0, float y0 = 0, float s = 1) {
    return make({x0, y0, z, x0 + s, y0, z, x0 + s, y0 + s, z, x0, y0 + s, z}, {0, 1, 2, 0, 2, 3});
}

// n x n grid of the unit square (u, v) in [0,1]^2, placed in space by `at`, consistently oriented.
template <class F>
Mesh grid(int n, F at) {
    Mesh m;
    for (int j = 0; j <= n; ++j)
        for (int i = 0; i <= n; ++i) {
            const std::array<float, 3> p = at(float(i) / float(n), float(j) / float(n));
            m.positions.insert(m.positions.end(), p.begin(), p.end());
        }
    auto id = [n](int i, int j) { return uint32_t(j * (n + 1) + i); };
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i)
            m.triangles.insert(m.triangles.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j),
                                                   id(i + 1, j + 1), id(i, j + 1)});
    return m;
}

bool same_topology(const Topology& a, const Topology& b) {
    return a.vertices == b.vertices && a.triangles == b.triangles && a.edges == b.edges &&
           a.unreferenced_vertices == b.unreferenced_vertices && a.components == b.components &&
           a.boundary_edges == b.boundary_edges && a.boundary_loops == b.boundary_loops &&
           a.nonmanifold_edges == b.nonmanifold_edges && a.nonmanifold_vertices == b.nonmanifold_vertices &&
           a.degenerate_triangles == b.degenerate_triangles && a.duplicate_triangles == b.duplicate_triangles &&
           a.inconsistent_edges == b.inconsistent_edges && a.euler == b.euler && a.genus == b.genus &&
           a.closed == b.closed && a.manifold == b.manifold && a.oriented == b.oriented &&
           a.orientable == b.orientable;
}

void expect_all_finite(const Quality& q) {
    for (double x : {q.min_angle_deg, q.max_angle_deg, q.avg_min_angle_deg, q.pct_min_angle_below_30, q.q_min,
                     q.q_avg, q.area, q.bbox_diagonal, q.bbox_min[0], q.bbox_min[1], q.bbox_min[2],
                     q.bbox_max[0], q.bbox_max[1], q.bbox_max[2]})
        EXPECT_TRUE(std::isfinite(x));
}

const double kSqrt2 = std::sqrt(2.0), kSqrt3 = std::sqrt(3.0);

// Fewer samples than the default keep the suite fast under sanitizers; fixtures are tiny.
DistanceOptions few(uint64_t samples = 20000) {
    DistanceOptions o;
    o.samples = samples;
    return o;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Quality

TEST(Quality, EquilateralTriangle) {
    Mesh m = make({0, 0, 0, 1, 0, 0, 0.5f, float(kSqrt3 / 2), 0}, {0, 1, 2});
    Quality q = measure_quality(m);
    EXPECT_NEAR(q.min_angle_deg, 60, 1e-4);
    EXPECT_NEAR(q.max_angle_deg, 60, 1e-4);
    EXPECT_NEAR(q.avg_min_angle_deg, 60, 1e-4);
    EXPECT_EQ(q.pct_min_angle_below_30, 0);
    EXPECT_NEAR(q.q_min, 1, 1e-6);
    EXPECT_NEAR(q.q_avg, 1, 1e-6);
    EXPECT_NEAR(q.area, kSqrt3 / 4, 1e-6);
    EXPECT_NEAR(q.bbox_diagonal, std::sqrt(1 + 0.75), 1e-6);
    ASSERT_EQ(q.valence_histogram.size(), 21u);
    EXPECT_EQ(q.valence_histogram[2], 3u);
}

TEST(Quality, RightIsoscelesTriangle) {
    Mesh m = make({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2});
    Quality q = measure_quality(m);
    EXPECT_NEAR(q.min_angle_deg, 45, 1e-9);
    EXPECT_NEAR(q.max_angle_deg, 90, 1e-9);
    // Q = 6/sqrt3 * area / (half-perimeter * longest) = 6/sqrt3 * 0.5 / ((2 + sqrt2)/2 * sqrt2)
    //   = sqrt3 / (1 + sqrt2) = 0.71743...
    const double expected = 6 / kSqrt3 * 0.5 / ((2 + kSqrt2) / 2 * kSqrt2);
    EXPECT_NEAR(expected, 0.717439, 1e-6);
    EXPECT_NEAR(q.q_min, expected, 1e-12);
    EXPECT_NEAR(q.area, 0.5, 1e-12);
}

TEST(Quality, MixedTrianglesAverages) {
    // Equilateral (min 60, Q 1) + thin isosceles with apex 20 degrees (min 20 < 30).
    const double h = 0.5 / std::tan(10 * M_PI / 180);
    Mesh m = make({0, 0, 0, 1, 0, 0, 0.5f, float(kSqrt3 / 2), 0, 10, 0, 0, 11, 0, 0, 10.5f, float(h), 0},
                  {0, 1, 2, 3, 4, 5});
    Quality q = measure_quality(m);
    EXPECT_NEAR(q.min_angle_deg, 20, 1e-3);
    EXPECT_NEAR(q.max_angle_deg, 80, 1e-3);
    EXPECT_NEAR(q.avg_min_angle_deg, 40, 1e-3);
    EXPECT_NEAR(q.pct_min_angle_below_30, 50, 1e-12);
    // Q of the thin one: area = h/2, half-perimeter = (1 + 2L)/2 with L = 0.5/sin(10deg), longest = L.
    const double L = 0.5 / std::sin(10 * M_PI / 180);
    const double q_thin = 6 / kSqrt3 * (h / 2) / ((1 + 2 * L) / 2 * L);
    EXPECT_NEAR(q.q_min, q_thin, 1e-5);
    EXPECT_NEAR(q.q_avg, (1 + q_thin) / 2, 1e-5);
}

TEST(Quality, DegenerateTrianglesNeverNaN) {
    // Collinear corners, a repeated index and three equal points: all angle 0, Q 0.
    Mesh m =
        make({0, 0, 0, 1, 0, 0, 2, 0, 0, 3, 0, 0, 5, 5, 5, 5, 5, 5}, {0, 1, 2, 1, 2, 3, 0, 0, 1, 4, 5, 4});
    Quality q = measure_quality(m);
    expect_all_finite(q);
    EXPECT_EQ(q.min_angle_deg, 0);
    EXPECT_EQ(q.avg_min_angle_deg, 0);
    EXPECT_EQ(q.q_min, 0);
    EXPECT_EQ(q.q_avg, 0);
    EXPECT_EQ(q.area, 0);
    EXPECT_EQ(q.pct_min_angle_below_30, 100);
    Topology t = check_topology(m);
    EXPECT_EQ(t.degenerate_triangles, 4u);
}

TEST(Quality, EmptyMeshGivesZeros) {
    Quality q = measure_quality(Mesh{});
    expect_all_finite(q);
    EXPECT_EQ(q.min_angle_deg, 0);
    EXPECT_EQ(q.q_avg, 0);
    EXPECT_EQ(q.area, 0);
    EXPECT_EQ(q.bbox_diagonal, 0);
    // Points but no triangles: a box, nothing else.
    Quality p = measure_quality(make({0, 0, 0, 1, 1, 1}, {}));
    expect_all_finite(p);
    EXPECT_NEAR(p.bbox_diagonal, kSqrt3, 1e-12);
    EXPECT_EQ(p.valence_histogram[0], 2u);
}

TEST(Quality, HugeAndTinyCoordinates) {
    // An equilateral triangle and a right one sharing an edge, scaled: figures must not change.
    auto shape = [](float s) {
        return make({0, 0, 0, s, 0, 0, 0.5f * s, float(kSqrt3 / 2) * s, 0, s, s, s}, {0, 1, 2, 1, 3, 2});
    };
    const Quality ref = measure_quality(shape(1));
    for (float s : {1e30f, 1e-30f, 1e37f, 1e-37f}) {
        Quality q = measure_quality(shape(s));
        expect_all_finite(q);
        EXPECT_NEAR(q.min_angle_deg, ref.min_angle_deg, 1e-4) << s;
        EXPECT_NEAR(q.max_angle_deg, ref.max_angle_deg, 1e-4) << s;
        EXPECT_NEAR(q.q_min, ref.q_min, 1e-6) << s;
        EXPECT_NEAR(q.q_avg, ref.q_avg, 1e-6) << s;
        EXPECT_NEAR(q.area / (double(s) * s), ref.area, 1e-5 * ref.area) << s;
        EXPECT_NEAR(q.bbox_diagonal / s, ref.bbox_diagonal, 1e-5 * ref.bbox_diagonal) << s;
    }
}

TEST(Quality, ValenceHistogram) {
    Quality q = measure_quality(tetra(0));
    EXPECT_EQ(q.valence_histogram[3], 4u);
    // Cube: corners with 3 faces of 2 triangles; valences 3..6 sum to 2E = 36.
    Quality c = measure_quality(cube());
    uint64_t n = 0, sum = 0;
    for (std::size_t k = 0; k < c.valence_histogram.size(); ++k) {
        n += c.valence_histogram[k];
        sum += k * c.valence_histogram[k];
    }
    EXPECT_EQ(n, 8u);
    EXPECT_EQ(sum, 36u);
    // A fan of 30 triangles: centre valence 30 lands in the last bin (>= 20).
    Mesh fan;
    fan.positions = {0, 0, 0};
    for (int i = 0; i < 30; ++i) {
        fan.positions.insert(fan.positions.end(),
                             {float(std::cos(i * 2 * M_PI / 30)), float(std::sin(i * 2 * M_PI / 30)), 0});
        fan.triangles.insert(fan.triangles.end(), {0, uint32_t(1 + i), uint32_t(1 + (i + 1) % 30)});
    }
    Quality f = measure_quality(fan);
    EXPECT_EQ(f.valence_histogram.back(), 1u);
    EXPECT_EQ(f.valence_histogram[3], 30u);
}

TEST(Quality, DeterministicAndSensibleOnTorus) {
    Mesh m = make_torus(200000, 0.35, 0.5, 3);
    Quality a = measure_quality(m), b = measure_quality(m);
    EXPECT_EQ(a.avg_min_angle_deg, b.avg_min_angle_deg);
    EXPECT_EQ(a.q_avg, b.q_avg);
    EXPECT_EQ(a.area, b.area);
    // Torus area 4 pi^2 R r = 13.82 for R = 1, r = 0.35; the polygonized one is slightly smaller.
    EXPECT_NEAR(a.area, 4 * M_PI * M_PI * 0.35, 0.05 * 4 * M_PI * M_PI * 0.35);
    EXPECT_GT(a.min_angle_deg, 0);
    EXPECT_LE(a.min_angle_deg, a.avg_min_angle_deg);
    EXPECT_LE(a.avg_min_angle_deg, 60);
    EXPECT_LE(a.q_min, a.q_avg);
    EXPECT_LE(a.q_avg, 1);
}

TEST(Quality, MatchesIndependentFormulasOnSharedMeshes) {
    // Another way to the same figures: side lengths, law of cosines for the angles, Heron for the area.
    const std::string dir = MESHCVD_SHARED_DIR "/meshes/";
    if (!std::ifstream(dir + "MANIFEST.md")) GTEST_SKIP() << "no shared meshes at " << dir;
    for (const char* name : {"spot", "homer", "camelhead"}) {
        SCOPED_TRACE(name);
        Mesh m;
        ASSERT_TRUE(quality_test::read_simple_ply(dir + name + ".ply", m));
        double min_angle = 180, sum_min = 0, q_min = 1, q_sum = 0, area = 0;
        uint64_t below = 0;
        for (std::size_t t = 0; t < m.num_triangles(); ++t) {
            long double len[3];
            for (int i = 0; i < 3; ++i) {
                const float* p = &m.positions[3 * m.triangles[3 * t + (i + 1) % 3]];
                const float* r = &m.positions[3 * m.triangles[3 * t + (i + 2) % 3]];
                long double sq = 0;
                for (int k = 0; k < 3; ++k) sq += ((long double)p[k] - r[k]) * ((long double)p[k] - r[k]);
                len[i] = std::sqrt(sq);
            }
            double amin = 180;
            for (int i = 0; i < 3; ++i) {  // angle opposite side i
                long double b = len[(i + 1) % 3], c = len[(i + 2) % 3];
                long double cosv = (b * b + c * c - len[i] * len[i]) / (2 * b * c);
                amin = std::min(amin, double(std::acos(std::clamp(cosv, -1.0L, 1.0L)) * 180 / M_PI));
            }
            long double s = (len[0] + len[1] + len[2]) / 2;
            long double a = std::sqrt(std::max(0.0L, s * (s - len[0]) * (s - len[1]) * (s - len[2])));
            double qt = double(6 / std::sqrt(3.0L) * a / (s * std::max({len[0], len[1], len[2]})));
            min_angle = std::min(min_angle, amin);
            sum_min += amin;
            below += amin < 30;
            q_min = std::min(q_min, qt);
            q_sum += qt;
            area += double(a);
        }
        const double nf = double(m.num_triangles());
        Quality q = measure_quality(m);
        EXPECT_NEAR(q.min_angle_deg, min_angle, 0.01);
        EXPECT_NEAR(q.avg_min_angle_deg, sum_min / nf, 0.01);
        EXPECT_NEAR(q.pct_min_angle_below_30, 100.0 * double(below) / nf, 1e-9);
        EXPECT_NEAR(q.q_min, q_min, 0.001);
        EXPECT_NEAR(q.q_avg, q_sum / nf, 0.001);
        EXPECT_NEAR(q.area, area, 1e-6 * area);
    }
}

// ---------------------------------------------------------------------------------------------------
// Topology

TEST(Topology, SingleTriangle) {
    Topology t = check_topology(make({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2}));
    EXPECT_EQ(t.vertices, 3u);
    EXPECT_EQ(t.triangles, 1u);
    EXPECT_EQ(t.edges, 3u);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.boundary_edges, 3u);
    EXPECT_EQ(t.boundary_loops, 1u);
    EXPECT_EQ(t.euler, 1);
    EXPECT_FALSE(t.closed);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_EQ(t.genus, -1);
}

TEST(Topology, EmptyMesh) {
    Topology t = check_topology(Mesh{});
    EXPECT_EQ(t.vertices, 0u);
    EXPECT_FALSE(t.closed);
    EXPECT_FALSE(t.manifold);
    EXPECT_EQ(t.genus, -1);
    Topology p = check_topology(make({0, 0, 0, 1, 1, 1}, {}));
    EXPECT_EQ(p.unreferenced_vertices, 2u);
    EXPECT_EQ(p.components, 0u);
    EXPECT_EQ(p.euler, 0);
}

TEST(Topology, CubeAndTetrahedra) {
    Topology c = check_topology(cube());
    EXPECT_EQ(c.edges, 18u);
    EXPECT_EQ(c.euler, 2);
    EXPECT_EQ(c.genus, 0);
    EXPECT_TRUE(c.closed && c.manifold && c.oriented);
    // Two disjoint tetrahedra: two components, chi 4, genus 0 + 0.
    Topology two = check_topology(append(tetra(0), tetra(5)));
    EXPECT_EQ(two.components, 2u);
    EXPECT_EQ(two.euler, 4);
    EXPECT_EQ(two.genus, 0);
    EXPECT_TRUE(two.closed && two.manifold && two.oriented);
}

TEST(Topology, Torus) {
    Topology t = check_topology(make_torus(5000, 0.35, 0.5, 1));
    EXPECT_TRUE(t.closed);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.euler, 0);
    EXPECT_EQ(t.genus, 1);
    EXPECT_EQ(t.boundary_edges, 0u);
    EXPECT_EQ(t.inconsistent_edges, 0u);
    EXPECT_EQ(t.degenerate_triangles, 0u);
    EXPECT_EQ(t.duplicate_triangles, 0u);
    EXPECT_EQ(3 * t.triangles, 2 * t.edges);
}

TEST(Topology, DoubleTorusAndSphere) {
    Topology d = check_topology(make_double_torus(20000));
    EXPECT_TRUE(d.closed && d.manifold && d.oriented);
    EXPECT_EQ(d.components, 1u);
    EXPECT_EQ(d.euler, -2);
    EXPECT_EQ(d.genus, 2);
    Topology s = check_topology(make_sphere(4000, 0.5, 1));
    EXPECT_TRUE(s.closed && s.manifold && s.oriented);
    EXPECT_EQ(s.genus, 0);
    // Torus + sphere: genus sums over components.
    Topology ts = check_topology(append(make_torus(3000), make_sphere(2000)));
    EXPECT_EQ(ts.components, 2u);
    EXPECT_EQ(ts.euler, 2);
    EXPECT_EQ(ts.genus, 1);
}

TEST(Topology, NonManifoldEdge) {
    // Three triangles on edge 0-1.
    Mesh m = make({0, 0, 0, 1, 0, 0, 0.5f, 1, 0, 0.5f, -1, 0, 0.5f, 0, 1}, {0, 1, 2, 1, 0, 3, 0, 1, 4});
    Topology t = check_topology(m);
    EXPECT_EQ(t.edges, 7u);
    EXPECT_EQ(t.nonmanifold_edges, 1u);
    // Its end vertices have one fan each (linked through the non-manifold edge itself).
    EXPECT_EQ(t.nonmanifold_vertices, 0u);
    EXPECT_EQ(t.boundary_edges, 6u);
    EXPECT_EQ(t.boundary_loops, 1u);
    EXPECT_EQ(t.inconsistent_edges, 0u);  // not a manifold edge, so not judged
    EXPECT_FALSE(t.manifold);
    EXPECT_FALSE(t.oriented);
    EXPECT_EQ(t.genus, -1);
    EXPECT_EQ(t.euler, 5 - 7 + 3);
}

TEST(Topology, NonManifoldVertex) {
    // Two triangles sharing only vertex 0 (a bow tie).
    Mesh bow = make({0, 0, 0, 1, 0, 0, 1, 1, 0, -1, 0, 0, -1, -1, 0}, {0, 1, 2, 0, 3, 4});
    Topology t = check_topology(bow);
    EXPECT_EQ(t.nonmanifold_vertices, 1u);
    EXPECT_EQ(t.nonmanifold_edges, 0u);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.boundary_edges, 6u);
    EXPECT_EQ(t.boundary_loops, 1u);  // the two holes touch at the pinch: one figure-eight
    EXPECT_FALSE(t.manifold);
    // Two tetrahedra sharing one vertex: closed but pinched.
    Mesh a = tetra(0), b = tetra(-1);  // b's corner 1 is at (0,0,0), a's corner 0 too
    Mesh ab = append(a, b);
    for (uint32_t& v : ab.triangles)
        if (v == 5) v = 0;  // weld b's corner 1 onto a's corner 0 (leaves vertex 5 unreferenced)
    Topology p = check_topology(ab);
    EXPECT_EQ(p.nonmanifold_vertices, 1u);
    EXPECT_EQ(p.unreferenced_vertices, 1u);
    EXPECT_EQ(p.components, 1u);
    EXPECT_TRUE(p.closed);
    EXPECT_FALSE(p.manifold);
    EXPECT_EQ(p.genus, -1);
    EXPECT_EQ(p.euler, 7 - 12 + 8);
}

TEST(Topology, ThreeFansAndFourTrianglesOnAnEdge) {
    // Three triangles meeting only at vertex 0: one non-manifold vertex (counted once), one loop.
    Mesh m = make({0, 0, 0, 1, 0, 0, 1, 1, 0, -1, 0, 0, -1, 1, 0, 0, -1, 0, 1, -1, 0},
                  {0, 1, 2, 0, 3, 4, 0, 5, 6});
    Topology t = check_topology(m);
    EXPECT_EQ(t.nonmanifold_vertices, 1u);
    EXPECT_EQ(t.boundary_loops, 1u);
    EXPECT_EQ(t.boundary_edges, 9u);
    // Four triangles on edge 0-1, alternating orientation: one non-manifold edge, no boundary pair
    // judged for consistency.
    Mesh f = make({0, 0, 0, 1, 0, 0, 0.5f, 1, 0, 0.5f, -1, 0, 0.5f, 0, 1, 0.5f, 0, -1},
                  {0, 1, 2, 1, 0, 3, 0, 1, 4, 1, 0, 5});
    Topology tf = check_topology(f);
    EXPECT_EQ(tf.nonmanifold_edges, 1u);
    EXPECT_EQ(tf.nonmanifold_vertices, 0u);
    EXPECT_EQ(tf.inconsistent_edges, 0u);
    EXPECT_EQ(tf.edges, 9u);
    EXPECT_FALSE(tf.manifold);
}

TEST(Topology, TorusWithAHole) {
    Mesh m = make_torus(4000, 0.35, 0.5, 4);
    m.triangles.resize(m.triangles.size() - 3);  // drop the last triangle
    Topology t = check_topology(m);
    EXPECT_FALSE(t.closed);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_EQ(t.boundary_edges, 3u);
    EXPECT_EQ(t.boundary_loops, 1u);
    EXPECT_EQ(t.euler, -1);
    EXPECT_EQ(t.genus, -1);
}

TEST(Topology, FlippedTriangleIsInconsistent) {
    Mesh m = make_torus(4000, 0.35, 0.5, 2);
    std::swap(m.triangles[3 * 17 + 1], m.triangles[3 * 17 + 2]);
    Topology t = check_topology(m);
    EXPECT_EQ(t.inconsistent_edges, 3u);
    EXPECT_TRUE(t.manifold);
    EXPECT_FALSE(t.oriented);
    EXPECT_TRUE(t.orientable);
    EXPECT_EQ(t.genus, 1);  // still an orientable closed surface
    // Flipping a whole connected patch leaves only the patch's rim inconsistent.
    Mesh c = cube();
    std::swap(c.triangles[1], c.triangles[2]);
    std::swap(c.triangles[4], c.triangles[5]);  // the bottom face (2 triangles) flipped
    Topology tc = check_topology(c);
    EXPECT_EQ(tc.inconsistent_edges, 4u);
    EXPECT_FALSE(tc.oriented);
    EXPECT_TRUE(tc.orientable);
}

TEST(Topology, MobiusStripIsNotOrientable) {
    // Strip of 6 quads around a loop, glued with a half twist: 12 vertices, the last column welded
    // onto the first one swapped.
    const int n = 6;
    Mesh m;
    for (int i = 0; i < n; ++i) {
        double a = 2 * M_PI * i / n;
        for (int s : {-1, 1}) {
            double w = 0.3 * s * std::cos(a / 2), z = 0.3 * s * std::sin(a / 2);
            m.positions.insert(m.positions.end(),
                               {float((1 + w) * std::cos(a)), float((1 + w) * std::sin(a)), float(z)});
        }
    }
    for (int i = 0; i < n; ++i) {
        uint32_t a0 = 2 * i, a1 = 2 * i + 1, b0 = 2 * ((i + 1) % n), b1 = 2 * ((i + 1) % n) + 1;
        if (i == n - 1) std::swap(b0, b1);  // the half twist
        m.triangles.insert(m.triangles.end(), {a0, b0, b1, a0, b1, a1});
    }
    Topology t = check_topology(m);
    EXPECT_TRUE(t.manifold);
    EXPECT_FALSE(t.orientable);
    EXPECT_FALSE(t.oriented);
    EXPECT_EQ(t.boundary_loops, 1u);  // a Moebius strip has a single boundary curve
    EXPECT_EQ(t.boundary_edges, 12u);
    EXPECT_EQ(t.euler, 0);
}

TEST(Topology, DuplicateAndDegenerateTriangles) {
    Mesh m = make_grid(4, 4);
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    // A copy of triangle 5 with its corners rotated, one reversed copy of triangle 7.
    m.triangles.insert(m.triangles.end(), {m.triangles[16], m.triangles[17], m.triangles[15]});
    m.triangles.insert(m.triangles.end(), {m.triangles[21], m.triangles[23], m.triangles[22]});
    m.triangles.insert(m.triangles.end(), {m.triangles[21], m.triangles[22], m.triangles[23]});  // third copy
    m.triangles.insert(m.triangles.end(), {0, 0, 6});  // repeated index
    m.triangles.insert(m.triangles.end(), {0, 1, 2});  // collinear (grid row y = 0)
    Topology t = check_topology(m);
    EXPECT_EQ(t.triangles, nt + 5u);
    EXPECT_EQ(t.duplicate_triangles, 3u);
    EXPECT_EQ(t.degenerate_triangles, 2u);
    EXPECT_FALSE(t.manifold);  // repeated index; the third copy also makes a non-manifold edge
    Topology clean = check_topology(make_grid(4, 4));
    EXPECT_EQ(clean.duplicate_triangles, 0u);
    EXPECT_EQ(clean.degenerate_triangles, 0u);
}

TEST(Topology, GridWithHoles) {
    const uint32_t n = 10;
    Mesh g = make_grid(n, n);
    // Remove the two triangles of quads (2,2) and (7,7): two square holes; quads (4,4)+(5,4): one
    // rectangular hole. Quad (i, j) holds triangles 2 (j n + i) and 2 (j n + i) + 1.
    std::vector<uint32_t> drop = {2 * (2 * n + 2), 2 * (7 * n + 7), 2 * (4 * n + 4), 2 * (4 * n + 5)};
    Mesh m;
    m.positions = g.positions;
    for (uint32_t t = 0; t < g.num_triangles(); ++t) {
        uint32_t q = t & ~1u;
        if (std::find(drop.begin(), drop.end(), q) != drop.end()) continue;
        m.triangles.insert(m.triangles.end(),
                           {g.triangles[3 * t], g.triangles[3 * t + 1], g.triangles[3 * t + 2]});
    }
    Topology t = check_topology(m);
    EXPECT_EQ(t.boundary_loops, 4u);                 // outer rim + 3 holes
    EXPECT_EQ(t.boundary_edges, 4 * n + 4 + 4 + 6);  // rim, two unit squares, one 2x1 rectangle
    EXPECT_EQ(t.euler, 2 - 4);                       // sphere minus 4 discs
    EXPECT_EQ(t.components, 1u);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_FALSE(t.closed);
    // Two holes sharing a corner vertex make a pinch: one loop there (figure-eight convention).
    Mesh p;
    p.positions = g.positions;
    std::vector<uint32_t> drop2 = {2 * (2 * n + 2), 2 * (3 * n + 3)};
    for (uint32_t tt = 0; tt < g.num_triangles(); ++tt) {
        if (std::find(drop2.begin(), drop2.end(), tt & ~1u) != drop2.end()) continue;
        p.triangles.insert(p.triangles.end(),
                           {g.triangles[3 * tt], g.triangles[3 * tt + 1], g.triangles[3 * tt + 2]});
    }
    Topology tp = check_topology(p);
    EXPECT_EQ(tp.nonmanifold_vertices, 1u);
    EXPECT_EQ(tp.boundary_loops, 2u);
    EXPECT_EQ(tp.boundary_edges, 4 * n + 8);
}

TEST(Topology, IndexOutOfRangeThrows) {
    EXPECT_THROW(check_topology(make({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 3})), InputError);
    EXPECT_THROW(measure_quality(make({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 3})), InputError);
}

// Brute-force reference for the counts, straight from the definitions (sets and quadratic loops), on
// many small random triangle soups over few vertices: repeated indices, duplicates, non-manifold edges
// and pinched vertices all occur often.
TEST(Topology, ValenceFromTheStarsMatchesMeasureQuality) {
    // check_topology(mesh, &histogram) fills the valence histogram from its own pass (measure_mesh
    // relies on it): the same as measure_quality's on clean, dirty (repeated indices, duplicates,
    // non-manifold) and non-orientable meshes, with the same topology as the plain call.
    uint64_t state = 777;
    auto next = [&state](uint32_t n) {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        return static_cast<uint32_t>((state >> 33) % n);
    };
    std::vector<Mesh> meshes = {make_torus(5000), cube(), tetra(0), append(cube(), cube()), Mesh{}};
    for (int iter = 0; iter < 300; ++iter) {
        Mesh m;
        const uint32_t nv = 3 + next(25), nf = 1 + next(40);
        for (uint32_t v = 0; v < nv; ++v)
            for (int k = 0; k < 3; ++k) m.positions.push_back(float(next(100)) + float(k * v));
        for (uint32_t t = 0; t < nf; ++t) m.triangles.insert(m.triangles.end(), {next(nv), next(nv), next(nv)});
        meshes.push_back(m);
    }
    for (const Mesh& m : meshes) {
        std::vector<uint64_t> h;
        const Topology t = check_topology(m, &h);
        EXPECT_TRUE(same_topology(t, check_topology(m)));
        const Quality q = measure_quality(m);
        EXPECT_EQ(h, q.valence_histogram);
        const MeshReport r = measure_mesh(m);
        EXPECT_TRUE(same_topology(r.topology, t));
        EXPECT_EQ(r.quality.valence_histogram, q.valence_histogram);
        EXPECT_EQ(r.quality.avg_min_angle_deg, q.avg_min_angle_deg);
        EXPECT_EQ(r.quality.q_avg, q.q_avg);
        QualityOptions no_valence;
        no_valence.valence = false;
        EXPECT_TRUE(measure_quality(m, no_valence).valence_histogram.empty());
    }
}

TEST(Topology, MatchesBruteForceOnRandomSoups) {
    uint64_t state = 12345;
    auto next = [&state](uint32_t n) {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        return static_cast<uint32_t>((state >> 33) % n);
    };
    for (int iter = 0; iter < 3000; ++iter) {
        const uint32_t nv = 3 + next(9), nf = 1 + next(14);
        Mesh m;
        for (uint32_t v = 0; v < nv; ++v)
            for (int k = 0; k < 3; ++k) m.positions.push_back(float(next(1000)) / 7.0f + float(k * v));
        for (uint32_t t = 0; t < nf; ++t) {
            uint32_t a = next(nv), b = next(nv), c = next(nv);
            if (next(4) != 0)  // mostly proper triangles
                while (b == a || c == a || c == b) {
                    b = next(nv);
                    c = next(nv);
                }
            m.triangles.insert(m.triangles.end(), {a, b, c});
        }
        const uint32_t* T = m.triangles.data();
        auto repeated = [&](uint32_t t) {
            return T[3 * t] == T[3 * t + 1] || T[3 * t + 1] == T[3 * t + 2] || T[3 * t] == T[3 * t + 2];
        };
        auto has = [&](uint32_t t, uint32_t v) {
            return T[3 * t] == v || T[3 * t + 1] == v || T[3 * t + 2] == v;
        };
        // t runs u -> w (as consecutive corners)?
        auto runs = [&](uint32_t t, uint32_t u, uint32_t w) {
            for (int i = 0; i < 3; ++i)
                if (T[3 * t + i] == u && T[3 * t + (i + 1) % 3] == w) return true;
            return false;
        };
        std::set<std::pair<uint32_t, uint32_t>> edges;
        std::set<uint32_t> refs;
        for (uint32_t t = 0; t < nf; ++t)
            for (int i = 0; i < 3; ++i) {
                uint32_t u = T[3 * t + i], w = T[3 * t + (i + 1) % 3];
                refs.insert(u);
                if (u != w) edges.insert({std::min(u, w), std::max(u, w)});
            }
        uint64_t boundary = 0, nm_edges = 0, inconsistent = 0, rep = 0, dup = 0;
        std::vector<uint32_t> comp(nv), bcomp(nv);
        std::iota(comp.begin(), comp.end(), 0u);
        std::iota(bcomp.begin(), bcomp.end(), 0u);
        auto relabel = [](std::vector<uint32_t>& c, uint32_t a, uint32_t b) {
            const uint32_t from = std::max(c[a], c[b]), to = std::min(c[a], c[b]);
            for (uint32_t& x : c)
                if (x == from) x = to;
        };
        std::set<uint32_t> on_boundary;
        for (auto [u, w] : edges) {
            std::vector<uint32_t> ts;
            for (uint32_t t = 0; t < nf; ++t)
                if (has(t, u) && has(t, w)) ts.push_back(t);
            if (ts.size() == 1) {
                ++boundary;
                on_boundary.insert(u);
                on_boundary.insert(w);
                relabel(bcomp, u, w);
            }
            if (ts.size() > 2) ++nm_edges;
            if (ts.size() == 2 && !repeated(ts[0]) && !repeated(ts[1]))
                inconsistent += runs(ts[0], u, w) == runs(ts[1], u, w);
        }
        for (uint32_t t = 0; t < nf; ++t) {
            rep += repeated(t);
            relabel(comp, T[3 * t], T[3 * t + 1]);
            relabel(comp, T[3 * t], T[3 * t + 2]);
            std::array<uint32_t, 3> k{T[3 * t], T[3 * t + 1], T[3 * t + 2]};
            std::sort(k.begin(), k.end());
            for (uint32_t u = 0; u < t; ++u) {
                std::array<uint32_t, 3> l{T[3 * u], T[3 * u + 1], T[3 * u + 2]};
                std::sort(l.begin(), l.end());
                if (k == l) {
                    ++dup;
                    break;
                }
            }
        }
        uint64_t components = 0, loops = 0, nm_vertices = 0;
        for (uint32_t v : refs) components += comp[v] == v;
        for (uint32_t v : on_boundary) loops += bcomp[v] == v;
        for (uint32_t v = 0; v < nv; ++v) {
            std::vector<uint32_t> around;
            for (uint32_t t = 0; t < nf; ++t)
                if (has(t, v) && !repeated(t)) around.push_back(t);
            std::vector<uint32_t> fan(around.size());
            std::iota(fan.begin(), fan.end(), 0u);
            for (std::size_t i = 0; i < around.size(); ++i)
                for (std::size_t j = 0; j < i; ++j)
                    for (int c = 0; c < 3; ++c) {
                        const uint32_t w = T[3 * around[i] + c];
                        if (w != v && has(around[j], w)) relabel(fan, uint32_t(i), uint32_t(j));
                    }
            std::set<uint32_t> fans(fan.begin(), fan.end());
            nm_vertices += fans.size() > 1;
        }
        SCOPED_TRACE(iter);
        Topology t = check_topology(m);
        ASSERT_EQ(t.edges, edges.size());
        ASSERT_EQ(t.unreferenced_vertices, nv - refs.size());
        ASSERT_EQ(t.boundary_edges, boundary);
        ASSERT_EQ(t.nonmanifold_edges, nm_edges);
        ASSERT_EQ(t.inconsistent_edges, inconsistent);
        ASSERT_EQ(t.duplicate_triangles, dup);
        ASSERT_EQ(t.degenerate_triangles, rep);  // random corners are never collinear
        ASSERT_EQ(t.components, components);
        ASSERT_EQ(t.boundary_loops, loops);
        ASSERT_EQ(t.nonmanifold_vertices, nm_vertices);
        ASSERT_EQ(t.euler, int64_t(refs.size()) - int64_t(edges.size()) + int64_t(nf));
        ASSERT_EQ(t.manifold, nm_edges == 0 && nm_vertices == 0 && rep == 0);
        ASSERT_EQ(t.closed, boundary == 0);
        ASSERT_EQ(t.oriented, t.manifold && inconsistent == 0);
    }
}

// Expected figures from MANIFEST.md (computed there by an independent checker).
struct ManifestRow {
    const char* name;
    uint64_t v, f, bd_edges, bd_loops, nm_edges, nm_verts, comps;
    bool closed_manifold;
    int64_t chi, genus;
    uint64_t zero_area, repeated, dup;
};

TEST(Topology, SharedMeshesMatchManifest) {
    const ManifestRow rows[] = {
        {"dragon_vrip", 437645, 871414, 4270, 407, 0, 0, 151, false, -197, -1, 108, 0, 0},
        {"igea", 134345, 268686, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"amo", 90112, 180220, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"nefertiti", 49971, 99938, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"horse", 48485, 96966, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"armadillo_43k", 43243, 86482, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"bunny_pmp_closed", 34835, 69666, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"bunny_zipper", 35947, 69451, 223, 5, 0, 0, 1, false, -3, -1, 0, 0, 0},
        {"beast", 32311, 64618, 0, 0, 2, 0, 1, false, 4, -1, 0, 0, 2},
        {"face_scan", 25905, 51712, 96, 1, 0, 0, 1, false, 1, -1, 0, 0, 0},
        {"elephant_pmp", 20007, 40022, 0, 0, 0, 0, 1, true, -4, 3, 0, 0, 0},
        {"bumpy_cube", 19970, 39936, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"camelhead", 11381, 22704, 56, 1, 0, 0, 1, false, 1, -1, 0, 0, 0},
        {"rocker_arm", 10044, 20088, 0, 0, 0, 0, 1, true, 0, 1, 0, 0, 0},
        {"lion", 8356, 16674, 36, 1, 0, 0, 1, false, 1, -1, 0, 0, 0},
        {"cheburashka", 6669, 13334, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"fandisk_hoppe", 6475, 12946, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"homer", 6002, 12000, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"max_planck_dec", 5272, 10540, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"fertility", 4494, 9000, 0, 0, 0, 0, 1, true, -6, 4, 0, 0, 0},
        {"spot", 2930, 5856, 0, 0, 0, 0, 1, true, 2, 0, 0, 0, 0},
        {"dragon_vrip_res2", 100250, 202520, 0, 0, 2534, 16, 7, false, 1520, -1, 0, 0, 1489},
        {"ogre", 62194, 124008, 236, 12, 0, 3, 44, false, 72, -1, 4, 0, 0},
        {"dragon_vrip_res4", 5205, 11102, 0, 0, 803, 7, 1, false, 509, -1, 0, 0, 502},
        {"truck", 2956, 4770, 1388, 144, 54, 55, 50, false, -96, -1, 0, 0, 0},
    };
    const std::string dir = MESHCVD_SHARED_DIR "/meshes/";
    if (!std::ifstream(dir + "MANIFEST.md")) GTEST_SKIP() << "no shared meshes at " << dir;
    int checked = 0;
    for (const ManifestRow& r : rows) {
        Mesh m;
        if (!quality_test::read_simple_ply(dir + r.name + ".ply", m)) {
            ADD_FAILURE() << "cannot read " << r.name;
            continue;
        }
        SCOPED_TRACE(r.name);
        Topology t = check_topology(m);
        EXPECT_EQ(t.vertices, r.v);
        EXPECT_EQ(t.triangles, r.f);
        EXPECT_EQ(t.boundary_edges, r.bd_edges);
        EXPECT_EQ(t.boundary_loops, r.bd_loops);
        EXPECT_EQ(t.nonmanifold_edges, r.nm_edges);
        EXPECT_EQ(t.nonmanifold_vertices, r.nm_verts);
        EXPECT_EQ(t.components, r.comps);
        EXPECT_EQ(t.closed && t.manifold, r.closed_manifold);
        EXPECT_EQ(t.euler, r.chi);
        EXPECT_EQ(t.genus, r.genus);
        EXPECT_EQ(t.degenerate_triangles, r.zero_area + r.repeated);
        EXPECT_EQ(t.duplicate_triangles, r.dup);
        if (r.closed_manifold) {
            EXPECT_TRUE(t.oriented);
        }
        // MANIFEST's notes: "truck ... 64 orientation-flip edges".
        if (std::string(r.name) == "truck") {
            EXPECT_EQ(t.inconsistent_edges, 64u);
        }
        ++checked;
    }
    EXPECT_EQ(checked, 25);
}

// ---------------------------------------------------------------------------------------------------
// Distance

TEST(Distance, ParallelSquares) {
    for (double d : {0.25, 1.0, 3.5}) {
        Distance r = measure_distance(square(0), square(float(d)), few());
        EXPECT_NEAR(r.hausdorff, d, 1e-12 * d);
        EXPECT_NEAR(r.a_to_b_max, d, 1e-12 * d);
        EXPECT_NEAR(r.b_to_a_max, d, 1e-12 * d);
        EXPECT_NEAR(r.mean, d, 1e-12 * d);
        EXPECT_NEAR(r.rms, d, 1e-12 * d);
        EXPECT_NEAR(r.diagonal, kSqrt2, 1e-12);
        EXPECT_NEAR(r.hausdorff_pct_diag, 100 * d / kSqrt2, 1e-9);
    }
}

TEST(Distance, OneSidedMaxima) {
    // a: unit square; b: the square [0.4, 0.6]^2 in the same plane. b lies on a: b->a = 0; the farthest
    // point of a from b is a corner, at distance 0.4 sqrt2 from b's nearest corner.
    Distance r = measure_distance(square(0), square(0, 0.4f, 0.4f, 0.2f), few());
    EXPECT_NEAR(r.a_to_b_max, 0.4 * kSqrt2, 1e-6);
    EXPECT_NEAR(r.b_to_a_max, 0, 1e-7);
    EXPECT_NEAR(r.hausdorff, 0.4 * kSqrt2, 1e-6);
    EXPECT_GT(r.mean, 0);
    EXPECT_LT(r.mean, 0.4 * kSqrt2);
    // Shifted in plane by 0.5: both one-sided maxima are 0.5, reached at vertices.
    Distance s = measure_distance(square(0), square(0, 0.5f, 0, 1), few());
    EXPECT_NEAR(s.a_to_b_max, 0.5, 1e-6);
    EXPECT_NEAR(s.b_to_a_max, 0.5, 1e-6);
}

TEST(Distance, CubeAgainstSubdividedCube) {
    Mesh c = cube(), s = subdivide(subdivide(cube()));
    Distance r = measure_distance(c, s, few());
    EXPECT_LT(r.hausdorff, 1e-6 * r.diagonal);
    EXPECT_LT(r.mean, 1e-6 * r.diagonal);
    Distance back = measure_distance(s, c, few());
    EXPECT_LT(back.hausdorff, 1e-6 * back.diagonal);
    // Moving one corner of the fine copy by 0.1 along the outward diagonal shows up as the maximum.
    Mesh moved = s;
    for (int k = 0; k < 3; ++k) moved.positions[3 * 6 + k] += float(0.1 / kSqrt3);
    Distance m = measure_distance(c, moved, few());
    EXPECT_NEAR(m.b_to_a_max, 0.1, 1e-6);
}

TEST(Distance, AreaUniformSamplesOnATiltedSquare) {
    // a: the unit square z = 0; b: the square tilted to z = x over it. From a point (x, y, 0) of a the
    // closest point of b is the foot (x/2, y, x/2), at distance x / sqrt2; from (u, v, u) on b the closest
    // point of a is (u, v, 0), at distance u. Both sides get the same sample plan (same grid), and x, u
    // are spread evenly over [0, 1] by vertices, edges and area-uniform face points alike, so the mean
    // is (0.5 / sqrt2 + 0.5) / 2; E[x^2] is 1/3 (a little more on the grid lines: (2n+1)/(6n) at n = 40),
    // so the RMS is sqrt((1/6 + 1/3) / 2) = 0.5, slightly above. The maxima are at x = 1 and u = 1.
    // The boundary edges that only run high -> low index (here the column x = 0 and the row v = 1) get
    // edge points too: without them E[x] over the edge points rose by 0.5 / (n + 1) * 0.29 and the mean
    // by ~7e-4, outside the tolerance below.
    const double expected_mean = (0.5 / kSqrt2 + 0.5) / 2;
    const Mesh a = grid(40, [](float u, float v) { return std::array<float, 3>{u, v, 0}; });
    const Mesh b = grid(40, [](float u, float v) { return std::array<float, 3>{u, v, u}; });
    for (uint64_t samples : {20000ull, 60000ull}) {
        Distance r = measure_distance(a, b, few(samples));
        EXPECT_NEAR(r.a_to_b_max, 1 / kSqrt2, 1e-6);
        EXPECT_NEAR(r.b_to_a_max, 1, 1e-6);
        EXPECT_NEAR(r.hausdorff_pct_diag, 100 / kSqrt2, 1e-4);
        EXPECT_NEAR(r.mean, expected_mean, 3e-4) << samples;
        EXPECT_GT(r.rms, 0.5 - 1e-3);
        EXPECT_LT(r.rms, 0.5 * std::sqrt(81.0 / 80.0) + 1e-3);
    }
}

TEST(Distance, IdenticalAtAnyThreadCount) {
    Mesh a = make_torus(20000, 0.35, 0.5, 1), b = make_torus(3000, 0.3, 0.2, 2);
    DistanceOptions o;
    o.samples = 30000;
    o.threads = 1;
    Distance r1 = measure_distance(a, b, o);
    o.threads = 2;
    Distance r2 = measure_distance(a, b, o);
    o.threads = 0;
    Distance r0 = measure_distance(a, b, o);
    for (const Distance* r : {&r2, &r0}) {
        EXPECT_EQ(r1.a_to_b_max, r->a_to_b_max);
        EXPECT_EQ(r1.b_to_a_max, r->b_to_a_max);
        EXPECT_EQ(r1.mean, r->mean);
        EXPECT_EQ(r1.rms, r->rms);
    }
    // Minor radii 0.35 vs 0.3: surfaces about 0.05 apart everywhere.
    EXPECT_NEAR(r1.mean, 0.05, 0.01);
    EXPECT_GT(r1.hausdorff, 0.04);
    EXPECT_LT(r1.hausdorff, 0.08);
    EXPECT_LE(r1.mean, r1.rms);
    EXPECT_LE(r1.rms, r1.hausdorff);
    // Another seed gives other samples but nearly the same mean.
    o.seed = 7;
    Distance r7 = measure_distance(a, b, o);
    EXPECT_NEAR(r7.mean, r1.mean, 0.02 * r1.mean);
}

TEST(Distance, HugeAndTinyCoordinatesAndFewSamples) {
    for (float s : {1e30f, 1e-30f}) {
        Mesh a = square(0), b = square(0.5f);
        for (float& x : a.positions) x *= s;
        for (float& x : b.positions) x *= s;
        Distance r = measure_distance(a, b, few());
        EXPECT_NEAR(r.hausdorff / s, 0.5, 1e-6) << s;
        EXPECT_NEAR(r.mean / s, 0.5, 1e-6) << s;
        EXPECT_NEAR(r.hausdorff_pct_diag, 50 / kSqrt2, 1e-4) << s;
    }
    DistanceOptions o;
    o.samples = 3;
    Distance r = measure_distance(square(0), square(2), o);
    EXPECT_NEAR(r.hausdorff, 2, 1e-12);
}

TEST(Distance, DegenerateSurfaces) {
    // b has only zero-area triangles (a segment from (0,0,1) to (1,0,1)): distances stay finite.
    Mesh seg = make({0, 0, 1, 0.5f, 0, 1, 1, 0, 1}, {0, 1, 2});
    Distance r = measure_distance(square(0), seg, few());
    EXPECT_TRUE(std::isfinite(r.hausdorff));
    EXPECT_TRUE(std::isfinite(r.mean));
    EXPECT_THROW(measure_distance(Mesh{}, square(0)), InputError);
    EXPECT_THROW(measure_distance(square(0), make({0, 0, 0}, {})), InputError);
}

// ---------------------------------------------------------------------------------------------------
// JSON and text

TEST(Report, JsonNumbersAndStrings) {
    EXPECT_EQ(json_number(std::nan("")), "null");
    EXPECT_EQ(json_number(std::numeric_limits<double>::infinity()), "null");
    EXPECT_EQ(json_number(0.1), "0.1");
    EXPECT_EQ(json_number(-0.0), "0");
    EXPECT_EQ(std::strtod(json_number(1.0 / 3).c_str(), nullptr), 1.0 / 3);
    EXPECT_EQ(std::strtod(json_number(1e-300).c_str(), nullptr), 1e-300);
    EXPECT_EQ(json_string("a\"b\\c\n\x01"), "\"a\\\"b\\\\c\\n\\u0001\"");
}

TEST(Report, CompareMeshesMatchesTheSeparateMeasures) {
    const Mesh a = make_torus(20000, 0.35, 0.5, 1), b = make_torus(3000, 0.3, 0.2, 2);
    DistanceOptions o = few(30000);
    o.threads = 1;
    const MeshReport ra = measure_mesh(a), rb = measure_mesh(b);
    const Distance d = measure_distance(a, b, o);
    const std::string expected = comparison_json(&ra, rb, &d);
    for (int threads : {1, 2, 0}) {
        o.threads = threads;
        const Comparison c = compare_meshes(a, b, o);
        EXPECT_EQ(comparison_json(&c.input, c.output, &c.distance), expected) << threads;
    }
    EXPECT_EQ(expected.find("nan"), std::string::npos);
}

TEST(Report, JsonKeys) {
    Mesh m = make({0, 0, 0, 1, 0, 0, 0.5f, float(kSqrt3 / 2), 0}, {0, 1, 2});
    std::string q = quality_json(measure_quality(m));
    for (const char* key : {"\"min_angle_deg\": ", "\"avg_min_angle_deg\": ", "\"pct_min_angle_below_30\": 0",
                            "\"q_min\": ", "\"q_avg\": ", "\"valence_histogram\": [0, 0, 3, 0",
                            "\"bbox_diagonal\": ", "\"area\": "})
        EXPECT_NE(q.find(key), std::string::npos) << key << " in " << q;
    EXPECT_EQ(q.front(), '{');
    EXPECT_EQ(q.back(), '}');
    std::string t = topology_json(check_topology(m));
    for (const char* key : {"\"vertices\": 3", "\"boundary_loops\": 1", "\"genus\": -1", "\"closed\": false",
                            "\"manifold\": true", "\"euler\": 1"})
        EXPECT_NE(t.find(key), std::string::npos) << key << " in " << t;
    Distance d;
    d.hausdorff_pct_diag = std::nan("");
    std::string dj = distance_json(d);
    EXPECT_NE(dj.find("\"hausdorff_pct_diag\": null"), std::string::npos) << dj;
    EXPECT_EQ(dj.find("nan"), std::string::npos);
}

TEST(Report, TextTable) {
    Mesh m = make_torus(2000);
    Topology t = check_topology(m);
    Quality q = measure_quality(m);
    Distance d = measure_distance(m, m, few());
    std::string both = report_text(&t, &q, t, q, &d);
    EXPECT_NE(both.find("input"), std::string::npos);
    EXPECT_NE(both.find("Hausdorff"), std::string::npos);
    EXPECT_NE(both.find("genus"), std::string::npos);
    std::string out = report_text(nullptr, nullptr, t, q, nullptr);
    EXPECT_EQ(out.find("Hausdorff"), std::string::npos);
    EXPECT_EQ(out.find("input"), std::string::npos);
    for (const std::string& s : {both, out}) EXPECT_EQ(s.find("nan"), std::string::npos);
}
