// The whole pipeline on every real mesh in ../shared/meshes at N = 1000 and N = 10000: it completes,
// gives exactly N vertices, and the output is manifold, oriented, free of degenerate and duplicate
// triangles, and closed wherever the cleaned input is closed (issue: real-world input).
#include <dirent.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <chrono>
#include <cstdlib>
#include <string>
#include <vector>

#include "closest_point.hpp"
#include "meshcvd/clean.hpp"
#include "meshcvd/coarsen.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"

namespace {

std::vector<std::string> shared_meshes() {
    std::vector<std::string> names;
    std::string dir = std::string(MESHCVD_SHARED_DIR) + "/meshes";
    if (DIR* d = opendir(dir.c_str())) {
        while (dirent* e = readdir(d)) {
            std::string n = e->d_name;
            if (n.size() > 4 && n.substr(n.size() - 4) == ".ply") names.push_back(dir + "/" + n);
        }
        closedir(d);
    }
    std::sort(names.begin(), names.end());
    return names;
}

class SharedMesh : public ::testing::TestWithParam<uint32_t> {};

TEST_P(SharedMesh, EveryMeshCoarsensToAManifoldWithExactlyN) {
    if (std::getenv("MESHCVD_SANITIZED"))
        GTEST_SKIP() << "the walk over all shared meshes runs in the optimized build only (too slow under ASan)";
    std::vector<std::string> files = shared_meshes();
    if (files.empty()) GTEST_SKIP() << "no meshes in " << MESHCVD_SHARED_DIR << "/meshes (../shared absent)";
    const uint32_t n = GetParam();
    for (const std::string& f : files) {
        SCOPED_TRACE(f);
        meshcvd::Mesh in = meshcvd::read_mesh(f);
        meshcvd::Options opt;
        opt.num_vertices = n;
        auto t0 = std::chrono::steady_clock::now();
        meshcvd::Result r;
        try {
            r = meshcvd::coarsen(in, opt);
        } catch (const std::exception& e) {
            ADD_FAILURE() << "exception: " << e.what();
            continue;
        }
        double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        EXPECT_LT(s, 60.0);
        EXPECT_EQ(r.mesh.num_vertices(), n);
        meshcvd::Topology t = meshcvd::check_topology(r.mesh);
        EXPECT_TRUE(t.manifold) << t.nonmanifold_edges << " non-manifold edges, " << t.nonmanifold_vertices
                                << " non-manifold vertices";
        EXPECT_TRUE(t.oriented) << t.inconsistent_edges << " inconsistent edges";
        EXPECT_EQ(t.degenerate_triangles, 0u);
        EXPECT_EQ(t.duplicate_triangles, 0u);
        EXPECT_EQ(t.unreferenced_vertices, 0u);
        // Closed wherever the cleaned input is closed.
        meshcvd::CleanResult c = meshcvd::clean(in);
        meshcvd::Topology tc = meshcvd::check_topology(c.mesh);
        if (tc.closed) {
            EXPECT_TRUE(t.closed) << t.boundary_edges << " boundary edges";
        }
        EXPECT_EQ(r.cluster_of_item.size(), in.num_triangles());
        // Every output vertex lies on (or next to) the input surface: no vertex left at a default spot.
        {
            meshcvd::ClosestPointIndex index(in);
            std::vector<meshcvd::ClosestPointIndex::Hit> hits(r.mesh.num_vertices());
            index.closest_batch(r.mesh.positions.data(), hits.size(), hits.data());
            double worst = 0;
            for (const auto& h : hits) worst = std::max(worst, std::sqrt(double(h.distance2)));
            meshcvd::Quality q = meshcvd::measure_quality(in);
            EXPECT_LT(worst, 0.02 * q.bbox_diagonal) << "an output vertex is far from the input surface";
        }
        std::printf("  %-28s N=%-6u %6.2f s  genus %lld -> %lld, components %llu -> %llu, %s\n",
                    f.substr(f.rfind('/') + 1).c_str(), n, s, (long long)r.stats.dual.genus_in,
                    (long long)r.stats.dual.genus_out, (unsigned long long)r.stats.dual.components_in,
                    (unsigned long long)r.stats.dual.components_out, t.manifold ? "manifold" : "NOT MANIFOLD");
    }
}

INSTANTIATE_TEST_SUITE_P(N, SharedMesh, ::testing::Values(1000u, 10000u));

}  // namespace
