// libFuzzer target: random small meshes (positions and triangles from the bytes: coincident, collinear
// and extreme coordinates, duplicated and degenerate faces, out-of-range indices) through the whole
// coarsen() pipeline. Only meshcvd::Error may come out; a result must keep the promises: exactly N
// vertices, indices in range, finite positions, manifold and oriented output (clean makes every
// input manifold), no zero-area or duplicate triangles.
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "meshcvd/coarsen.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/quality.hpp"

namespace {

#define require(ok) ((ok) ? (void)0 : (std::fprintf(stderr, "promise broken: %s\n", #ok), std::abort()))

float coordinate(uint8_t b) {
    if (b < 200) return 0.125f * float(b % 24);  // a coarse grid: coincident and collinear points
    switch (b % 10) {
        case 0: return 1e30f;
        case 1: return -1e30f;
        case 2: return 1e-30f;
        case 3: return -0.0f;
        case 4: return FLT_MAX / 4;
        case 5: return NAN;
        case 6: return INFINITY;
        default: return 0.01f * float(b);
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    if (size < 4) return 0;
    size_t i = 0;
    auto next = [&]() -> uint8_t { return i < size ? data[i++] : 0; };
    meshcvd::Mesh m;
    const uint32_t nv = 3 + next() % 40, nt = 1 + next() % 80;
    const uint32_t n = next() % 24;
    const uint8_t flags = next();
    for (uint32_t v = 0; v < 3 * nv; ++v) m.positions.push_back(coordinate(next()));
    for (uint32_t t = 0; t < 3 * nt; ++t) m.triangles.push_back(next() % (nv + (flags & 1)));  // maybe out of range
    meshcvd::Options opt;
    opt.num_vertices = n;
    opt.threads = 1;
    opt.items = (flags & 2) ? meshcvd::ItemKind::vertices : meshcvd::ItemKind::triangles;
    opt.keep_small_components = flags & 4;
    opt.preserve_topology = flags & 8;
    opt.placement = (flags & 16) ? meshcvd::Placement::project : meshcvd::Placement::qem;
    meshcvd::Result r;
    try {
        r = meshcvd::coarsen(m, opt);
    } catch (const meshcvd::Error&) {
        return 0;
    }
    require(r.mesh.num_vertices() == n);
    for (uint32_t x : r.mesh.triangles) require(x < n);
    for (float x : r.mesh.positions) require(std::isfinite(x));
    meshcvd::Topology t = meshcvd::check_topology(r.mesh);
    require(t.manifold && t.oriented);
    require(t.degenerate_triangles == 0 && t.duplicate_triangles == 0);
    require(t.unreferenced_vertices == 0);
    return 0;
}
