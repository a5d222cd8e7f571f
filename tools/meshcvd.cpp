// The meshcvd command: parses arguments, calls the library, prints, maps errors to exit codes
// (0 success, 1 a problem with the input, the output or the job, 2 a usage error).

#include <unistd.h>

#if defined(__GLIBC__)
#include <malloc.h>
#endif
#if defined(__linux__)
#include <sys/mman.h>
#endif

#include <CLI/CLI.hpp>
#include <chrono>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <map>
#include <string>

#include "meshcvd/coarsen.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"
#include "meshcvd/report.hpp"

#ifndef MESHCVD_VERSION
#define MESHCVD_VERSION "unknown"
#endif

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Renders library progress on a terminal as one rewritten line; silent when stderr is not a tty.
struct ProgressLine {
    bool enabled = false;
    std::string last;
    void operator()(const char* stage, double fraction) {
        if (!enabled) return;
        int pct = static_cast<int>(fraction * 100.0 + 0.5);
        std::string line = std::string(stage) + " " + std::to_string(pct) + "%";
        if (line == last) return;
        last = line;
        std::fprintf(stderr, "\r\033[K%s", line.c_str());
        std::fflush(stderr);
    }
    void clear() {
        if (enabled && !last.empty()) std::fprintf(stderr, "\r\033[K");
        last.clear();
    }
};

// Colour per cluster for --clusters: a hash of the id, so neighbours rarely look alike.
void cluster_colour(uint32_t id, uint8_t* rgb) {
    uint32_t h = id * 2654435761u;
    h ^= h >> 15;
    h *= 2246822519u;
    h ^= h >> 13;
    rgb[0] = static_cast<uint8_t>(64 + (h & 0xbf));
    rgb[1] = static_cast<uint8_t>(64 + ((h >> 8) & 0xbf));
    rgb[2] = static_cast<uint8_t>(64 + ((h >> 16) & 0xbf));
}

// malloc for a few large arrays per stage, on transparent huge pages. Faulting in fresh 4 KiB pages is
// slow on virtual machines (about 6 us each on the target VM), and a run touches a few hundred MB of
// new arrays; the library advises huge pages for its own large arrays (huge_assign), but not for the
// others: the reader's, and Embree's build arrays (32 B per input triangle of primitive references,
// from malloc). So:
// - One arena for all threads: blocks freed in a worker thread's arena are never reused by the main
//   thread's (and vice versa), so with one arena per thread the freed arrays of one stage sit resident
//   beside the next stage's (torus 1M -> 100 000: about 13 MB in the second arena at the peak, 187-191
//   MB peak against 193-201).
// - Large blocks from the heap, not from mmap: glibc maps every block above 32 MB afresh and unmaps it
//   on free, so each stage's arrays are fresh pages the kernel must zero, while heap blocks are reused
//   as they are (torus 16M -> 100 000: 22 000 -> 6 000 page faults, 5.3 -> 3.9 s of system time, peak
//   2.46 -> 2.52 GB). Large blocks come from few threads, rarely: no contention.
// - The heap's first kReserve bytes advised for huge pages before any large block is taken: one block
//   that size is allocated (address space only: nothing is touched, so nothing is resident), advised,
//   and freed into the heap's top, which the trim threshold then keeps; later blocks are carved from
//   it. This replaces re-executing the command with glibc's glibc.malloc.hugetlb=1 tunable (read only
//   at process start), which advised each heap extension the same way but cost a second start of the
//   process (~20 ms here: loading libstdc++, oneTBB and Embree again). Page faults of a run, torus 1M
//   -> 10 000: 2 500-3 900 with the re-exec, 2 700-4 600 with this; 7 500-11 000 with neither. Blocks
//   past kReserve (inputs of about 12M triangles and more) come on 4 KiB pages.
// - Freed heap pages kept, not trimmed after the dual (Options::trim_heap off): the later stages reuse
//   them, where trimming handed the advised top back and they faulted fresh 4 KiB pages (page faults
//   3 000 -> 740 at torus 1M -> 10 000, 3 100 -> 800 at -> 100 000; peaks +2 to +4 MB there, +20 %
//   at 4M and 16M triangles: see Options::trim_heap).
// Returns true when all of this is in place (then the trim may go).
// MESHCVD_HUGE_PAGES=0 turns all this off: under valgrind (bench/callgrind.sh) a heap that never maps
// large blocks overflows valgrind's brk segment. Sanitizer builds have their own allocator: off there.
#if defined(__SANITIZE_ADDRESS__)
#define MESHCVD_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define MESHCVD_SANITIZED 1
#endif
#endif
bool configure_malloc() {
    const char* off = std::getenv("MESHCVD_HUGE_PAGES");
    if (off && std::string(off) == "0") return false;
#if defined(__GLIBC__) && defined(M_ARENA_MAX) && defined(M_MMAP_MAX) && !defined(MESHCVD_SANITIZED)
    mallopt(M_ARENA_MAX, 1);
    mallopt(M_MMAP_MAX, 0);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    // The top of the heap is handed back only above this (or by malloc_trim): the reserve stays.
    // Not under strict overcommit (mode 2), where the reserve would count against the commit limit.
    if (FILE* f = std::fopen("/proc/sys/vm/overcommit_memory", "r")) {
        const int mode = std::fgetc(f);
        std::fclose(f);
        if (mode == '2') return false;
    }
    mallopt(M_TRIM_THRESHOLD, INT_MAX);
    constexpr std::size_t kReserve = std::size_t(1536) << 20;
    if (void* block = std::malloc(kReserve)) {
        constexpr std::uintptr_t kHuge = std::uintptr_t(2) << 20;
        const auto b = reinterpret_cast<std::uintptr_t>(block);
        const auto ab = (b + kHuge - 1) & ~(kHuge - 1), ae = (b + kReserve) & ~(kHuge - 1);
        if (ae > ab) madvise(reinterpret_cast<void*>(ab), ae - ab, MADV_HUGEPAGE);
        std::free(block);
        return true;
    }
#endif
#endif
    return false;
}

