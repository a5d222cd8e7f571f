// The ACVD clustering (paper 5.1 to 5.5): exact N, connected clusters, monotone energy, determinism.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "adjacency.hpp"
#include "clustering.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"

using namespace meshcvd;

namespace {

// Number of connected pieces of each cluster in the item graph (0 for an empty cluster).
std::vector<uint32_t> pieces_per_cluster(const ItemGraph& g, const std::vector<uint32_t>& labels,
                                         uint32_t n) {
    std::vector<uint32_t> pieces(n, 0), stack;
    std::vector<uint8_t> seen(labels.size(), 0);
    for (uint32_t i = 0; i < labels.size(); ++i) {
        if (labels[i] == kInvalid || seen[i]) continue;
        const uint32_t k = labels[i];
        ++pieces[k];
        seen[i] = 1;
        stack.push_back(i);
        while (!stack.empty()) {
            uint32_t x = stack.back();
            stack.pop_back();
            for (uint32_t a = g.nbr_offsets[x]; a < g.nbr_offsets[x + 1]; ++a) {
                uint32_t y = g.nbrs[a];
                if (!seen[y] && labels[y] == k) {
                    seen[y] = 1;
                    stack.push_back(y);
                }
            }
        }
    }
    return pieces;
}

// Every cluster in [0, n) non-empty and in one piece; every label valid.
void expect_valid(const Mesh& mesh, const Clustering& c, uint32_t n) {
    Adjacency adj = build_adjacency(mesh);
    ItemGraph g = build_item_graph(mesh, adj, c.items, 0.0, 1);
    add_neighbour_lists(g);
    ASSERT_EQ(c.cluster_of_item.size(), g.num_items());
    for (uint32_t l : c.cluster_of_item) ASSERT_TRUE(l == kInvalid || l < n);
    std::vector<uint32_t> p = pieces_per_cluster(g, c.cluster_of_item, n);
    for (uint32_t k = 0; k < n; ++k) EXPECT_EQ(p[k], 1u) << "cluster " << k;
    EXPECT_EQ(c.num_clusters, n);
}

Mesh translated(Mesh m, double dx, double scale = 1.0) {
    for (size_t i = 0; i < m.positions.size(); ++i)
        m.positions[i] = static_cast<float>(m.positions[i] * scale + (i % 3 == 0 ? dx : 0.0));
    return m;
}

Mesh concat(const Mesh& a, const Mesh& b) {
    Mesh m = a;
    const uint32_t off = static_cast<uint32_t>(a.num_vertices());
    m.positions.insert(m.positions.end(), b.positions.begin(), b.positions.end());
    for (uint32_t v : b.triangles) m.triangles.push_back(v + off);
    return m;
}

}  // namespace

TEST(Clustering, RandomSquareExactNConnected) {
    Mesh m = make_random_square(4000, 7);
    for (uint32_t n : {1u, 10u, 150u}) {
        ClusterOptions o;
        o.num_clusters = n;
        Clustering c = cluster(m, o);
        expect_valid(m, c, n);
        EXPECT_GT(c.stats.energy, 0.0);
        EXPECT_EQ(c.stats.items_without_cluster, 0u);
    }
}

TEST(Clustering, SkewedSquareAndSphereAllInits) {
    Mesh sq = make_random_square(3000, 3, 2.0);
    Mesh sp = make_sphere(20000);
    for (auto init : {ClusterOptions::Init::spread_seeds, ClusterOptions::Init::weighted_seeds,
                      ClusterOptions::Init::random_seeds}) {
        ClusterOptions o;
        o.init = init;
        o.num_clusters = 80;
        expect_valid(sq, cluster(sq, o), 80);
        o.num_clusters = 300;
        expect_valid(sp, cluster(sp, o), 300);
    }
}

