#include "report_json.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

namespace meshcvd {
namespace {

// Appends "key": value pairs with commas in between.
class ObjectWriter {
public:
    ObjectWriter() : s_("{") {}
    void raw(const char* key, const std::string& value) {
        if (s_.size() > 1) s_ += ", ";
        s_ += json_string(key);
        s_ += ": ";
        s_ += value;
    }
    void num(const char* key, double x) { raw(key, json_number(x)); }
    void uint(const char* key, uint64_t x) { raw(key, std::to_string(x)); }
    void sint(const char* key, int64_t x) { raw(key, std::to_string(x)); }
    void boolean(const char* key, bool b) { raw(key, b ? "true" : "false"); }
    std::string finish() { return s_ + "}"; }

private:
    std::string s_;
};

std::string fixed(double x, int digits) {
    if (!std::isfinite(x)) return "-";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", digits, x);
    return buf;
}

std::string general(double x) {
    if (!std::isfinite(x)) return "-";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.6g", x);
    return buf;
}

double valence6_pct(const Quality& q) {
    uint64_t total = 0;
    for (uint64_t c : q.valence_histogram) total += c;
    if (total == 0 || q.valence_histogram.size() <= 6) return 0;
    return 100.0 * double(q.valence_histogram[6]) / double(total);
}

}  // namespace

std::string json_string(const std::string& s) {
    std::string r = "\"";
    for (unsigned char c : s) {
        switch (c) {
            case '"':
                r += "\\\"";
                break;
            case '\\':
                r += "\\\\";
                break;
            case '\n':
                r += "\\n";
                break;
            case '\r':
                r += "\\r";
                break;
            case '\t':
                r += "\\t";
                break;
            case '\b':
                r += "\\b";
                break;
            case '\f':
                r += "\\f";
                break;
            default:
                if (c < 0x20 || c == 0x7f) {
                    char buf[8];
                    std::snprintf(buf, sizeof buf, "\\u%04x", c);
                    r += buf;
                } else {
                    r += static_cast<char>(c);
                }
        }
    }
    return r + "\"";
}

std::string json_number(double x) {
    if (!std::isfinite(x)) return "null";
    if (x == 0) return "0";  // also turns -0 into 0
    char buf[64];
    for (int digits = 15; digits <= 17; ++digits) {
        std::snprintf(buf, sizeof buf, "%.*g", digits, x);
        if (std::strtod(buf, nullptr) == x) break;
    }
    return buf;
}

std::string topology_json(const Topology& t) {
    ObjectWriter w;
    w.uint("vertices", t.vertices);
    w.uint("triangles", t.triangles);
    w.uint("edges", t.edges);
    w.uint("unreferenced_vertices", t.unreferenced_vertices);
    w.uint("components", t.components);
    w.uint("boundary_edges", t.boundary_edges);
    w.uint("boundary_loops", t.boundary_loops);
    w.uint("nonmanifold_edges", t.nonmanifold_edges);
    w.uint("nonmanifold_vertices", t.nonmanifold_vertices);
    w.uint("degenerate_triangles", t.degenerate_triangles);
    w.uint("duplicate_triangles", t.duplicate_triangles);
    w.uint("inconsistent_edges", t.inconsistent_edges);
    w.sint("euler", t.euler);
    w.sint("genus", t.genus);
    w.boolean("closed", t.closed);
    w.boolean("manifold", t.manifold);
    w.boolean("oriented", t.oriented);
    w.boolean("orientable", t.orientable);
    return w.finish();
}

std::string quality_json(const Quality& q) {
    ObjectWriter w;
    w.num("min_angle_deg", q.min_angle_deg);
    w.num("max_angle_deg", q.max_angle_deg);
    w.num("avg_min_angle_deg", q.avg_min_angle_deg);
    w.num("pct_min_angle_below_30", q.pct_min_angle_below_30);
    w.num("q_min", q.q_min);
    w.num("q_avg", q.q_avg);
    std::string hist = "[";
    for (std::size_t i = 0; i < q.valence_histogram.size(); ++i)
        hist += (i ? ", " : "") + std::to_string(q.valence_histogram[i]);
    w.raw("valence_histogram", hist + "]");
    w.num("area", q.area);
    auto vec = [](const std::array<double, 3>& v) {
        return "[" + json_number(v[0]) + ", " + json_number(v[1]) + ", " + json_number(v[2]) + "]";
    };
    w.raw("bbox_min", vec(q.bbox_min));
    w.raw("bbox_max", vec(q.bbox_max));
    w.num("bbox_diagonal", q.bbox_diagonal);
    return w.finish();
}

std::string distance_json(const Distance& d) {
    ObjectWriter w;
    w.num("a_to_b_max", d.a_to_b_max);
    w.num("b_to_a_max", d.b_to_a_max);
    w.num("hausdorff", d.hausdorff);
    w.num("mean", d.mean);
    w.num("rms", d.rms);
    w.num("diagonal", d.diagonal);
    w.num("hausdorff_pct_diag", d.hausdorff_pct_diag);
    w.num("mean_pct_diag", d.mean_pct_diag);
    w.num("rms_pct_diag", d.rms_pct_diag);
    return w.finish();
}

std::string report_text(const Topology* in, const Quality* qin, const Topology& out, const Quality& qout,
                        const Distance* d) {
    const bool two = in != nullptr || qin != nullptr;
    std::string s;
    auto row = [&](const std::string& label, const std::string& a, const std::string& b) {
        char buf[160];
        if (two)
            std::snprintf(buf, sizeof buf, "  %-26s %16s %16s\n", label.c_str(), a.c_str(), b.c_str());
        else
            std::snprintf(buf, sizeof buf, "  %-26s %16s\n", label.c_str(), b.c_str());
        s += buf;
    };
    auto yes = [](bool b) { return std::string(b ? "yes" : "no"); };
    auto u = [](uint64_t x) { return std::to_string(x); };
    row("", two ? "input" : "", "output");
    auto trow = [&](const char* label, auto get) { row(label, in ? get(*in) : std::string("-"), get(out)); };
    trow("vertices", [&](const Topology& t) { return u(t.vertices); });
    trow("triangles", [&](const Topology& t) { return u(t.triangles); });
    trow("edges", [&](const Topology& t) { return u(t.edges); });
    trow("unreferenced vertices", [&](const Topology& t) { return u(t.unreferenced_vertices); });
    trow("components", [&](const Topology& t) { return u(t.components); });
    trow("boundary edges (loops)",
         [&](const Topology& t) { return u(t.boundary_edges) + " (" + u(t.boundary_loops) + ")"; });
    trow("non-manifold edges/verts",
         [&](const Topology& t) { return u(t.nonmanifold_edges) + " / " + u(t.nonmanifold_vertices); });
    trow("degenerate / duplicate",
         [&](const Topology& t) { return u(t.degenerate_triangles) + " / " + u(t.duplicate_triangles); });
    trow("inconsistent edges", [&](const Topology& t) { return u(t.inconsistent_edges); });
    trow("euler characteristic", [&](const Topology& t) { return std::to_string(t.euler); });
    trow("genus",
         [&](const Topology& t) { return t.genus < 0 ? std::string("-") : std::to_string(t.genus); });
    trow("closed / manifold", [&](const Topology& t) { return yes(t.closed) + " / " + yes(t.manifold); });
    trow("oriented", [&](const Topology& t) { return yes(t.oriented); });
    auto qrow = [&](const char* label, auto get) {
        row(label, qin ? get(*qin) : std::string("-"), get(qout));
    };
    qrow("min angle (deg)", [&](const Quality& q) { return fixed(q.min_angle_deg, 2); });
    qrow("mean min angle (deg)", [&](const Quality& q) { return fixed(q.avg_min_angle_deg, 2); });
    qrow("max angle (deg)", [&](const Quality& q) { return fixed(q.max_angle_deg, 2); });
    qrow("min angle < 30 (%)", [&](const Quality& q) { return fixed(q.pct_min_angle_below_30, 2); });
    qrow("Q min", [&](const Quality& q) { return fixed(q.q_min, 3); });
    qrow("Q mean", [&](const Quality& q) { return fixed(q.q_avg, 3); });
    qrow("valence 6 (%)", [&](const Quality& q) { return fixed(valence6_pct(q), 1); });
    qrow("area", [&](const Quality& q) { return general(q.area); });
    qrow("bbox diagonal", [&](const Quality& q) { return general(q.bbox_diagonal); });
    if (d) {
        s += "  distance (output vs input)\n";
        auto drow = [&](const char* label, double abs, double pct) {
            char buf[160];
            std::snprintf(buf, sizeof buf, "  %-26s %16s %15s%%\n", label, general(abs).c_str(),
                          fixed(pct, 4).c_str());
            s += buf;
        };
        drow("Hausdorff", d->hausdorff, d->hausdorff_pct_diag);
        drow("  input -> output max", d->a_to_b_max,
             d->diagonal > 0 ? 100.0 * d->a_to_b_max / d->diagonal : 0.0);
        drow("  output -> input max", d->b_to_a_max,
             d->diagonal > 0 ? 100.0 * d->b_to_a_max / d->diagonal : 0.0);
        drow("mean", d->mean, d->mean_pct_diag);
        drow("RMS", d->rms, d->rms_pct_diag);
    }
    return s;
}

}  // namespace meshcvd
