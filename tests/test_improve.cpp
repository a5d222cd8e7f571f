// Edge flips and tangential smoothing of the coarse mesh: quality up, topology untouched.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <vector>

#include "closest_point.hpp"
#include "improve.hpp"
#include "meshcvd/generate.hpp"

using namespace meshcvd;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Latitude-longitude sphere (radius 1) whose quads are split by a random diagonal: poor triangles
// near the poles and random-looking diagonals everywhere, as a bad coarse mesh.
Mesh make_bad_sphere(int rings, int sectors, uint64_t seed, double jitter = 0.0) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    Mesh m;
    auto push = [&](double th, double ph) {
        m.positions.push_back(float(std::sin(th) * std::cos(ph)));
        m.positions.push_back(float(std::sin(th) * std::sin(ph)));
        m.positions.push_back(float(std::cos(th)));
    };
    push(0, 0);  // north pole: vertex 0
    for (int r = 1; r < rings; ++r)
        for (int s = 0; s < sectors; ++s)
            push(kPi * (r + jitter * 0.4 * U(rng)) / rings, 2 * kPi * (s + jitter * 0.4 * U(rng)) / sectors);
    push(kPi, 0);  // south pole
    const uint32_t south = uint32_t(m.num_vertices() - 1);
    auto ring_v = [&](int r, int s) { return uint32_t(1 + (r - 1) * sectors + (s % sectors)); };
    for (int s = 0; s < sectors; ++s)
        m.triangles.insert(m.triangles.end(), {0, ring_v(1, s), ring_v(1, s + 1)});
    for (int r = 1; r + 1 < rings; ++r)
        for (int s = 0; s < sectors; ++s) {
            uint32_t a = ring_v(r, s), b = ring_v(r + 1, s), c = ring_v(r + 1, s + 1), d = ring_v(r, s + 1);
            if (rng() & 1)
                m.triangles.insert(m.triangles.end(), {a, b, c, a, c, d});
            else
                m.triangles.insert(m.triangles.end(), {a, b, d, b, c, d});
        }
    for (int s = 0; s < sectors; ++s)
        m.triangles.insert(m.triangles.end(), {south, ring_v(rings - 1, s + 1), ring_v(rings - 1, s)});
    return m;
}

struct Check {
    bool manifold_oriented = true;  // every directed edge once, and its reverse once
    int64_t euler = 0;
    uint32_t min_valence = 0;
    double mean_min_angle_deg = 0;
    double min_min_angle_deg = 0;
};

Check check(const Mesh& m) {
    Check r;
    std::vector<std::pair<uint32_t, uint32_t>> he;
    for (size_t t = 0; t < m.num_triangles(); ++t)
        for (int i = 0; i < 3; ++i) he.emplace_back(m.triangles[3 * t + i], m.triangles[3 * t + (i + 1) % 3]);
    std::sort(he.begin(), he.end());
    for (size_t i = 0; i < he.size(); ++i) {
        if (he[i].first == he[i].second) r.manifold_oriented = false;
        if (i > 0 && he[i] == he[i - 1]) r.manifold_oriented = false;
        if (!std::binary_search(he.begin(), he.end(), std::make_pair(he[i].second, he[i].first)))
            r.manifold_oriented = false;
    }
    std::vector<uint32_t> val(m.num_vertices(), 0);
    for (auto& e : he) ++val[e.first];  // closed manifold: out-degree = valence
    r.min_valence = *std::min_element(val.begin(), val.end());
    r.euler = int64_t(m.num_vertices()) - int64_t(he.size() / 2) + int64_t(m.num_triangles());
    double sum = 0, mn = 180;
    const float* P = m.positions.data();
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        double v[3][3];
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k) v[c][k] = P[3 * m.triangles[3 * t + c] + k];
        double best = 180;
        for (int c = 0; c < 3; ++c) {
            double u[3], w[3];
            for (int k = 0; k < 3; ++k) {
                u[k] = v[(c + 1) % 3][k] - v[c][k];
                w[k] = v[(c + 2) % 3][k] - v[c][k];
            }
            double d = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
            double lu = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
            double lw = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
            best = std::min(best, std::acos(std::clamp(d / (lu * lw), -1.0, 1.0)) * 180 / kPi);
        }
        sum += best;
        mn = std::min(mn, best);
    }
    r.mean_min_angle_deg = sum / double(m.num_triangles());
    r.min_min_angle_deg = mn;
    return r;
}

// The irregular coarse sphere (high-valence poles, jittered) over a fine sphere it is improved against.
struct BadSphere {
    Mesh input = make_sphere(40000, 0.0, 1);
    ClosestPointIndex index{input};
    Mesh coarse = make_bad_sphere(16, 24, 5, 0.8);
};

// Every vertex of `m` lies on the input surface (moved vertices are projected onto it).
void expect_on_input(const ClosestPointIndex& index, const Mesh& m) {
    for (size_t v = 0; v < m.num_vertices(); ++v)
        EXPECT_LT(std::sqrt(index.closest(&m.positions[3 * v]).distance2), 2e-3) << v;
}

}  // namespace

TEST(Improve, BadSphereGetsBetterTopologyKept) {
    const BadSphere s;
    const ClosestPointIndex& index = s.index;
    const Mesh& coarse = s.coarse;
    Check before = check(coarse);
    ASSERT_TRUE(before.manifold_oriented);
    ASSERT_EQ(before.euler, 2);
    Mesh out = coarse;
    ImproveStats st = improve_mesh(out, index, ImproveOptions{}, 2);
    Check after = check(out);
    EXPECT_GT(st.flips, 0u);
    EXPECT_EQ(st.smoothing_steps, ImproveOptions{}.smoothing_steps);
    EXPECT_EQ(out.num_vertices(), coarse.num_vertices());
    EXPECT_EQ(out.num_triangles(), coarse.num_triangles());
    EXPECT_TRUE(after.manifold_oriented);
    EXPECT_EQ(after.euler, 2);
    EXPECT_GE(after.min_valence, 3u);
    EXPECT_GT(after.mean_min_angle_deg, before.mean_min_angle_deg + 5) << before.mean_min_angle_deg;
    EXPECT_GT(after.min_min_angle_deg, before.min_min_angle_deg);
    expect_on_input(index, out);
}

