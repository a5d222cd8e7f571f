// The whole job through the public API: the overload that takes the input over gives the same result
// as the one that borrows it, and really takes it (the caller's mesh is left empty).
#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <utility>

#include "meshcvd/error.hpp"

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

// Keeping the heap untrimmed (the command's setting) changes memory only, never the result.
TEST(Coarsen, TrimHeapChangesNothingButMemory) {
    const Mesh torus = make_torus(20000, 0.35, 0.8, 4);
    Options o;
    o.num_vertices = 500;
    ASSERT_TRUE(o.trim_heap);  // the library's default
    const Result trimmed = coarsen(torus, o);
    o.trim_heap = false;
    const Result kept = coarsen(torus, o);
    EXPECT_EQ(kept.mesh.positions, trimmed.mesh.positions);
    EXPECT_EQ(kept.mesh.triangles, trimmed.mesh.triangles);
    EXPECT_EQ(kept.cluster_of_item, trimmed.cluster_of_item);
    EXPECT_EQ(kept.mesh.num_vertices(), 500u);
}

// The same with something to clean (a triangle dropped, a vertex unused): the maps back to the input
// are no longer the identity, and the overloads must still agree.
TEST(Coarsen, HandingOverADirtyInputGivesTheSameResult) {
    Mesh dirty = make_torus(20000, 0.35, 0.8, 3);
    const uint32_t a = dirty.triangles[0], b = dirty.triangles[1];
    dirty.triangles.insert(dirty.triangles.begin() + 30, {a, b, a});  // repeated index: dropped
    dirty.positions.insert(dirty.positions.begin(), {9.f, 9.f, 9.f});  // unused vertex 0
    for (auto& v : dirty.triangles) ++v;
    for (ItemKind items : {ItemKind::triangles, ItemKind::vertices}) {
        Options o;
        o.num_vertices = 300;
        o.items = items;
        const Result borrowed = coarsen(dirty, o);
        Mesh copy = dirty;
        const Result owned = coarsen(std::move(copy), o);
        EXPECT_EQ(owned.mesh.positions, borrowed.mesh.positions);
        EXPECT_EQ(owned.mesh.triangles, borrowed.mesh.triangles);
        EXPECT_EQ(owned.cluster_of_item, borrowed.cluster_of_item);
        const size_t items_in = items == ItemKind::triangles ? dirty.num_triangles() : dirty.num_vertices();
        ASSERT_EQ(owned.cluster_of_item.size(), items_in);
        // The dropped triangle (10) and the unused vertex (0) belong to no cluster.
        EXPECT_EQ(owned.cluster_of_item[items == ItemKind::triangles ? 10 : 0], kInvalid);
        EXPECT_NE(owned.cluster_of_item[items == ItemKind::triangles ? 11 : 1], kInvalid);
    }
}

// One triangle spanning nearly the float range (a fuzz_pipeline finding): refined to reach N, its item
// weights overflow to infinity, and the coarse levels' weighted means became NaN, which the seeding's
// Morton quantization then cast to an integer (undefined; UBSan stops there). Either a clear error or
// exactly N finite vertices.
TEST(Coarsen, ATriangleNearTheFloatLimit) {
    Mesh m;
    m.positions = {1.f, 0.f, FLT_MAX / 4, 2.875f, FLT_MAX / 4, 2.37f, -1e30f, 0.5f, -1e30f};
    m.triangles = {0, 1, 2};
    for (ItemKind items : {ItemKind::triangles, ItemKind::vertices})
        for (uint32_t n : {3u, 7u, 20u}) {
            Options o;
            o.num_vertices = n;
            o.items = items;
            o.threads = 1;
            try {
                const Result r = coarsen(m, o);
                EXPECT_EQ(r.mesh.num_vertices(), n);
                for (float x : r.mesh.positions) EXPECT_TRUE(std::isfinite(x));
            } catch (const Error& e) {
                SUCCEED() << e.what();
            }
        }
}

}  // namespace
}  // namespace meshcvd
