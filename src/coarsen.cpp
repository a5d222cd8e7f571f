// The whole job, one stage after the other (see coarsen.hpp). Each stage is a function from plain
// structs to plain structs; this file only sequences them and carries the maps back to the input.

#include "meshcvd/coarsen.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>

#include "adjacency.hpp"
#include "closest_point.hpp"
#include "clustering.hpp"
#include "dual_internal.hpp"
#include "improve.hpp"
#include "meshcvd/error.hpp"
#include "placement.hpp"

namespace meshcvd {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

void report(const Options& o, const char* stage, double f) {
    if (o.progress) o.progress(stage, f);
}

// Keeps the triangles with keep[t] != 0 and the vertices they use; origin maps are composed.
Mesh keep_triangles(const Mesh& m, const std::vector<uint8_t>& keep, std::vector<uint32_t>& tri_origin,
                    std::vector<uint32_t>& vertex_map) {
    Mesh out;
    vertex_map.assign(m.num_vertices(), kInvalid);
    std::vector<uint32_t> origin;
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        if (!keep[t]) continue;
        for (int c = 0; c < 3; ++c) {
            uint32_t v = m.triangles[3 * t + c];
            if (vertex_map[v] == kInvalid) {
                vertex_map[v] = static_cast<uint32_t>(out.num_vertices());
                out.positions.insert(out.positions.end(), &m.positions[3 * v], &m.positions[3 * v] + 3);
            }
            out.triangles.push_back(vertex_map[v]);
        }
        origin.push_back(tri_origin[t]);
    }
    tri_origin.swap(origin);
    return out;
}

}  // namespace