TEST(Clustering, EnergyNeverRisesAcrossAPass) {
    for (int which = 0; which < 2; ++which) {
        Mesh m = which == 0 ? make_random_square(3000, 11) : make_sphere(20000);
        Adjacency adj = build_adjacency(m);
        ItemGraph g = build_item_graph(m, adj, ItemKind::triangles, 0.0, 1);
        add_neighbour_lists(g);  // for pieces_per_cluster
        const uint32_t n = 100;
        // Seeds 0..n-1 at evenly spaced items, then the null cluster grows in (no pass yet).
        std::vector<uint32_t> labels(g.num_items(), kInvalid);
        for (uint32_t k = 0; k < n; ++k) labels[k * (g.num_items() / n)] = k;
        MinimizeOptions mo;
        mo.max_passes = 0;
        minimize(g, labels, n, mo);
        for (uint32_t l : labels) ASSERT_NE(l, kInvalid);
        double e = energy(g, labels, n);
        mo.max_passes = 1;
        uint64_t moved = 0;
        for (int pass = 0; pass < 40; ++pass) {
            MinimizeResult r = minimize(g, labels, n, mo);
            double e2 = energy(g, labels, n);
            EXPECT_LE(e2, e * (1 + 1e-12)) << "pass " << pass;
            e = e2;
            moved += r.moves;
        }
        EXPECT_GT(moved, 0u);
        std::vector<uint32_t> p = pieces_per_cluster(g, labels, n);
        for (uint32_t k = 0; k < n; ++k) EXPECT_EQ(p[k], 1u);
    }
}

// The null-cluster growth (5.4, max_passes = 0) is the unique fixpoint of
// key(y) = min over neighbours x of (float(dist(x) + |x y|), label(x)): checked against a plain
// label-correcting FIFO, on an irregular mesh where item order and distance order disagree.
TEST(Clustering, GrowthIsTheShortestPathFixpoint) {
    Mesh m = make_sphere(30000);
    Adjacency adj = build_adjacency(m);
    ItemGraph g = build_item_graph(m, adj, ItemKind::triangles, 0.0, 1);
    add_neighbour_lists(g);  // for the reference FIFO
    const uint32_t n = g.num_items(), k = 37;
    std::vector<uint32_t> labels(n, kInvalid);
    for (uint32_t c = 0; c < k; ++c) labels[(uint64_t(c) * 7919u * 131u) % n] = c;
    std::vector<uint32_t> ref = labels;
    std::vector<float> dist(n, std::numeric_limits<float>::infinity());
    std::vector<uint32_t> queue;
    std::vector<uint8_t> fixed(n, 0), queued(n, 0);
    for (uint32_t i = 0; i < n; ++i)
        if (ref[i] != kInvalid) {
            fixed[i] = 1;
            dist[i] = 0;
            queue.push_back(i);
        }
    for (size_t h = 0; h < queue.size(); ++h) {
        const uint32_t x = queue[h];
        queued[x] = 0;
        for (uint32_t a = g.nbr_offsets[x]; a < g.nbr_offsets[x + 1]; ++a) {
            const uint32_t y = g.nbrs[a];
            if (fixed[y]) continue;
            const float* p = g.point(x);
            const float* q = g.point(y);
            const double ex = double(p[0]) - q[0], ey = double(p[1]) - q[1], ez = double(p[2]) - q[2];
            const float d = static_cast<float>(double(dist[x]) + std::sqrt(ex * ex + ey * ey + ez * ez));
            if (d < dist[y] || (d == dist[y] && ref[x] < ref[y])) {
                dist[y] = d;
                ref[y] = ref[x];
                if (!queued[y]) {
                    queued[y] = 1;
                    queue.push_back(y);
                }
            }
        }
    }
    MinimizeOptions mo;
    mo.max_passes = 0;
    minimize(g, labels, k, mo);
    EXPECT_EQ(labels, ref);
    std::vector<uint32_t> p = pieces_per_cluster(g, labels, k);
    for (uint32_t c = 0; c < k; ++c) EXPECT_EQ(p[c], 1u);
}

