// Untangling of folded rings (untangle.hpp, issue #4): a folded fan is opened, a flat one is left to
// improve, connectivity never changes, and the Dragon's tangles lose their slivers.

#include <gtest/gtest.h>

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "closest_point.hpp"
#include "meshcvd/coarsen.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"
#include "untangle.hpp"

using namespace meshcvd;

namespace {

constexpr double kPi = 3.14159265358979323846;

// A flat grid over [-2, 2]^2 at z = 0: the "input" surface.
Mesh flat_input() {
    Mesh m;
    const int k = 8;
    for (int j = 0; j <= k; ++j)
        for (int i = 0; i <= k; ++i) m.positions.insert(m.positions.end(), {-2.f + 4.f * i / k, -2.f + 4.f * j / k, 0.f});
    for (int j = 0; j < k; ++j)
        for (int i = 0; i < k; ++i) {
            const uint32_t a = j * (k + 1) + i, b = a + 1, c = a + k + 1, d = c + 1;
            m.triangles.insert(m.triangles.end(), {a, b, d, a, d, c});
        }
    return m;
}

// A hexagon of radius 1 fanned from vertex 0 at (cx, cy, 0), counter-clockwise.
Mesh hexagon_fan(double cx, double cy) {
    Mesh m;
    m.positions = {float(cx), float(cy), 0.f};
    for (int i = 0; i < 6; ++i)
        m.positions.insert(m.positions.end(), {float(std::cos(i * kPi / 3)), float(std::sin(i * kPi / 3)), 0.f});
    for (uint32_t i = 0; i < 6; ++i) m.triangles.insert(m.triangles.end(), {0u, 1 + i, 1 + (i + 1) % 6});
    return m;
}

double smallest_angle_deg(const Mesh& m) { return measure_quality(m).min_angle_deg; }

}  // namespace

TEST(Untangle, FoldedFanIsOpened) {
    const Mesh input = flat_input();
    const ClosestPointIndex index(input);
    // The centre just outside the rim edge 1-2 (0.09 of an edge beyond it): triangle 0-1-2 turned over
    // (its normal opposite to the ring's), a sliver of about 10 degrees.
    const double s = 1.1 * std::cos(kPi / 6);
    Mesh m = hexagon_fan(s * std::cos(kPi / 6), s * std::sin(kPi / 6));
    const std::vector<uint32_t> tris = m.triangles;
    const std::vector<float> rim(m.positions.begin() + 3, m.positions.end());
    ASSERT_LT(smallest_angle_deg(m), 11.0);
    const UntangleStats st = untangle_mesh(m, index, UntangleOptions());
    EXPECT_EQ(st.candidates, 1u);
    EXPECT_GE(st.moves, 1u);
    EXPECT_EQ(m.triangles, tris);  // connectivity unchanged
    EXPECT_EQ(std::vector<float>(m.positions.begin() + 3, m.positions.end()), rim);  // boundary held
    EXPECT_GT(smallest_angle_deg(m), 40.0);
    EXPECT_LT(std::fabs(m.positions[2]), 0.25f);  // near the input plane
    // Every triangle faces up again (the fold is gone).
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        const float* a = &m.positions[3 * m.triangles[3 * t]];
        const float* b = &m.positions[3 * m.triangles[3 * t + 1]];
        const float* c = &m.positions[3 * m.triangles[3 * t + 2]];
        EXPECT_GT((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]), 0.f) << "triangle " << t;
    }
}

TEST(Untangle, FlatFanIsLeftToImprove) {
    const Mesh input = flat_input();
    const ClosestPointIndex index(input);
    // The centre just inside the rim edge: a sliver too, but the ring is not folded (improve's polish
    // handles it on the surface), so nothing moves.
    const double s = 0.9 * std::cos(kPi / 6);
    Mesh m = hexagon_fan(s * std::cos(kPi / 6), s * std::sin(kPi / 6));
    const Mesh before = m;
    ASSERT_LT(smallest_angle_deg(m), 11.0);
    const UntangleStats st = untangle_mesh(m, index, UntangleOptions());
    EXPECT_EQ(st.candidates, 0u);
    EXPECT_EQ(st.moves, 0u);
    EXPECT_EQ(m.positions, before.positions);
}

