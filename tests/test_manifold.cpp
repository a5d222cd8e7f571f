// The manifold promise where non-manifold duals are most common: small N on tori and double tori, thin
// slabs, a tiny handle; preserve_topology; and the closed shared meshes.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <filesystem>

#include <tbb/task_arena.h>

#include "adjacency.hpp"
#include "dual_internal.hpp"
#include "dual_test_util.hpp"
#include "generate_detail.hpp"
#include "manifold_repair.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"

using namespace meshcvd;
using dualtest::bfs_clustering;
using dualtest::expect_promise;

namespace {

const uint32_t kSmallN[] = {10, 20, 50, 100, 300};

Mesh cleaned(const Mesh& m) {
    return clean(m).mesh;
}

// polygonize gives closed oriented manifolds (clean() would only cut out the zero-area slivers).
Mesh polygonized(const std::function<double(double, double, double)>& f, const std::array<double, 3>& lo,
                 const std::array<double, 3>& hi, uint32_t res) {
    return detail::polygonize(f, lo, hi, res);
}

Mesh thin_slab() {
    auto f = [](double x, double y, double z) {
        // Offsets keep the faces off the grid planes (no exact zero-area slivers).
        return std::max({std::fabs(x) - 0.807, std::fabs(y) - 0.813, std::fabs(z) - 0.0203});
    };
    return polygonized(f, {-1, -1, -0.05}, {1, 1, 0.05}, 50);
}

/// A unit sphere with a small ring (major radius 0.25, minor 0.08) through its north pole: genus 1.
/// Odd radii and box keep the surface off the grid nodes (no zero-area slivers).
Mesh sphere_with_tiny_handle() {
    auto f = [](double x, double y, double z) {
        double s = std::sqrt(x * x + y * y + z * z) - 0.9987;
        double q = std::sqrt(y * y + (z - 1.1513) * (z - 1.1513)) - 0.2503;
        double t = std::sqrt(q * q + x * x) - 0.0807;
        return std::min(s, t);
    };
    return polygonized(f, {-1.213, -1.207, -1.211}, {1.219, 1.223, 1.517}, 50);
}

int64_t genus_of(const Mesh& m) {
    return check_topology(m).genus;
}

Clustering library_clustering(const Mesh& m, uint32_t n, uint64_t seed = 0) {
    ClusterOptions co;
    co.num_clusters = n;
    co.seed = seed;
    co.threads = 2;
    return cluster(m, co);
}

}  // namespace

TEST(Manifold, FixturesAreWhatTheySayTheyAre) {
    EXPECT_EQ(genus_of(make_torus(20000)), 1);
    EXPECT_EQ(genus_of(make_double_torus(20000)), 2);
    for (const Mesh& m : {thin_slab(), sphere_with_tiny_handle()}) {
        Topology t = check_topology(m);
        EXPECT_TRUE(t.closed && t.manifold && t.oriented);
        EXPECT_EQ(t.degenerate_triangles, 0u);
    }
    EXPECT_EQ(genus_of(thin_slab()), 0);
    EXPECT_EQ(genus_of(sphere_with_tiny_handle()), 1);
}

// Two tetrahedra sharing a vertex (a pinch), clustered so that the dual needs the fallback, which
// cannot start from it.
struct Pinch {
    Mesh m;
    Clustering c;
    Pinch() {
        m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, -1, 0, 0, 0, -1, 0, 0, 0, -1};
        m.triangles = {0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3, 0, 4, 5, 0, 6, 4, 0, 5, 6, 4, 6, 5};
        c.num_clusters = 7;
        c.cluster_of_item = {0, 1, 2, 3, 4, 5, 6, 0};
    }
};

TEST(Manifold, RejectsAnInputThatIsNotAnOrientedManifoldWhenItMatters) {
    const Pinch p;
    EXPECT_THROW(build_dual(p.m, p.c), InputError);
}

// The pipeline drops the adjacency's edge -> triangle lists before the clustering (drop_edge_lists);
// the dual's fallback, whose manifold test reads them, rebuilds them. Checked: the pinch still reaches
// that test and is refused, and the dual of tori at small N (local repairs) is the one the full
// adjacency gives.
TEST(Manifold, DualWithDroppedEdgeListsIsTheSame) {
    {
        const Pinch p;
        Adjacency adj = build_adjacency(p.m);
        drop_edge_lists(adj);
        EXPECT_THROW(build_dual(p.m, adj, p.c, DualOptions{}), InputError);
    }
    for (uint64_t seed : {1u, 2u}) {
        Mesh m = make_torus(20000, 0.35, 0.5, seed);
        Adjacency full = build_adjacency(m), dropped = full;
        drop_edge_lists(dropped);
        ASSERT_TRUE(dropped.et_tris.empty() && dropped.tri_edges.empty());
        for (uint32_t n : kSmallN) {
            const Clustering c = bfs_clustering(m, n, seed * 100 + n);
            const DualResult a = build_dual(m, full, c, DualOptions{});
            const DualResult b = build_dual(m, dropped, c, DualOptions{});
            EXPECT_EQ(a.mesh.triangles, b.mesh.triangles) << "seed " << seed << " N " << n;
            EXPECT_EQ(a.mesh.positions, b.mesh.positions) << "seed " << seed << " N " << n;
        }
    }
}

