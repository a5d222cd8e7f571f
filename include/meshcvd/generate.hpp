#pragma once
// Meshes generated in code: the paper's test cases (5.6, 7) and larger benchmark inputs, so that
// tests and benchmarks need no files. All are deterministic for a given seed.

#include <cstdint>

#include "meshcvd/mesh.hpp"

namespace meshcvd {

/// The paper's random planar square (5.6): `num_points` random points in [0,1]^2 (plus the corners),
/// triangulated. `skew` > 0 concentrates points towards y = 0 (the paper's non-uniform case).
Mesh make_random_square(uint32_t num_points, uint64_t seed, double skew = 0.0);

/// A closed torus (genus 1) with about `num_triangles` triangles, major radius 1, minor radius `r`.
/// `irregular` in [0,1] jitters vertices along the surface and makes triangle sizes uneven
/// (bands of fine and coarse rings), as scanned meshes are.
Mesh make_torus(uint32_t num_triangles, double r = 0.35, double irregular = 0.5, uint64_t seed = 1);

/// A closed unit sphere with about `num_triangles` triangles; `irregular` as for the torus: with
/// irregular > 0 the sampling is denser around one pole (the paper's irregular sphere, fig. 4).
Mesh make_sphere(uint32_t num_triangles, double irregular = 0.5, uint64_t seed = 1);

/// A closed surface of genus 2 (two tori blended side by side), about `num_triangles` triangles.
Mesh make_double_torus(uint32_t num_triangles, uint64_t seed = 1);

/// Open flat grid in z = 0 on [0,w]x[0,h] with nx*ny quads split in two.
Mesh make_grid(uint32_t nx, uint32_t ny, double w = 1.0, double h = 1.0);

}  // namespace meshcvd