TEST(Improve, DeterministicAcrossThreads) {
    Mesh input = make_torus(20000, 0.35, 0.5, 3);
    ClosestPointIndex index(input);
    // A coarse, irregular torus as the mesh to improve, its vertices moved onto the fine one.
    Mesh coarse = make_torus(1500, 0.35, 1.0, 9);
    Mesh a = coarse, b = coarse;
    ImproveStats sa = improve_mesh(a, index, ImproveOptions{}, 1);
    ImproveStats sb = improve_mesh(b, index, ImproveOptions{}, 2);
    EXPECT_EQ(sa.flips, sb.flips);
    EXPECT_EQ(a.triangles, b.triangles);
    EXPECT_EQ(a.positions, b.positions);
    // Min-angle flips only: deterministic too, and valence flips do make valences more regular.
    ImproveOptions no_val;
    no_val.valence_flips = false;
    Mesh c = coarse, d = coarse;
    improve_mesh(c, index, no_val, 1);
    improve_mesh(d, index, no_val, 2);
    EXPECT_EQ(c.triangles, d.triangles);
    EXPECT_EQ(c.positions, d.positions);
    auto irregular = [](const Mesh& m) {
        std::vector<int> val(m.num_vertices(), 0);
        for (uint32_t v : m.triangles) ++val[v];  // closed: valence = triangles at the vertex
        int64_t e = 0;
        for (int x : val) e += (x - 6) * (x - 6);
        return e;
    };
    EXPECT_LT(irregular(a), irregular(c));
    Check before = check(coarse), after = check(a);
    EXPECT_TRUE(after.manifold_oriented);
    EXPECT_EQ(after.euler, before.euler);  // genus 1 kept
    EXPECT_EQ(after.euler, 0);
    EXPECT_GT(after.mean_min_angle_deg, before.mean_min_angle_deg);
}

// sort_triangles: improve works on the triangles sorted by their lowest vertex and puts them back in
// their slots. Triangles shuffled first (so the sort moves nearly all of them): without flips the
// triangles come back exactly as given and the positions match the unsorted run to rounding; with
// flips both runs keep the topology and reach the same quality.
TEST(Improve, SortedTrianglesGoBackToTheirSlots) {
    Mesh input = make_torus(20000, 0.35, 0.5, 3);
    ClosestPointIndex index(input);
    Mesh coarse = make_torus(1500, 0.35, 1.0, 9);
    {
        std::mt19937_64 rng(5);
        const size_t nf = coarse.num_triangles();
        std::vector<uint32_t> order(nf), shuffled(coarse.triangles.size());
        for (size_t t = 0; t < nf; ++t) order[t] = uint32_t(t);
        std::shuffle(order.begin(), order.end(), rng);
        for (size_t t = 0; t < nf; ++t)
            for (int k = 0; k < 3; ++k) shuffled[3 * t + k] = coarse.triangles[3 * size_t(order[t]) + k];
        coarse.triangles = shuffled;
    }
    ImproveOptions sorted, unsorted;
    unsorted.sort_triangles = false;
    sorted.flip_passes = unsorted.flip_passes = 0;
    Mesh a = coarse, b = coarse;
    improve_mesh(a, index, sorted, 2);
    improve_mesh(b, index, unsorted, 2);
    EXPECT_EQ(a.triangles, coarse.triangles);
    EXPECT_EQ(b.triangles, coarse.triangles);
    ASSERT_EQ(a.positions.size(), b.positions.size());
    double worst = 0;
    for (size_t i = 0; i < a.positions.size(); ++i)
        worst = std::max(worst, double(std::fabs(a.positions[i] - b.positions[i])));
    EXPECT_LT(worst, 1e-5);
    EXPECT_NE(a.positions, coarse.positions);  // it did smooth
    sorted.flip_passes = unsorted.flip_passes = ImproveOptions{}.flip_passes;
    Mesh c = coarse, d = coarse;
    ImproveStats sc = improve_mesh(c, index, sorted, 2);
    ImproveStats sd = improve_mesh(d, index, unsorted, 2);
    EXPECT_GT(sc.flips, 0u);
    EXPECT_GT(sd.flips, 0u);
    const Check before = check(coarse), cc = check(c), cd = check(d);
    EXPECT_TRUE(cc.manifold_oriented);
    EXPECT_EQ(cc.euler, before.euler);
    EXPECT_NEAR(cc.mean_min_angle_deg, cd.mean_min_angle_deg, 0.1);
    EXPECT_GT(cc.mean_min_angle_deg, before.mean_min_angle_deg);
}

// Edges whose last rejection provably still holds are not judged again (flip_rejection_cache): the
// same mesh as judging every edge at every flip sweep, with fewer judgements. On the jittered bad
// sphere (many flips, large early moves), the torus, and an open sphere (boundary sliding).
TEST(Improve, FlipRejectionCacheChangesNothing) {
    const BadSphere s;
    Mesh open = make_bad_sphere(14, 20, 7, 0.6);
    open.triangles.resize(open.triangles.size() - 3 * 40);  // the last two rings of triangles: a hole
    Mesh torus_in = make_torus(20000, 0.35, 0.5, 3);
    ClosestPointIndex torus_index(torus_in);
    struct Case {
        const ClosestPointIndex* index;
        Mesh coarse;
        bool slide;
    };
    for (const Case& c : {Case{&s.index, s.coarse, false}, Case{&s.index, open, true},
                          Case{&torus_index, make_torus(1500, 0.35, 1.0, 9), false}}) {
        ImproveOptions on, off;
        on.slide_boundaries = off.slide_boundaries = c.slide;
        off.flip_rejection_cache = false;
        Mesh a = c.coarse, b = c.coarse;
        ImproveStats sa = improve_mesh(a, *c.index, on, 2);
        ImproveStats sb = improve_mesh(b, *c.index, off, 2);
        EXPECT_EQ(sa.flips, sb.flips);
        EXPECT_EQ(sa.reverted_moves, sb.reverted_moves);
        EXPECT_EQ(sa.polished, sb.polished);
        EXPECT_EQ(a.triangles, b.triangles);
        EXPECT_EQ(a.positions, b.positions);
        EXPECT_GT(sa.flips, 0u);
        EXPECT_LT(sa.judged_edges, sb.judged_edges * 9 / 10);
    }
}

TEST(Improve, FlipsNeverDuplicateEdges) {
    // Triangular bipyramid with tall poles: flipping an equator edge joins the poles; a second such flip
    // would create the pole-pole edge again. With all geometric guards off, only topology stops it.
    Mesh m;
    for (int i = 0; i < 3; ++i) {
        m.positions.push_back(float(std::cos(2 * kPi * i / 3)));
        m.positions.push_back(float(std::sin(2 * kPi * i / 3)));
        m.positions.push_back(0.f);
    }
    m.positions.insert(m.positions.end(), {0.f, 0.f, 3.f, 0.f, 0.f, -3.f});
    for (uint32_t i = 0; i < 3; ++i) {
        uint32_t j = (i + 1) % 3;
        m.triangles.insert(m.triangles.end(), {i, j, 3, j, i, 4});
    }
    ASSERT_TRUE(check(m).manifold_oriented);
    ClosestPointIndex index(m);
    ImproveOptions opt;
    opt.flip_max_normal_angle_deg = 180;
    opt.smoothing_steps = 0;
    ImproveStats st = improve_mesh(m, index, opt, 1);
    EXPECT_LE(st.flips, 1u);
    Check c = check(m);
    EXPECT_TRUE(c.manifold_oriented);
    EXPECT_GE(c.min_valence, 3u);
}

