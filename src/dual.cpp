// The coarse mesh of a clustering (paper, section 6): the dual (6.2) of a clustering made dual-friendly,
// checked, and replaced by a construction that is manifold by design when the check fails.

#include "meshcvd/dual.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <string>

#include "adjacency.hpp"
#include "cluster_memory.hpp"
#include "dual_check.hpp"
#include "dual_internal.hpp"
#include "manifold_repair.hpp"
#include "meshcvd/error.hpp"

namespace meshcvd {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

std::vector<double> triangle_areas(const Mesh& m) {
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    std::vector<double> area;
    huge_assign(area, nt, 0.0);
    const auto& P = m.positions;
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t a = m.triangles[3 * t], b = m.triangles[3 * t + 1], c = m.triangles[3 * t + 2];
        double u[3], w[3];
        for (int k = 0; k < 3; ++k) {
            u[k] = double(P[3 * b + k]) - P[3 * a + k];
            w[k] = double(P[3 * c + k]) - P[3 * a + k];
        }
        double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2], z = u[0] * w[1] - u[1] * w[0];
        area[t] = 0.5 * std::sqrt(x * x + y * y + z * z);
    }
    return area;
}

/// Vertex items (as ACVD): one triangle per input triangle whose corners are in three clusters.
std::vector<uint32_t> dual_of_vertex_clusters(const Mesh& mesh, const std::vector<uint32_t>& label) {
    std::vector<uint32_t> out;
    const auto& T = mesh.triangles;
    for (std::size_t t = 0; t < mesh.num_triangles(); ++t) {
        uint32_t a = label[T[3 * t]], b = label[T[3 * t + 1]], c = label[T[3 * t + 2]];
        if (a == b || b == c || a == c || a == kInvalid || b == kInvalid || c == kInvalid) continue;
        out.insert(out.end(), {a, b, c});
    }
    return out;
}

/// Paper 6.1: each output vertex at the input vertex closest to the area-weighted centroid of its
/// group; a group touching the input boundary takes a boundary vertex so the loops stay on the input's.
/// group_of_vertex[v] lists one group per input vertex (vertex groups) when tri_label is null; otherwise
/// groups are triangle clusters and each triangle offers its three corners.
std::vector<float> closest_vertex_positions(const Mesh& mesh, const Adjacency& adj, uint32_t n,
                                            const std::vector<uint32_t>* vertex_group,
                                            const std::vector<uint32_t>* tri_label,
                                            const std::vector<double>& tri_area, bool has_boundary) {
    const uint32_t nv = adj.num_vertices, nt = adj.num_triangles;
    const auto& P = mesh.positions;
    const auto& T = mesh.triangles;
    std::vector<uint8_t> on_boundary;
    std::vector<uint8_t> touches_boundary(n, 0);
    if (has_boundary) {
        on_boundary.assign(nv, 0);
        for (uint32_t e = 0; e < adj.num_edges; ++e)
            if (adj.edge_degree(e) == 1)
                on_boundary[adj.edge_verts[2 * e]] = on_boundary[adj.edge_verts[2 * e + 1]] = 1;
    }
    // Area-weighted centroid of each group (eq. 6 with uniform density).
    std::vector<double> acc(4 * std::size_t(n), 0.0);
    for (uint32_t t = 0; t < nt; ++t) {
        const uint32_t* c = &T[3 * t];
        if (tri_label) {
            const uint32_t g = (*tri_label)[t];
            if (g >= n) continue;
            const double w = tri_area[t] + 1e-300;
            for (int k = 0; k < 3; ++k)
                acc[4 * g + k] += w * (double(P[3 * c[0] + k]) + P[3 * c[1] + k] + P[3 * c[2] + k]) / 3.0;
            acc[4 * g + 3] += w;
            if (has_boundary && (on_boundary[c[0]] | on_boundary[c[1]] | on_boundary[c[2]]))
                touches_boundary[g] = 1;
        } else {
            const double w = tri_area[t] / 3.0 + 1e-300;
            for (uint32_t i = 0; i < 3; ++i) {
                const uint32_t g = (*vertex_group)[c[i]];
                if (g >= n) continue;
                for (int k = 0; k < 3; ++k) acc[4 * g + k] += w * P[3 * c[i] + k];
                acc[4 * g + 3] += w;
                if (has_boundary && on_boundary[c[i]]) touches_boundary[g] = 1;
            }
        }
    }
    for (uint32_t g = 0; g < n; ++g)
        for (int k = 0; k < 3; ++k) acc[4 * g + k] /= acc[4 * g + 3] > 0 ? acc[4 * g + 3] : 1.0;
    std::vector<double> best(n, 1e300);
    std::vector<uint32_t> best_v(n, kInvalid);
    auto offer = [&](uint32_t g, uint32_t v) {
        if (g >= n || (has_boundary && touches_boundary[g] && !on_boundary[v])) return;
        double d = 0;
        for (int k = 0; k < 3; ++k) {
            const double x = P[3 * v + k] - acc[4 * g + k];
            d += x * x;
        }
        if (d < best[g] || (d == best[g] && v < best_v[g])) {
            best[g] = d;
            best_v[g] = v;
        }
    };
    if (tri_label) {
        for (uint32_t t = 0; t < nt; ++t)
            for (uint32_t i = 0; i < 3; ++i) offer((*tri_label)[t], T[3 * t + i]);
    } else {
        for (uint32_t v = 0; v < nv; ++v) offer((*vertex_group)[v], v);
    }
    std::vector<float> pos(3 * std::size_t(n), 0.0f);
    for (uint32_t g = 0; g < n; ++g) {
        if (best_v[g] == kInvalid) continue;
        for (int k = 0; k < 3; ++k) pos[3 * g + k] = P[3 * best_v[g] + k];
    }
    return pos;
}

