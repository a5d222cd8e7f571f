#pragma once
// The input's triangle normals near a point: the crease tests of improve.cpp (input_creases) and
// relocate.cpp (held vertices, sharp input edges) read them.

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <vector>

#include "closest_point.hpp"

namespace meshcvd {

/// Sum over the input triangles within `radius` of p of area * n n^T, n the unit normal (returned);
/// their area in *area; each unit normal with its area (4 doubles) appended to `normals` when given.
/// Degenerate triangles are left out. `tris` is scratch.
inline Eigen::Matrix3d input_normal_covariance(const ClosestPointIndex& index, const double p[3], double radius,
                                               std::vector<uint32_t>& tris, double* area,
                                               std::vector<double>* normals = nullptr) {
    tris.clear();
    index.triangles_within(p, radius, tris);
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
    double sa = 0;
    for (uint32_t t : tris) {
        double a[3], b[3], c[3];
        index.triangle(t, a, b, c);
        const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        const double w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        const double n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
        const double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (!(l > 0)) continue;
        const Eigen::Vector3d e(n[0] / l, n[1] / l, n[2] / l);
        C += 0.5 * l * e * e.transpose();
        sa += 0.5 * l;
        if (normals) normals->insert(normals->end(), {e.x(), e.y(), e.z(), 0.5 * l});
    }
    *area = sa;
    return C;
}

}  // namespace meshcvd
