#pragma once
// The one data type every stage exchanges: positions and triangles as flat arrays.

#include <cstddef>
#include <cstdint>
#include <vector>

namespace meshcvd {

/// A triangle mesh as two flat arrays, ready to hand to or take from any other library.
struct Mesh {
    /// x0 y0 z0 x1 y1 z1 ... (single precision: 12 bytes a vertex keeps 100M-triangle inputs in memory).
    std::vector<float> positions;
    /// a0 b0 c0 a1 b1 c1 ...: vertex indices, counter-clockwise seen from outside.
    std::vector<uint32_t> triangles;

    std::size_t num_vertices() const { return positions.size() / 3; }
    std::size_t num_triangles() const { return triangles.size() / 3; }
};

/// Marks "no such element" in index arrays (no neighbour, no cluster, ...).
inline constexpr uint32_t kInvalid = 0xffffffffu;

}  // namespace meshcvd
