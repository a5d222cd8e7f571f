// Whole-command benchmark (issue: 1M triangles to 10k vertices in half a second).
// Generates the inputs in code, runs the real `meshcvd` command on each as a child process, and
// prints one table: per-stage wall time (from the command's --json), whole-command wall time, peak
// resident memory of the child (wait4 rusage), passes and moves. Writes the same figures as JSON.
//
// Usage: bench_pipeline MESHCVD_BINARY [--quick] [--json FILE] [--threads T]
//   --quick: only the 1M torus and the Dragon (when ../shared exists); default adds 4M and 16M
//   tori, the N sweep (1k, 10k, 100k on 1M triangles) and the 1M torus with 200 holes -> 10k.

#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"

namespace {

struct Case {
    std::string name, input;
    uint32_t n;
    uint64_t triangles;
};

struct Row {
    Case c;
    int code = 0;
    double wall = 0, rss_mb = 0;
    std::string json;
};

// Number after "key": searching from the first occurrence of `scope` (or the start).
double field(const std::string& json, const std::string& key, const std::string& scope = "") {
    size_t from = 0;
    if (!scope.empty()) {
        from = json.find("\"" + scope + "\": {");
        if (from == std::string::npos) return -1;
    }
    size_t p = json.find("\"" + key + "\": ", from);
    if (p == std::string::npos) return -1;
    return std::atof(json.c_str() + p + key.size() + 4);
}

Row run(const std::string& bin, const Case& c, const std::string& out, int threads) {
    Row r;
    r.c = c;
    std::string json_path = out + ".json";
    auto t0 = std::chrono::steady_clock::now();
    pid_t pid = fork();
    if (pid == 0) {
        FILE* f = std::freopen(json_path.c_str(), "w", stdout);
        (void)f;
        std::string n = std::to_string(c.n), th = std::to_string(threads);
        execl(bin.c_str(), bin.c_str(), c.input.c_str(), "-n", n.c_str(), "-o", out.c_str(), "--json", "--threads",
              th.c_str(), (char*)nullptr);
        _exit(127);
    }
    int status = 0;
    struct rusage ru;
    wait4(pid, &status, 0, &ru);
    r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128;
    r.rss_mb = ru.ru_maxrss / 1024.0;
    std::ifstream f(json_path);
    std::stringstream s;
    s << f.rdbuf();
    r.json = s.str();
    return r;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2) {
        std::fprintf(stderr, "usage: %s MESHCVD_BINARY [--quick] [--json FILE] [--threads T]\n", argv[0]);
        return 2;
    }
    std::string bin = argv[1], json_out = "bench_pipeline.json";
    bool quick = false;
    int threads = 0;
    for (int i = 2; i < argc; ++i) {
        if (!std::strcmp(argv[i], "--quick")) quick = true;
        if (!std::strcmp(argv[i], "--json") && i + 1 < argc) json_out = argv[++i];
        if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
    }
    char tmpl[] = "/tmp/meshcvd_bench_XXXXXX";
    std::string dir = mkdtemp(tmpl);

