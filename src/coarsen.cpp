// The whole job, one stage after the other (see coarsen.hpp). Each stage is a function from plain
// structs to plain structs; this file only sequences them and carries the maps back to the input.

#include "meshcvd/coarsen.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <memory>
#include <string>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <tbb/task_arena.h>
#include <tbb/task_group.h>

#include "adjacency.hpp"
#include "adjacency_components.hpp"
#include "clean_detail.hpp"
#include "boundary_placement.hpp"
#include "closest_point.hpp"
#include "clustering.hpp"
#include "dual_internal.hpp"
#include "improve.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/quality.hpp"
#include "placement.hpp"
#include "relocate.hpp"
#include "untangle.hpp"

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

// A non-orientable component (a Moebius-like band: clean leaves it as it is) cannot give an oriented
// output. Orient it along a breadth-first spanning tree and drop the triangles on the far side of each
// edge where that orientation conflicts: the band is cut open along that seam. Returns triangles dropped.
uint64_t cut_non_orientable(Mesh& m, std::vector<uint32_t>& tri_origin, std::vector<uint32_t>& vert_of_input) {
    const Adjacency adj = build_adjacency(m);
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    const uint32_t* T = m.triangles.data();
    std::vector<uint8_t> flip(nt, 0), seen(nt, 0), drop(nt, 0);
    std::vector<uint32_t> queue;
    // +1 when triangle t runs a -> b, -1 when it runs b -> a.
    auto dir = [&](uint32_t t, uint32_t a, uint32_t b) {
        for (int i = 0; i < 3; ++i)
            if (T[3 * t + i] == a && T[3 * t + (i + 1) % 3] == b) return 1;
        return -1;
    };
    for (uint32_t s = 0; s < nt; ++s) {
        if (seen[s]) continue;
        seen[s] = 1;
        queue.assign(1, s);
        for (size_t q = 0; q < queue.size(); ++q) {
            const uint32_t t = queue[q];
            if (drop[t]) continue;
            for (int i = 0; i < 3; ++i) {
                const uint32_t nb = adj.tri_neighbors[3 * t + i];
                if (nb == kInvalid) continue;
                const uint32_t a = T[3 * t + i], b = T[3 * t + (i + 1) % 3];
                const int et = flip[t] ? -1 : 1;           // t runs a -> b (as oriented)
                const uint8_t want = dir(nb, a, b) == et;  // nb must run b -> a
                if (!seen[nb]) {
                    seen[nb] = 1;
                    flip[nb] = want;
                    queue.push_back(nb);
                } else if (flip[nb] != want && !drop[nb]) {
                    drop[nb] = 1;
                }
            }
        }
    }
    std::vector<uint8_t> keep(nt);
    uint64_t dropped = 0;
    for (uint32_t t = 0; t < nt; ++t) {
        keep[t] = !drop[t];
        dropped += drop[t];
        if (flip[t]) std::swap(m.triangles[3 * t + 1], m.triangles[3 * t + 2]);
    }
    std::vector<uint32_t> vmap;
    m = keep_triangles(m, keep, tri_origin, vmap);
    for (auto& v : vert_of_input)
        if (v != kInvalid) v = vmap[v];
    return dropped;
}

// Holes much smaller than the output's edge length (pin-holes of scans, the slits left where clean cut
// non-manifold edges apart) cannot stay holes in the coarse mesh: each output loop needs at least three
// vertices. Unless the topology is to be kept, close each boundary loop shorter than `max_perimeter`
// with a fan around its centroid (oriented to match: every boundary edge a -> b gets the triangle
// b, a, centre). Clean's output is manifold, so every loop is a simple cycle. Returns loops closed.
// `boundary` flags the half-edges of m on an edge of one triangle (boundary_half_edges(); empty: none).
uint64_t fill_small_holes(Mesh& m, double max_perimeter, std::vector<uint32_t>& tri_origin,
                          const std::vector<uint8_t>& boundary) {
    if (boundary.empty()) return 0;
    const uint32_t nt = static_cast<uint32_t>(m.num_triangles());
    // next[a] = b for the boundary half-edge a -> b (one per boundary vertex of a manifold mesh).
    std::vector<uint32_t> next(m.num_vertices(), kInvalid);
    for (uint32_t h = 0; h < 3 * nt; ++h) {
        if (!boundary[h]) continue;
        const uint32_t t = h / 3, i = h % 3;
        const uint32_t a = m.triangles[3 * t + i], b = m.triangles[3 * t + (i + 1) % 3];
        if (next[a] != kInvalid) return 0;  // not a simple boundary (should not happen after clean)
        next[a] = b;
    }
    auto pos = [&](uint32_t v, int k) { return static_cast<double>(m.positions[3ull * v + k]); };
    std::vector<uint8_t> done(m.num_vertices(), 0);
    std::vector<uint32_t> loop;
    uint64_t filled = 0;
    for (uint32_t s = 0; s < next.size(); ++s) {
        if (next[s] == kInvalid || done[s]) continue;
        loop.clear();
        double perimeter = 0;
        bool closed = false;
        for (uint32_t v = s; !done[v]; v = next[v]) {
            done[v] = 1;
            loop.push_back(v);
            const uint32_t w = next[v];
            if (w == kInvalid) break;
            double d2 = 0;
            for (int k = 0; k < 3; ++k) d2 += (pos(w, k) - pos(v, k)) * (pos(w, k) - pos(v, k));
            perimeter += std::sqrt(d2);
            if (w == s) {
                closed = true;
                break;
            }
        }
        if (!closed || loop.size() < 3 || perimeter >= max_perimeter) continue;
        double c[3] = {0, 0, 0};
        for (uint32_t v : loop)
            for (int k = 0; k < 3; ++k) c[k] += pos(v, k) / loop.size();
        const uint32_t centre = static_cast<uint32_t>(m.num_vertices());
        for (int k = 0; k < 3; ++k) m.positions.push_back(static_cast<float>(c[k]));
        for (uint32_t v : loop) {
            m.triangles.push_back(next[v]);
            m.triangles.push_back(v);
            m.triangles.push_back(centre);
            tri_origin.push_back(kInvalid);
        }
        ++filled;
    }
    return filled;
}