TEST(Manifold, ToriAtSmallN) {
    for (uint64_t seed : {1u, 2u}) {
        Mesh m = make_torus(20000, 0.35, 0.5, seed);
        for (uint32_t n : kSmallN) {
            std::string what = "torus seed " + std::to_string(seed) + " N " + std::to_string(n);
            expect_promise(build_dual(m, bfs_clustering(m, n, seed * 100 + n)).mesh, n, what + " bfs", -1, 1);
            expect_promise(build_dual(m, library_clustering(m, n, seed)).mesh, n, what + " acvd", -1, 1);
        }
    }
}

TEST(Manifold, ThinToriAtSmallN) {
    Mesh m = make_torus(20000, 0.12, 0.5, 3);
    for (uint32_t n : kSmallN) {
        expect_promise(build_dual(m, library_clustering(m, n)).mesh, n, "thin torus N " + std::to_string(n),
                       -1, 1);
    }
}

TEST(Manifold, DoubleToriAtSmallN) {
    Mesh m = make_double_torus(20000);
    for (uint32_t n : kSmallN) {
        std::string what = "double torus N " + std::to_string(n);
        expect_promise(build_dual(m, bfs_clustering(m, n, n)).mesh, n, what + " bfs", -1, 1);
        expect_promise(build_dual(m, library_clustering(m, n)).mesh, n, what + " acvd", -1, 1);
    }
}

TEST(Manifold, ThinSlab) {
    Mesh m = thin_slab();
    for (uint32_t n : kSmallN) {
        std::string what = "slab N " + std::to_string(n);
        expect_promise(build_dual(m, bfs_clustering(m, n, n)).mesh, n, what + " bfs", 0, 1);
        expect_promise(build_dual(m, library_clustering(m, n)).mesh, n, what + " acvd", 0, 1);
    }
}

TEST(Manifold, TinyHandleMayCloseByDefaultAndStaysWithPreserveTopology) {
    Mesh m = sphere_with_tiny_handle();
    for (uint32_t n : {20u, 50u, 300u}) {
        std::string what = "tiny handle N " + std::to_string(n);
        DualResult r = build_dual(m, library_clustering(m, n));
        expect_promise(r.mesh, n, what, -1, 1);
        EXPECT_EQ(r.stats.genus_in, 1);
        EXPECT_EQ(r.stats.genus_out, genus_of(r.mesh));
        EXPECT_EQ(r.stats.handles_closed, uint64_t(1 - r.stats.genus_out));
        EXPECT_EQ(r.stats.handles_cut, 0u);  // cutting is off by default
        DualOptions cut;
        cut.cut_small_handles = true;
        DualResult c = build_dual(m, library_clustering(m, n), cut);
        expect_promise(c.mesh, n, what + " cut", -1, 1);
        EXPECT_LE(c.stats.handles_cut, c.stats.handles_closed);  // the cuts are among the closed handles
        std::printf("[ info ] tiny handle N %u: genus %lld -> %lld, fallback %llu\n", n,
                    (long long)r.stats.genus_in, (long long)r.stats.genus_out,
                    (unsigned long long)r.stats.fallback_fixes);
        DualOptions keep;
        keep.preserve_topology = true;
        DualResult k = build_dual(m, library_clustering(m, n), keep);
        expect_promise(k.mesh, n, what + " preserve", 1, 1);
        EXPECT_EQ(k.stats.handles_closed, 0u);
        EXPECT_EQ(k.stats.handles_cut, 0u);
    }
}

TEST(Manifold, PreserveTopologyOnToriAndDoubleTori) {
    DualOptions keep;
    keep.preserve_topology = true;
    Mesh t = make_torus(20000, 0.35, 0.5, 5);
    Mesh d = make_double_torus(20000);
    for (uint32_t n : {10u, 20u, 50u, 100u}) {
        expect_promise(build_dual(t, library_clustering(t, n), keep).mesh, n, "torus N " + std::to_string(n),
                       1, 1);
        expect_promise(build_dual(d, library_clustering(d, n), keep).mesh, n,
                       "2-torus N " + std::to_string(n), 2, 1);
    }
}

