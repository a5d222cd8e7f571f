#include "clustering.hpp"

#include "meshcvd/error.hpp"

namespace meshcvd {

// Stub (being written): compiles so others can link against the declared API.
ItemGraph build_item_graph(const Mesh&, const Adjacency&, ItemKind kind, double, int) {
    ItemGraph g;
    g.kind = kind;
    return g;
}
MinimizeResult minimize(const ItemGraph&, std::vector<uint32_t>&, uint32_t, const MinimizeOptions&) { return {}; }
uint64_t split_disconnected(const ItemGraph&, std::vector<uint32_t>&, uint32_t) { return 0; }
double energy(const ItemGraph&, const std::vector<uint32_t>&, uint32_t) { return 0.0; }
Clustering cluster(const Mesh&, const ClusterOptions& options) {
    if (options.num_clusters == 0) throw JobError("", "number of clusters must be > 0");
    Clustering c;
    c.items = options.items;
    return c;
}

}  // namespace meshcvd
