// Text and JSON accounts of a run (report.hpp). Formatting only: every figure comes from a stage.
#include "meshcvd/report.hpp"

#include <tbb/parallel_invoke.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "report_json.hpp"

namespace meshcvd {
namespace {

std::string fmt(const char* f, double v) {
    char b[64];
    std::snprintf(b, sizeof b, f, v);
    return b;
}
std::string num(double v) { return std::isfinite(v) ? fmt("%.9g", v) : "null"; }
std::string num(uint64_t v) { return std::to_string(v); }
std::string num(int64_t v) { return std::to_string(v); }
std::string num(uint32_t v) { return std::to_string(v); }

// Minimal JSON object builder: keys are identifiers, values already formatted.
struct Obj {
    std::string s = "{";
    template <class T>
    Obj& add(const char* k, T v) {
        return raw(k, num(v));
    }
    Obj& add(const char* k, bool v) { return raw(k, v ? "true" : "false"); }
    Obj& raw(const char* k, const std::string& v) {
        if (s.size() > 1) s += ", ";
        s += "\"";
        s += k;
        s += "\": ";
        s += v;
        return *this;
    }
    std::string str() const { return s + "}"; }
};

}  // namespace

std::string json_quote(const std::string& s) { return json_string(s); }

// Topology and triangle quality at once (independent, both deterministic); the valence histogram comes
// from the topology checker's pass over the vertex stars, so the stars are built only once.
MeshReport measure_mesh(const Mesh& mesh) {
    MeshReport r;
    std::vector<uint64_t> valence;
    QualityOptions no_valence;
    no_valence.valence = false;
    tbb::parallel_invoke([&] { r.topology = check_topology(mesh, &valence); },
                         [&] { r.quality = measure_quality(mesh, no_valence); });
    r.quality.valence_histogram = std::move(valence);
    return r;
}

Comparison compare_meshes(const Mesh& input, const Mesh& output, const DistanceOptions& options) {
    Comparison c;
    // Each measure has serial stretches (union-finds, sorts, Embree's setup); side by side they fill
    // each other's idle cores. The distance keeps its own arena bound (options.threads) inside.
    auto run = [&] {
        tbb::parallel_invoke([&] { c.distance = measure_distance(input, output, options); },
                             [&] { c.input = measure_mesh(input); }, [&] { c.output = measure_mesh(output); });
    };
    if (options.threads > 0) {
        tbb::task_arena arena(options.threads);
        arena.execute(run);
    } else {
        run();
    }
    return c;
}

std::string comparison_json(const MeshReport* input, const MeshReport& output, const Distance* distance) {
    auto mesh_json = [](const MeshReport& r) {
        std::string t = topology_json(r.topology);  // {...}
        std::string q = quality_json(r.quality);
        return t.substr(0, t.size() - 1) + ", \"quality\": " + q + "}";
    };
    Obj o;
    if (input) o.raw("input", mesh_json(*input));
    o.raw("output", mesh_json(output));
    if (distance) o.raw("distance", distance_json(*distance));
    return o.str();
}

std::string comparison_text(const MeshReport* input, const MeshReport& output, const Distance* distance) {
    return report_text(input ? &input->topology : nullptr, input ? &input->quality : nullptr, output.topology,
                       output.quality, distance);
}

std::string stats_json(const Stats& s) {
    const CleanReport& c = s.clean;
    Obj clean;
    clean.add("welded_vertices", c.welded_vertices)
        .add("unreferenced_vertices", c.unreferenced_vertices)
        .add("degenerate_triangles", c.degenerate_triangles)
        .add("duplicate_triangles", c.duplicate_triangles)
        .add("nonmanifold_edges_cut", c.nonmanifold_edges_cut)
        .add("nonmanifold_vertices_cut", c.nonmanifold_vertices_cut)
        .add("vertex_copies", c.vertex_copies)
        .add("flipped_triangles", c.flipped_triangles)
        .add("non_orientable_components", c.non_orientable_components)
        .add("components", c.components)
        .add("non_orientable_triangles_cut", s.non_orientable_triangles_cut)
        .add("holes_filled", s.holes_filled)
        .add("small_components_dropped", s.small_components_dropped)
        .add("small_component_triangles_dropped", s.small_component_triangles_dropped);
    Obj cl;
    cl.add("passes", s.cluster.passes)
        .add("moves", s.cluster.moves)
        .add("connectivity_rounds", s.cluster.connectivity_rounds)
        .add("energy", s.cluster.energy)
        .add("seconds_adjacency", s.cluster.seconds_adjacency)
        .add("seconds_item_graph", s.cluster.seconds_item_graph)
        .add("seconds_init", s.cluster.seconds_init)
        .add("seconds_minimize", s.cluster.seconds_minimize)
        .add("seconds_connectivity", s.cluster.seconds_connectivity);
    const DualStats& d = s.dual;
    Obj du;
    du.add("cells_moved", d.cells_moved)
        .add("repair_rounds", d.repair_rounds)
        .add("violations_found", d.violations_found)
        .add("fallback_fixes", d.fallback_fixes)
        .add("local_fixes", d.local_fixes)
        .add("clusters_dissolved", d.clusters_dissolved)
        .add("handles_cut", d.handles_cut)
        .add("genus_in", d.genus_in)
        .add("genus_out", d.genus_out)
        .add("components_in", d.components_in)
        .add("components_out", d.components_out)
        .add("handles_closed", d.handles_closed)
        .add("seconds_repair", d.seconds_repair)
        .add("seconds_dual", d.seconds_dual);
    Obj o;
    o.add("input_vertices", s.input_vertices)
        .add("input_triangles", s.input_triangles)
        .add("cleaned_vertices", s.cleaned_vertices)
        .add("cleaned_triangles", s.cleaned_triangles)
        .add("clustered_triangles", s.refined_triangles)
        .add("long_edge_splits", s.long_edge_splits)
        .add("subdivisions", s.subdivisions)
        .raw("clean", clean.str())
        .raw("cluster", cl.str())
        .raw("dual", du.str())
        .add("flips", s.flips)
        .add("degenerate_fixes", s.degenerate_fixes)
        .add("boundary_vertices_placed", s.boundary_vertices_placed)
        .add("smoothing_steps", s.smoothing_steps)
        .add("relocations", s.relocations)
        .add("untangle_moves", s.untangle_moves)
        .add("seconds_clean", s.seconds_clean)
        .add("seconds_refine", s.seconds_refine)
        .add("seconds_cluster", s.seconds_cluster)
        .add("seconds_dual", s.seconds_dual)
        .add("seconds_placement", s.seconds_placement)
        .add("seconds_improve", s.seconds_improve)
        .add("seconds_relocate", s.seconds_relocate)
        .add("seconds_total", s.seconds_total);
    return o.str();
}

std::string stats_text(const Stats& s) {
    const CleanReport& c = s.clean;
    std::string t;
    char b[512];
    std::snprintf(b, sizeof b, "input      %llu vertices, %llu triangles\n", (unsigned long long)s.input_vertices,
                  (unsigned long long)s.input_triangles);
    t += b;
    std::string cl;
    auto item = [&](uint64_t v, const char* what) {
        if (v == 0) return;
        if (!cl.empty()) cl += ", ";
        cl += std::to_string(v) + " " + what;
    };
    item(c.welded_vertices, "vertices welded");
    item(c.unreferenced_vertices, "unreferenced vertices dropped");
    item(c.degenerate_triangles, "degenerate triangles dropped");
    item(c.duplicate_triangles, "duplicate triangles dropped");
    item(c.nonmanifold_edges_cut, "non-manifold edges cut");
    item(c.nonmanifold_vertices_cut, "non-manifold vertices cut");
    item(c.flipped_triangles, "triangles flipped");
    item(c.non_orientable_components, "non-orientable components");
    item(s.non_orientable_triangles_cut, "triangles cut out of non-orientable bands");
    item(s.small_components_dropped, "small components dropped");
    item(s.holes_filled, "small holes closed");
    std::snprintf(b, sizeof b, "clean      %s -> %llu vertices, %llu triangles (%.3f s)\n",
                  cl.empty() ? "nothing to repair" : cl.c_str(), (unsigned long long)s.cleaned_vertices,
                  (unsigned long long)s.cleaned_triangles, s.seconds_clean);
    t += b;
    if (s.subdivisions > 0 || s.long_edge_splits > 0) {
        std::snprintf(b, sizeof b, "refine     %u long edges split, %u 1:4 subdivisions -> %llu triangles (%.3f s)\n",
                      s.long_edge_splits, s.subdivisions, (unsigned long long)s.refined_triangles, s.seconds_refine);
        t += b;
    }
    std::snprintf(b, sizeof b,
                  "cluster    %u passes, %llu moves, %u connectivity rounds, energy %.6g (%.3f s)\n",
                  s.cluster.passes, (unsigned long long)s.cluster.moves, s.cluster.connectivity_rounds,
                  s.cluster.energy, s.seconds_cluster);
    t += b;
    const DualStats& d = s.dual;
    std::snprintf(b, sizeof b,
                  "dual       %llu clusters at a violation, %llu dissolved and merged back in %u rounds, "
                  "%llu whole-mesh fallbacks (%.3f s)\n",
                  (unsigned long long)d.violations_found, (unsigned long long)d.clusters_dissolved, d.repair_rounds,
                  (unsigned long long)d.fallback_fixes, s.seconds_dual);
    t += b;
    if (d.genus_in >= 0 || d.genus_out >= 0) {
        std::snprintf(b, sizeof b, "topology   genus %lld -> %lld, components %llu -> %llu, handles closed %llu (%llu cut in the repair)\n",
                      (long long)d.genus_in, (long long)d.genus_out, (unsigned long long)d.components_in,
                      (unsigned long long)d.components_out, (unsigned long long)d.handles_closed,
                      (unsigned long long)d.handles_cut);
        t += b;
    }
    if (s.boundary_vertices_placed > 0) {
        std::snprintf(b, sizeof b, "boundary   %u coarse vertices placed on the input's boundary loops\n",
                      s.boundary_vertices_placed);
        t += b;
    }
    std::snprintf(b, sizeof b, "improve    %llu flips, %u smoothing steps (placement %.3f s, improve %.3f s)\n",
                  (unsigned long long)s.flips, s.smoothing_steps, s.seconds_placement, s.seconds_improve);
    t += b;
    if (s.untangle_moves > 0) {
        std::snprintf(b, sizeof b, "untangle   %llu moves of vertices whose ring was folded (the repair's tangles)\n",
                      (unsigned long long)s.untangle_moves);
        t += b;
    }
    if (s.seconds_relocate > 0) {  // the stage ran (Options::relocate_angle_deg)
        std::snprintf(b, sizeof b, "relocate   %llu vertices moved from valence 3-4 to a high-valence fan (%.3f s)\n",
                      (unsigned long long)s.relocations, s.seconds_relocate);
        t += b;
    }
    std::snprintf(b, sizeof b, "library    %.3f s in all\n", s.seconds_total);
    t += b;
    return t;
}

}  // namespace meshcvd