TEST(Clustering, IdenticalForThreadCountsAndRuns) {
    Mesh m = make_torus(30000);
    ClusterOptions o;
    o.num_clusters = 400;
    o.seed = 5;
    o.threads = 1;
    Clustering a = cluster(m, o);
    o.threads = 2;
    Clustering b = cluster(m, o);
    Clustering c = cluster(m, o);
    EXPECT_EQ(a.cluster_of_item, b.cluster_of_item);
    EXPECT_EQ(b.cluster_of_item, c.cluster_of_item);
    EXPECT_EQ(a.stats.energy, b.stats.energy);
    o.gradation = 1.0;
    o.threads = 1;
    Clustering d = cluster(m, o);
    o.threads = 2;
    Clustering e = cluster(m, o);
    EXPECT_EQ(d.cluster_of_item, e.cluster_of_item);
    o.seed = 6;
    Clustering f = cluster(m, o);
    EXPECT_NE(e.cluster_of_item, f.cluster_of_item);  // the seed matters
}

// cluster() reports F and the unlabelled items from counts it makes on the way (sums made in parallel
// by label range, the connectivity check's counts): the same to the bit as counting afresh, at any
// thread count. An unreferenced vertex (no area, no neighbour) is an item that never gets a cluster.
TEST(Clustering, StatsMatchAFreshCount) {
    Mesh m = make_torus(120000);
    m.positions.insert(m.positions.end(), {5.f, 5.f, 5.f});
    for (ItemKind kind : {ItemKind::triangles, ItemKind::vertices}) {
        ClusterOptions o;
        o.items = kind;
        o.num_clusters = 700;
        double first_energy = -1;
        for (int threads : {1, 2, 3}) {
            o.threads = threads;
            const Clustering c = cluster(m, o);
            const Adjacency adj = build_adjacency(m);
            const ItemGraph g = build_item_graph(m, adj, kind, 0.0, 1);
            uint64_t unlabelled = 0;
            for (uint32_t l : c.cluster_of_item) unlabelled += l == kInvalid;
            EXPECT_EQ(c.stats.items_without_cluster, unlabelled);
            EXPECT_EQ(unlabelled, kind == ItemKind::vertices ? 1u : 0u);
            EXPECT_EQ(c.stats.energy, energy(g, c.cluster_of_item, o.num_clusters));
            if (first_energy < 0) first_energy = c.stats.energy;
            EXPECT_EQ(c.stats.energy, first_energy);
        }
    }
}

TEST(Clustering, VertexItems) {
    Mesh m = make_sphere(20000);
    ClusterOptions o;
    o.items = ItemKind::vertices;
    o.num_clusters = 250;
    Clustering c = cluster(m, o);
    EXPECT_EQ(c.items, ItemKind::vertices);
    EXPECT_EQ(c.cluster_of_item.size(), m.num_vertices());
    expect_valid(m, c, 250);
    o.threads = 1;
    EXPECT_EQ(cluster(m, o).cluster_of_item, c.cluster_of_item);
    // Open surface (fans with a boundary) too.
    Mesh sq = make_random_square(3000, 2);
    o.num_clusters = 60;
    expect_valid(sq, cluster(sq, o), 60);
}

TEST(Clustering, GradationPutsMoreClustersWhereCurvatureIsHigh) {
    // A thin-tube torus: principal curvature 1/r everywhere plus cos(v)/(R + r cos v) along the ring,
    // so the inner side (closer to the axis) is more curved than the outer side.
    Mesh m = make_torus(40000, 0.5, 0.0);
    auto inner_share = [&](double gradation) {
        ClusterOptions o;
        o.num_clusters = 300;
        o.gradation = gradation;
        Clustering c = cluster(m, o);
        std::vector<double> sx(300), sy(300), cnt(300);
        for (uint32_t t = 0; t < m.num_triangles(); ++t) {
            uint32_t k = c.cluster_of_item[t];
            for (int q = 0; q < 3; ++q) {
                sx[k] += m.positions[3 * m.triangles[3 * t + q]];
                sy[k] += m.positions[3 * m.triangles[3 * t + q] + 1];
            }
            cnt[k] += 3;
        }
        int inner = 0;
        for (int k = 0; k < 300; ++k) inner += std::hypot(sx[k] / cnt[k], sy[k] / cnt[k]) < 1.0;
        return inner / 300.0;
    };
    const double flat = inner_share(0.0), graded = inner_share(2.0);
    EXPECT_GT(graded, flat + 0.05) << flat << " " << graded;
}