// Cross product (b - a) x (c - a) of triangle t, in double: twice its area as a vector.
void triangle_cross(const Mesh& m, size_t t, double n[3]) {
    const float* a = &m.positions[3 * m.triangles[3 * t]];
    const float* b = &m.positions[3 * m.triangles[3 * t + 1]];
    const float* c = &m.positions[3 * m.triangles[3 * t + 2]];
    double u[3], w[3];
    for (int k = 0; k < 3; ++k) {
        u[k] = double(b[k]) - a[k];
        w[k] = double(c[k]) - a[k];
    }
    n[0] = u[1] * w[2] - u[2] * w[1];
    n[1] = u[2] * w[0] - u[0] * w[2];
    n[2] = u[0] * w[1] - u[1] * w[0];
}

double mesh_area(const Mesh& m) {
    double area = 0;
    for (size_t t = 0; t < m.num_triangles(); ++t) {
        double n[3];
        triangle_cross(m, t, n);
        area += 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    }
    return area;
}

bool zero_area(const Mesh& m, size_t t) {
    double n[3];
    triangle_cross(m, t, n);
    return n[0] == 0 && n[1] == 0 && n[2] == 0;
}

// The promise excludes zero-area triangles, but placement can put two clusters' vertices on one
// input vertex, or three on one line of a flat part. Move the vertices of such triangles to their
// cluster's projected centroid, then, where still needed, a little towards their neighbours' centroid.
// Returns vertices moved.
uint64_t fix_zero_area(Mesh& out, const std::vector<float>& projected) {
    uint64_t moved = 0;
    for (int round = 0; round < 8; ++round) {
        std::vector<uint32_t> bad;
        for (size_t t = 0; t < out.num_triangles(); ++t)
            if (zero_area(out, t))
                for (int c = 0; c < 3; ++c) bad.push_back(out.triangles[3 * t + c]);
        if (bad.empty()) break;
        std::sort(bad.begin(), bad.end());
        bad.erase(std::unique(bad.begin(), bad.end()), bad.end());
        if (round == 0 && !projected.empty()) {
            for (uint32_t v : bad) std::copy(&projected[3ull * v], &projected[3ull * v] + 3, &out.positions[3ull * v]);
        } else {
            // Neighbour centroids, from the triangles around each bad vertex.
            std::vector<double> sum(3 * bad.size(), 0.0);
            std::vector<uint32_t> cnt(bad.size(), 0);
            for (size_t t = 0; t < out.num_triangles(); ++t)
                for (int c = 0; c < 3; ++c) {
                    auto it = std::lower_bound(bad.begin(), bad.end(), out.triangles[3 * t + c]);
                    if (it == bad.end() || *it != out.triangles[3 * t + c]) continue;
                    const size_t i = it - bad.begin();
                    for (int d = 1; d < 3; ++d)
                        for (int k = 0; k < 3; ++k) sum[3 * i + k] += out.positions[3ull * out.triangles[3 * t + (c + d) % 3] + k];
                    cnt[i] += 2;
                }
            const double f = 0.02 * (round + 1);
            for (size_t i = 0; i < bad.size(); ++i)
                for (int k = 0; k < 3; ++k) {
                    float& x = out.positions[3ull * bad[i] + k];
                    x = static_cast<float>(x + f * (sum[3 * i + k] / cnt[i] - x));
                }
        }
        moved += bad.size();
    }
    return moved;
}

