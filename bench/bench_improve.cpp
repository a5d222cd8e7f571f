// Closest-point index (Embree point queries, against a small hand-written BVH) and coarse-mesh
// improvement timings. Usage: bench_improve [triangles=1000000] [queries=1000000] [threads=2]
// Stages after the dual on a real input: bench_improve stages IN N [threads=2] [reps=3] [OUT]
//   runs the pipeline to the dual once, then index build, placement (qem) and improve `reps` times,
//   printing per stage the minimum wall and process CPU time (this VM has no instruction counters),
//   the output's quality and a hash of its positions (compare --threads 1 and 2).
// Where the worst triangles of a mesh are: bench_improve diag OUT [k=15].
// The improve stage alone on saved coarse meshes (from `meshcvd IN -n N --flips 0 --smooth 0 -o PRE`):
//   bench_improve replay IN PRE [key=value ...]   keys: threads reps steps weight every moves polish
//   pangle apolish fna between slide_boundaries valence cache sort smoothing=laplacian|centroid|odt|cvt|mr out=OUT;
//   prints quality, Hausdorff % of the diagonal and the improve time (min of reps) with a hash.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <random>
#include <string>
#include <vector>

#include "closest_point.hpp"
#include "improve.hpp"
#include "meshcvd/coarsen.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"
#include "placement.hpp"

using namespace meshcvd;

namespace {

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
// Process CPU seconds (all threads): on a shared, loaded machine wall time says little.
double cpu() {
    return double(std::clock()) / CLOCKS_PER_SEC;
}

// The alternative the brief asks to measure: a binary BVH, median split on the longest centroid axis,
// leaves of <= 4 triangles, nearest-child-first traversal. Only here, for the comparison.
class SimpleBvh {
public:
    explicit SimpleBvh(const Mesh& m) : m_(m) {
        const size_t nf = m.num_triangles();
        order_.resize(nf);
        cen_.resize(3 * nf);
        for (size_t t = 0; t < nf; ++t) {
            order_[t] = uint32_t(t);
            for (int k = 0; k < 3; ++k) cen_[3 * t + k] = (P(t, 0)[k] + P(t, 1)[k] + P(t, 2)[k]) / 3.f;
        }
        nodes_.reserve(nf + 2);
        nodes_.emplace_back();
        build(0, uint32_t(nf), 0);
    }