TEST(Manifold, PreserveTopologyNamesTheSmallestN) {
    DualOptions keep;
    keep.preserve_topology = true;
    Mesh t = make_torus(5000);
    try {
        build_dual(t, bfs_clustering(t, 5, 1), keep);
        FAIL() << "a torus with 5 vertices was accepted";
    } catch (const JobError& e) {
        EXPECT_NE(std::string(e.what()).find("smallest N that works is 7"), std::string::npos) << e.what();
    }
    Mesh d = make_double_torus(20000);
    EXPECT_THROW(build_dual(d, bfs_clustering(d, 9, 1), keep), JobError);
    // The named N does work: the minimal triangulations (7 vertices for a torus, 10 for genus 2) are reached.
    expect_promise(build_dual(t, bfs_clustering(t, 7, 1), keep).mesh, 7, "torus N 7", 1, 1, false);
    expect_promise(build_dual(d, bfs_clustering(d, 10, 1), keep).mesh, 10, "2-torus N 10", 2, 1, false);
}

TEST(Manifold, ContractionReachesExactlyTheTarget) {
    // The construction behind the fallback, alone: every label reached and the topology kept.
    Mesh m = make_double_torus(20000);
    Adjacency adj = build_adjacency(m);
    for (uint32_t n : {12u, 40u, 200u}) {
        Clustering c = bfs_clustering(m, n, n, ItemKind::vertices);
        std::vector<double> w(adj.num_vertices, 1.0);
        ContractResult r = contract_labels(m, adj, c.cluster_of_item, n, w, n);
        ASSERT_FALSE(r.stalled);
        ASSERT_EQ(r.num_vertices, n);
        Mesh out = r.mesh;
        out.positions.assign(3 * n, 0.0f);
        Topology t = check_topology(out);
        EXPECT_TRUE(t.manifold && t.closed && t.oriented) << n;
        EXPECT_EQ(t.genus, 2) << n;
        EXPECT_EQ(t.unreferenced_vertices, 0u) << n;
        EXPECT_EQ(dualtest::duplicates_by_index(out), 0u) << n;
    }
}

TEST(Manifold, ContractionKeepsBoundaryLoops) {
    // An open grid and an annulus (grid with a hole): every loop stays one loop, vertices stay on it.
    Mesh grid = make_grid(40, 40);
    Mesh annulus;
    annulus.positions = grid.positions;
    for (std::size_t t = 0; t < grid.num_triangles(); ++t) {
        float cx = 0, cy = 0;
        for (int k = 0; k < 3; ++k) {
            cx += grid.positions[3 * grid.triangles[3 * t + k]] / 3;
            cy += grid.positions[3 * grid.triangles[3 * t + k] + 1] / 3;
        }
        if (std::fabs(cx - 0.5f) < 0.2f && std::fabs(cy - 0.5f) < 0.2f) continue;
        annulus.triangles.insert(annulus.triangles.end(), &grid.triangles[3 * t], &grid.triangles[3 * t + 3]);
    }
    annulus = cleaned(annulus);
    for (const Mesh* m : {&grid, &annulus}) {
        Adjacency adj = build_adjacency(*m);
        const uint64_t loops = check_topology(*m).boundary_loops;
        for (uint32_t n : {12u, 30u, 100u}) {
            Clustering c = bfs_clustering(*m, n, n, ItemKind::vertices);
            std::vector<double> w(adj.num_vertices, 1.0);
            ContractResult r = contract_labels(*m, adj, c.cluster_of_item, n, w, n);
            ASSERT_EQ(r.num_vertices, n);
            Mesh out = r.mesh;
            out.positions.assign(3 * n, 0.0f);
            Topology t = check_topology(out);
            EXPECT_TRUE(t.manifold && t.oriented) << n;
            EXPECT_EQ(t.boundary_loops, loops) << n;
            EXPECT_EQ(t.unreferenced_vertices, 0u) << n;
            EXPECT_EQ(dualtest::duplicates_by_index(out), 0u) << n;
        }
    }
}

TEST(Manifold, ViolationsAreFoundAndCounted) {
    // A rough clustering of a thin torus at small N always has closed-ball violations.
    Mesh m = make_torus(20000, 0.12, 0.5, 3);
    Adjacency adj = build_adjacency(m);
    Clustering c = bfs_clustering(m, 10, 3);
    std::vector<uint8_t> bad;
    std::vector<uint32_t> where;
    ViolationCounts v = find_violations(m, adj, c.cluster_of_item, 10, true, &bad, &where);
    EXPECT_GT(v.total(), 0u);
    EXPECT_FALSE(where.empty());
    DualResult r = build_dual(m, c);
    // The pipeline counts the clusters at a violation or at a defect of the dual (at most all of them).
    EXPECT_GT(r.stats.violations_found, 0u);
    EXPECT_LE(r.stats.violations_found, 10u);
    expect_promise(r.mesh, 10, "thin torus 10");
}

// ---- local repair (dissolve where the closed ball property fails, merge back under the link condition)