TEST(Improve, RandomMeshesUnguardedStayManifold) {
    // Many random bad spheres with the crease guard disabled: every flip is then decided by quality
    // and topology alone, which must still never break manifoldness or valence >= 3.
    Mesh input = make_sphere(8000, 0.0, 1);
    ClosestPointIndex index(input);
    for (uint64_t seed = 1; seed <= 6; ++seed) {
        Mesh m = make_bad_sphere(5 + int(seed), 4 + int(seed) * 2, seed, 1.0);
        ImproveOptions opt;
        opt.flip_max_normal_angle_deg = 180;
        opt.feature_angle_deg = 180;
        opt.flip_passes = 50;
        ImproveStats st = improve_mesh(m, index, opt, 2);
        Check c = check(m);
        EXPECT_TRUE(c.manifold_oriented) << seed;
        EXPECT_EQ(c.euler, 2) << seed;
        EXPECT_GE(c.min_valence, 3u) << seed;
        EXPECT_GT(st.flips, 0u) << seed;
    }
}

TEST(Improve, CreaseIsKept) {
    // A cube's vertices must not leave its corners and edges: the dihedral there is 90 degrees.
    Mesh cube;
    const float v[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                           {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
    for (auto& p : v) cube.positions.insert(cube.positions.end(), {p[0], p[1], p[2]});
    cube.triangles = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                      1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};
    Mesh m = cube;
    ClosestPointIndex index(cube);
    ImproveStats st = improve_mesh(m, index, ImproveOptions{}, 2);
    EXPECT_EQ(m.positions, cube.positions);
    // Face diagonals may flip within a face (same plane), never across an edge of the cube.
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        int common = 0;
        for (int k = 0; k < 3; ++k) {
            bool all0 = true, all1 = true;
            for (int c = 0; c < 3; ++c) {
                float x = m.positions[3 * m.triangles[3 * t + c] + k];
                all0 = all0 && x == 0;
                all1 = all1 && x == 1;
            }
            common += all0 || all1;
        }
        EXPECT_EQ(common, 1) << "triangle " << t << " is not inside one face";
    }
    EXPECT_TRUE(check(m).manifold_oriented);
    (void)st;
}

TEST(Improve, OpenGridKeepsBoundary) {
    // A flat grid with its interior vertices jittered in the plane: boundary vertices must not move,
    // boundary edges never flip, everything stays in the plane, and quality rises.
    Mesh flat = make_grid(12, 12);
    Mesh m = flat;
    std::mt19937_64 rng(4);
    std::uniform_real_distribution<double> U(-0.035, 0.035);
    auto on_boundary = [&](size_t v) {
        float x = flat.positions[3 * v], y = flat.positions[3 * v + 1];
        return x == 0.f || y == 0.f || x == 1.f || y == 1.f;
    };
    for (size_t v = 0; v < m.num_vertices(); ++v)
        if (!on_boundary(v)) {
            m.positions[3 * v] += float(U(rng));
            m.positions[3 * v + 1] += float(U(rng));
        }
    auto boundary_edges = [](const Mesh& mm) {
        std::vector<std::pair<uint32_t, uint32_t>> he, b;
        for (size_t t = 0; t < mm.num_triangles(); ++t)
            for (int i = 0; i < 3; ++i)
                he.emplace_back(mm.triangles[3 * t + i], mm.triangles[3 * t + (i + 1) % 3]);
        std::sort(he.begin(), he.end());
        for (auto& e : he)
            if (!std::binary_search(he.begin(), he.end(), std::make_pair(e.second, e.first))) b.push_back(e);
        return b;
    };
    const double before = check(m).mean_min_angle_deg;
    const auto bnd = boundary_edges(m);
    ClosestPointIndex index(flat);
    Mesh out = m;
    improve_mesh(out, index, ImproveOptions{}, 2);
    EXPECT_EQ(boundary_edges(out), bnd);
    for (size_t v = 0; v < out.num_vertices(); ++v) {
        EXPECT_NEAR(out.positions[3 * v + 2], 0.f, 1e-6);
        if (on_boundary(v)) {
            EXPECT_EQ(out.positions[3 * v], m.positions[3 * v]);
            EXPECT_EQ(out.positions[3 * v + 1], m.positions[3 * v + 1]);
        }
    }
    EXPECT_GT(check(out).mean_min_angle_deg, before + 3) << before;
}

TEST(Improve, NonManifoldAndUnreferencedLeftAlone) {
    // A closed bad sphere plus a fin on one of its edges (3 triangles there) and an unused vertex: the
    // fin's vertices are locked, the rest is improved, nothing crashes, the fin survives.
    Mesh input = make_sphere(8000, 0.0, 1);
    ClosestPointIndex index(input);
    Mesh m = make_bad_sphere(8, 10, 2, 0.5);
    const uint32_t a = m.triangles[0], b = m.triangles[1];
    const uint32_t fin = uint32_t(m.num_vertices());
    m.positions.insert(m.positions.end(), {0.f, 0.f, 1.5f, 5.f, 5.f, 5.f});  // fin apex, unused vertex
    m.triangles.insert(m.triangles.end(), {a, b, fin});
    Mesh out = m;
    improve_mesh(out, index, ImproveOptions{}, 2);
    ASSERT_EQ(out.num_vertices(), m.num_vertices());
    for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(out.positions[3 * fin + k], m.positions[3 * fin + k]);
        EXPECT_EQ(out.positions[3 * (fin + 1) + k], m.positions[3 * (fin + 1) + k]);
        EXPECT_EQ(out.positions[3 * a + k], m.positions[3 * a + k]);
    }
    size_t fins = 0;
    for (size_t t = 0; t < out.num_triangles(); ++t) {
        std::vector<uint32_t> v(out.triangles.begin() + 3 * t, out.triangles.begin() + 3 * t + 3);
        std::sort(v.begin(), v.end());
        std::vector<uint32_t> want = {a, b, fin};
        std::sort(want.begin(), want.end());
        fins += v == want;
    }
    EXPECT_EQ(fins, 1u);
}

TEST(Improve, TwoFansAndMisorientedTrianglesLocked) {
    // A bad sphere with one triangle turned over (its edges then run the same way as their
    // neighbours': no opposite corners there) and a loose triangle hung on another vertex (two fans
    // at it): the vertices of both are never moved, the rest is improved. Exercises the corner table
    // built from the vertex -> triangle lists (checked against the full adjacency's in debug builds).
    Mesh input = make_sphere(8000, 0.0, 1);
    ClosestPointIndex index(input);
    Mesh m = make_bad_sphere(8, 10, 3, 0.5);
    const size_t turned = 7;
    std::swap(m.triangles[3 * turned + 1], m.triangles[3 * turned + 2]);
    const uint32_t hub = m.triangles[3 * 40];
    const uint32_t p = uint32_t(m.num_vertices());
    m.positions.insert(m.positions.end(), {0.f, 0.f, 1.6f, 0.1f, 0.f, 1.6f});
    m.triangles.insert(m.triangles.end(), {hub, p, p + 1});
    Mesh out = m;
    ImproveStats st = improve_mesh(out, index, ImproveOptions{}, 2);
    EXPECT_GT(st.flips + st.smoothing_steps, 0u);
    std::vector<uint32_t> held = {hub, p, p + 1};
    for (int k = 0; k < 3; ++k) held.push_back(m.triangles[3 * turned + k]);
    for (uint32_t v : held)
        for (int k = 0; k < 3; ++k) EXPECT_EQ(out.positions[3 * v + k], m.positions[3 * v + k]) << v;
    size_t moved = 0;
    for (size_t i = 0; i < m.positions.size(); ++i) moved += out.positions[i] != m.positions[i];
    EXPECT_GT(moved, m.positions.size() / 2);
}

