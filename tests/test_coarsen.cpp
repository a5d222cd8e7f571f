// The whole job through the public API: the overload that takes the input over gives the same result
// as the one that borrows it, and really takes it (the caller's mesh is left empty).
#include <gtest/gtest.h>

#include <utility>

#include "meshcvd/coarsen.hpp"
#include "meshcvd/generate.hpp"

namespace meshcvd {
namespace {

TEST(Coarsen, HandingTheInputOverGivesTheSameResult) {
    const Mesh torus = make_torus(20000, 0.35, 0.8, 3);
    Options o;
    o.num_vertices = 300;
    const Result borrowed = coarsen(torus, o);

    Mesh copy = torus;
    const Result owned = coarsen(std::move(copy), o);
    EXPECT_TRUE(copy.positions.empty());
    EXPECT_TRUE(copy.triangles.empty());

    EXPECT_EQ(owned.mesh.positions, borrowed.mesh.positions);
    EXPECT_EQ(owned.mesh.triangles, borrowed.mesh.triangles);
    EXPECT_EQ(owned.cluster_of_item, borrowed.cluster_of_item);
    EXPECT_EQ(owned.cluster_of_item.size(), torus.num_triangles());
    EXPECT_EQ(owned.stats.input_triangles, torus.num_triangles());
    EXPECT_EQ(owned.stats.input_vertices, torus.num_vertices());
    EXPECT_EQ(owned.mesh.num_vertices(), 300u);

    // Vertex items map input vertices: the sizes come from the input, not from what is left of it.
    o.items = ItemKind::vertices;
    Mesh copy2 = torus;
    const Result by_vertex = coarsen(std::move(copy2), o);
    EXPECT_EQ(by_vertex.cluster_of_item, coarsen(torus, o).cluster_of_item);
    EXPECT_EQ(by_vertex.cluster_of_item.size(), torus.num_vertices());
}

}  // namespace
}  // namespace meshcvd
