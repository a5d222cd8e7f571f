// Clustering speed, stage by stage (plain driver, prints a table; the last column hashes the labels, so
// equal hashes mean the same clustering: the check that a speed change left the output alone).
// Usage: bench_cluster [--threads T] [--quick]   (quick: only the 1M torus)
//        bench_cluster --file IN.ply -n N [--threads T] [--repeat R] [--seed S] [--vertices] [--gradation G]
//                      (one mesh, as read: no clean-up)

#include <chrono>
#include <ctime>
#include <malloc.h>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "adjacency.hpp"
#include "clustering.hpp"
#include "meshcvd/cluster.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"
#include <fstream>
#include <sstream>
#include <stdexcept>

using namespace meshcvd;

namespace {

double cpu_now() {
    timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Minimal reader for the Dragon's layout only (binary LE, float xyz, uchar/int faces), so this bench
// does not depend on the io/ stage.
Mesh read_dragon(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw std::runtime_error("cannot open " + path);
    std::string line;
    size_t nv = 0, nf = 0;
    while (std::getline(f, line) && line != "end_header") {
        std::istringstream ss(line);
        std::string a, b;
        size_t c = 0;
        ss >> a >> b >> c;
        if (a == "element" && b == "vertex") nv = c;
        if (a == "element" && b == "face") nf = c;
    }
    Mesh m;
    m.positions.resize(3 * nv);
    f.read(reinterpret_cast<char*>(m.positions.data()), static_cast<std::streamsize>(12 * nv));
    m.triangles.resize(3 * nf);
    for (size_t t = 0; t < nf; ++t) {
        unsigned char k = 0;
        f.read(reinterpret_cast<char*>(&k), 1);
        if (k != 3) throw std::runtime_error("not a triangle mesh");
        int32_t v[3];
        f.read(reinterpret_cast<char*>(v), 12);
        for (int c = 0; c < 3; ++c) m.triangles[3 * t + c] = static_cast<uint32_t>(v[c]);
    }
    if (!f) throw std::runtime_error("truncated " + path);
    return m;
}

uint64_t g_seed = 0;

void run(const char* name, const Mesh& mesh, uint32_t n, int threads, ItemKind kind, double gradation,
         ClusterOptions::Init init) {
    ClusterOptions o;
    o.seed = g_seed;
    o.num_clusters = n;
    o.threads = threads;
    o.items = kind;
    o.gradation = gradation;
    o.init = init;
    double t0 = now(), c0 = cpu_now();
    Clustering c = cluster(mesh, o);
    double total = now() - t0, cpu = cpu_now() - c0;
    const ClusterStats& s = c.stats;
    // FNV-1a of the labels: equal hashes = the same clustering (for byte-identity checks of changes).
    uint64_t hash = 1469598103934665603ull;
    for (uint32_t l : c.cluster_of_item) hash = (hash ^ l) * 1099511628211ull;
    std::printf(
        "%-22s %8zu %7u %s %4.1f %-8s %6.3f %6.3f %6.3f %6.3f %6.3f %5u %9llu %3u %.10g %6.3f %6.3f %016llx\n", name,
        kind == ItemKind::triangles ? mesh.num_triangles() : mesh.num_vertices(), n,
        kind == ItemKind::triangles ? "tri" : "vtx", gradation,
        init == ClusterOptions::Init::spread_seeds     ? "spread"
        : init == ClusterOptions::Init::weighted_seeds ? "weighted"
                                                       : "random",
        s.seconds_adjacency, s.seconds_item_graph, s.seconds_init, s.seconds_minimize, s.seconds_connectivity,
        s.passes, static_cast<unsigned long long>(s.moves), s.connectivity_rounds, s.energy, total, cpu,
        static_cast<unsigned long long>(hash));
    std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
    int threads = 0;
    bool quick = false, sweep = false, sphere_only = false;
    const char* file = nullptr;
    uint32_t file_n = 10000;
    int repeat = 1;
    bool vertices = false;
    double gradation = 0;
    for (int a = 1; a < argc; ++a) {
        if (!std::strcmp(argv[a], "--heap")) {
            // Keep freed memory in the process (no munmap / re-zeroing between stages): what a
            // program running several stages can choose; the library does not.
            mallopt(M_MMAP_THRESHOLD, 1 << 30);
            mallopt(M_TRIM_THRESHOLD, 1 << 30);
        }
        if (!std::strcmp(argv[a], "--threads") && a + 1 < argc) threads = std::atoi(argv[++a]);
        if (!std::strcmp(argv[a], "--quick")) quick = true;
        if (!std::strcmp(argv[a], "--sweep")) sweep = true;
        if (!std::strcmp(argv[a], "--sphere")) sphere_only = true;
        if (!std::strcmp(argv[a], "--file") && a + 1 < argc) file = argv[++a];
        if (!std::strcmp(argv[a], "-n") && a + 1 < argc) file_n = static_cast<uint32_t>(std::atol(argv[++a]));
        if (!std::strcmp(argv[a], "--repeat") && a + 1 < argc) repeat = std::atoi(argv[++a]);
        if (!std::strcmp(argv[a], "--seed") && a + 1 < argc) g_seed = std::strtoull(argv[++a], nullptr, 10);
        if (!std::strcmp(argv[a], "--vertices")) vertices = true;
        if (!std::strcmp(argv[a], "--gradation") && a + 1 < argc) gradation = std::atof(argv[++a]);
    }
    std::printf("%-22s %8s %7s %s %4s %-8s %6s %6s %6s %6s %6s %5s %9s %3s %12s %6s %6s %16s\n", "input", "items",
                "N", "kind", "grad", "init", "adj", "graph", "init", "minim", "conn", "pass", "moves", "rnd",
                "energy", "total", "cpu", "labels");
    const auto S = ClusterOptions::Init::spread_seeds, W = ClusterOptions::Init::weighted_seeds,
               R = ClusterOptions::Init::random_seeds;
    const auto TRI = ItemKind::triangles;
    if (file) {
        const Mesh m = read_mesh(file);
        const char* base = std::strrchr(file, '/');
        for (int r = 0; r < repeat; ++r)
            run(base ? base + 1 : file, m, file_n, threads, vertices ? ItemKind::vertices : TRI, gradation, S);
        return 0;
    }
    if (sphere_only) {
        run("sphere 1M", make_sphere(1000000), 10000, threads, TRI, 0, S);
        return 0;
    }
    Mesh torus = make_torus(1000000);
    run("torus 1M", torus, 10000, threads, TRI, 0, S);
    if (quick) return 0;
    run("torus 1M", torus, 10000, threads, TRI, 0, W);
    run("torus 1M", torus, 10000, threads, TRI, 0, R);
    if (sweep) {
        run("torus 1M", torus, 1000, threads, TRI, 0, S);
        run("torus 1M", torus, 100000, threads, TRI, 0, S);
        run("torus 1M vertices", torus, 10000, threads, ItemKind::vertices, 0, S);
        run("torus 1M gradation", torus, 10000, threads, TRI, 1, S);
    }
    Mesh sphere = make_sphere(1000000);
    run("sphere 1M", sphere, 10000, threads, TRI, 0, S);
    run("sphere 1M", sphere, 10000, threads, TRI, 0, W);
    run("sphere 1M", sphere, 10000, threads, TRI, 0, R);
    const std::string dragon = MESHCVD_SHARED_DIR "/meshes/dragon_vrip.ply";
    try {
        double t0 = now();
        Mesh d;
        try {
            d = read_mesh(dragon);
        } catch (const std::exception&) {
            d = read_dragon(dragon);  // the io stage is not this bench's subject
        }
        std::printf("(dragon read in %.3f s)\n", now() - t0);
        run("dragon_vrip", d, 20000, threads, TRI, 0, S);
        run("dragon_vrip", d, 20000, threads, TRI, 0, W);
        run("dragon_vrip", d, 20000, threads, TRI, 0, R);
    } catch (const std::exception& e) {
        std::printf("dragon skipped: %s\n", e.what());
    }
    return 0;
}
