#pragma once
// Shared body of the reader fuzz targets: meshcvd::parse_mesh on arbitrary bytes. Only meshcvd::Error
// may escape the parser; anything else (another exception, a crash, a sanitizer report) is a finding.

#include <cstddef>
#include <cstdint>
#include <exception>

#include "meshcvd/error.hpp"
#include "meshcvd/io.hpp"

inline int fuzz_parse(const uint8_t* data, std::size_t size, meshcvd::Format format) {
    try {
        meshcvd::Mesh m = meshcvd::parse_mesh(reinterpret_cast<const char*>(data), size, format, "fuzz");
        // A returned mesh must be valid: indices in range, at least one triangle.
        if (m.triangles.empty() || m.triangles.size() % 3 != 0 || m.positions.size() % 3 != 0) std::terminate();
        for (uint32_t v : m.triangles)
            if (v >= m.num_vertices()) std::terminate();
    } catch (const meshcvd::Error&) {
    }
    return 0;
}
