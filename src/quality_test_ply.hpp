#pragma once
// A minimal binary little-endian PLY reader for the quality tests and benchmark only (the shared meshes
// are all "float x y z" + "list uchar int vertex_indices"), so they need not wait for io/. Not part of
// the library; returns false on anything it does not understand.

#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd::quality_test {

inline bool read_simple_ply(const std::string& path, Mesh& mesh) {
    std::ifstream f(path, std::ios::binary);
    if (!f) return false;
    std::string line, format;
    uint64_t nv = 0, nf = 0;
    int vprops = 0;
    bool in_vertex = false, face_ok = false;
    while (std::getline(f, line)) {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        std::istringstream ss(line);
        std::string w;
        ss >> w;
        if (w == "format")
            ss >> format;
        else if (w == "element") {
            std::string what;
            uint64_t n = 0;
            ss >> what >> n;
            in_vertex = what == "vertex";
            if (in_vertex)
                nv = n;
            else if (what == "face")
                nf = n;
            else
                return false;
        } else if (w == "property") {
            std::string type;
            ss >> type;
            if (in_vertex) {
                if (type != "float") return false;
                ++vprops;
            } else {
                std::string a, b;
                ss >> a >> b;
                face_ok = type == "list" && a == "uchar" && (b == "int" || b == "uint");
            }
        } else if (w == "end_header") {
            break;
        }
    }
    if (format != "binary_little_endian" || vprops != 3 || (nf > 0 && !face_ok)) return false;
    mesh.positions.resize(3 * nv);
    if (!f.read(reinterpret_cast<char*>(mesh.positions.data()), std::streamsize(12 * nv))) return false;
    // The rest of the file in one read, then parsed from memory (per-face stream reads are slow).
    std::vector<char> rest((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    mesh.triangles.clear();
    mesh.triangles.reserve(3 * nf);
    std::size_t at = 0;
    for (uint64_t i = 0; i < nf; ++i) {
        if (at >= rest.size()) return false;
        const unsigned n = static_cast<unsigned char>(rest[at++]);
        if (at + 4ull * n > rest.size() || n < 3) return false;
        uint32_t first, prev, cur;
        std::memcpy(&first, &rest[at], 4);
        std::memcpy(&prev, &rest[at + 4], 4);
        for (unsigned k = 2; k < n; ++k) {  // fan triangulation
            std::memcpy(&cur, &rest[at + 4ull * k], 4);
            mesh.triangles.insert(mesh.triangles.end(), {first, prev, cur});
            prev = cur;
        }
        at += 4ull * n;
    }
    for (uint32_t v : mesh.triangles)
        if (v >= nv) return false;
    return true;
}

}  // namespace meshcvd::quality_test