TEST(LocalRepair, ThinToriConvergeWhereTheRepairRoundsDiverged) {
    // A torus of minor radius 0.05 at N <= 100: most clusters wrap around the tube (annuli). The earlier
    // repair (split into sectors, move corners, 10 rounds) diverged on every one of these and fell back to
    // contracting the whole input; the local repair converges in one or two rounds.
    Mesh m = make_torus(40000, 0.05, 0.5, 2);
    for (uint32_t n : {10u, 20u, 50u, 100u}) {
        for (bool keep : {false, true}) {
            std::string what = "torus r 0.05 N " + std::to_string(n) + (keep ? " preserve" : "");
            DualOptions o;
            o.preserve_topology = keep;
            DualResult r = build_dual(m, library_clustering(m, n), o);
            // At N = 10 the closest-vertex placement cannot embed the thin torus (signed volume off).
            expect_promise(r.mesh, n, what, 1, 1, n >= 20);
            EXPECT_GT(r.stats.violations_found, 0u) << what;
            EXPECT_EQ(r.stats.local_fixes, 1u) << what;
            EXPECT_EQ(r.stats.fallback_fixes, 0u) << what;
            EXPECT_LE(r.stats.repair_rounds, 3u) << what;
        }
    }
}

TEST(LocalRepair, TheClusteringThatGoesWithTheMeshHasNConnectedClusters) {
    Mesh m = make_torus(40000, 0.05, 0.5, 2);
    Adjacency adj = build_adjacency(m);
    for (uint32_t n : {20u, 100u}) {
        DualResult r = build_dual(m, library_clustering(m, n));
        ASSERT_EQ(r.stats.fallback_fixes, 0u);
        const auto& label = r.cluster_of_item;
        ASSERT_EQ(label.size(), m.num_triangles());
        // Every cluster non-empty and connected (over triangle neighbours): merges only join clusters
        // that share an input edge.
        std::vector<uint32_t> seen(n, 0), pieces(n, 0), stack;
        std::vector<uint8_t> done(m.num_triangles(), 0);
        for (uint32_t s = 0; s < m.num_triangles(); ++s) {
            ASSERT_LT(label[s], n);
            if (done[s]) continue;
            ++pieces[label[s]];
            stack.assign(1, s);
            done[s] = 1;
            while (!stack.empty()) {
                uint32_t t = stack.back();
                stack.pop_back();
                for (uint32_t i = 0; i < 3; ++i) {
                    uint32_t u = adj.tri_neighbors[3 * t + i];
                    if (u != kInvalid && !done[u] && label[u] == label[s]) done[u] = 1, stack.push_back(u);
                }
            }
        }
        for (uint32_t c = 0; c < n; ++c) EXPECT_EQ(pieces[c], 1u) << "cluster " << c << " N " << n;
    }
}

TEST(LocalRepair, OnlyTheBadPlacesAreTouched) {
    // A sphere with a tiny handle at N = 300: a few clusters around the handle fail; the rest of the
    // clustering, and its dual, stay as they were.
    Mesh m = sphere_with_tiny_handle();
    Clustering c = library_clustering(m, 300);
    DualResult r = build_dual(m, c);
    expect_promise(r.mesh, 300, "tiny handle N 300", -1, 1);
    ASSERT_EQ(r.stats.local_fixes, 1u);
    EXPECT_GT(r.stats.clusters_dissolved, 0u);
    EXPECT_LT(r.stats.clusters_dissolved, 30u);
    uint64_t changed = 0;
    for (std::size_t t = 0; t < m.num_triangles(); ++t) changed += r.cluster_of_item[t] != c.cluster_of_item[t];
    EXPECT_EQ(changed, r.stats.cells_moved);
    EXPECT_LT(changed, m.num_triangles() / 10);
}

TEST(LocalRepair, SameResultAtAnyThreadCount) {
    Mesh m = sphere_with_tiny_handle();
    Clustering c = library_clustering(m, 300);
    DualResult one, two;
    tbb::task_arena(1).execute([&] { one = build_dual(m, c); });
    tbb::task_arena(2).execute([&] { two = build_dual(m, c); });
    EXPECT_EQ(one.mesh.triangles, two.mesh.triangles);
    EXPECT_EQ(one.mesh.positions, two.mesh.positions);
    EXPECT_EQ(one.cluster_of_item, two.cluster_of_item);
    EXPECT_EQ(one.stats.local_fixes, 1u);
}