    double closest(const double p[3], uint32_t* tri) const {
        double best = HUGE_VAL;
        uint32_t stack[128];
        int sp = 0;
        stack[sp++] = 0;
        while (sp > 0) {
            const Node& n = nodes_[stack[--sp]];
            if (box_d2(n, p) >= best) continue;
            if (n.count > 0) {
                for (uint32_t i = n.first; i < n.first + n.count; ++i) {
                    uint32_t t = order_[i];
                    double v[3][3], out[3];
                    for (int c = 0; c < 3; ++c)
                        for (int k = 0; k < 3; ++k) v[c][k] = P(t, c)[k];
                    double d = closest_point_on_triangle(p, v[0], v[1], v[2], out);
                    if (d < best) best = d, *tri = t;
                }
                continue;
            }
            uint32_t a = n.first, b = n.first + 1;  // children are adjacent
            double da = box_d2(nodes_[a], p), db = box_d2(nodes_[b], p);
            if (da < db) std::swap(a, b), std::swap(da, db);
            if (da < best) stack[sp++] = a;  // farther first on the stack: popped last
            if (db < best) stack[sp++] = b;
        }
        return best;
    }

private:
    struct Node {
        float lo[3], hi[3];
        uint32_t first, count;  // leaf: triangles order_[first, first+count); inner: children first, first+1
    };
    const float* P(size_t t, int c) const {
        return m_.positions.data() + 3 * size_t(m_.triangles[3 * t + c]);
    }
    static double box_d2(const Node& n, const double p[3]) {
        double d = 0;
        for (int k = 0; k < 3; ++k) {
            double e = std::max({0.0, n.lo[k] - p[k], p[k] - n.hi[k]});
            d += e * e;
        }
        return d;
    }
    // Fills nodes_[id] for order_[b, e); an inner node's two children are reserved side by side.
    void build(uint32_t b, uint32_t e, uint32_t id) {
        Node n;
        float clo[3] = {HUGE_VALF, HUGE_VALF, HUGE_VALF}, chi[3] = {-HUGE_VALF, -HUGE_VALF, -HUGE_VALF};
        for (int k = 0; k < 3; ++k) n.lo[k] = HUGE_VALF, n.hi[k] = -HUGE_VALF;
        for (uint32_t i = b; i < e; ++i) {
            uint32_t t = order_[i];
            for (int k = 0; k < 3; ++k) {
                for (int c = 0; c < 3; ++c) {
                    n.lo[k] = std::min(n.lo[k], P(t, c)[k]);
                    n.hi[k] = std::max(n.hi[k], P(t, c)[k]);
                }
                clo[k] = std::min(clo[k], cen_[3 * t + k]);
                chi[k] = std::max(chi[k], cen_[3 * t + k]);
            }
        }
        if (e - b <= 4) {
            n.first = b, n.count = e - b;
            nodes_[id] = n;
            return;
        }
        int ax = 0;
        for (int k = 1; k < 3; ++k)
            if (chi[k] - clo[k] > chi[ax] - clo[ax]) ax = k;
        uint32_t mid = b + (e - b) / 2;
        std::nth_element(order_.begin() + b, order_.begin() + mid, order_.begin() + e,
                         [&](uint32_t x, uint32_t y) { return cen_[3 * x + ax] < cen_[3 * y + ax]; });
        n.count = 0;
        n.first = uint32_t(nodes_.size());
        nodes_[id] = n;
        nodes_.emplace_back();
        nodes_.emplace_back();
        build(b, mid, n.first);
        build(mid, e, n.first + 1);
    }

