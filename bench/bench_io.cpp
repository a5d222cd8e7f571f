// Write and read times of every mesh format on a ~1M-triangle generated torus (best of 3), plus
// reading the full-resolution dragon when the shared meshes are present.
// Usage: bench_io [num_triangles] [repeats]

#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"

using namespace meshcvd;

namespace {

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double file_mb(const std::string& p) {
    struct stat st {};
    return ::stat(p.c_str(), &st) == 0 ? double(st.st_size) / 1e6 : 0.0;
}

template <typename F>
double best_of(int n, F&& f) {
    double best = 1e30;
    for (int i = 0; i < n; ++i) {
        double t0 = now();
        f();
        best = std::min(best, now() - t0);
    }
    return best;
}

volatile std::size_t g_sink;

}  // namespace

int main(int argc, char** argv) {
    const uint32_t tris = argc > 1 ? uint32_t(std::atoi(argv[1])) : 1000000u;
    const int reps = argc > 2 ? std::atoi(argv[2]) : 3;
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
    std::printf("%-18s %9s %10s %9s %10s %9s\n", "format", "size MB", "write ms", "MB/s", "read ms", "MB/s");
    struct Case {
        const char* label;
        const char* file;
        bool ascii;
    };
    const Case cases[] = {
        {"PLY binary", "m.ply", false}, {"PLY ascii", "m_ascii.ply", true}, {"OBJ", "m.obj", false},
        {"OFF", "m.off", false},        {"STL binary", "m.stl", false},     {"STL ascii", "m_ascii.stl", true},
        {"PLY binary .gz", "m.ply.gz", false}, {"OBJ .gz", "m.obj.gz", false},
    };
    for (const Case& c : cases) {
        std::string p = dir + "/" + c.file;
        WriteOptions opt;
        opt.ascii = c.ascii;
        double w = best_of(reps, [&] { write_mesh(p, mesh, opt); });
        double mb = file_mb(p);
        double r = best_of(reps, [&] { g_sink = read_mesh(p).num_triangles(); });
        std::printf("%-18s %9.1f %10.1f %9.0f %10.1f %9.0f\n", c.label, mb, w * 1e3, mb / w, r * 1e3, mb / r);
        std::remove(p.c_str());
    }
    ::rmdir(dir.c_str());

    const std::string dragon = std::string(MESHCVD_SHARED_DIR) + "/meshes/dragon_vrip.ply";
    if (::access(dragon.c_str(), R_OK) == 0) {
        Mesh d;
        double r = best_of(reps, [&] { d = read_mesh(dragon); });
        double mb = file_mb(dragon);
        std::printf("dragon_vrip.ply: %zu vertices, %zu triangles, %.1f MB, read %.1f ms (%.0f MB/s)\n",
                    d.num_vertices(), d.num_triangles(), mb, r * 1e3, mb / r);
    } else {
        std::printf("(%s absent: dragon skipped)\n", dragon.c_str());
    }
    return 0;
}