namespace {

// A grid folded into a roof along y = 0.5 (z = 0.5 - |y - 0.5|): a straight crease at 90 degrees.
Mesh make_roof(uint32_t n) {
    Mesh m = make_grid(n, n);
    for (size_t v = 0; v < m.num_vertices(); ++v)
        m.positions[3 * v + 2] = 0.5f - std::fabs(m.positions[3 * v + 1] - 0.5f);
    return m;
}

// Largest over smallest gap between consecutive crease vertices (sorted by x).
double crease_spread(const Mesh& m, const std::vector<uint32_t>& crease) {
    std::vector<float> xs;
    for (uint32_t v : crease) xs.push_back(m.positions[3 * v]);
    std::sort(xs.begin(), xs.end());
    double lo = 1e9, hi = 0;
    for (size_t i = 1; i < xs.size(); ++i) {
        lo = std::min(lo, double(xs[i] - xs[i - 1]));
        hi = std::max(hi, double(xs[i] - xs[i - 1]));
    }
    return hi / lo;
}

// The vertices of the line y = 0.5 of a 12 x 12 grid-like mesh, the inner ones jittered along x by up
// to 0.3 of a spacing (bunched), for the sliding tests.
std::vector<uint32_t> bunch_ridge(Mesh& coarse) {
    std::vector<uint32_t> ridge;
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> U(-0.3 / 12, 0.3 / 12);
    for (uint32_t v = 0; v < coarse.num_vertices(); ++v) {
        float* p = coarse.positions.data() + 3 * std::size_t(v);
        if (p[1] != 0.5f) continue;
        ridge.push_back(v);
        if (p[0] != 0.f && p[0] != 1.f) p[0] += float(U(rng));
    }
    return ridge;
}

// Every ridge vertex of `m` still on the ridge line y = 0.5, z = z.
void expect_on_ridge(const Mesh& m, const std::vector<uint32_t>& ridge, float z) {
    for (uint32_t v : ridge) {
        const float* p = m.positions.data() + 3 * std::size_t(v);
        EXPECT_NEAR(p[1], 0.5f, 1e-5) << v;
        EXPECT_NEAR(p[2], z, 1e-5) << v;
    }
}

}  // namespace

TEST(Improve, CreaseVerticesSlideAlongTheCrease) {
    // Ridge vertices bunched along the ridge: they must stay on the ridge line, spread out along it,
    // and stay put when sliding is off.
    const Mesh input = make_roof(48);
    ClosestPointIndex index(input);
    Mesh coarse = make_roof(12);
    const std::vector<uint32_t> ridge = bunch_ridge(coarse);
    ASSERT_EQ(ridge.size(), 13u);
    const double before = crease_spread(coarse, ridge);

    Mesh out = coarse;
    improve_mesh(out, index, ImproveOptions{}, 2);
    expect_on_ridge(out, ridge, 0.5f);
    bool moved = false;
    for (uint32_t v : ridge) moved = moved || out.positions[3 * std::size_t(v)] != coarse.positions[3 * std::size_t(v)];
    EXPECT_TRUE(moved);
    EXPECT_LT(crease_spread(out, ridge), 0.8 * before) << before;

    ImproveOptions held;
    held.slide_creases = false;
    Mesh out2 = coarse;
    improve_mesh(out2, index, held, 2);
    for (uint32_t v : ridge)
        for (int k = 0; k < 3; ++k)
            EXPECT_EQ(out2.positions[3 * std::size_t(v) + k], coarse.positions[3 * std::size_t(v) + k]) << v;
}

TEST(Improve, CreaseVerticesFollowTheRowsBesideThem) {
    // A roof whose crease vertices are evenly spaced while the rows beside the crease are bunched
    // towards x = 0: spaced evenly (crease_ring_pull 0) the crease vertices stand beside the rows'
    // vertices, not between them, and the triangles on the crease edges stay skewed; pulled towards
    // their rings' targets they follow the rows.
    const Mesh input = make_roof(48);
    ClosestPointIndex index(input);
    Mesh coarse = make_roof(12);
    for (uint32_t v = 0; v < coarse.num_vertices(); ++v) {
        float* p = coarse.positions.data() + 3 * std::size_t(v);
        if (p[1] != 0.5f) p[0] = float(std::pow(double(p[0]), 1.6));
    }
    auto crease_mean = [&](const Mesh& m) {  // mean min angle of the triangles on a crease edge
        Mesh sub;
        sub.positions = m.positions;
        for (size_t t = 0; t < m.num_triangles(); ++t) {
            int on = 0;
            for (int c = 0; c < 3; ++c) on += m.positions[3 * std::size_t(m.triangles[3 * t + c]) + 1] == 0.5f;
            if (on == 2) sub.triangles.insert(sub.triangles.end(), &m.triangles[3 * t], &m.triangles[3 * t] + 3);
        }
        return check(sub).mean_min_angle_deg;
    };
    ImproveOptions even;
    even.crease_ring_pull = 0;
    Mesh a = coarse, b = coarse;
    improve_mesh(a, index, even, 2);
    improve_mesh(b, index, ImproveOptions{}, 2);
    EXPECT_GT(crease_mean(b), crease_mean(a) + 0.5) << crease_mean(a) << " " << crease_mean(b);
}

TEST(Improve, RidgeVerticesSlideAlongTheRidge) {
    // A roof bent by 50 degrees: the ridge vertices' rings bend as a crease does, but no edge by the
    // feature angle (60), so there is no crease line to slide along (a ridge rounded at the coarse
    // resolution). Bunched along the ridge, they spread out along it and stay on it; held (as before
    // slide_ridges) they stay put.
    const float slope = float(std::tan(25.0 * kPi / 180.0));
    auto roof = [&](uint32_t n) {
        Mesh m = make_grid(n, n);
        for (size_t v = 0; v < m.num_vertices(); ++v)
            m.positions[3 * v + 2] = slope * (0.5f - std::fabs(m.positions[3 * v + 1] - 0.5f));
        return m;
    };
    const Mesh input = roof(48);
    ClosestPointIndex index(input);
    Mesh coarse = roof(12);
    const std::vector<uint32_t> ridge = bunch_ridge(coarse);
    ASSERT_EQ(ridge.size(), 13u);
    const double before = crease_spread(coarse, ridge);
    ImproveOptions opt;
    opt.valence_flips = false;  // the grid's diagonals stay: every ridge vertex keeps its ridge edges
    opt.polish_rounds = 0;      // (the polish moves ridge vertices a little either way)
    Mesh out = coarse;
    improve_mesh(out, index, opt, 2);
    expect_on_ridge(out, ridge, 0.5f * slope);
    EXPECT_LT(crease_spread(out, ridge), 0.8 * before) << before;

    opt.slide_ridges = false;
    Mesh held = coarse;
    improve_mesh(held, index, opt, 2);
    for (uint32_t v : ridge) {
        if (coarse.positions[3 * std::size_t(v)] != 0.f && coarse.positions[3 * std::size_t(v)] != 1.f) {
            EXPECT_EQ(held.positions[3 * std::size_t(v)], coarse.positions[3 * std::size_t(v)]) << v;
        }
    }
}