    const Mesh& m_;
    std::vector<uint32_t> order_;
    std::vector<float> cen_;
    std::vector<Node> nodes_;
};

uint64_t fnv(const std::vector<float>& v) {
    uint64_t h = 1469598103934665603ull;
    const unsigned char* p = reinterpret_cast<const unsigned char*>(v.data());
    for (size_t i = 0; i < v.size() * sizeof(float); ++i) h = (h ^ p[i]) * 1099511628211ull;
    return h;
}

int stages(int argc, char** argv) {
    if (argc < 4) {
        std::fprintf(stderr, "usage: bench_improve stages IN N [threads=2] [reps=3] [OUT]\n");
        return 2;
    }
    const std::string in_path = argv[2];
    const uint32_t n = uint32_t(std::atol(argv[3]));
    const int threads = argc > 4 ? std::atoi(argv[4]) : 2;
    const int reps = argc > 5 ? std::atoi(argv[5]) : 3;
    Mesh input = read_mesh(in_path);
    Options opt;
    opt.num_vertices = n;
    opt.threads = threads;
    opt.flip_passes = 0;
    opt.smoothing_steps = 0;
    Result r = coarsen(input, opt);
    std::vector<uint8_t> has_items(n, 0);
    for (uint32_t c : r.cluster_of_item)
        if (c != kInvalid) has_items[c] = 1;
    double best[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL};
    double ins[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL};
    Mesh out;
    ImproveStats ist;
    for (int rep = 0; rep < reps; ++rep) {
        out = r.mesh;
        double i0 = cpu();
        double t0 = now();
        ClosestPointIndex index(input, IndexQuality::low);
        double i1 = cpu();
        double t1 = now();
        std::vector<float> placed =
            place_vertices(input, ItemKind::triangles, r.cluster_of_item, n, Placement::qem, &index, threads);
        for (uint32_t c = 0; c < n; ++c)
            if (!has_items[c])
                std::copy(&out.positions[3ull * c], &out.positions[3ull * c] + 3, &placed[3ull * c]);
        out.positions = std::move(placed);
        double i2 = cpu();
        double t2 = now();
        ist = improve_mesh(out, index, ImproveOptions{}, threads);
        double i3 = cpu();
        double t3 = now();
        best[0] = std::min(best[0], t1 - t0), best[1] = std::min(best[1], t2 - t1),
        best[2] = std::min(best[2], t3 - t2);
        ins[0] = std::min(ins[0], i1 - i0), ins[1] = std::min(ins[1], i2 - i1),
        ins[2] = std::min(ins[2], i3 - i2);
    }
    Quality q = measure_quality(out);
    std::printf(
        "%s -> %u, %d thread(s): index %.3f s (cpu %.3f) | place %.3f s (cpu %.3f) | improve %.3f s "
        "(cpu %.3f) | flips %llu reverted %llu\n",
        in_path.c_str(), n, threads, best[0], ins[0], best[1], ins[1], best[2], ins[2],
        (unsigned long long)ist.flips, (unsigned long long)ist.reverted_moves);
    std::printf("improve phases (last run, wall): creases %.3f flips %.3f smooth %.3f polish %.3f\n",
                ist.seconds_creases, ist.seconds_flips, ist.seconds_smooth, ist.seconds_polish);
    std::printf(
        "quality: min %.2f avg min %.2f <30 %.2f%% Qmin %.3f Qavg %.3f | positions hash %016llx\n",
        q.min_angle_deg, q.avg_min_angle_deg, q.pct_min_angle_below_30, q.q_min, q.q_avg,
        (unsigned long long)(fnv(out.positions) ^
                             (fnv(std::vector<float>(reinterpret_cast<const float*>(out.triangles.data()),
                                                     reinterpret_cast<const float*>(out.triangles.data()) +
                                                         out.triangles.size())) *
                              31)));
    if (argc > 6) write_mesh(argv[6], out);
    return 0;
}

// bench_improve replay IN PRE [key=value ...]: improve_mesh on a saved pre-improve mesh, for quick
// comparisons of ImproveOptions (the index is built on IN as read, not cleaned: close to, not the
// same as, the whole command's figures).
int replay(int argc, char** argv) {
    Mesh input = read_mesh(argv[2]);
    Mesh pre = read_mesh(argv[3]);
    ImproveOptions io;
    int threads = 2, reps = 1;
    std::string out_path;
    for (int i = 4; i < argc; ++i) {
        std::string a = argv[i];
        size_t eq = a.find('=');
        if (eq == std::string::npos) continue;
        std::string k = a.substr(0, eq), v = a.substr(eq + 1);
        double x = std::atof(v.c_str());
        if (k == "threads") threads = int(x);
        else if (k == "reps") reps = int(x);
        else if (k == "steps") io.smoothing_steps = uint32_t(x);
        else if (k == "weight") io.smoothing_weight = x;
        else if (k == "every") io.project_every = uint32_t(x);
        else if (k == "polish") io.polish_rounds = uint32_t(x);
        else if (k == "pangle") io.polish_angle_deg = x;
        else if (k == "apolish") io.angle_polish_rounds = uint32_t(x);
        else if (k == "fna") io.flip_max_normal_angle_deg = x;
        else if (k == "moves") io.moves_per_step = uint32_t(x);
        else if (k == "between") io.flip_passes_between = uint32_t(x);
        else if (k == "slide_boundaries") io.slide_boundaries = x != 0;
        else if (k == "valence") io.valence_flips = x != 0;
        else if (k == "cache") io.flip_rejection_cache = x != 0;
        else if (k == "sort")
            io.sort_triangles = x != 0;
        else if (k == "smoothing") io.smoothing = v == "odt" ? Smoothing::odt : v == "centroid" ? Smoothing::centroid
                                                : v == "cvt" ? Smoothing::cvt : v == "mr" ? Smoothing::mean_ratio : Smoothing::laplacian;
        else if (k == "out") out_path = v;
        else std::fprintf(stderr, "unknown key %s\n", k.c_str());
    }
    ClosestPointIndex index(input, IndexQuality::low);
    Mesh out;
    ImproveStats ist;
    double best = HUGE_VAL, best_cpu = HUGE_VAL;
    for (int r = 0; r < reps; ++r) {
        out = pre;
        double c0 = cpu(), t0 = now();
        tbb::task_arena arena(threads);
        arena.execute([&] { ist = improve_mesh(out, index, io, threads); });
        best = std::min(best, now() - t0), best_cpu = std::min(best_cpu, cpu() - c0);
    }
    Quality q = measure_quality(out);
    Distance d = measure_distance(input, out);
    std::printf(
        "min %6.2f mean %6.2f <30 %5.2f%% Qmin %.3f Qavg %.4f Haus %.3f | improve %.3f s (cpu %.3f) "
        "flips %llu polished %llu+%llu judged %llu | creases %.3f flips %.3f smooth %.3f polish %.3f"
        " | hash %016llx\n",
        q.min_angle_deg, q.avg_min_angle_deg, q.pct_min_angle_below_30, q.q_min, q.q_avg,
        d.hausdorff_pct_diag, best, best_cpu, (unsigned long long)ist.flips, (unsigned long long)ist.polished, (unsigned long long)ist.angle_polished,
        (unsigned long long)ist.judged_edges, ist.seconds_creases, ist.seconds_flips, ist.seconds_smooth,
        ist.seconds_polish,
        (unsigned long long)(fnv(out.positions) ^
                             (fnv(std::vector<float>(reinterpret_cast<const float*>(out.triangles.data()),
                                                     reinterpret_cast<const float*>(out.triangles.data()) +
                                                         out.triangles.size())) *
                              31)));
    if (!out_path.empty()) write_mesh(out_path, out);
    return 0;
}

// Where the worst triangles of OUT are: bench_improve diag OUT [k=15]. For each of the k triangles with
// the smallest angle: that angle, and per vertex its valence, whether it is on a boundary, and the
// largest dihedral angle (between triangle normals) of the edges at it.
int diag(int argc, char** argv) {
    Mesh m = read_mesh(argv[2]);
    const size_t k = argc > 3 ? size_t(std::atol(argv[3])) : 15;
    const size_t nf = m.num_triangles(), nv = m.num_vertices();
    auto P = [&](uint32_t v) { return m.positions.data() + 3 * size_t(v); };
    std::vector<double> tn(3 * nf), amin(nf);
    for (size_t t = 0; t < nf; ++t) {
        const float *a = P(m.triangles[3 * t]), *b = P(m.triangles[3 * t + 1]),
                    *c = P(m.triangles[3 * t + 2]);
        double u[3], w[3];
        for (int i = 0; i < 3; ++i) u[i] = b[i] - a[i], w[i] = c[i] - a[i];
        double n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
        double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        for (int i = 0; i < 3; ++i) tn[3 * t + i] = l > 0 ? n[i] / l : 0;
        double mn = 180;
        const float* v[3] = {a, b, c};
        for (int i = 0; i < 3; ++i) {
            double x[3], y[3];
            for (int j = 0; j < 3; ++j)
                x[j] = v[(i + 1) % 3][j] - v[i][j], y[j] = v[(i + 2) % 3][j] - v[i][j];
            double d = x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
            double lx = std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]),
                   ly = std::sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
            mn = std::min(mn,
                          std::acos(std::max(-1.0, std::min(1.0, d / (lx * ly)))) * 180 / 3.14159265358979);
        }
        amin[t] = mn;
    }
    // Edges: sorted (min, max, triangle).
    std::vector<std::array<uint32_t, 3>> e;
    for (size_t t = 0; t < nf; ++t)
        for (int i = 0; i < 3; ++i) {
            uint32_t a = m.triangles[3 * t + i], b = m.triangles[3 * t + (i + 1) % 3];
            e.push_back({std::min(a, b), std::max(a, b), uint32_t(t)});
        }
    std::sort(e.begin(), e.end());
    std::vector<uint32_t> val(nv, 0);
    std::vector<uint8_t> bnd(nv, 0);
    std::vector<double> dih(nv, 0);
    for (size_t i = 0; i < e.size();) {
        size_t j = i;
        while (j < e.size() && e[j][0] == e[i][0] && e[j][1] == e[i][1]) ++j;
        ++val[e[i][0]], ++val[e[i][1]];
        if (j - i == 1) bnd[e[i][0]] = bnd[e[i][1]] = 1;
        if (j - i == 2) {
            const double *n0 = &tn[3 * e[i][2]], *n1 = &tn[3 * e[i + 1][2]];
            double d =
                std::acos(std::max(-1.0, std::min(1.0, n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2]))) *
                180 / 3.14159265358979;
            dih[e[i][0]] = std::max(dih[e[i][0]], d), dih[e[i][1]] = std::max(dih[e[i][1]], d);
        }
        i = j;
    }
    std::vector<uint32_t> order(nf);
    for (size_t t = 0; t < nf; ++t) order[t] = uint32_t(t);
    std::sort(order.begin(), order.end(), [&](uint32_t x, uint32_t y) { return amin[x] < amin[y]; });
    for (size_t i = 0; i < std::min(k, nf); ++i) {
        uint32_t t = order[i];
        std::printf("tri %6u min %6.2f |", t, amin[t]);
        for (int c = 0; c < 3; ++c) {
            uint32_t v = m.triangles[3 * t + c];
            std::printf(" v%-6u val %2u%s dih %5.1f |", v, val[v], bnd[v] ? " B" : "  ", dih[v]);
        }
        std::printf("\n");
    }
    std::vector<uint32_t> hist(16, 0);
    for (size_t v = 0; v < nv; ++v) ++hist[std::min<uint32_t>(val[v], 15)];
    std::printf("valence histogram:");
    for (int i = 0; i < 16; ++i)
        if (hist[i]) std::printf(" %d:%u", i, hist[i]);
    std::printf("\n");
    return 0;
}

