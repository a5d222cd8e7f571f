// libFuzzer entry point: gzip decompression (all members) followed by the PLY parser, as read_mesh
// does for ".ply.gz". Only meshcvd::Error may escape; anything else is a finding.

#include <cstddef>
#include <cstdint>
#include <exception>

#include "io_detail.hpp"
#include "meshcvd/error.hpp"
#include "meshcvd/io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
    try {
        auto raw = meshcvd::detail::gunzip(reinterpret_cast<const char*>(data), size, "fuzz");
        meshcvd::Mesh m = meshcvd::parse_mesh(raw.data(), raw.size(), meshcvd::Format::ply, "fuzz");
        if (m.triangles.empty()) std::terminate();
    } catch (const meshcvd::Error&) {
    }
    return 0;
}
