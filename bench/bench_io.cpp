// Write and read times of every mesh format on a ~1M-triangle generated torus (best of 3), plus
// reading the full-resolution dragon when the shared meshes are present, and the clean-up the
// pipeline runs next on both (detail::clean with the arrays handed over and the adjacency handed out,
// as coarsen() calls it: the torus takes the fast path unchanged, the Dragon welds 2100 vertices and
// drops 108 degenerate triangles on it).
// Usage: bench_io [num_triangles] [repeats] [threads]

#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <string>
#include <vector>

#include <tbb/global_control.h>

#include "adjacency.hpp"
#include "clean_detail.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"

using namespace meshcvd;

namespace {

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double cpu_now() {
    timespec t{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return double(t.tv_sec) + double(t.tv_nsec) * 1e-9;
}

double file_mb(const std::string& p) {
    struct stat st {};
    return ::stat(p.c_str(), &st) == 0 ? double(st.st_size) / 1e6 : 0.0;
}

struct Timing {
    double wall = 1e30, cpu = 1e30;  // best of n, seconds
};

template <typename F>
Timing best_of(int n, F&& f) {
    Timing best;
    for (int i = 0; i < n; ++i) {
        double t0 = now(), c0 = cpu_now();
        f();
        best.wall = std::min(best.wall, now() - t0);
        best.cpu = std::min(best.cpu, cpu_now() - c0);
    }
    return best;
}

volatile std::size_t g_sink;

// The pipeline's clean-up of `m` (a copy handed over each time, made outside the timing).
Timing time_clean(const Mesh& m, int reps) {
    Timing best;
    for (int i = 0; i < reps; ++i) {
        Mesh copy = m;
        Adjacency adj;
        Components comps;
        double t0 = now(), c0 = cpu_now();
        CleanResult r = detail::clean(copy, CleanOptions{}, &adj, &comps, true, &copy);
        best.wall = std::min(best.wall, now() - t0);
        best.cpu = std::min(best.cpu, cpu_now() - c0);
        g_sink = r.mesh.num_triangles() + adj.num_edges;
    }
    return best;
}

}  // namespace

int main(int argc, char** argv) {
    const uint32_t tris = argc > 1 ? uint32_t(std::atoi(argv[1])) : 1000000u;
    const int reps = argc > 2 ? std::atoi(argv[2]) : 3;
    const int threads = argc > 3 ? std::atoi(argv[3]) : 0;
    std::unique_ptr<tbb::global_control> limit;
    if (threads > 0)
        limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, threads);
    char tmpl[] = "/tmp/meshcvd_bench_io_XXXXXX";
    if (!::mkdtemp(tmpl)) {
        std::perror("mkdtemp");
        return 1;
    }
    const std::string dir = tmpl;
    double t0 = now();
    Mesh mesh = make_torus(tris);
    std::printf("torus: %zu vertices, %zu triangles (generated in %.2f s), best of %d, temp dir %s\n",
                mesh.num_vertices(), mesh.num_triangles(), now() - t0, reps, dir.c_str());
    // wall = elapsed, best of n (MB/s from it); cpu = this process's CPU time, best of n, which stays
    // meaningful on a loaded machine
    std::printf("%-16s %8s %9s %8s %7s %9s %8s %7s\n", "format", "size MB", "write ms", "cpu ms", "MB/s",
                "read ms", "cpu ms", "MB/s");
    struct Case {
        const char* label;
        const char* file;
        bool ascii;
    };
    const Case cases[] = {
        {"PLY binary", "m.ply", false},
        {"PLY ascii", "m_ascii.ply", true},
        {"OBJ", "m.obj", false},
        {"OFF", "m.off", false},
        {"STL binary", "m.stl", false},
        {"STL ascii", "m_ascii.stl", true},
        {"PLY binary .gz", "m.ply.gz", false},
        {"OBJ .gz", "m.obj.gz", false},
    };
    for (const Case& c : cases) {
        std::string p = dir + "/" + c.file;
        WriteOptions opt;
        opt.ascii = c.ascii;
        Timing w = best_of(reps, [&] { write_mesh(p, mesh, opt); });
        double mb = file_mb(p);
        Timing r = best_of(reps, [&] { g_sink = read_mesh(p).num_triangles(); });
        std::printf("%-16s %8.1f %9.1f %8.1f %7.0f %9.1f %8.1f %7.0f\n", c.label, mb, w.wall * 1e3,
                    w.cpu * 1e3, mb / w.wall, r.wall * 1e3, r.cpu * 1e3, mb / r.wall);
        std::remove(p.c_str());
    }
    ::rmdir(dir.c_str());
    {
        Timing c = time_clean(mesh, reps);
        std::printf("torus clean: %.1f ms (cpu %.1f ms)\n", c.wall * 1e3, c.cpu * 1e3);
    }

    const std::string dragon = std::string(MESHCVD_SHARED_DIR) + "/meshes/dragon_vrip.ply";
    if (::access(dragon.c_str(), R_OK) == 0) {
        Mesh d;
        Timing r = best_of(reps, [&] { d = read_mesh(dragon); });
        double mb = file_mb(dragon);
        std::printf(
            "dragon_vrip.ply: %zu vertices, %zu triangles, %.1f MB, read %.1f ms (cpu %.1f ms, %.0f MB/s)\n",
            d.num_vertices(), d.num_triangles(), mb, r.wall * 1e3, r.cpu * 1e3, mb / r.wall);
        Timing c = time_clean(d, reps);
        std::printf("dragon_vrip.ply clean: %.1f ms (cpu %.1f ms)\n", c.wall * 1e3, c.cpu * 1e3);
    } else {
        std::printf("(%s absent: dragon skipped)\n", dragon.c_str());
    }
    return 0;
}
