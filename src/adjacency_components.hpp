#pragma once
// Components of a mesh read off its adjacency (apart from adjacency.hpp, whose includers may have a
// Components type of their own).

#include "adjacency.hpp"
#include "meshcvd/clean.hpp"

namespace meshcvd {

/// Same result as triangle_components(mesh), read off an adjacency of that mesh that is already built
/// (saves rebuilding the neighbour relation; falls back to triangle_components(mesh) on a mesh with a
/// non-manifold edge or a triangle with a repeated index, where the two relations differ).
Components triangle_components(const Mesh& mesh, const Adjacency& adj);

}  // namespace meshcvd