template <class F>
void in_arena(int threads, F&& f) {
    tbb::task_arena arena(threads);
    arena.execute(f);
}

}  // namespace

int main(int argc, char** argv) {
    if (argc > 1 && std::string(argv[1]) == "stages") return stages(argc, argv);
    if (argc > 3 && std::string(argv[1]) == "replay") return replay(argc, argv);
    if (argc > 2 && std::string(argv[1]) == "diag") return diag(argc, argv);
    const uint32_t nt = argc > 1 ? uint32_t(std::atol(argv[1])) : 1000000;
    const size_t nq = argc > 2 ? size_t(std::atol(argv[2])) : 1000000;
    const int threads = argc > 3 ? std::atoi(argv[3]) : 2;

    double t0 = now();
    Mesh torus = make_torus(nt);
    std::printf("make_torus(%u): %zu triangles, %.2f s\n", nt, torus.num_triangles(), now() - t0);

    // Near queries: a vertex moved by up to 0.5% of the diagonal (the placement / smoothing / sampled
    // distance case). Far queries: anywhere in the bounding box, many in the hole of the torus where a
    // whole ring of the surface is nearly equidistant (a worst case for any BVH).
    std::mt19937_64 rng(1);
    std::uniform_real_distribution<float> U(-1, 1);
    const size_t nfar = nq / 10;
    std::vector<float> pts(3 * nq), far(3 * nfar);
    for (size_t i = 0; i < nq; ++i) {
        size_t v = rng() % torus.num_vertices();
        for (int k = 0; k < 3; ++k) pts[3 * i + k] = torus.positions[3 * v + k] + 0.015f * U(rng);
    }
    for (size_t i = 0; i < nfar; ++i)
        far[3 * i] = 1.4f * U(rng), far[3 * i + 1] = 1.4f * U(rng), far[3 * i + 2] = 0.4f * U(rng);

    for (IndexQuality q : {IndexQuality::low, IndexQuality::medium, IndexQuality::high}) {
        const char* name = q == IndexQuality::low ? "low" : q == IndexQuality::medium ? "medium" : "high";
        double b0 = now(), c0 = cpu();
        ClosestPointIndex index(torus, q);
        double b1 = now(), c1 = cpu();
        std::vector<ClosestPointIndex::Hit> hits(nq);
        index.closest_batch(pts.data(), nq, hits.data(), threads);
        double b2 = now(), c2 = cpu();
        index.closest_batch(far.data(), nfar, hits.data(), threads);
        double b3 = now(), c3 = cpu();
        std::printf(
            "embree %-6s build %.2f s (cpu %.2f) | %zu near: %.2f s (cpu %.2f us/query) | %zu far: %.2f s "
            "(cpu %.1f us/query)\n",
            name, b1 - b0, c1 - c0, nq, b2 - b1, (c2 - c1) * 1e6 / double(nq), nfar, b3 - b2,
            (c3 - c2) * 1e6 / double(nfar));
    }
    {
        double b0 = now(), c0 = cpu();
        SimpleBvh bvh(torus);
        double b1 = now(), c1 = cpu();
        std::vector<double> d(nq);
        auto run = [&](const std::vector<float>& p3, size_t n) {
            in_arena(threads, [&] {
                tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1024),
                                  [&](const tbb::blocked_range<size_t>& r) {
                                      for (size_t i = r.begin(); i != r.end(); ++i) {
                                          double p[3] = {p3[3 * i], p3[3 * i + 1], p3[3 * i + 2]};
                                          uint32_t t;
                                          d[i] = bvh.closest(p, &t);
                                      }
                                  });
            });
        };
        run(far, nfar);
        double b2 = now(), c2 = cpu();
        run(pts, nq);
        double b3 = now(), c3 = cpu();
        // Agreement with the Embree index on a sample of the near queries.
        ClosestPointIndex index(torus);
        size_t bad = 0;
        for (size_t i = 0; i < nq; i += 97) {
            double p[3] = {pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
            if (std::fabs(index.closest(p).distance2 - d[i]) > 1e-9 * (1 + d[i])) ++bad;
        }
        std::printf(
            "simple bvh    build %.2f s (cpu %.2f) | %zu near: %.2f s (cpu %.2f us/query) | %zu far: %.2f s "
            "(cpu %.1f us/query); %zu disagreements\n",
            b1 - b0, c1 - c0, nq, b3 - b2, (c3 - c2) * 1e6 / double(nq), nfar, b2 - b1,
            (c2 - c1) * 1e6 / double(nfar), bad);
    }

    // Improvement of a 10k-vertex irregular coarse torus against a 200k-triangle input.
    {
        Mesh input = make_torus(200000, 0.35, 0.5, 3);
        ClosestPointIndex index(input);
        Mesh coarse = make_torus(20000, 0.35, 1.0, 9);
        for (int th : {1, threads}) {
            Mesh m = coarse;
            double a = now(), ca = cpu();
            ImproveStats st = improve_mesh(m, index, ImproveOptions{}, th);
            double b = now(), cb = cpu();
            std::printf(
                "improve_mesh: %zu vertices, %zu triangles, %d thread(s): %.3f s (cpu %.3f s), %llu flips, "
                "%u steps\n",
                m.num_vertices(), m.num_triangles(), th, b - a, cb - ca, (unsigned long long)st.flips,
                st.smoothing_steps);
        }
    }
    return 0;
}