TEST(Improve, EverySmoothingTargetImprovesAndKeepsTopology) {
    const BadSphere s;
    const ClosestPointIndex& index = s.index;
    const Mesh& coarse = s.coarse;
    const double before = check(coarse).mean_min_angle_deg;
    double laplacian = 0, centroid = 0;
    for (Smoothing s :
         {Smoothing::centroid, Smoothing::odt, Smoothing::laplacian, Smoothing::mean_ratio, Smoothing::cvt}) {
        ImproveOptions o;
        o.smoothing = s;
        Mesh out = coarse;
        improve_mesh(out, index, o, 2);
        Check c = check(out);
        EXPECT_TRUE(c.manifold_oriented) << int(s);
        EXPECT_EQ(c.euler, 2) << int(s);
        EXPECT_GT(c.mean_min_angle_deg, before + 5) << int(s);
        if (s == Smoothing::laplacian) laplacian = c.mean_min_angle_deg;
        if (s == Smoothing::centroid) centroid = c.mean_min_angle_deg;
    }
    // The default (uniform weights) was chosen for its angles: it must not lose to the centroid here.
    EXPECT_GE(laplacian, centroid - 0.5);
}

TEST(Improve, BoundarySlidingStaysOnTheInputBoundary) {
    // An irregular grid whose boundary vertices are bunched along x = 0 (uneven spacing): with
    // slide_boundaries they move along the boundary and stay on the input's boundary lines (x or y is
    // 0 or 1, the other coordinate inside), the boundary edges keep their count, corners are held.
    Mesh flat = make_grid(12, 12);
    Mesh m = flat;
    for (size_t v = 0; v < m.num_vertices(); ++v) {
        float& y = m.positions[3 * v + 1];
        if (m.positions[3 * v] == 0.f && y > 0.f && y < 1.f) y = y * y;  // bunched towards y = 0
    }
    auto count_boundary = [](const Mesh& mm) {
        std::vector<std::pair<uint32_t, uint32_t>> he;
        for (size_t t = 0; t < mm.num_triangles(); ++t)
            for (int i = 0; i < 3; ++i)
                he.emplace_back(mm.triangles[3 * t + i], mm.triangles[3 * t + (i + 1) % 3]);
        std::sort(he.begin(), he.end());
        size_t n = 0;
        for (auto& e : he) n += !std::binary_search(he.begin(), he.end(), std::make_pair(e.second, e.first));
        return n;
    };
    ClosestPointIndex index(flat);
    ImproveOptions opt;
    opt.slide_boundaries = true;
    Mesh out = m;
    improve_mesh(out, index, opt, 2);
    Mesh held = m;
    improve_mesh(held, index, ImproveOptions{}, 2);
    EXPECT_EQ(count_boundary(out), count_boundary(m));
    bool moved = false;
    for (size_t v = 0; v < out.num_vertices(); ++v) {
        const float x0 = m.positions[3 * v], y0 = m.positions[3 * v + 1];
        const bool bnd = x0 == 0.f || y0 == 0.f || x0 == 1.f || y0 == 1.f;
        if (!bnd) continue;
        const float x = out.positions[3 * v], y = out.positions[3 * v + 1];
        auto at = [](float u, float w) { return std::fabs(u - w) < 1e-6f; };
        EXPECT_TRUE(at(x, 0) || at(y, 0) || at(x, 1) || at(y, 1)) << v << ": " << x << " " << y;
        const bool corner = (x0 == 0.f || x0 == 1.f) && (y0 == 0.f || y0 == 1.f);
        if (corner) {
            EXPECT_EQ(x, x0);
            EXPECT_EQ(y, y0);
        }
        moved = moved || x != x0 || y != y0;
    }
    EXPECT_TRUE(moved);
    EXPECT_GT(check(out).min_min_angle_deg, check(held).min_min_angle_deg);
}

TEST(Improve, PolishRaisesTheSmallestAngle) {
    // The bad sphere after flips and smoothing still has its worst triangles around the poles (high
    // valence): the polish lifts the smallest angle, keeps the vertices on the input and the topology.
    const BadSphere s;
    const ClosestPointIndex& index = s.index;
    const Mesh& coarse = s.coarse;
    // Few smoothing moves, so that triangles under polish_angle_deg are left for the polish whatever
    // the compiler's rounding (with 10 steps clang's build ends just above 35 degrees, g++'s below; with
    // 2 steps of 2 moves, clang's ends at 35.9).
    ImproveOptions with;
    with.smoothing_steps = 2;
    with.moves_per_step = 1;
    ImproveOptions none = with;
    none.polish_rounds = 0;
    Mesh a = coarse, b = coarse;
    improve_mesh(a, index, none, 2);
    ImproveStats st = improve_mesh(b, index, with, 2);
    EXPECT_GT(st.polished, 0u);
    Check ca = check(a), cb = check(b);
    EXPECT_TRUE(cb.manifold_oriented);
    EXPECT_EQ(cb.euler, 2);
    EXPECT_GT(cb.min_min_angle_deg, ca.min_min_angle_deg + 1) << ca.min_min_angle_deg;
    expect_on_input(index, b);
    Mesh c = coarse;
    improve_mesh(c, index, with, 1);
    EXPECT_EQ(c.positions, b.positions);
    EXPECT_EQ(c.triangles, b.triangles);
}