    std::vector<Case> cases;
    auto torus = [&](uint64_t tris, const std::string& tag) {
        std::string p = dir + "/torus_" + tag + ".ply";
        struct stat st;
        if (stat(p.c_str(), &st) != 0) {
            std::fprintf(stderr, "generating irregular torus, %s triangles...\n", tag.c_str());
            meshcvd::write_mesh(p, meshcvd::make_torus(static_cast<uint32_t>(tris), 0.35, 0.8, 1));
        }
        return p;
    };
    // The 1M torus with 200 round holes of radius 0.04 (about a cluster wide at 10k) cut out: a scan's
    // holes make every boundary stage run (rim placement, boundary projection, the repair's loop checks).
    uint64_t holed_triangles = 0;
    auto holed_torus = [&]() {
        std::string p = dir + "/torus_1M_holes.ply";
        std::fprintf(stderr, "generating irregular torus with holes, 1M triangles...\n");
        const meshcvd::Mesh t = meshcvd::make_torus(1000000, 0.35, 0.8, 1);
        std::mt19937_64 rng(1);
        std::vector<std::array<float, 3>> centre(200);
        for (auto& c : centre) {
            const size_t v = rng() % t.num_vertices();
            c = {t.positions[3 * v], t.positions[3 * v + 1], t.positions[3 * v + 2]};
        }
        meshcvd::Mesh m;
        m.positions = t.positions;
        for (size_t f = 0; f < t.num_triangles(); ++f) {
            float g[3] = {0, 0, 0};
            for (int i = 0; i < 3; ++i)
                for (int k = 0; k < 3; ++k) g[k] += t.positions[3 * size_t(t.triangles[3 * f + i]) + k] / 3;
            bool cut = false;
            for (const auto& c : centre) {
                const float dx = g[0] - c[0], dy = g[1] - c[1], dz = g[2] - c[2];
                cut = cut || dx * dx + dy * dy + dz * dz < 0.04f * 0.04f;
            }
            if (!cut) m.triangles.insert(m.triangles.end(), &t.triangles[3 * f], &t.triangles[3 * f + 3]);
        }
        holed_triangles = m.num_triangles();
        meshcvd::write_mesh(p, m);
        return p;
    };
    std::string t1 = torus(1000000, "1M");
    cases.push_back({"torus 1M -> 10k", t1, 10000, 1000000});
    std::string dragon = std::string(MESHCVD_SHARED_DIR) + "/meshes/dragon_vrip.ply";
    struct stat st;
    if (stat(dragon.c_str(), &st) == 0)
        cases.push_back({"dragon 871k -> 20k", dragon, 20000, 871414});
    else
        std::fprintf(stderr, "skipping the Dragon: %s not found\n", dragon.c_str());
    if (!quick) {
        cases.push_back({"torus 1M -> 1k", t1, 1000, 1000000});
        cases.push_back({"torus 1M -> 100k", t1, 100000, 1000000});
        const std::string holed = holed_torus();
        cases.push_back({"torus 1M, 200 holes -> 10k", holed, 10000, holed_triangles});
        cases.push_back({"torus 4M -> 40k", torus(4000000, "4M"), 40000, 4000000});
        cases.push_back({"torus 16M -> 100k", torus(16000000, "16M"), 100000, 16000000});
    }

    std::vector<Row> rows;
    for (const Case& c : cases) {
        std::fprintf(stderr, "running %s...\n", c.name.c_str());
        rows.push_back(run(bin, c, dir + "/out.ply", threads));
    }

    std::printf("%-20s %6s %6s %6s %6s %6s %6s %6s %6s %6s %6s %7s %8s %7s %6s %8s\n", "case", "read", "clean",
                "adj", "init", "minim", "conn", "dual", "place", "impr", "write", "total", "peak MB", "B/tri",
                "passes", "moves");
    std::string js = "[";
    for (const Row& r : rows) {
        if (r.code != 0) {
            std::printf("%-20s failed with exit code %d\n", r.c.name.c_str(), r.code);
            continue;
        }
        const std::string& j = r.json;
        double read = field(j, "seconds_read"), write = field(j, "seconds_write");
        double clean = field(j, "seconds_clean", "run") + field(j, "seconds_refine", "run");
        double adj = field(j, "seconds_adjacency", "cluster"), init = field(j, "seconds_init", "cluster");
        double mini = field(j, "seconds_minimize", "cluster"), conn = field(j, "seconds_connectivity", "cluster");
        double dual = field(j, "seconds_repair", "dual") + field(j, "seconds_dual", "dual");
        double place = field(j, "seconds_placement", "run"), impr = field(j, "seconds_improve", "run");
        double passes = field(j, "passes", "cluster"), moves = field(j, "moves", "cluster");
        double bpt = r.rss_mb * 1048576.0 / r.c.triangles;
        std::printf("%-20s %6.3f %6.3f %6.3f %6.3f %6.3f %6.3f %6.3f %6.3f %6.3f %6.3f %7.3f %8.1f %7.1f %6.0f %8.0f\n",
                    r.c.name.c_str(), read, clean, adj, init, mini, conn, dual, place, impr, write, r.wall,
                    r.rss_mb, bpt, passes, moves);
        char b[512];
        std::snprintf(b, sizeof b,
                      "%s{\"case\": \"%s\", \"n\": %u, \"triangles\": %llu, \"wall_s\": %.4f, "
                      "\"peak_rss_mb\": %.1f, \"bytes_per_triangle\": %.1f, \"command_json\": ",
                      js.size() > 1 ? ", " : "", r.c.name.c_str(), r.c.n, (unsigned long long)r.c.triangles, r.wall,
                      r.rss_mb, bpt);
        js += b;
        js += j.empty() ? std::string("null") : j.substr(0, j.find_last_not_of("\n") + 1);
        js += "}";
    }
    js += "]\n";
    std::ofstream(json_out) << js;
    std::printf("(seconds; total = whole command incl. process start and file I/O; JSON in %s)\n", json_out.c_str());
    std::string cleanup = "rm -rf " + dir;
    return std::system(cleanup.c_str()) == 0 ? 0 : 1;
}
