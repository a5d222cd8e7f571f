// Cost of the coarse-mesh stage (repair + dual + check + 6.1 placement) against the clustering it follows.
// Usage: bench_dual [triangles=1000000] [clusters=10000]
//        bench_dual --mesh FILE N [--cache FILE] [--preserve] [--no-place] [--repeat K] [--threads T] [--out FILE]
// The second form cleans a real mesh (clean() only: no small-part dropping or hole filling, which the
// pipeline adds), clusters it with the default options (seed 0) or loads that clustering from the cache
// file (written when absent), and times build_dual on it. Speed work should read the instruction count
// (perf stat -e instructions:u) as well: the machine is shared.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

#include <tbb/task_arena.h>

#include "adjacency.hpp"
#include "clustering.hpp"
#include "dual_internal.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"

using namespace meshcvd;
using Clock = std::chrono::steady_clock;

static double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

static bool load_cache(const std::string& path, std::size_t items, uint32_t n, Clustering& c) {
    std::ifstream f(path, std::ios::binary);
    if (!f) return false;
    uint64_t head[2] = {0, 0};
    f.read(reinterpret_cast<char*>(head), sizeof head);
    if (!f || head[0] != items || head[1] != n) return false;
    c.items = ItemKind::triangles;
    c.num_clusters = n;
    c.cluster_of_item.resize(items);
    f.read(reinterpret_cast<char*>(c.cluster_of_item.data()), std::streamsize(items * sizeof(uint32_t)));
    return bool(f);
}

static void save_cache(const std::string& path, const Clustering& c) {
    std::ofstream f(path, std::ios::binary);
    uint64_t head[2] = {c.cluster_of_item.size(), c.num_clusters};
    f.write(reinterpret_cast<const char*>(head), sizeof head);
    f.write(reinterpret_cast<const char*>(c.cluster_of_item.data()),
            std::streamsize(c.cluster_of_item.size() * sizeof(uint32_t)));
}

static int mesh_mode(int argc, char** argv) {
    if (argc < 4) {
        std::fprintf(stderr, "usage: bench_dual --mesh FILE N [--cache FILE] [--preserve] [--no-place] [--repeat K] [--threads T] [--out FILE]\n");
        return 2;
    }
    const std::string file = argv[2];
    const uint32_t n = static_cast<uint32_t>(std::atoi(argv[3]));
    std::string cache, out;
    DualOptions opt;
    int repeat = 1, threads = 0;
    for (int i = 4; i < argc; ++i) {
        if (!std::strcmp(argv[i], "--cache") && i + 1 < argc) cache = argv[++i];
        else if (!std::strcmp(argv[i], "--preserve")) opt.preserve_topology = true;
        else if (!std::strcmp(argv[i], "--no-place")) opt.place_vertices = false;
        else if (!std::strcmp(argv[i], "--repeat") && i + 1 < argc) repeat = std::atoi(argv[++i]);
        else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
        else if (!std::strcmp(argv[i], "--out") && i + 1 < argc) out = argv[++i];
    }
    Mesh m = clean(read_mesh(file)).mesh;
    Adjacency adj = build_adjacency(m);
    Clustering c;
    if (cache.empty() || !load_cache(cache, m.num_triangles(), n, c)) {
        ClusterOptions co;
        co.num_clusters = n;
        co.threads = 2;
        c = cluster(m, adj, co);
        if (!cache.empty()) save_cache(cache, c);
    }
    double best = 1e300;
    DualResult r;
    for (int i = 0; i < repeat; ++i) {
        tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
        auto t = Clock::now();
        arena.execute([&] { r = build_dual(m, adj, c, opt); });
        best = std::min(best, since(t));
    }
    if (!out.empty()) write_mesh(out, r.mesh);  // for comparing outputs (md5sum)
    Topology t = check_topology(r.mesh);
    Quality q = measure_quality(r.mesh);
    const DualStats& s = r.stats;
    std::printf("%s -> %u: build_dual (best of %d) %.3f s (repair %.3f, dual %.3f), violations %llu, rounds %u, "
                "moved %llu, dissolved %llu, local %llu, fallback %llu, genus %lld -> %lld, components %llu -> %llu, manifold %d, "
                "min angle %.2f, <30 %.2f%%\n",
                file.c_str(), n, repeat, best, s.seconds_repair, s.seconds_dual,
                (unsigned long long)s.violations_found, s.repair_rounds, (unsigned long long)s.cells_moved,
                (unsigned long long)s.clusters_dissolved, (unsigned long long)s.local_fixes,
                (unsigned long long)s.fallback_fixes, (long long)s.genus_in, (long long)s.genus_out,
                (unsigned long long)s.components_in, (unsigned long long)s.components_out, int(t.manifold),
                q.min_angle_deg, q.pct_min_angle_below_30);
    return 0;
}

int main(int argc, char** argv) {
    if (argc > 1 && !std::strcmp(argv[1], "--mesh")) return mesh_mode(argc, argv);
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
