#pragma once
// Internal: the implicit-surface polygonizer behind make_double_torus, reused by tests for thin
// slabs and tiny handles.
#include <array>
#include <functional>

#include "meshcvd/mesh.hpp"

namespace meshcvd::detail {
/// Closed, manifold, outward-oriented (normals towards f > 0) triangulation of {f = 0} in the box.
Mesh polygonize(const std::function<double(double, double, double)>& f, const std::array<double, 3>& lo,
                const std::array<double, 3>& hi, uint32_t res);
}  // namespace meshcvd::detail