TEST(Clustering, ComponentsGetClustersByArea) {
    // Two spheres, the second with radius 0.5: a quarter of the area, so 80 / 20 of 100 clusters.
    Mesh big = make_sphere(20000, 0.0);
    Mesh small = translated(make_sphere(20000, 0.0), 3.0, 0.5);
    Mesh m = concat(big, small);
    ClusterOptions o;
    o.num_clusters = 100;
    Clustering c = cluster(m, o);
    expect_valid(m, c, 100);
    EXPECT_EQ(c.stats.components, 2u);
    std::vector<uint8_t> in_small(100, 0), in_big(100, 0);
    const size_t nb = big.num_triangles();
    for (size_t t = 0; t < m.num_triangles(); ++t) (t < nb ? in_big : in_small)[c.cluster_of_item[t]] = 1;
    int nbig = 0, nsmall = 0;
    for (int k = 0; k < 100; ++k) {
        EXPECT_FALSE(in_big[k] && in_small[k]) << "cluster " << k << " spans both components";
        nbig += in_big[k];
        nsmall += in_small[k];
    }
    EXPECT_EQ(nbig, 80);
    EXPECT_EQ(nsmall, 20);

    // Fewer clusters than components: the smaller component gets none and says so.
    o.num_clusters = 1;
    Clustering d = cluster(m, o);
    EXPECT_EQ(d.stats.components_without_cluster, 1u);
    EXPECT_EQ(d.stats.items_without_cluster, small.num_triangles());
    for (size_t t = 0; t < m.num_triangles(); ++t) EXPECT_EQ(d.cluster_of_item[t], t < nb ? 0u : kInvalid);
}

TEST(Clustering, ImpossibleAndExtremeN) {
    Mesh m = make_random_square(200, 1);
    const uint32_t nf = static_cast<uint32_t>(m.num_triangles());
    ClusterOptions o;
    o.num_clusters = 0;
    EXPECT_THROW(cluster(m, o), JobError);
    o.num_clusters = nf + 1;
    EXPECT_THROW(cluster(m, o), JobError);
    o.num_clusters = nf;
    Clustering c = cluster(m, o);
    expect_valid(m, c, nf);
    std::vector<uint32_t> sorted = c.cluster_of_item;
    std::sort(sorted.begin(), sorted.end());
    for (uint32_t k = 0; k < nf; ++k) EXPECT_EQ(sorted[k], k);
    o.num_clusters = nf - 3;
    expect_valid(m, cluster(m, o), nf - 3);
    o.items = ItemKind::vertices;
    o.num_clusters = static_cast<uint32_t>(m.num_vertices());
    expect_valid(m, cluster(m, o), o.num_clusters);
}