// Hands the free pages of malloc's heap back to the system. Freed blocks inside the heap stay resident
// (glibc only trims its top), and Embree maps the closest-point index afresh rather than reusing them:
// without this, the index and the improve stage sit on top of the clustering's freed arrays (torus 1M ->
// 100 000: 250 MB peak, 60 MB above the clustering's own; with it 184 MB, the clustering's peak). The
// pages the later stages touch again are few (their arrays are per output vertex, plus the index).
void release_free_memory() {
#if defined(__GLIBC__)
    malloc_trim(0);
#endif
}

// An index map (work triangle -> input triangle, input vertex -> work vertex) that is usually the
// identity: nothing dropped, cut or added. Then it is kept as its length alone, not as an array that
// would sit under the clustering's peak (4 B per triangle and 2 per triangle for the vertices).
struct IndexMap {
    std::vector<uint32_t> map;  // the map, unless identity
    bool identity = false;
    std::size_t size = 0;       // of the identity

    // `n`: the length of the identity if the map is empty (clean's way of saying identity).
    void compress(std::size_t n) {
        if (map.empty()) {
            identity = true;
            size = n;
            return;
        }
        for (std::size_t i = 0; i < map.size(); ++i)
            if (map[i] != i) return;
        identity = true;
        size = map.size();
        std::vector<uint32_t>().swap(map);
    }
    // The map as an array, for the stages that change it.
    std::vector<uint32_t>& expand() {
        if (identity) {
            map.resize(size);
            for (std::size_t i = 0; i < size; ++i) map[i] = static_cast<uint32_t>(i);
            identity = false;
        }
        return map;
    }
};

// The closest-point index over the final work mesh (placement, improve), built where it is first
// needed (get()) or, given more than one thread, as a task started now in the caller's arena: the index
// depends on the work mesh alone, so a second thread builds it while the dual-friendly repair and the
// dual run (whose serial parts, the repair's above all, would leave that thread idle), and get()'s wait
// helps with the rest of the build. Started after the clustering, not before it: its arrays (22 MB at
// 1M triangles) then take the place of the clustering's freed ones (peak RSS unchanged, torus 1M ->
// 10 000 and Dragon -> 20 000), while before the clustering they add to its peak (154 -> 179 MB at the
// torus). The index answers the same whatever its BVH or the threads that built it (ties go to the
// lower triangle, closest_point.hpp), so the output is the same.
class IndexBuild {
public:
    IndexBuild(const Mesh& work, int concurrency) : work_(work) {
        if (concurrency > 1) {
            group_ = std::make_unique<tbb::task_group>();
            group_->run([this] { build(); });
        }
    }
    ~IndexBuild() { wait(); }
    IndexBuild(const IndexBuild&) = delete;
    IndexBuild& operator=(const IndexBuild&) = delete;
    ClosestPointIndex& get() {
        wait();
        if (!index_ && !error_) build();
        if (error_) std::rethrow_exception(error_);
        return *index_;
    }

private:
    void wait() {
        if (!group_) return;
        group_->wait();
        group_.reset();
    }
    void build() {
        try {
            // Low build quality: half the build time of medium for the same query speed here
            // (closest_point.cpp). Borrowing `work`'s arrays (it outlives the index, unchanged): no copy
            // (12 to 18 B per triangle).
            index_ = std::make_unique<ClosestPointIndex>(work_, IndexQuality::low, ClosestPointIndex::Borrow{});
        } catch (...) {
            error_ = std::current_exception();  // rethrown by get(), in the caller's thread
        }
    }
    const Mesh& work_;
    std::unique_ptr<ClosestPointIndex> index_;
    std::exception_ptr error_;
    std::unique_ptr<tbb::task_group> group_;
};

}  // namespace

// Refine below this share of options.min_items_per_vertex (see the refine stage).
constexpr double kRefineSlack = 0.98;

