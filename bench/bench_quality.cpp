// Timings of the quality report: check_topology, measure_quality and measure_distance (Metro-style,
// 300k samples a side) on the Dragon against a ~20k-vertex coarse mesh made here by grid vertex
// clustering (or the given output mesh), the whole comparison as `meshcvd stats` runs it
// (compare_meshes: both reports and the distance side by side), and on generated tori.
// Usage: bench_quality [mesh.ply] [threads] [coarse.ply] (default Dragon, 2, grid clustering).
#include <sys/resource.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "meshcvd/generate.hpp"
#include "meshcvd/quality.hpp"
#include "meshcvd/report.hpp"
#include "quality_test_ply.hpp"

using namespace meshcvd;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Process CPU time (all threads): on a shared, loaded machine wall time alone misleads.
double cpu_seconds() {
    rusage u;
    getrusage(RUSAGE_SELF, &u);
    return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
           1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// Crude coarse mesh: snap vertices to a grid of cells, one vertex (the mean) per occupied cell, keep
// triangles spanning three cells. Cell size chosen by bisection for about `target` vertices.
Mesh cluster_grid(const Mesh& m, uint32_t target) {
    const std::size_t nv = m.num_vertices();
    float lo[3] = {1e30f, 1e30f, 1e30f}, hi[3] = {-1e30f, -1e30f, -1e30f};
    for (std::size_t v = 0; v < nv; ++v)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], m.positions[3 * v + k]);
            hi[k] = std::max(hi[k], m.positions[3 * v + k]);
        }
    std::vector<uint64_t> key(nv);
    std::vector<uint32_t> order(nv), cell(nv);
    Mesh out;
    double a = 1e-4, b = 1.0;  // cell size as a fraction of the largest extent
    const double ext = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
    for (int iter = 0; iter < 30; ++iter) {
        const double h = std::sqrt(a * b) * ext;
        for (std::size_t v = 0; v < nv; ++v) {
            uint64_t c[3];
            for (int k = 0; k < 3; ++k) c[k] = uint64_t((m.positions[3 * v + k] - lo[k]) / h);
            key[v] = (c[0] << 42) | (c[1] << 21) | c[2];
        }
        for (std::size_t v = 0; v < nv; ++v) order[v] = uint32_t(v);
        std::sort(order.begin(), order.end(), [&](uint32_t x, uint32_t y) { return key[x] < key[y]; });
        uint32_t n = 0;
        for (std::size_t i = 0; i < nv; ++i) {
            if (i > 0 && key[order[i]] != key[order[i - 1]]) ++n;
            cell[order[i]] = n;
        }
        ++n;
        if (n > target * 1.02)
            a = std::sqrt(a * b);
        else if (n < target * 0.98)
            b = std::sqrt(a * b);
        else
            break;
    }
    uint32_t n = 0;
    for (std::size_t v = 0; v < nv; ++v) n = std::max(n, cell[v] + 1);
    std::vector<double> sum(3ull * n, 0.0);
    std::vector<uint32_t> count(n, 0);
    for (std::size_t v = 0; v < nv; ++v) {
        for (int k = 0; k < 3; ++k) sum[3 * cell[v] + k] += m.positions[3 * v + k];
        ++count[cell[v]];
    }
    out.positions.resize(3ull * n);
    for (uint32_t c = 0; c < n; ++c)
        for (int k = 0; k < 3; ++k) out.positions[3 * c + k] = float(sum[3 * c + k] / count[c]);
    for (std::size_t t = 0; t < m.num_triangles(); ++t) {
        uint32_t x = cell[m.triangles[3 * t]], y = cell[m.triangles[3 * t + 1]],
                 z = cell[m.triangles[3 * t + 2]];
        if (x == y || y == z || x == z) continue;
        out.triangles.insert(out.triangles.end(), {x, y, z});
    }
    return out;
}