TEST(Clustering, FrozenItemsNeverMoveAndSplitRepair) {
    Mesh m = make_sphere(8000);
    Adjacency adj = build_adjacency(m);
    ItemGraph g = build_item_graph(m, adj, ItemKind::triangles, 0.0, 2);
    add_neighbour_lists(g);
    ClusterOptions o;
    o.num_clusters = 40;
    std::vector<uint32_t> labels = cluster(m, o).cluster_of_item;
    // Freeze every other item and perturb the rest: frozen ones keep their cluster.
    std::vector<uint8_t> frozen(g.num_items(), 0);
    for (uint32_t i = 0; i < g.num_items(); i += 2) frozen[i] = 1;
    std::vector<uint32_t> before = labels;
    for (uint32_t i = 1; i < g.num_items(); i += 2)
        if (i % 7 == 1) labels[i] = kInvalid;
    MinimizeOptions mo;
    mo.frozen = &frozen;
    minimize(g, labels, 40, mo);
    for (uint32_t i = 0; i < g.num_items(); i += 2) ASSERT_EQ(labels[i], before[i]);
    for (uint32_t l : labels) ASSERT_NE(l, kInvalid);

    // A cluster cut in two: the larger piece keeps the label, the smaller goes to the null cluster.
    labels = before;
    uint32_t far = 0;  // an item of another cluster that is not adjacent to cluster 0
    for (uint32_t i = 0; i < g.num_items() && !far; ++i) {
        if (labels[i] == 0) continue;
        bool touches = false;
        for (uint32_t a = g.nbr_offsets[i]; a < g.nbr_offsets[i + 1]; ++a) touches |= labels[g.nbrs[a]] == 0;
        if (!touches) far = i;
    }
    const uint32_t owner = labels[far];
    labels[far] = 0;
    EXPECT_EQ(split_disconnected(g, labels, 40), 1u);
    EXPECT_EQ(labels[far], kInvalid);
    minimize(g, labels, 40, MinimizeOptions{});
    std::vector<uint32_t> p = pieces_per_cluster(g, labels, 40);
    for (uint32_t k = 0; k < 40; ++k) EXPECT_EQ(p[k], 1u);
    EXPECT_NE(labels[far], kInvalid);
    (void)owner;
}

// The local test for graphs without ring data (ItemGraph::local_search, the coarse graphs of the
// multilevel start) keeps clusters connected: checked on item graphs stripped of their rings, from
// rough starts (seeds packed in one corner, grown with no energy pass), triangles and vertices. The
// same starts minimized without the test do split some clusters, so the check has teeth.
TEST(Clustering, LocalSearchTestKeepsClustersConnected) {
    for (ItemKind kind : {ItemKind::triangles, ItemKind::vertices}) {
        Mesh m = make_random_square(6000, 4, 1.5);
        Adjacency adj = build_adjacency(m);
        ItemGraph g = build_item_graph(m, adj, kind, 0.0, 2);
        add_neighbour_lists(g);  // read by the local test once `across` is gone
        g.corners = g.across = nullptr;
        g.ring.clear();
        g.ring_offsets.clear();
        g.local_search = true;
        uint32_t split_without = 0;
        for (uint32_t n = 20; n <= 200; n += 20) {
            std::vector<uint32_t> start(g.num_items(), kInvalid);
            for (uint32_t k = 0; k < n; ++k) start[k] = k;
            MinimizeOptions mo;
            mo.max_passes = 0;
            minimize(g, start, n, mo);
            mo.max_passes = 1000;
            for (bool keep : {true, false}) {
                std::vector<uint32_t> labels = start;
                mo.keep_connected = keep;
                MinimizeResult r = minimize(g, labels, n, mo);
                EXPECT_GT(r.moves, 0u);
                std::vector<uint32_t> p = pieces_per_cluster(g, labels, n);
                for (uint32_t k = 0; k < n; ++k) {
                    if (keep) {
                        EXPECT_EQ(p[k], 1u) << "n " << n << " cluster " << k;
                    } else {
                        split_without += p[k] > 1;
                    }
                }
            }
        }
        EXPECT_GT(split_without, 0u);
    }
}

// The multilevel start (coarse graphs of aggregates) with many items per cluster: exact N, connected,
// identical at any thread count, for triangles and vertices.
TEST(Clustering, MultilevelStartExactNConnected) {
    Mesh m = make_torus(60000);
    for (ItemKind kind : {ItemKind::triangles, ItemKind::vertices}) {
        for (uint32_t n : {20u, 300u}) {
            ClusterOptions o;
            o.items = kind;
            o.num_clusters = n;
            o.threads = 1;
            Clustering a = cluster(m, o);
            expect_valid(m, a, n);
            o.threads = 2;
            EXPECT_EQ(cluster(m, o).cluster_of_item, a.cluster_of_item);
        }
    }
}

