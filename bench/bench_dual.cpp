// Cost of the coarse-mesh stage (repair + dual + check + 6.1 placement) against the clustering it follows.
// Usage: bench_dual [triangles=1000000] [clusters=10000]
#include <chrono>
#include <cstdio>
#include <cstdlib>

#include "adjacency.hpp"
#include "dual_internal.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/generate.hpp"

using namespace meshcvd;
using Clock = std::chrono::steady_clock;

static double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

int main(int argc, char** argv) {
    const uint32_t nt = argc > 1 ? static_cast<uint32_t>(std::atoi(argv[1])) : 1000000;
    const uint32_t n = argc > 2 ? static_cast<uint32_t>(std::atoi(argv[2])) : 10000;
    Mesh m = make_torus(nt, 0.35, 0.5, 1);
    auto t = Clock::now();
    Adjacency adj = build_adjacency(m);
    const double s_adj = since(t);
    ClusterOptions co;
    co.num_clusters = n;
    t = Clock::now();
    Clustering c = cluster(m, co);
    const double s_cluster = since(t);
    double best = 1e300;
    DualResult r;
    for (int i = 0; i < 5; ++i) {
        t = Clock::now();
        r = build_dual(m, adj, c, DualOptions{});
        const double s = since(t);
        if (s < best) best = s;
    }
    std::printf("irregular torus %zu triangles -> %u: adjacency %.3f s, cluster %.3f s, build_dual (best of 5) %.3f s "
                "(repair %.3f, dual %.3f), violations %llu, fallback %llu\n",
                m.num_triangles(), n, s_adj, s_cluster, best, r.stats.seconds_repair, r.stats.seconds_dual,
                static_cast<unsigned long long>(r.stats.violations_found),
                static_cast<unsigned long long>(r.stats.fallback_fixes));
    return 0;
}
