// libFuzzer entry point: meshcvd::parse_mesh on arbitrary bytes as STL (see fuzz_reader.hpp).
#include "fuzz_reader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
    return fuzz_parse(data, size, meshcvd::Format::stl);
}