TEST(LocalRepair, MergingUnderTheLinkConditionKeepsTheTopology) {
    // merge_dual alone, on a genus-2 surface standing for a dual: labels [0, 40) are "sound clusters",
    // the rest atoms; pairs from the surface's own edges. It reaches exactly 40 vertices, manifold, genus 2.
    Mesh d = make_double_torus(4000);
    const uint32_t nv = static_cast<uint32_t>(d.num_vertices()), target = 40;
    // Sound labels spread over the surface (every nv / target-th vertex), atoms between them.
    std::vector<uint32_t> id(nv);
    uint32_t next_sound = 0, next_atom = target;
    for (uint32_t v = 0; v < nv; ++v)
        id[v] = v % (nv / target) == 0 && next_sound < target ? next_sound++ : next_atom++;
    ASSERT_EQ(next_sound, target);
    for (auto& x : d.triangles) x = id[x];
    std::vector<uint64_t> pairs;
    for (std::size_t t = 0; t < d.num_triangles(); ++t)
        for (uint32_t i = 0; i < 3; ++i) {
            uint32_t a = d.triangles[3 * t + i], b = d.triangles[3 * t + (i + 1) % 3];
            if (a >= target || b >= target) pairs.push_back(uint64_t(std::min(a, b)) << 32 | std::max(a, b));
        }
    std::sort(pairs.begin(), pairs.end());
    pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
    std::vector<double> w(nv, 1.0);
    DualMerge r = merge_dual(d.triangles, nv, target, w, pairs);
    ASSERT_TRUE(r.ok);
    Mesh out;
    out.triangles = r.triangles;
    out.positions.assign(3 * target, 0.0f);
    Topology t = check_topology(out);
    EXPECT_TRUE(t.manifold && t.closed && t.oriented);
    EXPECT_EQ(t.genus, 2);
    EXPECT_EQ(t.unreferenced_vertices, 0u);
    EXPECT_EQ(dualtest::duplicates_by_index(out), 0u);
    for (uint32_t v = 0; v < target; ++v) EXPECT_EQ(r.final_of[v], v) << "a sound label was renumbered";
}

namespace {

// A torus as a U x 3 grid: each ring u (vertices 3u, 3u + 1, 3u + 2) is a meridian of three vertices,
// a non-facial cycle that no link-condition collapse can remove (the thin tube of a tiny handle).
std::vector<uint32_t> thin_torus(uint32_t U) {
    std::vector<uint32_t> t;
    auto id = [&](uint32_t u, uint32_t v) { return 3 * (u % U) + v % 3; };
    for (uint32_t u = 0; u < U; ++u)
        for (uint32_t v = 0; v < 3; ++v) {
            t.insert(t.end(), {id(u, v), id(u + 1, v), id(u + 1, v + 1)});
            t.insert(t.end(), {id(u, v), id(u + 1, v + 1), id(u, v + 1)});
        }
    return t;
}

// A sphere with a short tube of `rings` - 1 rings of three vertices between two nearby triangles
// (removed): a small handle. Tube vertices are numbered after the sphere's.
std::vector<uint32_t> sphere_with_small_handle(uint32_t rings, uint32_t& nv, uint32_t& sphere_nv) {
    Mesh s = make_sphere(2000, 0.3, 3);
    sphere_nv = nv = static_cast<uint32_t>(s.num_vertices());
    const auto& T = s.triangles;
    auto centroid = [&](std::size_t t, int k) {
        return (s.positions[3 * T[3 * t] + k] + s.positions[3 * T[3 * t + 1] + k] + s.positions[3 * T[3 * t + 2] + k]) / 3;
    };
    std::size_t t1 = 0;
    double best = 1e30;
    for (std::size_t t = 1; t < s.num_triangles(); ++t) {
        bool shares = false;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) shares |= T[3 * t + i] == T[j];
        double d = 0;
        for (int k = 0; k < 3; ++k) d += (centroid(t, k) - centroid(0, k)) * (centroid(t, k) - centroid(0, k));
        if (!shares && d < best) best = d, t1 = t;
    }
    std::vector<std::array<uint32_t, 3>> ring(rings + 1);
    ring[0] = {T[0], T[1], T[2]};  // the tube's triangles traverse the rims against the sphere's
    ring[rings] = {T[3 * t1], T[3 * t1 + 2], T[3 * t1 + 1]};
    for (uint32_t r = 1; r < rings; ++r) ring[r] = {nv, nv + 1, nv + 2}, nv += 3;
    std::vector<uint32_t> out;
    for (std::size_t t = 1; t < s.num_triangles(); ++t)
        if (t != t1) out.insert(out.end(), &T[3 * t], &T[3 * t + 3]);
    for (uint32_t r = 0; r < rings; ++r)
        for (uint32_t v = 0; v < 3; ++v) {
            const auto& X = ring[r];
            const auto& Y = ring[r + 1];
            out.insert(out.end(), {X[v], Y[(v + 1) % 3], Y[v]});
            out.insert(out.end(), {X[v], X[(v + 1) % 3], Y[(v + 1) % 3]});
        }
    return out;
}

std::vector<uint64_t> edge_pairs(const std::vector<uint32_t>& d) {
    std::vector<uint64_t> pairs;
    for (std::size_t i = 0; i < d.size(); i += 3)
        for (uint32_t k = 0; k < 3; ++k) {
            const uint32_t a = d[i + k], b = d[i + (k + 1) % 3];
            pairs.push_back(uint64_t(std::min(a, b)) << 32 | std::max(a, b));
        }
    std::sort(pairs.begin(), pairs.end());
    pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
    return pairs;
}

