#pragma once
// Readable and machine-readable accounts of a run, built from the library's plain structs. Nothing
// here prints: the CLI (or any caller) decides where the text goes.

#include <string>

#include "meshcvd/coarsen.hpp"
#include "meshcvd/quality.hpp"

namespace meshcvd {

/// Topology and triangle quality of one mesh.
struct MeshReport {
    Topology topology;
    Quality quality;
};
MeshReport measure_mesh(const Mesh& mesh);

/// Everything `meshcvd stats` shows: both meshes' reports and the distance from `input` to `output`.
struct Comparison {
    MeshReport input, output;
    Distance distance;
};
/// The three measures run concurrently on at most `options.threads` threads (0 = all cores); the figures
/// are those of measure_mesh and measure_distance run one after the other, at any thread count.
Comparison compare_meshes(const Mesh& input, const Mesh& output, const DistanceOptions& options = {});

/// Aligned table: input column (if given), output column, and the distance block (if given).
std::string comparison_text(const MeshReport* input, const MeshReport& output, const Distance* distance);

/// One JSON object {"input": {...}, "output": {...}, "distance": {...}} with stable keys:
/// output.quality.min_angle_deg, output.quality.avg_min_angle_deg, output.quality.pct_min_angle_below_30,
/// output.quality.q_min, output.quality.q_avg, distance.hausdorff_pct_diag, ... (field names of
/// Topology, Quality and Distance). Missing parts are omitted. Never NaN (null instead).
std::string comparison_json(const MeshReport* input, const MeshReport& output, const Distance* distance);

/// What coarsen() did: clean-up counts, refinement, clustering, repair, flips, per-stage seconds.
std::string stats_text(const Stats& stats);
/// The same as a JSON object (keys are the Stats field names, nested "clean", "cluster", "dual").
std::string stats_json(const Stats& stats);

/// `s` as a quoted JSON string (escapes quotes, backslashes and control characters).
std::string json_quote(const std::string& s);

}  // namespace meshcvd