// `owned`, when given, is `input` itself, handed over by the caller: the clean-up takes over its arrays
// where they pass unchanged (no copy, no fresh pages), and what is left is released after it, so it does
// not sit under the clustering's peak (12 B per triangle and 12 per vertex).
Result coarsen_impl(const Mesh& input, Mesh* owned, const Options& options) {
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
        throw JobError("", "N = " + std::to_string(n) + " is too small: the smallest N that gives a mesh is 4");

    // clean
    auto t = Clock::now();
    report(options, "clean", 0);
    CleanOptions copt = options.clean_options;
    if (!options.clean) {
        copt.weld = copt.drop_unreferenced = copt.drop_degenerate = copt.drop_duplicates = false;
        copt.split_nonmanifold = copt.orient = false;
    }
    copt.min_component_share = 0;
    // Clean hands out the adjacency of its output when it has it anyway (a manifold input).
    Adjacency adj0;
    Components comps;
    CleanResult cleaned = detail::clean(input, copt, &adj0, &comps, true, owned);
    if (owned) *owned = Mesh();  // from here on only st.input_* describe the input
    st.clean = cleaned.report;
    Mesh work = std::move(cleaned.mesh);
    IndexMap tri_map, vert_map;
    tri_map.map = std::move(cleaned.triangle_origin);        // work triangle -> input triangle
    vert_map.map = std::move(cleaned.vertex_of_input_vertex);  // input v -> work v
    tri_map.compress(work.num_triangles());
    vert_map.compress(st.input_vertices);
    if (work.num_triangles() == 0) throw InputError("", "no triangles left after clean-up (all degenerate)");
    // Cutting a non-orientable band leaves dangling pieces: clean them again (no welding, or the cut
    // would close), a bounded number of times.
    uint64_t non_orientable = st.clean.non_orientable_components;
    for (int round = 0; round < 4 && options.clean && copt.orient && non_orientable > 0; ++round) {
        adj0 = Adjacency();
        comps = Components();
        std::vector<uint32_t>& tri_origin = tri_map.expand();
        std::vector<uint32_t>& vert_of_input = vert_map.expand();
        st.non_orientable_triangles_cut += cut_non_orientable(work, tri_origin, vert_of_input);
        CleanOptions again = copt;
        again.weld = false;
        CleanResult c2 = clean(work, again);
        for (auto& o : c2.triangle_origin) o = tri_origin[o];
        tri_origin = std::move(c2.triangle_origin);
        for (auto& v : vert_of_input)
            if (v != kInvalid) v = c2.vertex_of_input_vertex[v];
        work = std::move(c2.mesh);
        non_orientable = c2.report.non_orientable_components;
        st.clean.vertex_copies += c2.report.vertex_copies;
        if (work.num_triangles() == 0) throw InputError("", "no triangles left after cutting non-orientable parts");
    }

    // Small components: those whose area share of N is below min_component_vertices are dropped
    // (floating specks of scans), unless the user keeps them.
    // One adjacency gives the components and, when nothing is dropped, filled or refined, serves the
    // clustering too.
    if (adj0.num_triangles == 0) adj0 = build_adjacency(work);
    if (comps.count == 0) comps = triangle_components(work, adj0);
    const bool fill_holes = options.clean && options.fill_small_holes && !options.preserve_topology;
    std::vector<uint8_t> boundary;  // for fill_small_holes
    if (fill_holes) boundary = boundary_half_edges(adj0);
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
            // Whole components go: with at most two triangles per edge (both in one component, as no
            // triangle has a repeated index), the kept half-edges keep their edge degree, hence their
            // boundary flag.
            bool degree_kept = true;
            for (uint32_t e = 0; e < adj0.num_edges && degree_kept; ++e) degree_kept = adj0.edge_degree(e) <= 2;
            for (size_t i = 0; i < work.num_triangles() && degree_kept; ++i) {
                const uint32_t* v = &work.triangles[3 * i];
                degree_kept = v[0] != v[1] && v[1] != v[2] && v[0] != v[2];
            }
            if (degree_kept && !boundary.empty()) {
                std::vector<uint8_t> kept_boundary;
                kept_boundary.reserve(3 * (keep.size() - dropped_tris));
                for (size_t i = 0; i < keep.size(); ++i)
                    if (keep[i])
                        for (int c = 0; c < 3; ++c) kept_boundary.push_back(boundary[3 * i + c]);
                boundary.swap(kept_boundary);
            }
            std::vector<uint32_t> vmap;
            work = keep_triangles(work, keep, tri_map.expand(), vmap);
            adj0 = Adjacency();
            if (!degree_kept && fill_holes) boundary = boundary_half_edges(build_adjacency(work));
            for (auto& v : vert_map.expand())
                if (v != kInvalid) v = vmap[v];
            st.small_components_dropped = dropped;
            st.small_component_triangles_dropped = dropped_tris;
        } else if (options.keep_small_components && comps.count * 4ull > n) {
            throw JobError("", "N = " + std::to_string(n) + " is too small to keep all " +
                                   std::to_string(comps.count) + " components: the smallest N is " +
                                   std::to_string(comps.count * 4ull));
        }
    }
    // Close holes too small to stay holes at this N (paper 6.3: the clustering filters small topology).
    if (fill_holes && !boundary.empty()) {
        const double edge = std::sqrt(2.0 * mesh_area(work) / (std::sqrt(3.0) * n));
        st.holes_filled = fill_small_holes(work, 3.0 * edge, tri_map.expand(), boundary);
        if (st.holes_filled > 0) adj0 = Adjacency();
    }
    // Neither is read again: released before the clustering's peak (4 + 3 B per triangle).
    comps = Components();
    std::vector<uint8_t>().swap(boundary);
    st.cleaned_vertices = work.num_vertices();
    st.cleaned_triangles = work.num_triangles();
    st.seconds_clean = since(t);

    // refine (if coarse): the clustering needs many items per cluster (paper, section 3).
    t = Clock::now();
    const uint64_t num_items = options.items == ItemKind::triangles ? work.num_triangles() : work.num_vertices();
    // A shortfall of a few percent changes nothing measurable, while refining costs a pass over the mesh
    // and a new adjacency (1M torus -> 100 000, 999 856 triangles: refined 52.87 degrees mean min angle,
    // Q avg .9177; N = 99 985, not refined, 52.89 and .9179; 0.15 s and 50 MB saved). So refine below
    // 98% of the bar, then up to the full bar.
    if (num_items < kRefineSlack * options.min_items_per_vertex * n) {
        report(options, "refine", 0);
        RefineOptions ropt;
        // Vertex items: a closed triangle mesh has about two triangles per vertex.
        double per = options.items == ItemKind::triangles ? 1.0 : 2.0;
        ropt.min_triangles = static_cast<uint64_t>(std::ceil(options.min_items_per_vertex * n * per));
        ropt.max_triangles = options.max_triangles;
        const size_t nv_before = work.num_vertices();
        adj0 = Adjacency();
        RefineResult r = refine(work, ropt);
        st.long_edge_splits = r.long_edge_splits;
        st.subdivisions = r.subdivisions;
        const std::vector<uint32_t>& tri_origin = tri_map.expand();
        for (auto& o : r.triangle_origin) o = tri_origin[o];
        tri_map.map = std::move(r.triangle_origin);
        work = std::move(r.mesh);
        (void)nv_before;  // refine keeps the first nv_before vertices as they were (vertex maps stay valid)
    }
    st.refined_triangles = work.num_triangles();
    st.seconds_refine = since(t);

    // cluster (paper, 5.1 to 5.5); the adjacency serves the dual too.
    t = Clock::now();
    report(options, "adjacency", 0);
    const bool reuse = adj0.num_triangles == work.num_triangles() && adj0.num_triangles > 0;
    Adjacency adj = reuse ? std::move(adj0) : build_adjacency(work);
    // The boundary half-edges (for the boundary placement) are all that the rest of the pipeline needs
    // from the edge -> triangle lists and the triangle -> edge table: listed now, and those two dropped
    // before the clustering, ~24 B per input triangle off its peak and the dual's (issue #6).
    const std::vector<uint32_t> input_boundary = boundary_half_edge_list(adj);  // empty when closed
    drop_edge_lists(adj);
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

    // From here on `work` does not change: its closest-point index (placement, improve) is built while
    // the dual runs, given a second thread (see IndexBuild).
    const int concurrency = options.threads > 0 ? options.threads : tbb::this_task_arena::max_concurrency();
    IndexBuild index_build(work, concurrency);

    // dual-friendly repair + dual (paper, 6.2)
    t = Clock::now();
    report(options, "dual", 0);
    DualOptions dopt;
    dopt.manifold = options.manifold;
    dopt.preserve_topology = options.preserve_topology;
    dopt.cut_small_handles = options.cut_small_handles;
    dopt.placement = options.placement;
    // Placement (below) sets every vertex the dual places (the dual still places those of the fallback).
    dopt.place_vertices = false;
    DualResult dual = build_dual(work, adj, clustering.items, clustering.num_clusters,
                                 std::move(clustering.cluster_of_item), dopt);
    st.dual = dual.stats;
    // Nothing after the dual reads the adjacency or the clustering: released here, so that placement and
    // improve do not run on top of them (about 60 B per input triangle). The index, built meanwhile,
    // stays below the clustering's own peak (see IndexBuild).
    // Except its vertex -> triangle lists: the closest-point walks (placement, improve) need exactly
    // these (adopt_walk_lists), which would otherwise be built again on fresh pages.
    std::vector<uint32_t> walk_offsets = std::move(adj.vt_offsets), walk_tris = std::move(adj.vt_tris);
    adj = Adjacency();
    clustering = Clustering();
    if (options.trim_heap) release_free_memory();
    st.seconds_dual = since(t);

    // place vertices (6.1 or better)
    t = Clock::now();
    report(options, "place", 0);
    ClosestPointIndex& index = index_build.get();
    index.adopt_walk_lists(std::move(walk_offsets), std::move(walk_tris));
    Mesh out = std::move(dual.mesh);
    // The input triangle under each placed vertex: improve's first warm starts (improve checks them, so
    // the vertices the lines below move elsewhere are simply looked up again).
    std::vector<uint32_t> feet;
    {
        std::vector<float> placed = place_vertices(work, options.items, dual.cluster_of_item, n, options.placement,
                                                   &index, options.threads, &feet);
        // A cluster can end without items where the dual fell back to contracting the input (its vertex
        // is then an input vertex the contraction kept): keep the dual's own position for it.
        std::vector<uint8_t> has_items(n, 0);
        for (uint32_t c : dual.cluster_of_item)
            if (c != kInvalid) has_items[c] = 1;
        for (uint32_t c = 0; c < n; ++c)
            if (!has_items[c]) std::copy(&out.positions[3ull * c], &out.positions[3ull * c] + 3, &placed[3ull * c]);
        // Open inputs: the coarse boundary vertices go onto the input's boundary loops (issue #4). The
        // quadric point of a cluster at a hole lies inside the surface, so the output loops shrank
        // into the holes: bunny_zipper -> 300 had its boundary vertices 2-3.5% of the diagonal off the
        // input's boundary, the random square's none on its sides. Measured with boundary sliding
        // (below): Hausdorff bunny -> 300 4.15% -> 4.00%, -> 2000 1.49% -> 0.86%, face_scan -> 300
        // 3.04% -> 1.81%, camelhead -> 300 3.62% -> 2.52%; closed inputs are untouched.
        st.boundary_vertices_placed =
            place_boundary_vertices(work, options.items, dual.cluster_of_item, input_boundary, out, placed);
        out.positions = std::move(placed);
    }
    st.seconds_placement = since(t);

    // improve (flips, smoothing); the stages after it that move vertices run only when it does.
    t = Clock::now();
    const bool clean_up = options.flip_passes > 0 || options.smoothing_steps > 0;
    if (clean_up) {
        report(options, "improve", 0);
        ImproveOptions iopt;
        iopt.flip_passes = options.flip_passes;
        iopt.smoothing_steps = options.smoothing_steps;
        // With the boundary vertices on the input's boundary (above), sliding them along it keeps them
        // there and is better than holding them: mean min angle +0.07 to +0.2 degree on bunny_zipper,
        // face_scan, camelhead and lion at N = 300 and 2000, the Hausdorff distance within 0.005%.
        iopt.slide_boundaries = true;
        ImproveStats is = improve_mesh(out, index, iopt, options.threads, &feet);
        st.flips = is.flips;
        st.smoothing_steps = is.smoothing_steps;
    }
    // Open inputs: the rim vertices' clusters reach up to a cluster's width from the rim, which only
    // the fans from the rim cover; an interior neighbour moves towards a rim cluster's farthest point
    // where that is farther than the interior's (boundary_placement.hpp). Measured (seed 0):
    // bunny_zipper -> 300 Hausdorff 3.99% -> 3.68% (one vertex moved; mean min angle 50.35 -> 50.36;
    // seed 1 4.05% -> 3.33%); face_scan, camelhead, lion, truck, dragon_vrip(_res2, _res4), beast at
    // 300 and 2000 and bunny_zipper -> 2000 unchanged, ogre -> 300 3.359% -> 3.365%.
    if (!input_boundary.empty() && clean_up)
        cover_boundary_clusters(work, options.items, dual.cluster_of_item, index, out);
    // Open inputs: a rim vertex at a poor triangle slides along the input's boundary loop to where its
    // ring's smallest angle is largest (boundary_placement.hpp). improve's own boundary moves go along
    // the chord of the two rim neighbours and hold every vertex where the coarse rim turns by more than
    // the feature angle, which on a hole of 4-6 coarse edges is nearly all of them: bunny_zipper ->
    // 300's worst triangles sat there (min angle / mean min / Q avg / Hausdorff %, seed 0: 16.52 /
    // 51.32 / .893 / 3.394 -> 22.13 / 51.42 / .894 / 3.394; seed 1: 17.37 / 50.66 / .885 / 3.700 ->
    // 21.35 / 50.75 / .887 / 3.702; seed 2: 14.10 / 50.04 / .878 / 3.672 -> 19.65 / 50.19 / .879 /
    // 3.606; seeds 3 and 4 the same min angle, mean min +0.09 / -0.07; seed 5 min 7.69 -> 9.32, H
    // 3.515 -> 3.416: their worst triangles are folds the input's own lips make at the holes);
    // bunny_zipper -> 2000 Hausdorff 0.945 -> 0.861, face_scan -> 2000 min 32.18 -> 32.52, ogre ->
    // 300 mean min 49.22 -> 49.10 (Hausdorff 3.829 -> 3.843); camelhead, lion at 300 and 2000 and ogre
    // -> 2000 unchanged. Closed inputs never get here (the torus, the six other shared cases: the
    // same bytes). Tried: freeing improve's held rim vertices (its chord-and-project slide) lifts the
    // Hausdorff distance over ACVD's (seed 2: 4.37%); evening the rim by arc length at placement,
    // mixed (seed 0 min 19.9, seed 5 4.24%); this slide inside improve before its polish: seed 2 4.32%.
    if (!input_boundary.empty() && clean_up) {
        slide_rim_vertices(work, input_boundary, index, out);
        // Then flips at the rim that improve's normal test refused (the rim's pairs bend by 90 degrees
        // and more where a scan's lips curl into its holes), on flip_rim_edges()' terms, and the slide
        // again where they flipped. Measured (min angle / mean min / Hausdorff %): bunny_zipper -> 300
        // seed 0 22.13 / 51.42 / 3.394 -> 22.13 / 51.46 / 3.394, seed 1 21.35 / 50.75 / 3.702 -> 23.13
        // / 50.82 / 3.356, seed 2 the same, seeds 3 and 4 mean min +0.08, seed 5 the same; face_scan
        // -> 2000 min 32.52 -> 35.18, bunny_zipper -> 2000 mean min 52.63 -> 52.65; camelhead, lion,
        // ogre at 300 and 2000, face_scan -> 300 unchanged. A gain of 0.02 instead of 0.05: seed 2 min
        // 19.65 -> 18.87; more rounds of flips and slides: the same meshes.
        if (flip_rim_edges(index, out) > 0) slide_rim_vertices(work, input_boundary, index, out);
    }
    // Untangle (issue #4): where the manifold repair merged dissolved clusters back, the input's tiny
    // handles survive as tubes of small clusters whose rings are folded flat, so improve's fold test
    // refuses every move there; those vertices move in space, near the input (untangle.hpp).
    // Measured (seed 0, bench/quality_table.sh): Dragon -> 20000 min angle 1.20 -> 21.18, mean min
    // 53.45 -> 53.49, Hausdorff 0.770% unchanged; fandisk -> 2000 28.06 -> 30.10; horse -> 5000 26.80
    // -> 28.07; bunny_zipper -> 300 mean min 50.36 -> 50.41; igea, elephant, max_planck unchanged (bytes).
    if (clean_up)
        st.untangle_moves = untangle_mesh(out, index, UntangleOptions()).moves;
    // Crease relocations (issue #4): the clusters straddling a crease put more vertices on it than a
    // row beside it has (fandisk -> 2000: crease edges 0.162 long against 0.190 elsewhere), so some crease
    // vertices keep a side of two triangles (two 90-degree corners) that no flip or smoothing can fix. Such a
    // vertex is collapsed along the crease and re-inserted at the nearest fan of valence >= 7, then only
    // those neighbourhoods are cleaned up again, never below the mesh's smallest angle (relocate.hpp).
    // Measured (seed 0, min angle / mean min angle / Q avg / Hausdorff %): fandisk -> 2000 31.87 -> 35.30
    // / 51.39 -> 52.22 / .896 -> .909 / .965 -> .956 (seed 1: 30.51 -> 30.85 / 51.40 -> 51.95 / .896 -> .906
    // / 1.027 =; seed 2: 31.78 -> 35.04 / 51.64 -> 52.28 / .900 -> .911 / 1.039 -> 1.019). Only along sharp
    // edges of the input (relocate.cpp on_sharp_input_edge()): on organic shapes a coarse bend is no crease,
    // and relocating there raised the Hausdorff distance (seed 0, -> 2000: bunny_pmp_closed .757 -> .997,
    // horse 1.304 -> 1.486, bunny_zipper .945 -> .972, rocker_arm .819 -> .846; now the figures of no
    // relocation, bunny_pmp_closed and horse byte-identical), as on elephant -> 2000 (35.13 -> 35.04
    // / 52.46 -> 52.40: its small gain was at such bends) and the other five shared cases.
    std::vector<Relocation> crease_relocations;
    if (clean_up) {
        ImproveOptions again;
        again.flip_passes = std::min(options.flip_passes, 4u);
        again.smoothing_steps = std::min(options.smoothing_steps, 4u);
        again.slide_boundaries = true;
        st.relocations +=
            relocate_creases_and_clean(out, index, again, options.threads, &crease_relocations).relocations;
    }
    const double seconds_improve = since(t);

    // relocate (issue #4, off by default): a vertex of valence 3-4 at a triangle still under
    // relocate_angle_deg is collapsed and re-inserted in the fan of a vertex of valence >= 7 (N and
    // topology kept, relocate.hpp); a shorter clean-up then smooths again. Measured on the seven
    // shared cases (bench/quality_table.sh): at 30 degrees no candidate passes the tests (the Dragon's
    // worst triangles sit at a thin spike's tip and at creases, which relocate holds); at 60, 0-25
    // vertices move per case and the angle gains (horse min 18.4 -> 26.8, igea 32.9 -> 34.1, mean
    // min +0.05 to +0.1) are those of the second clean-up alone (run with the relocations left out:
    // within 0.01 degree; run on every case it lifts max_planck's Hausdorff 1.01% -> 1.16%, over
    // ACVD's 1.07%), while the relocations lift igea's Hausdorff 0.299% -> 0.313%. Before the
    // clean-up, driven by valence alone (136 Dragon vertices, 3394 at torus -> 100 000): mean min
    // angle -0.12 to +0.10 degree per case, elephant's min angle 34.6 -> 28.9, torus 53.42 -> 53.37.
    t = Clock::now();
    std::vector<Relocation> relocations;
    if (options.relocate_angle_deg > 0 && clean_up) {
        report(options, "relocate", 0);
        RelocateOptions ropt;
        ropt.target_angle_deg = options.relocate_angle_deg;
        const RelocateStats rs = relocate_vertices(out, &index, ropt, &relocations);
        st.relocations += rs.relocations;
        if (rs.relocations > 0) {
            ImproveOptions again;
            again.flip_passes = std::min(options.flip_passes, 4u);
            again.smoothing_steps = std::min(options.smoothing_steps, 4u);
            const ImproveStats is = improve_mesh(out, index, again, options.threads);
            st.flips += is.flips;
        }
        st.seconds_relocate = since(t);
    }
    t = Clock::now();
    {
        bool any = false;
        for (size_t k = 0; k < out.num_triangles() && !any; ++k) any = zero_area(out, k);
        if (any) {
            std::vector<float> projected = options.placement == Placement::project
                                               ? std::vector<float>()
                                               : place_vertices(work, options.items, dual.cluster_of_item, n,
                                                                Placement::project, &index, options.threads);
            st.degenerate_fixes = fix_zero_area(out, projected);
        }
    }
    st.seconds_improve = seconds_improve + since(t);

    // The promise is checked, never assumed: a mesh that breaks it is not returned.
    {
        const Topology check = check_topology(out);
        std::string broken;
        if (!check.manifold) broken = "it is not manifold";
        else if (!check.oriented) broken = "its orientation is not consistent";
        else if (check.degenerate_triangles > 0)
            broken = std::to_string(check.degenerate_triangles) + " triangles have zero area";
        else if (check.duplicate_triangles > 0)
            broken = std::to_string(check.duplicate_triangles) + " triangles are duplicates";
        else if (check.unreferenced_vertices > 0)
            broken = std::to_string(check.unreferenced_vertices) + " vertices are unused";
        if (!broken.empty())
            throw JobError("", "cannot build a valid mesh with " + std::to_string(n) + " vertices from this input: " +
                                   broken + " (try another N or --seed)");
    }

    if (!crease_relocations.empty())
        reassign_relocated_items(work, options.items, out, crease_relocations, dual.cluster_of_item);
    // The items of relocated vertices follow them (relocate.hpp: collapse target, nearer fan half).
    if (!relocations.empty())
        reassign_relocated_items(work, options.items, out, relocations, dual.cluster_of_item);

    // Cluster of every input item.
    if (options.items == ItemKind::triangles && tri_map.identity) {
        result.cluster_of_item = std::move(dual.cluster_of_item);
    } else if (options.items == ItemKind::vertices && vert_map.identity) {
        // Vertices added after clean (hole centres) come after the input's.
        result.cluster_of_item.assign(dual.cluster_of_item.begin(), dual.cluster_of_item.begin() + st.input_vertices);
    } else if (options.items == ItemKind::triangles) {
        const std::vector<uint32_t>& tri_origin = tri_map.expand();
        result.cluster_of_item.assign(st.input_triangles, kInvalid);
        // An input triangle refined into several takes the cluster of its first piece.
        for (size_t w = 0; w < tri_origin.size(); ++w) {
            uint32_t o = tri_origin[w];
            if (o == kInvalid) continue;  // a triangle that closes a hole
            if (result.cluster_of_item[o] == kInvalid) result.cluster_of_item[o] = dual.cluster_of_item[w];
        }
    } else {
        const std::vector<uint32_t>& vert_of_input = vert_map.expand();
        result.cluster_of_item.assign(st.input_vertices, kInvalid);
        for (size_t v = 0; v < st.input_vertices; ++v)
            if (vert_of_input[v] != kInvalid) result.cluster_of_item[v] = dual.cluster_of_item[vert_of_input[v]];
    }
    result.mesh = std::move(out);
    st.seconds_total = since(t_start);
    report(options, "done", 1);
    return result;
}

Result coarsen(const Mesh& mesh, const Options& options) { return coarsen_impl(mesh, nullptr, options); }

Result coarsen(Mesh&& mesh, const Options& options) {
    Mesh owned = std::move(mesh);
    return coarsen_impl(owned, &owned, options);
}

}  // namespace meshcvd
