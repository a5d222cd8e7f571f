#pragma once
// The quality report as JSON (for --report files and scripts) and as an aligned text table (for the
// terminal). Internal to the CLI and tests; no JSON library: numbers and strings are written by hand.

#include <string>

#include "meshcvd/quality.hpp"

namespace meshcvd {

/// JSON object text, keys = the struct's field names (snake_case), in declaration order.
std::string topology_json(const Topology& t);
/// As topology_json; valence_histogram as an array, bbox_min / bbox_max as [x, y, z].
std::string quality_json(const Quality& q);
std::string distance_json(const Distance& d);

/// A JSON string literal (quotes included) with ", \, control characters and non-ASCII bytes
/// below 0x20 escaped; UTF-8 passes through unchanged.
std::string json_string(const std::string& s);
/// Shortest text that reads back as the same double ("%.17g" trimmed); "null" if not finite.
std::string json_number(double x);

/// A readable table: one row per figure, columns "input" and "output" (the input column only when
/// `in` / `qin` are given), then the distance block when `d` is given. Ends with a newline.
std::string report_text(const Topology* in, const Quality* qin, const Topology& out, const Quality& qout,
                        const Distance* d);

}  // namespace meshcvd