int fail(const std::string& message) {
    std::fprintf(stderr, "meshcvd: error: %s\n", message.c_str());
    return 1;
}

}  // namespace

int main(int argc, char** argv) {
    const bool heap_tuned = configure_malloc();
    CLI::App app{"meshcvd " MESHCVD_VERSION
                 ": uniform coarsening and remeshing of triangle meshes with Approximated Centroidal Voronoi "
                 "Diagrams (Valette & Chassery 2004).\n"
                 "  meshcvd IN -n N -o OUT     coarsen IN to exactly N vertices\n"
                 "  meshcvd IN -o OUT          convert IN unchanged (PLY, OBJ, OFF, STL, each also .gz)\n"
                 "  meshcvd --demo -o OUT      coarsen a generated irregular mesh and print its report\n"
                 "  meshcvd stats IN OUT       measure OUT against IN (Table 1 figures, Hausdorff distance)"};
    app.set_version_flag("--version", "meshcvd " MESHCVD_VERSION);
    app.require_subcommand(0, 1);

    std::string input, output, clusters_path;
    uint32_t n = 0;
    uint64_t seed = 0;
    int threads = 0;
    bool quiet = false, json = false, demo = false, stats = false, ascii = false;
    std::string items = "triangles", placement = "qem";
    meshcvd::Options opt;
    opt.trim_heap = !heap_tuned;
    uint64_t samples = 300000;

    app.add_option("input", input, "Input mesh (.ply .obj .off .stl, optionally .gz)");
    auto* n_opt = app.add_option("-n,--vertices", n, "Number of output vertices N (omit to convert unchanged)");
    app.add_option("-o,--output", output, "Output mesh; format from the extension");
    app.add_option("--seed", seed, "Random seed of the initial clusters")->capture_default_str();
    app.add_option("--threads", threads, "Worker threads (0 = all cores); output never depends on it")
        ->capture_default_str();
    app.add_flag("--quiet", quiet, "Print nothing but errors");
    app.add_flag("--json", json, "Print one machine-readable JSON summary on stdout");
    app.add_flag("--demo", demo, "Use a generated irregular torus (200k triangles) as input, N = 2000 by default");
    app.add_flag("--stats", stats, "After coarsening, print the quality report (angles, Q, Hausdorff)");
    app.add_option("--samples", samples, "Points sampled per surface for the Hausdorff distance")
        ->capture_default_str();
    app.add_flag("--ascii", ascii, "Write ascii PLY / STL instead of binary");
    app.add_option("--items", items, "Clustered items: triangles (the paper) or vertices")
        ->check(CLI::IsMember({"triangles", "vertices"}))
        ->capture_default_str();
    app.add_option("--gradation", opt.gradation, "Adapt size to curvature: density = curvature^G (0 = uniform)")
        ->check(CLI::Range(0.0, 10.0))
        ->capture_default_str();
    app.add_option("--placement", placement, "Vertex placement: closest, project or qem")
        ->check(CLI::IsMember({"closest", "project", "qem"}))
        ->capture_default_str();
    app.add_flag("--preserve-topology", opt.preserve_topology,
                 "Keep genus and component count (error naming the smallest N if N is too small)");
    app.add_flag("--cut-small-handles", opt.cut_small_handles,
                 "Also close small handles met by the manifold repair (fewer slivers, larger distance)");
    app.add_option("--relocate", opt.relocate_angle_deg,
                   "After the clean-up, move valence-3/4 vertices at triangles under this angle to high-valence fans (0 = off)")
        ->check(CLI::Range(0.0, 90.0))
        ->capture_default_str();
    app.add_flag("--keep-small-components", opt.keep_small_components,
                 "Keep every component, each with the few vertices it needs");
    bool no_clean = false, no_manifold = false;
    app.add_flag("--no-clean", no_clean, "Skip the clean-up stage (weld, drop degenerate, cut non-manifold, orient)");
    // Each clean-up step on its own (all on by default; --no-clean turns them all off).
    bool no_weld = false, keep_degenerate = false, keep_duplicates = false, no_cut = false, no_orient = false;
    app.add_flag("--no-weld", no_weld, "Clean-up: do not merge vertices at equal positions");
    app.add_flag("--keep-degenerate", keep_degenerate, "Clean-up: keep zero-area and repeated-index triangles");
    app.add_flag("--keep-duplicates", keep_duplicates, "Clean-up: keep triangles repeating an earlier one");
    app.add_flag("--no-cut", no_cut, "Clean-up: do not cut non-manifold edges and vertices apart");
    app.add_flag("--no-orient", no_orient, "Clean-up: do not make orientation consistent");
    app.add_flag("--no-manifold-repair", no_manifold, "Dualize the clustering as the paper does, without repair");
    app.add_option("--flips", opt.flip_passes, "Edge-flip passes of the final clean-up")->capture_default_str();
    app.add_option("--smooth", opt.smoothing_steps, "Tangential smoothing steps projected to the input")
        ->capture_default_str();
    app.add_option("--clusters", clusters_path,
                   "Also write the input mesh with a cluster id and colour per triangle (PLY)");

    auto* stats_cmd = app.add_subcommand("stats", "Measure a coarse mesh against its input");
    std::string stats_in, stats_out;
    stats_cmd->add_option("input", stats_in, "Reference (input) mesh")->required();
    stats_cmd->add_option("output", stats_out, "Mesh to measure (output)")->required();
    stats_cmd->add_option("--samples", samples, "Points sampled per surface")->capture_default_str();
    stats_cmd->add_option("--threads", threads, "Worker threads (0 = all cores)")->capture_default_str();
    stats_cmd->add_flag("--json", json, "Print one JSON object on stdout");

    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForAllHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForVersion& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        std::fprintf(stderr, "meshcvd: usage error: %s (see meshcvd --help)\n", e.what());
        return 2;
    }

    ProgressLine progress;
    progress.enabled = !quiet && !json && isatty(STDERR_FILENO);

    try {
        if (*stats_cmd) {
            meshcvd::Mesh a = meshcvd::read_mesh(stats_in);
            meshcvd::Mesh b = meshcvd::read_mesh(stats_out);
            meshcvd::DistanceOptions dopt;
            dopt.samples = samples;
            dopt.threads = threads;
            const meshcvd::Comparison c = meshcvd::compare_meshes(a, b, dopt);
            if (json)
                std::printf("%s\n", meshcvd::comparison_json(&c.input, c.output, &c.distance).c_str());
            else
                std::printf("%s", meshcvd::comparison_text(&c.input, c.output, &c.distance).c_str());
            return 0;
        }

        if (demo) {
            if (!input.empty()) {
                std::fprintf(stderr, "meshcvd: usage error: --demo takes no input file\n");
                return 2;
            }
            if (n == 0) n = 2000;
            if (!quiet) stats = true;  // the demo's point is the report
        } else if (input.empty()) {
            std::fprintf(stderr, "meshcvd: usage error: no input mesh given (see meshcvd --help)\n");
            return 2;
        }
        if (output.empty() && clusters_path.empty() && !(demo || stats || json)) {
            std::fprintf(stderr, "meshcvd: usage error: no output given (-o OUT)\n");
            return 2;
        }
        // Check output formats before the work, so a bad name fails fast.
        if (!output.empty()) meshcvd::format_from_path(output);
        if (!clusters_path.empty()) meshcvd::format_from_path(clusters_path);

        auto t0 = Clock::now();
        meshcvd::Mesh mesh;
        if (demo) {
            mesh = meshcvd::make_torus(200000, 0.35, 0.8, seed + 1);
            input = "demo torus (generated, 200k triangles)";
        } else {
            progress("read", 0.0);
            mesh = meshcvd::read_mesh(input);
        }
        double t_read = seconds_since(t0);
        meshcvd::WriteOptions wopt;
        wopt.ascii = ascii;

        if (n_opt->count() > 0 && n == 0)
            throw meshcvd::JobError("", "N = 0 gives no mesh: the smallest N that gives a mesh is 4");
        if (n == 0) {  // conversion only
            auto t1 = Clock::now();
            if (!output.empty()) meshcvd::write_mesh(output, mesh, wopt);
            double t_write = seconds_since(t1);
            if (json) {
                std::printf("{\"input_file\": %s, \"output_file\": %s, \"vertices\": %zu, "
                            "\"triangles\": %zu, \"seconds_read\": %.6f, \"seconds_write\": %.6f}\n",
                            meshcvd::json_quote(input).c_str(), meshcvd::json_quote(output).c_str(),
                            mesh.num_vertices(), mesh.num_triangles(), t_read, t_write);
            } else if (!quiet) {
                std::printf("converted %s -> %s: %zu vertices, %zu triangles (read %.3f s, write %.3f s)\n",
                            input.c_str(), output.c_str(), mesh.num_vertices(), mesh.num_triangles(), t_read,
                            t_write);
            }
            return 0;
        }

        opt.num_vertices = n;
        opt.seed = seed;
        opt.threads = threads;
        opt.items = items == "vertices" ? meshcvd::ItemKind::vertices : meshcvd::ItemKind::triangles;
        opt.placement = placement == "closest"   ? meshcvd::Placement::closest
                        : placement == "project" ? meshcvd::Placement::project
                                                 : meshcvd::Placement::qem;
        opt.clean = !no_clean;
        opt.clean_options.weld = !no_weld;
        opt.clean_options.drop_degenerate = !keep_degenerate;
        opt.clean_options.drop_duplicates = !keep_duplicates;
        opt.clean_options.split_nonmanifold = !no_cut;
        opt.clean_options.orient = !no_orient;
        opt.manifold = !no_manifold;
        opt.progress = [&progress](const char* stage, double f) { progress(stage, f); };

        // Without --clusters or --stats the input is not needed afterwards: hand it over, so that the
        // library frees it after the clean-up (a lower peak).
        const bool keep_input = !clusters_path.empty() || stats;
        meshcvd::Result result = keep_input ? meshcvd::coarsen(mesh, opt) : meshcvd::coarsen(std::move(mesh), opt);
        auto t2 = Clock::now();
        if (!output.empty()) meshcvd::write_mesh(output, result.mesh, wopt);
        if (!clusters_path.empty()) {
            meshcvd::FaceAttributes fa;
            if (result.items == meshcvd::ItemKind::triangles) {
                fa.cluster.resize(mesh.num_triangles());
                fa.rgb.resize(3 * mesh.num_triangles());
                for (size_t t = 0; t < mesh.num_triangles(); ++t) {
                    uint32_t c = result.cluster_of_item[t];
                    fa.cluster[t] = c == meshcvd::kInvalid ? -1 : static_cast<int32_t>(c);
                    if (c == meshcvd::kInvalid)
                        fa.rgb[3 * t] = fa.rgb[3 * t + 1] = fa.rgb[3 * t + 2] = 0;
                    else
                        cluster_colour(c, &fa.rgb[3 * t]);
                }
            } else {
                // Vertex items: colour each triangle by its first corner's cluster.
                fa.cluster.resize(mesh.num_triangles());
                fa.rgb.resize(3 * mesh.num_triangles());
                for (size_t t = 0; t < mesh.num_triangles(); ++t) {
                    uint32_t c = result.cluster_of_item[mesh.triangles[3 * t]];
                    fa.cluster[t] = c == meshcvd::kInvalid ? -1 : static_cast<int32_t>(c);
                    if (c == meshcvd::kInvalid)
                        fa.rgb[3 * t] = fa.rgb[3 * t + 1] = fa.rgb[3 * t + 2] = 0;
                    else
                        cluster_colour(c, &fa.rgb[3 * t]);
                }
            }
            meshcvd::write_mesh(clusters_path, mesh, wopt, fa);
        }
        double t_write = seconds_since(t2);
        double t_total = seconds_since(t0);
        progress.clear();

        meshcvd::MeshReport rin, rout;
        meshcvd::Distance dist;
        bool have_quality = stats;
        if (have_quality) {
            progress("measure", 0.0);
            meshcvd::DistanceOptions dopt;
            dopt.samples = samples;
            dopt.threads = threads;
            meshcvd::Comparison c = meshcvd::compare_meshes(mesh, result.mesh, dopt);
            rin = std::move(c.input);
            rout = std::move(c.output);
            dist = c.distance;
            progress.clear();
        }
        if (json) {
            std::string s = "{\"input_file\": " + meshcvd::json_quote(input) +
                            ", \"output_file\": " + meshcvd::json_quote(output);
            char buf[256];
            std::snprintf(buf, sizeof buf, ", \"seconds_read\": %.6f, \"seconds_write\": %.6f, \"seconds_total\": %.6f",
                          t_read, t_write, t_total);
            s += buf;
            s += ", \"run\": " + meshcvd::stats_json(result.stats);
            if (have_quality) {
                std::string c = meshcvd::comparison_json(&rin, rout, &dist);
                // splice the comparison object's members into this one
                s += ", " + c.substr(1, c.size() - 2);
            }
            s += "}";
            std::printf("%s\n", s.c_str());
        } else if (!quiet) {
            std::printf("meshcvd %s: %s -> %s\n", MESHCVD_VERSION, input.c_str(),
                        output.empty() ? "(not written)" : output.c_str());
            std::printf("%s", meshcvd::stats_text(result.stats).c_str());
            std::printf("read %.3f s, write %.3f s, whole command %.3f s\n", t_read, t_write, t_total);
            if (have_quality) std::printf("\n%s", meshcvd::comparison_text(&rin, rout, &dist).c_str());
        }
        return 0;
    } catch (const meshcvd::Error& e) {
        progress.clear();
        // Errors about an in-memory mesh carry no file: name the input they came from.
        std::string where = e.file().empty() && !input.empty() ? input + ": " : "";
        return fail(where + e.what());
    } catch (const std::bad_alloc&) {
        progress.clear();
        return fail((input.empty() ? std::string("meshcvd") : input) + ": out of memory");
    } catch (const std::exception& e) {
        progress.clear();
        return fail(std::string("internal error: ") + e.what());
    }
}