TEST(Improve, WarmStartedWalkFindsTheClosestPoint) {
    // The projections of the smoothing walk over the input from the triangle of the last projection.
    // Points moved a fraction of an edge from the surface, walked from their old triangle, must land
    // on the true closest point but for a few (see below), never farther than from the start, and on
    // the triangle they name.
    Mesh input = make_torus(20000, 0.35, 0.5, 7);
    ClosestPointIndex index(input);
    const size_t nf = input.num_triangles();
    const double h = 0.03;  // about the input's edge length
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> U(0, 1), S(-1, 1);
    int same = 0, walked = 0;
    double excess = 0;
    const int n = 3000;
    for (int i = 0; i < n; ++i) {
        const uint32_t t0 = uint32_t(rng() % nf);
        double a[3], b[3], c[3], u = U(rng), w = U(rng);
        if (u + w > 1) u = 1 - u, w = 1 - w;
        index.triangle(t0, a, b, c);
        double p[3];
        for (int k = 0; k < 3; ++k) p[k] = a[k] + u * (b[k] - a[k]) + w * (c[k] - a[k]) + h * S(rng);
        ClosestPointIndex::HitD g = index.closest(p);
        ClosestPointIndex::HitD wk = index.closest_walk(p, t0, 1.0);
        ASSERT_NE(wk.triangle, kInvalid);
        double out[3], ta[3], tb[3], tc[3];
        EXPECT_LE(wk.distance2, closest_point_on_triangle(p, a, b, c, out) * (1 + 1e-12));
        EXPECT_GE(wk.distance2, g.distance2 * (1 - 1e-12));
        index.triangle(wk.triangle, ta, tb, tc);
        EXPECT_NEAR(closest_point_on_triangle(p, ta, tb, tc, out), wk.distance2, 1e-12);
        same += std::abs(wk.distance2 - g.distance2) <= 1e-12 * std::max(1e-12, g.distance2);
        excess = std::max(excess, std::sqrt(wk.distance2) - std::sqrt(g.distance2));
        walked += wk.triangle != t0;
    }
    // Measured: 98.7% the same point, the others a local minimum at most 1% of h farther (faceted
    // concave side: each face can hold a local minimum of the distance).
    EXPECT_GE(same, n * 97 / 100);
    EXPECT_LT(excess, 0.02 * h);
    EXPECT_GT(walked, n / 4);  // the points did move off their triangles
    // No start: the plain search within the radius, also when nothing is that near.
    double far[3] = {0, 0, 5};
    EXPECT_EQ(index.closest_walk(far, kInvalid, 0.1).triangle, kInvalid);
    EXPECT_EQ(index.closest_walk(far, 0, 0.1).triangle, kInvalid);
}

TEST(Improve, SecondMovePerStepKeepsTheSurfaceAndRaisesQuality) {
    // The later moves of a step reuse the first move's vertex kinds and are not projected: the mesh
    // must still end on the input (the step's last move projects), keep its topology, and a second
    // move must not lose quality against one.
    const BadSphere s;
    const ClosestPointIndex& index = s.index;
    const Mesh& coarse = s.coarse;
    ImproveOptions one;
    one.moves_per_step = 1;
    one.polish_rounds = 0;
    ImproveOptions two = one;
    two.moves_per_step = 2;
    Mesh a = coarse, b = coarse;
    improve_mesh(a, index, one, 2);
    improve_mesh(b, index, two, 2);
    Check ca = check(a), cb = check(b);
    EXPECT_TRUE(cb.manifold_oriented);
    EXPECT_EQ(cb.euler, 2);
    EXPECT_GT(cb.mean_min_angle_deg, ca.mean_min_angle_deg + 0.3) << ca.mean_min_angle_deg;  // 52.3 -> 53.0
    expect_on_input(index, b);
    Mesh c = coarse;
    improve_mesh(c, index, two, 1);
    EXPECT_EQ(c.positions, b.positions);
}

// Seeds (the input triangle under each vertex, from placement) are only warm starts: wrong or
// missing ones are looked up again, so they change nothing; the placement's own feet give the same
// mesh as no seeds on this torus.
TEST(Improve, SeedsAreCheckedWarmStarts) {
    Mesh input = make_torus(20000, 0.35, 0.5, 3);
    ClosestPointIndex index(input);
    Mesh coarse = make_torus(1500, 0.35, 1.0, 9);
    // On the input first (as after placement), with each vertex's triangle.
    std::vector<uint32_t> feet(coarse.num_vertices());
    for (size_t v = 0; v < coarse.num_vertices(); ++v) {
        const ClosestPointIndex::Hit h = index.closest(&coarse.positions[3 * v]);
        ASSERT_NE(h.triangle, kInvalid);
        for (int k = 0; k < 3; ++k) coarse.positions[3 * v + k] = h.point[k];
        feet[v] = h.triangle;
    }
    Mesh none = coarse;
    improve_mesh(none, index, ImproveOptions{}, 2);
    const uint32_t nt = static_cast<uint32_t>(input.num_triangles());
    std::vector<uint32_t> wrong(coarse.num_vertices());
    for (size_t v = 0; v < wrong.size(); ++v)
        wrong[v] = v % 3 == 0 ? kInvalid : v % 3 == 1 ? nt + uint32_t(v) : (feet[v] + nt / 2) % nt;
    for (const std::vector<uint32_t>* seeds : {&feet, &wrong}) {
        Mesh m = coarse;
        improve_mesh(m, index, ImproveOptions{}, 2, seeds);
        EXPECT_EQ(m.triangles, none.triangles);
        EXPECT_EQ(m.positions, none.positions);
    }
    // A seed list of the wrong length is ignored.
    std::vector<uint32_t> short_list(feet.begin(), feet.begin() + 10);
    Mesh s = coarse;
    improve_mesh(s, index, ImproveOptions{}, 1, &short_list);
    EXPECT_EQ(s.positions, none.positions);
}

// One fold check per smoothing step (after its last move) against one per move: the moves still
// never leave a folded triangle (every triangle faces the way its vertices' normals do), here on a
// bad sphere whose first moves are large.
TEST(Improve, StepFoldCheckKeepsTrianglesUnfolded) {
    const BadSphere s;
    for (uint32_t moves : {1u, 2u, 3u}) {
        ImproveOptions o;
        o.moves_per_step = moves;
        Mesh m = s.coarse;
        improve_mesh(m, s.index, o, 2);
        const Check c = check(m);
        EXPECT_TRUE(c.manifold_oriented) << moves;
        EXPECT_GT(c.min_min_angle_deg, 5.0) << moves;
        // Outward (the sphere is centred at the origin): no triangle turned over.
        for (size_t t = 0; t < m.num_triangles(); ++t) {
            const float* a = &m.positions[3 * m.triangles[3 * t]];
            const float* b = &m.positions[3 * m.triangles[3 * t + 1]];
            const float* cc = &m.positions[3 * m.triangles[3 * t + 2]];
            const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {cc[0] - a[0], cc[1] - a[1], cc[2] - a[2]};
            const double n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
            EXPECT_GT(n[0] * (a[0] + b[0] + cc[0]) + n[1] * (a[1] + b[1] + cc[1]) + n[2] * (a[2] + b[2] + cc[2]), 0)
                << moves << " " << t;
        }
    }
}