TEST(Untangle, UncoveringTheInputIsRefused) {
    const Mesh input = flat_input();
    const ClosestPointIndex index(input);
    // Folded as above, but the centre half an edge beyond the rim: opening the fan would leave the input
    // there (where the centre was) farther than max_uncover from the mesh, so it may not.
    const double s = 1.5 * std::cos(kPi / 6);
    Mesh m = hexagon_fan(s * std::cos(kPi / 6), s * std::sin(kPi / 6));
    const double before = smallest_angle_deg(m);
    untangle_mesh(m, index, UntangleOptions());
    UntangleOptions loose;
    loose.max_uncover = 10.0;
    Mesh n = hexagon_fan(s * std::cos(kPi / 6), s * std::sin(kPi / 6));
    untangle_mesh(n, index, loose);
    EXPECT_GT(smallest_angle_deg(n), 40.0);  // possible without the test
    EXPECT_LT(smallest_angle_deg(m), 40.0);  // refused with it
    EXPECT_GE(smallest_angle_deg(m), before - 1e-6);
}

// The Dragon -> 20000: its worst triangles sat at folded rings inside the tangles the manifold repair
// leaves (1.2 degrees before the stage). Now over geogram's 26.7 degrees, the topology of the dual kept, the
// Hausdorff distance under 1% of the diagonal (ACVD: 1.80%), the same output at 1 and 2 threads.
TEST(Untangle, DragonTanglesLoseTheirSlivers) {
    const std::string f = std::string(MESHCVD_SHARED_DIR) + "/meshes/dragon_vrip.ply";
    struct stat sb;
    if (stat(f.c_str(), &sb) != 0) GTEST_SKIP() << f << " not found (../shared absent)";
    const Mesh in = read_mesh(f);
    Options opt;
    opt.num_vertices = 20000;
    opt.threads = 2;
    const Result r = coarsen(in, opt);
    ASSERT_EQ(r.mesh.num_vertices(), 20000u);
    const Topology t = check_topology(r.mesh);
    EXPECT_TRUE(t.manifold);
    EXPECT_TRUE(t.oriented);
    EXPECT_EQ(t.genus, r.stats.dual.genus_out);
    EXPECT_EQ(t.components, r.stats.dual.components_out);
    // geogram's exact CVT: 26.7 (issue #4); 20.49 before wrapped rings got wrapped_offset, 29.89 since.
    EXPECT_GT(smallest_angle_deg(r.mesh), 26.7);
    EXPECT_GT(r.stats.untangle_moves, 0u);  // the report says what was done
    const Distance d = measure_distance(in, r.mesh);
    EXPECT_LT(d.hausdorff_pct_diag, 1.0);
    opt.threads = 1;
    const Result r1 = coarsen(in, opt);
    EXPECT_EQ(r1.mesh.positions, r.mesh.positions);
    EXPECT_EQ(r1.mesh.triangles, r.mesh.triangles);
    EXPECT_EQ(r1.stats.untangle_moves, r.stats.untangle_moves);
}

// The tubes round the Dragon's surviving tiny handles: their rings wrap (a triangle turned more than
// 90 degrees from the ring's normal) and their vertices need more room off the input than the 0.25
// edge of max_offset to open their triangles (UntangleOptions::wrapped_offset). Smallest angle at
// seeds 1 and 2: 15.65 and 13.42 with 0.25, 23.40 and 28.92 with 0.6; the Hausdorff distance stays
// under 1% (0.807%, 0.767%).
TEST(Untangle, DragonTubesGetRoomAtOtherSeeds) {
    const std::string f = std::string(MESHCVD_SHARED_DIR) + "/meshes/dragon_vrip.ply";
    struct stat sb;
    if (stat(f.c_str(), &sb) != 0) GTEST_SKIP() << f << " not found (../shared absent)";
    const Mesh in = read_mesh(f);
    for (uint64_t seed : {1u, 2u}) {
        Options opt;
        opt.num_vertices = 20000;
        opt.seed = seed;
        const Result r = coarsen(in, opt);
        ASSERT_EQ(r.mesh.num_vertices(), 20000u);
        const Topology t = check_topology(r.mesh);
        EXPECT_TRUE(t.manifold) << "seed " << seed;
        EXPECT_EQ(t.genus, r.stats.dual.genus_out) << "seed " << seed;
        EXPECT_GT(smallest_angle_deg(r.mesh), 20.0) << "seed " << seed;
        EXPECT_LT(measure_distance(in, r.mesh).hausdorff_pct_diag, 1.0) << "seed " << seed;
    }
}