Topology topology_of(const std::vector<uint32_t>& tris, uint32_t nv) {
    Mesh m;
    m.triangles = tris;
    m.positions.assign(3 * std::size_t(nv), 0.0f);
    return check_topology(m);
}

}  // namespace

TEST(LocalRepair, MergingClosesHandlesLighterThanACluster) {
    // Every label an atom; a sphere (weight 1 a vertex) with a short thin tube (weight 0.001 a vertex)
    // merged to 20 vertices: the tube's three-vertex rings block every link-condition collapse across
    // them, so without close_handles the tube survives (genus 1) as tiny clusters; with it, one cut
    // closes the handle (a sphere, exactly 20 vertices, every label in a cluster).
    uint32_t nv = 0, sphere_nv = 0;
    const std::vector<uint32_t> d = sphere_with_small_handle(4, nv, sphere_nv);
    {
        const Topology t = topology_of(d, nv);
        ASSERT_TRUE(t.manifold && t.closed && t.oriented);
        ASSERT_EQ(t.genus, 1);
    }
    std::vector<double> w(nv, 1.0);
    for (uint32_t v = sphere_nv; v < nv; ++v) w[v] = 0.001;
    const std::vector<uint64_t> pairs = edge_pairs(d);
    const DualMerge closed = merge_dual(d, nv, 20, w, pairs, true);
    ASSERT_TRUE(closed.ok);
    EXPECT_EQ(closed.cuts, 1u);  // after the first cut every other ring separates: refused
    Topology t = topology_of(closed.triangles, 20);
    EXPECT_TRUE(t.manifold && t.closed && t.oriented);
    EXPECT_EQ(t.genus, 0);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.unreferenced_vertices, 0u);
    EXPECT_EQ(dualtest::duplicates_by_index([&] {
                  Mesh m;
                  m.triangles = closed.triangles;
                  m.positions.assign(60, 0.0f);
                  return m;
              }()),
              0u);
    for (uint32_t l = 0; l < nv; ++l) EXPECT_LT(closed.final_of[l], 20u);
    // Without close_handles (topology kept) it stays a torus.
    const DualMerge kept = merge_dual(d, nv, 20, w, pairs, false);
    ASSERT_TRUE(kept.ok);
    EXPECT_EQ(kept.cuts, 0u);
    EXPECT_EQ(topology_of(kept.triangles, 20).genus, 1);
}

TEST(LocalRepair, MergingKeepsAThinRingAndHeavyHandles) {
    // A torus whose whole tube is three vertices around (a thin ring): its meridians are light, but the
    // way around is the whole surface, not a small handle; kept at 10 vertices. The small handle above,
    // made as heavy as the sphere (meridian 3 > a mean cluster of 1000 / 400), is kept too.
    const uint32_t U = 30;
    const std::vector<uint32_t> d = thin_torus(U);
    ASSERT_EQ(topology_of(d, 3 * U).genus, 1);
    const DualMerge ring = merge_dual(d, 3 * U, 10, std::vector<double>(3 * U, 1.0), edge_pairs(d), true);
    ASSERT_TRUE(ring.ok);
    EXPECT_EQ(ring.cuts, 0u);
    EXPECT_EQ(topology_of(ring.triangles, 10).genus, 1);
    uint32_t nv = 0, sphere_nv = 0;
    const std::vector<uint32_t> h = sphere_with_small_handle(4, nv, sphere_nv);
    const uint32_t target = sphere_nv * 2 / 5;
    const DualMerge heavy = merge_dual(h, nv, target, std::vector<double>(nv, 1.0), edge_pairs(h), true);
    ASSERT_TRUE(heavy.ok);
    EXPECT_EQ(heavy.cuts, 0u);
    EXPECT_EQ(topology_of(heavy.triangles, target).genus, 1);
}

// ---- shared real meshes -------------------------------------------------------------------------

namespace {

struct SharedCase {
    const char* name;
    int64_t genus;  // for preserve_topology; -1: not tested
};

bool shared_available() {
    return std::filesystem::exists(MESHCVD_SHARED_DIR "/meshes/MANIFEST.md");
}

Mesh read_shared(const std::string& name) {
    return cleaned(read_mesh(std::string(MESHCVD_SHARED_DIR "/meshes/") + name + ".ply"));
}

}  // namespace

