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

/// Reads PLY (ascii / binary LE / BE, any scalar and list types, extra properties and elements
/// skipped; the face list may be "vertex_indices" or "vertex_index"), OBJ (`v` and `f` lines only;
/// `v`, `v/t`, `v//n`, `v/t/n` corners, negative indices), OFF (COFF/NOFF/... headers, colours and
/// `#` comments ignored) and STL (ascii / binary, told apart by size and content, not by "solid"),
/// each optionally gzip-compressed. The format is chosen by extension, case-insensitive; gzip by
/// content (a ".gz" name without the gzip magic is an error; multi-member gzip is read whole).
/// Polygons are fan-triangulated; STL corners are welded by exact position (+0 == -0), vertices
/// numbered in order of first appearance. Unreferenced vertices (PLY, OBJ, OFF) are kept.
/// Throws InputError naming the file and where ("line N" for ascii, "byte N" for binary) for
/// anything missing, empty, malformed, truncated, out of range, non-finite, or without triangles.
Mesh read_mesh(const std::string& path);

/// Writes by extension: ".ply" (binary little-endian, or ascii with options.ascii), ".obj", ".off",
/// ".stl" (binary, or ascii with options.ascii), each optionally ".gz" (libdeflate). Ascii numbers use
/// the shortest form that reads back to the same float, so every round trip is exact: same positions
/// and triangles, bit for bit. STL stores a triangle soup, so reading it back welds by position: the
/// round trip is exact only for meshes without duplicate positions or unreferenced vertices whose
/// vertices are in first-appearance order (otherwise compare with the welded triangle soup).
/// `faces` (cluster id as int "cluster", colour as uchar "red"/"green"/"blue" face properties) is
/// written into PLY only; other formats ignore it. Its arrays must be empty or one entry (cluster) /
/// three entries (rgb) a triangle.
/// Writes to a fresh temporary file in the target's folder and renames it over the target at the end
/// (after fsync), so a failed write leaves nothing behind and never a half-written file; a target that
/// exists and is not a regular file (a pipe, /dev/stdout) is written in place instead. Throws
/// OutputError naming the path and the reason (unknown extension, folder missing, not a folder,
/// permission denied, disk full, invalid mesh or attribute sizes...).
void write_mesh(const std::string& path, const Mesh& mesh, const WriteOptions& options = {},
                const FaceAttributes& faces = {});

/// The format an extension names (".ply", ".OBJ.gz", ...); throws InputError for an unknown one.
Format format_from_path(const std::string& path);

/// Parses a file already in memory (decompressed); `name` is used in error messages. The bytes need
/// no terminator; the same checks as read_mesh apply.
Mesh parse_mesh(const char* data, std::size_t size, Format format, const std::string& name);

}  // namespace meshcvd