void run_distance(const char* label, const Mesh& a, const Mesh& b, int threads) {
    DistanceOptions o;
    o.threads = threads;
    measure_distance(a, b, o);  // warm-up (Embree device, TBB pool)
    double best = 1e30, best_cpu = 1e30;
    Distance d;
    for (int rep = 0; rep < 3; ++rep) {
        auto t0 = std::chrono::steady_clock::now();
        double c0 = cpu_seconds();
        d = measure_distance(a, b, o);
        best = std::min(best, seconds_since(t0));
        best_cpu = std::min(best_cpu, cpu_seconds() - c0);
    }
    std::printf(
        "%-34s threads %d: %.3f s wall, %.3f s cpu (best of 3)  Hausdorff %.4f%% (a->b %.4f%%, b->a %.4f%%)  "
        "mean %.4f%%  rms %.4f%% of diag %.4g\n",
        label, threads, best, best_cpu, d.hausdorff_pct_diag, 100 * d.a_to_b_max / d.diagonal,
        100 * d.b_to_a_max / d.diagonal, d.mean_pct_diag, d.rms_pct_diag, d.diagonal);
}

void run_report(const char* label, const Mesh& m) {
    Topology t;
    Quality q;
    double tt = 1e30, tq = 1e30, ct = 1e30, cq = 1e30;
    for (int rep = 0; rep < 3; ++rep) {
        auto t0 = std::chrono::steady_clock::now();
        double c0 = cpu_seconds();
        t = check_topology(m);
        tt = std::min(tt, seconds_since(t0));
        ct = std::min(ct, cpu_seconds() - c0);
        t0 = std::chrono::steady_clock::now();
        c0 = cpu_seconds();
        q = measure_quality(m);
        tq = std::min(tq, seconds_since(t0));
        cq = std::min(cq, cpu_seconds() - c0);
    }
    std::printf(
        "%-34s V %llu F %llu: check_topology %.3f s (cpu %.3f), measure_quality %.3f s (cpu %.3f)"
        "  (genus %lld, loops %llu, min angle %.2f, mean min %.2f, Qavg %.3f)\n",
        label, (unsigned long long)t.vertices, (unsigned long long)t.triangles, tt, ct, tq, cq,
        (long long)t.genus, (unsigned long long)t.boundary_loops, q.min_angle_deg, q.avg_min_angle_deg,
        q.q_avg);
}

void run_compare(const char* label, const Mesh& a, const Mesh& b, int threads) {
    DistanceOptions o;
    o.threads = threads;
    compare_meshes(a, b, o);  // warm-up
    double best = 1e30, best_cpu = 1e30;
    for (int rep = 0; rep < 3; ++rep) {
        auto t0 = std::chrono::steady_clock::now();
        double c0 = cpu_seconds();
        compare_meshes(a, b, o);
        best = std::min(best, seconds_since(t0));
        best_cpu = std::min(best_cpu, cpu_seconds() - c0);
    }
    std::printf("%-34s threads %d: compare_meshes %.3f s wall, %.3f s cpu (best of 3)\n", label, threads, best,
                best_cpu);
}

}  // namespace

int main(int argc, char** argv) {
    const std::string path = argc > 1 ? argv[1] : MESHCVD_SHARED_DIR "/meshes/dragon_vrip.ply";
    const int threads = argc > 2 ? std::atoi(argv[2]) : 2;
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, std::max(1, threads));

    Mesh big;
    if (quality_test::read_simple_ply(path, big)) {
        Mesh coarse;
        if (!(argc > 3 && quality_test::read_simple_ply(argv[3], coarse))) coarse = cluster_grid(big, 20000);
        run_report("input", big);
        run_report("grid-clustered coarse", coarse);
        run_distance("input vs coarse", big, coarse, threads);
        if (threads != 1) run_distance("input vs coarse", big, coarse, 1);
        run_compare("input vs coarse (whole report)", big, coarse, threads);
    } else {
        std::printf("cannot read %s; generated meshes only\n", path.c_str());
    }
    Mesh torus = make_torus(1000000, 0.35, 0.5, 1), torus_coarse = make_torus(40000, 0.35, 0.0, 2);
    run_report("torus 1M", torus);
    run_distance("torus 1M vs torus 40k", torus, torus_coarse, threads);
    return 0;
}
