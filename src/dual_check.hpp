#pragma once
// Internal: the end-state check of the coarse mesh (the promise of build_dual) and the cheap topology
// of a cleaned input read off its adjacency. Sort-based, no hashing; the output is small (2N triangles).

#include <cstdint>
#include <vector>

#include "adjacency.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd {

struct DualCheck {
    uint64_t vertices = 0, triangles = 0, edges = 0;
    uint64_t unreferenced_vertices = 0;
    uint64_t degenerate_triangles = 0;  ///< repeated index
    uint64_t duplicate_triangles = 0;   ///< same vertex set as an earlier triangle
    uint64_t boundary_edges = 0, boundary_loops = 0;
    uint64_t nonmanifold_edges = 0;     ///< more than two triangles
    uint64_t nonmanifold_vertices = 0;  ///< more than one fan (or a boundary pinch)
    uint64_t inconsistent_edges = 0;    ///< two triangles traversing an edge the same way
    uint64_t components = 0;
    int64_t genus = -1;  ///< when manifold and oriented
    bool manifold = false, oriented = false;

    bool clean() const {
        return manifold && oriented && unreferenced_vertices == 0 && degenerate_triangles == 0 &&
               duplicate_triangles == 0;
    }
};

/// Full check of a (small) mesh: O(F log F). defect_vertices (optional) receives the vertices where it
/// fails, sorted and unique: those of non-manifold and inconsistent edges, non-manifold vertices, degenerate
/// and duplicate triangles, and with boundary_is_defect (a closed input) those of boundary edges.
/// Unreferenced vertices are only counted (the caller knows which vertices should be used).
DualCheck check_dual_mesh(const Mesh& mesh, std::vector<uint32_t>* defect_vertices = nullptr,
                          bool boundary_is_defect = false);

struct InputTopology {
    uint64_t components = 0, boundary_loops = 0;
    int64_t euler = 0, genus = 0;
    /// Smallest vertex count of a triangulation with this topology, summed over components: closed genus g
    /// needs ceil((7 + sqrt(1 + 48 g)) / 2) (Jungerman-Ringel; 10 for g = 2; 4 for a sphere); an open
    /// component 3 per boundary loop plus 6 per handle (an estimate). A lower bound: edge contraction may
    /// stop a few vertices above it, which build_dual then reports.
    uint64_t min_vertices = 0;
};

/// True when every edge has at most two triangles traversing it in opposite directions and the triangles
/// around every vertex form one fan: what the link-condition contraction needs. O(V + F).
bool is_oriented_manifold(const Mesh& mesh, const Adjacency& adj);

/// Topology of a cleaned manifold input from its adjacency: O(V + F), no sorting.
InputTopology input_topology(const Mesh& mesh, const Adjacency& adj);

}  // namespace meshcvd