TEST(SharedMeshes, ClosedManifoldMeshesKeepThePromise) {
    if (!shared_available()) GTEST_SKIP() << "no shared meshes at " MESHCVD_SHARED_DIR;
    const char* names[] = {
        "igea",           "amo",        "nefertiti",  "horse",       "armadillo_43k", "bunny_pmp_closed",
        "elephant_pmp",   "bumpy_cube", "rocker_arm", "cheburashka", "fandisk_hoppe", "homer",
        "max_planck_dec", "fertility",  "spot"};
    uint32_t fallbacks = 0, runs = 0;
    for (const char* name : names) {
        Mesh m = read_shared(name);
        std::vector<uint32_t> ns = {300, 2000};
        if (m.num_triangles() >= 30000 && m.num_triangles() < 45000) ns.push_back(10000);  // test time
        for (uint32_t n : ns) {
            if (n * 3 > m.num_triangles()) continue;
            DualResult r = build_dual(m, library_clustering(m, n));
            expect_promise(r.mesh, n, std::string(name) + " N " + std::to_string(n), -1,
                           check_topology(m).components);
            fallbacks += r.stats.fallback_fixes ? 1 : 0;
            ++runs;
        }
    }
    RecordProperty("fallbacks", std::to_string(fallbacks) + " of " + std::to_string(runs));
    std::printf("[ info ] fallback needed in %u of %u shared-mesh runs\n", fallbacks, runs);
}

TEST(SharedMeshes, PreserveTopologyKeepsTheGenus) {
    if (!shared_available()) GTEST_SKIP() << "no shared meshes at " MESHCVD_SHARED_DIR;
    const SharedCase cases[] = {{"fertility", 4}, {"rocker_arm", 1}, {"elephant_pmp", 3}};
    DualOptions keep;
    keep.preserve_topology = true;
    for (const SharedCase& c : cases) {
        Mesh m = read_shared(c.name);
        ASSERT_EQ(check_topology(m).genus, c.genus) << c.name;
        for (uint32_t n : {300u, 2000u}) {
            DualResult r = build_dual(m, library_clustering(m, n), keep);
            expect_promise(r.mesh, n, std::string(c.name) + " preserve N " + std::to_string(n), c.genus, 1);
        }
    }
}

// ---- boundary loops and pieces the star check cannot see ---------------------------------------

namespace {

/// The unit grid with small holes punched at the given centres (the stars of the grid vertices within
/// `r` of a centre: a convex block, so each hole's boundary is one simple loop), vertices compacted: one
/// boundary loop per hole plus the outer one.
// The triangles t of g with keep(t), and the vertices they use (numbered in order of first use).
template <class Keep>
Mesh sub_mesh(const Mesh& g, Keep keep) {
    Mesh m;
    std::vector<uint32_t> id(g.num_vertices(), kInvalid);
    for (std::size_t t = 0; t < g.num_triangles(); ++t) {
        if (!keep(t)) continue;
        for (int k = 0; k < 3; ++k) {
            uint32_t& v = id[g.triangles[3 * t + k]];
            if (v == kInvalid) {
                v = static_cast<uint32_t>(m.positions.size() / 3);
                m.positions.insert(m.positions.end(), &g.positions[3 * g.triangles[3 * t + k]],
                                   &g.positions[3 * g.triangles[3 * t + k]] + 3);
            }
            m.triangles.push_back(v);
        }
    }
    return m;
}

Mesh grid_with_holes(uint32_t res, const std::vector<std::array<float, 2>>& centres, float r) {
    const Mesh g = make_grid(res, res);
    return sub_mesh(g, [&](std::size_t t) {
        for (int k = 0; k < 3; ++k) {
            const float x = g.positions[3 * g.triangles[3 * t + k]], y = g.positions[3 * g.triangles[3 * t + k] + 1];
            for (const auto& c : centres)
                if (std::hypot(x - c[0], y - c[1]) < r) return false;
        }
        return true;
    });
}

}  // namespace

TEST(LocalRepair, AHoleInsideOneClusterStaysAHole) {
    // Nine small holes (a few input edges across), far smaller than the clusters at N = 40: each lies
    // inside one cluster or between two, and the dual closes it without a defect a star could show
    // (a loop met by fewer than three clusters). The local repair finds them by walking the input's
    // loops; the whole-input contraction used to be needed.
    std::vector<std::array<float, 2>> centres;
    for (float x : {0.25f, 0.5f, 0.75f})
        for (float y : {0.25f, 0.5f, 0.75f}) centres.push_back({x + 0.013f, y - 0.011f});
    Mesh m = grid_with_holes(90, centres, 0.015f);
    Topology in = check_topology(m);
    ASSERT_EQ(in.boundary_loops, 10u);
    ASSERT_TRUE(in.manifold && in.oriented);
    uint32_t repaired = 0;
    for (uint32_t n : {40u, 60u}) {
        for (uint64_t seed : {0u, 1u, 2u}) {
            std::string what = "grid with holes N " + std::to_string(n) + " seed " + std::to_string(seed);
            DualResult r = build_dual(m, library_clustering(m, n, seed));
            Topology t = check_topology(r.mesh);
            EXPECT_EQ(r.mesh.num_vertices(), n) << what;
            EXPECT_TRUE(t.manifold && t.oriented) << what;
            EXPECT_EQ(t.boundary_loops, 10u) << what;
            EXPECT_EQ(t.components, 1u) << what;
            EXPECT_EQ(r.stats.fallback_fixes, 0u) << what;
            repaired += r.stats.local_fixes ? 1 : 0;
        }
    }
    EXPECT_GT(repaired, 0u) << "no run needed the repair: the fixture does not test it";
}