Result coarsen(const Mesh& input, const Options& options) {
    const auto t_start = Clock::now();
    Result result;
    Stats& st = result.stats;
    result.items = options.items;
    st.input_vertices = input.num_vertices();
    st.input_triangles = input.num_triangles();
    const uint32_t n = options.num_vertices;

    if (input.positions.size() % 3 != 0 || input.triangles.size() % 3 != 0)
        throw InputError("", "positions and triangles must hold 3 values per element");
    if (input.num_triangles() == 0) throw InputError("", "the mesh has no triangles");
    if (n < 4)
        throw JobError("", "N = " + std::to_string(n) +
                               " gives no closed mesh: the smallest N that gives a mesh is 4 (3 for an open surface "
                               "only as a single triangle)");

    // clean
    auto t = Clock::now();
    report(options, "clean", 0);
    CleanOptions copt = options.clean_options;
    if (!options.clean) {
        copt.weld = copt.drop_unreferenced = copt.drop_degenerate = copt.drop_duplicates = false;
        copt.split_nonmanifold = copt.orient = false;
    }
    copt.min_component_share = 0;
    CleanResult cleaned = clean(input, copt);
    st.clean = cleaned.report;
    Mesh work = std::move(cleaned.mesh);
    std::vector<uint32_t> tri_origin = std::move(cleaned.triangle_origin);   // work triangle -> input triangle
    std::vector<uint32_t> vert_of_input = std::move(cleaned.vertex_of_input_vertex);  // input v -> work v
    if (work.num_triangles() == 0) throw InputError("", "no triangles left after clean-up (all degenerate)");

    // Small components: those whose area share of N is below min_component_vertices are dropped
    // (floating specks of scans), unless the user keeps them.
    Components comps = triangle_components(work);
    {
        double total = 0;
        for (double a : comps.area) total += a;
        std::vector<uint8_t> drop_comp(comps.count, 0);
        uint64_t dropped = 0;
        if (!options.keep_small_components && comps.count > 1 && total > 0) {
            // Never drop the largest component.
            uint32_t largest = static_cast<uint32_t>(
                std::max_element(comps.area.begin(), comps.area.end()) - comps.area.begin());
            for (uint32_t c = 0; c < comps.count; ++c)
                if (c != largest && comps.area[c] / total * n < options.min_component_vertices) {
                    drop_comp[c] = 1;
                    ++dropped;
                }
        }
        if (dropped > 0) {
            std::vector<uint8_t> keep(work.num_triangles());
            uint64_t dropped_tris = 0;
            for (size_t i = 0; i < keep.size(); ++i) {
                keep[i] = !drop_comp[comps.of_triangle[i]];
                dropped_tris += !keep[i];
            }
            std::vector<uint32_t> vmap;
            work = keep_triangles(work, keep, tri_origin, vmap);
            for (auto& v : vert_of_input)
                if (v != kInvalid) v = vmap[v];
            st.small_components_dropped = dropped;
            st.small_component_triangles_dropped = dropped_tris;
        } else if (options.keep_small_components && comps.count * 4ull > n) {
            throw JobError("", "N = " + std::to_string(n) + " is too small to keep all " +
                                   std::to_string(comps.count) + " components: the smallest N is " +
                                   std::to_string(comps.count * 4ull));
        }
    }
    st.cleaned_vertices = work.num_vertices();
    st.cleaned_triangles = work.num_triangles();
    st.seconds_clean = since(t);

    // refine (if coarse): the clustering needs many items per cluster (paper, section 3).
    t = Clock::now();
    const uint64_t num_items = options.items == ItemKind::triangles ? work.num_triangles() : work.num_vertices();
    if (num_items < options.min_items_per_vertex * n) {
        report(options, "refine", 0);
        RefineOptions ropt;
        // Vertex items: a closed triangle mesh has about two triangles per vertex.
        double per = options.items == ItemKind::triangles ? 1.0 : 2.0;
        ropt.min_triangles = static_cast<uint64_t>(std::ceil(options.min_items_per_vertex * n * per));
        ropt.max_triangles = options.max_triangles;
        const size_t nv_before = work.num_vertices();
        RefineResult r = refine(work, ropt);
        st.long_edge_splits = r.long_edge_splits;
        st.subdivisions = r.subdivisions;
        for (auto& o : r.triangle_origin) o = tri_origin[o];
        tri_origin = std::move(r.triangle_origin);
        work = std::move(r.mesh);
        (void)nv_before;  // refine keeps the first nv_before vertices as they were (vertex maps stay valid)
    }
    st.refined_triangles = work.num_triangles();
    st.seconds_refine = since(t);

    // cluster (paper, 5.1 to 5.5); the adjacency serves the dual too.
    t = Clock::now();
    report(options, "adjacency", 0);
    const Adjacency adj = build_adjacency(work);
    const double seconds_adjacency = since(t);
    ClusterOptions kopt;
    kopt.num_clusters = n;
    kopt.items = options.items;
    kopt.seed = options.seed;
    kopt.threads = options.threads;
    kopt.gradation = options.gradation;
    kopt.max_passes = options.max_passes;
    kopt.progress = options.progress;
    Clustering clustering = cluster(work, adj, kopt);
    st.cluster = clustering.stats;
    st.cluster.seconds_adjacency = seconds_adjacency;
    st.seconds_cluster = since(t);

    // dual-friendly repair + dual (paper, 6.2)
    t = Clock::now();
    report(options, "dual", 0);
    DualOptions dopt;
    dopt.manifold = options.manifold;
    dopt.preserve_topology = options.preserve_topology;
    dopt.placement = options.placement;
    DualResult dual = build_dual(work, adj, clustering, dopt);
    st.dual = dual.stats;
    st.seconds_dual = since(t);

    // place vertices (6.1 or better)
    t = Clock::now();
    report(options, "place", 0);
    ClosestPointIndex index(work);
    Mesh out = std::move(dual.mesh);
    out.positions = place_vertices(work, options.items, dual.cluster_of_item, n, options.placement, &index,
                                   options.threads);
    st.seconds_placement = since(t);

    // improve (flips, smoothing)
    t = Clock::now();
    if (options.flip_passes > 0 || options.smoothing_steps > 0) {
        report(options, "improve", 0);
        ImproveOptions iopt;
        iopt.flip_passes = options.flip_passes;
        iopt.smoothing_steps = options.smoothing_steps;
        ImproveStats is = improve_mesh(out, index, iopt, options.threads);
        st.flips = is.flips;
        st.smoothing_steps = is.smoothing_steps;
    }
    st.seconds_improve = since(t);

    // Cluster of every input item.
    if (options.items == ItemKind::triangles) {
        result.cluster_of_item.assign(input.num_triangles(), kInvalid);
        // An input triangle refined into several takes the cluster of its first piece.
        for (size_t w = 0; w < tri_origin.size(); ++w) {
            uint32_t o = tri_origin[w];
            if (result.cluster_of_item[o] == kInvalid) result.cluster_of_item[o] = dual.cluster_of_item[w];
        }
    } else {
        result.cluster_of_item.assign(input.num_vertices(), kInvalid);
        for (size_t v = 0; v < input.num_vertices(); ++v)
            if (vert_of_input[v] != kInvalid) result.cluster_of_item[v] = dual.cluster_of_item[vert_of_input[v]];
    }
    result.mesh = std::move(out);
    st.seconds_total = since(t_start);
    report(options, "done", 1);
    return result;
}

}  // namespace meshcvd