bool meets_promise(const DualCheck& c, const InputTopology& in, uint32_t n, bool preserve) {
    if (!c.clean() || c.vertices != n) return false;
    if (c.boundary_loops != in.boundary_loops) return false;
    if (in.boundary_loops == 0 && c.boundary_edges != 0) return false;
    if (c.components != in.components) return false;  // a component lost or split is never wanted
    if (preserve && c.genus != in.genus) return false;
    return true;
}

std::string smallest_n_message(uint64_t n_min, uint32_t n) {
    return "cannot keep the topology with " + std::to_string(n) + " vertices: the smallest N that works is " +
           std::to_string(n_min);
}

}  // namespace

DualResult build_dual(const Mesh& input, const Clustering& clustering, const DualOptions& options) {
    const auto t0 = Clock::now();
    const Adjacency adj = build_adjacency(input);
    const double seconds_adjacency = seconds_since(t0);
    DualResult res = build_dual(input, adj, clustering, options);
    res.stats.seconds_repair += seconds_adjacency;
    return res;
}

DualResult build_dual(const Mesh& input, const Adjacency& adj, const Clustering& clustering,
                      const DualOptions& options) {
    const uint32_t n = clustering.num_clusters;
    const bool tri_items = clustering.items == ItemKind::triangles;
    const std::size_t n_items = tri_items ? input.num_triangles() : input.num_vertices();
    if (n == 0) throw JobError("", "the clustering has no clusters");
    if (clustering.cluster_of_item.size() != n_items)
        throw JobError("", "the clustering does not match the mesh (" +
                               std::to_string(clustering.cluster_of_item.size()) + " labels for " +
                               std::to_string(n_items) + " items)");
    for (std::size_t i = 0; i < n_items; ++i)
        if (clustering.cluster_of_item[i] >= n && clustering.cluster_of_item[i] != kInvalid)
            throw JobError("", "cluster id out of range",
                           (tri_items ? "triangle " : "vertex ") + std::to_string(i));

    DualResult res;
    DualStats& st = res.stats;
    const auto t_repair = Clock::now();
    const InputTopology topo_in = input_topology(input, adj);
    st.genus_in = topo_in.genus;
    st.components_in = topo_in.components;
    if (options.preserve_topology && n < topo_in.min_vertices)
        throw JobError("", smallest_n_message(topo_in.min_vertices, n));
    const std::vector<double> tri_area = triangle_areas(input);

    std::vector<uint32_t> label = clustering.cluster_of_item;
    std::vector<uint32_t> dual_triangles, bad_vertices, unite;
    std::vector<uint8_t> bad_cluster, first_bad;
    if (tri_items) {
        // Step 2: make the clustering dual-friendly, a bounded number of local rounds. Each scan also
        // builds the paper's dual of the clustering scanned.
        const uint32_t max_rounds = options.manifold ? 10 : 0;
        uint64_t fewest = ~uint64_t(0);
        for (uint32_t round = 0;; ++round) {
            ViolationCounts vc = find_violations(input, adj, label, n, !options.preserve_topology,
                                                 &bad_cluster, &bad_vertices, &dual_triangles, &unite);
            if (round == 0) {
                st.violations_found = vc.total();
                first_bad = bad_cluster;
            }
            if (vc.total() == 0 || round == max_rounds) break;
            // Diverging rounds (measured on the shared scans: once the count is 1.5 times its best it
            // never came back to 0) end in the fallback below, which starts from the clustering as given.
            fewest = std::min(fewest, vc.total());
            if (2 * vc.total() > 3 * fewest) break;
            // Not re-minimized afterwards: minimizing eq. 7 again mostly rebuilds the configuration that
            // was just repaired (measured on the shared meshes: the rounds stop converging).
            st.cells_moved += split_bad_regions(input, adj, tri_area, label, n, bad_cluster, unite);
            st.cells_moved += repair_clustering(input, adj, label, n, bad_vertices);
            restore_connected(adj, tri_area, label, n);
            ++st.repair_rounds;
        }
    }
    st.seconds_repair = seconds_since(t_repair);

    const auto t_dual = Clock::now();
    Mesh& out = res.mesh;
    out.triangles = tri_items ? std::move(dual_triangles) : dual_of_vertex_clusters(input, label);
    out.positions.assign(3 * std::size_t(n), 0.0f);
    DualCheck chk = check_dual_mesh(out);
    bool from_groups = false;
    std::vector<uint32_t> group;
    if (options.manifold && !meets_promise(chk, topo_in, n, options.preserve_topology)) {
        // Step 3: the construction that is manifold by design (link-condition contraction), from vertex
        // labels.
        if (!is_oriented_manifold(input, adj))
            throw InputError(
                "",
                "the mesh is not an oriented manifold (clean it first): its coarse mesh cannot be "
                "made manifold");
        const uint32_t nv = adj.num_vertices;
        // From the clustering as given: the repair rounds that did not converge only moved cells around.
        label = clustering.cluster_of_item;
        std::vector<uint32_t> vlabel(nv, kInvalid);
        std::vector<double> vweight(nv, 0.0);
        for (uint32_t v = 0; v < nv; ++v) {
            double best = -1;
            for (uint32_t i = adj.vt_offsets[v]; i < adj.vt_offsets[v + 1]; ++i) {
                const uint32_t t = adj.vt_tris[i];
                vweight[v] += tri_area[t] / 3.0;
                if (tri_items && tri_area[t] > best) {
                    best = tri_area[t];
                    vlabel[v] = label[t];
                }
            }
            // A cluster that is not a disk would contract to a ring: its vertices merge agglomeratively.
            if (tri_items && vlabel[v] < n && !first_bad.empty() && (first_bad[vlabel[v]] & 2))
                vlabel[v] = kInvalid;
            if (!tri_items) vlabel[v] = label[v];
        }
        ContractResult cr = contract_labels(input, adj, vlabel, n, vweight, n);
        if (cr.num_vertices != n) {
            if (cr.num_vertices < n)
                throw JobError("", "N = " + std::to_string(n) + " exceeds the " +
                                       std::to_string(cr.num_vertices) + " vertices of the input");
            throw JobError("", smallest_n_message(cr.num_vertices, n));
        }
        ++st.fallback_fixes;
        out.triangles = std::move(cr.mesh.triangles);
        group = std::move(cr.group);
        from_groups = true;
        chk = check_dual_mesh(out);
        // The contraction keeps the input's topology, so this holds by construction; checked anyway.
        if (!meets_promise(chk, topo_in, n, true))
            throw JobError("", "internal error: the coarse mesh failed its manifold check");
        // The clustering that goes with it.
        if (tri_items) {
            std::vector<uint32_t> count(n, 0);
            for (uint32_t t = 0; t < adj.num_triangles; ++t) {
                uint32_t g = group[input.triangles[3 * t]];
                for (uint32_t i = 0; i < 3; ++i)
                    if (group[input.triangles[3 * t + i]] == label[t]) g = label[t];
                label[t] = g;
                if (g < n) ++count[g];
            }
            for (uint32_t v = 0; v < nv; ++v) {  // a group with no triangle takes one at its vertices
                uint32_t g = group[v];
                if (g >= n || count[g] != 0 || adj.vt_offsets[v] == adj.vt_offsets[v + 1]) continue;
                uint32_t t = adj.vt_tris[adj.vt_offsets[v]];
                if (label[t] < n && count[label[t]] > 1) {
                    --count[label[t]];
                    label[t] = g;
                    ++count[g];
                }
            }
        } else {
            label = group;
        }
    }
    const bool has_boundary = topo_in.boundary_loops > 0;
    out.positions = from_groups
                        ? closest_vertex_positions(input, adj, n, &group, nullptr, tri_area, has_boundary)
                        : closest_vertex_positions(input, adj, n, tri_items ? nullptr : &label,
                                                   tri_items ? &label : nullptr, tri_area, has_boundary);
    st.genus_out = chk.genus;
    st.components_out = chk.components;
    if (st.genus_in >= 0 && st.genus_out >= 0 && st.genus_out < st.genus_in)
        st.handles_closed = uint64_t(st.genus_in - st.genus_out);
    st.seconds_dual = seconds_since(t_dual);
    res.cluster_of_item = std::move(label);
    return res;
}

}  // namespace meshcvd
