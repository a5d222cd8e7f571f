#pragma once
// Reading and writing mesh files. Kept apart from the algorithms: nothing in src/ includes this.

#include <cstdint>
#include <string>
#include <vector>

#include "meshcvd/mesh.hpp"

namespace meshcvd {

enum class Format { ply, obj, off, stl };

/// Optional per-face data written alongside a mesh (used by `--clusters`: cluster id and colour).
struct FaceAttributes {
    std::vector<int32_t> cluster;  ///< one per triangle, or empty
    std::vector<uint8_t> rgb;      ///< three per triangle, or empty
};

struct WriteOptions {
    bool ascii = false;  ///< PLY and STL only: ascii instead of binary little-endian.
};

/// Reads PLY (ascii / binary LE / BE), OBJ, OFF, STL (ascii / binary), each optionally gzip-compressed
/// (".ply.gz" ...). The format is chosen by extension, case-insensitive. Polygons are fan-triangulated;
/// STL corners are welded by exact position. Throws InputError naming the file and the position of
/// the problem for anything malformed, truncated, out of range or non-finite.
Mesh read_mesh(const std::string& path);

/// Writes by extension (".ply" binary unless options.ascii, ".obj", ".off", ".stl", each optionally
/// ".gz"). Writes to a temporary file in the target's folder and renames it at the end, so a failed
/// write leaves nothing behind. Throws OutputError.
void write_mesh(const std::string& path, const Mesh& mesh, const WriteOptions& options = {},
                const FaceAttributes& faces = {});

/// The format an extension names (".ply", ".OBJ.gz", ...); throws InputError for an unknown one.
Format format_from_path(const std::string& path);

/// Parses a file already in memory (decompressed); `name` is used in error messages.
Mesh parse_mesh(const char* data, std::size_t size, Format format, const std::string& name);

}  // namespace meshcvd