namespace {

bool has_edge(const Mesh& m, uint32_t a, uint32_t b) {
    for (size_t t = 0; t < m.num_triangles(); ++t)
        for (int i = 0; i < 3; ++i) {
            const uint32_t x = m.triangles[3 * t + i], y = m.triangles[3 * t + (i + 1) % 3];
            if ((x == a && y == b) || (x == b && y == a)) return true;
        }
    return false;
}

// A surface given by a map of the (u, w) plane: the input, a fine grid of [-1.5, 1.5] x [-1.2, 1.2],
// and the coarse quad d = (0.15, 0), b = (0, 24 degrees), c = (-0.15, 0), a = (0, -24 degrees)
// (vertices 0-3, diagonal a-b) inside an octagon of radius 0.8 (vertices 4-11).
struct BentQuad {
    static constexpr uint32_t d = 0, b = 1, c = 2, a = 3;
    Mesh input, coarse;
    template <class Map>
    explicit BentQuad(Map&& map) {
        auto push = [&](Mesh& m, double u, double w) {
            const std::array<double, 3> p = map(u, w);
            m.positions.insert(m.positions.end(), {float(p[0]), float(p[1]), float(p[2])});
        };
        const int nu = 60, nw = 60;
        for (int j = 0; j <= nw; ++j)
            for (int i = 0; i <= nu; ++i) push(input, -1.5 + 3.0 * i / nu, -1.2 + 2.4 * j / nw);
        for (int j = 0; j < nw; ++j)
            for (int i = 0; i < nu; ++i) {
                const uint32_t p = uint32_t(j * (nu + 1) + i), q = p + 1, r = p + nu + 1, s = r + 1;
                input.triangles.insert(input.triangles.end(), {p, q, s, p, s, r});
            }
        const double th = 24 * kPi / 180;
        push(coarse, 0.15, 0);
        push(coarse, 0, th);
        push(coarse, -0.15, 0);
        push(coarse, 0, -th);
        for (int k = 0; k < 8; ++k) push(coarse, 0.8 * std::cos(k * kPi / 4), 0.8 * std::sin(k * kPi / 4));
        coarse.triangles = {a, d, b, b, c, a};
        for (uint32_t j = 0; j < 4; ++j) {
            const uint32_t q = j, q1 = (j + 1) % 4, o0 = 4 + 2 * j, o1 = o0 + 1, o2 = 4 + (2 * j + 2) % 8;
            coarse.triangles.insert(coarse.triangles.end(), {q, o0, o1, q, o1, q1, q1, o1, o2});
        }
    }
    // Smallest angle (degrees) of the triangles at c.
    static double smallest_at_c(const Mesh& m) {
        double mn = 180;
        for (size_t t = 0; t < m.num_triangles(); ++t) {
            const uint32_t* v = &m.triangles[3 * t];
            if (v[0] != c && v[1] != c && v[2] != c) continue;
            Mesh one;
            for (int k = 0; k < 3; ++k)
                one.positions.insert(one.positions.end(), &m.positions[3 * v[k]], &m.positions[3 * v[k]] + 3);
            one.triangles = {0, 1, 2};
            mn = std::min(mn, check(one).min_min_angle_deg);
        }
        return mn;
    }
};

ImproveOptions flips_only() {
    ImproveOptions o;
    o.smoothing_steps = 0;
    o.polish_rounds = 0;
    return o;
}

}  // namespace

TEST(Improve, BentPairOfAPoorTriangleFlipsOntoTheInput) {
    // On a cylinder of radius 1 around the x axis (w: arc length), edge a-b runs around it (a chord,
    // 0.087 under the surface) and c-d along it (on the surface): the pair on a-b bends by 60 degrees
    // and has 20-degree angles, the pair on c-d bends by 24 degrees and its smallest angle is 40. Only
    // a flip out of a bent pair (bend_flip_angle_deg) fixes it: ordinary flips never cross a bend of
    // more than 30 degrees.
    const BentQuad q([](double u, double w) { return std::array<double, 3>{u, std::sin(w), std::cos(w)}; });
    const ClosestPointIndex index(q.input);
    ImproveOptions without = flips_only();
    without.bend_flip_angle_deg = 0;
    Mesh m0 = q.coarse, m1 = q.coarse, m2 = q.coarse;
    improve_mesh(m0, index, without, 2);
    improve_mesh(m1, index, flips_only(), 2);
    EXPECT_TRUE(has_edge(m0, q.a, q.b));
    EXPECT_FALSE(has_edge(m0, q.c, q.d));
    EXPECT_LT(BentQuad::smallest_at_c(m0), 25.0);
    EXPECT_FALSE(has_edge(m1, q.a, q.b));
    EXPECT_TRUE(has_edge(m1, q.c, q.d));
    EXPECT_GT(BentQuad::smallest_at_c(m1), 35.0);
    EXPECT_EQ(m1.positions, q.coarse.positions);
    EXPECT_TRUE(check(m1).manifold_oriented == check(q.coarse).manifold_oriented);
    improve_mesh(m2, index, flips_only(), 1);
    EXPECT_EQ(m2.triangles, m1.triangles);
}

TEST(Improve, BentPairOnACreaseIsNotFlipped) {
    // The same quad folded over a crease of the input, two half-planes at 90 degrees meeting on the
    // line of a-b (the x axis): c lies on one, d on the other. The pair on a-b is as poor (20 degrees)
    // and bends by 90 degrees, the pair on c-d would bend by about 20 and have 40-degree angles, but
    // c-d's middle is 0.1 off the input while a-b lies on it: the flip would cut the crease.
    const BentQuad q([](double u, double w) {
        return std::array<double, 3>{w, std::min(u, 0.0), std::max(u, 0.0)};
    });
    const ClosestPointIndex index(q.input);
    Mesh m = q.coarse;
    improve_mesh(m, index, flips_only(), 2);
    EXPECT_TRUE(has_edge(m, q.a, q.b));
    EXPECT_FALSE(has_edge(m, q.c, q.d));
    EXPECT_EQ(m.positions, q.coarse.positions);
}

TEST(Improve, PolishMovesABoundaryVertexOfAFoldedRing) {
    // Boundary vertex v = (0, 0) of an open patch of the plane z = 0 (the input: the rectangle
    // [-1, 1] x [0, 1.6]); one triangle of its ring, (v, B, A), is turned over (B below A), so the
    // ring normal test of the polish fails wherever v goes. The polish then judges v's triangles one
    // by one against their current normals, and slides v along the boundary to where its ring's
    // smallest angle is larger (bunny_zipper's holes, where the coarse strips between them fold).
    Mesh input;
    const int nx = 20, ny = 16;
    for (int j = 0; j <= ny; ++j)
        for (int i = 0; i <= nx; ++i) input.positions.insert(input.positions.end(), {-1.f + 2.f * i / nx, 1.6f * j / ny, 0.f});
    for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
            const uint32_t p = uint32_t(j * (nx + 1) + i), q = p + 1, r = p + nx + 1, s = r + 1;
            input.triangles.insert(input.triangles.end(), {p, q, s, p, s, r});
        }
    const ClosestPointIndex index(input);
    Mesh coarse;
    // L, v, R on the boundary y = 0; A, B inside; TL, TR the top corners.
    coarse.positions = {-1, 0, 0, 0, 0, 0, 1, 0, 0, 0.2f, 1, 0, 0, 0.4f, 0, -1, 1.6f, 0, 1, 1.6f, 0};
    const uint32_t L = 0, v = 1, R = 2, A = 3, B = 4, TL = 5, TR = 6;
    coarse.triangles = {L, v, A, v, B, A, v, R, B, R, TR, B, B, TR, A, A, TR, TL, L, A, TL};
    ImproveOptions opt;
    opt.flip_passes = 0;         // the turned-over pair must stay
    opt.smoothing_steps = 1;     // (the polish needs the vertex kinds of a smoothing step)
    opt.smoothing_weight = 0;    // which moves nothing
    opt.slide_boundaries = true;
    auto ring_min = [&](const Mesh& m) {
        double mn = 180;
        for (size_t t = 0; t < 3; ++t) {
            Mesh one;
            for (int k = 0; k < 3; ++k) {
                const uint32_t w = m.triangles[3 * t + k];
                one.positions.insert(one.positions.end(), &m.positions[3 * w], &m.positions[3 * w] + 3);
            }
            one.triangles = {0, 1, 2};
            mn = std::min(mn, check(one).min_min_angle_deg);
        }
        return mn;
    };
    Mesh m = coarse;
    const ImproveStats st = improve_mesh(m, index, opt, 2);
    EXPECT_GT(st.polished, 0u);
    EXPECT_EQ(m.triangles, coarse.triangles);
    EXPECT_NE(m.positions[3 * v], 0.f);
    EXPECT_NEAR(m.positions[3 * v + 1], 0.f, 1e-6);  // still on the boundary
    EXPECT_NEAR(m.positions[3 * v + 2], 0.f, 1e-6);
    EXPECT_GT(ring_min(m), ring_min(coarse) + 1) << ring_min(coarse);
    for (uint32_t w : {L, R, A, B, TL, TR})
        for (int k = 0; k < 3; ++k) EXPECT_EQ(m.positions[3 * w + k], coarse.positions[3 * w + k]) << w;
}

