// Coarsens a generated sphere through the installed library: exit 0 when it gives exactly N vertices.
#include <meshcvd/coarsen.hpp>
#include <meshcvd/generate.hpp>
#include <cstdio>

int main() {
    meshcvd::Options opt;
    opt.num_vertices = 200;
    meshcvd::Result r = meshcvd::coarsen(meshcvd::make_sphere(20000), opt);
    std::printf("installed meshcvd: %zu vertices, %zu triangles\n", r.mesh.num_vertices(), r.mesh.num_triangles());
    return r.mesh.num_vertices() == 200 ? 0 : 1;
}