namespace {

/// A 60 x 60 grid with three rectangular holes and strips of the input one cell wide (every triangle on
/// them has its three corners on the boundary): between holes A and B, and between hole C and the
/// rim on two sides.
Mesh grid_with_strips() {
    const uint32_t res = 60;
    const Mesh g = make_grid(res, res);
    auto removed = [](uint32_t i, uint32_t j) {
        const bool a = i >= 15 && i < 24 && j >= 15 && j < 45;
        const bool b = i >= 25 && i < 34 && j >= 15 && j < 45;
        const bool c = i >= 38 && i < 59 && j >= 48 && j < 59;
        return a || b || c;
    };
    return sub_mesh(g, [&](std::size_t t) {
        const uint32_t cell = static_cast<uint32_t>(t / 2);  // make_grid: two triangles per cell, row by row
        return !removed(cell % res, cell / res);
    });
}

}  // namespace

TEST(LocalRepair, StripsOneTriangleWideAreRepairedLocally) {
    // With the cap of a loop as the apex of every boundary fan, a strip one triangle wide (no interior
    // vertex) had no dual edge across it, and every cluster on it met the loops twice: the local repair
    // gave up after its rounds and the whole-input contraction ran (fallback_fixes 1, at every N and
    // seed here). Under the boundary fan rule (paper_rule_at_boundary) the paper's fans at the strip's
    // vertices join its two sides, and the repair succeeds locally with the promise kept.
    Mesh m = grid_with_strips();
    Topology in = check_topology(m);
    ASSERT_TRUE(in.manifold && in.oriented);
    ASSERT_EQ(in.boundary_loops, 4u);
    ASSERT_EQ(in.components, 1u);
    uint32_t repaired = 0;
    for (uint32_t n : {40u, 80u, 160u}) {
        for (uint64_t seed : {0u, 1u}) {
            const std::string what = "grid with strips N " + std::to_string(n) + " seed " + std::to_string(seed);
            SCOPED_TRACE(what);
            DualResult r = build_dual(m, library_clustering(m, n, seed));
            Topology t = check_topology(r.mesh);
            EXPECT_EQ(r.stats.fallback_fixes, 0u);
            EXPECT_EQ(r.mesh.num_vertices(), n);
            EXPECT_EQ(t.unreferenced_vertices, 0u);
            EXPECT_TRUE(t.manifold);
            EXPECT_TRUE(t.oriented);
            EXPECT_EQ(t.nonmanifold_edges, 0u);
            EXPECT_EQ(t.nonmanifold_vertices, 0u);
            EXPECT_EQ(t.inconsistent_edges, 0u);
            EXPECT_EQ(dualtest::duplicates_by_index(r.mesh), 0u);
            EXPECT_EQ(t.boundary_loops, 4u);
            EXPECT_EQ(t.components, 1u);
            EXPECT_EQ(t.euler, in.euler);
            for (std::size_t i = 0; i < r.mesh.num_triangles(); ++i) {
                const uint32_t a = r.mesh.triangles[3 * i], b = r.mesh.triangles[3 * i + 1], c = r.mesh.triangles[3 * i + 2];
                ASSERT_TRUE(a != b && b != c && a != c) << "triangle " << i << " repeats a vertex";
            }
            // Counter-clockwise seen from +z, like the input.
            EXPECT_GT(dualtest::signed_area_z(r.mesh), 0.0);
            // The clustering that goes with it: n non-empty clusters.
            std::vector<uint32_t> count(n, 0);
            for (uint32_t c : r.cluster_of_item) {
                ASSERT_LT(c, n);
                ++count[c];
            }
            for (uint32_t c = 0; c < n; ++c) EXPECT_GT(count[c], 0u) << "cluster " << c;
            repaired += r.stats.local_fixes ? 1 : 0;
        }
    }
    EXPECT_GT(repaired, 0u) << "no run needed the repair: the fixture does not test it";
}

TEST(Dual, WithoutPlacementTheMeshAndClusteringAreTheSame) {
    // place_vertices = false (the pipeline places the vertices itself) changes nothing but the positions,
    // here and where the local repair runs.
    for (const Mesh& m : {make_torus(40000, 0.05, 0.5, 2), sphere_with_tiny_handle()}) {
        Clustering c = library_clustering(m, 100);
        DualOptions o;
        o.place_vertices = false;
        DualResult a = build_dual(m, c), b = build_dual(m, c, o);
        EXPECT_EQ(a.mesh.triangles, b.mesh.triangles);
        EXPECT_EQ(a.cluster_of_item, b.cluster_of_item);
        EXPECT_EQ(b.mesh.positions, std::vector<float>(3 * 100, 0.0f));
        EXPECT_EQ(a.stats.local_fixes, b.stats.local_fixes);
    }
}