namespace {

// Flips edge a-b of m (two triangles (a, b, c) and (b, a, d) -> (c, a, d) and (d, b, c)).
void flip_edge(Mesh& m, uint32_t a, uint32_t b) {
    int t0 = -1, t1 = -1, k0 = 0, k1 = 0;
    for (size_t t = 0; t < m.num_triangles(); ++t)
        for (int i = 0; i < 3; ++i) {
            const uint32_t x = m.triangles[3 * t + i], y = m.triangles[3 * t + (i + 1) % 3];
            if (x == a && y == b) t0 = int(t), k0 = i;
            if (x == b && y == a) t1 = int(t), k1 = i;
        }
    ASSERT_GE(t0, 0);
    ASSERT_GE(t1, 0);
    const uint32_t c = m.triangles[3 * t0 + (k0 + 2) % 3], d = m.triangles[3 * t1 + (k1 + 2) % 3];
    const uint32_t n0[3] = {c, a, d}, n1[3] = {d, b, c};
    std::copy(n0, n0 + 3, &m.triangles[3 * t0]);
    std::copy(n1, n1 + 3, &m.triangles[3 * t1]);
}

// Triangles of v's fan above (y > 0.5) and below the roof's ridge.
std::pair<int, int> ridge_sides(const Mesh& m, uint32_t v) {
    int up = 0, down = 0;
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        const uint32_t* tv = &m.triangles[3 * t];
        if (tv[0] != v && tv[1] != v && tv[2] != v) continue;
        const double y = (m.positions[3 * tv[0] + 1] + m.positions[3 * tv[1] + 1] + m.positions[3 * tv[2] + 1]) / 3;
        (y > 0.5 ? up : down)++;
    }
    return {up, down};
}

}  // namespace

TEST(Improve, CreaseVertexGetsThreeTrianglesOnEachSide) {
    // On the roof (two planes at 90 degrees), a ridge vertex of valence 6 whose fan is split 2 + 4
    // by the ridge has a side of two right triangles: its valence is right, its sides are not. The
    // valence flips count each side of a crease vertex against its own target (the side's angle over
    // 60 degrees: 3), so every ridge vertex ends 3 + 3 (the plain valence rule leaves them all split).
    // (Flips alone: a smoothing step that does not move, for the input's creases; the grid's squares
    // have equal diagonals, so no min-angle flip undoes the split.)
    const uint32_t n = 12;
    const Mesh input = make_roof(48);
    ClosestPointIndex index(input);
    Mesh coarse = make_roof(n);
    auto vid = [&](uint32_t i, uint32_t j) { return j * (n + 1) + i; };
    const uint32_t jr = n / 2;
    // The cells beside the ridge get alternating diagonals, mirrored across it: ridge vertices split
    // 2 + 4 and 4 + 2 (valence 6), the next rows' vertices valence 5 and 7.
    for (uint32_t i = 0; i < n; i += 2) {
        flip_edge(coarse, vid(i, jr), vid(i + 1, jr + 1));
        flip_edge(coarse, vid(i + 1, jr), vid(i, jr - 1));
    }
    for (uint32_t i = 1; i < n; ++i)
        ASSERT_EQ(ridge_sides(coarse, vid(i, jr)), i % 2 ? std::make_pair(4, 2) : std::make_pair(2, 4)) << i;
    ImproveOptions opt = flips_only();
    opt.smoothing_steps = 1;
    opt.smoothing_weight = 0;
    Mesh out = coarse;
    improve_mesh(out, index, opt, 2);
    EXPECT_EQ(check(out).euler, check(coarse).euler);
    for (uint32_t i = 1; i < n; ++i) EXPECT_EQ(ridge_sides(out, vid(i, jr)), std::make_pair(3, 3)) << i;
    Mesh out1 = coarse;
    improve_mesh(out1, index, opt, 1);
    EXPECT_EQ(out1.triangles, out.triangles);
    EXPECT_EQ(out1.positions, out.positions);
    ImproveOptions plain = opt;
    plain.sector_valences = false;
    Mesh out0 = coarse;
    improve_mesh(out0, index, plain, 2);
    int split = 0;
    for (uint32_t i = 1; i < n; ++i) split += ridge_sides(out0, vid(i, jr)) != std::make_pair(3, 3);
    EXPECT_GT(split, 5);
}

TEST(Improve, AnglePolishRaisesTheMeanMinimumAngle) {
    // After flips, smoothing and the smallest-angle polish, the mean-angle polish moves the free
    // vertices up their rings' sum of smallest angles (plus Q): the mean minimum angle must rise, the
    // smallest angle must not drop, the vertices stay on the input and the topology is kept; the
    // result is the same at one and two threads (colour classes).
    const BadSphere s;
    ImproveOptions with;
    ImproveOptions none = with;
    none.angle_polish_rounds = 0;
    Mesh a = s.coarse, b = s.coarse, c = s.coarse;
    const ImproveStats sa = improve_mesh(a, s.index, none, 2);
    const ImproveStats sb = improve_mesh(b, s.index, with, 2);
    EXPECT_EQ(sa.angle_polished, 0u);
    EXPECT_GT(sb.angle_polished, 0u);
    EXPECT_EQ(a.triangles, b.triangles);  // no flip after it
    const Check ca = check(a), cb = check(b);
    EXPECT_TRUE(cb.manifold_oriented);
    EXPECT_EQ(cb.euler, 2);
    EXPECT_GT(cb.mean_min_angle_deg, ca.mean_min_angle_deg + 0.5) << ca.mean_min_angle_deg;  // 53.02 -> 53.91
    EXPECT_GE(cb.min_min_angle_deg, ca.min_min_angle_deg - 1e-3);
    expect_on_input(s.index, b);
    improve_mesh(c, s.index, with, 1);
    EXPECT_EQ(c.positions, b.positions);
}