// A component with more clusters than aggregates (a few large triangles next to a finely meshed part):
// the multilevel start falls back to finer levels, down to the input graph, and stays exact and
// connected, with the component's share of N by area.
TEST(Clustering, FewLargeTrianglesTakeTheirShareOfClusters) {
    Mesh square = translated(make_random_square(60, 1), 5.0, 10.0);  // area 100, 60 triangles
    Mesh sphere = make_sphere(20000, 0.0);                             // area ~12.6
    Mesh m = concat(sphere, square);
    ClusterOptions o;
    o.num_clusters = 40;
    o.threads = 1;
    Clustering c = cluster(m, o);
    expect_valid(m, c, 40);
    std::vector<uint8_t> in_square(40, 0);
    for (size_t t = sphere.num_triangles(); t < m.num_triangles(); ++t) in_square[c.cluster_of_item[t]] = 1;
    int n_square = 0;
    for (uint8_t b : in_square) n_square += b;
    EXPECT_GE(n_square, 30);
    o.threads = 2;
    EXPECT_EQ(cluster(m, o).cluster_of_item, c.cluster_of_item);
}

// The input graph of triangle items keeps no CSR lists: minimize(), the growth, the aggregation and the
// connectivity checks read a triangle's neighbours from ItemGraph::across (kInvalid skipped, edge
// order), and num_links (the dormant lists' bound) counts them. add_neighbour_lists() must list the
// same triangles in the same order (the tests' reference searches read those lists): checked on an
// open square (boundary edges), a torus and a mesh with a non-manifold edge (three triangles on one
// edge).
TEST(Clustering, TriangleNeighboursAreTheTrianglesAcrossInEdgeOrder) {
    Mesh fan;
    fan.positions = {0, 0, 0, 1, 0, 0, 0.5f, 1, 0, 0.5f, -1, 0, 0.5f, 0, 1, 2, 1, 0};
    fan.triangles = {0, 1, 2, 1, 0, 3, 0, 1, 4, 1, 5, 2};  // edge 0-1 is shared by three triangles
    const std::vector<Mesh> meshes = {make_random_square(3000, 4, 1.5), make_torus(2000), fan};
    for (size_t q = 0; q < meshes.size(); ++q) {
        const Mesh& m = meshes[q];
        Adjacency adj = build_adjacency(m);
        ItemGraph g = build_item_graph(m, adj, ItemKind::triangles, 0.0, 2);
        ASSERT_NE(g.across, nullptr);
        EXPECT_TRUE(g.nbrs.empty());
        EXPECT_TRUE(g.nbr_offsets.empty());
        add_neighbour_lists(g);
        ASSERT_EQ(g.nbr_offsets.size(), size_t(g.num_items()) + 1);
        EXPECT_EQ(g.nbrs.size(), g.num_links);
        uint32_t invalid = 0;
        for (uint32_t t = 0; t < g.num_items(); ++t) {
            std::vector<uint32_t> from_across;
            for (int e = 0; e < 3; ++e) {
                if (g.across[3 * t + e] != kInvalid)
                    from_across.push_back(g.across[3 * t + e]);
                else
                    ++invalid;
            }
            const std::vector<uint32_t> csr(g.nbrs.begin() + g.nbr_offsets[t], g.nbrs.begin() + g.nbr_offsets[t + 1]);
            ASSERT_EQ(from_across, csr) << "triangle " << t;
        }
        EXPECT_EQ(g.num_links + invalid, 3ull * g.num_items());
        if (q == 0) {
            EXPECT_GT(invalid, 0u);  // the square's boundary edges
        }
        if (q == 2) {
            EXPECT_GE(invalid, 3u);  // the three triangles on the non-manifold edge, at least
        }
    }
}
